"""Wind: mean speed and direction, gusts and slow variation, and its loads on a vessel.

(Skeleton: the dataclass's fields are the contract shared by the scenario file and the
engine; the coefficient tables, the series and the compiled load are added by the wind
work.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from shoal.environment._check import count, non_negative, positive

__all__ = ["Wind"]

GUST_SPECTRA = ("harris", "norsok")
COEFFICIENTS = ("isherwood", "blendermann")


@dataclass(frozen=True)
class Wind:
    """Wind over the sea at 10 m height.

    Attributes:
        speed: mean wind speed U_10 (m/s).
        direction: mean direction beta_w (rad, earth frame, from north towards east), the
            direction the air moves **towards** (a wind "from the north" has direction pi).
        gust: gust spectrum, "harris" or "norsok", or None for no gusts.
        gust_components: number of sinusoids summed for the gusts.
        slow_speed_std: standard deviation (m/s) of the slowly varying speed
            (first-order Gauss-Markov, :mod:`shoal.environment.processes`); 0: none.
        slow_speed_time_constant: its correlation time (s).
        slow_direction_std: standard deviation (rad) of the slowly varying direction; 0: none.
        slow_direction_time_constant: its correlation time (s).
        coefficients: "isherwood" (Isherwood 1972, merchant ships) or "blendermann"
            (Blendermann 1994, by vessel type).
        blendermann_type: the Blendermann vessel type (with coefficients = "blendermann").
        air_density: rho_a (kg/m^3).
    """

    speed: float
    direction: float = 0.0
    gust: str | None = None
    gust_components: int = 100
    slow_speed_std: float = 0.0
    slow_speed_time_constant: float = 10.0
    slow_direction_std: float = 0.0
    slow_direction_time_constant: float = 10.0
    coefficients: str = "isherwood"
    blendermann_type: str = "research vessel"
    air_density: float = 1.224

    def __post_init__(self) -> None:
        non_negative("Wind", "speed", self.speed)
        if not (math.isfinite(self.direction) and abs(self.direction) <= 100.0):
            raise ValueError(f"Wind.direction must be an angle in rad, got {self.direction!r}")
        if self.gust is not None and self.gust not in GUST_SPECTRA:
            raise ValueError(f"Wind.gust must be one of {GUST_SPECTRA} or None, got {self.gust!r}")
        count("Wind", "gust_components", self.gust_components, 1, 10_000)
        non_negative("Wind", "slow_speed_std", self.slow_speed_std)
        positive("Wind", "slow_speed_time_constant", self.slow_speed_time_constant)
        non_negative("Wind", "slow_direction_std", self.slow_direction_std)
        positive("Wind", "slow_direction_time_constant", self.slow_direction_time_constant)
        if self.coefficients not in COEFFICIENTS:
            raise ValueError(
                f"Wind.coefficients must be one of {COEFFICIENTS}, got {self.coefficients!r}"
            )
        positive("Wind", "air_density", self.air_density)
