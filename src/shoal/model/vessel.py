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

The plant may go beyond the paper's model (:class:`VesselParameters`, ``coriolis`` and the
nonlinear damping coefficients), after Fossen 2021 (Handbook of Marine Craft Hydrodynamics
and Motion Control, 2nd ed., the 3-DOF maneuvering model) and Skjetne, Smogeli, Fossen 2004
(MIC 25(1):3-27, CyberShip II)::

    C(nu) = C_RB(nu) + C_A(nu)                             (coriolis = "full")
    C_RB = [[0, 0, -m (xg r + v)], [0, 0, m u], [m (xg r + v), -m u, 0]]
    C_A  = [[0, 0, Yvdot v + (Nvdot + Yrdot) r / 2], [0, 0, -Xudot u],
            [-(Yvdot v + (Nvdot + Yrdot) r / 2), Xudot u, 0]]
    D(nu) = [[d11(u), 0, 0], [0, d22(v, r), d23(v, r)], [0, d32(v, r), d33(v, r)]]
    d11 = -Xu - X|u|u |u| - Xuuu u^2      d22 = -Yv - Y|v|v |v| - Y|r|v |r|
    d23 = -Yr - Y|v|r |v| - Y|r|r |r|      d32 = -Nv - N|v|v |v| - N|r|v |r|
    d33 = -Nr - N|v|r |v| - N|r|r |r|

with the added masses from M and the rigid-body mass m and centre of gravity xg: Xudot = m -
m11, Yvdot = m - m22, Yrdot = m xg - m23, Nvdot = m xg - m32. The paper's model (printed C,
linear D) is the default and keeps its arithmetic exactly. The observer and the controller
always use the nominal M and Cbar above.

The compiled kernels work on a *model vector*: a float64 array holding the ten
coefficients, the inverse of M, the Cbar reading and the extended plant's entries (see
:func:`model_vector`), so that a batch of vessels with different parameters is one 2-D array.
"""

from __future__ import annotations

import enum
import math
import numbers
from dataclasses import dataclass, replace

import numpy as np

from shoal.engine.jit import kernel

__all__ = [
    "CbarReading",
    "VesselParameters",
    "CYBERSHIP2_FU2021",
    "PARAMETER_SETS",  # noqa: F822 (module __getattr__, on first use)
    "mass_matrix_problem",
    "model_vector",
    "rotation_matrix",
    "yaw_skew",
    "mass_matrix",
    "coriolis_matrix",
    "damping_matrix",
    "rigid_body_coriolis_matrix",
    "added_mass_coriolis_matrix",
    "damping_problem",
    "CORIOLIS_FORMS",
    "NONLINEAR_DAMPING",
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
    "damping_forces",
    "rigid_body_coriolis_forces",
    "added_mass_coriolis_forces",
    "m_inv_mul",
]


class CbarReading(enum.IntEnum):
    """Which earth-frame Coriolis matrix Cbar the observer and controller use."""

    KINEMATIC = 0
    """Cbar = -R M S(x_3) R^T (rotation term only; the paper's text; default)."""
    FULL = 1
    """Cbar = R (C(R^T x) - M S(x_3)) R^T (includes the vessel's own C(nu))."""


CORIOLIS_FORMS = ("printed", "full")
"""The Coriolis matrices a plant may use: the paper's printed C(nu), or C_RB + C_A."""

NONLINEAR_DAMPING = (
    "x_uu",
    "x_uuu",
    "y_vv",
    "y_rv",
    "y_vr",
    "y_rr",
    "n_vv",
    "n_rv",
    "n_vr",
    "n_rr",
)
"""The nonlinear damping coefficients of :class:`VesselParameters`, in the model vector's order."""

_EXTENDED = ("mass", "xg", *NONLINEAR_DAMPING)  # numeric fields beyond Table 1, default 0
_LINEAR = ("m11", "m22", "m33", "m23", "m32", "d11", "d22", "d33", "d23", "d32")


@dataclass(frozen=True)
class VesselParameters:
    """Rigid-body plus added-mass inertia and the damping of a 3-DOF vessel.

    Attributes (SI units): m11, m22, m33, m23, m32 are the inertia entries of M
    (kg for m11, m22; kg m for m23, m32; kg m^2 for m33); d11, d22, d23, d32,
    d33 the linear damping entries of D (kg/s, kg m/s, kg m^2/s). ``source`` says where
    the numbers come from.

    Beyond the paper's model (all default to it):

    * ``coriolis``: "printed" (the paper's C(nu), Eq. 2) or "full" (C_RB + C_A, Fossen 2021),
      which needs ``mass`` (the rigid-body mass m, kg) and ``xg`` (the
      centre of gravity's x in the body frame, m); the added masses follow from M.
    * the nonlinear damping coefficients of Skjetne et al. 2004, as the hydrodynamic
      derivatives the sources print (negative when they damp): ``x_uu`` = X|u|u (kg/m),
      ``x_uuu`` = Xuuu (kg s/m^2), ``y_vv`` = Y|v|v (kg/m), ``y_rv`` = Y|r|v (kg),
      ``y_vr`` = Y|v|r (kg), ``y_rr`` = Y|r|r (kg m), ``n_vv`` = N|v|v (kg), ``n_rv`` =
      N|r|v (kg m), ``n_vr`` = N|v|r (kg m), ``n_rr`` = N|r|r (kg m^2); D(nu) as in the
      module's docstring, with d11 = -Xu etc. the linear entries above.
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
    coriolis: str = "printed"
    mass: float = 0.0
    xg: float = 0.0
    x_uu: float = 0.0
    x_uuu: float = 0.0
    y_vv: float = 0.0
    y_rv: float = 0.0
    y_vr: float = 0.0
    y_rr: float = 0.0
    n_vv: float = 0.0
    n_rv: float = 0.0
    n_vr: float = 0.0
    n_rr: float = 0.0

    def __post_init__(self) -> None:
        for name in ("m11", "m22", "m33"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite inertia, got {value!r}")
        for name in (*_LINEAR, *_EXTENDED):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise ValueError(f"{name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value!r}")
        problem = mass_matrix_problem(self)
        if problem is not None:
            raise ValueError(problem)
        if self.coriolis not in CORIOLIS_FORMS:
            raise ValueError(
                f"coriolis must be one of {', '.join(map(repr, CORIOLIS_FORMS))}, got "
                f"{self.coriolis!r}"
            )
        if self.mass < 0:
            raise ValueError(f"mass (the rigid-body mass m, kg) must be >= 0, got {self.mass!r}")
        if self.coriolis == "full":
            if self.mass == 0:
                raise ValueError(
                    "coriolis = 'full' (C_RB + C_A) needs the rigid-body mass: give mass (kg) "
                    "and xg (m), the added masses follow from M (Xudot = mass - m11, ...)"
                )
            for name in ("m11", "m22"):
                if self.mass > getattr(self, name):
                    raise ValueError(
                        f"mass = {self.mass:.6g} kg exceeds {name} = {getattr(self, name):.6g} kg: "
                        f"the added mass {name} - mass would be negative; expected mass <= "
                        f"{name} (M = M_RB + M_A)"
                    )

    @property
    def extended(self) -> bool:
        """Whether the plant goes beyond the paper's model (full C or nonlinear damping)."""
        return self.coriolis != "printed" or self.nonlinear_damping

    @property
    def nonlinear_damping(self) -> bool:
        """Whether any nonlinear damping coefficient is nonzero."""
        return any(getattr(self, name) != 0 for name in NONLINEAR_DAMPING)

    def coefficients(self) -> dict[str, float]:
        """The numeric coefficients by name: the ten of Table 1, then the extended ones
        (``mass``, ``xg``, the nonlinear damping) where they are not 0."""
        out = {name: getattr(self, name) for name in _LINEAR}
        out.update({name: getattr(self, name) for name in _EXTENDED if getattr(self, name) != 0})
        return out

    def table(self) -> dict[str, float | str]:
        """Every field a scenario file's parameter table takes (not ``source``): the
        coefficients, and ``coriolis`` where it is not the printed one."""
        out: dict[str, float | str] = dict(self.coefficients())
        if self.coriolis != "printed":
            out["coriolis"] = self.coriolis
        return out

    def added_masses(self) -> dict[str, float]:
        """Xudot, Yvdot, Yrdot, Nvdot (kg, kg, kg m, kg m) from M and ``mass``, ``xg``."""
        mxg = self.mass * self.xg
        return {
            "Xudot": self.mass - self.m11,
            "Yvdot": self.mass - self.m22,
            "Yrdot": mxg - self.m23,
            "Nvdot": mxg - self.m32,
        }

    def scaled(self, factor: float) -> VesselParameters:
        """Every coefficient multiplied by ``factor`` (the plant/nominal split, Eq. 36);
        ``xg``, a length, stays."""
        scaled = {k: v * factor for k, v in self.coefficients().items() if k != "xg"}
        return replace(self, **scaled, source=f"{factor:g} x ({self.source})")

    @classmethod
    def from_derivatives(
        cls,
        *,
        mass: float,
        iz: float,
        xg: float,
        xudot: float,
        yvdot: float,
        yrdot: float,
        nvdot: float,
        nrdot: float,
        xu: float,
        yv: float,
        yr: float,
        nv: float,
        nr: float,
        coriolis: str = "full",
        source: str = "",
        **nonlinear: float,
    ) -> VesselParameters:
        """Parameters from the rigid body (m kg, Iz kg m^2, xg m) and the hydrodynamic
        derivatives as the sources print them (Fossen 2021):
        M = M_RB + M_A with m11 = m - Xudot, m22 = m - Yvdot, m23 = m xg - Yrdot,
        m32 = m xg - Nvdot, m33 = Iz - Nrdot; linear D = -[Xu; Yv, Yr; Nv, Nr];
        ``nonlinear``: x_uu, ..., n_rr (see the class)."""
        unknown = sorted(set(nonlinear) - set(NONLINEAR_DAMPING))
        if unknown:
            raise ValueError(
                f"unknown damping coefficient(s) {', '.join(unknown)}; expected "
                f"{', '.join(NONLINEAR_DAMPING)}"
            )
        return cls(
            m11=mass - xudot,
            m22=mass - yvdot,
            m33=iz - nrdot,
            m23=mass * xg - yrdot,
            m32=mass * xg - nvdot,
            d11=-xu,
            d22=-yv,
            d33=-nr,
            d23=-yr,
            d32=-nv,
            source=source,
            coriolis=coriolis,
            mass=mass,
            xg=xg,
            **nonlinear,
        )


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


def __getattr__(name: str):
    # PARAMETER_SETS (name -> VesselParameters, for scenario files) is every set of
    # shoal.model.library, which imports this module: built on first use (PEP 562), then
    # an ordinary module attribute (one dict, so a test may patch it).
    if name == "PARAMETER_SETS":
        from shoal.model.library import LIBRARY

        sets = {key: entry.parameters for key, entry in LIBRARY.items()}
        globals()["PARAMETER_SETS"] = sets
        return sets
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# Layout of the model vector used by the compiled kernels.
M11, M22, M33, M23, M32, D11, D22, D33, D23, D32 = range(10)
I11, I22, I23, I32, I33 = range(10, 15)  # entries of M^-1
CBAR = 15  # CbarReading as a float
# The extended plant (appended; 0..15 keep their meaning). EXTENDED = 0: the paper's
# arithmetic in rigid_body_forces, the rest unused.
EXTENDED = 16  # 1.0 when the plant has the full C or nonlinear damping
CORIOLIS = 17  # 0.0 printed C(nu), 1.0 C_RB + C_A
RB_M, RB_MXG = 18, 19  # rigid-body m (kg) and m xg (kg m)
XUDOT, YVDOT = 20, 21  # added masses (kg)
NYRDOT = 22  # (Nvdot + Yrdot) / 2 (kg m)
X_UU, X_UUU, Y_VV, Y_RV, Y_VR, Y_RR, N_VV, N_RV, N_VR, N_RR = range(23, 33)
MODEL_SIZE = 33


def model_vector(params: VesselParameters, cbar: CbarReading = CbarReading.KINEMATIC) -> np.ndarray:
    """Pack ``params`` (and M^-1, the Cbar reading and the extended plant's entries: flags,
    m, m xg, the added masses and the nonlinear damping) into the kernels' model vector."""
    p = params
    det = p.m22 * p.m33 - p.m23 * p.m32
    vec = np.zeros(MODEL_SIZE)
    vec[:10] = [p.m11, p.m22, p.m33, p.m23, p.m32, p.d11, p.d22, p.d33, p.d23, p.d32]
    vec[I11] = 1.0 / p.m11
    vec[I22] = p.m33 / det
    vec[I23] = -p.m23 / det
    vec[I32] = -p.m32 / det
    vec[I33] = p.m22 / det
    vec[CBAR] = float(CbarReading(cbar))
    if p.extended:
        vec[EXTENDED] = 1.0
        if p.coriolis == "full":
            a = p.added_masses()
            vec[CORIOLIS] = 1.0
            vec[RB_M] = p.mass
            vec[RB_MXG] = p.mass * p.xg
            vec[XUDOT] = a["Xudot"]
            vec[YVDOT] = a["Yvdot"]
            vec[NYRDOT] = 0.5 * (a["Nvdot"] + a["Yrdot"])
        vec[X_UU : N_RR + 1] = [getattr(p, name) for name in NONLINEAR_DAMPING]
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
    """C(nu) of ``p``'s plant (kg/s, kg m/s, kg m^2/s): the printed one, [[0, 0, -m22 v],
    [0, 0, m11 u], [m22 v, -m11 u, 0]] (Eq. 2), or with ``coriolis = "full"`` C_RB(nu) +
    C_A(nu) (Fossen 2021, 3-DOF maneuvering model)."""
    u, v = nu[0], nu[1]
    if p.coriolis == "printed":
        return np.array(
            [[0.0, 0.0, -p.m22 * v], [0.0, 0.0, p.m11 * u], [p.m22 * v, -p.m11 * u, 0.0]]
        )
    return rigid_body_coriolis_matrix(p, nu) + added_mass_coriolis_matrix(p, nu)


def rigid_body_coriolis_matrix(p: VesselParameters, nu: np.ndarray) -> np.ndarray:
    """C_RB(nu) = [[0, 0, -m (xg r + v)], [0, 0, m u], [m (xg r + v), -m u, 0]] (rigid body)."""
    u, v, r = nu[0], nu[1], nu[2]
    c13 = -p.mass * (p.xg * r + v)
    return np.array([[0.0, 0.0, c13], [0.0, 0.0, p.mass * u], [-c13, -p.mass * u, 0.0]])


def added_mass_coriolis_matrix(p: VesselParameters, nu: np.ndarray) -> np.ndarray:
    """C_A(nu) = [[0, 0, Yvdot v + (Nvdot + Yrdot) r / 2], [0, 0, -Xudot u], [-(...), Xudot u,
    0]], the added masses from M, ``mass`` and ``xg`` (:meth:`VesselParameters.added_masses`)."""
    u, v, r = nu[0], nu[1], nu[2]
    a = p.added_masses()
    c13 = a["Yvdot"] * v + 0.5 * (a["Nvdot"] + a["Yrdot"]) * r
    c23 = -a["Xudot"] * u
    return np.array([[0.0, 0.0, c13], [0.0, 0.0, c23], [-c13, -c23, 0.0]])


def damping_matrix(p: VesselParameters, nu: np.ndarray | None = None) -> np.ndarray:
    """D(nu) = [[d11, 0, 0], [0, d22, d23], [0, d32, d33]] (kg/s, kg m/s, kg m^2/s; Eq. 2),
    with the nonlinear terms of Skjetne et al. 2004 at the velocity ``nu`` = [u, v, r]
    (m/s, m/s, rad/s) when ``p`` has them (``nu`` is then needed)."""
    if not p.nonlinear_damping:
        return np.array([[p.d11, 0.0, 0.0], [0.0, p.d22, p.d23], [0.0, p.d32, p.d33]])
    if nu is None:
        raise ValueError(
            "these parameters have nonlinear damping: damping_matrix needs the velocity nu"
        )
    au, av, ar = abs(nu[0]), abs(nu[1]), abs(nu[2])
    return np.array(
        [
            [p.d11 - p.x_uu * au - p.x_uuu * nu[0] ** 2, 0.0, 0.0],
            [0.0, p.d22 - p.y_vv * av - p.y_rv * ar, p.d23 - p.y_vr * av - p.y_rr * ar],
            [0.0, p.d32 - p.n_vv * av - p.n_rv * ar, p.d33 - p.n_vr * av - p.n_rr * ar],
        ]
    )


def damping_problem(
    p: VesselParameters, envelope: tuple[float, float, float] = (2.0, 1.0, 1.0), n: int = 81
) -> str | None:
    """Why ``p``'s damping is not dissipative over ``envelope``, or None if it is.

    Dissipative: the damping takes power out, nu^T D(nu) nu > 0 for every nu != 0 with
    |u| <= envelope[0] (m/s), |v| <= envelope[1] (m/s), |r| <= envelope[2] (rad/s);
    checked on an n x n x n grid of the envelope plus, for the linear part near nu = 0,
    the eigenvalues of (D + D^T)/2. The answer names the worst velocity found.
    """
    lin = np.array([[p.d11, 0.0, 0.0], [0.0, p.d22, p.d23], [0.0, p.d32, p.d33]])
    eig = np.linalg.eigvalsh(0.5 * (lin + lin.T))
    # near nu = 0 the linear part decides: (D + D^T)/2 on the envelope's axes
    axes_on = [i for i, e in enumerate(envelope) if e > 0]
    if len(envelope) != 3 or not axes_on or min(envelope) < 0:
        raise ValueError(f"envelope must be three speeds >= 0, not all 0; got {envelope!r}")
    sub = 0.5 * (lin + lin.T)[np.ix_(axes_on, axes_on)]
    sub_eig, sub_vec = np.linalg.eigh(sub)
    worst_nu = np.zeros(3)
    worst_nu[axes_on] = sub_vec[:, 0] * 1e-3
    worst = sub_eig[0]  # per (unit velocity)^2, at small speed
    axes = [np.linspace(-e, e, n) for e in envelope]
    u, v, r = np.meshgrid(*axes, indexing="ij")
    nu = np.stack([u.ravel(), v.ravel(), r.ravel()])
    keep = np.any(nu != 0, axis=0)
    nu = nu[:, keep]
    au, av, ar = np.abs(nu)
    d11 = p.d11 - p.x_uu * au - p.x_uuu * nu[0] ** 2
    d22 = p.d22 - p.y_vv * av - p.y_rv * ar
    d23 = p.d23 - p.y_vr * av - p.y_rr * ar
    d32 = p.d32 - p.n_vv * av - p.n_rv * ar
    d33 = p.d33 - p.n_vr * av - p.n_rr * ar
    power = d11 * nu[0] ** 2 + d22 * nu[1] ** 2 + (d23 + d32) * nu[1] * nu[2] + d33 * nu[2] ** 2
    per = power / np.sum(nu**2, axis=0)
    i = int(np.argmin(per))
    if per[i] <= 0 or per[i] < worst:  # a velocity of the grid says it best
        worst_nu, worst = nu[:, i], per[i]
    if worst > 0:
        return None
    at = ", ".join(f"{x:.3g}" for x in worst_nu)
    pw = float(worst_nu @ damping_matrix(p, worst_nu) @ worst_nu)
    sym = 0.5 * (p.d23 + p.d32)
    return (
        f"nu^T D(nu) nu = {pw:.3g} W <= 0 at nu = [{at}] (m/s, m/s, rad/s): the damping feeds "
        f"energy in there; (D + D^T)/2 of the linear part has eigenvalues "
        f"{', '.join(f'{e:.4g}' for e in eig)}, dissipative needs all > 0, e.g. "
        f"((d23 + d32)/2)^2 = {sym**2:.4g} < d22 d33 = {p.d22 * p.d33:.4g}"
    )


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
    """C(nu) nu + D(nu) nu (N, N, N m) of the plant in the model vector ``m``.

    The paper's model (printed C(nu), linear D) unless the vector's EXTENDED flag is set;
    then the C(nu) its CORIOLIS flag names and D(nu) with the nonlinear terms
    (:func:`extended_forces`, a call of its own, so that this stays small enough to be
    inlined into the paper's loop).
    """
    if m[EXTENDED] == 0.0:
        # the paper's arithmetic, operation for operation (its numbers must not change)
        return (
            -m[M22] * v * r + m[D11] * u,
            m[M11] * u * r + m[D22] * v + m[D23] * r,
            (m[M22] - m[M11]) * u * v + m[D32] * v + m[D33] * r,
        )
    return extended_forces(m, u, v, r)


@kernel
def extended_forces(m, u, v, r):
    """C(nu) nu + D(nu) nu of an extended parameter set (its CORIOLIS flag's C(nu), and D(nu)
    with the nonlinear terms)."""
    d0, d1, d2 = damping_forces(m, u, v, r)
    if m[CORIOLIS] == 0.0:
        return (
            -m[M22] * v * r + d0,
            m[M11] * u * r + d1,
            (m[M22] - m[M11]) * u * v + d2,
        )
    b0, b1, b2 = rigid_body_coriolis_forces(m, u, v, r)
    a0, a1, a2 = added_mass_coriolis_forces(m, u, v, r)
    return b0 + a0 + d0, b1 + a1 + d1, b2 + a2 + d2


@kernel
def damping_forces(m, u, v, r):
    """D(nu) nu (N, N, N m): linear, plus the nonlinear terms of Skjetne et al. 2004."""
    au, av, ar = abs(u), abs(v), abs(r)
    d11 = m[D11] - m[X_UU] * au - m[X_UUU] * u * u
    d22 = m[D22] - m[Y_VV] * av - m[Y_RV] * ar
    d23 = m[D23] - m[Y_VR] * av - m[Y_RR] * ar
    d32 = m[D32] - m[N_VV] * av - m[N_RV] * ar
    d33 = m[D33] - m[N_VR] * av - m[N_RR] * ar
    return d11 * u, d22 * v + d23 * r, d32 * v + d33 * r


@kernel
def rigid_body_coriolis_forces(m, u, v, r):
    """C_RB(nu) nu (N, N, N m), from m and m xg in the model vector (coriolis = "full")."""
    c13 = -(m[RB_MXG] * r + m[RB_M] * v)
    c23 = m[RB_M] * u
    return c13 * r, c23 * r, -c13 * u - c23 * v


@kernel
def added_mass_coriolis_forces(m, u, v, r):
    """C_A(nu) nu (N, N, N m), from the added masses in the model vector (coriolis = "full");
    with a current, called with the relative velocity."""
    c13 = m[YVDOT] * v + m[NYRDOT] * r
    c23 = -m[XUDOT] * u
    return c13 * r, c23 * r, -c13 * u - c23 * v


@kernel
def m_inv_mul(m, f0, f1, f2):
    """M^-1 f (body frame)."""
    return (
        m[I11] * f0,
        m[I22] * f1 + m[I23] * f2,
        m[I32] * f1 + m[I33] * f2,
    )
