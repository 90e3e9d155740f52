"""The engine's side of fleets that communicate: each vessel's row of the network array
(its formation links, the messages it sent and holds, its avoidance settings and totals),
and the compiled steps that send, deliver and fuse messages and repel.

A run's network array has shape (n_vessels, NET_SIZE); row i holds, at fixed offsets
(``N_*``), vessel i's pinning weight, its links' settings, the network's and the
avoidance's parameters, its counters; then, at the offsets stored in the row itself:

- the obstacles (3 per obstacle: x, y, radius);
- the ring of the last ``ring`` messages vessel i *sent* (``NM`` values each: the send
  time, then 11 values in the layout of :func:`shoal.guidance.path.leader_state`: eta,
  eta_dot, the feed-forward eta_ddot, cos psi, sin psi), so that every receiver reads it;
- one block per link into vessel i (``L_ARR + ring`` values each): sender, weight, offset delta
  (3), the Gilbert-Elliott state, the link's delay, jitter and loss model, the message
  held (``NM``: its send time, -1 before the first), and the arrival time of each message
  in the sender's ring (inf: lost, or already taken).

See :mod:`shoal.model.network` for the semantics and :mod:`shoal.guidance.formation` for
the fused reference.
"""

from __future__ import annotations

import math

import numpy as np

from shoal.control.controllers import wrap_angle
from shoal.engine.jit import kernel
from shoal.engine.rng import key_parts, stream_keys, uniform
from shoal.guidance.avoidance import repulsion
from shoal.guidance.formation import desired_state
from shoal.model.network import BernoulliLoss, GilbertElliottLoss

__all__ = ["pack_network", "NM"]

NM = 12  # a message: send time, then the leader_state layout (11)
N_PIN, N_NIN, N_EVERY = 0, 1, 2  # 3-10: unused (the links' settings are in their blocks)
N_TRIG, N_TPOS, N_TPSI, N_TVEL = 11, 12, 13, 14
N_RING, N_KEYLO, N_KEYHI = 15, 16, 17
N_SENT, N_RECV, N_LOST, N_K = 18, 19, 20, 21
N_LAST = 22  # 6: the state last sent (x, y, psi, x_dot, y_dot, r)
N_HOME = 28  # 3: the pose held by a vessel that hears no one
N_AVOID, N_SAFE, N_DET, N_GAIN, N_NOBS, N_COLL, N_VES = 31, 32, 33, 34, 35, 36, 37
N_INCOLL, N_MINOBS, N_BELOW, N_NCOLL, N_MAXAGE, N_AGE = 38, 39, 40, 41, 42, 43
N_OFFRING, N_OFFLINK = 44, 45
N_SHARE = 46  # 0: a message carries the sender's measured state; 1: its reference
N_NREF = 47  # 9: the vessel's last fused reference (eta_r and its two derivatives)
N_PREDICT = 56  # 1: a message held is extrapolated by its age before it is used
N_DAMP = 57  # the avoidance's damping of the approach speed (N s/m)
N_NOUT = 58  # how many vessels hear this one (0: it sends nothing)
N_OBS = 59  # obstacles start here
L_SEND, L_A, L_DELTA, L_GE = 0, 1, 2, 5
# the link's own delay, jitter and loss model (the network's, or its Link's)
L_DELAY, L_JITTER, L_LOSS, L_P, L_GB, L_BG, L_LG, L_LB = 6, 7, 8, 9, 10, 11, 12, 13
L_HELD = 14
L_ARR = L_HELD + NM
_HEADER = N_OBS


def _link_size(ring: int) -> int:
    return L_ARR + ring


def _ring_length(net, dt: float, every: int) -> int:
    """Messages a sender keeps: enough that none is overwritten before it arrives."""
    if net is None:
        return 2
    longest = net.longest_delay / (every * dt)
    return int(math.ceil(longest)) + 2


def _every(net, dt: float, run_label: str) -> int:
    if net is None or net.rate is None:
        return 1
    ratio = 1.0 / (net.rate * dt)
    k = round(ratio)
    if k < 1 or abs(ratio - k) > 1e-6 * max(1.0, k):
        raise ValueError(
            f"{run_label}: network.rate ({net.rate:g} Hz, a message every {1 / net.rate:g} s) "
            f"must give a whole number of plant steps (dt = {dt:g} s): choose a rate of "
            f"{1 / dt:g} Hz divided by a whole number"
        )
    return k


def pack_network(grp, options) -> np.ndarray:
    """The network arrays of a group of runs (same vessel count), shape (R, V, NET_SIZE),
    with every counter zero, no message held and none in flight."""
    dt = options.dt
    n_v = grp[0].n_vessels
    links = [r.reference_links() for r in grp]
    everys = [_every(r.network, dt, r.label) for r in grp]
    ring = max(_ring_length(r.network, dt, k) for r, k in zip(grp, everys, strict=True))
    n_obs = max(len(r.avoidance.obstacles) if r.avoidance else 0 for r in grp)
    n_links = max([len(s) for lk in links for s in lk.senders] + [0])
    off_ring = _HEADER + 3 * n_obs
    off_link = off_ring + ring * NM
    size = off_link + n_links * _link_size(ring)
    out = np.zeros((len(grp), n_v, size))
    for k, (r, lk, every) in enumerate(zip(grp, links, everys, strict=True)):
        net = r.network
        keys = stream_keys(net.seed if net is not None else 0, 6, n=n_v)
        for i in range(n_v):
            row = out[k, i]
            row[N_PIN] = lk.pin[i]
            row[N_NIN] = len(lk.senders[i])
            row[N_NOUT] = sum(1 for s in lk.senders for j, _, _ in s if j == i)
            row[N_EVERY] = every
            row[N_RING] = ring
            row[N_KEYLO], row[N_KEYHI] = key_parts(int(keys[i]))
            row[N_OFFRING] = off_ring
            row[N_OFFLINK] = off_link
            row[N_HOME : N_HOME + 3] = r.eta0[i]
            row[N_MINOBS] = np.inf
            row[N_SHARE] = 1.0 if getattr(r.formation, "share", "state") == "reference" else 0.0
            if net is not None:
                row[N_PREDICT] = 1.0 if net.predict else 0.0
                if net.trigger is not None:
                    t = net.trigger
                    row[N_TRIG] = 1
                    row[N_TPOS] = np.inf if t.position is None else t.position
                    row[N_TPSI] = np.inf if t.heading is None else t.heading
                    row[N_TVEL] = np.inf if t.velocity is None else t.velocity
            av = r.avoidance
            if av is not None:
                row[N_AVOID] = 1
                row[N_SAFE] = av.safety_radius
                row[N_DET] = av.detection_radius
                row[N_GAIN] = av.gain
                row[N_NOBS] = len(av.obstacles)
                row[N_COLL] = av.collision
                row[N_VES] = 1.0 if av.vessels else 0.0
                row[N_DAMP] = av.damping
                for m, o in enumerate(av.obstacles):
                    row[N_OBS + 3 * m : N_OBS + 3 * m + 3] = (o.x, o.y, o.radius)
            for m in range(ring):
                row[off_ring + m * NM] = -1.0  # no message in this slot yet
            for li, (j, a, delta) in enumerate(lk.senders[i]):
                b0 = off_link + li * _link_size(ring)
                row[b0 + L_SEND] = j
                row[b0 + L_A] = a
                row[b0 + L_DELTA : b0 + L_DELTA + 3] = delta
                row[b0 + L_HELD] = -1.0
                row[b0 + L_ARR : b0 + L_ARR + ring] = np.inf
                if net is not None:
                    _pack_link(row[b0 : b0 + L_HELD], *net.link(j, i))
    return out


def _pack_link(blk: np.ndarray, delay: float, jitter: float, loss) -> None:
    """A link's delay, jitter and loss model into its block."""
    blk[L_DELAY] = delay
    blk[L_JITTER] = jitter
    if isinstance(loss, BernoulliLoss):
        blk[L_LOSS] = 1
        blk[L_P] = loss.p
    elif isinstance(loss, GilbertElliottLoss):
        blk[L_LOSS] = 2
        blk[L_P] = loss.bad_fraction
        blk[L_GB], blk[L_BG] = loss.p_good_bad, loss.p_bad_good
        blk[L_LG], blk[L_LB] = loss.loss_good, loss.loss_bad


# ---------------------------------------------------------------------------
# Compiled: messages
# ---------------------------------------------------------------------------


@kernel(inline="always")
def _link(row, li):
    """The block of link li into the vessel of ``row`` (a view)."""
    size = L_ARR + int(row[N_RING])
    start = int(row[N_OFFLINK]) + li * size
    return row[start : start + size]


@kernel(inline="always")
def _should_send(row, meas):
    """Whether a vessel sends at this tick: always without a trigger or for its first
    message; with the trigger, when its state moved beyond a threshold since the last."""
    if row[N_TRIG] < 0.5 or row[N_K] < 0.5:
        return True
    dx = meas[0] - row[N_LAST]
    dy = meas[1] - row[N_LAST + 1]
    if math.sqrt(dx * dx + dy * dy) > row[N_TPOS]:
        return True
    if abs(wrap_angle(meas[2] - row[N_LAST + 2])) > row[N_TPSI]:
        return True
    du = meas[3] - row[N_LAST + 3]
    dv = meas[4] - row[N_LAST + 4]
    return math.sqrt(du * du + dv * dv) > row[N_TVEL]


@kernel(inline="always")
def _is_lost(row, blk, sender, k):
    """Draw whether message k from ``sender`` is lost on the link ``blk`` into the vessel of
    ``row`` (stepping the link's Gilbert-Elliott chain)."""
    model = blk[L_LOSS]
    if model < 0.5:
        return False
    lo = row[N_KEYLO]
    hi = row[N_KEYHI]
    if model < 1.5:
        return uniform(lo, hi, 4 * sender, k) < blk[L_P]
    u = uniform(lo, hi, 4 * sender + 2, k)
    if k == 0:
        blk[L_GE] = 1.0 if u < blk[L_P] else 0.0  # the stationary distribution
    elif blk[L_GE] < 0.5:
        if u < blk[L_GB]:
            blk[L_GE] = 1.0
    elif u < blk[L_BG]:
        blk[L_GE] = 0.0
    p = blk[L_LB] if blk[L_GE] > 0.5 else blk[L_LG]
    return uniform(lo, hi, 4 * sender, k) < p


@kernel
def network_step(net, n, t, meas_all, t_of):
    """At the start of step n (time t), with every vessel's measurement ``meas_all``
    (n_v, 8) and its last fused reference (in its row): each vessel due to send does, each
    link draws the message's fate, and every message due by t is delivered; the vessels'
    cached reference terms (``t_of``) are invalidated."""
    n_v = meas_all.shape[0]
    ring = int(net[0, N_RING])
    off_ring = int(net[0, N_OFFRING])
    for j in range(n_v):
        row = net[j]
        if row[N_NOUT] < 0.5 or n % int(row[N_EVERY]) != 0 or not _should_send(row, meas_all[j]):
            continue
        k = int(row[N_K])
        slot = k % ring
        msg = row[off_ring + slot * NM : off_ring + (slot + 1) * NM]
        m = meas_all[j]
        msg[0] = t
        for q in range(6):
            row[N_LAST + q] = m[q]
        nref = row[N_NREF : N_NREF + 9]
        for q in range(9):  # the sender's reference and its derivatives ...
            msg[1 + q] = nref[q]
        if row[N_SHARE] < 0.5:  # ... with its measured position and velocity
            msg[1] = m[0]
            msg[2] = m[1]
            msg[4] = m[3]
            msg[5] = m[4]
        msg[10] = math.cos(nref[2])
        msg[11] = math.sin(nref[2])
        row[N_K] = k + 1
        row[N_SENT] += 1.0
        for i in range(n_v):
            ri = net[i]
            for li in range(int(ri[N_NIN])):
                blk = _link(ri, li)
                if int(blk[L_SEND]) != j:
                    continue
                if _is_lost(ri, blk, j, k):
                    blk[L_ARR + slot] = np.inf
                    ri[N_LOST] += 1.0
                else:
                    jit = blk[L_JITTER] * uniform(ri[N_KEYLO], ri[N_KEYHI], 4 * j + 1, k)
                    blk[L_ARR + slot] = t + blk[L_DELAY] + jit
    due = t + 1.0e-9 * (1.0 + abs(t))  # arrivals on the step grid, against rounding
    for i in range(n_v):
        ri = net[i]
        oldest = 0.0
        for li in range(int(ri[N_NIN])):
            blk = _link(ri, li)
            j = int(blk[L_SEND])
            rj = net[j]
            for s in range(ring):
                if blk[L_ARR + s] <= due:
                    blk[L_ARR + s] = np.inf
                    ri[N_RECV] += 1.0
                    msg = rj[off_ring + s * NM : off_ring + (s + 1) * NM]
                    if msg[0] > blk[L_HELD]:
                        for q in range(NM):
                            blk[L_HELD + q] = msg[q]
            if blk[L_HELD] >= 0.0:
                oldest = max(oldest, t - blk[L_HELD])
        ri[N_AGE] = oldest
        if oldest > ri[N_MAXAGE]:
            ri[N_MAXAGE] = oldest
    for v in range(t_of.shape[0]):
        t_of[v] = np.nan


# ---------------------------------------------------------------------------
# Compiled: the fused reference, the repulsion, the totals
# ---------------------------------------------------------------------------


@kernel(inline="always")
def _add(acc, src, w, base, first):
    """acc += w src, the heading unwrapped around ``base``."""
    for q in range(9):
        if q == 2 and not first:
            acc[q] += w * (base + wrap_angle(src[q] - base))
        else:
            acc[q] += w * src[q]


@kernel(inline="always")
def _predicted(msg, age, out):
    """A message (leader_state layout) moved on by ``age`` seconds at constant
    acceleration."""
    h = 0.5 * age * age
    for q in range(3):
        out[q] = msg[q] + age * msg[3 + q] + h * msg[6 + q]
        out[3 + q] = msg[3 + q] + age * msg[6 + q]
        out[6 + q] = msg[6 + q]
    out[9] = math.cos(out[2])
    out[10] = math.sin(out[2])


@kernel
def fused_reference(row, t, ideal, tmp, out):
    """The reference of vessel ``row`` at time t (9 values: eta_r and its two
    derivatives): the weighted mean of its ideal slot (pin weight b_i) and of the
    references implied by the messages it holds (:mod:`shoal.guidance.formation`), each
    extrapolated by its age if the network predicts; its home pose, at rest, if it has
    neither. ``tmp``: scratch of 20 values."""
    for q in range(9):
        out[q] = 0.0
    w_sum = 0.0
    base = 0.0
    b = row[N_PIN]
    if b > 0.0:
        base = ideal[2]
        _add(out, ideal, b, base, True)
        w_sum = b
    for li in range(int(row[N_NIN])):
        blk = _link(row, li)
        if blk[L_HELD] < 0.0:
            continue  # nothing heard from this sender yet
        msg = blk[L_HELD + 1 : L_HELD + NM]
        if row[N_PREDICT] > 0.5:
            _predicted(msg, t - blk[L_HELD], tmp[9:20])
            msg = tmp[9:20]
        desired_state(msg, blk[L_DELTA : L_DELTA + 3], tmp)
        a = blk[L_A]
        first = w_sum == 0.0
        if first:
            base = tmp[2]
        _add(out, tmp, a, base, first)
        w_sum += a
    if w_sum == 0.0:
        for q in range(3):
            out[q] = row[N_HOME + q]
        return
    for q in range(9):
        out[q] /= w_sum


@kernel(inline="always")
def avoidance_force(row, v, meas_all, meas, f_out):
    """The repulsion on vessel v (earth frame, N) from the other vessels and the obstacles
    (:mod:`shoal.guidance.avoidance`), into f_out[0:2]."""
    f_out[0] = 0.0
    f_out[1] = 0.0
    if row[N_AVOID] < 0.5:
        return
    r = row[N_SAFE]
    big = row[N_DET]
    k = row[N_GAIN]
    c = row[N_DAMP]
    x = meas[0]
    y = meas[1]
    if row[N_VES] > 0.5:
        for w in range(meas_all.shape[0]):
            if w == v:
                continue
            dx = x - meas_all[w, 0]
            dy = y - meas_all[w, 1]
            d = math.sqrt(dx * dx + dy * dy)
            if d < big and d > 0.0:
                g = k * repulsion(d, r, big) / d
                # closing speed along the line of centres (> 0: approaching)
                closing = -(dx * (meas[3] - meas_all[w, 3]) + dy * (meas[4] - meas_all[w, 4])) / d
                if closing > 0.0:
                    g += c * closing / d
                f_out[0] += g * dx
                f_out[1] += g * dy
    for m in range(int(row[N_NOBS])):
        ox = row[N_OBS + 3 * m]
        oy = row[N_OBS + 3 * m + 1]
        dx = x - ox
        dy = y - oy
        dc = math.sqrt(dx * dx + dy * dy)
        d = dc - row[N_OBS + 3 * m + 2]
        if d < big and dc > 0.0:
            g = k * repulsion(d, r, big) / dc
            closing = -(dx * meas[3] + dy * meas[4]) / dc
            if closing > 0.0:
                g += c * closing / dc
            f_out[0] += g * dx
            f_out[1] += g * dy


@kernel
def clearances(net, v, xp_all):
    """(distance to the nearest other vessel, to the nearest obstacle's edge) of vessel v
    (m; inf where there is none), from the true positions."""
    x = xp_all[v, 0]
    y = xp_all[v, 1]
    dv = np.inf
    for w in range(xp_all.shape[0]):
        if w != v:
            dx = x - xp_all[w, 0]
            dy = y - xp_all[w, 1]
            dv = min(dv, math.sqrt(dx * dx + dy * dy))
    row = net[v]
    do = np.inf
    for m in range(int(row[N_NOBS])):
        dx = x - row[N_OBS + 3 * m]
        dy = y - row[N_OBS + 3 * m + 1]
        do = min(do, math.sqrt(dx * dx + dy * dy) - row[N_OBS + 3 * m + 2])
    return dv, do


@kernel
def network_totals(net, v, dv, do, weight):
    """Fold one step of vessel v's clearances into its totals (time below the safety
    radius, collisions entered, least obstacle clearance)."""
    row = net[v]
    if do < row[N_MINOBS]:
        row[N_MINOBS] = do
    if row[N_AVOID] < 0.5:
        return
    d = min(dv, do)
    if d < row[N_SAFE]:
        row[N_BELOW] += weight
    if d < row[N_COLL]:
        if row[N_INCOLL] < 0.5:
            row[N_NCOLL] += 1.0
            row[N_INCOLL] = 1.0
    else:
        row[N_INCOLL] = 0.0


def network_totals_table(net: np.ndarray) -> np.ndarray:
    """The totals of NETWORK_METRIC_FIELDS from a group's network arrays, (R, V, 7)."""
    minobs = np.where(net[..., N_NOBS] > 0, net[..., N_MINOBS], np.nan)
    return np.stack(
        [net[..., N_SENT], net[..., N_RECV], net[..., N_LOST], minobs,
         net[..., N_BELOW], net[..., N_NCOLL], net[..., N_MAXAGE]], axis=-1,
    )  # fmt: skip


@kernel
def receiver_view(row, v, meas_all, fleet):
    """What vessel v's coupled controller sees of the fleet under a network: its own
    measurement, the last message held from each vessel it hears (pose, velocity, cos psi,
    sin psi: the rows of ``meas``), NaN for the vessels it does not hear (yet)."""
    for w in range(fleet.shape[0]):
        for q in range(8):
            fleet[w, q] = np.nan
    for q in range(8):
        fleet[v, q] = meas_all[v, q]
    for li in range(int(row[N_NIN])):
        blk = _link(row, li)
        if blk[L_HELD] < 0.0:
            continue
        j = int(blk[L_SEND])
        for q in range(6):
            fleet[j, q] = blk[L_HELD + 1 + q]
        fleet[j, 6] = blk[L_HELD + 10]
        fleet[j, 7] = blk[L_HELD + 11]


# ---------------------------------------------------------------------------
# Compiled: the network's parts of the kernel's loop (shoal.engine.kernel)
# ---------------------------------------------------------------------------


@kernel(inline="always")
def network_view(rd, scr, v):
    """Vessel v's data (vd) and scratch (sv) in a network kernel: the conditions' view
    (``shoal.engine.kernel._world_view``: vd[0..12], sv[0..8]) and vd[13] the vessel's
    network row; sv[9] its fused reference (kept in that row, so that it survives between
    kernel calls), sv[10] scratch, sv[11] every vessel's measurement, sv[12] its avoidance
    force."""
    vd = (rd[0][v], rd[1][v], rd[2][v], rd[3][v], rd[4][v], rd[5], rd[6], rd[7], rd[8], rd[9],
          rd[10][v], rd[11], rd[12][v], rd[13][v])  # fmt: skip
    sv = (scr[0], scr[1][v], scr[2], scr[3], scr[4], scr[5][v], scr[6][v : v + 1], scr[7][v],
          scr[8], rd[13][v][N_NREF : N_NREF + 9], scr[10], scr[11], scr[12][v])  # fmt: skip
    return vd, sv


@kernel(inline="always")
def fuse_reference(vd, sv, t):
    """The reference vessel vd tracks at t, fused from its slot (sv[1]) and the messages
    it holds (:func:`fused_reference`), into sv[9]."""
    fused_reference(vd[13], t, sv[1], sv[10], sv[9])


@kernel(inline="always")
def add_avoidance(vd, sv, v, meas, cout):
    """Add the repulsion (earth frame, :mod:`shoal.guidance.avoidance`) to the command
    ``cout`` in the body frame; sv[12] keeps it (body frame) for the records."""
    f = sv[12]
    avoidance_force(vd[13], v, sv[11], meas, f)
    c = meas[6]
    s = meas[7]
    f0 = c * f[0] + s * f[1]
    f1 = -s * f[0] + c * f[1]
    f[0] = f0
    f[1] = f1
    f[2] = 0.0
    cout[0] += f0
    cout[1] += f1


@kernel(inline="always")
def received_fleet(vd, sv, v, fleet):
    """Under a network a coupled controller sees what its vessel received
    (:func:`receiver_view`)."""
    receiver_view(vd[13], v, sv[11], fleet)


@kernel(inline="always")
def record_network(net, sv, v, xp, out, base):
    """The network's channels of vessel v from offset ``base`` of its record
    (shoal.engine.options.NETWORK_CHANNELS: eta_r, tau_avoid, messages, clearance)."""
    row = net[v]
    nref = sv[9]
    f = sv[12]
    dv, do = clearances(net, v, xp)
    for q in range(3):
        out[base + q] = nref[q]
        out[base + 3 + q] = f[q]
    out[base + 6] = row[N_SENT]
    out[base + 7] = row[N_RECV]
    out[base + 8] = row[N_LOST]
    out[base + 9] = dv if dv < np.inf else np.nan
    out[base + 10] = do if do < np.inf else np.nan
    out[base + 11] = row[N_AGE]
