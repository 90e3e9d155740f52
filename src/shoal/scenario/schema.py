"""The scenario file's schema: Pydantic models of every section and field with their bounds,
numbers written with pi and deg, and errors that name the file, the dotted field and what is
expected.
"""

from __future__ import annotations

import dataclasses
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
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    PlainValidator,
    Tag,
    ValidationError,
    field_validator,
)

from shoal.environment import waves as _waves
from shoal.environment import wind as _wind
from shoal.environment.current import Current
from shoal.guidance.path import (
    MAX_LENGTH,
    MAX_SPEED,
    MAX_TURN,
    MIN_RADIUS,
    MIN_SPEED,
)
from shoal.model.conditions import Conditions
from shoal.model.disturbances import MONOMIALS
from shoal.model.geometry import CYBERSHIP2_HULL, Hull
from shoal.model.sensors import SensorChannel
from shoal.model.vessel import (
    PARAMETER_SETS,
)

__all__ = [
    "ScenarioFileError",
    "ScenarioFile",
    "PAPER_SCHEME_NAMES",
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


# ---------------------------------------------------------------------------
# The sea, the sensors, the actuators and the hull (shoal.model.conditions)
# ---------------------------------------------------------------------------


def _default(cls, name: str) -> Any:
    """The default of the dataclass field ``cls.name``: the file's default is the model's."""
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    return f.default_factory() if f.default is dataclasses.MISSING else f.default


def _direction(value: float) -> float:
    # bounded like the dataclasses' directions: a number of turns, not degrees by mistake
    if abs(value) > 100.0:
        raise ValueError(
            f"expected a direction in rad, at most 100 in size (e.g. '30 deg' or 'pi/4'); got "
            f"{value:.6g} rad"
        )
    return value


Direction = Annotated[Num, AfterValidator(_direction)]
_Std = NonNegative
_MAX_COUNT = 10**9


def _none_word(value: Any) -> Any:
    """The word "none" (any case) stands for no value (TOML has no null)."""
    return None if isinstance(value, str) and value.strip().lower() == "none" else value


class CurrentSpec(_Model):
    """[environment.current]: a uniform current (:class:`shoal.environment.current.Current`):
    speed (m/s), direction it flows towards (rad from north towards east, e.g. "30 deg"), and
    the slow variation of speed and direction (standard deviations, correlation times (s),
    limits; none: constant)."""

    speed: NonNegative = Field(description="the current's mean speed (m/s)")
    direction: Direction = _default(Current, "direction")
    speed_std: _Std = _default(Current, "speed_std")
    speed_time_constant: Positive = _default(Current, "speed_time_constant")
    speed_limit: Positive | None = _default(Current, "speed_limit")
    direction_std: _Std = _default(Current, "direction_std")
    direction_time_constant: Positive = _default(Current, "direction_time_constant")
    direction_limit: Positive | None = _default(Current, "direction_limit")


_Wind = _wind.Wind


class WindSpec(_Model):
    """[environment.wind]: the wind at 10 m (:class:`shoal.environment.wind.Wind`): mean speed
    (m/s), the direction the air moves towards (rad; a wind from the north has direction
    "180 deg"), gusts ("harris", "norsok" or "none"), slow variation, load coefficients."""

    speed: _bounded(ge=0, le=_wind.MAX_SPEED) = Field(description="the mean wind speed U_10 (m/s)")
    direction: Direction = _default(_Wind, "direction")
    gust: Annotated[
        Literal[_wind.GUST_SPECTRA] | None,  # type: ignore[valid-type]
        BeforeValidator(_none_word),
    ] = _default(_Wind, "gust")
    gust_components: Annotated[int, Field(strict=True, ge=1, le=10_000)] = _default(
        _Wind, "gust_components"
    )
    slow_speed_std: _bounded(ge=0, le=_wind.MAX_SPEED) = _default(_Wind, "slow_speed_std")
    slow_speed_time_constant: Positive = _default(_Wind, "slow_speed_time_constant")
    slow_direction_std: _bounded(ge=0, le=10) = _default(_Wind, "slow_direction_std")
    slow_direction_time_constant: Positive = _default(_Wind, "slow_direction_time_constant")
    coefficients: Literal[_wind.COEFFICIENTS] = _default(_Wind, "coefficients")  # type: ignore[valid-type]
    blendermann_type: Literal[_wind.BLENDERMANN_TYPES] = _default(  # type: ignore[valid-type]
        _Wind, "blendermann_type"
    )
    air_density: _bounded(gt=0, le=5) = _default(_Wind, "air_density")
    # Hz: the gusts' band; its top at most half the series' sampling rate (series_interval)
    gust_min_frequency: Positive = _default(_Wind, "gust_min_frequency")
    gust_max_frequency: _bounded(gt=0, le=1000) = _default(_Wind, "gust_max_frequency")


_Waves = _waves.Waves


class WavesSpec(_Model):
    """[environment.waves]: an irregular sea (:class:`shoal.environment.waves.Waves`): the
    spectrum with hs (m) and tp (s) (or, for "pierson-moskowitz", wind_speed (m/s)), the
    direction the waves travel towards (rad), spreading, components, mean drift."""

    spectrum: Literal[_waves.SPECTRA] = _default(_Waves, "spectrum")  # type: ignore[valid-type]
    hs: _bounded(gt=0, le=_waves.MAX_HS) | None = _default(_Waves, "hs")
    tp: _bounded(gt=0, le=_waves.MAX_TP) | None = _default(_Waves, "tp")
    wind_speed: Positive | None = _default(_Waves, "wind_speed")
    gamma: _bounded(ge=1, le=7) | None = _default(_Waves, "gamma")
    direction: Direction = _default(_Waves, "direction")
    spreading: Positive | None = _default(_Waves, "spreading")
    n_frequencies: Annotated[int, Field(strict=True, ge=1, le=2000)] = _default(
        _Waves, "n_frequencies"
    )
    n_directions: Annotated[int, Field(strict=True, ge=1, le=200)] = _default(
        _Waves, "n_directions"
    )
    drift: Annotated[bool, Field(strict=True)] = _default(_Waves, "drift")
    water_density: Positive = _default(_Waves, "water_density")
    gravity: Positive = _default(_Waves, "gravity")
    # rad/s: the components' band; omitted: from the spectrum
    omega_min: _bounded(gt=0, le=100) | None = _default(_Waves, "omega_min")
    omega_max: _bounded(gt=0, le=100) | None = _default(_Waves, "omega_max")


SEED_FROM_SAMPLE = "sample"
"""``environment.seed = "sample"`` in a sweep's [set]: each Monte-Carlo sample its own sea."""


def _seed_in(value: Any) -> Any:
    if value == SEED_FROM_SAMPLE:
        raise ValueError(
            "'sample' takes each Monte-Carlo sample's own sea, in a sweep file's [set] only "
            '("environment.seed" = "sample"); in a scenario file give a whole number >= 0'
        )
    return value


class EnvironmentSpec(_Model):
    """[environment]: the sea (current, wind, waves), the seed of every random part (sea and
    sensor noise) and the grid interval (s) of the current's and wind's time series."""

    seed: Annotated[int, BeforeValidator(_seed_in), Field(strict=True, ge=0, lt=2**63)] = 0
    series_interval: Positive = _default(Conditions, "series_interval")
    current: CurrentSpec | None = None
    wind: WindSpec | None = None
    waves: WavesSpec | None = None


class SensorSpec(_Model):
    """One instrument (:class:`shoal.model.sensors.SensorChannel`): white-noise standard
    deviation and bias random walk (its units, per sqrt(s)), rate (Hz; omitted: every step)
    and latency (s). 1 / rate and latency must be whole numbers of simulation.dt."""

    noise_std: NonNegative = _default(SensorChannel, "noise_std")
    bias_walk: NonNegative = _default(SensorChannel, "bias_walk")
    rate: Positive | None = _default(SensorChannel, "rate")
    latency: NonNegative = _default(SensorChannel, "latency")


class SensorsSpec(_Model):
    """[sensors.*]: GNSS position (m), heading (rad), GNSS velocity (m/s), gyro yaw rate (rad/s);
    an instrument left out measures exactly."""

    position: SensorSpec | None = None
    heading: SensorSpec | None = None
    velocity: SensorSpec | None = None
    yaw_rate: SensorSpec | None = None


def _rate_limit_in(value: Any) -> float | str:
    """A rate limit: a number > 0 (or a string with pi or deg), or "none" (no limit)."""
    if _none_word(value) is None:
        return "none"
    value = _number_in(value)
    if not isinstance(value, int | float) or not (math.isfinite(value) and 0 < value <= _M):
        raise ValueError(
            f"expected a rate limit > 0 (at most {_M:g}) or 'none' (no limit); got "
            f"{clip_text(repr(value))}"
        )
    return float(value)


NoneOrPositive = Annotated[float | str, PlainValidator(_rate_limit_in)]


class ActuatorsSpec(_Model):
    """[actuators]: per channel (a number, or [surge, sway, yaw]): the lag time_constant (s;
    0: none), rate_limit (N/s, N/s, N m/s; "none": no limit; needs a lag) and dead_band
    (N, N, N m)."""

    time_constant: Annotated[
        tuple[NonNegative, NonNegative, NonNegative], BeforeValidator(_triple_in)
    ] = (0.0, 0.0, 0.0)
    rate_limit: Annotated[
        tuple[NoneOrPositive, NoneOrPositive, NoneOrPositive], BeforeValidator(_triple_in)
    ] = ("none", "none", "none")
    dead_band: Annotated[
        tuple[NonNegative, NonNegative, NonNegative], BeforeValidator(_triple_in)
    ] = (0.0, 0.0, 0.0)


class HullSpec(_Model):
    """A hull given as values (:class:`shoal.model.geometry.Hull`; m, m^2)."""

    length: Positive = Field(description="length overall L_oa (m)")
    beam: Positive = Field(description="beam B (m)")
    draft: Positive = Field(description="draft T (m)")
    frontal_area: Positive = Field(description="frontal projected area above water (m^2)")
    lateral_area: Positive = Field(description="lateral projected area above water (m^2)")
    superstructure_area: NonNegative = _default(Hull, "superstructure_area")
    lateral_perimeter: NonNegative = _default(Hull, "lateral_perimeter")
    lateral_centroid: NonNegative = _default(Hull, "lateral_centroid")
    masts: Annotated[int, Field(strict=True, ge=0, le=1000)] = _default(Hull, "masts")
    centroid_height: NonNegative = _default(Hull, "centroid_height")
    centroid_offset: Num = _default(Hull, "centroid_offset")
    source: Annotated[str, Field(max_length=2000)] = "given in the scenario file"


HULLS = {"cybership2": CYBERSHIP2_HULL}
"""The hulls a scenario file may name (``[fleet] hull = "cybership2"``)."""
HULL_NAMES = tuple(HULLS)

HullRef = _either(
    ("~name", str),
    ("~table", HullSpec),
    test=_tag_str_or_table,
    message=(
        f"expected the name of a hull ({', '.join(HULL_NAMES)}) or a table of length, beam, "
        "draft, frontal_area, lateral_area (and the optional Hull fields)"
    ),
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
