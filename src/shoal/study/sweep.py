"""Monte-Carlo studies and parameter sweeps: sweep files, seeds, chunks, Parquet, Dask.

A sweep file (TOML, validated with Pydantic) names a base scenario file and the
values to vary in it, each by its dotted path into the scenario file's
structure (the keys of :mod:`shoal.scenario.files`)::

    name = "paper-monte-carlo"
    scenario = "paper"                 # a bundled scenario, or a file (relative to this one)
    schemes = ["SC-ESO", "ESO", "HGO", "none"]   # default: the scenario's schemes
    samples = 1000                     # Monte-Carlo draws (needed when a parameter is random)
    sampling = "independent"           # or "latin-hypercube" (all random parameters at once)
    seed = 2021
    metrics = ["iae_x", "iae_y"]       # columns of shoal.metrics_table to keep (default all)
    chunk_size = 128                   # runs per engine call and per Parquet file

    [set]                              # fixed changes to the scenario, by dotted path
    "simulation.t_end" = 60

    [[parameters]]                     # a list: every value is a point of the grid
    path = "controller.kp"
    values = [5, 10, 20]

    [[parameters]]                     # a grid: num values from start to stop
    path = "eso.bandwidth"
    grid = { start = 1, stop = 6, num = 11, scale = "linear" }   # or "log"

    [[parameters]]                     # a random draw per Monte-Carlo sample
    path = "vessels.*.plant.*"         # every coefficient of every vessel's plant ...
    independent = true                 # ... each drawn on its own (default: one value for all)
    operation = "scale"                # multiply the base value (or "add"; default "set")
    distribution = "uniform"           # low, high; or "normal": mean, std (low/high truncate)
    low = 0.95
    high = 1.05

Paths count list items from 1 (``vessels.2.offset``), ``*`` matches every item
or key, and going into a value that the scenario file gives by name expands it
first: ``fleet.disturbance = "paper"`` becomes the table of Eq. 36-37, a named
parameter set its coefficients, a number given for three axes a list of three;
a vessel's missing key starts from the fleet's value, and a vessel's missing
``plant``, ``parameters`` or ``disturbance`` from what the base scenario
resolves to for that vessel. ``[set]`` tables merge: each value in them is set
at its own dotted path. Cases are resolved through the scenario-file loader
(:mod:`shoal.scenario.files`), so a sweep can vary anything a scenario file can
say, and nothing the loader would reject gets simulated: all cases of a small
sweep, and a bounded representative set of a larger one, before anything runs
(:func:`load_sweep`); every other case as its chunk runs (:func:`run_chunk`
raises :class:`SweepCaseError` naming it).

The sweep is the product of the list and grid parameters (the grid points,
first parameter slowest) with ``samples`` draws of the random parameters and
with the schemes. Case ``c = point * samples + sample``; run
``r = c * n_schemes + k``. The draws of a sample depend only on the sweep seed
and the sample's index: sample ``s`` has seed
``SeedSequence([seed, s]).generate_state(1, uint64) >> 1`` and its values are
``default_rng(that seed).random(n_random)`` mapped through each distribution's
inverse CDF (Latin hypercube: a joint stratified design from the sweep seed),
so every scheme and every grid point sees the same draws, and no number depends
on chunking, worker count or order.

Runs are executed in chunks of ``chunk_size`` consecutive runs, each chunk one
:func:`shoal.simulate` call with ``record_interval = 0`` (only the engine's
accumulators, turned into metrics by :func:`shoal.metrics_table`). Each
finished chunk is written at once as ``RESULTS/chunk-NNNNNN.parquet`` (a temp
file, fsync, then rename), one row per run and vessel, and then recorded in the
folder's index ``RESULTS/_sweep.sqlite`` with its SHA-256 (:mod:`shoal.study.store`:
fingerprint, checksums, client leases). Running the same sweep into the same
folder again runs only the chunks that are not done (verified) and says why it
recomputes any other. :func:`load_results` is the verified loader;
``pandas.read_parquet(RESULTS)`` reads the same files but checks nothing.
"""

from __future__ import annotations

import copy
import difflib
import itertools
import math
import re
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import (
    ValidationError,
)

from shoal.scenario.bundled import find_scenario
from shoal.scenario.files import _absolute_plugin_files, read_spec
from shoal.scenario.schema import ScenarioFileError
from shoal.study.check import _check_cases, _vessel_counts
from shoal.study.design import Parameter, Sweep, _column_type
from shoal.study.fingerprint import EXTREMES_SCANNED, _scan_draws
from shoal.study.paths import (
    Trail,
    _flatten,
    _fmt,
    _is_number,
    _is_numeric,
    _PathError,
    _scheme_value_path,
    _Tree,
    apply_value,
    sample_seeded,
)
from shoal.study.sampling import _uniforms
from shoal.study.spec import (
    _PATH_RE,
    DEFAULT_CHUNK_SIZE,
    IDENTITY_COLUMNS,
    MAX_DRAW_BYTES,
    MAX_RUNS,
    SweepFile,
    SweepFileError,
    _problems_from,
    _q,
)

__all__ = [
    "read_sweep",
    "load_sweep",
    "metric_names",
]

# ---------------------------------------------------------------------------
# Reading and checking a sweep file
# ---------------------------------------------------------------------------


def read_sweep(path: str | Path, text: str | None = None) -> SweepFile:
    """Read and validate a sweep file's own fields (the scenario is checked by load_sweep)."""
    source = str(path)
    if text is None:
        try:
            text = Path(path).read_text(encoding="utf-8")
        except FileNotFoundError:
            raise SweepFileError(source, [("(file)", "no such file")]) from None
        except IsADirectoryError:
            raise SweepFileError(
                source, [("(file)", "is a folder; expected a TOML file")]
            ) from None
        except UnicodeDecodeError as exc:
            raise SweepFileError(source, [("(file)", f"not UTF-8 text ({exc.reason})")]) from None
        except OSError as exc:
            raise SweepFileError(source, [("(file)", exc.strerror or str(exc))]) from None
    text = text.removeprefix("\ufeff")  # a UTF-8 byte-order mark is not TOML: drop it
    try:
        data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, ValueError, RecursionError) as exc:
        raise SweepFileError(source, [("(toml)", f"not valid TOML: {exc}")]) from None
    try:
        return SweepFile.model_validate(data)
    except ValidationError as exc:
        raise SweepFileError(source, _problems_from(exc)) from None


_metric_cache: dict[int, tuple[str, ...]] = {}


def metric_names(scenario=None) -> tuple[str, ...]:
    """The metric columns of :func:`shoal.metrics_table` (identity columns left out)."""
    from shoal.engine.options import METRIC_FIELDS, SimulationOptions
    from shoal.engine.simulation import BatchResult
    from shoal.report.metrics import metrics_table

    if scenario is None:
        from shoal.scenario.definition import paper_scenario

        scenario = paper_scenario()
    n_v = len(scenario.vessels)
    if n_v in _metric_cache:
        return _metric_cache[n_v]
    run = scenario.run_for(scenario.schemes[0])
    fake = BatchResult(
        runs=[run],
        options=SimulationOptions(record_interval=0),
        time=np.zeros(0),
        records=np.zeros((1, 0, n_v, 27)),
        accumulators=np.ones((1, n_v, len(METRIC_FIELDS))),
        status=np.zeros(1, dtype=np.int64),
        failure=np.full((1, 9), np.nan),
        wall_time=0.0,
    )
    cols = metrics_table(fake).columns
    names = tuple(c for c in cols if c not in ("scheme", "run", "vessel", "diverged"))
    _metric_cache[n_v] = names
    return names


def _scenario_file(ref: str, sweep_source: str) -> Path:
    here = Path(sweep_source).parent
    candidate = Path(ref) if Path(ref).is_absolute() else here / ref
    if candidate.exists():
        return candidate
    return find_scenario(ref)


def _overlaps(a: Trail, b: Trail) -> bool:
    return a[: len(b)] == b or b[: len(a)] == a


def _attribute(
    exc: ScenarioFileError, owners: Sequence[tuple[str, Sequence[Trail]]], default: str
) -> list[tuple[str, str]]:
    """The loader's problems, each under the sweep-file field whose paths it concerns."""
    out = []
    for f, msg in exc.problems:
        trail = tuple(f.split("."))
        owner = next(
            (name for name, leaves in owners if any(_overlaps(trail, leaf) for leaf in leaves)),
            default,
        )
        out.append((owner, f"gives {exc.source}: {f}: {msg}"))
    return out


def _wrap_scenario_error(
    exc: ScenarioFileError, field_name: str, prefix: str = ""
) -> list[tuple[str, str]]:
    return [(field_name, f"{prefix}{exc.source}: {f}: {m}") for f, m in exc.problems]


def load_sweep(
    path: str | Path,
    *,
    text: str | None = None,
    samples: int | None = None,
    chunk_size: int | None = None,
    overrides: Mapping[str, Any] | None = None,
    check_cases: bool = True,
) -> Sweep:
    """Read, validate and expand a sweep file.

    Args:
        path: the sweep file (TOML).
        text: its text, if not read from ``path``.
        samples, chunk_size: replace the file's values.
        overrides: more ``set`` entries (dotted scenario path -> value), applied last.
        check_cases: resolve cases through the scenario loader now (all of a sweep
            of up to CHECK_ALL_CASES, else a bounded representative set; see
            ``_cases_to_check``), so that a value the loader rejects is reported
            before anything runs. ``Sweep.checked_cases`` says how many.

    Raises:
        SweepFileError: naming the file, each bad field and what is expected.
    """
    source = str(path)
    spec = read_sweep(path, text)
    problems: list[tuple[str, str]] = []

    # --- base scenario
    try:
        scen_path = _scenario_file(spec.scenario, source)
        base_spec = read_spec(scen_path)
    except ScenarioFileError as exc:
        raise SweepFileError(source, _wrap_scenario_error(exc, "scenario")) from None
    scenario_source = str(scen_path)
    data = base_spec.model_dump(mode="json", exclude_none=True)
    if spec.schemes is not None:
        data["schemes"] = copy.deepcopy(spec.schemes)
        # the sweep's own schemes name plug-in files from the sweep file's folder
        _absolute_plugin_files(data, Path(source).resolve().parent)
    tree = _Tree(data, scenario_source)
    try:  # the base file's own cross-field problems (a path with a gap, ...), or bad schemes
        tree.resolved()
    except ScenarioFileError as exc:
        owners = [("schemes", [("schemes",)])] if spec.schemes is not None else []
        raise SweepFileError(source, _attribute(exc, owners, "scenario")) from None

    # --- fixed changes
    sets = [(f"set.{k}", k, v) for k, v in _flatten(spec.set_)]
    sets += [(f"--set {k}", k, v) for k, v in (overrides or {}).items()]
    set_owners: list[tuple[str, list[Trail]]] = []
    for where, key, value in sets:
        if not re.match(_PATH_RE, key):
            problems.append((where, "expected a dotted path such as simulation.t_end"))
            continue
        if key.split(".")[0] in ("schemes", "name") and not _scheme_value_path(key):
            problems.append((where, f"{key} is not a value to set here; use the sweep's schemes"))
            continue
        try:
            leaves = tree.leaves(key, need_value=False)
            apply_value(tree.data, leaves, value, "set")
            set_owners.append((where, leaves))
        except _PathError as exc:
            problems.append((where, str(exc)))
        except ScenarioFileError as exc:  # an earlier entry broke the scenario
            problems.extend(_attribute(exc, set_owners, where))
            break
        tree._resolved = None
    if problems:
        raise SweepFileError(source, problems)
    try:
        base_scenario = tree.resolved()
    except ScenarioFileError as exc:
        raise SweepFileError(source, _attribute(exc, set_owners, "set")) from None

    # --- parameters
    params: list[Parameter] = []
    for i, ps in enumerate(spec.parameters):
        at = f"parameters.{i + 1}"
        if ps.path.split(".")[0] in ("schemes", "name") and not _scheme_value_path(ps.path):
            problems.append(
                (
                    f"{at}.path",
                    f"{ps.path} cannot be varied; list the schemes in the sweep's schemes (a "
                    "scheme's own values can: schemes.N.observer.ARGUMENT, schemes.N.gains.kp)",
                )
            )
            continue
        try:
            leaves = tree.leaves(
                ps.path, need_value=ps.operation != "set", numeric_only=ps.operation != "set"
            )
        except _PathError as exc:
            problems.append((f"{at}.path", str(exc)))
            continue
        except ScenarioFileError as exc:  # pragma: no cover (the base resolved above)
            problems.extend(_wrap_scenario_error(exc, f"{at}.path"))
            continue
        try:  # a path to a key the scenario file does not have (a typo) shows here
            tree._resolved = None
            tree.resolved()
        except ScenarioFileError as exc:
            problems.extend(_attribute(exc, [(f"{at}.path", leaves)], f"{at}.path"))
            continue
        if ps.kind == "values":
            values = tuple(ps.values)
        elif ps.kind == "grid":
            values = ps.grid.values()
        else:
            values = ()
        if ps.operation != "set" and ps.kind != "random":
            bad = [v for v in values if not (_is_number(v) or _is_numeric(v))]
            if bad:
                problems.append((f"{at}.values", f"{ps.operation} needs numbers; got {_q(bad[0])}"))
                continue
        groups = (
            [(".".join(t), (t,)) for t in leaves]
            if ps.independent
            else [(ps.name or ps.path, tuple(leaves))]
        )
        for name, group in groups:
            params.append(
                Parameter(
                    name=name,
                    path=ps.path,
                    leaves=group,
                    kind=ps.kind,
                    operation=ps.operation,
                    values=values,
                    distribution=ps.distribution,
                    low=ps.low,
                    high=ps.high,
                    mean=ps.mean,
                    std=ps.std,
                    field=at,
                )
            )
    if problems:
        raise SweepFileError(source, problems)
    base_scenario = tree.resolved()

    # --- names and overlaps
    seen_names: dict[str, str] = {}
    seen_leaves: dict[Trail, str] = {}
    for p in params:
        if p.name in IDENTITY_COLUMNS:
            problems.append(
                (f"{p.field}.name", f"{_q(p.name)} is a column of every result; rename")
            )
        if p.name in seen_names and seen_names[p.name] != p.field:
            problems.append(
                (
                    f"{p.field}.name",
                    f"column {_q(p.name)} is also {seen_names[p.name]}; expected unique",
                )
            )
        seen_names.setdefault(p.name, p.field)
        for leaf in p.leaves:
            for other, f in seen_leaves.items():
                if f != p.field and (leaf[: len(other)] == other or other[: len(leaf)] == leaf):
                    problems.append(
                        (
                            f"{p.field}.path",
                            f"{_fmt(leaf)} is also varied by {f} ({_fmt(other)}); expected "
                            "each value varied by one parameter",
                        )
                    )
                    break
            seen_leaves[leaf] = p.field
    names = [p.name for p in params]

    # --- samples
    randoms = [p for p in params if p.kind == "random"]
    n_samples = samples if samples is not None else spec.samples
    # "environment.seed" = "sample": each sample has its own sea, random without draws (and
    # "network.seed" = "sample": its own losses and delays)
    seeded = sample_seeded(tree.data)
    seas = bool(seeded)
    if (randoms or seas) and n_samples is None:
        own = {"environment": "sea", "network": "losses and delays"}
        what = (f"{randoms[0].field} is random" if randoms
                else f"each sample has its own {' and '.join(own[k] for k in seeded)}")  # fmt: skip
        problems.append(("samples", f"required: {what}; how many draws?"))
    if not (randoms or seas) and n_samples is not None and n_samples > 1:
        problems.append(
            (
                "samples",
                f"{n_samples} samples would repeat identical runs: no parameter has a "
                'distribution (nor is "environment.seed" or "network.seed" = "sample"); '
                "expected 1 or none",
            )
        )
    if samples is not None and samples < 1:
        problems.append(("samples", f"expected at least 1, got {samples}"))
    n_samples = n_samples or 1

    # --- schemes and metrics
    scheme_names = tuple(s.name for s in base_scenario.schemes)
    available = metric_names(base_scenario)
    if spec.metrics is not None:
        for j, m in enumerate(spec.metrics):
            if m not in available:
                close = difflib.get_close_matches(m, available, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                problems.append(
                    (
                        f"metrics.{j + 1}",
                        f"unknown metric {_q(m)}{hint}; expected one of: " + ", ".join(available),
                    )
                )
        clash = [m for m in spec.metrics if m in names]
        for m in clash:
            problems.append(("metrics", f"{_q(m)} is also a parameter's column name"))
    metrics = tuple(spec.metrics) if spec.metrics is not None else available
    size = chunk_size if chunk_size is not None else spec.chunk_size or DEFAULT_CHUNK_SIZE
    if size < 1:
        problems.append(("chunk_size", f"expected at least 1, got {size}"))

    n_points = math.prod(len(p.values) for p in params if p.kind != "random")
    n_runs = n_points * n_samples * len(scheme_names)
    if n_runs > MAX_RUNS:
        problems.append(("parameters", f"{n_runs:,} runs; expected at most {MAX_RUNS:,}"))
    draw_bytes = n_samples * len(randoms) * 8  # a Latin hypercube's draws are all held
    if spec.sampling == "latin-hypercube" and draw_bytes > MAX_DRAW_BYTES:
        problems.append(
            (
                "samples",
                f"{n_samples:,} samples x {len(randoms)} random parameters need "
                f"{draw_bytes / 2**30:.1f} GiB for the draws; expected at most "
                f"{MAX_DRAW_BYTES / 2**30:.0f} GiB (fewer samples or random parameters)",
            )
        )
    if problems:
        raise SweepFileError(source, problems)

    # --- design
    grid_params = [p for p in params if p.kind != "random"]
    grid_values = tuple(itertools.product(*(p.values for p in grid_params)))
    draws = None  # independent samples are drawn on demand (Sweep.sample_draws)
    if spec.sampling == "latin-hypercube" and randoms:  # a joint design: held whole
        draws = _uniforms(spec.seed, n_samples, len(randoms), spec.sampling)
        for j, p in enumerate(randoms):
            draws[:, j] = p.from_uniform(draws[:, j])  # in place (column-major)
    sweep = Sweep(
        spec=spec,
        source=source,
        scenario_source=scenario_source,
        base=tree.data,
        parameters=tuple(params),
        scheme_names=scheme_names,
        metrics=metrics,
        samples=n_samples,
        chunk_size=size,
        grid_values=grid_values,
        design_draws=draws,
        vessels_per_point=np.zeros(0, dtype=np.int64),
    )
    sweep.vessels_per_point = _vessel_counts(sweep, len(base_scenario.vessels))
    sweep.column_types = {
        p.name: _column_type(list(p.values)) if p.kind != "random" else "float64" for p in params
    }

    # --- the samples with each random parameter's extreme draws (of the first
    # EXTREMES_SCANNED samples: bounded for any size), then cases through the loader;
    # the fingerprint, a pass over every draw, waits until a run needs it
    sweep.draw_extremes = _scan_draws(sweep, min(sweep.samples, EXTREMES_SCANNED))
    if check_cases:
        _check_cases(sweep)
    return sweep
