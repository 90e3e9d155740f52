"""Actuators: how the commanded force becomes the applied one, per channel (surge, sway, yaw).

The command tau_c of the controller passes a dead band, the saturation [tau_min, tau_max]
(Eq. 38) and a first-order lag with a rate limit::

    tau_s = clip(db(tau_c), tau_min, tau_max),   db(x) = 0 if |x| < dead_band else x
    dtau/dt = clip((tau_s - tau) / T, -rate_limit, rate_limit)

with tau, the applied force, part of the plant's state (integrated with RK4). T = 0 (no
lag) applies tau_s at once, as today; a rate limit needs a lag (T > 0). The analytic step
responses are tau(t) = tau_s (1 - exp(-t / T)) without, and a ramp of slope rate_limit
while (tau_s - tau) / T > rate_limit with it (Fossen 2021, Sec. 9.? thruster dynamics; MSS
and PythonVehicleSimulator model propeller lag the same way, T_n = 0.1 s for the Otter).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Actuators"]


def _triple(name: str, value, allow_inf: bool = False) -> tuple[float, float, float]:
    if isinstance(value, int | float) and not isinstance(value, bool):
        value = (value, value, value)
    try:
        vals = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"Actuators.{name} must be a number or 3 numbers, got {value!r}") from None
    if len(vals) != 3:
        raise ValueError(f"Actuators.{name} must have 3 values (surge, sway, yaw), got {value!r}")
    for v in vals:
        if math.isnan(v) or v < 0 or (math.isinf(v) and not allow_inf):
            raise ValueError(f"Actuators.{name} must be >= 0 (and finite), got {value!r}")
    return vals  # type: ignore[return-value]


@dataclass(frozen=True)
class Actuators:
    """Actuator dynamics per channel (surge N, sway N, yaw N m).

    Attributes:
        time_constant: first-order lag T (s); 0: no lag.
        rate_limit: largest |dtau/dt| (N/s, N/s, N m/s); inf: none (needs T > 0).
        dead_band: commands with |tau_c| below this give no force (N, N, N m); 0: none.
    """

    time_constant: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rate_limit: tuple[float, float, float] = (math.inf, math.inf, math.inf)
    dead_band: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "time_constant", _triple("time_constant", self.time_constant))
        object.__setattr__(self, "rate_limit", _triple("rate_limit", self.rate_limit, True))
        object.__setattr__(self, "dead_band", _triple("dead_band", self.dead_band))
        for j, axis in enumerate(("surge", "sway", "yaw")):
            if math.isfinite(self.rate_limit[j]) and self.time_constant[j] == 0:
                raise ValueError(
                    f"Actuators.rate_limit of {axis} needs a lag: set time_constant of {axis} "
                    "> 0 (e.g. 0.1 s), or remove the rate limit"
                )
            if self.rate_limit[j] == 0:
                raise ValueError(f"Actuators.rate_limit of {axis} must be positive")

    @property
    def dynamic(self) -> bool:
        """Whether the applied force is a state (some channel has a lag)."""
        return any(t > 0 for t in self.time_constant)
