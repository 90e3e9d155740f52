"""Ocean current: constant, or slowly varying in speed and direction (seeded).

The current is uniform in space (irrotational), with earth-frame velocity
``v_c = V_c [cos beta_c, sin beta_c]`` (north, east; m/s): ``beta_c`` is the direction the
water flows **towards**, from north towards east. In a vessel's body frame
``nu_c = R(psi)^T [v_c, 0] = [V_c cos(beta_c - psi), V_c sin(beta_c - psi), 0]`` (MSS
``otter.m``; PythonVehicleSimulator ``otter.py``).

It enters the plant through the relative velocity ``nu_r = nu - nu_c``: Coriolis,
damping and the velocity-dependent disturbance terms act on nu_r (Fossen 2021, Sec. 10.3,
the equations of relative motion, valid for an irrotational current), and

    nu_dot = nu_c_dot + M^-1 (tau + ... - C(nu_r) nu_r - D nu_r),
    nu_c_dot = -S(r) nu_c + R^T dv_c/dt = [r v_c, -r u_c, 0] + R^T dv_c/dt

(the current-acceleration term of MSS ``otter.m``: the body-frame current turns as the
vessel turns; dv_c/dt is the slow variation's). See :mod:`shoal.engine.kernel`.

For a constant irrotational current this is exact, also for the rigid-body Coriolis force:
in 3 DOF, C_RB(nu) nu is linear in (u, v) times r, so M_RB nu_dot + C_RB(nu) nu =
M_RB nu_r_dot + C_RB(nu_r) nu_r (Fossen 2021, the property behind the equations of relative
motion). For the slow variation it neglects the fluid's own acceleration force on the hull
(of order (m + added mass) dv_c/dt, small for correlation times of tens of seconds).

Slow variation (the Gauss-Markov structure of MSS's slowly varying wind block, used for the
current as in Fossen 2021, Sec. 10.3): speed ``V_c(t) = speed + x_V(t)`` and direction
``beta_c(t) = direction + x_beta(t)``, each x a first-order Gauss-Markov process
(:func:`shoal.environment.processes.gauss_markov`) with its standard deviation and
correlation time, saturated at its limit; the speed is kept >= 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shoal.environment._check import finite, non_negative, positive
from shoal.environment.processes import gauss_markov

__all__ = ["Current"]


@dataclass(frozen=True)
class Current:
    """A uniform ocean current.

    Attributes:
        speed: mean speed V_c (m/s).
        direction: mean direction beta_c the water flows towards (rad, from north
            towards east).
        speed_std: standard deviation of the slow speed variation (m/s); 0: constant.
        speed_time_constant: its correlation time (s).
        speed_limit: the variation is saturated at +-this (m/s); None: 3 speed_std.
        direction_std: standard deviation of the slow direction variation (rad); 0: constant.
        direction_time_constant: its correlation time (s).
        direction_limit: saturation of the direction variation (rad); None: 3 direction_std.
    """

    speed: float
    direction: float = 0.0
    speed_std: float = 0.0
    speed_time_constant: float = 100.0
    speed_limit: float | None = None
    direction_std: float = 0.0
    direction_time_constant: float = 100.0
    direction_limit: float | None = None

    def __post_init__(self) -> None:
        non_negative("Current", "speed", self.speed)
        if abs(finite("Current", "direction", self.direction)) > 100.0:
            raise ValueError(f"Current.direction must be an angle in rad, got {self.direction!r}")
        non_negative("Current", "speed_std", self.speed_std)
        positive("Current", "speed_time_constant", self.speed_time_constant)
        non_negative("Current", "direction_std", self.direction_std)
        positive("Current", "direction_time_constant", self.direction_time_constant)
        for name in ("speed_limit", "direction_limit"):
            if getattr(self, name) is not None:
                positive("Current", name, getattr(self, name))

    @property
    def varies(self) -> bool:
        """Whether the current changes in time."""
        return self.speed_std > 0 or self.direction_std > 0

    def speed_direction(self, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Speed (m/s) and direction (rad) on the uniform grid ``t`` (s, from 0), shape
        (len(t), 2); seeded by ``rng`` (drawn from only when the current varies)."""
        t = np.asarray(t, dtype=float)
        n = len(t)
        out = np.empty((n, 2))
        out[:, 0] = self.speed
        out[:, 1] = self.direction
        h = float(t[1] - t[0]) if n > 1 else 1.0
        if self.speed_std > 0:
            lim = self.speed_limit if self.speed_limit is not None else 3.0 * self.speed_std
            out[:, 0] += gauss_markov(n, h, self.speed_time_constant, self.speed_std, rng,
                                      x0=0.0, limit=lim)  # fmt: skip
            np.maximum(out[:, 0], 0.0, out=out[:, 0])
        if self.direction_std > 0:
            lim = (
                self.direction_limit if self.direction_limit is not None
                else 3.0 * self.direction_std
            )  # fmt: skip
            out[:, 1] += gauss_markov(n, h, self.direction_time_constant, self.direction_std,
                                      rng, x0=0.0, limit=lim)  # fmt: skip
        return out

    def series(self, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Earth-frame velocity [north, east] (m/s) on the grid ``t``, shape (len(t), 2)."""
        sd = self.speed_direction(t, rng)
        return np.stack([sd[:, 0] * np.cos(sd[:, 1]), sd[:, 0] * np.sin(sd[:, 1])], axis=1)


def body_current(speed: float, direction: float, psi: float) -> tuple[float, float]:
    """(u_c, v_c) = V_c (cos(beta_c - psi), sin(beta_c - psi)) (m/s): the current in the body
    frame of a vessel heading psi (rad)."""
    return speed * math.cos(direction - psi), speed * math.sin(direction - psi)
