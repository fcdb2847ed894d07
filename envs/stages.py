"""The compiled stages of one control step, written for one env; two drivers loop them over envs.

A control step of :class:`~hri_games.envs.simulation.Simulation` is four stages per env:

1. :func:`command_env`: the joint action in [-1, 1] (clipped) -> the physical command (the scales
   of hri_games/interface.py);
2. physics: ``substeps`` physics steps with the command held and ``x_d`` sampled per physics step
   (the backend; the point backend's stages are :func:`~hri_games.envs.backends.point.
   discretise_env` and :func:`~hri_games.envs.backends.point.advance_env`);
3. :func:`integrate_env`: each agent's cost (5) integrated over the physics steps, the mean
   forces, the safety limits (workspace box, force limit) at every physics sample, and the
   reward ``-(cost + termination penalty on a safety stop)``;
4. :func:`state_row`: the global state row (:mod:`hri_games.envs.spaces`), whose first entries are
   the agents' observations.

Two drivers run them for ``N`` envs:

- :func:`point_step`: all four in one compiled call, env by env (the point backend with a
  diagonal model, whose physics is compiled too). Each env's physics trace is ``n x m`` scratch,
  so nothing ``N``-sized is written between the stages, and one call per control step leaves the
  shell of a single env little to do;
- :func:`commands` then the backend's ``simulate`` then :func:`finish`: any other backend (kuka,
  a full impedance model), the trace in between.

Both compute the same numbers, bit for bit (tested). The per-env records are numpy structured
arrays (:func:`constants_dtype`, :func:`episode_dtype`, :func:`result_dtype`): one argument each,
fields read by name (the constants are a one-record array). Costs use the rectangle rule on the
samples each physics step starts from (the samples the zero-order hold holds):
``cost = sum_k c(x_k, x'_k, target_k, u_k, f_k) dt``. Agents are indexed in :data:`AGENTS` order
(robot 0, human 1).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hri_games.envs.backends.point import advance_env, discretise_env

__all__ = [
    "AGENTS",
    "HUMAN",
    "ROBOT",
    "TERMS",
    "commands",
    "constants_dtype",
    "episode_dtype",
    "finish",
    "joint_action",
    "point_step",
    "reset_row",
    "result_dtype",
]

AGENTS = ("robot", "human")
ROBOT, HUMAN = 0, 1  # the agent axis of the records
TERMS = ("tracking", "velocity", "robot_effort", "human_effort")
_F8, _I8, _B1 = np.float64, np.int64, np.bool_


def constants_dtype(m: int, width: int) -> np.dtype:
    """What every env of a simulation shares (one record).

    ``scale``, ``offset`` ``(width,)``: physical value ``= a scale + offset`` per joint-action
    column; ``weights`` ``(2, 4, m, m)``: per agent ``(Q1, Q2, R1, R2)`` times ``physics_dt`` (the
    sums come out integrated); ``full``: a weight has off-diagonal entries; ``general``: the
    robot's tracking term is on ``x - x_d`` (general sum), else the robot bears the human's cost
    (coordination); the action modes; ``damping_time``: the human arm's damping per stiffness;
    ``noisy``: sensor noise is added; ``codes``: the safety codes (ok, workspace, force). (Values
    enter as data, not globals: numba's cache would keep an imported global's old value.)
    """
    return np.dtype(
        [("scale", _F8, (width,)), ("offset", _F8, (width,)), ("weights", _F8, (2, 4, m, m)),
         ("full", _B1), ("general", _B1), ("log_stiffness", _B1), ("robot_force", _B1),
         ("human_force", _B1), ("noisy", _B1), ("damping_time", _F8), ("physics_dt", _F8),
         ("control_dt", _F8), ("codes", _I8, (3,))],
        align=True,
    )  # fmt: skip


def episode_dtype(m: int) -> np.dtype:
    """One env's episode: ``x``, ``v`` at the current time; ``k`` its physics index, ``steps``
    the control steps taken, ``horizon`` the control steps of the episode; the workspace box
    ``low``, ``high``, ``force_limit``; ``penalty`` ``(2,)``, per agent, charged on a safety
    stop."""
    return np.dtype(
        [("x", _F8, (m,)), ("v", _F8, (m,)), ("k", _I8), ("steps", _I8), ("horizon", _I8),
         ("low", _F8, (m,)), ("high", _F8, (m,)), ("force_limit", _F8), ("penalty", _F8, (2,))],
        align=True,
    )  # fmt: skip


def result_dtype(m: int) -> np.dtype:
    """What one control step gives per env: per agent ``reward``, ``cost`` ``(2,)`` and ``terms``
    ``(2, 4)`` (:data:`TERMS` order); ``u_mean``, ``f_mean`` ``(m,)``: the robot and human forces
    averaged over the physics steps; ``safety``; ``terminated`` (a safety stop), ``truncated``."""
    return np.dtype(
        [("reward", _F8, (2,)), ("cost", _F8, (2,)), ("terms", _F8, (2, 4)),
         ("u_mean", _F8, (m,)), ("f_mean", _F8, (m,)), ("safety", _I8), ("terminated", _B1),
         ("truncated", _B1)],
        align=True,
    )  # fmt: skip


# -- the stages, for one env -------------------------------------------------------------------
@njit(cache=True, inline="always", error_model="numpy")
def command_env(actions, c, x, out):
    """One env's joint action ``(width,)`` -> the command ``out`` ``(6, m)`` (the fields of
    :class:`~hri_games.envs.backends.PhysicsCommand`), clipped to [-1, 1] then scaled. Columns
    are ``[robot | human]`` blocks of ``m``: the robot's force or (log) stiffness, then the
    human's force, or arm offset and stiffness; the arm's damping is ``damping_time`` times its
    stiffness. Force mode has no arm: the point is ``x`` and the spring and damper are off."""
    m = x.shape[0]
    for a in range(m):
        robot = _scaled(actions, c, a)
        if c.log_stiffness:
            robot = math.exp(robot)
        out[0, a] = robot if c.robot_force else 0.0
        out[1, a] = 0.0 if c.robot_force else robot
        if c.human_force:
            out[2, a], out[3, a] = _scaled(actions, c, m + a), x[a]
            out[4, a] = out[5, a] = 0.0
        else:
            stiffness = _scaled(actions, c, 2 * m + a)
            out[2, a], out[3, a] = 0.0, x[a] + _scaled(actions, c, m + a)
            out[4, a], out[5, a] = stiffness, c.damping_time * stiffness


@njit(cache=True, inline="always", error_model="numpy")
def _scaled(actions, c, column):
    value = min(max(actions[column], -1.0), 1.0)  # the documented clipping
    return value * c.scale[column] + c.offset[column]


@njit(cache=True, inline="always", error_model="numpy")
def integrate_env(c, episode, pos, vel, u, f, x_h, x_d, sums, out):
    """Costs, mean forces, safety and rewards of one env's control step into ``out`` (its
    :func:`result_dtype` record); ``episode.x``, ``episode.v``: the state the step started from.

    ``pos``, ``vel``, ``u``, ``f``: the ``(n, m)`` trace; ``x_h``, ``x_d``: ``(n + 1, m)`` window
    (sample ``j`` is the start of physics step ``j``); ``sums``: ``(5, m, m)`` scratch. The samples
    of each term (``x - x_h``, ``x'``, ``u``, ``f``, ``x - x_d``) are summed over the physics
    steps in time order, as squares (the diagonal of ``sums``) and, with full weights, as cross
    products; the weights apply once at the end.
    """
    n, m = u.shape
    sums[:] = 0.0
    u_sum, f_sum = out.u_mean, out.f_mean
    u_sum[:] = 0.0
    f_sum[:] = 0.0
    outside = forced = False
    for j in range(n):
        for a in range(m):
            xa = episode.x[a] if j == 0 else pos[j - 1, a]  # the sample the step starts from
            va = episode.v[a] if j == 0 else vel[j - 1, a]
            eh, er = xa - x_h[j, a], xa - x_d[j, a]
            sums[0, a, a] += eh * eh
            sums[1, a, a] += va * va
            sums[2, a, a] += u[j, a] * u[j, a]
            sums[3, a, a] += f[j, a] * f[j, a]
            sums[4, a, a] += er * er
            u_sum[a] += u[j, a]
            f_sum[a] += f[j, a]
            # the limits hold at every sample
            outside = outside or pos[j, a] < episode.low[a] or pos[j, a] > episode.high[a]
            forced = forced or abs(f[j, a]) > episode.force_limit
    if c.full:
        for j in range(n):
            for a in range(m):
                for b in range(m):
                    if a != b:
                        sa = _samples(episode, pos, vel, u, f, x_h, x_d, j, a)
                        sb = _samples(episode, pos, vel, u, f, x_h, x_d, j, b)
                        for t in range(5):
                            sums[t, a, b] += sa[t] * sb[t]
    for a in range(m):
        u_sum[a] /= n
        f_sum[a] /= n
    codes = c.codes
    out.safety = codes[1] if outside else (codes[2] if forced else codes[0])
    for agent in range(2):
        if agent == ROBOT and not c.general:
            continue  # coordination: the robot bears the human's cost (below)
        total = 0.0
        for t in range(4):
            source = 4 if (agent == ROBOT and t == 0) else t  # the robot tracks x_d
            term = 0.0
            for a in range(m):
                for b in range(m):
                    if a == b or c.full:
                        term += c.weights[agent, t, a, b] * sums[source, a, b]
            out.terms[agent, t] = term
            total += term
        out.cost[agent] = total
    if not c.general:  # coordination: the robot bears the human's cost
        for t in range(4):
            out.terms[ROBOT, t] = out.terms[HUMAN, t]
        out.cost[ROBOT] = out.cost[HUMAN]
    out.terminated = out.safety != codes[0]
    for agent in range(2):  # a safety stop costs the agent its penalty on top
        stop = episode.penalty[agent] if out.terminated else 0.0
        out.reward[agent] = -(out.cost[agent] + stop)


@njit(cache=True, inline="always")
def _samples(episode, pos, vel, u, f, x_h, x_d, j, a):
    """The samples of the cost terms at the start of physics step ``j``, axis ``a``."""
    xa = episode.x[a] if j == 0 else pos[j - 1, a]
    va = episode.v[a] if j == 0 else vel[j - 1, a]
    return (xa - x_h[j, a], va, u[j, a], f[j, a], xa - x_d[j, a])


@njit(cache=True, inline="always")
def state_row(out, c, episode, x_d, x_d_dot, f_measured, x_h, x_h_dot, engaged, last_f, last_u,
              K, K_h, point, drift):  # fmt: skip
    """The global state row ``out`` ``(size,)`` of one env, in the order of
    :mod:`hri_games.envs.spaces`; the vectors are ``(m,)``."""
    column = _put(out, 0, episode.x)
    column = _put(out, column, episode.v)
    column = _put(out, column, x_d)
    column = _put(out, column, x_d_dot)
    column = _put(out, column, f_measured)
    column = _put(out, column, x_h)
    column = _put(out, column, x_h_dot)
    out[column] = engaged
    column = _put(out, column + 1, last_f)
    column = _put(out, column, last_u)
    column = _put(out, column, K)
    column = _put(out, column, K_h)
    column = _put(out, column, point)
    column = _put(out, column, drift)
    out[column] = episode.steps * c.control_dt
    out[column + 1] = (episode.horizon - episode.steps) * c.control_dt


@njit(cache=True, inline="always")
def _put(out, column, field):
    """``out[column : column + m] = field``; returns the next column."""
    for a in range(field.shape[0]):
        out[column + a] = field[a]
    return column + field.shape[0]


@njit(cache=True, inline="always")
def _end_step(episode, x, v, n, out):
    """The episode after a control step of ``n`` physics steps ending at ``x``, ``v``."""
    episode.x[:] = x
    episode.v[:] = v
    episode.k += n
    episode.steps += 1
    out.truncated = episode.steps >= episode.horizon


@njit(cache=True, inline="always")
def _measured(c, sensed, noise, out):
    """The measured force: the last sensed sample, plus the sensor noise when there is some."""
    for a in range(out.shape[0]):
        out[a] = sensed[a] + noise[a] if c.noisy else sensed[a]
    return out


@njit(cache=True, inline="always")
def _arm_point(c, episode, point, out):
    """The human arm's point for the state: the command's, or ``x`` in force mode (no arm)."""
    for a in range(out.shape[0]):
        out[a] = episode.x[a] if c.human_force else point[a]
    return out


@njit(cache=True)
def joint_action(robot, human, out):
    """Copy the agents' actions into the joint row ``out`` ``(1, width)`` (as float64), robot
    first; True if every entry is finite (the shell's check, one call for both agents)."""
    finite = True
    for j in range(robot.shape[0]):
        out[0, j] = robot[j]
        finite = finite and math.isfinite(out[0, j])
    for j in range(human.shape[0]):
        out[0, robot.shape[0] + j] = human[j]
        finite = finite and math.isfinite(out[0, robot.shape[0] + j])
    return finite


# -- the drivers -----------------------------------------------------------------------------
@njit(cache=True, error_model="numpy")
def point_step(actions, constants, episodes, physics, x_d, x_h, x_d_dot, x_h_dot, engaged, noise,
               drift, state, results):  # fmt: skip
    """One control step of ``N`` envs on the point backend with a diagonal model, the four
    stages per env. ``actions`` ``(N, width)``; ``physics``: the backend's records
    (:func:`~hri_games.envs.backends.point.physics_dtype`); the window ``x_d``, ``x_h``
    ``(n + 1, N, m)``, ``x_d_dot``, ``x_h_dot`` ``(N, m)``, ``engaged`` ``(N,)``; ``noise``,
    ``drift`` ``(N, m)``; writes ``state`` ``(N, size)`` and ``results`` ``(N,)``."""
    c, (n, N, m) = constants[0], (x_d.shape[0] - 1, x_d.shape[1], x_d.shape[2])
    command, trace = np.empty((6, m)), np.empty((4, n, m))
    sums, measured, arm = np.empty((5, m, m)), np.empty(m), np.empty(m)
    pos, vel, u, f = trace[0], trace[1], trace[2], trace[3]
    h = c.physics_dt
    for i in range(N):
        episode, env, out = episodes[i], physics[i], results[i]
        command_env(actions[i], c, episode.x, command)
        robot_force, K, human_force = command[0], command[1], command[2]
        point, K_h, D_h = command[3], command[4], command[5]
        discretise_env(env, K, K_h, D_h, h)
        advance_env(env, robot_force, K, human_force, point, K_h, D_h, x_d[:n, i], pos, vel, u,
                    f)  # fmt: skip
        integrate_env(c, episode, pos, vel, u, f, x_h[:, i], x_d[:, i], sums, out)
        _end_step(episode, pos[n - 1], vel[n - 1], n, out)
        state_row(state[i], c, episode, x_d[n, i], x_d_dot[i], _measured(c, f[n - 1], noise[i],
                  measured), x_h[n, i], x_h_dot[i], engaged[i], f[n - 1], u[n - 1], K, K_h,
                  _arm_point(c, episode, point, arm), drift[i])  # fmt: skip


@njit(cache=True, error_model="numpy")
def commands(actions, constants, episodes, out):
    """Stage 1 for ``N`` envs: ``out`` ``(6, N, m)``, the command fields."""
    c = constants[0]
    for i in range(episodes.shape[0]):
        command_env(actions[i], c, episodes[i].x, out[:, i])


@njit(cache=True, error_model="numpy")
def finish(constants, episodes, command, pos, vel, u, f, sensed, x_d, x_h, x_d_dot, x_h_dot,
           engaged, noise, drift, state, results):  # fmt: skip
    """Stages 3 and 4 for ``N`` envs after the backend's ``simulate``: ``command`` ``(6, N, m)``
    as :func:`commands` wrote it, the trace fields ``(n, N, m)``; the rest as
    :func:`point_step`."""
    c, (n, N, m) = constants[0], u.shape
    sums, measured, arm = np.empty((5, m, m)), np.empty(m), np.empty(m)
    for i in range(N):
        episode, out = episodes[i], results[i]
        integrate_env(c, episode, pos[:, i], vel[:, i], u[:, i], f[:, i], x_h[:, i], x_d[:, i],
                      sums, out)  # fmt: skip
        _end_step(episode, pos[n - 1, i], vel[n - 1, i], n, out)
        state_row(state[i], c, episode, x_d[n, i], x_d_dot[i], _measured(c, sensed[n - 1, i],
                  noise[i], measured), x_h[n, i], x_h_dot[i], engaged[i], f[n - 1, i],
                  u[n - 1, i], command[1, i], command[4, i],
                  _arm_point(c, episode, command[3, i], arm), drift[i])  # fmt: skip


@njit(cache=True)
def reset_row(out, constants, episodes, i, x_d, x_d_dot, x_h, x_h_dot, engaged, measured,
              drift):  # fmt: skip
    """The first state row ``out`` of env ``i``'s episode: nothing integrated, no forces yet, the
    arm's point at ``x``; ``measured`` the first sensor noise."""
    episode = episodes[i]
    zeros = np.zeros_like(episode.x)
    state_row(out, constants[0], episode, x_d, x_d_dot, measured, x_h, x_h_dot, engaged, zeros,
              zeros, zeros, zeros, episode.x, drift)  # fmt: skip
