"""The scenario file's schema: Pydantic models of every section and field with their bounds,
numbers written with pi and deg, and errors that name the file, the dotted field and what is
expected.
"""

from __future__ import annotations

import difflib
import math
import re
import types
import typing
from collections.abc import Mapping
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    Field,
    ValidationError,
    field_validator,
)

from shoal.guidance.path import (
    MAX_LENGTH,
    MAX_SPEED,
    MIN_RADIUS,
    MIN_SPEED,
)
from shoal.model.disturbances import MONOMIALS
from shoal.model.vessel import (
    PARAMETER_SETS,
)
from shoal.scenario.conditions import (
    ActuatorsSpec,
    EnvironmentSpec,
    HullRef,
    SensorsSpec,
)
from shoal.scenario.cooperation import AvoidanceSpec, FormationSpec, NetworkSpec
from shoal.scenario.quantities import (
    MAX_MAGNITUDE,
    Angle,
    NonNegative,
    Num,
    Pose,
    Positive,
    PosTriple,
    Vec2or3,
    Vec3,
    _bounded,
    _either,
    _Model,
    _tag_str_or_list,
    _tag_str_or_table,
    clip_text,
    parse_quantity,
)

__all__ = [
    "ScenarioFileError",
    "ScenarioFile",
    "PAPER_SCHEME_NAMES",
    "MAX_RECORD_BYTES",
    "MAX_MAGNITUDE",
    "clip_text",
    "parse_quantity",
]


PAPER_SCHEME_NAMES = ("SC-ESO", "ESO", "HGO", "none")
MAX_RECORD_BYTES = 4 * 2**30
"""Most memory the recorded time series of a scenario may need (bytes)."""
_BOM = "\ufeff"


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
    # formation (shoal.report.metrics: 5 m, the paper's spacing, is a neighbour's place)
    lost_threshold: Positive = 5.0
    # s: sampled-data control (measurement, observer, controller every T_c, the command held
    # in between); omitted: continuous control
    control_period: Positive | None = None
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
    coriolis: Literal["printed", "full"] = Field(
        "printed",
        description="printed: the paper's C(nu); full: C_RB + C_A (needs mass and xg)",
    )
    mass: NonNegative = Field(0.0, description="rigid-body mass m (kg), for coriolis = full")
    xg: Num = Field(0.0, description="centre of gravity's x in the body frame (m)")
    # nonlinear damping (Skjetne et al. 2004), hydrodynamic derivatives as published
    x_uu: Num = Field(0.0, description="X|u|u (kg/m)")
    x_uuu: Num = Field(0.0, description="Xuuu (kg s/m^2)")
    y_vv: Num = Field(0.0, description="Y|v|v (kg/m)")
    y_rv: Num = Field(0.0, description="Y|r|v (kg)")
    y_vr: Num = Field(0.0, description="Y|v|r (kg)")
    y_rr: Num = Field(0.0, description="Y|r|r (kg m)")
    n_vv: Num = Field(0.0, description="N|v|v (kg)")
    n_rv: Num = Field(0.0, description="N|r|v (kg m)")
    n_vr: Num = Field(0.0, description="N|v|r (kg m)")
    n_rr: Num = Field(0.0, description="N|r|r (kg m^2)")


ParameterRef = _either(
    ("~name", str),
    ("~table", VesselParametersSpec),
    test=_tag_str_or_table,
    message=(
        f"expected the name of a parameter set ({', '.join(sorted(PARAMETER_SETS))}) "
        "or a table of m11, m22, m33, m23, m32, d11, d22, d33, d23, d32 (optionally coriolis, "
        "mass, xg and the nonlinear damping x_uu .. n_rr; shoal show vessels lists the sets)"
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
    # the geometry wind and wave loads need; given: the scenario has conditions
    hull: HullRef | None = None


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
    hull: HullRef | None = None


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
    """An observer-controller pair, each a built-in or a class of the user's (control.plugins).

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
    """[reference]: values to compare the results with (:class:`shoal.report.metrics.Reference`).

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
    # the sea, the instruments and the thrusters (shoal.model.conditions); none of them
    # given: the paper's idealised world (Scenario.conditions is None)
    environment: EnvironmentSpec | None = None
    sensors: SensorsSpec | None = None
    actuators: ActuatorsSpec | None = None
    # the fleet that communicates (formation law above, shoal.scenario.cooperation): the
    # links between the vessels and collision avoidance; omitted: none
    network: NetworkSpec | None = None
    avoidance: AvoidanceSpec | None = None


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
