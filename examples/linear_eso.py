"""A linear extended state observer (LESO) written outside shoal, run through shoal's engine.

This file shows the observer interface of :mod:`shoal.control.observers` used from
user code: nothing in shoal is edited, the observer is a frozen dataclass
subclass of :class:`shoal.Observer` whose three kernels are plain
``@shoal.kernel`` functions.

Model and observer
------------------
Per vessel, in the earth frame, shoal's control model (Fu et al. 2021, Eq. 3)::

    Mbar(psi) eta_ddot + Cbar(psi, eta_dot) eta_dot + theta = R(psi) tau

reads, with the nominal Mbar and Cbar,

    eta_ddot = G + B tau + F,   G = -Mbar^-1 Cbar(eta_dot) eta_dot,  B = Mbar^-1 R,
                                F = -Mbar^-1 theta  (the extended state).

The LESO has the structure of shoal's nonlinear ESO (Eq. 9) with the fal
injections replaced by linear ones, gains placed by bandwidth (Gao 2003)::

    e1     = z1 - eta
    z1_dot = z2 - L1 e1
    z2_dot = z3 + G + B tau - L2 e1
    z3_dot = -L3 e1
    theta_hat = -Mbar z3

    (L1, L2, L3) = (3 w0, 3 w0^2, w0^3)

z1 estimates eta (m, m, rad), z2 eta_dot (m/s, m/s, rad/s), z3 F (m/s^2, m/s^2,
rad/s^2); theta_hat is in N, N, N m. w0 is the observer bandwidth (rad/s);
L1, L2, L3 are in 1/s, 1/s^2, 1/s^3. With e = z - (eta, eta_dot, F) the error
dynamics are e_dot = A e - (0, 0, F_dot) with characteristic polynomial
s^3 + L1 s^2 + L2 s + L3 = (s + w0)^3: every pole at -w0 for every axis.
Initial state: z1(0) = eta(0), z2(0) = z3(0) = 0, as shoal's ESO.

In its linear zone (|e1| < delta) shoal's ESO is exactly this observer with
L_i = lambda_i / delta_i^(1 - beta); tests/test_plugin.py checks that.

From a scenario file (relative to the file's folder; ``custom_schemes.toml`` does this)::

    observer = { class = "./linear_eso.py:LinearESO", w0 = 4.0 }

Run it::

    python examples/linear_eso.py [FOLDER]      # default ./shoal-results/linear-eso

It simulates the paper scenario with the schemes SC-ESO (shoal's) and SC-LESO
(this observer, same controller), prints the tracking metrics and writes
shoal's result files (timeseries.nc, metrics.csv/json, provenance.json) to FOLDER.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from dataclasses import dataclass

import numpy as np

import shoal
from shoal.model.vessel import cbar_mul, mbar_inv_mul, mbar_mul

# ---------------------------------------------------------------------------
# Kernels. p = [L1, L2, L3]; model = shoal's nominal model vector;
# meas = [x, y, psi, x_dot, y_dot, psi_dot, cos psi, sin psi]; z = [z1, z2, z3] (9,).
# ---------------------------------------------------------------------------


@shoal.kernel
def leso_init(p, model, meas, z):
    """z1(0) = eta(0), z2(0) = z3(0) = 0."""
    for j in range(3):
        z[j] = meas[j]
        z[3 + j] = 0.0
        z[6 + j] = 0.0


@shoal.kernel
def leso_estimate(p, model, z, meas, theta_hat):
    """theta_hat = -Mbar(psi) z3 (N, N, N m)."""
    a0, a1, a2 = mbar_mul(model, meas[6], meas[7], z[6], z[7], z[8])
    theta_hat[0] = -a0
    theta_hat[1] = -a1
    theta_hat[2] = -a2


@shoal.kernel
def leso_derivative(p, model, t, z, meas, tau, dz):
    """dz/dt of the LESO (see the module docstring)."""
    l1 = p[0]
    l2 = p[1]
    l3 = p[2]
    c = meas[6]
    s = meas[7]
    # G + B tau = Mbar^-1 (R tau - Cbar(eta_dot) eta_dot), nominal model
    cb0, cb1, cb2 = cbar_mul(model, c, s, meas[3], meas[4], meas[5], meas[3], meas[4], meas[5])
    rt0 = c * tau[0] - s * tau[1]
    rt1 = s * tau[0] + c * tau[1]
    g0, g1, g2 = mbar_inv_mul(model, c, s, rt0 - cb0, rt1 - cb1, tau[2] - cb2)
    g = (g0, g1, g2)
    for j in range(3):
        e1 = z[j] - meas[j]
        dz[j] = z[3 + j] - l1 * e1
        dz[3 + j] = z[6 + j] + g[j] - l2 * e1
        dz[6 + j] = -l3 * e1


_KERNELS = shoal.ObserverKernels(leso_init, leso_estimate, leso_derivative)


@dataclass(frozen=True)
class LinearESO(shoal.Observer):
    """Linear ESO with bandwidth gains (3 w0, 3 w0^2, w0^3), per vessel, earth frame.

    Attributes:
        w0: observer bandwidth (rad/s), > 0; every error pole sits at -w0.
        name: label for provenance records.
    """

    w0: float = 3.0
    name: str = "LESO"
    n_parameters = 3

    def __post_init__(self) -> None:
        object.__setattr__(self, "w0", float(self.w0))
        if not (self.w0 > 0 and math.isfinite(self.w0)):
            raise ValueError(f"LinearESO bandwidth w0 must be a positive rad/s, got {self.w0}")

    @property
    def gains(self) -> tuple[float, float, float]:
        """(L1, L2, L3) = (3 w0, 3 w0^2, w0^3) (1/s, 1/s^2, 1/s^3)."""
        w = self.w0
        return (3.0 * w, 3.0 * w * w, w * w * w)

    @property
    def n_states(self) -> int:
        return 9

    def parameters(self) -> np.ndarray:
        return np.array(self.gains, dtype=np.float64)

    def kernels(self) -> shoal.ObserverKernels:
        return _KERNELS

    def describe(self) -> dict:
        return {"observer": self.name, "w0_rad_s": self.w0, "gains": list(self.gains)}


# ---------------------------------------------------------------------------
# The paper scenario with SC-ESO and SC-LESO
# ---------------------------------------------------------------------------

COLUMNS = ["scheme", "vessel", "iae_x", "iae_y", "iae_ve", "time_to_formation"]


def leso_scenario(w0: float = 3.0, **paper_kwargs) -> shoal.Scenario:
    """The paper scenario with two schemes: SC-ESO and SC-LESO (same controller)."""
    scenario = shoal.paper_scenario(**paper_kwargs)
    sc_eso = next(s for s in scenario.schemes if s.name == "SC-ESO")
    schemes = [sc_eso, shoal.Scheme("SC-LESO", LinearESO(w0=w0), sc_eso.controller)]
    return dataclasses.replace(scenario, schemes=schemes)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "folder", nargs="?", default="./shoal-results/linear-eso", help="output folder"
    )
    parser.add_argument("--w0", type=float, default=3.0, help="LESO bandwidth (rad/s)")
    args = parser.parse_args(argv)

    scenario = leso_scenario(args.w0)
    result = shoal.run_scenario(scenario)
    result.raise_on_divergence()
    table = shoal.metrics_table(result)[COLUMNS]
    print(table.to_string(index=False))
    folder = shoal.write_results(result, args.folder, scenario)
    print(f"results written to {folder}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
