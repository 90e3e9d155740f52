"""The conditions of a run: the sea (current, wind, waves), the sensors, the actuators and
the vessels' hulls, with the seed of their random parts.

A :class:`~shoal.engine.options.Run` without conditions (``conditions=None``) is the
paper's idealised world: exact measurements, the actuator clip only, the disturbance model
alone. With conditions, the engine compiles a kernel whose plant includes the loads and
whose loop measures through the sensors and applies the force through the actuators
(:mod:`shoal.engine.kernel`). Every random element is seeded from ``seed``: the same seed,
the same sea and the same noise, on every run and thread count.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from shoal.environment.current import Current
from shoal.environment.waves import Waves
from shoal.environment.wind import Wind
from shoal.model.actuators import Actuators
from shoal.model.geometry import CYBERSHIP2_HULL, Hull
from shoal.model.sensors import Sensors

__all__ = ["Conditions", "MAX_SERIES_POINTS"]

MAX_SERIES_POINTS = 2_000_000
"""Most grid points of a run's current and wind series (ceil(t_end / series_interval) + 2;
32 MB a run), checked by the scenario file and by the engine."""


@dataclass(frozen=True)
class Conditions:
    """What a run's vessels meet besides the paper's disturbance.

    Attributes:
        current: the ocean current, or None.
        wind: the wind, or None.
        waves: the sea state, or None.
        sensors: the instruments (noise, bias, rates, latency), or None for exact
            measurements.
        actuators: lag, rate limit and dead band, or None for the clip only.
        hull: the vessels' geometry (one for all, or one per vessel).
        seed: seeds every random part (>= 0).
        series_interval: grid interval (s) of the current's and wind's time series, which
            the engine interpolates linearly.
    """

    current: Current | None = None
    wind: Wind | None = None
    waves: Waves | None = None
    sensors: Sensors | None = None
    actuators: Actuators | None = None
    hull: Hull | Sequence[Hull] = CYBERSHIP2_HULL
    seed: int = 0
    series_interval: float = 0.1

    def __post_init__(self) -> None:
        if (
            isinstance(self.seed, bool)
            or not isinstance(self.seed, int)
            or not (0 <= self.seed < 2**63)
        ):
            raise ValueError(
                f"Conditions.seed must be a whole number in [0, 2^63), got {self.seed!r}"
            )
        if not (isinstance(self.series_interval, int | float) and self.series_interval > 0):
            raise ValueError(
                f"Conditions.series_interval must be a positive time (s), got "
                f"{self.series_interval!r}"
            )
        if not isinstance(self.hull, Hull):
            object.__setattr__(self, "hull", tuple(self.hull))

    def hulls(self, n_vessels: int) -> tuple[Hull, ...]:
        """One hull per vessel."""
        if isinstance(self.hull, Hull):
            return (self.hull,) * n_vessels
        if len(self.hull) != n_vessels:
            raise ValueError(f"Conditions.hull has {len(self.hull)} hulls for {n_vessels} vessels")
        return tuple(self.hull)

    def summary(self) -> str:
        """One line per element present, in words and units (for the command line)."""
        deg = math.degrees
        lines = []
        c = self.current
        if c is not None:
            text = f"current {c.speed:g} m/s towards {deg(c.direction):.0f} deg"
            if c.varies:
                text += (f", varying (speed std {c.speed_std:g} m/s, direction std "
                         f"{deg(c.direction_std):.3g} deg)")  # fmt: skip
            lines.append(text)
        w = self.wind
        if w is not None:
            text = f"wind {w.speed:g} m/s towards {deg(w.direction):.0f} deg, {w.coefficients}"
            if w.gust:
                text += f", {w.gust} gusts"
            lines.append(text)
        sea = self.waves
        if sea is not None:
            crest = "long-crested" if sea.spreading is None else f"spreading s = {sea.spreading:g}"
            text = (f"waves {sea.spectrum}, Hs {sea.significant_height:.3g} m, peak period "
                    f"{2 * math.pi / sea.peak_frequency:.3g} s towards "
                    f"{deg(sea.direction):.0f} deg, {sea.n_components} components, {crest}"
                    f"{', drift' if sea.drift else ''}")  # fmt: skip
            lines.append(text)
        if self.sensors is not None and not self.sensors.exact:
            units = {"position": "m", "heading": "rad", "velocity": "m/s", "yaw_rate": "rad/s"}
            parts = []
            for name in self.sensors.CHANNELS:
                ch = getattr(self.sensors, name)
                if ch.exact:
                    continue
                bits = [f"{name.replace('_', ' ')} noise {ch.noise_std:g} {units[name]}"]
                if ch.bias_walk:
                    bits.append(f"bias walk {ch.bias_walk:g}")
                if ch.rate:
                    bits.append(f"{ch.rate:g} Hz")
                if ch.latency:
                    bits.append(f"latency {ch.latency:g} s")
                parts.append(" ".join(bits))
            lines.append("sensors: " + "; ".join(parts))
        a = self.actuators
        if a is not None:
            bits = []
            if a.dynamic:
                bits.append("lag " + "/".join(f"{t:g}" for t in a.time_constant) + " s")
            if any(math.isfinite(x) for x in a.rate_limit):
                bits.append("rate limit " + "/".join(f"{x:g}" for x in a.rate_limit))
            if any(a.dead_band):
                bits.append("dead band " + "/".join(f"{x:g}" for x in a.dead_band))
            lines.append("actuators: " + (", ".join(bits) or "the clip only"))
        lines.append(f"seed {self.seed}")
        return "\n".join(lines)
