"""Results as xarray Datasets and files: netCDF time series, CSV/JSON metrics, provenance.

:func:`to_dataset` gives the recorded channels with dimensions
(scheme, time, vessel, dof) and units as attributes; :func:`write_results`
writes a results folder atomically (to a temporary folder, renamed at the
end), so a run that fails leaves nothing that looks complete, and replaces
only a folder shoal wrote (:mod:`shoal.safety`).

:func:`write_results` needs neither xarray nor pandas (their imports cost
``shoal run`` about a second, dask included, which xarray loads): it writes
the netCDF file with netCDF4 itself, the same calls in the same order as
xarray's ``to_netcdf``, so the file is the same byte for byte, and the CSV
files as pandas' ``to_csv`` writes them (``tests/test_run_speed.py`` checks both).
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import json
import os
import platform
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from shoal import safety
from shoal.engine.options import CHANNELS, NETWORK_CHANNELS, WORLD_CHANNELS
from shoal.engine.simulation import BatchResult
from shoal.report.metrics import FU2021, metrics_records, reference_records

if TYPE_CHECKING:
    import pandas as pd
    import xarray as xr

__all__ = [
    "to_dataset",
    "write_results",
    "results_folder",
    "write_netcdf",
    "write_csv",
    "markdown_table",
    "provenance",
    "load_results",
    "Results",
    "ResultsError",
    "atomic_folder",
]

_EARTH = ("x", "y", "psi")
_BODY = ("u", "v", "r")
_FRAME = {
    "eta": _EARTH, "nu": _BODY, "eta_d": _EARTH, "eta_e": _EARTH, "v_e": _EARTH,
    "tau_c": _BODY, "tau": _BODY, "theta": _EARTH, "theta_hat": _EARTH,
    "tau_current": _BODY, "tau_wind": _BODY, "tau_wave": _BODY, "tau_drift": _BODY,
    "eta_m": _EARTH, "eta_dot_m": _EARTH,
    "eta_r": _EARTH, "tau_avoid": _BODY,
}  # fmt: skip
_OWN_DOF = {
    "messages": ("dof_messages", ("sent", "received", "lost")),
    "clearance": ("dof_clearance", ("vessel", "obstacle", "message_age")),
}
"""The network channels whose three components are neither earth nor body axes: their
own dimension and its labels (:data:`shoal.engine.options.NETWORK_CHANNELS`)."""
LAW_NAMES = {"VirtualLeader": "virtual leader", "LeaderFollower": "leader-follower",
             "Consensus": "consensus"}  # fmt: skip
"""The formation laws' names in ``timeseries.nc`` (variable ``formation_law``)."""

_COMPRESSION = {"zlib": True, "complevel": 4}
"""How the recorded channels are compressed in timeseries.nc (the other variables are not)."""


def _layout(result: BatchResult):
    """The time series as (global attributes, variables, coordinates).

    Each variable and coordinate is (name, dims, values, attrs), in the order
    of the file. One description for :func:`to_dataset` and
    :func:`write_netcdf`, so the Dataset and the file cannot drift apart.
    """
    labels = [r.label for r in result.runs]
    if len(set(labels)) != len(labels):
        labels = [f"{r.label}#{i}" for i, r in enumerate(result.runs)]
    n_v = result.records.shape[2]
    coords = [
        ("scheme", ("scheme",), np.array(labels, dtype=object), {}),
        ("time", ("time",), result.time, {"units": "s", "long_name": "time"}),
        ("vessel", ("vessel",), np.arange(1, n_v + 1), {}),
        ("dof_earth", ("dof_earth",), np.array(_EARTH, dtype=object), {}),
        ("dof_body", ("dof_body",), np.array(_BODY, dtype=object), {}),
    ]
    data = []
    for name, (off, meaning, units) in result.channels.items():
        if name in _OWN_DOF:
            dof, labels = _OWN_DOF[name]
            if not any(c[0] == dof for c in coords):  # only where the channel is recorded
                coords.append((dof, (dof,), np.array(labels, dtype=object), {}))
        else:
            dof = "dof_earth" if _FRAME[name] == _EARTH else "dof_body"
        data.append(
            (
                name,
                ("scheme", "time", "vessel", dof),
                result.records[..., off : off + 3],
                {"long_name": meaning, "units": units},
            )
        )
    for name, side, limits in (
        ("tau_max", "upper", [r.tau_max for r in result.runs]),
        ("tau_min", "lower", [r.tau_min for r in result.runs]),
    ):
        data.append(
            (
                name,
                ("scheme", "vessel", "dof_body"),
                np.stack([_pad(a, n_v) for a in limits]),
                {"long_name": f"{side} actuator limits", "units": "N, N, N m"},
            )
        )
    data.append(
        (
            "diverged",
            ("scheme",),
            result.diverged.astype(np.int8),
            {"long_name": "1 if the run diverged"},
        )
    )
    if any(r.cooperative for r in result.runs):
        # only then: the paper's file stays as it was, byte for byte
        more, more_coords = _cooperation_layout(result.runs, n_v)
        data += more
        coords += more_coords
    attrs = {
        "title": "shoal formation-control simulation",
        "dt_s": result.options.dt,
        "t_end_s": result.options.t_end,
        "integrator": "classical RK4, fixed step",
    }
    return attrs, data, coords


def _topology(law) -> str:
    """The name of a Consensus law's topology (:meth:`Graph.named` with the graph's pinned
    vessels), or "custom"; "" for the other laws."""
    from shoal.guidance.graph import TOPOLOGIES, Graph

    if type(law).__name__ != "Consensus":
        return ""
    g = law.graph
    pins = [i for i in range(g.n) if g.pin(i) > 0]
    for name in TOPOLOGIES:
        # the edges as sets: the same graph whatever order they were listed in
        if set(Graph.named(name, g.n, pins).edges) == set(g.edges):
            return name
    return "custom"


def _cooperation_layout(runs, n_v: int) -> tuple[list, list]:
    """The variables that say how each run's fleet cooperates, for the figures of
    :mod:`shoal.report.network_figures`: the formation law and its graph, the network's
    message rate and the avoidance's radii and obstacles (NaN or "" where a run has none).
    """
    from shoal.guidance.formation import VirtualLeader

    n_r = len(runs)
    slots = np.full((n_r, n_v, 3), np.nan)
    pin = np.full((n_r, n_v), np.nan)
    weight = np.full((n_r, n_v, n_v), np.nan)
    law, topology, network, words = [], [], [], []
    rate = np.full(n_r, np.nan)
    radii = {k: np.full(n_r, np.nan) for k in ("safety", "detection", "collision")}
    n_obs = max((len(r.avoidance.obstacles) for r in runs if r.avoidance), default=0)
    obstacles = np.full((n_r, n_obs, 3), np.nan)
    for k, run in enumerate(runs):
        links = run.reference_links()
        n = run.n_vessels
        slots[k, :n] = links.slots
        pin[k, :n] = links.pin
        weight[k, :n, :n] = links.graph().adjacency()
        form = run.formation or VirtualLeader()
        law.append(LAW_NAMES[type(form).__name__])
        topology.append(_topology(form))
        said = form.summary(numbering=1)  # the owner's words, vessels numbered from 1
        if getattr(form, "share", "state") != "state":
            said += f"; messages carry the sender's {form.share}"
        words.append(said)
        if run.network is not None:
            network.append(run.network.summary())
            rate[k] = np.nan if run.network.rate is None else run.network.rate
        else:
            # the ideal links: every message at every step, at once, intact
            network.append("every step, no delay, no loss" if form.communicates else "")
        if run.avoidance is not None:
            a = run.avoidance
            radii["safety"][k] = a.safety_radius
            radii["detection"][k] = a.detection_radius
            radii["collision"][k] = a.collision
            for j, o in enumerate(a.obstacles):
                obstacles[k, j] = (o.x, o.y, o.radius)
    text = {"dtype": object}
    data = [
        ("formation_law", ("scheme",), np.array(law, **text),
         {"long_name": "formation law: virtual leader, leader-follower or consensus"}),
        ("topology", ("scheme",), np.array(topology, **text),
         {"long_name": "a consensus graph's named topology (chain, ring, star, complete) "
                       "or custom"}),
        ("formation", ("scheme",), np.array(words, **text),
         {"long_name": "the formation law in words, vessels numbered from 1"}),
        ("slots", ("scheme", "vessel", "dof_earth"), slots,
         {"long_name": "ideal formation slots eps_i in the virtual leader's frame",
          "units": "m, m, rad"}),
        ("pin", ("scheme", "vessel"), pin,
         {"long_name": "b_i: weight of the vessel's link from the virtual leader (0: none)"}),
        ("link_weight", ("scheme", "vessel", "sender"), weight,
         {"long_name": "a_ij: weight with which vessel i hears sender j (0: no link)"}),
        ("network", ("scheme",), np.array(network, **text),
         {"long_name": "the links' rate, delay, loss and trigger"}),
        ("message_rate", ("scheme",), rate,
         {"long_name": "messages per second each vessel sends (NaN: every step)",
          "units": "Hz"}),
        ("safety_radius", ("scheme",), radii["safety"],
         {"long_name": "collision avoidance's safety radius r (NaN: no avoidance)",
          "units": "m"}),
        ("detection_radius", ("scheme",), radii["detection"],
         {"long_name": "collision avoidance's detection radius R", "units": "m"}),
        ("collision_distance", ("scheme",), radii["collision"],
         {"long_name": "distance below which it counts as a collision", "units": "m"}),
    ]  # fmt: skip
    coords = [("sender", ("sender",), np.arange(1, n_v + 1), {})]
    if n_obs:
        data.append(
            ("obstacles", ("scheme", "obstacle", "dof_obstacle"), obstacles,
             {"long_name": "static circular obstacles: centre x, y (earth frame) and radius",
              "units": "m, m, m"})
        )  # fmt: skip
        coords.append(("obstacle", ("obstacle",), np.arange(1, n_obs + 1), {}))
        coords.append(
            ("dof_obstacle", ("dof_obstacle",), np.array(("x", "y", "radius"), dtype=object), {})
        )
    return data, coords


def to_dataset(result: BatchResult) -> xr.Dataset:
    """The recorded time series as an xarray Dataset.

    Dimensions: ``scheme`` (run label), ``time`` (s), ``vessel`` (1-based),
    ``dof_earth`` (x, y, psi) or ``dof_body`` (u, v, r). Each variable's
    ``units`` attribute lists the units per component.
    """
    import xarray as xr

    attrs, data, coords = _layout(result)
    # text coordinates, given as lists
    as_list = {
        "scheme",
        "dof_earth",
        "dof_body",
        "dof_obstacle",
        *(d for d, _ in _OWN_DOF.values()),
    }
    ds = xr.Dataset(
        {name: (dims, values, a) for name, dims, values, a in data},
        coords={
            name: list(values) if name in as_list else (dims, values, a) if a else values
            for name, dims, values, a in coords
        },
    )
    ds.attrs.update(attrs)
    return ds


_HDF5 = threading.Lock()  # one netCDF writer at a time in the process (netCDF-C: not thread-safe)


def write_netcdf(result: BatchResult, path: str | os.PathLike) -> None:
    """Write :func:`to_dataset` of ``result`` to ``path`` as netCDF-4, with netCDF4 itself.

    The same file, byte for byte, as ``to_dataset(result).to_netcdf(path,
    engine="netcdf4", encoding=...)`` with zlib level 4 on the channels: the
    same calls in the same order as xarray makes (global attributes, the
    dimensions in order of first use, then each variable created, given its
    attributes and written; floats with a NaN fill value, text as
    variable-length strings), without importing xarray (and dask). One such
    writer at a time in this process (a lock).
    """
    attrs, data, coords = _layout(result)
    variables = data + coords
    sizes = {}
    for _, dims, values, _ in variables:
        for dim, n in zip(dims, np.shape(values), strict=True):
            sizes.setdefault(dim, n)
    with _HDF5:
        _write_netcdf(path, attrs, sizes, variables)


def _write_netcdf(path, attrs: dict, sizes: dict, variables: list) -> None:
    import netCDF4

    nc = netCDF4.Dataset(path, mode="w", format="NETCDF4", clobber=True)
    try:
        for key, value in attrs.items():
            nc.setncattr(key, value)
        for dim, n in sizes.items():
            nc.createDimension(dim, n)
        for name, dims, values, a in variables:
            values = np.asarray(values)
            text = values.dtype == object
            compress = name in CHANNELS or name in WORLD_CHANNELS or name in NETWORK_CHANNELS
            var = nc.createVariable(
                name,
                str if text else values.dtype,
                dims,
                zlib=compress,
                complevel=_COMPRESSION["complevel"],
                shuffle=True,
                fletcher32=False,
                contiguous=False,
                chunksizes=None,
                endian="native",
                least_significant_digit=None,
                fill_value=np.nan if values.dtype.kind == "f" else None,
            )
            var.setncatts(a)
            var.set_auto_maskandscale(False)
            var.set_auto_chartostring(False)
            var[...] = values
    finally:
        nc.close()


def _csv_text(value) -> str:
    # As pandas' to_csv writes a cell: NaN empty, floats as NumPy prints them.
    if isinstance(value, bool | np.bool_ | str):
        return str(value)
    if isinstance(value, float | np.floating):
        return "" if value != value else str(np.float64(value))
    return str(value)


def write_csv(path: str | os.PathLike, rows: list[dict]) -> None:
    """Write ``rows`` (dicts, as :func:`shoal.report.metrics.metrics_records`) as CSV.

    The same bytes as ``pandas.DataFrame(rows).to_csv(path, index=False)``
    for rows of text, booleans, integers and floats (NaN as an empty cell),
    without importing pandas: one column per key in order of first
    appearance, the csv module with pandas' dialect.
    """
    columns = list(dict.fromkeys(k for row in rows for k in row))
    with open(path, "w", newline="", encoding="utf-8") as f:
        out = csv.writer(f, lineterminator="\n", quoting=csv.QUOTE_MINIMAL)
        out.writerow(columns)  # (no rows: an empty line, as pandas writes)
        for row in rows:
            out.writerow(["" if k not in row else _csv_text(row[k]) for k in columns])


def markdown_table(df) -> str:
    """A pandas DataFrame, or a list of dicts, as a GitHub Markdown table (numbers to 4
    significant digits)."""

    def fmt(v):
        if isinstance(v, bool | np.bool_):
            return "yes" if v else "no"
        if isinstance(v, float | np.floating):
            if not np.isfinite(v):
                return "-"
            return f"{v:.4g}"
        return str(v)

    if isinstance(df, list):
        columns = list(dict.fromkeys(k for row in df for k in row))
        rows = [[row.get(k, np.nan) for k in columns] for row in df]
    else:
        columns, rows = list(df.columns), df.itertuples(index=False)
    lines = ["| " + " | ".join(map(str, columns)) + " |"]
    lines.append("|" + "|".join("---" for _ in columns) + "|")
    for row in rows:
        lines.append("| " + " | ".join(fmt(v) for v in row) + " |")
    return "\n".join(lines) + "\n"


def _pad(a: np.ndarray, n: int) -> np.ndarray:
    out = np.full((n, 3), np.nan)
    out[: len(a)] = a
    return out


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.floating | float):
        f = float(obj)
        return f if np.isfinite(f) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def _randomness(result: BatchResult) -> dict:
    """The seed of the runs' random parts (the conditions'), and what they are."""
    seeds = sorted({r.conditions.seed for r in result.runs if r.conditions is not None})
    if not seeds:
        return {
            "seed": None,
            "randomness": "none: the engine is deterministic and draws no random numbers",
        }
    return {
        "seed": seeds[0] if len(seeds) == 1 else seeds,
        "randomness": (
            "the conditions' seed fixes every random part: the current's and wind's series and "
            "the wave components per run, the sensor noise per vessel (counter-based, "
            "independent of threads); the same seed gives the same numbers"
        ),
    }


def provenance(result: BatchResult, scenario=None, extra: dict | None = None) -> dict:
    """What produced these numbers: versions, scenario as resolved and its hash, timings."""
    from shoal import __version__
    from shoal.scenario.definition import describe_scenario

    resolved = describe_scenario(scenario) if scenario is not None else None
    text = json.dumps(_jsonable(resolved), sort_keys=True)
    rec = {
        "shoal_version": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": __import__("numba").__version__,
        "machine": platform.machine(),
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "scenario": resolved,
        "scenario_sha256": hashlib.sha256(text.encode()).hexdigest(),
        **_randomness(result),
        "threads": __import__("numba").get_num_threads(),
        "runs": [r.label for r in result.runs],
        "kernel_wall_time_s": result.wall_time,
        "diverged": {
            r.label: result.failure_message(i)
            for i, r in enumerate(result.runs)
            if result.diverged[i]
        },
    }
    rec.update(extra or {})
    return _jsonable(rec)


class ResultsError(ValueError):
    """A folder that is not a complete shoal results folder."""


@dataclass
class Results:
    """A results folder read back: what :func:`write_results` wrote.

    Attributes:
        folder: the folder.
        dataset: the time series (``timeseries.nc``), or None if nothing was recorded.
        metrics: ``metrics.csv`` as a DataFrame.
        table3: ``table3.csv`` (the reference table) as a DataFrame, or None (no reference).
        provenance: ``provenance.json``.
    """

    folder: Path
    dataset: xr.Dataset | None
    metrics: pd.DataFrame
    table3: pd.DataFrame | None
    provenance: dict

    @property
    def schemes(self) -> list[str]:
        """Run labels in order."""
        return list(dict.fromkeys(self.metrics["scheme"]))

    @property
    def name(self) -> str:
        scenario = self.provenance.get("scenario") or {}
        return scenario.get("name") or self.folder.name

    def diverged(self) -> dict[str, str]:
        """Label -> divergence message, for every run that diverged."""
        return dict(self.provenance.get("diverged") or {})


def load_results(folder: str | os.PathLike) -> Results:
    """Read a results folder written by :func:`write_results` (``shoal run``)."""
    import pandas as pd
    import xarray as xr

    folder = Path(folder)
    if not folder.is_dir():
        raise ResultsError(f"{folder}: no such results folder")
    missing = [f for f in ("metrics.csv", "provenance.json") if not (folder / f).is_file()]
    if missing:
        raise ResultsError(
            f"{folder}: not a shoal results folder (missing {', '.join(missing)}); "
            "expected the output of `shoal run`"
        )
    # Never serve a result that cannot be verified: every file read is checked
    # against the SHA-256 that shoal recorded in the folder's marker.
    names = [
        f for f in ("provenance.json", "metrics.csv", "table3.csv", "timeseries.nc")
        if (folder / f).is_file()
    ]  # fmt: skip
    why = safety.verify_files(folder, names)
    if why is not None:
        raise ResultsError(
            f"{folder}: refused, {why}; run `shoal run` again to write this folder anew"
        )
    try:
        prov = json.loads((folder / "provenance.json").read_text())
        metrics = pd.read_csv(folder / "metrics.csv")
        t3 = pd.read_csv(folder / "table3.csv") if (folder / "table3.csv").is_file() else None
        nc = folder / "timeseries.nc"
        ds = xr.load_dataset(nc, engine="netcdf4") if nc.is_file() else None
    except (OSError, ValueError) as exc:
        raise ResultsError(f"{folder}: cannot read the results ({exc})") from None
    return Results(folder, ds, metrics, t3, prov)


@contextlib.contextmanager
def atomic_folder(
    folder: str | os.PathLike,
    kind: str = "results",
    command: str = "shoal run",
    *,
    option: str = "--output",
    lock: bool = True,
):
    """Yield a temporary sibling of ``folder`` that becomes ``folder`` whole on success.

    See :func:`shoal.safety.atomic_folder`: the target is checked first, the
    marker written, and an existing ``folder`` replaced only if shoal wrote it
    (a marker of the same ``kind``).
    """
    with safety.atomic_folder(folder, kind, command, option=option, lock=lock) as tmp:
        yield tmp


def write_results(
    result: BatchResult,
    folder: str | os.PathLike,
    scenario=None,
    extra: dict | None = None,
    *,
    lock: bool = True,
) -> Path:
    """Write ``timeseries.nc``, ``metrics.csv``, ``metrics.json``, ``table3.md`` and
    ``table3.csv`` (the scenario's reference table, when it declares one; without a
    scenario, the paper's Table 3 when its four schemes ran), ``provenance.json`` and shoal's marker
    (:data:`shoal.safety.MARKER`) into ``folder``.

    Everything goes to a temporary sibling folder first and is renamed into
    place at the end. An existing ``folder`` is replaced only if shoal wrote it
    (it carries the marker of a results folder); anything else raises
    :class:`shoal.safety.OutputTargetError` before anything is written.
    ``lock=False`` when the caller already holds :func:`shoal.safety.folder_lock`.
    """
    command = (extra or {}).get("command", "shoal.write_results")
    with results_folder(result, folder, scenario, command=command, lock=lock) as more:
        more.update(extra or {})
    return Path(folder)


@contextlib.contextmanager
def results_folder(
    result: BatchResult,
    folder: str | os.PathLike,
    scenario=None,
    *,
    command: str = "shoal.write_results",
    lock: bool = True,
) -> Iterator[dict]:
    """:func:`write_results` as a block: ``timeseries.nc`` is written on a thread of its
    own while the block runs; the block fills in the provenance extras (the dict it is
    given); the other files are written when it ends, and the folder is put in place.

    ``shoal run`` prints its tables and runs the baseline readings in the block:
    the netCDF writing (zlib, in netCDF4's C code, which releases the GIL) then
    uses a core the engine leaves idle. The file is the same as written alone
    (one writer, the same calls in the same order). If the block raises (an
    error, :class:`shoal.safety.Interrupted`), the thread is waited for (signals
    held back meanwhile) and the temporary folder removed: ``folder`` is left as it was.
    """
    folder = Path(folder)
    with atomic_folder(folder, "results", command, lock=lock) as tmp:
        error: list[BaseException] = []

        def netcdf() -> None:
            try:
                write_netcdf(result, tmp / "timeseries.nc")
            except BaseException as exc:  # re-raised in the caller's thread
                error.append(exc)

        writer = None
        if result.time.size:
            writer = threading.Thread(target=netcdf, name="shoal-timeseries.nc", daemon=True)
            writer.start()
        try:
            extra: dict = {}
            yield extra
            mt = metrics_records(result)
            write_csv(tmp / "metrics.csv", mt)
            (tmp / "metrics.json").write_text(json.dumps(_jsonable(mt), indent=1))
            # the reference table only where the scenario declares one (without a
            # scenario, from Python: the paper's Table 3 when its four schemes ran)
            if scenario is not None:
                reference = getattr(scenario, "reference", None)
            else:
                labels = {r.label for r in result.runs}
                reference = FU2021 if set(FU2021.schemes) <= labels else None
            if reference is not None:
                t3 = reference_records(mt, reference)
                (tmp / "table3.md").write_text(markdown_table(t3))
                write_csv(tmp / "table3.csv", t3)
            (tmp / "provenance.json").write_text(
                json.dumps(provenance(result, scenario, extra), indent=1)
            )
        finally:
            if writer is not None:
                # never leave a thread writing into a folder that is being removed
                with safety.deferred_signals():
                    writer.join()
        if error:
            raise error[0]
