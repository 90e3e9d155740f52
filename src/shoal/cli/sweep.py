"""``shoal sweep FILE`` and ``shoal summarize RESULTS`` (see :mod:`shoal.study.sweep`).

Plain functions, registered on shoal's Typer app by :func:`register`. Exit
codes: 0 done, 1 failed (a cluster or worker error), 2 bad input, 130
interrupted (run the same command again to finish the missing chunks).
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from shoal.safety import (
    Interrupted,
    OutputTargetError,
    atomic_folder,
    check_output_target,
    deferred_signals,
)
from shoal.usertext import console as _console
from shoal.usertext import plain

__all__ = ["sweep", "summarize", "register", "DEFAULT_FIGURE_METRICS"]

console = _console(160)  # emoji codes off: user text stays text (shoal.usertext)

DEFAULT_FIGURE_METRICS = (
    "iae_x", "iae_y", "iae_ve", "iae_position", "rmse_integral_y", "time_to_formation",
)  # fmt: skip
"""Metrics shown (table and figures) when the sweep keeps more than six."""


def _parse_set(items: list[str] | None) -> dict:
    out = {}
    for item in items or []:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            from shoal.scenario.schema import clip_text

            raise typer.BadParameter(f"--set expects PATH=VALUE, got {clip_text(repr(item))}")
        try:
            value = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = text.strip()  # a bare word: text
        out[key] = value
    return out


def _fmt(v: float) -> str:
    import math

    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.4g}"


def sweep(
    file: Annotated[Path, typer.Argument(help="A sweep file (TOML).", show_default=False)],
    output: Annotated[
        Path | None,
        typer.Option(help="Results folder (default: shoal-results/sweeps/<name>)."),
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option(help="Run on the Dask cluster at this address (tcp://host:port)."),
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option(help="Start a local Dask cluster of N worker processes, 1 thread each."),
    ] = None,
    chunk_size: Annotated[
        int | None, typer.Option(help="Runs per chunk (default: the file's, else 128).")
    ] = None,
    samples: Annotated[
        int | None, typer.Option(help="Monte-Carlo samples (replaces the file's).")
    ] = None,
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            help="Change the scenario: PATH=VALUE (a TOML value), e.g. simulation.t_end=60.",
        ),
    ] = None,
    engine_threads: Annotated[
        int | None,
        typer.Option(help="Engine threads per chunk (default: all cores here, 1 on workers)."),
    ] = None,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Start again if the folder holds results.")
    ] = False,
    check: Annotated[
        bool, typer.Option("--check", help="Validate and show the plan; simulate nothing.")
    ] = False,
    progress: Annotated[bool, typer.Option(help="Show a progress bar.")] = True,
    worker_timeout: Annotated[
        float,
        typer.Option(
            help="Seconds to wait for the Dask scheduler and a live worker before failing."
        ),
    ] = 60.0,
    lease_expiry: Annotated[
        float,
        typer.Option(
            help="Seconds without a heartbeat after which a client of this folder is stale."
        ),
    ] = 30.0,
) -> None:
    """Run a parameter sweep or Monte-Carlo study; resumes an interrupted one."""
    from shoal.study.execution import run_sweep
    from shoal.study.results import load_results
    from shoal.study.spec import SweepFileError, SweepResultsError
    from shoal.study.sweep import load_sweep

    if scheduler is not None and workers is not None:
        console.print("[red]bad input:[/red] give --scheduler or --workers, not both")
        raise typer.Exit(2)
    for name, value in (("--workers", workers), ("--chunk-size", chunk_size),
                        ("--samples", samples), ("--engine-threads", engine_threads)):  # fmt: skip
        if value is not None and value < 1:
            console.print(f"[red]bad input:[/red] {name} must be at least 1, got {value}")
            raise typer.Exit(2)
    for name, seconds in (("--worker-timeout", worker_timeout), ("--lease-expiry", lease_expiry)):
        if not 0 < seconds < float("inf"):
            console.print(f"[red]bad input:[/red] {name} must be a positive number of seconds")
            raise typer.Exit(2)
    try:
        overrides = _parse_set(set_)
        sw = load_sweep(file, samples=samples, chunk_size=chunk_size, overrides=overrides)
    except (SweepFileError, typer.BadParameter) as exc:
        console.print(f"[red]bad sweep file:[/red] {plain(exc)}", highlight=False)
        raise typer.Exit(2) from None
    folder = output or Path("shoal-results") / "sweeps" / sw.name
    console.print(
        f"sweep [bold]{plain(sw.name)}[/bold]: {sw.n_runs:,} runs = {sw.n_points:,} grid point"
        f"{'s' * (sw.n_points != 1)} x {sw.samples:,} sample{'s' * (sw.samples != 1)} x "
        f"{sw.n_schemes} scheme{'s' * (sw.n_schemes != 1)} ({plain(', '.join(sw.scheme_names))}); "
        f"{sw.n_chunks:,} chunks of {sw.chunk_size}; results in {plain(folder)}",
        highlight=False,
    )
    console.print(_checked_line(sw), highlight=False)
    if check:
        _print_plan(sw)
        return
    try:
        outcome = run_sweep(
            sw,
            folder,
            scheduler=scheduler,
            workers=workers,
            engine_threads=engine_threads,
            overwrite=overwrite,
            progress=progress,
            console=console,
            worker_timeout=worker_timeout,
            lease_expiry=lease_expiry,
            notify=lambda text: console.print(text, markup=False, highlight=False),
        )
    except SweepResultsError as exc:
        console.print(f"[red]bad output folder:[/red] {plain(exc)}", highlight=False)
        raise typer.Exit(2) from None
    except SweepFileError as exc:  # a case load_sweep did not resolve, found as it ran
        console.print(
            f"[red]bad sweep case:[/red] {plain(exc)}\nthe chunks finished so far are kept in "
            f"{plain(folder)}",
            highlight=False,
        )
        raise typer.Exit(2) from None
    except (KeyboardInterrupt, Interrupted) as exc:
        from shoal.study.store import count_done

        with deferred_signals():  # a second signal must not cut the message short
            console.print(
                f"[yellow]interrupted[/yellow]: {count_done(folder)} of {sw.n_chunks} chunks "
                "done; run the same command again to finish",
                highlight=False,
            )
        raise typer.Exit(getattr(exc, "exit_code", 130)) from None
    except Exception as exc:  # noqa: BLE001 (a cluster, a worker or a chunk failed)
        console.print(
            f"[red]failed:[/red] {type(exc).__name__}: {plain(exc)}\nthe chunks finished so far "
            f"are kept in {plain(folder)}; run the same command again to go on",
            highlight=False,
        )
        raise typer.Exit(1) from None
    if outcome.chunks_before:
        console.print(
            f"resumed: {outcome.chunks_before} chunks were already done, ran {outcome.chunks_run}"
        )
    rate = outcome.runs_per_second
    console.print(
        f"{outcome.runs_run:,} runs in {outcome.wall_time:.1f} s"
        + (f" ({rate:.1f} runs/s)" if outcome.runs_run else "")
        + f" on {outcome.executor}"
        + (f", after {outcome.startup_time:.1f} s of cluster start" if outcome.startup_time else "")
    )
    df = load_results(folder)
    runs = df.drop_duplicates("run")
    counts = runs.groupby("scheme", sort=False)["diverged"].agg(["sum", "count"])
    console.print(
        "diverged runs: "
        + ", ".join(f"{plain(s)} {int(r['sum'])}/{int(r['count'])}" for s, r in counts.iterrows())
    )
    console.print(f"results in [bold]{plain(folder)}[/bold]; next: shoal summarize {plain(folder)}")


def _checked_line(sw) -> str:
    """How many cases load_sweep resolved, and when the others are."""
    from shoal.study.fingerprint import EXTREMES_SCANNED

    if sw.checked_cases >= sw.n_cases:
        return f"checked: all {sw.n_cases:,} cases resolved through the scenario loader"
    scanned = f" of the first {EXTREMES_SCANNED:,} samples" if sw.samples > EXTREMES_SCANNED else ""
    return (
        f"checked: {sw.checked_cases:,} of {sw.n_cases:,} cases resolved through the scenario "
        "loader (every list and grid value, each random parameter's smallest and largest "
        f"draw{scanned}, and an even spread); the others are checked as their chunk runs"
    )


def _print_plan(sw) -> None:
    table = Table(title="parameters")
    for col in ("column", "path", "kind", "operation", "values / distribution"):
        table.add_column(col)
    for p in sw.parameters:
        if p.kind == "random":
            bounds = ", ".join(
                f"{k} {getattr(p, k):g}"
                for k in ("low", "high", "mean", "std")
                if getattr(p, k) is not None
            )
            what = f"{p.distribution} ({bounds})"
        else:
            shown = ", ".join(_fmt(v) if isinstance(v, float) else repr(v) for v in p.values[:6])
            what = f"{len(p.values)}: {shown}" + (" ..." if len(p.values) > 6 else "")
        table.add_row(*(plain(c) for c in (p.name, p.path, p.kind, p.operation, what)))
    console.print(table)
    console.print(
        f"sampling: {plain(sw.spec.sampling)}, seed {sw.seed}; "
        f"metrics: {plain(', '.join(sw.metrics))}"
    )


MAX_TABLE_ROWS = 60
"""Rows of the printed summary table; summary.csv holds them all."""


def summarize(
    results: Annotated[Path, typer.Argument(help="A sweep's results folder.", show_default=False)],
    output: Annotated[
        Path | None, typer.Option(help="Where to write summary.csv and figures (RESULTS/_summary).")
    ] = None,
    metric: Annotated[
        list[str] | None,
        typer.Option(help="A metric to show and plot (repeat) (default: the sweep's, up to six)."),
    ] = None,
    by: Annotated[
        list[str] | None,
        typer.Option(help="Also group by this column (repeat), e.g. vessel or a parameter."),
    ] = None,
    pool: Annotated[
        bool,
        typer.Option(
            "--pool", help="Pool every grid point: statistics per scheme (and --by) only."
        ),
    ] = False,
    heatmap: Annotated[
        str | None,
        typer.Option(help="Draw the heatmaps over these two grid parameters: A,B."),
    ] = None,
    at: Annotated[
        list[str] | None,
        typer.Option(help="Draw the figures at this value of a grid parameter: C=VALUE (repeat)."),
    ] = None,
    figures: Annotated[bool, typer.Option(help="Write the PNG figures.")] = True,
) -> None:
    """Statistics per scheme, grid point and metric (CSV too), box plots, heatmaps, line plots.

    Diverged runs and lost vessels are left out of the statistics and counted.
    """
    from shoal.study.execution import read_manifest
    from shoal.study.results import load_results
    from shoal.study.results import summarize as summarize_frame
    from shoal.study.spec import SweepResultsError
    from shoal.study.summary import SummaryChoiceError, format_value, parse_at

    out = output or Path(results) / "_summary"
    try:  # before reading anything: shoal never replaces what it did not write
        check_output_target(out, "summary")
    except OutputTargetError as exc:
        console.print(f"[red]bad output folder:[/red] {plain(exc)}", highlight=False)
        raise typer.Exit(2) from None
    try:
        manifest = read_manifest(results)
        df = load_results(results)
    except SweepResultsError as exc:
        console.print(f"[red]bad results folder:[/red] {plain(exc)}", highlight=False)
        raise typer.Exit(2) from None
    kept = list(manifest.get("metrics", []))
    chosen = list(metric or [])
    unknown = [m for m in chosen if m not in kept]
    missing_by = [b for b in by or [] if b not in df.columns]
    if unknown or missing_by:
        what = unknown + missing_by
        console.print(
            f"[red]bad input:[/red] not a column of these results: {plain(', '.join(what))}; "
            f"metrics: {plain(', '.join(kept))}",
            highlight=False,
        )
        raise typer.Exit(2)
    grid = [g for g in manifest.get("grid", []) if g in df.columns]
    from shoal.report.sweep_figures import plan_figures

    try:  # before anything is written: a bad --heatmap or --at is bad input
        plan = plan_figures(df, manifest, heatmap, parse_at(at, grid, df))
    except SummaryChoiceError as exc:
        console.print(f"[red]bad input:[/red] {plain(exc)}", highlight=False)
        raise typer.Exit(2) from None
    if not chosen:
        chosen = kept if len(kept) <= 6 else [m for m in DEFAULT_FIGURE_METRICS if m in kept]
        chosen = chosen or kept[:6]
    n_runs, n_total = df["run"].nunique(), manifest.get("n_runs")
    if n_total is not None and n_runs < n_total:
        console.print(
            f"[yellow]incomplete[/yellow]: {n_runs} of {n_total} runs; statistics of the "
            "runs done so far"
        )
    stats = summarize_frame(df, kept, by or (), grid=grid, pool=pool)

    keys = [c for c in stats.columns[: list(stats.columns).index("metric")] if c != "scheme"]
    per = "scheme" + "".join(f", {k}" for k in keys)
    table = Table(
        title=f"{plain(manifest.get('name'))}: {n_runs:,} runs; statistics per {plain(per)} "
        "over samples x vessels, diverged runs and lost vessels left out"
    )
    cols = ["scheme", *keys, "metric", "n", "mean", "std", "median", "p5", "p95", "diverged",
            "lost"]  # fmt: skip
    for c in cols:
        table.add_column(plain(c), justify="left" if c in ("scheme", "metric", *keys) else "right")
    shown = stats[stats["metric"].isin(chosen)]
    has_lost = "lost" in df.columns
    for _, r in shown.head(MAX_TABLE_ROWS).iterrows():
        lost = f"{int(r['n_lost'])} ({100 * r['lost_rate']:.1f}%)" if has_lost else "n/a"
        table.add_row(
            plain(r["scheme"]), *[plain(format_value(r[k])) for k in keys], plain(r["metric"]),
            str(r["n"]), *[format_value(r[k]) for k in ("mean", "std", "median", "p5", "p95")],
            f"{r['n_diverged']}/{r['runs']} ({100 * r['divergence_rate']:.1f}%)", lost,
        )  # fmt: skip
    console.print(table)
    if len(shown) > MAX_TABLE_ROWS:
        console.print(f"... {len(shown) - MAX_TABLE_ROWS:,} more rows in summary.csv")
    _print_totals(df, has_lost)
    if figures and plan.note:
        console.print(f"[yellow]{plain(plan.note)}[/yellow]", highlight=False)
    # The CSV and the figures are one folder, put in place whole (replacing only a
    # folder shoal summarize wrote).
    try:
        with atomic_folder(out, "summary", "shoal summarize") as tmp:
            stats.to_csv(tmp / "summary.csv", index=False)
            written = []
            if figures:
                from shoal.report.sweep_figures import write_figures

                written = write_figures(df, manifest, tmp, chosen, plan)
    except OutputTargetError as exc:
        console.print(f"[red]bad output folder:[/red] {plain(exc)}", highlight=False)
        raise typer.Exit(2) from None
    console.print(f"all {len(kept)} metrics in [bold]{plain(out / 'summary.csv')}[/bold]")
    for path in written:
        console.print(f"figure: {plain(out / Path(path).relative_to(tmp))}")


def _print_totals(df, has_lost: bool) -> None:
    """Diverged runs and lost vessels per scheme, over all the results."""
    div = df.drop_duplicates("run").groupby("scheme", sort=False)["diverged"].agg(["sum", "count"])
    console.print(
        "diverged runs: "
        + ", ".join(f"{plain(s)} {int(r['sum'])}/{int(r['count'])}" for s, r in div.iterrows()),
        highlight=False,
    )
    if not has_lost:
        console.print("lost: n/a (these results have no lost column)")
        return
    from shoal.study.summary import lost_mask

    kept = df[~df["diverged"].astype(bool)]
    lost = lost_mask(kept).groupby(kept["scheme"], sort=False).agg(["sum", "count"])
    console.print(
        "lost vessels (runs that did not diverge): "
        + ", ".join(f"{plain(s)} {int(r['sum'])}/{int(r['count'])}" for s, r in lost.iterrows()),
        highlight=False,
    )


def register(app: typer.Typer) -> None:
    """Add ``sweep`` and ``summarize`` to shoal's command line."""
    app.command()(sweep)
    app.command()(summarize)
