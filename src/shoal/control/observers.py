"""Disturbance observers: the nonlinear ESO (Fu et al. 2021, Eq. 9), a HGO (Eq. 42), none.

Every observer estimates the earth-frame compound disturbance theta of Eq. 3,
``Mbar eta_ddot + Cbar eta_dot + theta = R tau`` (N, N, N m), from the measured
eta and eta_dot and the applied force tau, with the *nominal* vessel model.

The observer interface
----------------------
An observer is an :class:`Observer`: a number of states, a parameter vector and
three Numba functions (:class:`ObserverKernels`) with these signatures, all
arrays 1-D contiguous float64, results written into the last argument::

    init(p, model, meas, z)                  z(0) from the first measurement
    estimate(p, model, z, meas, theta_hat)   theta_hat (3,) from the state
    derivative(p, model, t, z, meas, tau, dz)  dz/dt
    update(p, model, t, period, z, meas, tau)  optional: z(t + period), in place

An observer with an ``update`` kernel is a discrete-time one: it needs a control period
(``SimulationOptions.control_period``); at each sample the engine computes theta_hat from
z, the controller's command and the applied tau, then calls ``update`` once with that
sample's measurement and tau (``period`` in s); its ``derivative`` is not used. Without
``update`` the observer is a continuous-time one: under sampled control its ODE is
integrated with the plant, with the measurement and force held between samples.

``p`` is the observer's parameter vector, ``model`` the nominal model vector
(:func:`shoal.model.vessel.model_vector`), ``meas`` = [eta, eta_dot, cos psi, sin psi] (8,), ``tau``
the applied force (3,), ``t`` the time (s). Compile them with ``@shoal.kernel``
(``numba.njit`` with disk caching, the NumPy error model and no reference
counting: the functions must not allocate); the engine adds the signatures
:data:`INIT_SIGNATURE`, :data:`ESTIMATE_SIGNATURE`, :data:`DERIVATIVE_SIGNATURE`.
Set ``n_parameters`` to the length your kernels read, so that the engine can
check it (the kernels run without bounds checks).
See ``examples/linear_eso.py`` for an observer written outside shoal.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import types

from shoal.engine.jit import kernel
from shoal.model.vessel import cbar_mul, mbar_dot_mul, mbar_inv_mul, mbar_mul

__all__ = [
    "Observer",
    "ObserverKernels",
    "ESO",
    "HGO",
    "NoObserver",
    "fal",
    "bandwidth_gains",
    "PRINTED_ESO_GAINS",
    "INIT_SIGNATURE",
    "ESTIMATE_SIGNATURE",
    "DERIVATIVE_SIGNATURE",
    "UPDATE_SIGNATURE",
]

_vec = types.float64[::1]
INIT_SIGNATURE = types.void(_vec, _vec, _vec, _vec)
"""init(p, model, meas, z)."""
ESTIMATE_SIGNATURE = types.void(_vec, _vec, _vec, _vec, _vec)
"""estimate(p, model, z, meas, theta_hat)."""
DERIVATIVE_SIGNATURE = types.void(_vec, _vec, types.float64, _vec, _vec, _vec, _vec)
"""derivative(p, model, t, z, meas, tau, dz)."""
UPDATE_SIGNATURE = types.void(_vec, _vec, types.float64, types.float64, _vec, _vec, _vec)
"""update(p, model, t, period, z, meas, tau): a discrete-time observer's step."""

PRINTED_ESO_GAINS = (0.9, 3.0, 8.9)
"""lambda_1..3 as printed in Eq. 40. With beta = 0.5, delta = 0.1 the linear-zone
error polynomial s^3 + 2.846 s^2 + 9.487 s + 28.14 is not Hurwitz
(docs/reading-of-the-paper.md#eso-gains)."""


class ObserverKernels(NamedTuple):
    """The compiled functions of an observer (see the module docstring); ``update`` only
    for a discrete-time observer."""

    init: object
    estimate: object
    derivative: object
    update: object = None


class Observer(abc.ABC):
    """Base of every observer: ``n_states``, ``parameters()`` and ``kernels()``."""

    name: str = "observer"
    n_parameters: int | None = None
    """Length of ``parameters()`` the kernels expect (checked by the engine), or None."""

    @property
    @abc.abstractmethod
    def n_states(self) -> int:
        """Length of the observer's state vector z."""

    @abc.abstractmethod
    def parameters(self) -> np.ndarray:
        """The parameter vector p handed to the kernels (float64, 1-D)."""

    @abc.abstractmethod
    def kernels(self) -> ObserverKernels:
        """The compiled init, estimate and derivative functions."""

    def describe(self) -> dict:
        """Name and parameters, for provenance records."""
        return {"observer": self.name}


# ---------------------------------------------------------------------------
# Nonlinear extended state observer (Eq. 9)
# ---------------------------------------------------------------------------


@kernel
def fal(w, beta, delta):
    """fal(w, beta, delta) = |w|^beta sign(w) for |w| > delta, w / delta^(1 - beta) otherwise."""
    if abs(w) > delta:
        return math.copysign(abs(w) ** beta, w)
    return w / delta ** (1.0 - beta)


def bandwidth_gains(omega0: float = 3.0, beta: float = 0.5, delta: float = 0.1):
    """ESO gains placing the linear-zone error poles at -omega0 (triple).

    In the linear zone fal(e) = e / delta^(1 - beta), so
    lambda = delta^(1 - beta) (3 omega0, 3 omega0^2, omega0^3) gives the error
    polynomial (s + omega0)^3 (docs/reading-of-the-paper.md#eso-gains). omega0 in rad/s.
    """
    k = delta ** (1.0 - beta)
    return (k * 3 * omega0, k * 3 * omega0**2, k * omega0**3)


@kernel
def _eso_init(p, m, meas, z):
    for j in range(3):
        z[j] = meas[j]
        z[3 + j] = 0.0
        z[6 + j] = 0.0


@kernel
def _eso_estimate(p, m, z, meas, theta_hat):
    # z3 estimates F = -Mbar^-1 theta, so theta_hat = -Mbar z3
    c = meas[6]
    s = meas[7]
    a0, a1, a2 = mbar_mul(m, c, s, z[6], z[7], z[8])
    theta_hat[0] = -a0
    theta_hat[1] = -a1
    theta_hat[2] = -a2


@kernel
def _fal_parts(w, beta):
    """|w|^beta sign(w), with a square-root fast path for the usual beta = 0.5."""
    a = abs(w)
    if beta == 0.5:
        return math.copysign(math.sqrt(a), w)
    return math.copysign(a**beta, w)


@kernel
def _eso_derivative(p, m, t, z, meas, tau, dz):
    # p = [l1, l2, l3, beta, d1, d2, d3, d1^(beta-1), d2^(beta-1), d3^(beta-1)]
    l1, l2, l3, beta = p[0], p[1], p[2], p[3]
    c = meas[6]
    s = meas[7]
    # G + B tau = Mbar^-1 (R tau - Cbar(eta_dot) eta_dot)
    cb0, cb1, cb2 = cbar_mul(m, c, s, meas[3], meas[4], meas[5], meas[3], meas[4], meas[5])
    rt0 = c * tau[0] - s * tau[1]
    rt1 = s * tau[0] + c * tau[1]
    g0, g1, g2 = mbar_inv_mul(m, c, s, rt0 - cb0, rt1 - cb1, tau[2] - cb2)
    g = (g0, g1, g2)
    for j in range(3):
        e1 = z[j] - meas[j]
        a = abs(e1)
        # fal(e1, beta, d_k) for the three delta_k, sharing |e1|^beta
        big = _fal_parts(e1, beta) if a > min(p[4], min(p[5], p[6])) else 0.0
        f1 = big if a > p[4] else e1 * p[7]
        f2 = big if a > p[5] else e1 * p[8]
        f3 = big if a > p[6] else e1 * p[9]
        dz[j] = z[3 + j] - l1 * f1
        dz[3 + j] = z[6 + j] + g[j] - l2 * f2
        dz[6 + j] = -l3 * f3


_ESO_KERNELS = ObserverKernels(_eso_init, _eso_estimate, _eso_derivative)


@dataclass(frozen=True)
class ESO(Observer):
    """Third-order nonlinear extended state observer of Eq. 9, per vessel, earth frame.

    ::

        e1 = z1 - eta
        z1_dot = z2 - l1 fal(e1, beta, d1)
        z2_dot = z3 + G + B tau - l2 fal(e1, beta, d2),  G = -Mbar^-1 Cbar(eta_dot) eta_dot,
                                                         B = Mbar^-1 R
        z3_dot = -l3 fal(e1, beta, d3),                  theta_hat = -Mbar z3

    z1(0) = eta(0), z2(0) = z3(0) = 0. Default gains: :func:`bandwidth_gains`
    with omega0 = 3 rad/s (the printed gains, :data:`PRINTED_ESO_GAINS`,
    diverge).

    Attributes:
        gains: (lambda_1, lambda_2, lambda_3).
        beta: fal exponent in (0, 1).
        delta: fal linear-zone half widths (delta_1, delta_2, delta_3), > 0.
    """

    gains: tuple[float, float, float] = bandwidth_gains(3.0, 0.5, 0.1)
    beta: float = 0.5
    delta: tuple[float, float, float] = (0.1, 0.1, 0.1)
    name: str = "ESO"

    def __post_init__(self) -> None:
        object.__setattr__(self, "gains", tuple(float(g) for g in self.gains))
        object.__setattr__(self, "delta", tuple(float(d) for d in self.delta))
        if len(self.gains) != 3 or not all(g > 0 and math.isfinite(g) for g in self.gains):
            raise ValueError(f"ESO gains must be three positive numbers, got {self.gains}")
        if not 0 < self.beta < 1:
            raise ValueError(f"ESO beta must be in (0, 1), got {self.beta}")
        if len(self.delta) != 3 or not all(d > 0 for d in self.delta):
            raise ValueError(f"ESO delta must be three positive numbers, got {self.delta}")

    @classmethod
    def bandwidth(cls, omega0: float = 3.0, beta: float = 0.5, delta: float = 0.1) -> ESO:
        """ESO with :func:`bandwidth_gains` (poles at -omega0 in the linear zone)."""
        return cls(bandwidth_gains(omega0, beta, delta), beta, (delta, delta, delta))

    @classmethod
    def printed(cls) -> ESO:
        """ESO with the gains printed in Eq. 40 (0.9, 3, 8.9), beta 0.5, delta 0.1."""
        return cls(PRINTED_ESO_GAINS, 0.5, (0.1, 0.1, 0.1))

    n_parameters = 10

    @property
    def n_states(self) -> int:
        return 9

    def parameters(self) -> np.ndarray:
        scale = [d ** (self.beta - 1.0) for d in self.delta]
        return np.array([*self.gains, self.beta, *self.delta, *scale])

    def kernels(self) -> ObserverKernels:
        return _ESO_KERNELS

    def linear_zone_poles(self) -> np.ndarray:
        """Roots of s^3 + L1 s^2 + L2 s + L3 with L_i = lambda_i / delta_i^(1 - beta)."""
        L = [g / d ** (1 - self.beta) for g, d in zip(self.gains, self.delta, strict=True)]
        return np.roots([1.0, *L])

    def describe(self) -> dict:
        return {
            "observer": self.name,
            "gains": list(self.gains),
            "beta": self.beta,
            "delta": list(self.delta),
            "linear_zone_poles": [str(np.round(p, 4)) for p in self.linear_zone_poles()],
        }


# ---------------------------------------------------------------------------
# High-gain (disturbance) observer with the error dynamics of Eq. 42
# ---------------------------------------------------------------------------


@kernel
def _hgo_init(p, m, meas, z):
    y = p[0]
    c = meas[6]
    s = meas[7]
    a0, a1, a2 = mbar_mul(m, c, s, meas[3], meas[4], meas[5])
    z[0] = y * a0
    z[1] = y * a1
    z[2] = y * a2


@kernel
def _hgo_estimate(p, m, z, meas, theta_hat):
    y = p[0]
    c = meas[6]
    s = meas[7]
    a0, a1, a2 = mbar_mul(m, c, s, meas[3], meas[4], meas[5])
    theta_hat[0] = z[0] - y * a0
    theta_hat[1] = z[1] - y * a1
    theta_hat[2] = z[2] - y * a2


@kernel
def _hgo_derivative(p, m, t, z, meas, tau, dz):
    y = p[0]
    c = meas[6]
    s = meas[7]
    a0, a1, a2 = mbar_mul(m, c, s, meas[3], meas[4], meas[5])
    cb0, cb1, cb2 = cbar_mul(m, c, s, meas[3], meas[4], meas[5], meas[3], meas[4], meas[5])
    md0, md1, md2 = mbar_dot_mul(m, c, s, meas[5], meas[3], meas[4], meas[5])
    rt0 = c * tau[0] - s * tau[1]
    rt1 = s * tau[0] + c * tau[1]
    dz[0] = -y * (z[0] - y * a0) + y * (rt0 - cb0 + md0)
    dz[1] = -y * (z[1] - y * a1) + y * (rt1 - cb1 + md1)
    dz[2] = -y * (z[2] - y * a2) + y * (tau[2] - cb2 + md2)


_HGO_KERNELS = ObserverKernels(_hgo_init, _hgo_estimate, _hgo_derivative)


@dataclass(frozen=True)
class HGO(Observer):
    """Disturbance observer with exactly the error dynamics of Eq. 42.

    See docs/reading-of-the-paper.md#hgo.

    Eq. 42, d_hat_dot = Y (d - d_hat), needs the unknown d = theta. This
    Chen-type form is implementable from eta, eta_dot and tau::

        theta_hat = xi - Y Mbar eta_dot
        xi_dot    = -Y theta_hat + Y (R tau - Cbar(eta_dot) eta_dot + Mbar_dot eta_dot)

    and gives theta_hat_dot = Y (theta - theta_hat). xi(0) = Y Mbar eta_dot(0).

    Attributes:
        gain: Y (1/s), > 0. The paper gives none; 3 is the default (1-5 sensible).
    """

    gain: float = 3.0
    name: str = "HGO"

    def __post_init__(self) -> None:
        if not (self.gain > 0 and math.isfinite(self.gain)):
            raise ValueError(f"HGO gain Y must be a positive number (1/s), got {self.gain}")

    n_parameters = 1

    @property
    def n_states(self) -> int:
        return 3

    def parameters(self) -> np.ndarray:
        return np.array([self.gain])

    def kernels(self) -> ObserverKernels:
        return _HGO_KERNELS

    def describe(self) -> dict:
        return {"observer": self.name, "gain_Y": self.gain}


# ---------------------------------------------------------------------------
# No observer
# ---------------------------------------------------------------------------


@kernel
def _none_init(p, m, meas, z):
    pass


@kernel
def _none_estimate(p, m, z, meas, theta_hat):
    theta_hat[0] = 0.0
    theta_hat[1] = 0.0
    theta_hat[2] = 0.0


@kernel
def _none_derivative(p, m, t, z, meas, tau, dz):
    pass


_NONE_KERNELS = ObserverKernels(_none_init, _none_estimate, _none_derivative)


@dataclass(frozen=True)
class NoObserver(Observer):
    """theta_hat = 0: the controller runs without disturbance compensation."""

    name: str = "none"

    n_parameters = 1

    @property
    def n_states(self) -> int:
        return 0

    def parameters(self) -> np.ndarray:
        return np.zeros(1)

    def kernels(self) -> ObserverKernels:
        return _NONE_KERNELS
