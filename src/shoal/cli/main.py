"""The ``shoal`` command line.

Commands (``shoal COMMAND --help`` for each):

* ``shoal run [FILE]``: run a scenario file (default: the paper's,
  ``scenarios/paper.toml``) and write a results folder. It prints the
  comparison of every scheme over every vessel (IAE/RMSE and ranks) and the
  lost vessels; where the file declares a ``[reference]``, the table beside it
  (the paper's Table 3 for ``paper.toml``) and, for the paper's reference, the
  checks of the paper's claims; for the paper's four schemes, the summary of
  the three baseline readings. The tables fit 100 columns (``--wide``: one row
  per error, up to 200 columns);
* ``shoal validate FILE``, ``shoal show FILE``, ``shoal scenarios``;
* ``shoal plot RESULTS``, ``shoal report RESULTS``, ``shoal animate RESULTS``.

FILE is the name of a bundled scenario (``shoal scenarios``) or a path: it is
a path when it names an existing file or says so (``./x``, ``x.toml``), so a
folder never hides a bundled name; ``bundled:NAME`` is always the bundled one.
Output is replaced only where shoal wrote it (:mod:`shoal.safety`).
Exit codes: 0 done, 1 a run diverged or failed, 2 bad input.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import time
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from shoal.cli.tables import (
    _fmt,
    comparison_tables,
    lost_lines,
    reference_tables,
    saturated_text,
    vessel_table,
)
from shoal.usertext import console as _console
from shoal.usertext import plain

app = typer.Typer(
    help="shoal: simulate, compare and tune formation controllers for fleets of USVs.",
    no_args_is_help=True,
    add_completion=False,
)
console = _console(200)  # emoji codes off: user text stays text (shoal.usertext)

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def _echo(text: str) -> str:
    """User text quoted for a message, capped at 80 characters."""
    from shoal.scenario.schema import clip_text

    return clip_text(repr(text))


def _floats(text: str, n: int, name: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise typer.BadParameter(
            f"{name} must be {n} comma-separated numbers, got {_echo(text)}"
        ) from None
    if len(values) != n:
        raise typer.BadParameter(f"{name} must be {n} comma-separated numbers, got {_echo(text)}")
    return values


def _version(value: bool) -> None:
    if value:
        from importlib.metadata import PackageNotFoundError, version

        try:
            number = version("shoal")
        except PackageNotFoundError:
            number = "unknown (not installed)"
        console.print(f"shoal {number}")
        raise typer.Exit(EXIT_OK)


@app.callback()
def main(
    show_version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_version, is_eager=True, help="Print shoal's version and exit."
        ),
    ] = False,
) -> None:
    """shoal: simulate, compare and tune formation controllers for fleets of USVs."""


def _bad_input(message: str) -> typer.Exit:
    console.print(f"[red]bad input:[/red] {plain(message)}")
    return typer.Exit(EXIT_BAD_INPUT)


def _scheme_subset(spec, names: list[str], path):
    """``spec`` with only the schemes ``names`` (in that order); exit 2 for unknown names."""
    known = [ref if isinstance(ref, str) else ref.name for ref in spec.schemes]
    unknown = [n for n in names if n not in known]
    if unknown:
        raise _bad_input(
            f"--schemes: {path}: no scheme {', '.join(map(_echo, unknown))}; expected names "
            f"from: {', '.join(known)}"
        )
    chosen = [spec.schemes[known.index(n)] for n in dict.fromkeys(names)]
    return spec.model_copy(update={"schemes": chosen})


def _load_spec(file: str | None, overrides: dict | None = None, schemes: list[str] | None = None):
    """(spec, scenario, path) of a scenario file or bundled name; exit 2 on bad input."""
    from shoal.scenario.bundled import find_scenario
    from shoal.scenario.files import read_spec, resolve
    from shoal.scenario.schema import ScenarioFileError

    try:
        path = find_scenario(file if file is not None else "paper")
        if file is not None:
            _say_which_scenario(file, path)
        spec = read_spec(path, overrides=overrides)
        if schemes:
            spec = _scheme_subset(spec, schemes, path)
        scenario = resolve(spec, str(path))
    except ScenarioFileError as exc:
        console.print(f"[red]bad input:[/red] {plain(str(exc))}")
        if overrides:
            console.print(
                "(command-line options set: "
                + plain(", ".join(f"{k} = {v!r}" for k, v in overrides.items() if v is not None))
                + ")"
            )
        raise typer.Exit(EXIT_BAD_INPUT) from None
    return spec, scenario, path


def _say_which_scenario(arg: str, path) -> None:
    """One line when ``arg`` could mean both a bundled scenario and a file or folder here."""
    from shoal.scenario.bundled import bundled_scenarios

    # On stderr: `shoal show NAME > file.toml` must stay a clean TOML file.
    note = Console(stderr=True, width=console.width, emoji=False).print
    files = bundled_scenarios()
    if arg.startswith("bundled:"):
        return
    if path == files.get(arg):
        if Path(f"{arg}.toml").is_file():
            note(
                f"note: using the bundled scenario {plain(repr(arg))}; for the file "
                f"{plain(arg)}.toml here, give ./{plain(arg)}.toml"
            )
        elif Path(arg).is_dir():
            note(
                f"note: using the bundled scenario {plain(repr(arg))} (the folder {plain(arg)}/ "
                "here is not a scenario file)"
            )
    elif arg in files and Path(arg).is_file():
        note(
            f"note: using the file ./{plain(arg)} here, not the bundled scenario of that name; "
            f"for the bundled one, give bundled:{plain(arg)}"
        )


def _simulate(runs, options, what: str):
    """simulate(), with a Rich progress bar (per chunk of steps) once it takes over a second."""
    from rich.progress import (
        BarColumn,
        Progress,
        TaskProgressColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from shoal.engine.simulation import kernels_to_compile, simulate

    n_compile = kernels_to_compile(runs, options)
    if n_compile:
        console.print(
            f"compiling {n_compile} scheme kernel{'s' * (n_compile > 1)} (the first run of a "
            "scheme after an install or an edit, about 15 s each; cached on disk) ..."
        )
    start = time.perf_counter()
    state = {"progress": None, "task": None}

    def on_progress(done: int, total: int) -> None:
        elapsed = time.perf_counter() - start
        prog = state["progress"]
        if prog is None and done < total and (elapsed > 1.0 or elapsed / done * total > 1.0):
            prog = Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                TaskProgressColumn(),
                TimeElapsedColumn(),
                TimeRemainingColumn(),
                console=console,
            )
            prog.start()
            state["progress"] = prog
            state["task"] = prog.add_task(plain(what), total=total, completed=done)
        elif prog is not None:
            prog.update(state["task"], completed=done)

    try:
        return simulate(runs, options, progress=on_progress)
    finally:
        if state["progress"] is not None:
            state["progress"].stop()


def _is_paper_set(scenario) -> bool:
    from shoal.control.observers import ESO, HGO, NoObserver

    kinds = {s.name: type(s.observer) for s in scenario.schemes}
    return kinds == {"SC-ESO": ESO, "ESO": ESO, "HGO": HGO, "none": NoObserver}


@app.command()
def run(
    file: Annotated[
        str | None,
        typer.Argument(
            help="Scenario file, or the name of a bundled scenario (default: paper; "
            "bundled:NAME when a file of that name is here).",
            show_default=False,
        ),
    ] = None,
    output: Annotated[
        Path | None,
        typer.Option(
            help="Results folder (default: shoal-results/NAME). An existing one is replaced "
            "only if shoal wrote it; any other folder is refused (exit 2), before simulating."
        ),
    ] = None,
    baseline: Annotated[
        str | None,
        typer.Option(help="Baseline reading for ESO/HGO/none: literal, hard-clip, observer-only."),
    ] = None,
    eso_gains: Annotated[
        str | None,
        typer.Option(help="ESO gains: 'bandwidth', 'printed' (0.9,3,8.9) or 'l1,l2,l3'."),
    ] = None,
    eso_bandwidth: Annotated[
        float | None,
        typer.Option(help="w0 of the bandwidth gains (rad/s); shoal's default 3, not the paper's."),
    ] = None,
    tau_max: Annotated[
        str | None,
        typer.Option(help="Actuator limits 'tau_u,tau_v,tau_r' (N, N, N m), every vessel."),
    ] = None,
    hgo_gain: Annotated[
        float | None,
        typer.Option(help="HGO gain Y (1/s); shoal's default 3 (the paper gives none)."),
    ] = None,
    plant_scale: Annotated[
        float | None,
        typer.Option(
            help="Plant = scale x nominal, every vessel; shoal's default 1.05 (the paper "
            "says '5% error', no value)."
        ),
    ] = None,
    cbar: Annotated[str | None, typer.Option(help="Cbar reading: kinematic or full.")] = None,
    dt: Annotated[float | None, typer.Option(help="RK4 step (s) (paper: 0.01).")] = None,
    t_end: Annotated[float | None, typer.Option(help="Final time (s) (paper: 100 pi).")] = None,
    record_interval: Annotated[
        float | None, typer.Option(help="Record every (s); 0: none (paper: 0.05).")
    ] = None,
    all_readings: Annotated[
        bool,
        typer.Option(help="Also run and summarize all three baseline readings (paper schemes)."),
    ] = True,
    threads: Annotated[int | None, typer.Option(help="Worker threads (default all).")] = None,
    plot: Annotated[bool, typer.Option(help="Also write the figures (shoal plot).")] = False,
    report: Annotated[bool, typer.Option(help="Also write report.html (shoal report).")] = False,
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            help="Set a value of the file by its dotted path, e.g. --set simulation.t_end=60 or "
            "--set schemes.2.observer.w0=4 (TOML values; repeatable; after the other options).",
        ),
    ] = None,
    schemes: Annotated[
        str | None,
        typer.Option(help="Run only these schemes, by name, comma-separated: 'SC-ESO,HGO'."),
    ] = None,
    wide: Annotated[
        bool,
        typer.Option("--wide", help="Wide tables: one row per error, IAE and RMSE side by side."),
    ] = False,
) -> None:
    """Run a scenario file: every scheme, the comparison tables, lost vessels, a results folder.

    Table 3 and the claim checks appear only where the file declares a reference
    (its reference table; paper.toml declares the paper's).

    Without FILE it runs the paper's scenario (scenarios/paper.toml). The options
    override the file's values.
    """
    from dataclasses import replace

    from shoal.cli.sweep import _parse_set
    from shoal.safety import OutputTargetError, check_output_target, folder_lock

    t_load = time.perf_counter()
    overrides = {}
    try:
        if baseline is not None:
            overrides["baseline"] = baseline
        if eso_gains is not None:
            named = eso_gains in ("bandwidth", "printed")
            overrides["eso.gains"] = (
                eso_gains if named else list(_floats(eso_gains, 3, "--eso-gains"))
            )
        if eso_bandwidth is not None:
            overrides["eso.bandwidth"] = eso_bandwidth
        if tau_max is not None:
            overrides["fleet.tau_max"] = list(_floats(tau_max, 3, "--tau-max"))
            overrides["vessels.*.tau_max"] = None
        if hgo_gain is not None:
            overrides["hgo.gain"] = hgo_gain
        if plant_scale is not None:
            overrides["fleet.plant_scale"] = plant_scale
            for key in ("fleet.plant", "vessels.*.plant", "vessels.*.plant_scale"):
                overrides[key] = None
        if cbar is not None:
            overrides["cbar"] = cbar
        for key, value in (("dt", dt), ("t_end", t_end), ("record_interval", record_interval)):
            if value is not None:
                overrides[f"simulation.{key}"] = value
        if threads is not None and threads < 1:
            raise typer.BadParameter(f"--threads must be >= 1, got {threads}")
        overrides.update(_parse_set(set_))
        names = [n.strip() for n in schemes.split(",")] if schemes is not None else None
        if names is not None and not all(names):
            raise typer.BadParameter(
                f"--schemes expects names separated by commas, got {_echo(schemes)}"
            )
    except typer.BadParameter as exc:
        raise _bad_input(str(exc)) from None
    spec, scenario, path = _load_spec(file, overrides, names)
    options = replace(scenario.options, threads=threads)
    scenario = replace(scenario, options=options)
    t_load = time.perf_counter() - t_load

    # The target is checked and locked before any simulation: a bad one costs a
    # line and exit 2, and a second run into the same folder is refused at once.
    folder = output if output is not None else Path("shoal-results") / scenario.name
    with contextlib.ExitStack() as held:
        try:
            check_output_target(folder, "results")
            held.enter_context(folder_lock(folder))
        except OutputTargetError as exc:
            raise _bad_input(str(exc)) from None
        width = console.width
        # narrow (100 columns) unless --wide; a terminal keeps its own width
        if not console.is_terminal:
            console.width = 200 if wide else 100
        try:
            _run_and_write(
                scenario, spec, path, options, overrides, folder, t_load, all_readings, plot,
                report, wide,
            )  # fmt: skip
        finally:
            console.width = width


def _run_and_write(
    scenario, spec, path, options, overrides, folder, t_load, all_readings, plot, report, wide
) -> None:
    """The body of `shoal run` once the output folder is checked and locked."""
    from shoal.report.results import results_folder
    from shoal.safety import OutputTargetError
    from shoal.scenario.cooperation import cooperation_summary
    from shoal.scenario.toml import dump_spec

    console.print(
        f"scenario [bold]{plain(scenario.name)}[/bold] ({plain(str(path))}): "
        f"{len(scenario.schemes)} schemes x {len(scenario.vessels)} vessels, "
        f"{options.n_steps} RK4 steps of {options.dt:g} s"
        + (f", control every {options.control_period:g} s" if options.control_period else "")
    )
    if scenario.conditions is not None:
        for line in scenario.conditions.summary().splitlines():
            console.print(f"  at sea: {plain(line)}")
    for line in cooperation_summary(scenario):  # the formation law, network and avoidance
        console.print(f"  {plain(line)}")
    t0 = time.perf_counter()
    try:
        result = _simulate(scenario.runs(), options, "simulating")
    except Exception as exc:  # a failure inside the engine
        console.print(f"[red]FAILED[/red]: {plain(type(exc).__name__)}: {plain(str(exc))}")
        raise typer.Exit(EXIT_FAILED) from None
    t_sim = time.perf_counter() - t0
    console.print(
        f"simulated {len(result.runs)} schemes x {len(scenario.vessels)} vessels, "
        f"{options.n_steps} RK4 steps each, in {result.wall_time:.2f} s "
        f"(wall {t_sim:.2f} s incl. any compilation)"
    )
    for i in np.flatnonzero(result.diverged):
        console.print(f"[red]DIVERGED[/red] {plain(result.failure_message(i))}")

    # timeseries.nc is written (on a thread of its own) while the tables are
    # printed and the readings run; the other files when they are done
    stage = "open"
    try:
        with results_folder(result, folder, scenario, command="shoal run", lock=False) as extra:
            stage = "print"
            t_read = _print_results(scenario, spec, options, result, all_readings, wide)
            text = Path(path).read_bytes()
            extra.update(
                {
                    "command": "shoal run",
                    "scenario_file": str(path),
                    "scenario_file_sha256": hashlib.sha256(text).hexdigest(),
                    "overrides": {k: v for k, v in overrides.items() if v is not None},
                    "scenario_toml": dump_spec(spec),
                    "timings_s": {
                        "load_and_validate": t_load,
                        "simulate_wall": t_sim,
                        "kernel": result.wall_time,
                        "baseline_readings": t_read,
                    },
                }
            )
            stage = "write"
    except OutputTargetError as exc:  # the folder changed during the run
        raise _bad_input(str(exc)) from None
    except (OSError, RuntimeError) as exc:  # disk full, netCDF/HDF5 errors
        if stage == "print":  # not an error of the writing
            raise
        console.print(
            f"[red]FAILED[/red]: could not write {plain(str(folder))} ({plain(str(exc))}); "
            "nothing was written, an existing folder was left as it was"
        )
        raise typer.Exit(EXIT_FAILED) from None
    console.print(f"results written to [bold]{plain(str(folder))}[/bold]")
    if plot or report:
        from shoal.report.results import load_results

        res = load_results(folder)
        try:
            if plot and res.dataset is not None:
                from shoal.report.figures import plot_results

                files = plot_results(res)
                console.print(f"{len(files)} figures written to {plain(str(files[0].parent))}")
            if report:
                from shoal.report.html import write_report

                console.print(f"report written to {plain(str(write_report(res)))}")
        except (ValueError, OSError) as exc:
            raise _bad_input(str(exc)) from None
    if result.diverged.any():
        raise typer.Exit(EXIT_FAILED)


def _print_results(scenario, spec, options, result, all_readings: bool, wide: bool) -> float:
    """The tables of `shoal run` (comparison, per vessel, lost, reference, claims, readings);
    returns the time the baseline readings took (s)."""
    from shoal.report.metrics import metrics_records, reference_records

    paper_set = _is_paper_set(scenario)
    mt = metrics_records(result)  # records, not a DataFrame: `shoal run` needs no pandas
    for table in comparison_tables(mt, wide):
        console.print(table)
    console.print(vessel_table(mt))
    for line in lost_lines(mt):
        console.print(f"[red]LOST[/red] {plain(line)}")
    reference = scenario.reference
    if reference is not None:
        t3 = reference_records(mt, reference)
        for table in reference_tables(t3, reference, spec.baseline, wide):
            console.print(table)
        if reference.claims == "fu2021":
            from shoal.report.html import check_claims
            from shoal.scenario.definition import describe_scenario

            # the report's checks, on the same numbers: one definition, one rounding
            diverged = {
                r.label: result.failure_message(i)
                for i, r in enumerate(result.runs)
                if result.diverged[i]
            }
            prov = {"scenario": describe_scenario(scenario), "diverged": diverged}
            _print_claims(check_claims(mt, t3, prov))

    t_read = 0.0
    if all_readings and paper_set:
        t1 = time.perf_counter()
        _print_readings(scenario, spec.baseline, options, result)
        t_read = time.perf_counter() - t1
    return t_read


@app.command()
def validate(
    file: Annotated[str, typer.Argument(help="Scenario file, or a bundled scenario's name.")],
) -> None:
    """Check a scenario file without running it: exit 0 if valid, 2 with every problem if not."""
    spec, scenario, path = _load_spec(file)
    o = scenario.options
    console.print(
        f"[green]valid[/green]: {plain(str(path))}: scenario {plain(repr(scenario.name))}, "
        f"{len(scenario.vessels)} vessels, schemes "
        f"{plain(', '.join(s.name for s in scenario.schemes))}, "
        f"path {scenario.path.length:.1f} m in {len(scenario.path.segments)} segments, "
        f"t_end {o.t_end:g} s, {o.n_steps} steps of {o.dt:g} s"
    )


@app.command()
def scenarios() -> None:
    """List the bundled scenario files (run one with `shoal run NAME`)."""
    from shoal.scenario.bundled import bundled_scenarios
    from shoal.scenario.files import read_spec, resolve
    from shoal.scenario.schema import ScenarioFileError

    table = Table(title="Bundled scenarios")
    for col in ("name", "vessels", "schemes", "path", "t_end (s)", "description"):
        table.add_column(col)
    files = bundled_scenarios()
    for name, path in files.items():
        try:
            spec = read_spec(path)
            sc = resolve(spec, str(path))
        except ScenarioFileError as exc:
            table.add_row(plain(name), "-", "-", "-", "-", f"[red]invalid[/red]: {plain(exc)}")
            continue
        desc = spec.description if len(spec.description) <= 70 else spec.description[:67] + "..."
        table.add_row(
            plain(name), str(len(sc.vessels)), plain(", ".join(s.name for s in sc.schemes)),
            f"{sc.path.length:.0f} m, {len(sc.path.segments)} segments",
            f"{sc.options.t_end:.1f}", plain(desc[:90]),
        )  # fmt: skip
    console.print(table)
    if files:
        console.print(f"in {plain(str(next(iter(files.values())).parent))}")


@app.command()
def show(
    file: Annotated[
        str,
        typer.Argument(
            help="Scenario file, or a bundled scenario's name; or 'vessels' (the vessel "
            "library) or 'vessel NAME' (one parameter set).",
            show_default=False,
        ),
    ],
    name: Annotated[
        str | None,
        typer.Argument(help="With 'vessel': the parameter set's name.", show_default=False),
    ] = None,
    format: Annotated[
        str,
        typer.Option(
            "--format",
            help="toml: the file with every default filled in (re-readable); json: the "
            "scenario as resolved (every value, as in provenance.json).",
        ),
    ] = "toml",
) -> None:
    """Print a scenario with every default filled in, or the vessel library.

    `shoal show vessels`: the parameter sets side by side, differences marked, with sources.

    `shoal show vessel NAME`: one set with its provenance, notes and hull.

    A scenario file named vessels or vessel: give ./vessels.
    """
    if file in ("vessels", "vessel"):
        from shoal.cli.vessels import show_library, show_vessel

        if Path(file).exists():
            Console(stderr=True, width=console.width, emoji=False).print(
                f"note: showing the vessel library; for the file {file} here, give ./{file}"
            )

        if file == "vessels":
            if name is not None:
                raise _bad_input(
                    f"shoal show vessels takes no name (got {_echo(name)}); for one set: "
                    "shoal show vessel NAME"
                )
            show_library(console)
            return
        if name is None:
            raise _bad_input("shoal show vessel needs a name: shoal show vessel NAME (names: "
                             "shoal show vessels)")  # fmt: skip
        try:
            show_vessel(console, name)
        except ValueError as exc:
            raise _bad_input(str(exc)) from None
        return
    if name is not None:
        raise _bad_input(
            f"shoal show takes one scenario; got a second argument {_echo(name)} (a vessel "
            "parameter set: shoal show vessel NAME)"
        )
    from shoal.report.results import _jsonable
    from shoal.scenario.definition import describe_scenario
    from shoal.scenario.toml import dump_spec

    if format not in ("toml", "json"):
        raise _bad_input(f"--format must be toml or json, got {_echo(format)}")
    spec, scenario, path = _load_spec(file)
    if format == "toml":
        typer.echo(f"# {path}, every default filled in (shoal show)\n" + dump_spec(spec))
    else:
        typer.echo(json.dumps(_jsonable(describe_scenario(scenario)), indent=1))


@contextlib.contextmanager
def _reading(results: Path):
    """Hold a shared lock on a results folder while writing into or from it, so that
    a `shoal run` replacing it at the same moment is refused (and we are, during one)."""
    from shoal.safety import FolderBusyError, folder_lock

    with contextlib.ExitStack() as held:
        try:
            held.enter_context(folder_lock(results, shared=True))
        except FolderBusyError as exc:
            raise _bad_input(str(exc)) from None
        except OSError:
            pass  # a read-only place: nothing can replace the folder there either
        yield


def _load_results(folder: Path):
    from shoal.report.results import ResultsError, load_results

    try:
        return load_results(folder)
    except ResultsError as exc:
        raise _bad_input(str(exc)) from None


@app.command("plot")
def plot_cmd(
    results: Annotated[Path, typer.Argument(help="A results folder written by `shoal run`.")],
    format: Annotated[
        str, typer.Option("--format", help="png, svg or pdf; several comma-separated.")
    ] = "png",
    dpi: Annotated[int, typer.Option(help="Resolution of raster figures.")] = 120,
    scheme: Annotated[
        str | None, typer.Option(help="Scheme of Figs. 4 and 9-15 (default: SC-ESO).")
    ] = None,
    output: Annotated[
        Path | None,
        typer.Option(
            help="Folder for the figures (default: RESULTS/figures); an existing one is "
            "replaced only if shoal wrote it."
        ),
    ] = None,
    formation_every: Annotated[
        float, typer.Option(help="Draw the formation every this many seconds (Fig. 4).")
    ] = 25.0,
) -> None:
    """Write the paper's Figures 4-15 for a results folder."""
    from shoal.report.figures import plot_results

    res = _load_results(results)
    formats = [f.strip() for f in format.split(",") if f.strip()]
    try:
        with _reading(results):
            files = plot_results(res, output, formats, dpi, scheme, formation_every)
    except ValueError as exc:
        raise _bad_input(str(exc)) from None
    for msg in res.diverged().values():
        console.print(f"[red]DIVERGED[/red] (not plotted) {plain(msg)}")
    for f in files:
        console.print(plain(str(f)))


@app.command("report")
def report_cmd(
    results: Annotated[Path, typer.Argument(help="A results folder written by `shoal run`.")],
    output: Annotated[
        Path | None,
        typer.Option(
            help="The HTML file (default: RESULTS/report.html); an existing file is "
            "replaced only if shoal wrote it."
        ),
    ] = None,
    scheme: Annotated[
        str | None, typer.Option(help="Scheme of Figs. 4 and 9-15 (default: SC-ESO).")
    ] = None,
) -> None:
    """Write one self-contained HTML report: tables, claim checks, figures, provenance."""
    from shoal.report.html import claim_checks, write_report

    res = _load_results(results)
    try:
        with _reading(results):
            path = write_report(res, output, scheme)
    except ValueError as exc:
        raise _bad_input(str(exc)) from None
    for c in claim_checks(res, scheme):  # the scheme of the report, not always SC-ESO
        mark = {True: "[green]PASS[/green]", False: "[red]FAIL[/red]", None: "n/a "}[c.passed]
        console.print(f"{mark} {plain(c.claim)}: {plain(c.measured)}")
    console.print(f"report written to [bold]{plain(str(path))}[/bold]")


@app.command("animate")
def animate_cmd(
    results: Annotated[Path, typer.Argument(help="A results folder written by `shoal run`.")],
    scheme: Annotated[str | None, typer.Option(help="Scheme to animate (default: SC-ESO).")] = None,
    format: Annotated[
        str, typer.Option("--format", help="auto (GIF, and MP4 if ffmpeg exists), gif or mp4.")
    ] = "auto",
    fps: Annotated[int, typer.Option(help="Frames per second.")] = 15,
    frames: Annotated[int, typer.Option(help="Number of frames.")] = 150,
    dpi: Annotated[int, typer.Option(help="Resolution.")] = 80,
    output: Annotated[
        Path | None,
        typer.Option(
            help="Folder for the files (default: RESULTS); existing animation files are "
            "replaced only if shoal wrote them."
        ),
    ] = None,
) -> None:
    """Animate the formation along the path: hull shapes with heading (GIF, MP4 with ffmpeg)."""
    from shoal.report.animation import animate_results

    res = _load_results(results)
    try:
        with _reading(results):
            files = animate_results(res, output, scheme, format, fps, frames, dpi)
    except ValueError as exc:
        raise _bad_input(str(exc)) from None
    for f in files:
        console.print(plain(str(f)))


# ---------------------------------------------------------------------------
# Printing
# ---------------------------------------------------------------------------


def _print_claims(checks) -> None:
    table = Table(title="Checks of the paper's claims (the same as in the report)")
    for col in ("result", "claim", "measured"):
        table.add_column(col)
    for c in checks:
        mark = {True: "[green]PASS[/green]", False: "[red]FAIL[/red]", None: "n/a"}[c.passed]
        table.add_row(mark, plain(c.claim), plain(c.measured))
    console.print(table)


def _print_readings(scenario, chosen: str, options, main=None) -> None:
    """The table of the three baseline readings; ``main``: the scenario's own runs, done."""
    from dataclasses import replace

    from shoal.report.metrics import metrics_records
    from shoal.scenario.definition import BaselineReading, paper_schemes

    by_name = {s.name: s for s in scenario.schemes}
    sc = by_name["SC-ESO"]
    hgo_gain = by_name["HGO"].observer.gain
    schemes, labels = [], []
    for reading in BaselineReading:
        for s in paper_schemes(reading, sc.observer, hgo_gain, sc.controller)[1:]:
            schemes.append(s)
            labels.append((reading.value, s.name))
    schemes.append(sc)
    labels.append(("all", "SC-ESO"))
    # A scheme equal to one of the scenario's own (the chosen reading's, and SC-ESO)
    # has run already, on the same scenario: its metrics are those rows. The engine's
    # accumulators do not depend on the record interval (tests/test_run_speed.py
    # checks the table against fresh runs), so this saves 4 of the 10 runs here.
    own = list(scenario.schemes) if main is not None else []
    done = {i: own.index(s) for i, s in enumerate(schemes) if s in own}
    todo = [i for i in range(len(schemes)) if i not in done]
    res = None
    if todo:
        runs = [scenario.run_for(schemes[i]) for i in todo]
        res = _simulate(runs, replace(options, record_interval=0), "baseline readings")
    main_mt = metrics_records(main) if done else []
    new_mt = metrics_records(res) if res is not None else []

    def rows_and_diverged(i):
        if i in done:
            k = done[i]
            return [r for r in main_mt if r["run"] == k], bool(main.diverged[k])
        j = todo.index(i)
        return [r for r in new_mt if r["run"] == j], bool(res.diverged[j])

    vessels = "/".join(str(k + 1) for k in range(len(scenario.vessels)))
    # (the readings are documented in docs/reading-of-the-paper.md#baselines)
    table = Table(title=f"Baseline readings: IAE of y_e and x_e, vessels {vessels}")
    for col in ("reading", "scheme", "IAE y_e", "IAE x_e", "saturated (sway)", "diverged"):
        table.add_column(col, overflow="fold")
    for i, (reading, name) in enumerate(labels):
        rows, diverged = rows_and_diverged(i)
        table.add_row(
            plain(reading + (" (shown above)" if reading == chosen else "")),
            plain(name),
            "/".join(_fmt(r["iae_y"]) for r in rows),
            "/".join(_fmt(r["iae_x"]) for r in rows),
            "/".join(saturated_text(r["saturated_fraction_v"]) for r in rows),
            "yes" if diverged else "no",
        )
    console.print(table)


__import__("shoal.cli.sweep", fromlist=["register"]).register(app)  # sweep, summarize (issue 4)
__import__("shoal.cli.serve", fromlist=["register"]).register(app)  # serve (issue 12)
__import__("shoal.cli.tune", fromlist=["register"]).register(app)  # tune (issue 12)


if __name__ == "__main__":  # pragma: no cover
    app()
