"""Virtual-leader formation: desired pose of each follower (Fu et al. 2021, Eq. 4, 13-14).

Each follower i keeps an offset eps_i = [x_eps, y_eps, psi_eps] (m, m, rad) in
the leader's frame::

    eta_d      = eta_t + R(psi_t) eps
    eta_d_dot  = eta_t_dot + R(psi_t) S(r_t) eps
    eta_d_ddot = eta_t_ddot + R(psi_t) (S(r_t)^2 + S(r_t_dot)) eps

with S(r) = [[0, -r, 0], [r, 0, 0], [0, 0, 0]] (S(r)^2 = -r^2 diag(1, 1, 0)).
"""

from __future__ import annotations

import numpy as np

from shoal.engine.jit import kernel

__all__ = ["desired_state", "desired_trajectory"]


@kernel
def desired_state(leader, eps, out):
    """Write [eta_d, eta_d_dot, eta_d_ddot] (9 values) from the leader state and eps.

    ``leader`` is :func:`shoal.guidance.path.leader_state`'s output (its cos and sin of
    psi_t included).
    """
    psi = leader[2]
    r = leader[5]
    r_dot = leader[8]
    c = leader[9]
    s = leader[10]
    ex = eps[0]
    ey = eps[1]
    # R eps
    out[0] = leader[0] + c * ex - s * ey
    out[1] = leader[1] + s * ex + c * ey
    out[2] = psi + eps[2]
    # R S(r) eps, S(r) eps = [-r ey, r ex, 0]
    a0 = -r * ey
    a1 = r * ex
    out[3] = leader[3] + c * a0 - s * a1
    out[4] = leader[4] + s * a0 + c * a1
    out[5] = r
    # R (S(r)^2 + S(r_dot)) eps = R [-r^2 ex - r_dot ey, -r^2 ey + r_dot ex, 0]
    b0 = -r * r * ex - r_dot * ey
    b1 = -r * r * ey + r_dot * ex
    out[6] = leader[6] + c * b0 - s * b1
    out[7] = leader[7] + s * b0 + c * b1
    out[8] = r_dot


def desired_trajectory(path, eps, t):
    """eta_d, eta_d_dot, eta_d_ddot (each (len(t), 3)) of a follower with offset ``eps``."""
    from shoal.guidance.path import LEADER_SIZE, leader_state

    table = path.table()
    eps = np.asarray(eps, dtype=float)
    t = np.atleast_1d(np.asarray(t, dtype=float))
    out = np.empty((t.size, 9))
    lead = np.empty(LEADER_SIZE)
    for k, tk in enumerate(t):
        leader_state(table, table.shape[0], path.speed, tk, lead)
        desired_state(lead, eps, out[k])
    return out[:, 0:3], out[:, 3:6], out[:, 6:9]
