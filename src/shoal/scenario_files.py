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
                                       # { class = ..., ...keyword arguments } (shoal.plugins)

    [simulation]                       # dt, t_end (default: the path's duration),
    dt = 0.01                          # record_interval, formation_threshold, transient,
    t_end = "100 pi"                   # estimation_threshold, lost_threshold (m, 5),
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
    parameters = "cybership2-fu2021"   # a set of shoal.vessel.PARAMETER_SETS, or a table m11..d32
    plant_scale = 1.05                 # plant = scale x parameters (or plant = a set or a table)
    tau_max = [10, 10, 5]              # actuator limits (N, N, N m)
    nu0 = [0, 0, 0]                    # initial [u, v, r]
    disturbance = "paper"              # "paper", "none" or {tau_g, tau_d, sines}

    [[vessels]]                        # one table per follower; may override any fleet key
    eta0 = [-10, 46, "1 deg"]          # initial [x, y, psi]
    offset = [0, 0, 0]                 # formation offset in the leader frame (or formation.offsets)

    [formation]                        # offsets = [[x, y, psi], ...], min_separation (m)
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
:mod:`shoal.path`, t_end / dt counted exactly and at most
:data:`shoal.simulation.MAX_STEPS`, the records within :data:`MAX_RECORD_BYTES`,
every mass matrix positive definite and the nominal one symmetric
(:func:`shoal.vessel.mass_matrix_problem`). A UTF-8 byte-order mark is dropped,
and user text echoed in a message is capped (:func:`clip_text`).
"""

from __future__ import annotations

import contextlib
import difflib
import importlib.resources
import json
import math
import re
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path as FilePath
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    ValidationError,
    field_validator,
)

from .controllers import Backstepping
from .disturbances import MONOMIALS, NO_DISTURBANCE, PAPER_DISTURBANCE, DisturbanceModel
from .observers import ESO, HGO, PRINTED_ESO_GAINS, NoObserver, bandwidth_gains
from .path import (
    MAX_LENGTH,
    MAX_SPEED,
    MAX_TURN,
    MIN_RADIUS,
    MIN_SPEED,
    SEG_PSI0,
    SEG_X0,
    SEG_Y0,
    Arc,
    Line,
)
from .path import Path as LeaderPath
from .plugins import PluginError, absolute_ref, build, probe
from .saturation import SaturationKind
from .scenarios import BaselineReading, Scenario, Scheme, Vessel
from .simulation import (
    MAX_STEPS,
    RECORD_BYTES,
    DivergenceCriteria,
    SimulationOptions,
    _record_ratio_problem,
    count_text,
    run_cost,
    step_count,
)
from .vessel import (
    PARAMETER_SETS,
    CbarReading,
    VesselParameters,
    mass_matrix_problem,
    model_vector,
)

__all__ = [
    "ScenarioFileError",
    "ScenarioFile",
    "load_scenario",
    "parse_scenario",
    "resolve",
    "read_spec",
    "bundled_scenarios",
    "bundled_path",
    "find_scenario",
    "dump_spec",
    "PAPER_SCHEME_NAMES",
    "MAX_STEPS",
    "MAX_RECORD_BYTES",
    "MAX_MAGNITUDE",
    "clip_text",
]

PAPER_SCHEME_NAMES = ("SC-ESO", "ESO", "HGO", "none")
MAX_RECORD_BYTES = 4 * 2**30
"""Most memory the recorded time series of a scenario may need (bytes)."""
MAX_MAGNITUDE = 1.0e15
"""Largest magnitude of any number in a scenario file: products of two stay far from overflow."""
_ECHO = 80  # characters of user text echoed in a message
_BOM = "\ufeff"


def clip_text(text: str, limit: int = _ECHO) -> str:
    """``text`` as is up to ``limit`` characters, else its start + ``"... (N characters)"``."""
    text = str(text)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text):,} characters)"


# ---------------------------------------------------------------------------
# Errors
# ---------------------------------------------------------------------------


class ScenarioFileError(ValueError):
    """A scenario file that cannot be used: every problem, each with its field.

    Attributes:
        source: the file (or ``"<string>"``).
        problems: ``(field, message)`` pairs; ``field`` is a dotted path
            (list items counted from 1), or ``"(file)"`` / ``"(toml)"`` for
            problems with the file as a whole.
    """

    def __init__(self, source: str, problems: list[tuple[str, str]]):
        # user text echoed whole could flood a terminal (a 100,000-character key or
        # file name): fields and sources are capped; messages cap their own echoes
        self.source = clip_text(source, 240)
        self.problems = [(clip_text(f, 160), clip_text(m, 2000)) for f, m in problems]
        super().__init__(str(self))

    def __reduce__(self):  # picklable (a Dask worker sends it back), as it is: not re-capped
        return (_restore_error, (type(self), self.source, self.problems))

    def __str__(self) -> str:
        n = len(self.problems)
        head = f"{self.source}: {n} problem{'s' if n != 1 else ''}"
        return head + "".join(f"\n  {field}: {msg}" for field, msg in self.problems)

    @property
    def fields(self) -> list[str]:
        return [f for f, _ in self.problems]


def _restore_error(cls, source: str, problems: list) -> ScenarioFileError:
    err = cls.__new__(cls)
    err.source, err.problems = source, list(problems)
    ValueError.__init__(err, str(err))
    return err


# ---------------------------------------------------------------------------
# Numbers with pi and deg
# ---------------------------------------------------------------------------

_QUANTITY = re.compile(
    r"^\s*(?P<sign>[+-])?\s*(?P<num>(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?)?\s*\*?\s*"
    r"(?P<unit>pi|deg)?\s*(/\s*(?P<den>(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?))?\s*$"
)
_QUANTITY_HELP = "a number, or a string such as '40 pi', '-pi/2' or '1 deg'"


def parse_quantity(text: str) -> float:
    """``"40 pi"`` -> 40 pi, ``"-pi/2"`` -> -pi/2, ``"1 deg"`` -> radians(1), ``"2.5"`` -> 2.5."""
    m = _QUANTITY.match(text)
    if not m or not (m["num"] or m["unit"]):
        raise ValueError(f"expected {_QUANTITY_HELP}, got {clip_text(repr(text))}")
    value = float(m["num"]) if m["num"] else 1.0
    if m["unit"] == "pi":
        value = value * math.pi
    elif m["unit"] == "deg":
        value = math.radians(value)
    if m["den"]:
        den = float(m["den"])
        if den == 0:
            raise ValueError(f"division by zero in {clip_text(repr(text))}")
        value = value / den
    if m["sign"] == "-":
        value = -value
    if not math.isfinite(value):  # "1e400", "1e308 pi"
        raise ValueError(f"{clip_text(repr(text))} overflows; expected a finite number")
    return value


def _number_in(value: Any) -> Any:
    if isinstance(value, bool):
        raise ValueError(f"expected {_QUANTITY_HELP}, got a boolean")
    if isinstance(value, str):
        return parse_quantity(value)
    return value


def _triple_in(value: Any) -> Any:
    """A single number stands for the same value on all three axes."""
    if isinstance(value, int | float | str) and not isinstance(value, bool):
        return [value, value, value]
    return value


def _bounded(**bounds) -> Any:
    """A number (or a string with pi or deg) within ``bounds`` (Pydantic's gt, ge, lt, le)."""
    return Annotated[float, BeforeValidator(_number_in), Field(strict=True, **bounds)]


_M = MAX_MAGNITUDE
Num = _bounded(ge=-_M, le=_M)
Positive = _bounded(gt=0, le=_M)
NonNegative = _bounded(ge=0, le=_M)
# positions (m) and headings (rad): beyond these float64 loses the engine's resolution
Coord = _bounded(ge=-MAX_LENGTH, le=MAX_LENGTH)
Angle = _bounded(ge=-MAX_TURN, le=MAX_TURN)
Vec3 = tuple[Num, Num, Num]
Pose = tuple[Coord, Coord, Angle]
Vec2or3 = Annotated[list[Num], Field(min_length=2, max_length=3)]
PosTriple = Annotated[tuple[Positive, Positive, Positive], BeforeValidator(_triple_in)]


def _either(*choices: tuple[str, Any], test, message: str):
    """A union whose member is picked by ``test(value)`` -> tag (errors name one member)."""
    members = tuple(Annotated[tp, Tag(tag)] for tag, tp in choices)
    return Annotated[
        typing.Union[members],  # noqa: UP007 (a runtime-built union)
        Discriminator(test, custom_error_type="invalid_choice", custom_error_message=message),
    ]


def _tag_str_or_table(value: Any) -> str | None:
    if isinstance(value, str):
        return "~name"
    if isinstance(value, Mapping | BaseModel):
        return "~table"
    return None


def _tag_str_or_list(value: Any) -> str | None:
    if isinstance(value, str):
        return "~name"
    if isinstance(value, list | tuple):
        return "~list"
    return None


class _Model(BaseModel):
    model_config = ConfigDict(
        extra="forbid", allow_inf_nan=False, frozen=True, validate_default=False
    )


# ---------------------------------------------------------------------------
# The schema
# ---------------------------------------------------------------------------


class DivergenceSpec(_Model):
    """When a run counts as diverged (see :class:`shoal.DivergenceCriteria`)."""

    max_speed: Positive = 50.0
    max_yaw_rate: Positive = 20.0
    max_position_error: Positive = 1.0e4
    max_observer_state: Positive = 1.0e6


class SimulationSpec(_Model):
    """Integration and recording settings (s, m, N)."""

    dt: Positive = 0.01
    t_end: Positive | None = None
    record_interval: NonNegative = 0.05
    formation_threshold: Positive = 0.5
    transient: NonNegative = 100.0
    estimation_threshold: Positive = 0.02
    # m: a vessel that formed and then went this far from its place has lost the
    # formation (shoal.metrics: 5 m, the paper's spacing, is a neighbour's place)
    lost_threshold: Positive = 5.0
    divergence: DivergenceSpec = DivergenceSpec()


class LineSpec(_Model):
    """A straight segment: ``length`` (m)."""

    type: Literal["line"]
    length: _bounded(gt=0, le=MAX_LENGTH) = Field(description="the segment's length (m)")
    start: Vec2or3 | None = None


class ArcSpec(_Model):
    """A circular arc: ``radius`` (m), ``angle`` (rad; north-east-down: > 0 turns to starboard
    (right, clockwise seen from above), < 0 to port)."""

    type: Literal["arc"]
    radius: _bounded(ge=MIN_RADIUS, le=MAX_LENGTH) = Field(description="radius (m)")
    angle: Angle = Field(description="turn angle (rad; > 0 left, < 0 right), e.g. '-pi'")
    start: Vec2or3 | None = None

    @field_validator("angle")
    @classmethod
    def _nonzero(cls, v: float) -> float:
        if v == 0:
            raise ValueError("an arc must turn: expected a non-zero angle (rad)")
        return v


def _segment_tag(value: Any) -> str | None:
    if isinstance(value, Mapping):
        kind = value.get("type")
        return {"line": "~line", "arc": "~arc"}.get(kind) if isinstance(kind, str) else None
    if isinstance(value, LineSpec):
        return "~line"
    if isinstance(value, ArcSpec):
        return "~arc"
    return None


Segment = _either(
    ("~line", LineSpec),
    ("~arc", ArcSpec),
    test=_segment_tag,
    message="expected a table with type = 'line' (length) or type = 'arc' (radius, angle)",
)


class PathSpec(_Model):
    """The virtual leader's path: a start pose and line/arc segments, at ``speed``.

    ``gap_tolerance`` (m) and ``heading_tolerance`` (rad) bound how far a
    segment's optional ``start`` may be from the previous segment's end.
    """

    start: Pose = Field(description="the leader's start pose [x (m), y (m), psi (rad)]")
    speed: _bounded(ge=MIN_SPEED, le=MAX_SPEED) = 1.0
    segments: list[Segment] = Field(
        min_length=1, description="[[path.segments]] tables of type line or arc"
    )
    gap_tolerance: Positive = 0.01
    heading_tolerance: Positive = 0.01


class VesselParametersSpec(_Model):
    """Explicit vessel coefficients (SI units, see :class:`shoal.VesselParameters`)."""

    m11: Positive
    m22: Positive
    m33: Positive
    m23: Num
    m32: Num
    d11: NonNegative
    d22: NonNegative
    d33: NonNegative
    d23: Num
    d32: Num
    source: str = "given in the scenario file"


ParameterRef = _either(
    ("~name", str),
    ("~table", VesselParametersSpec),
    test=_tag_str_or_table,
    message=(
        f"expected the name of a parameter set ({', '.join(sorted(PARAMETER_SETS))}) "
        "or a table of m11, m22, m33, m23, m32, d11, d22, d33, d23, d32"
    ),
)

_MonomialTerms = dict[Literal[MONOMIALS], Num]  # type: ignore[valid-type]


class ChannelTerms(_Model):
    """Coefficients of the velocity monomials, per channel (u, v, r, u^2, ..., r^3)."""

    surge: _MonomialTerms = {}
    sway: _MonomialTerms = {}
    yaw: _MonomialTerms = {}


class SineSpec(_Model):
    """amplitude sin(omega t + phase): N or N m, rad/s, rad."""

    amplitude: Num = Field(description="N or N m")
    omega: NonNegative = Field(description="rad/s")
    phase: Num = 0.0


_Sines = Annotated[list[SineSpec], Field(max_length=2)]


class ChannelSines(_Model):
    """At most two sinusoids per channel."""

    surge: _Sines = []
    sway: _Sines = []
    yaw: _Sines = []


class DisturbanceSpec(_Model):
    """tau_g (model uncertainty) and tau_d (environment), as in Eq. 36-37."""

    tau_g: ChannelTerms = ChannelTerms()
    tau_d: ChannelTerms = ChannelTerms()
    sines: ChannelSines = ChannelSines()


DisturbanceRef = _either(
    ("~name", Literal["paper", "none"]),
    ("~table", DisturbanceSpec),
    test=_tag_str_or_table,
    message="expected 'paper', 'none' or a table with tau_g, tau_d and sines",
)


class FleetSpec(_Model):
    """Defaults for every vessel; a vessel's own table overrides them."""

    parameters: ParameterRef = "cybership2-fu2021"
    plant_scale: Positive | None = None
    plant: ParameterRef | None = None
    tau_max: PosTriple = (10.0, 10.0, 5.0)
    nu0: Vec3 = (0.0, 0.0, 0.0)
    disturbance: DisturbanceRef = "paper"


class VesselSpec(_Model):
    """One follower: initial pose (and velocity), offset, and any fleet key overridden."""

    name: Annotated[str, Field(min_length=1, max_length=80)] | None = None
    eta0: Pose = Field(description="the initial pose [x (m), y (m), psi (rad)]")
    offset: Pose | None = None
    nu0: Vec3 | None = None
    parameters: ParameterRef | None = None
    plant_scale: Positive | None = None
    plant: ParameterRef | None = None
    tau_max: PosTriple | None = None
    disturbance: DisturbanceRef | None = None


class FormationSpec(_Model):
    """Offsets of the followers in the leader frame (m, m, rad), and their least spacing (m)."""

    offsets: list[Pose] | None = None
    min_separation: NonNegative = 1.0


class EsoSpec(_Model):
    """The nonlinear ESO (Eq. 9): gains, fal exponent beta and linear zones delta."""

    gains: _either(
        ("~name", Literal["bandwidth", "printed"]),
        ("~list", tuple[Positive, Positive, Positive]),
        test=_tag_str_or_list,
        message="expected 'bandwidth', 'printed' or three positive gains [l1, l2, l3]",
    ) = "bandwidth"
    bandwidth: Positive = 3.0
    beta: _bounded(gt=0, lt=1) = 0.5
    delta: PosTriple = (0.1, 0.1, 0.1)


class HgoSpec(_Model):
    """The HGO (Eq. 42): gain Y (1/s)."""

    gain: Positive = 3.0


class ControllerSpec(_Model):
    """Backstepping gains (Eq. 13-17): Kp, Kq and K (1/s), per axis."""

    kp: PosTriple = (10.0, 10.0, 10.0)
    kq: PosTriple = (10.0, 10.0, 10.0)
    k: PosTriple = (0.65, 1.0, 1.2)


class ScSpec(_Model):
    """The generalized SC function (Eq. 12): band w and bound p per axis, 0 < w < p."""

    w: PosTriple = (0.59, 0.59, 0.59)
    p: PosTriple = (0.6, 0.6, 0.6)


def _plugin_table(value: dict) -> dict:
    """A table {class = "...", **kwargs}: ``class`` a string, every number bounded."""
    if not isinstance(value.get("class"), str) or not value["class"].strip():
        raise ValueError(
            'a table here names a class: expected { class = "package.module:Class" or '
            '"./file.py:Class", ...keyword arguments }'
        )
    if len(value["class"]) > 1000:
        raise ValueError(f"class is {len(value['class'])} characters; expected at most 1000")

    def check(v, at):
        if isinstance(v, bool) or v is None:
            return
        if isinstance(v, int | float):
            if not (math.isfinite(v) and abs(v) <= MAX_MAGNITUDE):
                raise ValueError(
                    f"{at} = {v!r}; expected a finite number at most {MAX_MAGNITUDE:g} in size"
                )
        elif isinstance(v, list | tuple):
            for x in v:
                check(x, at)
        elif isinstance(v, Mapping):
            for k, x in v.items():
                check(x, f"{at}.{k}")

    for key, v in value.items():
        check(v, key)
    return dict(value)


def _plugin_ref(kind: str, builtins: tuple[str, ...]):
    """A scheme's observer or controller: a name (built-in, installed, or a class) or a table."""
    return _either(
        ("~name", Annotated[str, Field(min_length=1, max_length=1000)]),
        ("~table", Annotated[dict[str, Any], AfterValidator(_plugin_table)]),
        test=_tag_str_or_table,
        message=(
            f"expected a built-in {kind} ({', '.join(map(repr, builtins))}), an installed "
            f"plug-in's name, 'package.module:Class', './file.py:Class', or a table "
            "{ class = ..., ...keyword arguments }"
        ),
    )


class SchemeSpec(_Model):
    """An observer-controller pair, each a built-in or a class of the user's (shoal.plugins).

    ``observer``: 'eso', 'hgo', 'none', an installed plug-in's name (entry-point group
    ``shoal.observers``), ``"package.module:Class"``, ``"./file.py:Class"`` (relative to
    the scenario file), or a table ``{ class = ..., ...keyword arguments }``.
    ``controller``: 'backstepping' (the default) or a class, in the same forms.
    ``saturation`` (the backstepping law's S; ``"baseline"`` takes the S of the file's
    ``baseline`` reading). The scheme's own gains, replacing the file's: ``eso``, ``hgo``
    (for those observers), ``gains`` (kp, kq, k) and ``sc`` (w, p) for backstepping.
    """

    name: Annotated[str, Field(min_length=1, max_length=80)] = Field(
        description="the scheme's label"
    )
    observer: _plugin_ref("observer", ("eso", "hgo", "none")) = Field(
        description="'eso', 'hgo', 'none', a plug-in's name or a class"
    )
    controller: _plugin_ref("controller", ("backstepping",)) = "backstepping"
    saturation: Literal["sc", "identity", "clip", "baseline"] = "baseline"
    eso: EsoSpec | None = None
    hgo: HgoSpec | None = None
    gains: ControllerSpec | None = None
    sc: ScSpec | None = None


SchemeRef = _either(
    ("~name", Literal[PAPER_SCHEME_NAMES]),  # type: ignore[valid-type]
    ("~table", SchemeSpec),
    test=_tag_str_or_table,
    message=(
        "expected one of the paper's schemes ('SC-ESO', 'ESO', 'HGO', 'none') or a table "
        "{name, observer, controller, saturation, gains}"
    ),
)


class ReferenceRowSpec(_Model):
    """One row of a reference table: a signal of one vessel, a method, a value per scheme."""

    signal: Literal["x", "y", "psi", "ve"]
    vessel: Annotated[int, Field(ge=1, le=10_000)]
    method: Literal["IAE", "RMSE"]
    values: Annotated[list[_bounded()], Field(min_length=1)]


class ReferenceSpec(_Model):
    """[reference]: values to compare the results with (:class:`shoal.metrics.Reference`).

    ``paper = "fu2021"``: the paper's Table 3 and its claim checks. Or one's own
    table: a ``title``, the ``schemes`` the values belong to, and ``rows``.
    """

    paper: Literal["fu2021"] | None = None
    title: str = ""
    schemes: list[str] | None = None
    rows: list[ReferenceRowSpec] = []


class ScenarioFile(_Model):
    """A whole scenario file (see the module docstring for the layout)."""

    name: str = Field(description="a folder-safe identifier such as 'paper'")
    description: str = ""
    baseline: Literal["literal", "hard-clip", "observer-only"] = "literal"
    cbar: Literal["kinematic", "full"] = "kinematic"

    @field_validator("name")
    @classmethod
    def _folder_safe(cls, v: str) -> str:
        if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,79}", v):
            raise ValueError(
                "expected a folder-safe name: up to 80 letters, digits, '-', '_' or '.', "
                f"starting with a letter or digit; got {clip_text(repr(v))}"
            )
        return v

    schemes: Annotated[list[SchemeRef], Field(min_length=1)] = list(PAPER_SCHEME_NAMES)
    simulation: SimulationSpec = SimulationSpec()
    path: PathSpec = Field(description="the leader's path: [path] with start and segments")
    fleet: FleetSpec = FleetSpec()
    vessels: Annotated[list[VesselSpec], Field(min_length=1)] = Field(
        description="one [[vessels]] table per follower, each with eta0"
    )
    formation: FormationSpec = FormationSpec()
    eso: EsoSpec = EsoSpec()
    hgo: HgoSpec = HgoSpec()
    controller: ControllerSpec = ControllerSpec()
    sc: ScSpec = ScSpec()
    reference: ReferenceSpec | None = None


# ---------------------------------------------------------------------------
# Error formatting
# ---------------------------------------------------------------------------


def _dotted(loc: tuple) -> str:
    parts = []
    for p in loc:
        if isinstance(p, str) and p.startswith("~"):
            continue  # a union member's tag
        parts.append(str(p + 1) if isinstance(p, int) else clip_text(p))
    return ".".join(parts) or "(file)"


def _unwrap(tp) -> list:
    """The concrete types a field annotation may hold (through Annotated, unions, lists)."""
    origin = typing.get_origin(tp)
    if origin is Annotated:
        return _unwrap(typing.get_args(tp)[0])
    if origin in (typing.Union, types.UnionType):
        out = []
        for arg in typing.get_args(tp):
            out.extend(_unwrap(arg))
        return out
    return [tp]


def _model_at(loc: tuple):
    """The model class at ``loc`` in :class:`ScenarioFile`, or None."""
    current = [ScenarioFile]
    for part in loc:
        if isinstance(part, str) and part.startswith("~"):
            continue
        nxt = []
        for tp in current:
            if isinstance(tp, type) and issubclass(tp, BaseModel) and isinstance(part, str):
                f = tp.model_fields.get(part)
                if f is not None:
                    nxt.extend(_unwrap(f.annotation))
            elif typing.get_origin(tp) is list and isinstance(part, int):
                nxt.extend(_unwrap(typing.get_args(tp)[0]))
        current = nxt
    models = [t for t in current if isinstance(t, type) and issubclass(t, BaseModel)]
    return models[0] if len(models) == 1 else None


def _describe_input(value: Any) -> str:
    return clip_text(repr(value))


_PHRASES = (
    ("Input should be a valid number, unable to parse string as a number", "expected a number"),
    ("Input should be greater than or equal to", "expected a number >="),
    ("Input should be greater than", "expected a number >"),
    ("Input should be less than or equal to", "expected a number <="),
    ("Input should be less than", "expected a number <"),
    ("Input should be a valid", "expected a"),
    ("Input should be", "expected"),
    ("List should have", "expected"),
    ("Tuple should have", "expected"),
    ("String should have", "expected"),
    (" after validation", ""),
)


def _problems_from(exc: ValidationError) -> list[tuple[str, str]]:
    problems = []
    for err in exc.errors(include_url=False):
        loc = tuple(err["loc"])
        kind = err["type"]
        if kind == "extra_forbidden":
            model = _model_at(loc[:-1])
            key = str(loc[-1])
            if model is not None:
                allowed = list(model.model_fields)
                close = difflib.get_close_matches(key, allowed, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                msg = f"unknown key{hint}; expected one of: {', '.join(allowed)}"
            else:
                msg = "unknown key"
        elif kind == "missing" and loc and isinstance(loc[-1], int):
            loc = loc[:-1]
            msg = "too few items: expected 3 values"
        elif kind == "missing":
            model = _model_at(loc[:-1])
            field = model.model_fields.get(str(loc[-1])) if model is not None else None
            what = f" ({field.description})" if field is not None and field.description else ""
            msg = f"required field is missing{what}"
        elif kind == "value_error":
            msg = str(err["ctx"]["error"]) if "ctx" in err else err["msg"]
        else:
            msg = err["msg"]
            for old, new in _PHRASES:
                msg = msg.replace(old, new)
            if loc and loc[-1] == "[key]":
                loc = loc[:-1]
                msg = "unknown monomial: " + msg
            msg += f"; got {_describe_input(err.get('input'))}"
        problems.append((_dotted(loc), msg))
    return problems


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
    return VesselParameters(**ref.model_dump())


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
    every = 0
    if sim.record_interval > 0:
        if _record_ratio_problem(sim.record_interval, sim.dt):
            problems.add(
                "simulation.record_interval",
                f"must be a whole multiple of simulation.dt ({sim.dt:g} s); got "
                f"{sim.record_interval:g} s",
            )
        else:
            every = step_count(sim.record_interval, sim.dt)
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
            if offsets_list is None:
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
    known = [(o, f) for o, f in zip(offsets, offset_fields, strict=False) if o is not None]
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

    if problems.items:
        raise ScenarioFileError(source, problems.items)

    # every value is checked by now; the dataclasses check again (see resolve)
    return _build(spec, path, t_end, vessels, built)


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
    spec: ScenarioFile, path: LeaderPath, t_end: float, vessels: list[dict], built: dict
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
    """The :class:`shoal.metrics.Reference` that ``spec`` declares (checked), or None."""
    from .metrics import FU2021, Reference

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


# ---------------------------------------------------------------------------
# Bundled scenarios
# ---------------------------------------------------------------------------


def _bundle():
    return importlib.resources.files("shoal.bundled_scenarios")


def bundled_scenarios() -> dict[str, FilePath]:
    """The scenario files shipped with shoal: name -> path."""
    out = {}
    for item in sorted(_bundle().iterdir(), key=lambda p: p.name):
        if item.name.endswith(".toml"):
            out[item.name[: -len(".toml")]] = FilePath(str(item))
    return out


def bundled_path(name: str) -> FilePath:
    """The path of a bundled scenario (``"paper"`` -> ``.../paper.toml``)."""
    files = bundled_scenarios()
    if name not in files:
        raise ScenarioFileError(
            name,
            [("(file)", f"no bundled scenario of this name; expected one of {', '.join(files)}")],
        )
    return files[name]


def find_scenario(name_or_path: str | FilePath) -> FilePath:
    """The scenario file that ``name_or_path`` means: a file, or a bundled scenario.

    An argument is a path only when it names an existing file, or says it is
    one: a :class:`pathlib.Path`, a string with a path separator, starting
    with ``./`` or ending in ``.toml``. Otherwise it is the name of a bundled
    scenario (``shoal scenarios``), even where a folder of that name exists in
    the current folder. ``bundled:NAME`` always means the bundled scenario
    (for when a file named NAME exists here).

    Raises:
        ScenarioFileError: neither a file nor a bundled scenario of this name.
    """
    import os  # here: this function is the only user in this module

    text = str(name_or_path)
    if text.startswith("bundled:") and not isinstance(name_or_path, FilePath):
        return bundled_path(text[len("bundled:") :])
    p = FilePath(name_or_path)
    explicit = (
        isinstance(name_or_path, FilePath)
        or "/" in text
        or (os.sep != "/" and os.sep in text)
        or text.endswith(".toml")
    )
    try:
        is_file = p.is_file()
    except (OSError, ValueError):  # a name too long for the file system, or with a NUL
        is_file = False
    if explicit or is_file:
        return p
    files = bundled_scenarios()
    if text in files:
        return files[text]
    hint = ""
    with contextlib.suppress(OSError, ValueError):
        if p.is_dir():
            hint = f"; {text}/ here is a folder, and a scenario is a file"
    raise ScenarioFileError(
        text,
        [
            (
                "(file)",
                "no such file, and no bundled scenario of this name; bundled: "
                + ", ".join(files)
                + hint,
            )
        ],
    )


def dump_spec(spec: ScenarioFile) -> str:
    """The scenario as TOML with every default filled in (re-readable by :func:`read_spec`)."""
    data = spec.model_dump(mode="json", exclude_none=True)
    if spec.simulation.t_end is None:
        data["simulation"]["t_end"] = resolve(spec).options.t_end
    return to_toml(data)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v) if math.isfinite(v) else ("nan" if v != v else ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def _toml_key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def _is_table_array(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def to_toml(data: dict, prefix: str = "") -> str:
    """``data`` as TOML: scalars and short lists inline, nested dicts as [tables]."""
    lines, tables = [], []
    for k, v in data.items():
        if isinstance(v, dict) and v and any(isinstance(x, dict | list) for x in v.values()):
            tables.append((k, v))
        elif isinstance(v, dict) and not prefix:
            tables.append((k, v))
        elif _is_table_array(v):
            tables.append((k, v))
        else:
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for k, v in tables:
        name = f"{prefix}{_toml_key(k)}"
        if isinstance(v, dict):
            out += f"\n[{name}]\n" + to_toml(v, name + ".")
        else:
            for item in v:
                out += f"\n[[{name}]]\n" + to_toml(item, name + ".")
    return out
