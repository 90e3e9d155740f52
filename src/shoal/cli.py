"""The ``shoal`` command line.

``shoal run`` runs the paper's scenario (Fu et al. 2021, Section 4): the four
schemes, Table 3 beside the paper's, the checks of the paper's claims, and the
results written to a folder. Exit codes: 0 done, 1 a run diverged or failed,
2 bad input.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

app = typer.Typer(
    help="shoal: simulate, compare and tune formation controllers for fleets of USVs.",
    no_args_is_help=True,
    add_completion=False,
)
console = Console(width=None if Console().is_terminal else 200)


def _floats(text: str, n: int, name: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise typer.BadParameter(
            f"{name} must be {n} comma-separated numbers, got {text!r}"
        ) from None
    if len(values) != n:
        raise typer.BadParameter(f"{name} must be {n} comma-separated numbers, got {text!r}")
    return values


@app.callback()
def main() -> None:
    """shoal: simulate, compare and tune formation controllers for fleets of USVs."""


@app.command()
def run(
    output: Annotated[Path, typer.Option(help="Results folder (replaced if present).")] = Path(
        "shoal-results/paper"
    ),
    baseline: Annotated[
        str,
        typer.Option(help="Baseline reading for ESO/HGO/none: literal, hard-clip, observer-only."),
    ] = "literal",
    eso_gains: Annotated[
        str,
        typer.Option(help="ESO gains: 'bandwidth', 'printed' (0.9,3,8.9) or 'l1,l2,l3'."),
    ] = "bandwidth",
    eso_bandwidth: Annotated[float, typer.Option(help="w0 of the bandwidth gains (rad/s).")] = 3.0,
    tau_max: Annotated[
        str, typer.Option(help="Actuator limits 'tau_u,tau_v,tau_r' (N, N, N m).")
    ] = "10,10,5",
    hgo_gain: Annotated[float, typer.Option(help="HGO gain Y (1/s).")] = 3.0,
    plant_scale: Annotated[float, typer.Option(help="Plant = scale x Table 1.")] = 1.05,
    cbar: Annotated[str, typer.Option(help="Cbar reading: kinematic or full.")] = "kinematic",
    dt: Annotated[float, typer.Option(help="RK4 step (s).")] = 0.01,
    t_end: Annotated[float, typer.Option(help="Final time (s).")] = 100 * math.pi,
    record_interval: Annotated[float, typer.Option(help="Record every (s); 0: none.")] = 0.05,
    all_readings: Annotated[
        bool, typer.Option(help="Also run and summarize all three baseline readings.")
    ] = True,
    threads: Annotated[int | None, typer.Option(help="Worker threads (default all).")] = None,
) -> None:
    """Run the paper's scenario: four schemes, Table 3 beside the paper's, claim checks."""
    from .metrics import metrics_table, table3
    from .output import write_results
    from .scenarios import BaselineReading, paper_scenario, run_scenario
    from .simulation import SimulationOptions

    try:
        named = eso_gains in ("bandwidth", "printed")
        gains = eso_gains if named else _floats(eso_gains, 3, "--eso-gains")
        options = SimulationOptions(
            dt=dt, t_end=t_end, record_interval=record_interval, threads=threads
        )
        readings = [BaselineReading(baseline)]
        scenario = paper_scenario(
            baseline=readings[0],
            eso_gains=gains,
            eso_bandwidth=eso_bandwidth,
            tau_max=_floats(tau_max, 3, "--tau-max"),
            hgo_gain=hgo_gain,
            plant_scale=plant_scale,
            cbar=cbar,
            options=options,
        )
    except (ValueError, KeyError, typer.BadParameter) as exc:
        console.print(f"[red]bad input:[/red] {exc}")
        raise typer.Exit(2) from None

    t0 = time.perf_counter()
    result = run_scenario(scenario)
    console.print(
        f"simulated {len(result.runs)} schemes x {len(scenario.vessels)} vessels, "
        f"{options.n_steps} RK4 steps each, in {result.wall_time:.2f} s "
        f"(wall {time.perf_counter() - t0:.2f} s incl. any compilation)"
    )
    for i in np.flatnonzero(result.diverged):
        console.print(f"[red]DIVERGED[/red] {result.failure_message(i)}")

    t3 = table3(result)
    _print_table3(t3, readings[0].value)
    mt = metrics_table(result)
    _print_checks(mt, result)

    if all_readings:
        _print_readings(scenario, baseline, options)

    folder = write_results(result, output, scenario, extra={"command": "shoal run"})
    console.print(f"results written to [bold]{folder}[/bold]")
    if result.diverged.any():
        raise typer.Exit(1)


def _fmt(v: float) -> str:
    if not np.isfinite(v):
        return "-"
    return f"{v:.4g}"


def _pct(v: float) -> str:
    return f"{100 * v:.0f}%" if np.isfinite(v) else "-"


def _print_table3(t3, reading: str) -> None:
    table = Table(title=f"Table 3: ours / paper (baseline reading: {reading})")
    table.add_column("error")
    table.add_column("method")
    for s in ("SC-ESO", "ESO", "HGO", "none"):
        table.add_column(s, justify="right")
    table.add_column("SC-ESO vs paper", justify="right")
    table.add_column("ordering ours | paper")
    schemes = ("SC-ESO", "ESO", "HGO", "none")
    for _, values in t3.iterrows():
        rel = values["SC-ESO vs paper"]
        table.add_row(
            values["error"],
            values["method"],
            *[f"{_fmt(values[s])} / {_fmt(values['paper ' + s])}" for s in schemes],
            f"{rel:+.1%}" if np.isfinite(rel) else "-",
            f"{values['ours order']} | {values['paper order']}",
        )
    console.print(table)
    best = int(t3["SC-ESO best"].sum())
    console.print(f"SC-ESO lowest in {best} of {len(t3)} rows (paper: 16 of 18).")


def _print_checks(mt, result) -> None:
    table = Table(title="Checks of the paper's claims (READING.md item 12)")
    for col in ("scheme", "vessel", "peak |tau| u/v/r (limit)", "saturated %", "t formation (s)",
                "min dist (m)", "est. err < 0.02 N after 100 s"):  # fmt: skip
        table.add_column(col)
    for row in mt.itertuples(index=False):
        r = row._asdict()
        peak = "/".join(_fmt(r[f"peak_tau_{c}"]) for c in "uvr")
        lim = "/".join(_fmt(r[f"tau_max_{c}"]) for c in "uvr")
        sat = "/".join(f"{100 * r[f'saturated_fraction_{c}']:.0f}" for c in "uvr")
        table.add_row(
            r["scheme"], str(r["vessel"]), f"{peak} ({lim})", sat,
            _fmt(r["time_to_formation"]), _fmt(r["min_distance"]),
            _pct(r["est_fraction_below_after"]),
        )  # fmt: skip
    console.print(table)
    tau = result.channel("tau")
    limits = np.stack([r.tau_max for r in result.runs])[:, None]
    over = np.nanmax(np.abs(tau) - limits) if tau.size else np.nan
    console.print(
        "applied forces within the limits: "
        + ("[green]yes[/green]" if not (over > 1e-12) else f"[red]no[/red] (by {over:.3g})")
    )


def _print_readings(scenario, chosen: str, options) -> None:
    from dataclasses import replace

    from .metrics import metrics_table
    from .scenarios import BaselineReading, paper_schemes
    from .simulation import simulate

    sc = scenario.schemes[0]
    runs, labels = [], []
    for reading in BaselineReading:
        hgo_gain = scenario.schemes[2].observer.gain
        schemes = paper_schemes(reading, sc.observer, hgo_gain, sc.controller)
        for s in schemes[1:]:
            runs.append(scenario.run_for(s))
            labels.append((reading.value, s.name))
    runs.append(scenario.run_for(scenario.schemes[0]))
    labels.append(("all", "SC-ESO"))
    res = simulate(runs, replace(options, record_interval=0))
    mt = metrics_table(res)
    table = Table(title="Baseline readings (READING.md item 7): IAE of y_e and x_e, vessels 1/2/3")
    for col in ("reading", "scheme", "IAE y_e", "IAE x_e", "saturated % (sway)", "diverged"):
        table.add_column(col)
    for i, (reading, name) in enumerate(labels):
        rows = mt[mt["run"] == i]
        table.add_row(
            reading + (" (shown above)" if reading == chosen else ""),
            name,
            "/".join(_fmt(v) for v in rows["iae_y"]),
            "/".join(_fmt(v) for v in rows["iae_x"]),
            "/".join(f"{100 * v:.0f}" for v in rows["saturated_fraction_v"]),
            "yes" if res.diverged[i] else "no",
        )
    console.print(table)


if __name__ == "__main__":  # pragma: no cover
    app()
