"""Analytic results for the verification of the fleets that communicate (issue 11).

Independent of the engine: NumPy and SciPy only, from the equations below. The test
fleet is a linear double integrator per axis (M = diag(m, m, Iz), m11 = m22, no damping,
heading held at 0) under the PD law of examples/pd_controller.py, which with a perfect
model gives e'' + Kd e' + Kp e = 0 per axis, e = eta - eta_r. With the fused reference
of :mod:`shoal.guidance.formation` and the ideal-slot error xi = p - slot (m), per axis::

    xi'' + Kd (I - W) xi' + Kp (I - W) xi = 0,   W = (B + D)^-1 A,
    I - W = (B + D)^-1 (L + B)

(A: adjacency a_ij, D: in-degrees, B: pinning b_i; see :class:`shoal.guidance.graph.Graph`),
so the modes are s^2 + Kd mu s + Kp mu = 0 for each eigenvalue mu of I - W. With a
delay tau on every link the neighbour terms are taken at t - tau::

    xi'' + Kd xi' + Kp xi = W (Kd xi'(t - tau) + Kp xi(t - tau))

whose modes, for each eigenvalue lambda of W, are
s^2 + Kd s + Kp - lambda e^{-s tau} (Kd s + Kp) = 0 (Olfati-Saber and Murray 2004 for the
method; here with the leader's term on the left undelayed).

Symbols: Kp (1/s^2), Kd (1/s), tau (s), dt (s), xi (m), xi' (m/s), s and w (rad/s).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

__all__ = [
    "coupling",
    "normalised_laplacian",
    "modal_poles",
    "slowest_rate",
    "closed_loop_matrix",
    "modal_solution",
    "sampled_solution",
    "held_slowest_rate",
    "crossing_frequencies",
    "delay_margin",
    "dde_solution",
    "envelope_rate",
    "markov_loss_std",
    "random_rooted_graph",
]


def coupling(graph) -> np.ndarray:
    """W = (B + D)^-1 A (n, n): the weight of each neighbour in a vessel's fused
    reference (rows sum to 1 - b_i / (b_i + d_i))."""
    a = graph.adjacency()
    total = a.sum(axis=1) + graph.pinning()
    if np.any(total <= 0):
        raise ValueError("every vessel needs a source (b_i + d_i > 0)")
    return a / total[:, None]


def normalised_laplacian(graph) -> np.ndarray:
    """I - W = (B + D)^-1 (L + B) (n, n), dimensionless."""
    return np.eye(graph.n) - coupling(graph)


def modal_poles(graph, kp: float, kd: float) -> np.ndarray:
    """The 2n poles s (rad/s) of the closed loop: roots of s^2 + Kd mu s + Kp mu, per
    eigenvalue mu of I - W."""
    mus = np.linalg.eigvals(normalised_laplacian(graph))
    return np.concatenate([np.roots([1.0, kd * mu, kp * mu]) for mu in mus])


def slowest_rate(graph, kp: float, kd: float) -> float:
    """max Re(s) over the poles (1/s): the envelope of ||xi|| decays as e^{rate t}."""
    return float(np.max(modal_poles(graph, kp, kd).real))


def closed_loop_matrix(graph, kp: float, kd: float) -> np.ndarray:
    """The 2n x 2n matrix of z' = F z, z = (xi, xi') of one axis, no delay, no hold."""
    n = graph.n
    m = normalised_laplacian(graph)
    f = np.zeros((2 * n, 2 * n))
    f[:n, n:] = np.eye(n)
    f[n:, :n] = -kp * m
    f[n:, n:] = -kd * m
    return f


def modal_solution(graph, kp, kd, xi0, xi_dot0, t) -> np.ndarray:
    """xi(t) (len(t), n) of one axis from xi(0), xi'(0): expm(F t) z0 (continuous
    messages, no hold)."""
    f = closed_loop_matrix(graph, kp, kd)
    z0 = np.concatenate([np.asarray(xi0, float), np.asarray(xi_dot0, float)])
    n = graph.n
    return np.array([(expm(f * tk) @ z0)[:n] for tk in np.atleast_1d(t)])


def _step_maps(n: int, kp: float, kd: float, dt: float):
    """(Phi, Gamma, Gamma2) of z' = A0 z + u0 + u1 s over one step, A0 = [[0, I], [-Kp I,
    -Kd I]], s the time into the step: z(dt) = Phi z(0) + Gamma u0 + Gamma2 u1 (exact, from
    the exponential of the augmented matrix [[A0, I, 0], [0, 0, I], [0, 0, 0]])."""
    a0 = np.zeros((2 * n, 2 * n))
    a0[:n, n:] = np.eye(n)
    a0[n:, :n] = -kp * np.eye(n)
    a0[n:, n:] = -kd * np.eye(n)
    m = 2 * n
    aug = np.zeros((3 * m, 3 * m))
    aug[:m, :m] = a0
    aug[:m, m : 2 * m] = np.eye(m)
    aug[m : 2 * m, 2 * m :] = np.eye(m)
    e = expm(aug * dt)
    return e[:m, :m], e[:m, m : 2 * m], e[:m, 2 * m :]


def sampled_solution(
    graph, kp, kd, xi0, xi_dot0, dt, n_steps, delay_steps=0, lead_speed=0.0, every=1
) -> np.ndarray:
    """xi at t_k = k dt, k = 0..n_steps ((n_steps + 1, n)) of one axis when each vessel
    holds its neighbours' messages over a step (zero-order hold): over [t_k, t_k + dt] the
    neighbour terms are W (Kp xi(t_m) + Kd xi'(t_m)), t_m the send time of the newest
    message delivered by t_k: messages are sent every ``every`` steps (the network's rate)
    and arrive ``delay_steps`` steps later, so m = ((k - delay_steps) // every) every.
    Until the first message is delivered (k < delay_steps) a pinned vessel hears only the
    leader (its W row is 0: it tracks its slot) and one that is not holds its station (its
    initial pose, at rest: e = xi - xi0 + v t), as the network's docstring says. Exact for
    the held inputs (no integration error).

    ``lead_speed`` (m/s) is the leader's speed along this axis (a straight path): a held
    message is a pose of the past while the slot moves on, so the reference error gains
    w_i v (t - t_m), w_i = sum_j W_ij (the message is not extrapolated to its age)."""
    n = graph.n
    w = coupling(graph)
    phi, gamma, gamma2 = _step_maps(n, kp, kd, dt)
    bh = np.zeros((2 * n, 2 * n))
    bh[n:, :n] = kp * w
    bh[n:, n:] = kd * w
    ramp = np.concatenate([np.zeros(n), -kp * w.sum(axis=1) * lead_speed])
    home = (graph.pinning() <= 0).astype(float)  # the vessels that hold station at first
    home_ramp = np.concatenate([np.zeros(n), home * kp * lead_speed])
    zs = np.empty((n_steps + 1, 2 * n))
    zs[0] = np.concatenate([np.asarray(xi0, float), np.asarray(xi_dot0, float)])
    for k in range(n_steps):
        if k >= delay_steps:
            m = (k - delay_steps) // every * every
            # the ramp starts at the message's age at t_k
            u0 = bh @ zs[m] + ramp * ((k - m) * dt)
            zs[k + 1] = phi @ zs[k] + gamma @ u0 + gamma2 @ ramp
        else:
            # a' = -Kp xi - Kd xi' (in Phi) + Kp (xi0 - v t) - Kd v for those holding station
            u0 = np.concatenate([np.zeros(n), home * kp * (zs[0, :n] - lead_speed * k * dt)
                                 - home * kd * lead_speed])  # fmt: skip
            zs[k + 1] = phi @ zs[k] + gamma @ u0 + gamma2 @ (-home_ramp)
    return zs[:, :n]


def held_slowest_rate(graph, kp: float, kd: float, dt: float) -> float:
    """The slowest decay rate (1/s) of :func:`sampled_solution`'s one-step map (no delay):
    max log|eig(Phi + Gamma Bh)| / dt. It tends to :func:`slowest_rate` as dt -> 0; the
    hold adds about Kp lambda(W) dt / 2 of damping to each mode, so lightly damped slow
    modes decay measurably faster at dt = 0.01 s."""
    n = graph.n
    w = coupling(graph)
    phi, gamma, _ = _step_maps(n, kp, kd, dt)
    bh = np.zeros((2 * n, 2 * n))
    bh[n:, :n] = kp * w
    bh[n:, n:] = kd * w
    return float(np.max(np.log(np.abs(np.linalg.eigvals(phi + gamma @ bh)))) / dt)


def crossing_frequencies(kp: float, kd: float, gain: float) -> np.ndarray:
    """The w > 0 (rad/s) where |gain G(j w)| = 1, G(s) = (Kd s + Kp) / (s^2 + Kd s + Kp):
    the roots u = w^2 > 0 of u^2 + (Kd^2 (1 - g^2) - 2 Kp) u + Kp^2 (1 - g^2) = 0."""
    g2 = gain * gain
    roots = np.roots([1.0, kd * kd * (1.0 - g2) - 2.0 * kp, kp * kp * (1.0 - g2)])
    u = roots[np.abs(roots.imag) < 1e-12].real
    return np.sort(np.sqrt(u[u > 0]))


def delay_margin(kp: float, kd: float, eigenvalues) -> tuple[float, float]:
    """(tau*, w*): the smallest delay (s) at which a mode s^2 + Kd s + Kp - lambda e^{-s
    tau} (Kd s + Kp) = 0 of some eigenvalue lambda of W has a root s = j w* on the
    imaginary axis; (inf, nan) if none ever does. The phase condition
    arg(lambda G(j w)) - w tau = 2 pi k gives tau = (arg(lambda G(j w)) mod 2 pi) / w."""
    best = (math.inf, math.nan)
    for lam in np.atleast_1d(eigenvalues):
        lam = complex(lam)
        if abs(lam) == 0:
            continue
        for w in crossing_frequencies(kp, kd, abs(lam)):
            s = 1j * w
            g = lam * (kd * s + kp) / (s * s + kd * s + kp)
            phase = math.atan2(g.imag, g.real) % (2 * math.pi)
            tau = phase / w
            if tau == 0:  # a root on the axis without delay: the margin is 0
                tau = 0.0
            if tau < best[0]:
                best = (tau, float(w))
    return best


def dde_solution(kp, kd, lam, tau, x0, t_end, h=None) -> tuple[np.ndarray, np.ndarray]:
    """(t, x) of the scalar modal equation x'' + Kd x' + Kp x = lam (Kd x'(t - tau) + Kp
    x(t - tau)) by the method of steps: RK4 with a step h dividing tau, the delayed terms
    read from the stored solution (halfway values by cubic Hermite interpolation), the
    history x = x0, x' = 0 before t = 0. Independent of the engine and of
    :func:`delay_margin`."""
    if h is None:
        h = tau / max(1, round(tau / 0.005))
    m = max(1, round(tau / h))
    h = tau / m
    n = int(math.ceil(t_end / h))
    x = np.empty(n + 1)
    v = np.empty(n + 1)
    acc = np.empty(n + 1)
    x[0], v[0] = x0, 0.0

    def lagged(k: int, half: bool):
        # the state at t_k + (h/2 if half) - tau, i.e. grid point k - m (+ 1/2)
        j = k - m
        if j < 0 or (half and j + 1 < 0):
            return x0, 0.0
        if not half:
            return x[j], v[j]
        # cubic Hermite between grid points j and j + 1 (both known: j + 1 <= k)
        xa, xb, va, vb = x[j], x[j + 1], v[j], v[j + 1]
        aa, ab = acc[j], acc[j + 1]
        xm = 0.5 * (xa + xb) + h * (va - vb) / 8.0
        vm = 0.5 * (va + vb) + h * (aa - ab) / 8.0
        return xm, vm

    def f(xk, vk, xl, vl):
        return -kd * vk - kp * xk + lam * (kd * vl + kp * xl)

    for k in range(n):
        x_l0, v_l0 = lagged(k, False)
        acc[k] = f(x[k], v[k], x_l0, v_l0)  # before the halfway value, which may read it
        x_lh, v_lh = lagged(k, True)
        x_l1, v_l1 = lagged(k + 1, False)
        k1x, k1v = v[k], acc[k]
        k2x, k2v = v[k] + 0.5 * h * k1v, f(x[k] + 0.5 * h * k1x, v[k] + 0.5 * h * k1v, x_lh, v_lh)
        k3x, k3v = v[k] + 0.5 * h * k2v, f(x[k] + 0.5 * h * k2x, v[k] + 0.5 * h * k2v, x_lh, v_lh)
        k4x, k4v = v[k] + h * k3v, f(x[k] + h * k3x, v[k] + h * k3v, x_l1, v_l1)
        x[k + 1] = x[k] + h * (k1x + 2 * k2x + 2 * k3x + k4x) / 6.0
        v[k + 1] = v[k] + h * (k1v + 2 * k2v + 2 * k3v + k4v) / 6.0
    acc[n] = f(x[n], v[n], *lagged(n, False))
    return np.arange(n + 1) * h, x


def envelope_rate(t, y, t0: float, t1: float) -> float:
    """The slope (1/s) of a least-squares line through log of the local maxima of |y|
    (the envelope) for t0 <= t <= t1: the decay (< 0) or growth (> 0) rate."""
    t = np.asarray(t, float)
    a = np.abs(np.asarray(y, float))
    inside = (t >= t0) & (t <= t1)
    k = np.flatnonzero(inside[1:-1] & (a[1:-1] >= a[:-2]) & (a[1:-1] >= a[2:])) + 1
    if k.size < 2:
        raise ValueError(f"fewer than two peaks between {t0} s and {t1} s")
    slope, _ = np.polyfit(t[k], np.log(a[k]), 1)
    return float(slope)


def markov_loss_std(loss, n_messages: int) -> float:
    """The standard deviation of the fraction of ``n_messages`` consecutive messages lost
    on one link whose Gilbert-Elliott chain starts stationary. The loss indicator X_k is
    Bernoulli(l(S_k)) given the state, so Var X_k = m (1 - m) and Cov(X_k, X_{k+j}) =
    (l_bad - l_good)^2 pi (1 - pi) rho^j, pi the bad fraction, rho = 1 - p_gb - p_bg."""
    m = loss.mean_loss
    pi = loss.bad_fraction
    rho = 1.0 - loss.p_good_bad - loss.p_bad_good
    n = int(n_messages)
    j = np.arange(1, n)
    cov = (loss.loss_bad - loss.loss_good) ** 2 * pi * (1 - pi) * np.sum((n - j) * rho**j)
    var = n * m * (1 - m) + 2.0 * cov
    return math.sqrt(max(var, 0.0)) / n


def random_rooted_graph(n: int, seed: int, extra: int = 4):
    """A random directed graph over n vessels with a spanning tree from the leader: each
    vessel k >= 1 hears one random earlier vessel (vessel 0 is pinned), plus ``extra``
    random edges and one more pin, weights uniform in [0.5, 2]."""
    from shoal.guidance.graph import LEADER, Graph

    rng = np.random.default_rng(seed)
    edges = {(LEADER, 0): 1.0}
    for k in range(1, n):
        edges[(int(rng.integers(0, k)), k)] = float(rng.uniform(0.5, 2.0))
    edges[(LEADER, int(rng.integers(1, n)))] = float(rng.uniform(0.5, 2.0))
    while len(edges) < n + 1 + extra:
        j, i = (int(v) for v in rng.integers(0, n, size=2))
        if j != i and (j, i) not in edges:
            edges[(j, i)] = float(rng.uniform(0.5, 2.0))
    return Graph(n, tuple((j, i, w) for (j, i), w in edges.items()))


def _implied(src, eps):
    """[eta, eta_dot, eta_ddot] (9) implied for a vessel at offset eps (3, m, m, rad) in
    the frame of ``src`` = [eta (3), eta_dot (3), eta_ddot (3)] (Fu et al. 2021, Eq. 4
    with its derivatives; written here from the formulas, not from shoal's kernel)."""
    x, y, psi, xd, yd, r, xdd, ydd, rd = src
    c, s = math.cos(psi), math.sin(psi)
    ex, ey, ep = eps
    a0, a1 = -r * ey, r * ex  # S(r) eps
    b0, b1 = -r * r * ex - rd * ey, -r * r * ey + rd * ex  # (S(r)^2 + S(r_dot)) eps
    return np.array([
        x + c * ex - s * ey, y + s * ex + c * ey, psi + ep,
        xd + c * a0 - s * a1, yd + s * a0 + c * a1, r,
        xdd + c * b0 - s * b1, ydd + s * b0 + c * b1, rd,
    ])  # fmt: skip


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def replica_fleet(run, dt: float, n_steps: int, kp: float, kd: float, delay_steps: int = 0):
    """An independent simulation of a run of exact double integrators (earth frame, x, y,
    psi each obey eta'' = a) under the PD law a = eta_r'' - Kp e - Kd e', e = eta - eta_r
    (heading wrapped), with the fused reference of :mod:`shoal.guidance.formation`:
    vessel i's eta_r is the weighted mean of its slot behind the leader (b_i) and of
    :func:`_implied` (message of j, delta_ij) (a_ij), headings unwrapped around the first
    source's. Messages every step (:mod:`shoal.model.network`): at the start of step k
    every vessel sends its measured position and velocity with the heading, yaw rate and
    accelerations of its reference as last evaluated (its whole reference with
    ``Consensus(share="reference")``; before the first evaluation the reference is its
    slot, or its home pose at rest); they arrive ``delay_steps`` steps later and the
    receivers hold the newest over each step, moved on by its age at constant
    acceleration where the run's network predicts. Before its first message arrives a
    sender is not heard; a vessel that hears no one and is not pinned holds its initial
    pose (at rest). RK4. Returns (eta, eta_r) at t_k = k dt, each (n_steps + 1, n, 3)."""
    from shoal.guidance.path import LEADER_SIZE, leader_state

    links = run.reference_links()
    n = run.n_vessels
    table = run.path.table()
    lead = np.empty(LEADER_SIZE)

    def slot(i, t):
        leader_state(table, table.shape[0], run.path.speed, t, lead)
        return _implied(lead[:9], links.slots[i])

    predict = run.network is not None and getattr(run.network, "predict", False)

    def moved_on(msg, age):
        if not predict:
            return msg
        pos, vel, acc = msg[:3], msg[3:6], msg[6:9]
        return np.concatenate([pos + age * vel + 0.5 * age * age * acc, vel + age * acc, acc])

    def fuse(i, t, held, age=0.0):
        out = np.zeros(9)
        w_sum, base = 0.0, 0.0
        sources = []
        if links.pin[i] > 0:
            sources.append((links.pin[i], slot(i, t)))
        for j, a, delta in links.senders[i]:
            if held is not None:
                sources.append((a, _implied(moved_on(held[j], age), delta)))
        if not sources:
            return np.concatenate([run.eta0[i], np.zeros(6)])
        for k, (w, src) in enumerate(sources):
            if k == 0:
                base = src[2]
            src = src.copy()
            src[2] = base + _wrap(src[2] - base)
            out += w * src
            w_sum += w
        return out / w_sum

    c0, s0 = np.cos(run.eta0[:, 2]), np.sin(run.eta0[:, 2])
    u, v = run.nu0[:, 0], run.nu0[:, 1]
    x = np.concatenate([run.eta0, np.column_stack([c0 * u - s0 * v, s0 * u + c0 * v,
                                                   run.nu0[:, 2]])], axis=1)  # fmt: skip
    share_reference = getattr(run.formation, "share", "state") == "reference"
    nref = np.array([fuse(i, 0.0, None) for i in range(n)])
    etas, refs = np.empty((n_steps + 1, n, 3)), np.empty((n_steps + 1, n, 3))

    def rhs(t, x, held, t_sent):
        dx = np.empty_like(x)
        for i in range(n):
            ref = fuse(i, t, held, t - t_sent)
            nref[i] = ref
            e = x[i, :3] - ref[:3]
            e[2] = _wrap(e[2])
            dx[i, :3] = x[i, 3:]
            dx[i, 3:] = ref[6:] - kp * e - kd * (x[i, 3:] - ref[3:6])
        return dx

    sent = []
    for k in range(n_steps + 1):
        t = k * dt
        msg = nref.copy()  # the messages sent at t_k
        if not share_reference:
            msg[:, [0, 1, 3, 4]] = x[:, [0, 1, 3, 4]]  # measured position and velocity
        sent.append(msg)
        held = sent[k - delay_steps] if k >= delay_steps else None
        t_sent = (k - delay_steps) * dt
        k1 = rhs(t, x, held, t_sent)
        etas[k], refs[k] = x[:, :3], nref[:, :3]
        if k == n_steps:
            break
        k2 = rhs(t + dt / 2, x + dt / 2 * k1, held, t_sent)
        k3 = rhs(t + dt / 2, x + dt / 2 * k2, held, t_sent)
        k4 = rhs(t + dt, x + dt * k3, held, t_sent)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return etas, refs
