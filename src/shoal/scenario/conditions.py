"""The scenario file's conditions, their sections and how they resolve: ``[environment]``
(seed, series interval, current, wind, waves), ``[sensors.*]``, ``[actuators]`` and the
hulls become a
:class:`shoal.model.conditions.Conditions`, with every problem named at its dotted field
(rates and latencies in whole steps of dt, each spectrum's parameters, a rate limit's lag,
the dead band under the limits); a rule only a dataclass checks is reported at its field.
"""

from __future__ import annotations

import dataclasses
import math
import re
from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BeforeValidator,
    Field,
    PlainValidator,
)

from shoal.engine.options import (
    MAX_STEPS,
    _record_ratio_problem,
    step_count,
)
from shoal.environment import waves as _waves
from shoal.environment import wind as _wind
from shoal.environment.current import Current
from shoal.environment.waves import Waves
from shoal.environment.wind import Wind
from shoal.model.actuators import Actuators
from shoal.model.conditions import MAX_SERIES_POINTS, Conditions
from shoal.model.geometry import CYBERSHIP2_HULL, Hull
from shoal.model.sensors import SensorChannel, Sensors
from shoal.scenario.quantities import (
    _M,
    NonNegative,
    Num,
    Positive,
    _bounded,
    _either,
    _Model,
    _number_in,
    _tag_str_or_table,
    _triple_in,
    clip_text,
)

if TYPE_CHECKING:
    from shoal.scenario.files import _Problems  # the problems' collector
    from shoal.scenario.schema import ScenarioFile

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


_AXES = ("surge", "sway", "yaw")


def _make(cls, at: str, problems: _Problems, **values):
    """``cls(**values)``; its ValueError (which names ``Class.field``) as a problem of that
    dotted field (the schema has checked each value: this catches what the model adds)."""
    try:
        return cls(**values)
    except ValueError as exc:
        m = re.match(r"^\w+\.(\w+)", str(exc))
        field = f"{at}.{m[1]}" if m and m[1] in values else at
        problems.add(field, str(exc))
        return None


def _hull(ref, at: str, problems: _Problems) -> Hull | None:
    if ref is None:
        return CYBERSHIP2_HULL
    if isinstance(ref, str):
        if ref not in HULLS:
            problems.add(
                at,
                f"unknown hull {clip_text(repr(ref))}; expected one of {', '.join(HULLS)} or a "
                "table of length, beam, draft, frontal_area, lateral_area",
            )
            return None
        return HULLS[ref]
    assert isinstance(ref, HullSpec)
    return _make(Hull, at, problems, **ref.model_dump())


def _whole_steps(value: float, dt: float) -> int | None:
    """value / dt as a whole number of steps (>= 1), or None if it is not one."""
    if _record_ratio_problem(value, dt):
        return None
    return step_count(value, dt)


def _check_waves(w, at: str, problems: _Problems) -> bool:
    """The spectrum's parameters, every problem at once (the model checks them too but says
    only the first): hs and tp; for Pierson-Moskowitz hs (with or without tp) or wind_speed.
    Returns whether they are fine."""
    before = len(problems.items)
    if w.spectrum == "pierson-moskowitz":
        if w.wind_speed is not None:
            for key in ("hs", "tp"):
                if getattr(w, key) is not None:
                    problems.add(
                        f"{at}.{key}",
                        "a Pierson-Moskowitz sea is given by hs (and tp), or by wind_speed; "
                        f"expected one of the two, got both ({key} and wind_speed)",
                    )
        elif w.hs is None:
            problems.add(
                f"{at}.hs",
                "required field is missing: spectrum = 'pierson-moskowitz' needs hs (m, with "
                "or without tp) or wind_speed (m/s at 19.5 m)",
            )
    else:
        if w.wind_speed is not None:
            problems.add(
                f"{at}.wind_speed",
                f"spectrum = {w.spectrum!r} is given by hs and tp; wind_speed is for "
                "spectrum = 'pierson-moskowitz'",
            )
        for key, what in (("hs", "significant wave height (m)"), ("tp", "peak period (s)")):
            if getattr(w, key) is None:
                problems.add(
                    f"{at}.{key}",
                    f"required field is missing (the {what}); spectrum = {w.spectrum!r} needs "
                    "hs and tp",
                )
    if w.gamma is not None and w.spectrum != "jonswap":
        problems.add(
            f"{at}.gamma",
            f"gamma is JONSWAP's peak enhancement; expected spectrum = 'jonswap' (got "
            f"{w.spectrum!r}) or no gamma",
        )
    if w.n_directions > 1 and w.spreading is None:
        problems.add(
            f"{at}.n_directions",
            f"{w.n_directions} directions need a spreading exponent; expected spreading "
            "(e.g. 2) or n_directions = 1 (long-crested waves)",
        )
    if w.spreading is not None and w.n_directions == 1:
        problems.add(
            f"{at}.spreading",
            "spreading needs several directions; expected n_directions > 1 (e.g. 10), or no "
            "spreading (long-crested waves)",
        )
    return len(problems.items) == before


def _sensor(spec, at: str, dt: float, t_end: float, problems: _Problems) -> SensorChannel:
    if spec is None:
        return SensorChannel()
    if spec.rate is not None:
        period = 1.0 / spec.rate
        steps = _whole_steps(period, dt)
        if steps is None:
            k = max(1, round(period / dt)) if math.isfinite(period / dt) else 1
            problems.add(
                f"{at}.rate",
                f"{spec.rate:g} Hz is a sample every {period:.6g} s, {period / dt:.6g} steps of "
                f"simulation.dt ({dt:g} s); expected a rate whose period is a whole number of "
                f"steps (1 / rate a whole multiple of dt), e.g. {1.0 / (k * dt):.6g} Hz",
            )
        elif period > t_end:
            problems.add(
                f"{at}.rate",
                f"{spec.rate:g} Hz is one sample every {period:g} s, longer than t_end "
                f"({t_end:g} s); expected at least 1 / t_end",
            )
    if spec.latency > 0:
        if _whole_steps(spec.latency, dt) is None:
            problems.add(
                f"{at}.latency",
                f"{spec.latency:g} s is {spec.latency / dt:.6g} steps of simulation.dt "
                f"({dt:g} s); expected a whole number of steps (a whole multiple of dt)",
            )
        elif spec.latency >= t_end:
            problems.add(
                f"{at}.latency",
                f"{spec.latency:g} s: no measurement would arrive before t_end ({t_end:g} s); "
                "expected a latency below t_end",
            )
    channel = _make(SensorChannel, at, problems, **spec.model_dump())
    return channel if channel is not None else SensorChannel()


def _actuators(spec, tau_max: list, problems: _Problems) -> Actuators | None:
    rate = tuple(math.inf if r == "none" else r for r in spec.rate_limit)
    need_lag = [a for a, r, t in zip(_AXES, rate, spec.time_constant, strict=True)
                if math.isfinite(r) and t == 0]  # fmt: skip
    if need_lag:
        problems.add(
            "actuators.rate_limit",
            f"a rate limit needs a lag: time_constant of {', '.join(need_lag)} is 0; expected "
            "actuators.time_constant > 0 there (e.g. 0.1 s), or rate_limit 'none'",
        )
    least = [min(t[j] for t in tau_max) for j in range(3)]
    mute = [f"{a} ({d:g} >= {m:g})" for a, d, m in zip(_AXES, spec.dead_band, least, strict=True)
            if d >= m]  # fmt: skip
    if mute:
        problems.add(
            "actuators.dead_band",
            f"at or above the actuator limit tau_max in {', '.join(mute)}: that thruster would "
            "never act; expected a dead band below tau_max",
        )
    if need_lag:
        return None
    return _make(
        Actuators,
        "actuators",
        problems,
        time_constant=tuple(spec.time_constant),
        rate_limit=rate,
        dead_band=tuple(spec.dead_band),
    )


def resolve_conditions(
    spec: ScenarioFile, t_end: float, n_steps: int, problems: _Problems
) -> Conditions | None:
    """The scenario's :class:`Conditions`, or None when the file has none of [environment],
    [sensors], [actuators] and a hull (the paper's idealised world)."""
    env, sens, act = spec.environment, spec.sensors, spec.actuators
    hull_refs = [v.hull if v.hull is not None else spec.fleet.hull for v in spec.vessels]
    hull_fields = [
        f"vessels.{i + 1}.hull" if v.hull is not None else "fleet.hull"
        for i, v in enumerate(spec.vessels)
    ]
    if env is None and sens is None and act is None and all(h is None for h in hull_refs):
        return None
    dt = spec.simulation.dt
    ok = 1 <= n_steps <= MAX_STEPS  # else dt is reported already; rates need a sane dt
    parts: dict[str, Any] = {}
    if env is not None:
        parts["seed"] = env.seed
        parts["series_interval"] = env.series_interval
        ratio = t_end / env.series_interval
        points = math.ceil(ratio) + 2 if math.isfinite(ratio) else math.inf  # the engine's grid
        if not points <= MAX_SERIES_POINTS:
            problems.add(
                "environment.series_interval",
                f"{env.series_interval:g} s gives {points:.4g} grid points of the current's and "
                f"wind's series over t_end = {t_end:g} s; expected at most "
                f"{MAX_SERIES_POINTS:,} (a larger interval: they vary slowly, 0.1 s is the "
                "default)",
            )
        if env.current is not None:
            parts["current"] = _make(
                Current, "environment.current", problems, **env.current.model_dump()
            )
        if env.wind is not None:
            parts["wind"] = _make(Wind, "environment.wind", problems, **env.wind.model_dump())
            nyquist = 0.5 / env.series_interval
            if env.wind.gust is not None and env.wind.gust_max_frequency > nyquist:
                problems.add(
                    "environment.wind.gust_max_frequency",
                    f"{env.wind.gust_max_frequency:g} Hz is above half the sampling rate of "
                    f"the wind's series ({nyquist:g} Hz, environment.series_interval = "
                    f"{env.series_interval:g} s); expected at most {nyquist:g} Hz, or "
                    f"series_interval at most {0.5 / env.wind.gust_max_frequency:g} s",
                )
        if env.waves is not None:
            parts["waves"] = (
                _make(Waves, "environment.waves", problems, **env.waves.model_dump())
                if _check_waves(env.waves, "environment.waves", problems)
                else None
            )
    if sens is not None and ok:
        parts["sensors"] = Sensors(
            **{
                name: _sensor(getattr(sens, name), f"sensors.{name}", dt, t_end, problems)
                for name in Sensors.CHANNELS
            }
        )
    if act is not None:
        tau_max = [v.tau_max if v.tau_max is not None else spec.fleet.tau_max
                   for v in spec.vessels]  # fmt: skip
        parts["actuators"] = _actuators(act, tau_max, problems)
    hulls = [_hull(ref, at, problems) for ref, at in zip(hull_refs, hull_fields, strict=True)]
    if all(h is not None for h in hulls):
        parts["hull"] = hulls[0] if all(h == hulls[0] for h in hulls) else tuple(hulls)
    if any(v is None for v in parts.values()):
        return None  # its problems are reported
    return _make(Conditions, "environment", problems, **parts)
