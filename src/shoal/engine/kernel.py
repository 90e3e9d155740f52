"""The compiled closed loop, as a template: one fleet-level RK4 step over plant, observer and
controller, the actuator clip, recording at an interval, the online metric accumulators
(trapezoidal rule at every step) and the divergence check; runs in parallel over the batch
(prange), advanced a chunk of steps per call.

This file is the *source* of every scheme's kernel. :mod:`shoal.engine.codegen` copies it
into one module per combination of observer and controller, with the block between the
``BINDINGS`` markers replaced by that scheme's functions, so that the hot loop calls them
directly (no first-class function values) and LLVM can inline across them. Imported as it
is, this module is the kernel of the paper's SC-ESO scheme.

Three rates
-----------
The plant is integrated with classical RK4 at ``dt``. Measurement, observer and controller
run either

- continuously (``control_every = 0``, the default): the whole loop is evaluated in every
  RK4 stage, so plant, observer and controller are integrated together; or
- sampled (``control_every = k``, the control period T_c = k dt): at t_j = j T_c the
  measurement is taken (:func:`_sense`), the neighbours' messages arrive
  (:func:`_communicate`), the observer's estimate and the controller's command are
  computed and the command goes through the actuator (:func:`_actuate`); the command is
  then held (zero-order hold) until the next sample. A continuous-time observer's state
  keeps integrating its ODE with the held measurement and force; a discrete-time one
  steps once per sample (its ``update`` kernel).

Records are taken every ``record_every`` steps of the plant.

Coupled fleets
--------------
One step advances the whole fleet: every stage first measures every vessel, hands the
fleet's measurements (as communicated) to each vessel's controller (``fleet``, shape
(n_vessels, 8), and the vessel's index), then evaluates each vessel's derivative. The
leader's state is shared by all vessels at a stage time.

Fleets that communicate
-----------------------
A cooperative run (``NETWORK``: a formation law other than the virtual leader, a network or
collision avoidance; :mod:`shoal.engine.network`) takes the fleet path. At the start of
each step every vessel is measured, those due send a message, each link draws its fate and
every message due is delivered (:func:`shoal.engine.network.network_step`); within the step
the messages held do not change. Each vessel's controller tracks the reference fused from
its leader slot and the messages it holds (``eta_r``), and the repulsion of the other
vessels and the obstacles is added to its command; ``eta_d`` and ``eta_e`` (and so the
metrics) stay the ideal slots. A coupled controller sees in ``fleet`` what its vessel
received.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange, types

from shoal.control.controllers import wrap_angle
from shoal.engine.jit import kernel
from shoal.engine.network import (
    add_avoidance,
    fuse_reference,
    network_step,
    network_totals,
    network_view,
    received_fleet,
    record_network,
)
from shoal.engine.options import (
    _S_CTRL,
    _S_DT,
    _S_EST,
    _S_FORM,
    _S_LOST,
    _S_MAXOBS,
    _S_MAXPOS,
    _S_MAXSPEED,
    _S_MAXYAW,
    _S_NSTEPS,
    _S_REC,
    _S_TRANS,
    HELD_SIZE,  # noqa: F401 (the layout of held below)
    N_CHANNELS,
    N_CHANNELS_NETWORK,
    N_CHANNELS_WORLD,
    STATUS_NONFINITE,
    STATUS_OK,
    STATUS_RUNAWAY,
)
from shoal.engine.world import (
    H_SMEAS,
    W_ACT,
    W_SENSORS,
    W_TC,
    actuator_command,
    actuator_rate,
    environment_loads,
    sensors_start,
    sensors_step,
)
from shoal.guidance.formation import desired_state
from shoal.guidance.path import LEADER_SIZE, leader_state
from shoal.model.disturbances import (
    time_disturbance,
    velocity_disturbance,
)
from shoal.model.vessel import (
    M11,
    M22,
    M32,
    cbar_mul,
    m_inv_mul,
    mbar_mul,
    rigid_body_forces,
)

# BINDINGS: the scheme's functions (codegen replaces this block in each generated kernel)
# isort: off
from shoal.control.controllers import _backstepping as _user_control
from shoal.control.observers import _eso_derivative as obs_derivative
from shoal.control.observers import _eso_estimate as obs_estimate
from shoal.control.observers import _eso_init as obs_init


@kernel(inline="always")
def obs_update(p, m, t, period, z, meas, tau):
    """A continuous-time observer has no discrete update."""


@kernel(inline="always")
def control(p, m, t, meas, ref, theta_hat, fleet, i, out):
    """An uncoupled controller: it does not read the fleet."""
    _user_control(p, m, t, meas, ref, theta_hat, out)


COUPLED = False  # vessels advance one by one (faster); True: the whole fleet per step
SAMPLED = False  # continuous control; True: sampled-data control (a control period)
WORLD = False  # the paper's world; True: conditions (sea, sensors, actuators)
NETWORK = False  # the virtual leader; True: formation laws over a network, avoidance
# isort: on
# END BINDINGS

NX = 9 if WORLD else 6  # plant state per vessel: eta, nu (and the applied force)
NCB = N_CHANNELS_WORLD if WORLD else N_CHANNELS  # channels before the network's
NCH = NCB + N_CHANNELS_NETWORK if NETWORK else NCB  # recorded channels per vessel

_ARR1 = types.float64[::1]
_ARR2 = types.float64[:, ::1]
_ARR3 = types.float64[:, :, ::1]
_ARR4 = types.float64[:, :, :, ::1]
_START_SIGNATURE = types.void(
    _ARR3,  # model_nom (R, V, MODEL_SIZE)
    _ARR3,  # x0 (R, V, 6)
    _ARR2,  # obs_p (R, Po)
    _ARR3,  # xp (R, V, NX): plant state
    _ARR3,  # xo (R, V, n_obs): observer state
    _ARR3,  # acc (R, V, N_METRICS)
    _ARR3,  # world (R, V, WORLD_SIZE): conditions (shoal.engine.world)
    _ARR3,  # held (R, V, held size)
    _ARR4,  # hist (R, V, L, NX): the last true states (sensor latency)
)
_ADVANCE_SIGNATURE = types.void(
    types.int64,  # n0: first step of this call
    types.int64,  # n1: one past the last
    _ARR3,  # model_nom (R, V, MODEL_SIZE)
    _ARR3,  # model_plant
    _ARR3,  # dist (R, V, DIST_SIZE)
    _ARR3,  # eps (R, V, 3)
    _ARR3,  # limits (R, V, 6): tau_min, tau_max
    _ARR3,  # paths (R, S, SEG_SIZE)
    types.int64[::1],  # n_seg (R,)
    _ARR1,  # speed (R,)
    _ARR2,  # obs_p (R, Po)
    _ARR2,  # ctrl_p (R, Pc)
    _ARR1,  # settings
    _ARR3,  # xp (R, V, NX)
    _ARR3,  # xo (R, V, n_obs)
    _ARR3,  # held (R, V, held size): sampled-data (and sensor) values held between samples
    _ARR4,  # records (R, n_rec, V, NCH)
    _ARR3,  # acc (R, V, N_METRICS)
    types.int64[::1],  # status (R,)
    _ARR2,  # fail (R, 9): t, vessel, eta, nu, status
    _ARR3,  # world (R, V, WORLD_SIZE)
    _ARR3,  # series (R, G, 4): current and wind on a grid
    _ARR4,  # comps (R, V, C, VESSEL_COMPONENT_SIZE): wave components, per vessel
    _ARR4,  # hist (R, V, L, NX)
    _ARR3,  # net (R, V, NET_SIZE): formation links, messages, avoidance (engine.network)
)

_H_MEAS, _H_TH, _H_COUT, _H_TAU = 0, 8, 11, 17  # offsets in held (HELD_SIZE per vessel)


# ---------------------------------------------------------------------------
# The loop's parts (the hooks later capabilities extend)
# ---------------------------------------------------------------------------


@kernel(inline="always")
def _sense(xp, t, meas):
    """The measurement of one vessel: [eta, eta_dot, cos psi, sin psi] (m, rad, m/s, rad/s).

    Exact: eta_dot = R(psi) nu.
    """
    psi = xp[2]
    u = xp[3]
    vv = xp[4]
    c = math.cos(psi)
    s = math.sin(psi)
    meas[0] = xp[0]
    meas[1] = xp[1]
    meas[2] = psi
    meas[3] = c * u - s * vv
    meas[4] = s * u + c * vv
    meas[5] = xp[5]
    meas[6] = c
    meas[7] = s


@kernel
def _communicate(meas_all, fleet):
    """What each vessel receives of the others: here every measurement, at once, intact."""
    for v in range(meas_all.shape[0]):
        for k in range(8):
            fleet[v, k] = meas_all[v, k]


@kernel(inline="always")
def _actuate(cout, lim, tau):
    """The applied force: the commanded one clipped to [tau_min, tau_max] (Eq. 38)."""
    for j in range(3):
        tau[j] = min(max(cout[j], lim[j]), lim[3 + j])


@kernel(inline="always")
def _time_terms(vd, sv, t):
    """Leader state (shared), desired state and time-only disturbance of a vessel at t, each
    cached with the time it was computed for: consecutive RK4 stages share a time."""
    lead, ref, tdist, t_of = sv[0], sv[1], sv[5], sv[6]
    if lead[LEADER_SIZE] != t:
        leader_state(vd[5], vd[6], vd[7], t, lead)
        lead[LEADER_SIZE] = t
    if t_of[0] != t:
        desired_state(lead, vd[3], ref)
        _fuse(vd, sv, t)
        time_disturbance(vd[2], t, tdist)
        t_of[0] = t


@kernel(inline="always")
def _no_fuse(vd, sv, t):
    """The virtual leader: the reference is the ideal slot itself."""


@kernel(inline="always")
def _ideal_tracked(sv):
    return sv[1]


@kernel(inline="always")
def _net_tracked(sv):
    """The fused reference (sv[9], see shoal.engine.network.network_view)."""
    return sv[9]


@kernel(inline="always")
def _no_avoid(vd, sv, v, meas, cout):
    """No collision avoidance."""


@kernel(inline="always")
def _fleet_as_sensed(vd, sv, v, fleet):
    """``fleet`` as :func:`_communicate` filled it."""


# the network's parts (shoal.engine.network) where the scheme communicates
if NETWORK:
    _fuse, _tracked, _avoid = fuse_reference, _net_tracked, add_avoidance
else:
    _fuse, _tracked, _avoid = _no_fuse, _ideal_tracked, _no_avoid
_view_fleet = received_fleet if (NETWORK and COUPLED) else _fleet_as_sensed


@kernel(inline="always")
def _paper_view(rd, scr, v):
    """Vessel v's data (vd) and scratch (sv) from its run's (rd) and the run's scratch."""
    vd = (rd[0][v], rd[1][v], rd[2][v], rd[3][v], rd[4][v], rd[5], rd[6], rd[7], rd[8], rd[9])
    sv = (scr[0], scr[1][v], scr[2], scr[3], scr[4], scr[5][v], scr[6][v : v + 1])
    return vd, sv


@kernel(inline="always")
def _world_view(rd, scr, v):
    """:func:`_paper_view` and the conditions: vd[10] the vessel's world vector, vd[11] the
    run's series, vd[12] its wave components; sv[7] its loads, sv[8] the true measurement."""
    vd = (rd[0][v], rd[1][v], rd[2][v], rd[3][v], rd[4][v], rd[5], rd[6], rd[7], rd[8], rd[9],
          rd[10][v], rd[11], rd[12][v])  # fmt: skip
    sv = (scr[0], scr[1][v], scr[2], scr[3], scr[4], scr[5][v], scr[6][v : v + 1], scr[7][v],
          scr[8])  # fmt: skip
    return vd, sv


@kernel(inline="always")
def _exact_measure(vd, held, x, t, meas):
    """What vessel v's observer and controller see at a stage: the exact measurement."""
    _sense(x, t, meas)


@kernel(inline="always")
def _world_measure(vd, held, x, t, meas):
    """With conditions: the sensors' held measurement (with sensors), else the exact one."""
    if vd[10][W_SENSORS] > 0.5:
        for k in range(8):
            meas[k] = held[H_SMEAS + k]
    else:
        _sense(x, t, meas)


@kernel(inline="always")
def _no_step_begin(vd, held, hist, n, xp):
    """Nothing happens at the start of a step in the paper's world."""


@kernel(inline="always")
def _world_step_begin(vd, held, hist, n, xp):
    """At the start of step n: the sensors store the true state and deliver what is due."""
    if vd[10][W_SENSORS] > 0.5:
        sensors_step(vd[10], held, hist, n, xp)


@kernel(inline="always")
def _clip_command(vd, cout, tau):
    """The controller's command through the actuator: the clip (Eq. 38)."""
    _actuate(cout, vd[4], tau)


@kernel(inline="always")
def _world_command(vd, cout, tau):
    """With conditions: the dead band, then the clip."""
    actuator_command(vd[10], cout, vd[4], tau)


# the paper's kernels see none of the conditions' arrays (smaller argument tuples per call)
if WORLD:
    _vessel_view, _measure, _step_begin, _command = (
        _world_view, _world_measure, _world_step_begin, _world_command
    )  # fmt: skip
else:
    _vessel_view, _measure, _step_begin, _command = (
        _paper_view, _exact_measure, _no_step_begin, _clip_command
    )  # fmt: skip
if NETWORK:
    _vessel_view = network_view


@kernel(inline="always")
def _plant(mp, dist, xp, tau, tdist, c, s, dxp):
    """Plant derivative (Eq. 1-2): M_p nu_dot = tau + tau_d - C(nu) nu - D nu, eta_dot =
    R(psi) nu with c, s = cos psi, sin psi; returns nu_dot."""
    u = xp[3]
    vv = xp[4]
    r = xp[5]
    dd0, dd1, dd2 = velocity_disturbance(dist, u, vv, r)
    cd0, cd1, cd2 = rigid_body_forces(mp, u, vv, r)
    a0, a1, a2 = m_inv_mul(
        mp,
        tau[0] + dd0 + tdist[0] - cd0,
        tau[1] + dd1 + tdist[1] - cd1,
        tau[2] + dd2 + tdist[2] - cd2,
    )
    dxp[0] = c * u - s * vv
    dxp[1] = s * u + c * vv
    dxp[2] = r
    dxp[3] = a0
    dxp[4] = a1
    dxp[5] = a2
    return a0, a1, a2


@kernel(inline="always")
def _outputs(m, xp, meas, ref, cout, tau, th, a0, a1, a2, out):
    """The recorded channels of one vessel (see shoal.engine.options.CHANNELS)."""
    u = xp[3]
    vv = xp[4]
    r = xp[5]
    c = meas[6]
    s = meas[7]
    for j in range(3):
        out[0 + j] = xp[j]
        out[3 + j] = xp[3 + j]
        out[6 + j] = ref[j]
        out[12 + j] = cout[3 + j]
        out[15 + j] = cout[j]
        out[18 + j] = tau[j]
        out[24 + j] = th[j]
    out[9] = xp[0] - ref[0]
    out[10] = xp[1] - ref[1]
    out[11] = wrap_angle(xp[2] - ref[2])
    # theta = R tau - Mbar eta_ddot - Cbar(eta_dot) eta_dot, eta_ddot = R (S(r) nu + nu_dot)
    b0 = -r * vv + a0
    b1 = r * u + a1
    e0 = c * b0 - s * b1
    e1 = s * b0 + c * b1
    mb0, mb1, mb2 = mbar_mul(m, c, s, e0, e1, a2)
    cb0, cb1, cb2 = cbar_mul(m, c, s, meas[3], meas[4], r, meas[3], meas[4], r)
    out[21] = c * tau[0] - s * tau[1] - mb0 - cb0
    out[22] = s * tau[0] + c * tau[1] - mb1 - cb1
    out[23] = tau[2] - mb2 - cb2


# ---------------------------------------------------------------------------
# With conditions: the plant at sea, the sensors' measurement, the actuators' lag
# ---------------------------------------------------------------------------


@kernel(inline="always")
def _plant_world(vd, sv, t, xp, tau_s, dxp):
    """Plant derivative at sea (shoal.environment.current): with nu_r = nu - nu_c,

        M nu_r_dot = tau + tau_wind + tau_wave1 + tau_drift + tau_d(nu_r, t) - tau_g(nu_r)
                     - C(nu_r) nu_r - D nu_r,        nu_dot = nu_r_dot + nu_c_dot,

    eta_dot = R(psi) nu; tau is the actuators' applied force: their state (a channel with a
    lag, dtau/dt = :func:`actuator_rate`) or the command tau_s itself. Writes the loads and
    the applied force into the vessel's scratch (sv[7]); returns nu_dot."""
    w = vd[10]
    mp = vd[1]
    loads = sv[7]
    psi = xp[2]
    u = xp[3]
    vv = xp[4]
    r = xp[5]
    c = math.cos(psi)
    s = math.sin(psi)
    environment_loads(w, vd[11], vd[12], t, xp[0], xp[1], psi, c, s, u, vv, r, loads)
    dynamic = w[W_ACT] > 0.5
    for j in range(3):
        if dynamic and w[W_TC + j] > 0.0:
            loads[13 + j] = xp[6 + j]
            dxp[6 + j] = actuator_rate(w, tau_s, xp[6:9], j)
        else:
            loads[13 + j] = tau_s[j]
            dxp[6 + j] = 0.0
    ur = u - loads[0]
    vr = vv - loads[1]
    dd0, dd1, dd2 = velocity_disturbance(vd[2], ur, vr, r)
    cd0, cd1, cd2 = rigid_body_forces(mp, ur, vr, r)
    tdist = sv[5]
    a0, a1, a2 = m_inv_mul(
        mp,
        loads[13] + loads[4] + loads[7] + loads[10] + dd0 + tdist[0] - cd0,
        loads[14] + loads[5] + loads[8] + loads[11] + dd1 + tdist[1] - cd1,
        loads[15] + loads[6] + loads[9] + loads[12] + dd2 + tdist[2] - cd2,
    )
    a0 += loads[2]
    a1 += loads[3]
    dxp[0] = c * u - s * vv
    dxp[1] = s * u + c * vv
    dxp[2] = r
    dxp[3] = a0
    dxp[4] = a1
    dxp[5] = a2
    return a0, a1, a2


@kernel
def _world_rhs(vd, sv, held, v, t, xp, xo, meas, fleet, dxp, dxo):
    """Continuous control at sea: :func:`_vessel_rhs` with the measurement ``meas`` from the
    sensors, the dead band, the actuators' lag and the loads; the observer is told the
    command it asked for (after the clip), not the force the actuators deliver."""
    m = vd[0]
    obs_p = vd[8]
    th, cout, tau_s = sv[2], sv[3], sv[4]
    _time_terms(vd, sv, t)
    obs_estimate(obs_p, m, xo, meas, th)
    _view_fleet(vd, sv, v, fleet)
    control(vd[9], m, t, meas, _tracked(sv), th, fleet, v, cout)
    _avoid(vd, sv, v, meas, cout)
    actuator_command(vd[10], cout, vd[4], tau_s)
    _plant_world(vd, sv, t, xp, tau_s, dxp)
    obs_derivative(obs_p, m, t, xo, meas, tau_s, dxo)


@kernel
def _world_rhs_held(vd, sv, held, v, t, xp, xo, meas, fleet, dxp, dxo):
    """Sampled control at sea: the plant under the held command (through the actuators), a
    continuous-time observer under the held measurement and command."""
    _time_terms(vd, sv, t)
    h_meas = held[_H_MEAS : _H_MEAS + 8]
    h_tau = held[_H_TAU : _H_TAU + 3]
    _plant_world(vd, sv, t, xp, h_tau, dxp)
    obs_derivative(vd[8], vd[0], t, xo, h_meas, h_tau, dxo)


@kernel(inline="always")
def _world_outputs(vd, sv, xp, meas, cout, th, dxp, out):
    """The recorded channels at sea: the paper's 27 of the true state and the applied force,
    then the current's equivalent load, the wind, first-order wave and drift loads and the
    measurement (see shoal.engine.options.WORLD_CHANNELS)."""
    truth = sv[8]
    _sense(xp, 0.0, truth)
    loads = sv[7]
    _outputs(vd[0], xp, truth, sv[1], cout, loads[13:16], th, dxp[3], dxp[4], dxp[5], out)
    # the current as a load in the paper's form M nu_dot = tau + tau_current + ... - C(nu) nu
    # - D nu: M nu_c_dot + [C(nu) nu + D nu - tau_v(nu)] - [C(nu_r) nu_r + D nu_r - tau_v(nu_r)]
    mp = vd[1]
    u = xp[3]
    vv = xp[4]
    r = xp[5]
    ur = u - loads[0]
    vr = vv - loads[1]
    c0, c1, c2 = rigid_body_forces(mp, u, vv, r)
    q0, q1, q2 = velocity_disturbance(vd[2], u, vv, r)
    e0, e1, e2 = rigid_body_forces(mp, ur, vr, r)
    p0, p1, p2 = velocity_disturbance(vd[2], ur, vr, r)
    out[27] = mp[M11] * loads[2] + (c0 - q0) - (e0 - p0)
    out[28] = mp[M22] * loads[3] + (c1 - q1) - (e1 - p1)
    out[29] = mp[M32] * loads[3] + (c2 - q2) - (e2 - p2)
    for j in range(9):
        out[30 + j] = loads[4 + j]
    for j in range(6):
        out[39 + j] = meas[j]


@kernel
def _world_outputs_continuous(vd, sv, held, xp, meas, dxp, out):
    _world_outputs(vd, sv, xp, meas, sv[3], sv[2], dxp, out)


@kernel
def _world_outputs_held(vd, sv, held, xp, meas, dxp, out):
    _world_outputs(vd, sv, xp, meas, held[_H_COUT : _H_COUT + 6], held[_H_TH : _H_TH + 3], dxp,
                   out)  # fmt: skip


# ---------------------------------------------------------------------------
# One vessel's derivative, and its evaluation at the first stage of a step
# ---------------------------------------------------------------------------


@kernel
def _vessel_rhs(vd, sv, held, v, t, xp, xo, meas, fleet, dxp, dxo):
    """Continuous control: derivative of vessel v at time t, the whole loop evaluated at the
    stage's state; ``meas`` is its measurement there (``held`` is not used)."""
    m = vd[0]
    obs_p = vd[8]
    th, cout, tau = sv[2], sv[3], sv[4]
    _time_terms(vd, sv, t)
    obs_estimate(obs_p, m, xo, meas, th)
    _view_fleet(vd, sv, v, fleet)
    control(vd[9], m, t, meas, _tracked(sv), th, fleet, v, cout)
    _avoid(vd, sv, v, meas, cout)
    _actuate(cout, vd[4], tau)
    _plant(vd[1], vd[2], xp, tau, sv[5], meas[6], meas[7], dxp)
    obs_derivative(obs_p, m, t, xo, meas, tau, dxo)


@kernel
def _vessel_rhs_held(vd, sv, held, v, t, xp, xo, meas, fleet, dxp, dxo):
    """Sampled control: derivative of vessel v's plant under the held force, and of a
    continuous-time observer under the held measurement and force; ``meas`` is the
    vessel's measurement at this stage."""
    _time_terms(vd, sv, t)
    h_meas = held[_H_MEAS : _H_MEAS + 8]
    h_tau = held[_H_TAU : _H_TAU + 3]
    _plant(vd[1], vd[2], xp, h_tau, sv[5], meas[6], meas[7], dxp)
    obs_derivative(vd[8], vd[0], t, xo, h_meas, h_tau, dxo)


@kernel
def _sample(vd, sv, held, v, t, period, xo, meas, fleet):
    """Sampled control of vessel v at a sample time: estimate, command, actuate, hold; a
    discrete-time observer steps once (with the measurement and the force just applied)."""
    m = vd[0]
    obs_p = vd[8]
    th, cout, tau = sv[2], sv[3], sv[4]
    _time_terms(vd, sv, t)
    obs_estimate(obs_p, m, xo, meas, th)
    _view_fleet(vd, sv, v, fleet)
    control(vd[9], m, t, meas, _tracked(sv), th, fleet, v, cout)
    _avoid(vd, sv, v, meas, cout)
    _command(vd, cout, tau)
    for k in range(8):
        held[_H_MEAS + k] = meas[k]
    for k in range(3):
        held[_H_TH + k] = th[k]
        held[_H_TAU + k] = tau[k]
    for k in range(6):
        held[_H_COUT + k] = cout[k]
    obs_update(obs_p, m, t, period, xo, meas, tau)


@kernel
def _outputs_continuous(vd, sv, held, xp, meas, dxp, out):
    """The recorded channels after :func:`_vessel_rhs` (its values are in the scratch)."""
    _outputs(vd[0], xp, meas, sv[1], sv[3], sv[4], sv[2], dxp[3], dxp[4], dxp[5], out)


@kernel
def _outputs_held(vd, sv, held, xp, meas, dxp, out):
    """The recorded channels after :func:`_vessel_rhs_held`: the held command and estimate."""
    _outputs(
        vd[0], xp, meas, sv[1], held[_H_COUT : _H_COUT + 6], held[_H_TAU : _H_TAU + 3],
        held[_H_TH : _H_TH + 3], dxp[3], dxp[4], dxp[5], out,
    )  # fmt: skip


# the rate the scheme runs at, in its world: only its path is compiled
if WORLD:
    _rhs = _world_rhs_held if SAMPLED else _world_rhs
    _record = _world_outputs_held if SAMPLED else _world_outputs_continuous
else:
    _rhs = _vessel_rhs_held if SAMPLED else _vessel_rhs
    _record = _outputs_held if SAMPLED else _outputs_continuous


# ---------------------------------------------------------------------------
# Metrics and checks
# ---------------------------------------------------------------------------


@kernel(inline="always")
def _accumulate(o, a, lim, t, weight, settings):
    """Add one sample (time t, quadrature weight) of a vessel's outputs to its accumulators."""
    ex = o[9]
    ey = o[10]
    ep = o[11]
    ve = math.sqrt(o[12] * o[12] + o[13] * o[13] + o[14] * o[14])
    a[0] += weight * abs(ex)
    a[1] += weight * abs(ey)
    a[2] += weight * abs(ep)
    a[3] += weight * ve
    a[4] += weight * ex * ex
    a[5] += weight * ey * ey
    a[6] += weight * ep * ep
    a[7] += weight * ve * ve
    pos = math.sqrt(ex * ex + ey * ey)
    a[26] += weight * pos
    if pos > settings[_S_FORM]:
        a[17] = t
    # time_formed: first time within the formation threshold; time_left: first time
    # after that beyond the lost threshold (-1 until it happens; see metrics.metrics_table)
    if a[29] < 0.0:
        if pos <= settings[_S_FORM]:
            a[29] = t
    elif a[30] < 0.0 and pos > settings[_S_LOST]:
        a[30] = t
    for j in range(3):
        tj = o[18 + j]
        a[8 + j] = max(a[8 + j], abs(tj))
        a[11 + j] += weight * abs(tj)
        tc = o[15 + j]
        if tc <= lim[j] or tc >= lim[3 + j]:
            a[14 + j] += weight
        a[22 + j] = max(a[22 + j], abs(tc))
    d0 = o[24] - o[21]
    d1 = o[25] - o[22]
    d2 = o[26] - o[23]
    est = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    a[18] += weight * est
    a[19] += weight * est * est
    trans = settings[_S_TRANS]
    if t >= trans:
        # trapezoid over [transient, T]: the first sample in it has half weight
        wa = 0.5 * settings[_S_DT] if t - settings[_S_DT] < trans else weight
        a[20] = max(a[20], est)
        a[21] += wa * est
        a[28] += wa
        if est < settings[_S_EST]:
            a[27] += wa


@kernel(inline="always")
def _check(xp, xo, out, settings):
    """Status of a vessel's state after a step: 0 healthy, else non-finite or runaway."""
    for j in range(6):
        if not math.isfinite(xp[j]):
            return STATUS_NONFINITE
    for j in range(xo.shape[0]):
        if not math.isfinite(xo[j]):
            return STATUS_NONFINITE
    if abs(xp[3]) > settings[_S_MAXSPEED] or abs(xp[4]) > settings[_S_MAXSPEED]:
        return STATUS_RUNAWAY
    if abs(xp[5]) > settings[_S_MAXYAW]:
        return STATUS_RUNAWAY
    if abs(out[9]) > settings[_S_MAXPOS] or abs(out[10]) > settings[_S_MAXPOS]:
        return STATUS_RUNAWAY
    for j in range(xo.shape[0]):
        if abs(xo[j]) > settings[_S_MAXOBS]:
            return STATUS_RUNAWAY
    return STATUS_OK


@kernel
def _min_distance(xp, acc):
    """Fold the fleet's pairwise distances at this step into each vessel's least distance."""
    n_v = xp.shape[0]
    for v in range(n_v):
        for w in range(v + 1, n_v):
            dx = xp[w, 0] - xp[v, 0]
            dy = xp[w, 1] - xp[v, 1]
            d = math.sqrt(dx * dx + dy * dy)
            if d < acc[v, 25]:
                acc[v, 25] = d
            if d < acc[w, 25]:
                acc[w, 25] = d


# ---------------------------------------------------------------------------
# One run, a chunk of steps
# ---------------------------------------------------------------------------


@kernel
def _samples_due(n, settings):
    """Whether step n is a control sample (sampled control only)."""
    every = int(settings[_S_CTRL])
    return SAMPLED and n % every == 0


@kernel
def _stage(rd, scr, held, t, xs, xos, meas, fleet, dxs, dxos):
    """The fleet's derivative at (t, xs, xos): every vessel is measured and the
    measurements communicated before any vessel's controller runs."""
    n_v = xs.shape[0]
    for v in range(n_v):
        vd, sv = _vessel_view(rd, scr, v)
        _measure(vd, held[v], xs[v], t, meas[v])
    _communicate(meas, fleet)
    for v in range(n_v):
        vd, sv = _vessel_view(rd, scr, v)
        _rhs(vd, sv, held[v], v, t, xs[v], xos[v], meas[v], fleet, dxs[v], dxos[v])


@kernel(_nrt=True)
def _scratch(n_v, meas_all):
    """Scratch of the loop's shared and per-vessel values (see :func:`_vessel_view`)."""
    lead = np.full(LEADER_SIZE + 1, np.nan)  # last slot: time of the cached values
    # lead, ref (per vessel), theta_hat, controller output, tau, tau_d(t) (per vessel), the
    # time each vessel's cached terms are for, loads (per vessel) and the true measurement;
    # the network's: fused reference (per vessel), scratch, every vessel's measurement (the
    # loop's own array) and the avoidance force (per vessel)
    return (lead, np.empty((n_v, 9)), np.empty(3), np.empty(6), np.empty(3), np.empty((n_v, 3)),
            np.full(n_v, np.nan), np.zeros((n_v, 16)), np.empty(8), np.zeros((n_v, 9)),
            np.empty(20), meas_all, np.zeros((n_v, 3)))  # fmt: skip


@kernel(_nrt=True)
def _fleet_work(n_v, n_obs):
    """Scratch space of a fleet's loop."""
    meas = np.empty((n_v, 8))
    return (_scratch(n_v, meas), meas, np.empty((n_v, 8)), np.empty((n_v, NX)),
            np.empty((n_v, NX)), np.empty((n_v, NX)), np.empty((n_v, NX)), np.empty((n_v, n_obs)),
            np.empty((n_v, n_obs)), np.empty((n_v, n_obs)), np.empty((n_v, n_obs)),
            np.empty((n_v, NX)), np.empty((n_v, n_obs)), np.empty((n_v, NCH)))  # fmt: skip


@kernel
def _advance_run(n0, n1, rd, settings, xp, xo, held, hist, rec, acc, fail_row, work):
    """Advance one run's whole fleet from step n0 to n1 (exclusive); returns its status.

    Step n evaluates the loop at t_n = n dt (checks, metrics, records) and, unless it is
    the last one (n_steps), makes the RK4 step to t_n+1. ``work``: :func:`_fleet_work`.
    """
    scr, meas, fleet, kp1, kp2, kp3, kp4, ko1, ko2, ko3, ko4, sp, so, outs = work
    n_v = xp.shape[0]
    n_obs = xo.shape[1]
    dt = settings[_S_DT]
    n_steps = int(settings[_S_NSTEPS])
    rec_every = int(settings[_S_REC])
    period = settings[_S_CTRL] * dt
    h2 = 0.5 * dt
    h6 = dt / 6.0
    for n in range(n0, n1):
        t = n * dt
        for v in range(n_v):
            vd, sv = _vessel_view(rd, scr, v)
            _step_begin(vd, held[v], hist[v], n, xp[v])
        if NETWORK:  # messages are sent and delivered at the start of a step
            for v in range(n_v):
                vd, sv = _vessel_view(rd, scr, v)
                _measure(vd, held[v], xp[v], t, meas[v])
            if n == 0:  # the references before any message: the slot, or the home pose
                for v in range(n_v):
                    vd, sv = _vessel_view(rd, scr, v)
                    _time_terms(vd, sv, t)
            network_step(rd[13], n, t, meas, scr[6])
        if _samples_due(n, settings):
            for v in range(n_v):
                vd, sv = _vessel_view(rd, scr, v)
                _measure(vd, held[v], xp[v], t, meas[v])
            _communicate(meas, fleet)
            for v in range(n_v):
                vd, sv = _vessel_view(rd, scr, v)
                _sample(vd, sv, held[v], v, t, period, xo[v], meas[v], fleet)
        for v in range(n_v):
            vd, sv = _vessel_view(rd, scr, v)
            _measure(vd, held[v], xp[v], t, meas[v])
        _communicate(meas, fleet)
        for v in range(n_v):  # the first stage, recording each vessel's values as they come
            vd, sv = _vessel_view(rd, scr, v)
            _rhs(vd, sv, held[v], v, t, xp[v], xo[v], meas[v], fleet, kp1[v], ko1[v])
            _record(vd, sv, held[v], xp[v], meas[v], kp1[v], outs[v])
            if NETWORK:
                record_network(rd[13], sv, v, xp, outs[v], NCB)
        for v in range(n_v):
            code = _check(xp[v], xo[v], outs[v], settings)
            if code != STATUS_OK:
                fail_row[0] = t
                fail_row[1] = v
                for j in range(6):
                    fail_row[2 + j] = xp[v, j]
                fail_row[8] = code
                first_rec = (n + rec_every - 1) // rec_every if rec_every > 0 else 0
                for k in range(first_rec, rec.shape[0]):
                    rec[k] = np.nan
                return code
        weight = dt if (0 < n < n_steps) else h2
        for v in range(n_v):
            _accumulate(outs[v], acc[v], rd[4][v], t, weight, settings)
            if NETWORK:
                dv = outs[v, NCB + 9]
                do = outs[v, NCB + 10]
                network_totals(rd[13], v, np.inf if dv != dv else dv, np.inf if do != do else do,
                               weight)  # fmt: skip
        _min_distance(xp, acc)
        if rec_every > 0 and n % rec_every == 0:
            r_i = n // rec_every
            for v in range(n_v):
                for k in range(NCH):
                    rec[r_i, v, k] = outs[v, k]
        if n == n_steps:
            break
        for v in range(n_v):
            for j in range(NX):
                sp[v, j] = xp[v, j] + h2 * kp1[v, j]
            for j in range(n_obs):
                so[v, j] = xo[v, j] + h2 * ko1[v, j]
        _stage(rd, scr, held, t + h2, sp, so, meas, fleet, kp2, ko2)
        for v in range(n_v):
            for j in range(NX):
                sp[v, j] = xp[v, j] + h2 * kp2[v, j]
            for j in range(n_obs):
                so[v, j] = xo[v, j] + h2 * ko2[v, j]
        _stage(rd, scr, held, t + h2, sp, so, meas, fleet, kp3, ko3)
        for v in range(n_v):
            for j in range(NX):
                sp[v, j] = xp[v, j] + dt * kp3[v, j]
            for j in range(n_obs):
                so[v, j] = xo[v, j] + dt * ko3[v, j]
        _stage(rd, scr, held, t + dt, sp, so, meas, fleet, kp4, ko4)
        for v in range(n_v):
            for j in range(NX):
                xp[v, j] += h6 * (kp1[v, j] + 2.0 * (kp2[v, j] + kp3[v, j]) + kp4[v, j])
            for j in range(n_obs):
                xo[v, j] += h6 * (ko1[v, j] + 2.0 * (ko2[v, j] + ko3[v, j]) + ko4[v, j])
    return STATUS_OK


@kernel
def _advance_vessel(n0, n1, rd, v, settings, xp, xo, held, hist, rec, acc, xy, fail_row,
                    work):  # fmt: skip
    """Advance vessel v of an uncoupled scheme alone from step n0 to n1 (exclusive); returns
    (status, step of the failure). Its positions go to ``xy`` (for the fleet's distances).

    The same arithmetic as :func:`_advance_run` for one vessel, in the same order, so it
    gives the same numbers; with each vessel's state in small vectors it is faster. No
    allocation here (``work``: scratch from :func:`_vessel_work`), so no reference counts
    in the loop.
    """
    scr, meas, fleet, kp1, kp2, kp3, kp4, ko1, ko2, ko3, ko4, sp, so, out = work
    n_obs = xo.shape[0]
    dt = settings[_S_DT]
    n_steps = int(settings[_S_NSTEPS])
    rec_every = int(settings[_S_REC])
    period = settings[_S_CTRL] * dt
    vd, sv = _vessel_view(rd, scr, v)
    lim = vd[4]
    h2 = 0.5 * dt
    h6 = dt / 6.0
    for n in range(n0, n1):
        t = n * dt
        _step_begin(vd, held, hist, n, xp)
        _measure(vd, held, xp, t, meas)
        if _samples_due(n, settings):
            _sample(vd, sv, held, v, t, period, xo, meas, fleet)
        _rhs(vd, sv, held, v, t, xp, xo, meas, fleet, kp1, ko1)
        _record(vd, sv, held, xp, meas, kp1, out)
        code = _check(xp, xo, out, settings)
        if code != STATUS_OK:
            fail_row[0] = t
            fail_row[1] = v
            for j in range(6):
                fail_row[2 + j] = xp[j]
            fail_row[8] = code
            return code, n
        xy[n - n0, 0] = xp[0]
        xy[n - n0, 1] = xp[1]
        weight = dt if (0 < n < n_steps) else h2
        _accumulate(out, acc, lim, t, weight, settings)
        if rec_every > 0 and n % rec_every == 0:
            r_i = n // rec_every
            for k in range(NCH):
                rec[r_i, k] = out[k]
        if n == n_steps:
            break
        for j in range(NX):
            sp[j] = xp[j] + h2 * kp1[j]
        for j in range(n_obs):
            so[j] = xo[j] + h2 * ko1[j]
        _measure(vd, held, sp, t + h2, meas)
        _rhs(vd, sv, held, v, t + h2, sp, so, meas, fleet, kp2, ko2)
        for j in range(NX):
            sp[j] = xp[j] + h2 * kp2[j]
        for j in range(n_obs):
            so[j] = xo[j] + h2 * ko2[j]
        _measure(vd, held, sp, t + h2, meas)
        _rhs(vd, sv, held, v, t + h2, sp, so, meas, fleet, kp3, ko3)
        for j in range(NX):
            sp[j] = xp[j] + dt * kp3[j]
        for j in range(n_obs):
            so[j] = xo[j] + dt * ko3[j]
        _measure(vd, held, sp, t + dt, meas)
        _rhs(vd, sv, held, v, t + dt, sp, so, meas, fleet, kp4, ko4)
        for j in range(NX):
            xp[j] += h6 * (kp1[j] + 2.0 * (kp2[j] + kp3[j]) + kp4[j])
        for j in range(n_obs):
            xo[j] += h6 * (ko1[j] + 2.0 * (ko2[j] + ko3[j]) + ko4[j])
    return STATUS_OK, n1


@kernel(_nrt=True)
def _vessel_work(n_v, n_obs):
    """Scratch space of one vessel's loop."""
    return (_scratch(n_v, np.empty((1, 8))), np.empty(8), np.empty((1, 8)), np.empty(NX),
            np.empty(NX), np.empty(NX), np.empty(NX), np.empty(n_obs), np.empty(n_obs),
            np.empty(n_obs), np.empty(n_obs), np.empty(NX), np.empty(n_obs),
            np.empty(NCH))  # fmt: skip


@kernel(_nrt=True)
def _advance_uncoupled(n0, n1, rd, settings, xp, xo, held, hist, rec, acc, fail_row):
    """Advance every vessel of an uncoupled run alone, then fold in the fleet's distances;
    returns the run's status (the earliest failure, the lowest vessel at a tie)."""
    n_v = xp.shape[0]
    rec_every = int(settings[_S_REC])
    xy = np.empty((n_v, n1 - n0, 2))
    status = STATUS_OK
    first_bad = n1
    tmp_fail = np.empty(9)
    work = _vessel_work(n_v, xo.shape[1])
    for v in range(n_v):
        code, n_bad = _advance_vessel(n0, n1, rd, v, settings, xp[v], xo[v], held[v], hist[v],
                                      rec[:, v, :], acc[v], xy[v], tmp_fail, work)  # fmt: skip
        if code != STATUS_OK and n_bad < first_bad:
            status = code
            first_bad = n_bad
            for k in range(9):
                fail_row[k] = tmp_fail[k]
    if status != STATUS_OK:
        first_rec = (first_bad + rec_every - 1) // rec_every if rec_every > 0 else 0
        for k in range(first_rec, rec.shape[0]):
            rec[k] = np.nan
        return status
    for k in range(n1 - n0):
        _min_distance(xy[:, k, :], acc)
    return status


@kernel(_nrt=True)
def _advance_coupled(n0, n1, rd, settings, xp, xo, held, hist, rec, acc, fail_row):
    """Advance a run's whole fleet step by step (a coupled scheme); returns its status."""
    work = _fleet_work(xp.shape[0], xo.shape[1])
    return _advance_run(n0, n1, rd, settings, xp, xo, held, hist, rec, acc, fail_row, work)


# only the path the scheme takes is compiled
_advance = _advance_coupled if (COUPLED or NETWORK) else _advance_uncoupled


@kernel(_START_SIGNATURE, _nrt=True)
def start_batch(model_nom, x0, obs_p, xp, xo, acc, world, held, hist):
    """Initial states of every run: the plant's x0 (and zero applied force), the sensors'
    first samples, the observer's init, empty accumulators."""
    meas = np.empty(8)
    for i in range(x0.shape[0]):
        for v in range(x0.shape[1]):
            for j in range(6):
                xp[i, v, j] = x0[i, v, j]
            for j in range(6, NX):
                xp[i, v, j] = 0.0
            if WORLD and world[i, v, W_SENSORS] > 0.5:
                sensors_start(world[i, v], held[i, v], hist[i, v], xp[i, v])
                for k in range(8):
                    meas[k] = held[i, v, H_SMEAS + k]
            else:
                _sense(xp[i, v], 0.0, meas)
            obs_init(obs_p[i], model_nom[i, v], meas, xo[i, v])
            for k in range(acc.shape[2]):
                acc[i, v, k] = 0.0
            acc[i, v, 25] = np.inf  # min_distance: none yet
            acc[i, v, 29] = -1.0  # time_formed, time_left: not yet
            acc[i, v, 30] = -1.0


@kernel(_ADVANCE_SIGNATURE, parallel=True, _nrt=True)
def advance_batch(
    n0, n1, model_nom, model_plant, dist, eps, limits, paths, n_seg, speed, obs_p, ctrl_p,
    settings, xp, xo, held, records, acc, status, fail, world, series, comps, hist, net,
):  # fmt: skip
    """Advance every run still healthy from step n0 to n1 (exclusive)."""
    for i in prange(xp.shape[0]):
        if status[i] != STATUS_OK:
            continue
        rd = (model_nom[i], model_plant[i], dist[i], eps[i], limits[i], paths[i], n_seg[i],
              speed[i], obs_p[i], ctrl_p[i], world[i], series[i], comps[i], net[i])  # fmt: skip
        status[i] = _advance(n0, n1, rd, settings, xp[i], xo[i], held[i], hist[i], records[i],
                             acc[i], fail[i])  # fmt: skip
