"""Plain NumPy reference implementation of the SC-ESO formation-control simulation.

This module is the *slow baseline* of the speed benchmark and an *independent check*
of the compiled engine.  It simulates the closed loop of Fu, Wang, Ji, Wang,
"Formation Control of Unmanned Vessels with Saturation Constraint and Extended State
Observation", J. Mar. Sci. Eng. 2021, 9, 772, exactly as read in
``docs/reading-of-the-paper.md`` (three CyberShip-II-like vessels following a virtual
leader on a "U" path, backstepping controller with a saturation-constraint (SC)
function, an extended state observer (ESO) or a high-gain-type disturbance observer
(HGO), actuator clipping).

It is deliberately written the straightforward way: a Python loop over fixed time
steps, classical RK4 over the whole closed-loop state, and inside every RK4 stage a
Python loop over the three vessels working with small 3x3 NumPy matrices.  Nothing is
vectorized across vessels or time, nothing is compiled.  Only NumPy and the standard
library are used.

Notation: R(psi) = [[c, -s, 0], [s, c, 0], [0, 0, 1]] (body -> earth),
S(r) = [[0, -r, 0], [r, 0, 0], [0, 0, 0]] so that dR/dt = R S(r).
eta = [x, y, psi] (earth), nu = [u, v, r] (body).
"""

from __future__ import annotations

import time

import numpy as np

# --------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------

#: Default actuator limits (tau_u [N], tau_v [N], tau_r [N m]); Table 2 of the paper is
#: lost, see docs/reading-of-the-paper.md#actuator-limits.
TAU_MAX = (10.0, 10.0, 5.0)

#: Table 1 of the paper (nominal model coefficients).
TABLE1 = {
    "m11": 25.8,
    "m22": 33.8,
    "m33": 2.76,
    "m23": 1.0115,
    "m32": 1.0115,
    "d11": 0.72,
    "d22": 0.8896,
    "d33": 1.9,
    "d23": 7.25,
    "d32": 0.0313,
}

#: Formation offsets eps_i (leader frame), one row per vessel.
EPS = np.array([[0.0, 0.0, 0.0], [0.0, -5.0, 0.0], [0.0, 5.0, 0.0]])

#: Initial poses [x, y, psi] (psi = 1 degree), nu(0) = 0.
ETA0 = np.array(
    [
        [-10.0, 46.0, np.deg2rad(1.0)],
        [-15.0, 40.0, np.deg2rad(1.0)],
        [-20.0, 60.0, np.deg2rad(1.0)],
    ]
)

#: Controller gains (docs/reading-of-the-paper.md#controller).
KP = 10.0
KQ = 10.0
K_GAIN = np.array([0.65, 1.0, 1.2])  # K = diag(0.65, 1, 1.2)

#: SC function parameters (docs/reading-of-the-paper.md#sc-function).
SC_W = 0.59
SC_P = 0.6

#: ESO fal() parameters (docs/reading-of-the-paper.md#eso-gains), the same for the three channels.
ESO_B = 0.5
ESO_D = 0.1
ESO_W0 = 3.0

#: Divergence guard: a RuntimeError is raised when the state is non-finite or |nu| > this.
NU_DIVERGED = 1e3

SCHEMES = ("sc-eso", "eso", "hgo", "none")
BASELINES = ("literal", "hard-clip", "observer-only")
CBAR_MODES = ("kinematic", "full")
RECORD_KEYS = ("eta", "nu", "eta_d", "eta_e", "v_e", "tau_c", "tau", "theta", "theta_hat")


class Model:
    """Rigid-body matrices of one vessel from Table 1 times ``scale``.

    M = [[m11, 0, 0], [0, m22, m23], [0, m32, m33]],
    D = [[d11, 0, 0], [0, d22, d23], [0, d32, d33]],
    C(nu) = [[0, 0, -m22 v], [0, 0, m11 u], [m22 v, -m11 u, 0]].
    """

    def __init__(self, scale: float = 1.0):
        p = {k: scale * v for k, v in TABLE1.items()}
        self.m11 = p["m11"]
        self.m22 = p["m22"]
        self.M = np.array(
            [[p["m11"], 0.0, 0.0], [0.0, p["m22"], p["m23"]], [0.0, p["m32"], p["m33"]]]
        )
        self.D = np.array(
            [[p["d11"], 0.0, 0.0], [0.0, p["d22"], p["d23"]], [0.0, p["d32"], p["d33"]]]
        )
        self.Minv = np.linalg.inv(self.M)

    def coriolis(self, nu: np.ndarray) -> np.ndarray:
        """C(nu) = [[0, 0, -m22 v], [0, 0, m11 u], [m22 v, -m11 u, 0]]."""
        u, v = nu[0], nu[1]
        return np.array(
            [
                [0.0, 0.0, -self.m22 * v],
                [0.0, 0.0, self.m11 * u],
                [self.m22 * v, -self.m11 * u, 0.0],
            ]
        )


# --------------------------------------------------------------------------------------
# Small helpers
# --------------------------------------------------------------------------------------


def rot(psi: float) -> np.ndarray:
    """R(psi) = [[cos, -sin, 0], [sin, cos, 0], [0, 0, 1]]."""
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def skew(r: float) -> np.ndarray:
    """S(r) = [[0, -r, 0], [r, 0, 0], [0, 0, 0]], so that dR/dt = R S(r)."""
    return np.array([[0.0, -r, 0.0], [r, 0.0, 0.0], [0.0, 0.0, 0.0]])


def wrap_angle(a: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def sc_function(e: np.ndarray, w: float = SC_W, p: float = SC_P) -> np.ndarray:
    """Generalized SC function (Eq. 12), componentwise, 0 < w < p.

    s(e) = e                                              for |e| <= w
    s(e) = sign(e) [w + (|e| - w) / sqrt(1 + ((|e| - w)/(p - w))^2)]   for |e| > w
    """
    a = np.abs(e)
    x = a - w
    outer = np.sign(e) * (w + x / np.sqrt(1.0 + (x / (p - w)) ** 2))
    return np.where(a <= w, e, outer)


def sc_derivative(e: np.ndarray, w: float = SC_W, p: float = SC_P) -> np.ndarray:
    """s'(e) = 1 for |e| <= w, (1 + ((|e| - w)/(p - w))^2)^(-3/2) otherwise."""
    a = np.abs(e)
    x = (a - w) / (p - w)
    return np.where(a <= w, 1.0, (1.0 + x * x) ** -1.5)


def hard_clip(e: np.ndarray, p: float = SC_P) -> np.ndarray:
    """Hard-clip baseline shaping: s(e) = clip(e, -p, p)."""
    return np.clip(e, -p, p)


def hard_clip_derivative(e: np.ndarray, p: float = SC_P) -> np.ndarray:
    """s'(e) = 1 if |e| < p else 0."""
    return np.where(np.abs(e) < p, 1.0, 0.0)


def identity(e: np.ndarray) -> np.ndarray:
    """Literal baseline shaping: s(e) = e."""
    return e


def identity_derivative(e: np.ndarray) -> np.ndarray:
    """s'(e) = 1."""
    return np.ones_like(e)


def fal(e: np.ndarray, b: float, d: float) -> np.ndarray:
    """fal(e, b, d) = |e|^b sign(e) if |e| > d, else e / d^(1 - b) (componentwise)."""
    a = np.abs(e)
    return np.where(a > d, np.sign(e) * a**b, e / d ** (1.0 - b))


def cbar(psi: float, x: np.ndarray, model: Model, mode: str) -> np.ndarray:
    """Earth-frame Coriolis-like matrix Cbar(psi, x) (docs/reading-of-the-paper.md#cbar).

    kinematic: Cbar = -R M S(x_3) R^T
    full:      Cbar = R (C(R^T x) - M S(x_3)) R^T
    """
    R = rot(psi)
    inner = -model.M @ skew(x[2])
    if mode == "full":
        inner = model.coriolis(R.T @ x) + inner
    return R @ inner @ R.T


def tau_g(nu: np.ndarray) -> np.ndarray:
    """Unmodelled dynamics tau_g (Eq. 36)."""
    u, v, r = nu
    return np.array([v**3 + 0.01 * u, u * r + 0.02 * u, u * r + 0.2 * r**2])


def tau_d(nu: np.ndarray, t: float) -> np.ndarray:
    """Disturbance tau_d (Eq. 37), t the simulation time."""
    u, v, r = nu
    c, s = np.cos(0.5 * t), np.sin(0.5 * t)
    return np.array(
        [
            v**3 + 0.51 * u + 0.09 * c + 0.06 * s,
            u * r + 0.62 * u + 0.09 * s,
            0.4 * u * r + 0.15 * v**2 + 0.04 * s,
        ]
    )


def leader(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Virtual leader on the "U" path (Eq. 35), analytic derivatives, continuous heading.

    t < 40 pi:            (x, y) = (t, 50),                       psi_t = 0
    40 pi <= t < 60 pi:   (x, y) = (40 pi + 20 sin 0.05t, 30 + 20 cos 0.05t),
                          psi_t = -0.05 (t - 40 pi), r_t = -0.05
    t >= 60 pi:           (x, y) = (100 pi - t, 10),              psi_t = -pi
    r_t_dot = 0 everywhere.  Returns eta_t, eta_t_dot, eta_t_ddot (each [x, y, psi]).
    """
    if t < 40.0 * np.pi:
        eta_t = np.array([t, 50.0, 0.0])
        eta_t_dot = np.array([1.0, 0.0, 0.0])
        eta_t_ddot = np.zeros(3)
    elif t < 60.0 * np.pi:
        s, c = np.sin(0.05 * t), np.cos(0.05 * t)
        eta_t = np.array([40.0 * np.pi + 20.0 * s, 30.0 + 20.0 * c, -0.05 * (t - 40.0 * np.pi)])
        eta_t_dot = np.array([c, -s, -0.05])
        eta_t_ddot = np.array([-0.05 * s, -0.05 * c, 0.0])
    else:
        eta_t = np.array([100.0 * np.pi - t, 10.0, -np.pi])
        eta_t_dot = np.array([-1.0, 0.0, 0.0])
        eta_t_ddot = np.zeros(3)
    return eta_t, eta_t_dot, eta_t_ddot


def formation_reference(
    eta_t: np.ndarray, eta_t_dot: np.ndarray, eta_t_ddot: np.ndarray, eps: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Desired pose of one follower (docs/reading-of-the-paper.md#controller).

    eta_d      = eta_t + R(psi_t) eps
    eta_d_dot  = eta_t_dot + R(psi_t) S(r_t) eps
    eta_d_ddot = eta_t_ddot + R(psi_t) (S(r_t)^2 + S(r_t_dot)) eps
    """
    Rt = rot(eta_t[2])
    St = skew(eta_t_dot[2])
    eta_d = eta_t + Rt @ eps
    eta_d_dot = eta_t_dot + Rt @ St @ eps
    eta_d_ddot = eta_t_ddot + Rt @ (St @ St + skew(eta_t_ddot[2])) @ eps
    return eta_d, eta_d_dot, eta_d_ddot


# --------------------------------------------------------------------------------------
# Closed loop
# --------------------------------------------------------------------------------------


class _Config:
    """Everything the closed-loop right-hand side needs (fixed during a run)."""

    def __init__(
        self,
        scheme,
        limits,
        eso_gains,
        hgo_gain,
        plant_scale,
        baseline,
        cbar_mode,
        eso_beta=ESO_B,
        eso_delta=(ESO_D, ESO_D, ESO_D),
    ):
        self.scheme = scheme
        self.observer = {"sc-eso": "eso", "eso": "eso", "hgo": "hgo", "none": "none"}[scheme]
        if scheme == "sc-eso":
            shaping = "sc"  # sc-eso always uses the SC function
        else:
            shaping = {"literal": "identity", "hard-clip": "clip", "observer-only": "sc"}[baseline]
        self.shape, self.shape_d = {
            "sc": (sc_function, sc_derivative),
            "clip": (hard_clip, hard_clip_derivative),
            "identity": (identity, identity_derivative),
        }[shaping]
        self.limits = np.asarray(limits, dtype=float)
        if eso_gains is None:
            scale = ESO_D ** (1.0 - ESO_B)
            eso_gains = (scale * 3 * ESO_W0, scale * 3 * ESO_W0**2, scale * ESO_W0**3)
        self.l1, self.l2, self.l3 = (float(g) for g in eso_gains)
        self.beta = float(eso_beta)
        self.delta = tuple(float(d) for d in eso_delta)  # fal's delta_1..3, one per equation
        self.hgo_gain = float(hgo_gain)
        self.cbar_mode = cbar_mode
        self.nominal = Model(1.0)
        self.plant = Model(plant_scale)
        self.n_obs = {"eso": 9, "hgo": 3, "none": 0}[self.observer]


def _closed_loop_rhs(t: float, y: np.ndarray, cfg: _Config, rec=None, j: int = 0) -> np.ndarray:
    """Time derivative of the whole closed-loop state y (3 vessels x (6 + n_obs)).

    Row i of y: [eta (3), nu (3), observer state]; observer state is [z1, z2, z3] for
    the ESO, [xi] for the HGO, empty without observer.  If ``rec`` is given, the
    signals of this evaluation are written into row j of the record arrays.

    Per vessel (nominal M for the controller and observer, plant M_p, C_p, D_p):
      eta_dot_m = R nu (measured)
      eta_e  = eta - eta_d (heading wrapped),  v_d = eta_d_dot - K S(eta_e)
      v_e    = eta_dot_m - v_d,  v_d_dot = eta_d_ddot - K S'(eta_e) (eta_dot_m - eta_d_dot)
      tau_c  = R^T (Cbar(v_d) v_d + theta_hat - S(Kp eta_e) - S(Kq v_e) + Mbar v_d_dot)
      tau    = clip(tau_c, -limits, limits)
      eta_dot = R nu,  nu_dot = M_p^-1 (tau + tau_d - tau_g - C_p(nu) nu - D_p nu)
    """
    dy = np.empty_like(y)
    M = cfg.nominal.M
    Minv = cfg.nominal.Minv
    plant = cfg.plant
    eta_t, eta_t_dot, eta_t_ddot = leader(t)

    for i in range(3):
        eta = y[i, 0:3]
        nu = y[i, 3:6]
        psi = eta[2]
        R = rot(psi)
        Mbar = R @ M @ R.T
        eta_dot = R @ nu  # measured earth-frame velocity
        Cbar_eta = cbar(psi, eta_dot, cfg.nominal, cfg.cbar_mode)

        # --- reference and errors
        eta_d, eta_d_dot, eta_d_ddot = formation_reference(eta_t, eta_t_dot, eta_t_ddot, EPS[i])
        eta_e = eta - eta_d
        eta_e[2] = wrap_angle(eta_e[2])
        v_d = eta_d_dot - K_GAIN * cfg.shape(eta_e)
        v_e = eta_dot - v_d
        v_d_dot = eta_d_ddot - K_GAIN * cfg.shape_d(eta_e) * (eta_dot - eta_d_dot)

        # --- disturbance estimate from the observer state
        if cfg.observer == "eso":
            z1, z2, z3 = y[i, 6:9], y[i, 9:12], y[i, 12:15]
            theta_hat = -Mbar @ z3
        elif cfg.observer == "hgo":
            xi = y[i, 6:9]
            theta_hat = xi - cfg.hgo_gain * (Mbar @ eta_dot)
        else:
            theta_hat = np.zeros(3)

        # --- control law and actuator clipping
        Cbar_vd = cbar(psi, v_d, cfg.nominal, cfg.cbar_mode)
        tau_c = R.T @ (
            Cbar_vd @ v_d + theta_hat - cfg.shape(KP * eta_e) - cfg.shape(KQ * v_e) + Mbar @ v_d_dot
        )
        tau = np.clip(tau_c, -cfg.limits, cfg.limits)

        # --- plant (scaled coefficients)
        nu_dot = plant.Minv @ (
            tau + tau_d(nu, t) - tau_g(nu) - plant.coriolis(nu) @ nu - plant.D @ nu
        )
        dy[i, 0:3] = eta_dot
        dy[i, 3:6] = nu_dot

        # --- observer dynamics (earth frame, nominal model)
        R_tau = R @ tau
        if cfg.observer == "eso":
            Mbar_inv = R @ Minv @ R.T
            G = -Mbar_inv @ (Cbar_eta @ eta_dot)
            B_tau = Mbar_inv @ R_tau
            e1 = z1 - eta
            dy[i, 6:9] = z2 - cfg.l1 * fal(e1, cfg.beta, cfg.delta[0])
            dy[i, 9:12] = z3 + G + B_tau - cfg.l2 * fal(e1, cfg.beta, cfg.delta[1])
            dy[i, 12:15] = -cfg.l3 * fal(e1, cfg.beta, cfg.delta[2])
        elif cfg.observer == "hgo":
            r = nu[2]
            S_r = skew(r)
            Mbar_dot = R @ (S_r @ M - M @ S_r) @ R.T
            dy[i, 6:9] = -cfg.hgo_gain * theta_hat + cfg.hgo_gain * (
                R_tau - Cbar_eta @ eta_dot + Mbar_dot @ eta_dot
            )

        if rec is not None:
            # True compound disturbance: theta = R tau - Mbar eta_ddot - Cbar(eta_dot) eta_dot
            eta_ddot = R @ skew(nu[2]) @ nu + R @ nu_dot
            theta = R_tau - Mbar @ eta_ddot - Cbar_eta @ eta_dot
            rec["eta"][j, i] = eta
            rec["nu"][j, i] = nu
            rec["eta_d"][j, i] = eta_d
            rec["eta_e"][j, i] = eta_e
            rec["v_e"][j, i] = v_e
            rec["tau_c"][j, i] = tau_c
            rec["tau"][j, i] = tau
            rec["theta"][j, i] = theta
            rec["theta_hat"][j, i] = theta_hat
    return dy


def _check_state(t: float, y: np.ndarray) -> None:
    """Raise RuntimeError if any state is non-finite or |nu| exceeds NU_DIVERGED."""
    for i in range(y.shape[0]):
        if not np.all(np.isfinite(y[i])) or np.max(np.abs(y[i, 3:6])) > NU_DIVERGED:
            raise RuntimeError(
                f"simulation diverged at t = {t:.4f} s: vessel {i + 1} (index {i}) has a "
                f"non-finite state or |nu| > {NU_DIVERGED:g} (nu = {y[i, 3:6]})"
            )


def simulate_paper_numpy(
    scheme: str = "sc-eso",
    dt: float = 0.01,
    t_end: float = 100 * np.pi,
    record_every: int = 1,
    limits=TAU_MAX,
    eso_gains=None,
    hgo_gain: float = 3.0,
    plant_scale: float = 1.05,
    baseline: str = "literal",
    cbar: str = "kinematic",
    eso_beta: float = ESO_B,
    eso_delta=(ESO_D, ESO_D, ESO_D),
    eta0=ETA0,
    nu0=None,
) -> dict:
    """Simulate the paper's three-vessel closed loop with fixed-step RK4, step by step.

    Parameters
    ----------
    scheme : "sc-eso" | "eso" | "hgo" | "none"
        sc-eso: SC shaping function + ESO.  eso / hgo: that observer with the baseline
        shaping; none: theta_hat = 0 with the baseline shaping.
    dt, t_end : step [s] and final time [s]; N = round(t_end / dt) steps.
    record_every : record every this many steps (records at t = k dt record_every,
        including t = 0; N // record_every + 1 records).
    limits : (tau_u, tau_v, tau_r) symmetric actuator limits, same for every vessel.
    eso_gains : (l1, l2, l3) or None for the bandwidth gains
        l = d^(1-b) (3 w0, 3 w0^2, w0^3), w0 = 3, b = 0.5, d = 0.1.
    hgo_gain : Y of the HGO.
    plant_scale : the plant uses plant_scale x every Table-1 coefficient; the controller
        and observer use Table 1.
    baseline : shaping used by the comparison schemes: "literal" (S = identity),
        "hard-clip" (S = clip at p), "observer-only" (S = SC function).
    cbar : "kinematic" (Cbar = -R M S(x_3) R^T) or "full" (R (C(R^T x) - M S(x_3)) R^T).
    eso_beta, eso_delta : fal's exponent and its three linear-zone half widths (delta_1..3,
        one per ESO equation); eso_gains must then be given for other than (0.5, 0.1).
    eta0, nu0 : initial poses [x, y, psi] (m, m, rad; psi not wrapped) and body velocities
        [u, v, r] (m/s, m/s, rad/s), each (3, 3); nu0 None means at rest.

    Returns
    -------
    dict with "t" (n_rec,) and, each (n_rec, 3, 3): "eta", "nu", "eta_d", "eta_e",
    "v_e", "tau_c", "tau", "theta", "theta_hat".  Each record is evaluated at the state
    at that time, exactly as RK4 stage 1.

    Raises
    ------
    RuntimeError if the state becomes non-finite or |nu| > 1e3 (names time and vessel).
    """
    if scheme not in SCHEMES:
        raise ValueError(f"scheme must be one of {SCHEMES}, got {scheme!r}")
    if baseline not in BASELINES:
        raise ValueError(f"baseline must be one of {BASELINES}, got {baseline!r}")
    if cbar not in CBAR_MODES:
        raise ValueError(f"cbar must be one of {CBAR_MODES}, got {cbar!r}")
    record_every = int(record_every)
    if record_every < 1:
        raise ValueError("record_every must be >= 1")

    cfg = _Config(
        scheme, limits, eso_gains, hgo_gain, plant_scale, baseline, cbar, eso_beta, eso_delta
    )
    n_steps = int(round(t_end / dt))
    n_rec = n_steps // record_every + 1

    # Initial closed-loop state: eta(0), nu(0), observer states.
    y = np.zeros((3, 6 + cfg.n_obs))
    y[:, 0:3] = eta0
    if nu0 is not None:
        y[:, 3:6] = nu0
    if cfg.observer == "eso":
        y[:, 6:9] = eta0  # z1(0) = eta(0), z2(0) = z3(0) = 0 (also for a moving start)
    elif cfg.observer == "hgo":
        for i in range(3):  # xi(0) = Y Mbar eta_dot(0) (= 0 when nu(0) = 0)
            R = rot(y[i, 2])
            y[i, 6:9] = cfg.hgo_gain * (R @ cfg.nominal.M @ R.T) @ (R @ y[i, 3:6])

    rec = {key: np.zeros((n_rec, 3, 3)) for key in RECORD_KEYS}
    rec["t"] = np.arange(n_rec) * (dt * record_every)

    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(n_steps):
            t = k * dt
            if k % record_every == 0:
                k1 = _closed_loop_rhs(t, y, cfg, rec, k // record_every)
            else:
                k1 = _closed_loop_rhs(t, y, cfg)
            k2 = _closed_loop_rhs(t + 0.5 * dt, y + 0.5 * dt * k1, cfg)
            k3 = _closed_loop_rhs(t + 0.5 * dt, y + 0.5 * dt * k2, cfg)
            k4 = _closed_loop_rhs(t + dt, y + dt * k3, cfg)
            y = y + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            _check_state((k + 1) * dt, y)
        if n_steps % record_every == 0:
            _closed_loop_rhs(n_steps * dt, y, cfg, rec, n_steps // record_every)
    return rec


def _trapezoid(y: np.ndarray, x: np.ndarray) -> float:
    """Trapezoid integral of samples y over x (written out: works on any NumPy)."""
    return float(0.5 * np.sum((y[1:] + y[:-1]) * np.diff(x)))


if __name__ == "__main__":
    start = time.perf_counter()
    out = simulate_paper_numpy("sc-eso")
    wall = time.perf_counter() - start
    print(f"sc-eso paper run (dt = 0.01, t_end = 100 pi): {wall:.1f} s wall time")
    for vessel in range(3):
        iae_y = _trapezoid(np.abs(out["eta_e"][:, vessel, 1]), out["t"])
        print(f"  vessel {vessel + 1}: IAE(y_e) = {iae_y:.2f}")
