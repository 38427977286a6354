"""One control period of N robots for reinforcement learning (``bsrtrack.gym``).

The agent replaces the controller of ``bsrtrack.kernels.loop``: each step
turns its action into propeller forces (through the allocator, eq. 6-8, or
as forces clipped to their bounds), scores the period with the loop's own
``metrics_update``, integrates it with ``advance_period`` and measures the
next pose with ``camera_measure``, so a robot of the environment and a run
of ``simulate`` with the same seed and the same forces follow the same
trajectory.

Robot ``i`` owns row ``i`` of the work array ``W`` (``ENV_WORK``) and of
the stream keys ``keys``; parameters are shared.  Environment vector
``ep`` (``ENV_PARAMS``) is built by ``bsrtrack.gym``.

Reward (``EP_REWARD``) of the cost ``w_d e_d + w_theta |e_theta| + w_vel
|v - v_r|`` (``v - v_r``: the robot's velocity less the reference's, world
frame, true state): ``REWARD_LINEAR``, ``-(cost + w_effort effort)``, or
``REWARD_INVERSE``, ``1 / (1 + cost) - w_effort effort``: in (0, 1] less the effort term, so that
staying on the task always earns more than ending the episode early.

Start (``EP_START``): ``START_SCENARIO``, the scenario's initial state, or
``START_DRAWN``, per episode a pose around the reference's start drawn from
the episode's seed on a stream of its own (``SALT_START``): at distance
``U[0, start_offset]`` in a uniform bearing, heading the path heading plus
``U[-start_heading, start_heading]``, with the scenario's initial velocity
(the comparison protocol's start distribution, `bsrtrack.experiments.protocol`).

An agent step holds its action for ``repeat`` control periods (``EP_REPEAT``,
1 by default) or until the episode ends; its reward is the periods' mean.

Observation (``OBSERVATION``, float32), from what a real controller has,
the camera pose and a kinematic observer of it, in the body frame of the
measured heading: the reference point's offset, the heading error
``wrap(psi_r - psi)``, the observer's velocities ``(u, v, r)``, the
reference velocity and heading rate, and two reference points ahead.
"""

import math

import numpy as np
from numba import njit

from .adrc import ESO_ZOH, eso_correct
from .camera import N_CAMERA_STATE, camera_measure
from .common import _mix64, stream_key, uniform01, wrap_angle
from .environment import N_CURRENT_STATE
from .guidance import unwrap, unwrap_reset
from .layout import Layout
from .loop import (
    RUNNING,
    SP_DIV_DIST,
    SP_DIV_SPEED,
    SP_H,
    SP_SETTLE_TOL,
    SP_SS_START,
    SP_SUBSTEPS,
    advance_period,
    check_state,
    stream_keys,
)
from .metrics import N_ACC, metrics_reset, metrics_update
from .outputs import N_CTRL_OUT, O_F1, O_SCALE
from .reference import PSIR, RR, VXR, VYR, XR, YR
from .thrust import F_MAX, F_MIN, F_STATIC, allocate_kernel

ENV_PARAMS = Layout("environment", [
    "lost_distance",  # [m] farther from the reference ends the episode
    "w_d", "w_theta", "w_effort",  # reward weights
    "mode",  # MODE_WRENCH or MODE_FORCES
    ("l", 3),  # gains of the velocity observer (a linear ESO, ZOH form)
    "ahead1", "ahead2",  # look-ahead [control periods]
    "n_steps",  # periods of an episode
    "reward",  # REWARD_LINEAR or REWARD_INVERSE
    "start",  # START_SCENARIO or START_DRAWN
    "start_offset",  # [m] largest drawn distance from the reference's start
    "start_heading",  # [rad] largest drawn heading off the path heading
    "repeat",  # control periods an action is held for (one agent step)
    "w_vel",  # [s/m] reward weight of the velocity error
])
(EP_LOST, EP_W_D, EP_W_THETA, EP_W_EFFORT, EP_MODE, EP_L, EP_AHEAD1, EP_AHEAD2, EP_N_STEPS,
 EP_REWARD, EP_START, EP_START_OFFSET, EP_START_HEADING, EP_REPEAT, EP_W_VEL) = ENV_PARAMS.at(
    "lost_distance w_d w_theta w_effort mode l ahead1 ahead2 n_steps reward start start_offset "
    "start_heading repeat w_vel")
N_EP = ENV_PARAMS.size
MODE_WRENCH, MODE_FORCES = 0, 1
REWARD_LINEAR, REWARD_INVERSE = 0, 1
START_SCENARIO, START_DRAWN = 0, 1
#: Salt of the drawn start's stream (apart from the disturbance, camera and current).
SALT_START = 0x57A2_7000
#: How an episode ended besides the loop's outcomes: farther than ``lost_distance``.
OUTCOME_LOST = -2

OBSERVATION = Layout("observation", [
    "ex_body", "ey_body",  # [m] reference point from the robot, body frame
    "e_psi",  # [rad] wrap(psi_r - psi)
    "u_est", "v_est", "r_est",  # observer's body velocities [m/s, m/s, rad/s]
    "ur_body", "vr_body",  # [m/s] reference velocity, body frame
    "r_ref",  # [rad/s] reference heading rate
    "ahead1_x", "ahead1_y", "ahead2_x", "ahead2_y",  # [m] reference points ahead, body frame
])
OBS_NAMES = OBSERVATION.names
N_OBS = OBSERVATION.size
_O_AHEAD = OBSERVATION.block("ahead1_x ahead1_y ahead2_x ahead2_y")

ENV_WORK = Layout("environment work", [
    ("x", 6), ("cs", N_CAMERA_STATE), ("cur", N_CURRENT_STATE), ("fa", 4), ("pose", 3),
    ("obsv", 9),  # velocity observer (z1, z2, z3) of x, y, psi
    "psi_last", "psi_unwrap",  # unwrapping of the measured heading
    "k",  # control period
    "code",  # RUNNING, or how the episode ended (loop OUTCOME_* or OUTCOME_LOST)
    ("acc", N_ACC), ("out", N_CTRL_OUT), ("tau_d", 3),
])
E_X, E_CS, E_CUR, E_FA, E_POSE, E_OBSV, E_UNW, E_K, E_CODE, E_ACC, E_OUT, E_TAU_D = ENV_WORK.at(
    "x cs cur fa pose obsv psi_last k code acc out tau_d")
N_ENV_WORK = ENV_WORK.size


@njit(cache=True, error_model="numpy", _nrt=False)
def _write_obs(i, W, ref, k, ep, obs):
    """Observation of robot ``i`` at period ``k`` (camera pose and observer already updated)."""
    pose = W[i, E_POSE:E_POSE + 3]
    x, y, psi = pose[0], pose[1], pose[2]
    c, s = math.cos(psi), math.sin(psi)
    last = ref.shape[0] - 1
    ex, ey = ref[k, XR] - x, ref[k, YR] - y
    o = obs[i]
    o[0] = c * ex + s * ey
    o[1] = -s * ex + c * ey
    o[2] = wrap_angle(ref[k, PSIR] - psi)
    vx, vy = W[i, E_OBSV + 1], W[i, E_OBSV + 4]
    o[3] = c * vx + s * vy
    o[4] = -s * vx + c * vy
    o[5] = W[i, E_OBSV + 7]
    o[6] = c * ref[k, VXR] + s * ref[k, VYR]
    o[7] = -s * ref[k, VXR] + c * ref[k, VYR]
    o[8] = ref[k, RR]
    for j, ahead in enumerate((int(ep[EP_AHEAD1]), int(ep[EP_AHEAD2]))):
        ka = min(k + ahead, last)
        ax, ay = ref[ka, XR] - x, ref[ka, YR] - y
        o[_O_AHEAD + 2 * j] = c * ax + s * ay
        o[_O_AHEAD + 2 * j + 1] = -s * ax + c * ay
    for j in range(N_OBS):
        if not math.isfinite(o[j]):
            o[j] = 0.0  # a diverged robot: its episode ends on this step


@njit(cache=True, error_model="numpy", _nrt=False)
def _measure(i, W, keys, cam, ep, k, h, first):
    """Camera pose of period ``k`` into ``W[i, E_POSE:]``; the observer follows it."""
    x = W[i, E_X:E_X + 6]
    pose = W[i, E_POSE:E_POSE + 3]
    camera_measure(cam, W[i, E_CS:E_CS + N_CAMERA_STATE], x, k, keys[i, 1], pose)
    ob = W[i, E_OBSV:E_OBSV + 9]
    if first:
        unwrap_reset(W[i], E_UNW, E_UNW + 1, pose[2], pose[2])
        for a in range(3):
            ob[3 * a] = pose[a]
            ob[3 * a + 1] = 0.0
            ob[3 * a + 2] = 0.0
        ob[6] = W[i, E_UNW + 1]
        return
    psi_c = unwrap(W[i], E_UNW, E_UNW + 1, pose[2])
    for a in range(3):
        meas = psi_c if a == 2 else pose[a]
        z1, z2, z3 = eso_correct(ob[3 * a], ob[3 * a + 1], ob[3 * a + 2], meas, 0.0, 0.0, h,
                                 ESO_ZOH, ep[EP_L], ep[EP_L + 1], ep[EP_L + 2])
        ob[3 * a], ob[3 * a + 1], ob[3 * a + 2] = z1, z2, z3


@njit(cache=True, error_model="numpy", _nrt=False)
def _reset_one(i, W, keys, seed, x0, q, cam, sp, ep, ref, obs):
    for j in range(N_ENV_WORK):
        W[i, j] = 0.0
    W[i, E_CODE] = RUNNING
    for j in range(6):
        W[i, E_X + j] = x0[j]
    if ep[EP_START] == START_DRAWN:
        key = _mix64(stream_key(seed) ^ np.uint64(SALT_START))
        off = ep[EP_START_OFFSET] * uniform01(key, 0)
        bearing = math.pi * (2.0 * uniform01(key, 1) - 1.0)
        W[i, E_X] = ref[0, XR] + off * math.cos(bearing)
        W[i, E_X + 1] = ref[0, YR] + off * math.sin(bearing)
        W[i, E_X + 2] = ref[0, PSIR] + ep[EP_START_HEADING] * (2.0 * uniform01(key, 2) - 1.0)
    for j in range(4):
        W[i, E_FA + j] = q[F_STATIC]  # propellers spin at f_static before the start
    kd, kc, kcur = stream_keys(seed)
    keys[i, 0], keys[i, 1], keys[i, 2] = kd, kc, kcur
    metrics_reset(W[i, E_ACC:E_ACC + N_ACC])
    _measure(i, W, keys, cam, ep, 0, sp[SP_H], True)
    _write_obs(i, W, ref, 0, ep, obs)


@njit(cache=True, error_model="numpy", _nrt=False)
def _step_one(i, W, keys, act, p, q, dp, cam, ap, ref, sp, ep, obs, rew, term, trunc, ed_out,
              eth_out):
    h = sp[SP_H]
    k = int(W[i, E_K])
    t = k * h
    x = W[i, E_X:E_X + 6]
    out = W[i, E_OUT:E_OUT + N_CTRL_OUT]
    fs, fmin, fmax = q[F_STATIC], q[F_MIN], q[F_MAX]
    if ep[EP_MODE] == MODE_WRENCH:
        out[O_SCALE] = allocate_kernel(act[i, 0], act[i, 1], q, out)
    else:
        for j in range(4):
            out[O_F1 + j] = min(max(act[i, j], fmin), fmax)
        out[O_SCALE] = 1.0
    ed, eth = metrics_update(W[i, E_ACC:E_ACC + N_ACC], x, ref, k, out, t, h,
                             int(sp[SP_SS_START]), sp[SP_SETTLE_TOL], fs)
    margin = min(fmax - fs, fs - fmin)
    effort = 0.0
    for j in range(4):
        effort += abs(out[O_F1 + j] - fs)
    effort /= 4.0 * margin
    cost = ep[EP_W_D] * ed + ep[EP_W_THETA] * abs(eth)
    if ep[EP_W_VEL] > 0.0:
        # Velocity error against the reference's (true state, world frame): it feeds
        # back at once the surge drift that the position error shows only seconds later.
        cp, sp_ = math.cos(x[2]), math.sin(x[2])
        evx = cp * x[3] - sp_ * x[4] - ref[k, VXR]
        evy = sp_ * x[3] + cp * x[4] - ref[k, VYR]
        cost += ep[EP_W_VEL] * math.sqrt(evx * evx + evy * evy)
    if ep[EP_REWARD] == REWARD_INVERSE:
        rew[i] = 1.0 / (1.0 + cost) - ep[EP_W_EFFORT] * effort
    else:
        rew[i] = -(cost + ep[EP_W_EFFORT] * effort)
    ed_out[i], eth_out[i] = ed, eth
    advance_period(x, out, p, q, dp, ap, W[i, E_CUR:E_CUR + N_CURRENT_STATE],
                   W[i, E_FA:E_FA + 4], keys[i, 0], keys[i, 2], k, t, h, int(sp[SP_SUBSTEPS]),
                   W[i, E_TAU_D:E_TAU_D + 3])
    # The loop's divergence rule, then the tighter distance of the environment.
    code = check_state(x, ref, k, sp[SP_DIV_DIST], sp[SP_DIV_SPEED])
    k += 1
    W[i, E_K] = k
    if code == RUNNING:
        ex, ey = ref[k, XR] - x[0], ref[k, YR] - x[1]
        if math.sqrt(ex * ex + ey * ey) > ep[EP_LOST]:
            code = OUTCOME_LOST
    W[i, E_CODE] = code
    term[i] = code != RUNNING
    trunc[i] = code == RUNNING and k >= int(ep[EP_N_STEPS])
    _measure(i, W, keys, cam, ep, k, h, False)
    _write_obs(i, W, ref, k, ep, obs)


@njit(cache=True, error_model="numpy", _nrt=False)
def env_step_range(lo, hi, W, keys, act, reset, seeds, x0, p, q, dp, cam, ap, ref, sp, ep,
                   obs, rew, term, trunc, ed, eth):
    """Step robots ``lo .. hi-1``; those flagged in ``reset`` start a new episode instead.

    A reset robot takes seed ``seeds[i]``, returns its first observation,
    reward 0 and neither flag (Gymnasium's next-step autoreset).
    """
    for i in range(lo, hi):
        if reset[i]:
            _reset_one(i, W, keys, seeds[i], x0, q, cam, sp, ep, ref, obs)
            rew[i] = 0.0
            term[i] = False
            trunc[i] = False
            ed[i] = math.nan
            eth[i] = math.nan
        else:
            # The action held for ``repeat`` periods (or until the episode ends);
            # the reward is their mean, e_d and e_theta the last period's.
            total, n = 0.0, 0
            while n < int(ep[EP_REPEAT]):
                _step_one(i, W, keys, act, p, q, dp, cam, ap, ref, sp, ep, obs, rew, term, trunc,
                          ed, eth)
                total += rew[i]
                n += 1
                if term[i] or trunc[i]:
                    break
            rew[i] = total / n


@njit(cache=True, error_model="numpy", nogil=True)
def env_step(lo, hi, W, keys, act, reset, seeds, x0, p, q, dp, cam, ap, ref, sp, ep, obs, rew,
             term, trunc, ed, eth):
    """`env_step_range` over robots ``lo .. hi-1``, without the GIL.

    Threads stepping disjoint blocks of robots run in parallel
    (``bsrtrack.gym.TrackVectorEnv``); each passes its arrays once per
    block, so they do not contend on reference counts once per robot.
    """
    env_step_range(lo, hi, W, keys, act, reset, seeds, x0, p, q, dp, cam, ap, ref, sp, ep, obs,
                   rew, term, trunc, ed, eth)
