"""Formation controllers: backstepping with saturation constraint (Fu et al. 2021, Eq. 13-17).

The controller interface
------------------------
A controller is a :class:`Controller`: a parameter vector and one Numba
function with the signature :data:`CONTROL_SIGNATURE`::

    control(p, model, t, meas, ref, theta_hat, out)

``p`` the controller's parameters, ``model`` the nominal model vector,
``t`` time (s), ``meas`` = [eta, eta_dot, cos psi, sin psi] (8,), ``ref`` = [eta_d, eta_d_dot,
eta_d_ddot] (9,), ``theta_hat`` (3,) the observer's estimate; it writes
``out`` = [tau_c (3,), v_e (3,)]: the commanded force (N, N, N m) and the
velocity error it regulates (m/s, m/s, rad/s; a controller without one writes
eta_dot - eta_d_dot). The plant then applies the actuator clip of Eq. 38.
Compile it with ``@shoal.kernel`` (see :mod:`shoal.control.observers`) and set
``n_parameters`` to the length it reads.

A controller that reads the other vessels (a coupled fleet) sets ``coupled = True``; its
kernel then has the signature :data:`COUPLED_CONTROL_SIGNATURE`::

    control(p, model, t, meas, ref, theta_hat, fleet, i, out)

``fleet`` (n_vessels, 8) holds every vessel's measurement as communicated to it (rows
like ``meas``) and ``i`` is the controlled vessel's index (its own row is ``fleet[i]``).
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass

import numpy as np
from numba import types

from shoal.control.saturation import SaturationKind, saturate_fast, saturate_value
from shoal.engine.jit import kernel
from shoal.model.vessel import cbar_mul, mbar_mul

__all__ = [
    "Controller",
    "Backstepping",
    "CONTROL_SIGNATURE",
    "COUPLED_CONTROL_SIGNATURE",
    "wrap_angle",
]

_vec = types.float64[::1]
CONTROL_SIGNATURE = types.void(_vec, _vec, types.float64, _vec, _vec, _vec, _vec)
"""control(p, model, t, meas, ref, theta_hat, out)."""
COUPLED_CONTROL_SIGNATURE = types.void(
    _vec, _vec, types.float64, _vec, _vec, _vec, types.float64[:, ::1], types.int64, _vec
)
"""control(p, model, t, meas, ref, theta_hat, fleet, i, out) of a coupled controller."""


class Controller(abc.ABC):
    """Base of every controller: ``parameters()`` and ``kernel()``."""

    name: str = "controller"
    n_parameters: int | None = None
    """Length of ``parameters()`` the kernel expects (checked by the engine), or None."""
    coupled: bool = False
    """Whether the kernel reads the fleet (:data:`COUPLED_CONTROL_SIGNATURE`)."""

    @abc.abstractmethod
    def parameters(self) -> np.ndarray:
        """The parameter vector p handed to the kernel (float64, 1-D)."""

    @abc.abstractmethod
    def kernel(self):
        """The compiled control function."""

    def describe(self) -> dict:
        return {"controller": self.name}


@kernel
def wrap_angle(a):
    """a wrapped to [-pi, pi) (rad)."""
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))


@kernel
def _backstepping(p, m, t, meas, ref, theta_hat, out):
    kind = int(p[0])
    c = meas[6]
    s = meas[7]
    e = (meas[0] - ref[0], meas[1] - ref[1], wrap_angle(meas[2] - ref[2]))
    # p = [kind, w(3), p(3), Kp(3), Kq(3), K(3), 1/(p - w)(3)]
    # v_d = eta_d_dot - K S(eta_e); v_d_dot = eta_d_ddot - K S'(eta_e) (eta_dot - eta_d_dot)
    s0, ds0 = saturate_fast(kind, e[0], p[1], p[4], p[16])
    s1, ds1 = saturate_fast(kind, e[1], p[2], p[5], p[17])
    s2, ds2 = saturate_fast(kind, e[2], p[3], p[6], p[18])
    vd0 = ref[3] - p[13] * s0
    vd1 = ref[4] - p[14] * s1
    vd2 = ref[5] - p[15] * s2
    ve0 = meas[3] - vd0
    ve1 = meas[4] - vd1
    ve2 = meas[5] - vd2
    vdd0 = ref[6] - p[13] * ds0 * (meas[3] - ref[3])
    vdd1 = ref[7] - p[14] * ds1 * (meas[4] - ref[4])
    vdd2 = ref[8] - p[15] * ds2 * (meas[5] - ref[5])
    cb0, cb1, cb2 = cbar_mul(m, c, s, vd0, vd1, vd2, vd0, vd1, vd2)
    mb0, mb1, mb2 = mbar_mul(m, c, s, vdd0, vdd1, vdd2)
    # Eq. 17: tau = R^T (Cbar(v_d) v_d + theta_hat - S(Kp eta_e) - S(Kq v_e) + Mbar v_d_dot)
    g0 = (
        cb0
        + theta_hat[0]
        - saturate_value(kind, p[7] * e[0], p[1], p[4], p[16])
        - saturate_value(kind, p[10] * ve0, p[1], p[4], p[16])
        + mb0
    )
    g1 = (
        cb1
        + theta_hat[1]
        - saturate_value(kind, p[8] * e[1], p[2], p[5], p[17])
        - saturate_value(kind, p[11] * ve1, p[2], p[5], p[17])
        + mb1
    )
    g2 = (
        cb2
        + theta_hat[2]
        - saturate_value(kind, p[9] * e[2], p[3], p[6], p[18])
        - saturate_value(kind, p[12] * ve2, p[3], p[6], p[18])
        + mb2
    )
    out[0] = c * g0 + s * g1
    out[1] = -s * g0 + c * g1
    out[2] = g2
    out[3] = ve0
    out[4] = ve1
    out[5] = ve2


@dataclass(frozen=True)
class Backstepping(Controller):
    """Backstepping formation law with a saturation function S (Eq. 13-17).

    ::

        eta_e   = eta - eta_d   (heading wrapped to [-pi, pi))
        v_d     = eta_d_dot - K S(eta_e),         v_e = eta_dot - v_d
        v_d_dot = eta_d_ddot - K diag(S'(eta_e)) (eta_dot - eta_d_dot)
        tau_c   = R^T (Cbar(v_d) v_d + theta_hat - S(Kp eta_e) - S(Kq v_e) + Mbar v_d_dot)

    S is the SC function of Eq. 12 (``saturation=SC``), the identity, or a clip
    at p; Cbar and Mbar use the nominal model and its Cbar reading.

    Attributes:
        kp, kq: position and velocity gains (per axis), > 0. Paper: 10.
        k: virtual-velocity gains diag(K) (1/s), > 0. Paper: (0.65, 1, 1.2).
        saturation: which S.
        w, p: SC band and bound per axis, 0 < w < p. Paper: 0.59, 0.6.
    """

    kp: tuple[float, float, float] = (10.0, 10.0, 10.0)
    kq: tuple[float, float, float] = (10.0, 10.0, 10.0)
    k: tuple[float, float, float] = (0.65, 1.0, 1.2)
    saturation: SaturationKind = SaturationKind.SC
    w: tuple[float, float, float] = (0.59, 0.59, 0.59)
    p: tuple[float, float, float] = (0.6, 0.6, 0.6)
    name: str = "backstepping"
    n_parameters = 19

    def __post_init__(self) -> None:
        for field in ("kp", "kq", "k", "w", "p"):
            value = getattr(self, field)
            if np.ndim(value) == 0:
                value = (value, value, value)
            value = tuple(float(v) for v in value)
            if len(value) != 3 or not all(v > 0 and math.isfinite(v) for v in value):
                raise ValueError(
                    f"Backstepping.{field} must be three positive numbers, got {value}"
                )
            object.__setattr__(self, field, value)
        object.__setattr__(self, "saturation", SaturationKind(self.saturation))
        for j in range(3):
            if not self.w[j] < self.p[j]:
                raise ValueError(
                    f"Backstepping: SC band w must be below the bound p on every axis, "
                    f"got w={self.w}, p={self.p}"
                )

    def parameters(self) -> np.ndarray:
        """[kind, w(3), p(3), kp(3), kq(3), k(3), 1/(p - w)(3)]."""
        inv_pw = [1.0 / (p - w) for w, p in zip(self.w, self.p, strict=True)]
        return np.array(
            [float(self.saturation), *self.w, *self.p, *self.kp, *self.kq, *self.k, *inv_pw]
        )

    def kernel(self):
        return _backstepping

    def describe(self) -> dict:
        return {
            "controller": self.name,
            "saturation": self.saturation.name,
            "kp": list(self.kp),
            "kq": list(self.kq),
            "k": list(self.k),
            "w": list(self.w),
            "p": list(self.p),
        }
