"""``shoal tune FILE``: robust gain tuning with Optuna (see :mod:`shoal.tune`).

Exit codes: 0 done, 1 failed (a cluster or worker error, or no trial met the
constraints), 2 bad input, 130/143 interrupted (run the same command again to go on).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from shoal.safety import Interrupted, OutputTargetError, deferred_signals
from shoal.usertext import console as _console
from shoal.usertext import plain

__all__ = ["tune", "register"]

console = _console(160)


def tune(
    file: Annotated[Path, typer.Argument(help="A tune file (TOML).", show_default=False)],
    output: Annotated[
        Path | None,
        typer.Option(help="Results folder (default: shoal-results/tunes/<name>)."),
    ] = None,
    trials: Annotated[
        int | None, typer.Option(help="Budget: complete trials (replaces the file's).")
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option(help="Run the trials on the Dask cluster at this address (tcp://host:port)."),
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option(help="Start a local Dask cluster of N worker processes, 1 thread each."),
    ] = None,
    engine_threads: Annotated[
        int | None,
        typer.Option(help="Engine threads per trial (default: all cores here, 1 on workers)."),
    ] = None,
    worker_timeout: Annotated[
        float,
        typer.Option(help="Seconds to wait for the Dask scheduler and a live worker."),
    ] = 60.0,
    held_out: Annotated[
        bool, typer.Option(help="Score the best trials again on the held-out draws.")
    ] = True,
    check: Annotated[
        bool, typer.Option("--check", help="Validate and show the plan; simulate nothing.")
    ] = False,
) -> None:
    """Tune values of a scenario (gains) over Monte-Carlo draws with Optuna; resumes."""
    from shoal.study.execution import SweepClusterError
    from shoal.tune.objective import objective_text
    from shoal.tune.outputs import result_lines, summarize_tune, write_outputs
    from shoal.tune.spec import TuneFileError, load_tune
    from shoal.tune.study import TuneResultsError, open_study, run_tune

    if scheduler is not None and workers is not None:
        console.print("[red]bad input:[/red] give --scheduler or --workers, not both")
        raise typer.Exit(2)
    for name, value in (("--workers", workers), ("--engine-threads", engine_threads),
                        ("--trials", trials)):  # fmt: skip
        if value is not None and value < 1:
            console.print(f"[red]bad input:[/red] {name} must be at least 1, got {value}")
            raise typer.Exit(2)
    if not 0 < worker_timeout < float("inf"):
        console.print("[red]bad input:[/red] --worker-timeout must be a positive number of seconds")
        raise typer.Exit(2)
    try:
        tn = load_tune(file, trials=trials)
    except TuneFileError as exc:
        console.print(f"[red]bad tune file:[/red] {plain(exc)}", highlight=False)
        raise typer.Exit(2) from None
    spec = tn.spec
    folder = output or Path("shoal-results") / "tunes" / tn.name
    console.print(
        f"tune [bold]{plain(tn.name)}[/bold]: {plain(tn.scheme_name)}, {len(tn.labels)} "
        f"parameter{'s' * (len(tn.labels) != 1)} ({plain(', '.join(tn.labels))}), sampler "
        f"{spec.sampler}, {spec.trials} trials x {spec.samples} draw"
        f"{'s' * (spec.samples != 1)}, {tn.held_out} held-out draws, seed {spec.seed}; "
        f"results in {plain(folder)}",
        highlight=False,
    )
    for o in spec.objectives:
        console.print(f"  {o.direction} {plain(o.label)}", highlight=False)
    for c in spec.constraints:
        bounds = " and ".join(
            b for b in ((f"<= {c.max:g}" if c.max is not None else ""),
                        (f">= {c.min:g}" if c.min is not None else "")) if b
        )  # fmt: skip
        console.print(f"  subject to {plain(c.label)} {bounds}", highlight=False)
    if check:
        return

    def on_trial(number, params, sc, complete, budget):
        shown = ", ".join(f"{plain(k)} = {v:.4g}" if isinstance(v, float) else
                          f"{plain(k)} = {plain(repr(v))}" for k, v in params.items())  # fmt: skip
        flag = "" if sc.feasible else " [yellow](constraints not met)[/yellow]"
        console.print(
            f"trial {number} ({complete}/{budget}): {shown} -> "
            f"{plain(objective_text(tn, sc.values))}{flag}",
            highlight=False,
        )

    def say(text):
        console.print(text, markup=False, highlight=False)

    try:
        outcome = run_tune(tn, folder, scheduler=scheduler, workers=workers,
                           engine_threads=engine_threads, worker_timeout=worker_timeout,
                           on_trial=on_trial, notify=say)  # fmt: skip
        if outcome.complete_before:
            say(f"resumed: {outcome.complete_before} trials were already complete, ran "
                f"{outcome.run}")  # fmt: skip
        study = open_study(tn, folder)
        res = summarize_tune(study, tn, threads=engine_threads, held_out=held_out)
        out = write_outputs(study, tn, folder, res)
    except (TuneResultsError, OutputTargetError) as exc:
        console.print(f"[red]bad output folder:[/red] {plain(exc)}", highlight=False)
        raise typer.Exit(2) from None
    except TuneFileError as exc:  # a draw the loader rejects, found as it ran
        console.print(f"[red]bad tune case:[/red] {plain(exc)}", highlight=False)
        raise typer.Exit(2) from None
    except (KeyboardInterrupt, Interrupted) as exc:
        with deferred_signals():
            console.print(
                "[yellow]interrupted[/yellow]: the trials complete are kept and the one in "
                "progress is put back; run the same command again to go on",
                highlight=False,
            )
        raise typer.Exit(getattr(exc, "exit_code", 130)) from None
    except (SweepClusterError, Exception) as exc:  # noqa: BLE001 (a cluster or a trial failed)
        from shoal.study.spec import SweepFileError

        if isinstance(exc, SweepFileError):
            console.print(f"[red]bad tune case:[/red] {plain(exc)}", highlight=False)
            raise typer.Exit(2) from None
        console.print(
            f"[red]failed:[/red] {type(exc).__name__}: {plain(exc)}\nthe complete trials are "
            f"kept in {plain(folder)}; run the same command again to go on",
            highlight=False,
        )
        raise typer.Exit(1) from None
    say(f"{outcome.complete} of {outcome.trials} trials complete ({outcome.run} run now in "
        f"{outcome.wall_time:.1f} s on {outcome.executor})")  # fmt: skip
    for line in result_lines(tn, res):
        say(line)
    console.print(f"outputs in [bold]{plain(out)}[/bold]; the tuned scenario: "
                  f"shoal run {plain(out / 'tuned.toml')}", highlight=False)  # fmt: skip
    if not res.feasible:
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    """Add ``tune`` to shoal's command line."""
    app.command()(tune)
