"""A PD formation controller written outside shoal, for scenario files and Python.

Per vessel, in the earth frame, with the nominal model of shoal's control model
(Fu et al. 2021, Eq. 3), ``Mbar eta_ddot + Cbar eta_dot + theta = R tau``::

    e     = eta - eta_d                (heading wrapped to [-pi, pi))
    e_dot = eta_dot - eta_d_dot
    a     = eta_d_ddot - Kp e - Kd e_dot
    tau_c = R^T (Mbar a + Cbar(eta_dot) eta_dot + theta_hat)

so that with a perfect model and estimate the error obeys e_ddot + Kd e_dot + Kp e = 0
on each axis. Kp is in 1/s^2, Kd in 1/s. The defaults (natural frequency 0.3 rad/s,
damping 1) stay within the paper's actuator limits on its scenario. The velocity error
it reports (v_e) is e_dot.

From a scenario file (relative to the file's folder)::

    controller = { class = "./pd_controller.py:PDController", kp = 0.09, kd = 0.6 }

``examples/custom_schemes.toml`` uses it with the linear ESO of ``linear_eso.py``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

import shoal
from shoal.control.controllers import wrap_angle
from shoal.model.vessel import cbar_mul, mbar_mul


@shoal.kernel
def pd_control(p, model, t, meas, ref, theta_hat, out):
    """control(p, model, t, meas, ref, theta_hat, out); p = [Kp (3), Kd (3)]."""
    c = meas[6]
    s = meas[7]
    e0 = meas[0] - ref[0]
    e1 = meas[1] - ref[1]
    e2 = wrap_angle(meas[2] - ref[2])
    d0 = meas[3] - ref[3]
    d1 = meas[4] - ref[4]
    d2 = meas[5] - ref[5]
    a0 = ref[6] - p[0] * e0 - p[3] * d0
    a1 = ref[7] - p[1] * e1 - p[4] * d1
    a2 = ref[8] - p[2] * e2 - p[5] * d2
    m0, m1, m2 = mbar_mul(model, c, s, a0, a1, a2)
    cb0, cb1, cb2 = cbar_mul(model, c, s, meas[3], meas[4], meas[5], meas[3], meas[4], meas[5])
    g0 = m0 + cb0 + theta_hat[0]
    g1 = m1 + cb1 + theta_hat[1]
    g2 = m2 + cb2 + theta_hat[2]
    # R^T: earth-frame force to body frame
    out[0] = c * g0 + s * g1
    out[1] = -s * g0 + c * g1
    out[2] = g2
    out[3] = d0
    out[4] = d1
    out[5] = d2


def _triple(value, what: str) -> tuple[float, float, float]:
    values = (value,) * 3 if np.ndim(value) == 0 else tuple(value)
    values = tuple(float(v) for v in values)
    if len(values) != 3 or not all(v > 0 and math.isfinite(v) for v in values):
        raise ValueError(f"PDController {what} must be a positive number or three, got {value}")
    return values


@dataclass(frozen=True)
class PDController(shoal.Controller):
    """PD law with model feedforward and the observer's estimate (see the module docstring).

    Attributes:
        kp: position gains per axis (1/s^2), > 0; a number means the same on every axis.
        kd: velocity gains per axis (1/s), > 0.
        name: label for provenance records.
    """

    kp: tuple[float, float, float] = (0.09, 0.09, 0.09)
    kd: tuple[float, float, float] = (0.6, 0.6, 0.6)
    name: str = "PD"
    n_parameters = 6

    def __post_init__(self) -> None:
        object.__setattr__(self, "kp", _triple(self.kp, "kp"))
        object.__setattr__(self, "kd", _triple(self.kd, "kd"))

    def parameters(self) -> np.ndarray:
        """[Kp (3), Kd (3)]."""
        return np.array([*self.kp, *self.kd], dtype=np.float64)

    def kernel(self):
        return pd_control

    def describe(self) -> dict:
        return {"controller": self.name, "kp": list(self.kp), "kd": list(self.kd)}
