"""Sensors: what the observer and controller see of a vessel.

Four instruments, each with white noise, a bias that walks, its own sample rate and a
latency (Fossen 2021, Ch. 11 and 13: GNSS and compass measurements with white noise and a
slowly varying bias):

- ``position``: GNSS north and east position (m);
- ``heading``: compass / GNSS heading (rad);
- ``velocity``: GNSS velocity over ground, north and east (m/s);
- ``yaw_rate``: rate gyro (rad/s).

A measurement sample of an instrument is taken every ``1/rate`` seconds (a whole number of
plant steps dt) of the true state ``latency`` seconds earlier (a whole number of steps),
and held until the next sample arrives::

    y[k] = x(t_k - latency) + b[k] + noise_std n[k],       n[k] ~ N(0, 1)
    b[k+1] = b[k] + bias_walk sqrt(T_s) m[k],              m[k] ~ N(0, 1), b[0] = 0

with T_s the sample period (b is a Wiener process of intensity bias_walk, units/sqrt(s),
sampled). Each vessel and component has its own stream of normals, a counter-based
generator keyed by the run's seed (:mod:`shoal.engine.rng`), so numbers do not depend on
the thread count or the order runs are made in. Before the first delayed sample arrives
(t < latency) the measurement is the first sample (the true state at t = 0). The true
state is always recorded as well (channels eta, nu; the measurements are eta_m, eta_dot_m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = ["SensorChannel", "Sensors"]


@dataclass(frozen=True)
class SensorChannel:
    """One instrument.

    Attributes:
        noise_std: standard deviation of the white noise per component (the channel's
            units: m, rad, m/s or rad/s).
        bias_walk: random-walk intensity of the bias (units/sqrt(s)); 0: no bias.
        rate: samples per second (Hz); None: every plant step.
        latency: delay between the state and its sample's arrival (s).
    """

    noise_std: float = 0.0
    bias_walk: float = 0.0
    rate: float | None = None
    latency: float = 0.0

    def __post_init__(self) -> None:
        for name in ("noise_std", "bias_walk", "latency"):
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, int | float)
                or not (math.isfinite(v) and v >= 0)
            ):
                raise ValueError(f"SensorChannel.{name} must be a finite number >= 0, got {v!r}")
        if self.rate is not None and not (
            isinstance(self.rate, int | float) and math.isfinite(self.rate) and self.rate > 0
        ):
            raise ValueError(f"SensorChannel.rate must be a positive rate in Hz, got {self.rate!r}")

    @property
    def exact(self) -> bool:
        """No noise, no bias, every step, no delay: the true value."""
        return (self.noise_std == 0 and self.bias_walk == 0 and self.rate is None
                and self.latency == 0)  # fmt: skip


@dataclass(frozen=True)
class Sensors:
    """The four instruments of every vessel (each vessel draws its own noise)."""

    position: SensorChannel = field(default_factory=SensorChannel)
    heading: SensorChannel = field(default_factory=SensorChannel)
    velocity: SensorChannel = field(default_factory=SensorChannel)
    yaw_rate: SensorChannel = field(default_factory=SensorChannel)

    CHANNELS = ("position", "heading", "velocity", "yaw_rate")

    @property
    def exact(self) -> bool:
        return all(getattr(self, name).exact for name in self.CHANNELS)
