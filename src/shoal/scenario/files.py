"""Scenario files: an experiment described in TOML, validated with Pydantic v2.

A scenario file names the fleet, the leader's path, the disturbances, the
observer, controller and SC parameters, the actuator limits, the time span and
the schemes to compare. :func:`load_scenario` reads one, checks it and
resolves it into a :class:`shoal.Scenario` (the dataclass the engine runs):
nothing here simulates, and nothing is simulated from a file that fails.

Every problem in a file is reported at once, as a :class:`ScenarioFileError`
naming the file, the field (a dotted path such as ``vessels.2.parameters.m11``,
counting list items from 1) and what is expected. That is the only exception
:func:`load_scenario` raises for bad input.

The schema, section by section (``shoal show FILE`` prints a file with every
default filled in)::

    name = "circle"                    # folder-safe identifier (letters, digits, - _ .)
    description = "free text"
    baseline = "literal"               # ESO/HGO/none baselines: literal, hard-clip, observer-only
    cbar = "kinematic"                 # Cbar reading: kinematic or full
    schemes = ["SC-ESO", "ESO", "HGO", "none"]   # or tables {name, observer, controller,
                                       # saturation, eso, hgo, gains, sc}; an observer or
                                       # controller may be a class: "./file.py:Class",
                                       # "package.module:Class", an entry point's name, or
                                       # { class = ..., ...keyword arguments } (control.plugins)

    [simulation]                       # dt, t_end (default: the path's duration),
    dt = 0.01                          # record_interval, formation_threshold, transient,
    t_end = "100 pi"                   # estimation_threshold, lost_threshold (m, 5),
                                       # control_period (s; omitted: continuous control),
                                       # [simulation.divergence]

    [path]                             # the virtual leader
    start = [0, 50, 0]                 # x (m), y (m), psi (rad)
    speed = 1.0                        # m/s
    [[path.segments]]
    type = "line"                      # length (m)
    length = "40 pi"
    [[path.segments]]
    type = "arc"                       # radius (m), angle (rad; < 0 turns right)
    radius = 20
    angle = "-pi"
    start = [125.66, 50]               # optional check: must match the previous end

    [fleet]                            # defaults for every vessel
    parameters = "cybership2-fu2021"   # a set of model.vessel.PARAMETER_SETS or a table m11..d32
    plant_scale = 1.05                 # plant = scale x parameters (or plant = a set or a table)
    tau_max = [10, 10, 5]              # actuator limits (N, N, N m)
    nu0 = [0, 0, 0]                    # initial [u, v, r]
    disturbance = "paper"              # "paper", "none" or {tau_g, tau_d, sines}

    [[vessels]]                        # one table per follower; may override any fleet key
    eta0 = [-10, 46, "1 deg"]          # initial [x, y, psi]
    offset = [0, 0, 0]                 # formation offset in the leader frame (or formation.offsets)

    [formation]                        # offsets = [[x, y, psi], ...], min_separation (m),
                                       # law, topology/edges/pinned, followers; with
    [network] [avoidance]              # shoal.scenario.cooperation's sections
    [eso]                              # gains ("bandwidth", "printed" or [l1, l2, l3]),
                                       # bandwidth (w0, rad/s), beta, delta
    [hgo]                              # gain (Y, 1/s)
    [controller]                       # kp, kq, k (a number or three)
    [sc]                               # SC function: w, p (a number or three), 0 < w < p
    [reference]                        # optional: what the results are compared with:
    paper = "fu2021"                   # the paper's Table 3 and claim checks, or one's own:
    # title = "..."; schemes = ["SC-ESO", "ESO"]; [[reference.rows]] with signal (x, y,
    # psi, ve), vessel, method (IAE, RMSE) and values (one per scheme, in that order)

Numbers may be written as TOML numbers or as strings with ``pi`` or ``deg``:
``"40 pi"``, ``"-pi/2"``, ``"1 deg"`` (degrees are converted to radians).

Besides types, the loader checks: every number finite and at most
:data:`MAX_MAGNITUDE` in size, the path's geometry within the bounds of
:mod:`shoal.guidance.path`, t_end / dt counted exactly and at most
:data:`shoal.engine.options.MAX_STEPS`, the records within :data:`MAX_RECORD_BYTES`,
every mass matrix positive definite and the nominal one symmetric
(:func:`shoal.model.vessel.mass_matrix_problem`). A UTF-8 byte-order mark is dropped,
and user text echoed in a message is capped (:func:`clip_text`).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from pathlib import Path as FilePath
from typing import Any

from pydantic import (
    ValidationError,
)

from shoal.control.controllers import Backstepping
from shoal.control.observers import ESO, HGO, PRINTED_ESO_GAINS, NoObserver, bandwidth_gains
from shoal.control.plugins import PluginError, absolute_ref, build, probe
from shoal.control.saturation import SaturationKind
from shoal.engine.options import (
    MAX_STEPS,
    RECORD_BYTES,
    DivergenceCriteria,
    SimulationOptions,
    _record_ratio_problem,
    count_text,
    run_cost,
    step_count,
)
from shoal.guidance.path import (
    MAX_LENGTH,
    SEG_PSI0,
    SEG_X0,
    SEG_Y0,
    Arc,
    Line,
)
from shoal.guidance.path import Path as LeaderPath
from shoal.model.conditions import Conditions
from shoal.model.disturbances import NO_DISTURBANCE, PAPER_DISTURBANCE, DisturbanceModel
from shoal.model.vessel import (
    PARAMETER_SETS,
    CbarReading,
    VesselParameters,
    mass_matrix_problem,
    model_vector,
)
from shoal.scenario.bundled import find_scenario
from shoal.scenario.conditions import resolve_conditions
from shoal.scenario.cooperation import (
    check_follower_offset,
    check_runs,
    followed,
    follower_offsets,
    resolve_cooperation,
)
from shoal.scenario.definition import BaselineReading, Scenario, Scheme, Vessel
from shoal.scenario.schema import (
    _BOM,
    MAX_RECORD_BYTES,
    ControllerSpec,
    EsoSpec,
    LineSpec,
    PathSpec,
    ScenarioFile,
    ScenarioFileError,
    ScSpec,
    _problems_from,
    clip_text,
)

__all__ = [
    "load_scenario",
    "parse_scenario",
    "resolve",
    "read_spec",
]

# ---------------------------------------------------------------------------
# Reading and checking
# ---------------------------------------------------------------------------


def read_spec(source: str | FilePath, *, text: str | None = None, overrides=None) -> ScenarioFile:
    """Read and validate a scenario file into a :class:`ScenarioFile` (no resolution).

    ``overrides`` maps dotted keys (``"simulation.t_end"``) to values set on the
    raw TOML data before validation.
    """
    data = _read_toml(source, text)
    for key, value in (overrides or {}).items():
        try:
            _set_dotted(data, key, value)
        except ValueError as exc:
            raise ScenarioFileError(str(source), [(key, str(exc))]) from None
    if text is None:  # a file: its plug-in files are found from its folder, on any machine
        _absolute_plugin_files(data, FilePath(source).resolve().parent)
    try:
        return ScenarioFile.model_validate(data)
    except ValidationError as exc:
        raise ScenarioFileError(str(source), _problems_from(exc)) from None


def _read_toml(source, text) -> dict:
    if text is None:
        try:
            text = FilePath(source).read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ScenarioFileError(str(source), [("(file)", "no such file")]) from None
        except IsADirectoryError:
            raise ScenarioFileError(
                str(source), [("(file)", "is a folder; expected a TOML file")]
            ) from None
        except UnicodeDecodeError as exc:
            raise ScenarioFileError(
                str(source), [("(file)", f"not UTF-8 text ({exc.reason})")]
            ) from None
        except OSError as exc:
            raise ScenarioFileError(str(source), [("(file)", exc.strerror or str(exc))]) from None
    # a UTF-8 byte-order mark (some Windows editors write one) is not TOML: drop it
    text = text.removeprefix(_BOM)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioFileError(str(source), [("(toml)", f"not valid TOML: {exc}")]) from None
    except (ValueError, RecursionError) as exc:  # e.g. an over-deep nesting
        raise ScenarioFileError(str(source), [("(toml)", f"not valid TOML: {exc}")]) from None


def _absolute_plugin_files(data: dict, folder: FilePath) -> None:
    """Make every scheme's "./file.py:Class" absolute (sweep workers resolve it elsewhere)."""
    schemes = data.get("schemes")
    for item in schemes if isinstance(schemes, list) else []:
        if not isinstance(item, dict):
            continue
        for key in ("observer", "controller"):
            ref = item.get(key)
            if isinstance(ref, str):
                item[key] = absolute_ref(ref, folder)
            elif isinstance(ref, dict) and isinstance(ref.get("class"), str):
                ref["class"] = absolute_ref(ref["class"], folder)


def _set_dotted(data: dict, key: str, value) -> None:
    """Set ``a.b.c`` in nested dicts (None removes it); ``a.*.c`` sets it in every item of a."""
    head, _, rest = key.partition(".")
    if not rest:
        if value is None:
            data.pop(head, None)
        else:
            data[head] = value
        return
    if rest.startswith("*."):
        items = data.get(head)
        for item in items if isinstance(items, list) else []:
            if isinstance(item, dict):
                _set_dotted(item, rest[2:], value)
        return
    if isinstance(data.get(head), list):  # e.g. schemes.2.observer.w0: items count from 1
        index, _, tail = rest.partition(".")
        items = data[head]
        if not (index.isdigit() and 1 <= int(index) <= len(items)):
            raise ValueError(
                f"{head} has {len(items)} items; expected an item number from 1 to "
                f"{len(items)} or *, got {clip_text(repr(index))}"
            )
        if not tail:
            items[int(index) - 1] = value
            return
        item = items[int(index) - 1]
        if isinstance(item, str) and head == "schemes":
            raise ValueError(
                f"schemes.{index} is the paper scheme {clip_text(repr(item))}; write it as a "
                "table {name, observer, ...} to set its values"
            )
        if not isinstance(item, dict):
            raise ValueError(f"{head}.{index} is not a table")
        _set_dotted(item, tail, value)
        return
    if isinstance(data.get(head), str) and head in ("observer", "controller"):
        data[head] = {"class": data[head]}  # a class named alone, now with an argument
    if not isinstance(data.get(head), dict):
        if value is None:
            return
        data[head] = {}
    _set_dotted(data[head], rest, value)


class _Problems:
    def __init__(self):
        self.items: list[tuple[str, str]] = []

    def add(self, field: str, message: str) -> None:
        if (field, message) not in self.items:  # e.g. one fleet value, found per vessel
            self.items.append((field, message))


def _params(ref, field: str, problems: _Problems) -> VesselParameters | None:
    """The parameters ``ref`` names or gives; M checked (symmetric too for the nominal model)."""
    if isinstance(ref, str):
        if ref not in PARAMETER_SETS:
            problems.add(
                field,
                f"unknown parameter set {clip_text(repr(ref))}; expected one of "
                f"{', '.join(sorted(PARAMETER_SETS))} or a table of m11..d32",
            )
            return None
        return PARAMETER_SETS[ref]
    # the observer and controller use the nominal parameters, and their design needs
    # M = M^T; a plant may be asymmetric (but its M must still be positive definite)
    problem = mass_matrix_problem(ref, symmetric=not field.endswith(".plant"))
    if problem is not None:
        problems.add(field, problem)
        return None
    try:
        return VesselParameters(**ref.model_dump())
    except ValueError as exc:  # e.g. coriolis = "full" without the rigid-body mass
        problems.add(field, str(exc))
        return None


def _disturbance(ref) -> DisturbanceModel:
    if ref == "paper":
        return PAPER_DISTURBANCE
    if ref == "none":
        return NO_DISTURBANCE
    channels = {"surge": 0, "sway": 1, "yaw": 2}
    g = {(channels[c], m): v for c, terms in ref.tau_g for m, v in terms.items()}
    d = {(channels[c], m): v for c, terms in ref.tau_d for m, v in terms.items()}
    sines = {
        channels[c]: [(s.amplitude, s.omega, s.phase) for s in lst] for c, lst in ref.sines if lst
    }
    return DisturbanceModel.from_terms(g=g, d=d, sines=sines)


def _check_path(spec: PathSpec, problems: _Problems) -> LeaderPath | None:
    segments = [
        Line(s.length) if isinstance(s, LineSpec) else Arc(s.radius, s.angle) for s in spec.segments
    ]
    length = math.fsum(seg.length for seg in segments)
    if not length <= MAX_LENGTH:  # each segment is bounded; together they may not be
        problems.add(
            "path.segments",
            f"the path is {length:.4g} m long; expected at most {MAX_LENGTH:g} m (shorter "
            "lines, smaller radii or angles)",
        )
        return None
    path = LeaderPath(start=spec.start, segments=tuple(segments), speed=spec.speed)
    table = path.table()
    for i, seg in enumerate(spec.segments):
        if seg.start is None:
            continue
        x0, y0, psi0 = table[i, SEG_X0], table[i, SEG_Y0], table[i, SEG_PSI0]
        where = "the path's start" if i == 0 else f"the end of segment {i}"
        gap = math.hypot(seg.start[0] - x0, seg.start[1] - y0)
        if gap > spec.gap_tolerance:
            problems.add(
                f"path.segments.{i + 1}.start",
                f"a path with a gap: this segment starts at ({seg.start[0]:.6g}, "
                f"{seg.start[1]:.6g}) but {where} is at ({x0:.6g}, {y0:.6g}), {gap:.4g} m "
                f"away (path.gap_tolerance = {spec.gap_tolerance:g} m); expected the "
                "previous end",
            )
        if len(seg.start) == 3:
            dpsi = math.remainder(seg.start[2] - psi0, 2 * math.pi)
            if abs(dpsi) > spec.heading_tolerance:
                problems.add(
                    f"path.segments.{i + 1}.start",
                    f"a path with a kink: this segment starts with heading {seg.start[2]:.6g} "
                    f"rad but {where} has heading {psi0:.6g} rad "
                    f"(path.heading_tolerance = {spec.heading_tolerance:g} rad)",
                )
    return path


def _check_spacing(points, fields, min_sep, what, problems) -> None:
    for j in range(len(points)):
        for i in range(j):
            dist = math.hypot(points[j][0] - points[i][0], points[j][1] - points[i][1])
            if dist < min_sep or dist == 0:
                problems.add(
                    fields[j],
                    f"{what} puts vessel {j + 1} on the same spot as vessel {i + 1} "
                    f"({dist:.3g} m apart); expected at least formation.min_separation = "
                    f"{min_sep:g} m",
                )


def resolve(spec: ScenarioFile, source: str = "<string>") -> Scenario:
    """Turn a validated :class:`ScenarioFile` into a :class:`shoal.Scenario`.

    Raises :class:`ScenarioFileError` for problems that need more than one
    field to see (a path with a gap, two vessels on one spot, w >= p, ...).
    """
    try:
        return _resolve(spec, source)
    except ScenarioFileError:
        raise
    except (ValueError, TypeError, ArithmeticError) as exc:  # e.g. values that overflow
        raise ScenarioFileError(source, [("(scenario)", str(exc))]) from None


def _resolve(spec: ScenarioFile, source: str) -> Scenario:
    problems = _Problems()
    sim = spec.simulation

    # --- path
    path = _check_path(spec.path, problems)
    if path is None:  # nothing below can use it (e.g. a path 1e9 m long)
        raise ScenarioFileError(source, problems.items)

    # --- time
    t_end = sim.t_end if sim.t_end is not None else path.duration
    t_field = "simulation.t_end" if sim.t_end is not None else "path (its duration)"
    n_steps = step_count(t_end, sim.dt)  # exact: dt = 5e-324 gives the true count, not inf

    def multiple_of_dt(name: str, value: float) -> bool:
        if _record_ratio_problem(value, sim.dt):
            problems.add(
                f"simulation.{name}",
                f"must be a whole multiple of simulation.dt ({sim.dt:g} s); got {value:g} s",
            )
            return False
        return True

    every = 0
    if sim.record_interval > 0 and multiple_of_dt("record_interval", sim.record_interval):
        every = step_count(sim.record_interval, sim.dt)
    if sim.control_period is not None and multiple_of_dt("control_period", sim.control_period):
        if step_count(sim.control_period, sim.dt) > n_steps:
            problems.add(
                "simulation.control_period",
                f"must not exceed t_end ({t_end:g} s, from {t_field}); got "
                f"{sim.control_period:g} s",
            )
    if n_steps < 1:
        problems.add(
            "simulation.dt",
            f"must not exceed t_end ({t_end:g} s, from {t_field}); got {sim.dt:g} s",
        )
    elif n_steps > MAX_STEPS:
        cost = run_cost(n_steps, every, len(spec.vessels), len(spec.schemes))
        problems.add(
            "simulation.dt",
            f"t_end / dt = {count_text(n_steps)} steps (t_end = {t_end:g} s from {t_field}, dt = "
            f"{sim.dt:g} s); expected at most {MAX_STEPS:,}: that is {cost}; a larger dt or "
            "a shorter t_end",
        )
    elif every:
        n_rec = n_steps // every + 1
        size = n_rec * len(spec.vessels) * len(spec.schemes) * RECORD_BYTES
        if size > MAX_RECORD_BYTES:
            problems.add(
                "simulation.record_interval",
                f"the records would take {size / 2**30:.1f} GiB ({n_rec:,} records of "
                f"{len(spec.vessels)} vessels x {len(spec.schemes)} schemes); expected at most "
                f"{MAX_RECORD_BYTES / 2**30:.0f} GiB (a larger record_interval, or 0)",
            )

    # --- SC function
    for j in range(3):
        if not spec.sc.w[j] < spec.sc.p[j]:
            problems.add(
                "sc.w",
                f"must be below sc.p on every axis (0 < w < p); got w = {list(spec.sc.w)}, "
                f"p = {list(spec.sc.p)}",
            )
            break

    # --- schemes
    seen: dict[str, int] = {}
    for i, ref in enumerate(spec.schemes):
        name = ref if isinstance(ref, str) else ref.name
        if name in seen:
            problems.add(
                f"schemes.{i + 1}" + ("" if isinstance(ref, str) else ".name"),
                f"duplicate scheme name {clip_text(repr(name))} (also schemes."
                f"{seen[name] + 1}); expected unique names",
            )
        seen.setdefault(name, i)

    # --- vessels
    fleet = spec.fleet
    n = len(spec.vessels)
    offsets_list = spec.formation.offsets
    if offsets_list is not None and len(offsets_list) != n:
        problems.add(
            "formation.offsets",
            f"expected one offset per vessel ({n}), got {len(offsets_list)}",
        )
    vessels, offsets, offset_fields = [], [], []
    followers = followed(spec)
    nominal_cache: dict[str, VesselParameters | None] = {}

    def params(ref, field):
        key = field if not isinstance(ref, str) else f"set:{ref}:{field.split('.')[0]}"
        if key not in nominal_cache:
            nominal_cache[key] = _params(ref, field, problems)
        return nominal_cache[key]

    if fleet.plant is not None and fleet.plant_scale is not None:
        problems.add("fleet.plant", "give plant or plant_scale, not both")
    vessel_names: dict[str, int] = {}
    for i, v in enumerate(spec.vessels):
        if v.name is None:
            continue
        if v.name in vessel_names:
            problems.add(
                f"vessels.{i + 1}.name",
                f"duplicate vessel name {clip_text(repr(v.name))} (also vessels."
                f"{vessel_names[v.name] + 1}); expected unique names",
            )
        vessel_names.setdefault(v.name, i)

    def scaled(nominal, factor, field):
        if nominal is None:
            return None
        try:
            return nominal.scaled(factor)
        except ValueError as exc:  # e.g. 1e-300 x Table 1: no longer an invertible M
            problems.add(
                field,
                f"{factor:g} x the parameters is not a vessel ({exc}); expected a factor "
                "near 1, such as the paper's 1.05",
            )
            return None

    for i, v in enumerate(spec.vessels):
        at = f"vessels.{i + 1}"
        # offset
        if v.offset is not None and offsets_list is not None:
            problems.add(f"{at}.offset", "given here and in formation.offsets; expected one")
            offset = v.offset
            offset_fields.append(f"{at}.offset")
        elif v.offset is not None:
            offset = v.offset
            offset_fields.append(f"{at}.offset")
        elif offsets_list is not None and i < len(offsets_list):
            offset = offsets_list[i]
            offset_fields.append(f"formation.offsets.{i + 1}")
        else:
            offset_fields.append(f"{at}.offset")
            # a follower's offset is its slot behind its leader (follower_offsets, below)
            if offsets_list is None and i not in followers:
                problems.add(
                    f"{at}.offset",
                    "required field is missing (the formation offset [x, y, psi] in the leader "
                    "frame; or give formation.offsets)",
                )
            offset = None
        offsets.append(offset)
        # parameters
        if v.parameters is not None:
            nominal = params(v.parameters, f"{at}.parameters")
        else:
            nominal = params(fleet.parameters, "fleet.parameters")
        if v.plant is not None and v.plant_scale is not None:
            problems.add(f"{at}.plant", "give plant or plant_scale, not both")
        if v.plant is not None:
            plant = params(v.plant, f"{at}.plant")
        elif v.plant_scale is not None:
            plant = scaled(nominal, v.plant_scale, f"{at}.plant_scale")
        elif fleet.plant is not None:
            plant = params(fleet.plant, "fleet.plant")
        elif fleet.plant_scale is not None:
            plant = scaled(nominal, fleet.plant_scale, "fleet.plant_scale")
        else:
            plant = nominal
        vessels.append(
            dict(
                nominal=nominal,
                plant=plant,
                eta0=tuple(v.eta0),
                nu0=tuple(v.nu0 if v.nu0 is not None else fleet.nu0),
                offset=offset,
                tau_max=tuple(v.tau_max if v.tau_max is not None else fleet.tau_max),
                disturbance=_disturbance(
                    v.disturbance if v.disturbance is not None else fleet.disturbance
                ),
            )
        )
    for i, (at, slot) in follower_offsets(spec, offsets).items():
        if slot is None:
            continue  # its leaders are not resolved: their problems are reported
        if offsets[i] is not None:
            check_follower_offset(offsets[i], slot, offset_fields[i], at, problems)
        else:
            offset_fields[i] = at
        offsets[i] = vessels[i]["offset"] = slot
    known = [(o, f) for o, f in zip(offsets, offset_fields, strict=True) if o is not None]
    if len(known) == n:
        _check_spacing(
            [o for o, _ in known],
            [f for _, f in known],
            spec.formation.min_separation,
            "this offset",
            problems,
        )
    _check_spacing(
        [v.eta0 for v in spec.vessels],
        [f"vessels.{i + 1}.eta0" for i in range(n)],
        spec.formation.min_separation,
        "this initial position",
        problems,
    )
    _check_reference(spec, problems)

    nominal = next((v["nominal"] for v in vessels if v["nominal"] is not None), None)
    built = _scheme_parts(spec, source, nominal, problems)
    conditions = resolve_conditions(spec, t_end, n_steps, problems)
    cooperation = resolve_cooperation(spec, t_end, problems)

    if problems.items:
        raise ScenarioFileError(source, problems.items)

    # every value is checked by now; the dataclasses check again (see resolve)
    scenario = _build(spec, path, t_end, vessels, built, conditions, cooperation)
    check_runs(scenario, source)
    return scenario


def _scheme_parts(spec: ScenarioFile, source: str, nominal, problems: _Problems) -> dict:
    """The schemes' own classes, built and probed: {(scheme index, kind): instance}.

    Also checks that a scheme's own gains belong to its observer and controller.
    """
    source_path = FilePath(source)
    folder = source_path.resolve().parent if source_path.is_file() else FilePath.cwd()
    model = model_vector(nominal, CbarReading[spec.cbar.upper()]) if nominal else None
    built: dict = {}
    for i, ref in enumerate(spec.schemes):
        if isinstance(ref, str):
            continue
        at = f"schemes.{i + 1}"
        observer = ref.observer if ref.observer in ("eso", "hgo", "none") else None
        backstepping = ref.controller == "backstepping"
        for key in ("eso", "hgo"):
            if getattr(ref, key) is not None and observer != key:
                problems.add(
                    f"{at}.{key}",
                    f"gains of the observer {key!r}, but this scheme's observer is "
                    f"{clip_text(repr(ref.observer))}; expected {key} only with observer = "
                    f"{key!r} (a class takes its values as keyword arguments)",
                )
        # (saturation = "baseline" is the default, which `shoal show` writes out)
        for key in ("gains", "sc", "saturation"):
            given = ref.saturation != "baseline" if key == "saturation" else getattr(ref, key)
            if given is not None and given is not False and not backstepping:
                problems.add(
                    f"{at}.{key}",
                    "applies to the backstepping controller only; this scheme's controller "
                    "is a class (give its values as keyword arguments in its table)",
                )
        if ref.sc is not None and not all(w < p for w, p in zip(ref.sc.w, ref.sc.p, strict=True)):
            problems.add(
                f"{at}.sc.w",
                f"must be below sc.p on every axis (0 < w < p); got w = {list(ref.sc.w)}, "
                f"p = {list(ref.sc.p)}",
            )
        for kind, value in (("observer", ref.observer), ("controller", ref.controller)):
            if (kind == "observer" and observer is not None) or (
                kind == "controller" and backstepping
            ):
                continue
            try:
                instance = build(value, kind, folder)
                if model is not None:
                    probe(instance, kind, model)
            except PluginError as exc:
                problems.add(f"{at}.{kind}", str(exc))
            else:
                built[(i, kind)] = instance
    return built


def _eso(spec: EsoSpec) -> tuple[ESO, str]:
    delta = tuple(spec.delta)
    if spec.gains == "printed":
        return ESO(PRINTED_ESO_GAINS, spec.beta, delta), "printed"
    if spec.gains == "bandwidth":
        if len(set(delta)) == 1:
            gains = bandwidth_gains(spec.bandwidth, spec.beta, delta[0])
        else:
            w0 = spec.bandwidth
            base = (3 * w0, 3 * w0**2, w0**3)
            gains = tuple(d ** (1.0 - spec.beta) * b for d, b in zip(delta, base, strict=True))
        return ESO(gains, spec.beta, delta), "bandwidth"
    return ESO(tuple(spec.gains), spec.beta, delta), "custom"


_SATURATION = {
    "sc": SaturationKind.SC,
    "identity": SaturationKind.IDENTITY,
    "clip": SaturationKind.CLIP,
}


def _backstepping(gains: ControllerSpec, sc: ScSpec, saturation) -> Backstepping:
    return Backstepping(
        kp=tuple(gains.kp),
        kq=tuple(gains.kq),
        k=tuple(gains.k),
        w=tuple(sc.w),
        p=tuple(sc.p),
        saturation=saturation,
    )


def _build(
    spec: ScenarioFile,
    path: LeaderPath,
    t_end: float,
    vessels: list[dict],
    built: dict,
    conditions: Conditions | None = None,
    cooperation: tuple = (None, None, None),
) -> Scenario:
    sim = spec.simulation
    options = SimulationOptions(
        dt=sim.dt,
        t_end=t_end,
        record_interval=sim.record_interval,
        formation_threshold=sim.formation_threshold,
        transient=sim.transient,
        estimation_threshold=sim.estimation_threshold,
        divergence=DivergenceCriteria(**sim.divergence.model_dump()),
        lost_threshold=sim.lost_threshold,
        control_period=sim.control_period,
    )
    baseline = BaselineReading(spec.baseline)
    eso, gains_label = _eso(spec.eso)
    hgo = HGO(spec.hgo.gain)
    observers = {"eso": eso, "hgo": hgo, "none": NoObserver()}
    paper_defs = {
        "SC-ESO": ("eso", "sc"),
        "ESO": ("eso", "baseline"),
        "HGO": ("hgo", "baseline"),
        "none": ("none", "baseline"),
    }
    schemes = []
    for i, ref in enumerate(spec.schemes):
        if isinstance(ref, str):
            name, (obs, sat) = ref, paper_defs[ref]
            kind = baseline.saturation if sat == "baseline" else _SATURATION[sat]
            controller = _backstepping(spec.controller, spec.sc, kind)
            schemes.append(Scheme(name, observers[obs], controller))
            continue
        # a scheme's own gains replace the file's; its own classes were built in _resolve
        if (i, "observer") in built:
            observer = built[(i, "observer")]
        elif ref.observer == "eso" and ref.eso is not None:
            observer = _eso(ref.eso)[0]
        elif ref.observer == "hgo" and ref.hgo is not None:
            observer = HGO(ref.hgo.gain)
        else:
            observer = observers[ref.observer]
        if (i, "controller") in built:
            controller = built[(i, "controller")]
        else:
            sat = ref.saturation
            kind = baseline.saturation if sat == "baseline" else _SATURATION[sat]
            controller = _backstepping(ref.gains or spec.controller, ref.sc or spec.sc, kind)
        schemes.append(Scheme(ref.name, observer, controller))
    fleet = [Vessel(**v) for v in vessels]
    tau = [list(v.tau_max) for v in fleet]
    scale = _plant_scales(spec)
    choices = {
        "baseline_reading": baseline.value,
        "eso_gains": gains_label,
        "eso_gains_values": list(eso.gains),
        "eso_bandwidth_rad_s": spec.eso.bandwidth if gains_label == "bandwidth" else None,
        "tau_max": tau[0] if all(t == tau[0] for t in tau) else tau,
        "hgo_gain_Y": spec.hgo.gain,
        "plant_scale": scale[0] if all(s == scale[0] for s in scale) else scale,
        "cbar_reading": spec.cbar,
        "leader_heading": "continuous (unwrapped atan2 of the path tangent)",
        "theta_hat": "-Mbar z3",
        "metrics_integration": "trapezoidal rule over every RK4 step",
    }
    return Scenario(
        name=spec.name,
        vessels=tuple(fleet),
        path=path,
        schemes=tuple(schemes),
        options=options,
        cbar=CbarReading[spec.cbar.upper()],
        description=spec.description,
        choices=choices,
        reference=reference_of(spec, spec.name),
        conditions=conditions,
        formation=cooperation[0],
        network=cooperation[1],
        avoidance=cooperation[2],
    )


def _scheme_names(spec: ScenarioFile) -> list[str]:
    return [ref if isinstance(ref, str) else ref.name for ref in spec.schemes]


def _check_reference(spec: ScenarioFile, problems: _Problems) -> None:
    """[reference]: the paper's, or rows whose vessels and schemes this scenario has."""
    ref = spec.reference
    if ref is None:
        return
    if ref.paper is not None:
        if ref.rows or ref.schemes is not None or ref.title:
            problems.add(
                "reference",
                'paper = "fu2021" brings its own title, schemes and rows; expected either '
                "paper or title/schemes/rows",
            )
        return
    if not ref.rows or not ref.schemes:
        problems.add(
            "reference",
            'expected paper = "fu2021", or schemes = [...] and [[reference.rows]] '
            "(signal, vessel, method, values)",
        )
        return
    names = _scheme_names(spec)
    for i, name in enumerate(ref.schemes):
        if name not in names:
            problems.add(
                f"reference.schemes.{i + 1}",
                f"scheme {clip_text(repr(name))} is not in this scenario's schemes; expected "
                f"one of {clip_text(', '.join(names), 200)}",
            )
    if len(set(ref.schemes)) != len(ref.schemes):
        problems.add("reference.schemes", "a scheme is named twice; expected each once")
    for i, row in enumerate(ref.rows):
        at = f"reference.rows.{i + 1}"
        if row.vessel > len(spec.vessels):
            problems.add(
                f"{at}.vessel",
                f"vessel {row.vessel}, but this scenario has {len(spec.vessels)}; expected "
                f"1 to {len(spec.vessels)}",
            )
        if len(row.values) != len(ref.schemes):
            problems.add(
                f"{at}.values",
                f"{len(row.values)} values for {len(ref.schemes)} schemes; expected one "
                "per scheme of reference.schemes, in that order",
            )


def reference_of(spec: ScenarioFile, name: str):
    """The :class:`shoal.report.metrics.Reference` that ``spec`` declares (checked), or None."""
    from shoal.report.metrics import FU2021, Reference

    ref = spec.reference
    if ref is None:
        return None
    if ref.paper == "fu2021":
        return FU2021
    return Reference(
        title=ref.title or f"the reference of {name}",
        schemes=tuple(ref.schemes),
        rows=tuple((r.signal, r.vessel, r.method, tuple(r.values)) for r in ref.rows),
    )


def _plant_scales(spec: ScenarioFile) -> list:
    """Per vessel: the plant scale factor, or 'explicit' for a plant given as values."""
    out = []
    for v in spec.vessels:
        if v.plant is not None:
            out.append("explicit")
        elif v.plant_scale is not None:
            out.append(v.plant_scale)
        elif spec.fleet.plant is not None:
            out.append("explicit")
        else:
            out.append(spec.fleet.plant_scale if spec.fleet.plant_scale is not None else 1.0)
    return out


def parse_scenario(text: str, source: str = "<string>", overrides=None) -> Scenario:
    """Read a scenario from TOML text (see :func:`load_scenario`)."""
    return resolve(read_spec(source, text=text, overrides=overrides), source)


def load_scenario(path: str | FilePath, overrides: Mapping[str, Any] | None = None) -> Scenario:
    """Read, validate and resolve a scenario file into a :class:`shoal.Scenario`.

    Args:
        path: a TOML file, or the name of a bundled scenario (``"paper"``).
        overrides: dotted keys set before validation, e.g. ``{"simulation.t_end": 20}``.

    Raises:
        ScenarioFileError: naming the file, each bad field and what is expected.
    """
    file = find_scenario(path)
    return resolve(read_spec(file, overrides=overrides), str(file))
