"""Waves: spectra, seeded components, first-order loads and the second-order mean drift.

(Skeleton: the dataclass's fields are the contract shared by the scenario file and the
engine; spectra, components and the compiled load are added by the waves work.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from shoal.environment._check import count, positive

__all__ = ["Waves"]

SPECTRA = ("jonswap", "pierson-moskowitz", "ittc")


@dataclass(frozen=True)
class Waves:
    """An irregular sea state.

    Attributes:
        spectrum: "jonswap" (Hs, Tp, gamma), "pierson-moskowitz" (Hs and Tp, or the wind
            speed at 19.5 m) or "ittc" (modified Pierson-Moskowitz, Hs and Tp).
        hs: significant wave height H_s (m).
        tp: peak period T_p (s).
        wind_speed: wind speed (m/s) that fixes a fully developed sea instead of hs and tp
            (Pierson-Moskowitz).
        gamma: JONSWAP peak enhancement; None: the DNV rule from hs and tp.
        direction: mean direction the waves travel towards (rad, from north towards east).
        spreading: cos^(2s) directional spreading exponent s; None: long-crested waves.
        n_frequencies: number of frequencies of the sum of components.
        n_directions: number of directions (with spreading).
        drift: whether the second-order mean drift force acts.
        water_density: rho (kg/m^3).
        gravity: g (m/s^2).
    """

    spectrum: str = "jonswap"
    hs: float | None = None
    tp: float | None = None
    wind_speed: float | None = None
    gamma: float | None = None
    direction: float = 0.0
    spreading: float | None = None
    n_frequencies: int = 30
    n_directions: int = 1
    drift: bool = True
    water_density: float = 1025.0
    gravity: float = 9.81

    def __post_init__(self) -> None:
        if self.spectrum not in SPECTRA:
            raise ValueError(f"Waves.spectrum must be one of {SPECTRA}, got {self.spectrum!r}")
        for name in ("hs", "tp", "wind_speed", "gamma", "spreading"):
            if getattr(self, name) is not None:
                positive("Waves", name, getattr(self, name))
        if not (math.isfinite(self.direction) and abs(self.direction) <= 100.0):
            raise ValueError(f"Waves.direction must be an angle in rad, got {self.direction!r}")
        count("Waves", "n_frequencies", self.n_frequencies, 1, 2000)
        count("Waves", "n_directions", self.n_directions, 1, 200)
        positive("Waves", "water_density", self.water_density)
        positive("Waves", "gravity", self.gravity)
