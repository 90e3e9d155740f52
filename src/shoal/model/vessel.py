"""3-DOF surge/sway/yaw vessel model (Fu et al. 2021, Eq. 1-3; Fossen 2011, ch. 6-7).

Body frame, per vessel::

    eta_dot = R(psi) nu                                   (Eq. 1)
    M nu_dot + C(nu) nu + D nu + tau_g = tau + tau_d      (Eq. 2)

with eta = [x, y, psi] (m, m, rad, earth frame, north-east-down) and
nu = [u, v, r] (m/s, m/s, rad/s, body frame). The earth-frame form used by the
observer and the controller is (Eq. 3)::

    Mbar(psi) eta_ddot + Cbar(psi, eta_dot) eta_dot + theta = R(psi) tau

with Mbar = R M R^T. The paper's Cbar is ambiguous (docs/reading-of-the-paper.md#cbar); both
readings are offered, selected by :class:`CbarReading`:

* ``KINEMATIC`` (default): Cbar(psi, x) = -R M S(x_3) R^T, the rotation term
  only. The vessel's own C(nu), D, tau_g, tau_d and the model error are inside
  the compound disturbance theta.
* ``FULL``: Cbar(psi, x) = R (C(R^T x) - M S(x_3)) R^T (Fossen's earth-frame
  Coriolis matrix), with C from the printed C(nu).

S(r) = [[0, -r, 0], [r, 0, 0], [0, 0, 0]], so that dR/dt = R S(r).

The compiled kernels work on a *model vector*: a float64 array holding the ten
coefficients, the inverse of M and the Cbar reading (see :func:`model_vector`),
so that a batch of vessels with different parameters is one 2-D array.
"""

from __future__ import annotations

import enum
import math
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from shoal.engine.jit import kernel

__all__ = [
    "CbarReading",
    "VesselParameters",
    "CYBERSHIP2_FU2021",
    "PARAMETER_SETS",
    "mass_matrix_problem",
    "model_vector",
    "rotation_matrix",
    "yaw_skew",
    "mass_matrix",
    "coriolis_matrix",
    "damping_matrix",
    "earth_mass_matrix",
    "earth_coriolis_matrix",
    "earth_mass_matrix_dot",
    "MODEL_SIZE",
    # compiled helpers for observers and controllers (scalars in, tuples out)
    "rotate",
    "rotate_back",
    "mbar_mul",
    "mbar_inv_mul",
    "cbar_mul",
    "mbar_dot_mul",
    "rigid_body_forces",
    "m_inv_mul",
]


class CbarReading(enum.IntEnum):
    """Which earth-frame Coriolis matrix Cbar the observer and controller use."""

    KINEMATIC = 0
    """Cbar = -R M S(x_3) R^T (rotation term only; the paper's text; default)."""
    FULL = 1
    """Cbar = R (C(R^T x) - M S(x_3)) R^T (includes the vessel's own C(nu))."""


@dataclass(frozen=True)
class VesselParameters:
    """Rigid-body plus added-mass inertia and linear damping of a 3-DOF vessel.

    Attributes (SI units): m11, m22, m33, m23, m32 are the inertia entries of M
    (kg for m11, m22; kg m for m23, m32; kg m^2 for m33); d11, d22, d23, d32,
    d33 the damping entries of D (kg/s, kg m/s, kg m^2/s). ``source`` says where
    the numbers come from.
    """

    m11: float
    m22: float
    m33: float
    m23: float
    m32: float
    d11: float
    d22: float
    d33: float
    d23: float
    d32: float
    source: str = ""

    def __post_init__(self) -> None:
        for name in ("m11", "m22", "m33"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite inertia, got {value!r}")
        for f in fields(self):
            if f.name != "source" and not math.isfinite(getattr(self, f.name)):
                raise ValueError(f"{f.name} must be finite, got {getattr(self, f.name)!r}")
        problem = mass_matrix_problem(self)
        if problem is not None:
            raise ValueError(problem)

    def coefficients(self) -> dict[str, float]:
        """The ten numeric coefficients by name."""
        d = asdict(self)
        d.pop("source")
        return d

    def scaled(self, factor: float) -> VesselParameters:
        """Every coefficient multiplied by ``factor`` (the plant/nominal split, Eq. 36)."""
        scaled = {k: v * factor for k, v in self.coefficients().items()}
        return replace(self, **scaled, source=f"{factor:g} x ({self.source})")


def mass_matrix_problem(p: VesselParameters, symmetric: bool = False) -> str | None:
    """Why ``p``'s inertia matrix M is not physically valid, or None if it is.

    M = [[m11, 0, 0], [0, m22, m23], [0, m32, m33]] (kg, kg m, kg m^2) must be
    invertible and positive definite: the kinetic energy nu^T M nu / 2 is
    positive for every velocity nu != 0, i.e. the symmetric part (M + M^T) / 2
    has a Cholesky factor. A positive determinant is not enough (m23 = 40,
    m32 = 0 on Table 1 has one and is indefinite). With ``symmetric`` M must
    also equal M^T, which the observer and controller need: their design rests
    on Mbar = R M R^T being a symmetric Lyapunov weight and on Mbar_dot - 2 Cbar
    being skew-symmetric (property (b)), true only for M = M^T.
    """
    m22, m33, m23, m32 = p.m22, p.m33, p.m23, p.m32
    got = f"m22 = {m22:.6g}, m33 = {m33:.6g}, m23 = {m23:.6g}, m32 = {m32:.6g}"
    if m22 * m33 - m23 * m32 <= 0:
        return f"m22*m33 - m23*m32 must be positive for an invertible mass matrix M; got {got}"
    a = 0.5 * (m23 + m32)
    sym = np.array([[p.m11, 0.0, 0.0], [0.0, m22, a], [0.0, a, m33]])
    try:
        np.linalg.cholesky(sym)
        definite = True
    except np.linalg.LinAlgError:
        definite = False
    if not definite:
        eig = ", ".join(f"{e:.4g}" for e in np.linalg.eigvalsh(sym))
        return (
            f"the mass matrix M is not positive definite: (M + M^T)/2 has eigenvalues {eig} "
            f"({got}); expected ((m23 + m32)/2)^2 < m22*m33 = {m22 * m33:.6g}, e.g. "
            "m23 = m32 as in Table 1 (1.0115)"
        )
    if symmetric and abs(m23 - m32) > 1e-9 * math.sqrt(m22 * m33):
        return (
            f"the nominal mass matrix M is not symmetric (m23 = {m23:.6g}, m32 = {m32:.6g}); "
            "the observer and controller need M = M^T (their Lyapunov design uses "
            "Mbar = R M R^T): expected m23 = m32 (an asymmetric plant may be given as plant)"
        )
    return None


CYBERSHIP2_FU2021 = VesselParameters(
    m11=25.8,
    m22=33.8,
    m33=2.76,
    m23=1.0115,
    m32=1.0115,
    d11=0.72,
    d22=0.8896,
    d33=1.9,
    d23=7.25,
    d32=0.0313,
    source=(
        "Fu, Wang, Ji, Wang 2021, J. Mar. Sci. Eng. 9, 772, Table 1 "
        "(1.2 m model ship of the CyberShip II family; d32 sign as printed)"
    ),
)
"""Table 1 of the paper: the nominal parameters of every follower."""

PARAMETER_SETS: dict[str, VesselParameters] = {"cybership2-fu2021": CYBERSHIP2_FU2021}
"""Named parameter sets, for scenario files."""

# Layout of the model vector used by the compiled kernels.
M11, M22, M33, M23, M32, D11, D22, D33, D23, D32 = range(10)
I11, I22, I23, I32, I33 = range(10, 15)  # entries of M^-1
CBAR = 15  # CbarReading as a float
MODEL_SIZE = 16


def model_vector(params: VesselParameters, cbar: CbarReading = CbarReading.KINEMATIC) -> np.ndarray:
    """Pack ``params`` (and M^-1 and the Cbar reading) into the kernels' model vector."""
    p = params
    det = p.m22 * p.m33 - p.m23 * p.m32
    vec = np.empty(MODEL_SIZE)
    vec[:10] = [p.m11, p.m22, p.m33, p.m23, p.m32, p.d11, p.d22, p.d33, p.d23, p.d32]
    vec[I11] = 1.0 / p.m11
    vec[I22] = p.m33 / det
    vec[I23] = -p.m23 / det
    vec[I32] = -p.m32 / det
    vec[I33] = p.m22 / det
    vec[CBAR] = float(CbarReading(cbar))
    return vec


# ---------------------------------------------------------------------------
# Matrix forms (NumPy), for users and for the tests.
# ---------------------------------------------------------------------------


def rotation_matrix(psi: float) -> np.ndarray:
    """R(psi) = [[cos, -sin, 0], [sin, cos, 0], [0, 0, 1]], body to earth (Eq. 1)."""
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_skew(r: float) -> np.ndarray:
    """S(r) = [[0, -r, 0], [r, 0, 0], [0, 0, 0]] (1/s), so that dR/dt = R S(r)."""
    return np.array([[0.0, -r, 0.0], [r, 0.0, 0.0], [0.0, 0.0, 0.0]])


def mass_matrix(p: VesselParameters) -> np.ndarray:
    """M = [[m11, 0, 0], [0, m22, m23], [0, m32, m33]] (Eq. 2)."""
    return np.array([[p.m11, 0.0, 0.0], [0.0, p.m22, p.m23], [0.0, p.m32, p.m33]])


def coriolis_matrix(p: VesselParameters, nu: np.ndarray) -> np.ndarray:
    """C(nu) = [[0, 0, -m22 v], [0, 0, m11 u], [m22 v, -m11 u, 0]] (Eq. 2, as printed)."""
    u, v = nu[0], nu[1]
    return np.array([[0.0, 0.0, -p.m22 * v], [0.0, 0.0, p.m11 * u], [p.m22 * v, -p.m11 * u, 0.0]])


def damping_matrix(p: VesselParameters) -> np.ndarray:
    """D = [[d11, 0, 0], [0, d22, d23], [0, d32, d33]] (Eq. 2)."""
    return np.array([[p.d11, 0.0, 0.0], [0.0, p.d22, p.d23], [0.0, p.d32, p.d33]])


def earth_mass_matrix(p: VesselParameters, psi: float) -> np.ndarray:
    """Mbar(psi) = R M R^T (Eq. 3), symmetric positive definite when M is."""
    R = rotation_matrix(psi)
    return R @ mass_matrix(p) @ R.T


def earth_coriolis_matrix(
    p: VesselParameters, psi: float, x: np.ndarray, reading: CbarReading = CbarReading.KINEMATIC
) -> np.ndarray:
    """Cbar(psi, x): -R M S(x_3) R^T (kinematic) or R (C(R^T x) - M S(x_3)) R^T (full)."""
    R = rotation_matrix(psi)
    inner = -mass_matrix(p) @ yaw_skew(x[2])
    if CbarReading(reading) is CbarReading.FULL:
        inner = inner + coriolis_matrix(p, R.T @ x)
    return R @ inner @ R.T


def earth_mass_matrix_dot(p: VesselParameters, psi: float, r: float) -> np.ndarray:
    """dMbar/dt = R (S(r) M - M S(r)) R^T for a vessel turning at r (rad/s)."""
    R, S, M = rotation_matrix(psi), yaw_skew(r), mass_matrix(p)
    return R @ (S @ M - M @ S) @ R.T


# ---------------------------------------------------------------------------
# Scalar kernels (Numba) used inside the simulation. They take the model vector
# ``m``, c = cos psi, s = sin psi and vector components as scalars, and return
# tuples, so that the compiled closed loop allocates nothing per step.
# ---------------------------------------------------------------------------


@kernel
def rotate(c, s, x, y):
    """(x', y') = the planar part of R(psi) [x, y, .]: body to earth."""
    return c * x - s * y, s * x + c * y


@kernel
def rotate_back(c, s, x, y):
    """(x', y') = the planar part of R(psi)^T [x, y, .]: earth to body."""
    return c * x + s * y, -s * x + c * y


@kernel
def mbar_mul(m, c, s, y0, y1, y2):
    """Mbar(psi) y = R M R^T y."""
    b0, b1 = rotate_back(c, s, y0, y1)
    f0 = m[M11] * b0
    f1 = m[M22] * b1 + m[M23] * y2
    f2 = m[M32] * b1 + m[M33] * y2
    o0, o1 = rotate(c, s, f0, f1)
    return o0, o1, f2


@kernel
def mbar_inv_mul(m, c, s, y0, y1, y2):
    """Mbar(psi)^-1 y = R M^-1 R^T y."""
    b0, b1 = rotate_back(c, s, y0, y1)
    f0 = m[I11] * b0
    f1 = m[I22] * b1 + m[I23] * y2
    f2 = m[I32] * b1 + m[I33] * y2
    o0, o1 = rotate(c, s, f0, f1)
    return o0, o1, f2


@kernel
def cbar_mul(m, c, s, x0, x1, x2, y0, y1, y2):
    """Cbar(psi, x) y in the reading stored in the model vector (N).

    Kinematic: -R M S(x_3) R^T y. Full: R (C(R^T x) - M S(x_3)) R^T y.
    """
    yb0, yb1 = rotate_back(c, s, y0, y1)
    # S(x3) yb = [-x3 yb1, x3 yb0, 0]; -M S(x3) yb:
    sy0 = -x2 * yb1
    sy1 = x2 * yb0
    f0 = -m[M11] * sy0
    f1 = -m[M22] * sy1
    f2 = -m[M32] * sy1
    if m[CBAR] > 0.5:
        xb0, xb1 = rotate_back(c, s, x0, x1)
        # C(xb) yb with C = [[0, 0, -m22 v], [0, 0, m11 u], [m22 v, -m11 u, 0]]
        f0 += -m[M22] * xb1 * y2
        f1 += m[M11] * xb0 * y2
        f2 += m[M22] * xb1 * yb0 - m[M11] * xb0 * yb1
    o0, o1 = rotate(c, s, f0, f1)
    return o0, o1, f2


@kernel
def mbar_dot_mul(m, c, s, r, y0, y1, y2):
    """dMbar/dt y = R (S(r) M - M S(r)) R^T y for yaw rate r (rad/s)."""
    b0, b1 = rotate_back(c, s, y0, y1)
    mb0 = m[M11] * b0
    mb1 = m[M22] * b1 + m[M23] * y2
    # S(r) M b - M S(r) b, with S(r) a = [-r a1, r a0, 0]
    sb0 = -r * b1
    sb1 = r * b0
    t0 = -r * mb1 - m[M11] * sb0
    t1 = r * mb0 - m[M22] * sb1
    t2 = -m[M32] * sb1
    o0, o1 = rotate(c, s, t0, t1)
    return o0, o1, t2


@kernel
def rigid_body_forces(m, u, v, r):
    """C(nu) nu + D nu (N, N, N m) with the printed C(nu) and linear D."""
    return (
        -m[M22] * v * r + m[D11] * u,
        m[M11] * u * r + m[D22] * v + m[D23] * r,
        (m[M22] - m[M11]) * u * v + m[D32] * v + m[D33] * r,
    )


@kernel
def m_inv_mul(m, f0, f1, f2):
    """M^-1 f (body frame)."""
    return (
        m[I11] * f0,
        m[I22] * f1 + m[I23] * f2,
        m[I32] * f1 + m[I33] * f2,
    )
