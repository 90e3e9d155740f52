"""Results as xarray Datasets and files: netCDF time series, CSV/JSON metrics, provenance.

:func:`to_dataset` gives the recorded channels with dimensions
(scheme, time, vessel, dof) and units as attributes; :func:`write_results`
writes a results folder atomically (to a temporary folder, renamed at the
end), so a run that fails leaves nothing that looks complete, and replaces
only a folder shoal wrote (:mod:`shoal.safety`).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import platform
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import xarray as xr

from shoal import safety
from shoal.engine.options import CHANNELS
from shoal.engine.simulation import BatchResult
from shoal.report.metrics import FU2021, metrics_table, reference_table

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "to_dataset",
    "write_results",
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
}  # fmt: skip


def to_dataset(result: BatchResult) -> xr.Dataset:
    """The recorded time series as an xarray Dataset.

    Dimensions: ``scheme`` (run label), ``time`` (s), ``vessel`` (1-based),
    ``dof_earth`` (x, y, psi) or ``dof_body`` (u, v, r). Each variable's
    ``units`` attribute lists the units per component.
    """
    labels = [r.label for r in result.runs]
    if len(set(labels)) != len(labels):
        labels = [f"{r.label}#{i}" for i, r in enumerate(result.runs)]
    n_v = result.records.shape[2]
    coords = {
        "scheme": labels,
        "time": ("time", result.time, {"units": "s", "long_name": "time"}),
        "vessel": np.arange(1, n_v + 1),
        "dof_earth": list(_EARTH),
        "dof_body": list(_BODY),
    }
    data = {}
    for name, (off, meaning, units) in CHANNELS.items():
        dof = "dof_earth" if _FRAME[name] == _EARTH else "dof_body"
        data[name] = (
            ("scheme", "time", "vessel", dof),
            result.records[..., off : off + 3],
            {"long_name": meaning, "units": units},
        )
    data["tau_max"] = (
        ("scheme", "vessel", "dof_body"),
        np.stack([_pad(r.tau_max, n_v) for r in result.runs]),
        {"long_name": "upper actuator limits", "units": "N, N, N m"},
    )
    data["tau_min"] = (
        ("scheme", "vessel", "dof_body"),
        np.stack([_pad(r.tau_min, n_v) for r in result.runs]),
        {"long_name": "lower actuator limits", "units": "N, N, N m"},
    )
    data["diverged"] = (
        ("scheme",),
        result.diverged.astype(np.int8),
        {"long_name": "1 if the run diverged"},
    )
    ds = xr.Dataset(data, coords=coords)
    ds.attrs.update(
        {
            "title": "shoal formation-control simulation",
            "dt_s": result.options.dt,
            "t_end_s": result.options.t_end,
            "integrator": "classical RK4, fixed step",
        }
    )
    return ds


def markdown_table(df) -> str:
    """A pandas DataFrame as a GitHub Markdown table (numbers to 4 significant digits)."""

    def fmt(v):
        if isinstance(v, bool | np.bool_):
            return "yes" if v else "no"
        if isinstance(v, float | np.floating):
            if not np.isfinite(v):
                return "-"
            return f"{v:.4g}"
        return str(v)

    lines = ["| " + " | ".join(map(str, df.columns)) + " |"]
    lines.append("|" + "|".join("---" for _ in df.columns) + "|")
    for row in df.itertuples(index=False):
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
        "seed": None,
        "randomness": "none: the engine is deterministic and draws no random numbers",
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
    folder = Path(folder)
    command = (extra or {}).get("command", "shoal.write_results")
    with atomic_folder(folder, "results", command, lock=lock) as tmp:
        ds = to_dataset(result)
        if ds.sizes["time"]:
            enc = {name: {"zlib": True, "complevel": 4} for name in CHANNELS}
            ds.to_netcdf(tmp / "timeseries.nc", engine="netcdf4", encoding=enc)
        mt = metrics_table(result)
        mt.to_csv(tmp / "metrics.csv", index=False)
        (tmp / "metrics.json").write_text(
            json.dumps(_jsonable(mt.to_dict(orient="records")), indent=1)
        )
        # the reference table only where the scenario declares one (without a
        # scenario, from Python: the paper's Table 3 when its four schemes ran)
        if scenario is not None:
            reference = getattr(scenario, "reference", None)
        else:
            labels = {r.label for r in result.runs}
            reference = FU2021 if set(FU2021.schemes) <= labels else None
        if reference is not None:
            t3 = reference_table(mt, reference)
            (tmp / "table3.md").write_text(markdown_table(t3))
            t3.to_csv(tmp / "table3.csv", index=False)
        (tmp / "provenance.json").write_text(
            json.dumps(provenance(result, scenario, extra), indent=1)
        )
    return folder
