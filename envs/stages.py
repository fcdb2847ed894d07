"""The compiled stages of one control step, written for one env, and the drivers over ``N`` envs.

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

- :func:`point_step`: all four in one compiled call (the point backend with a diagonal model,
  whose physics is compiled too), in lockstep over blocks of envs
  (:mod:`hri_games.envs.lanes`: each stage for a block of envs before the next stage, over
  per-quantity rows, so that the loops over envs vectorise), stages 2 and 3 fused per physics
  step (each sample summed as it is made). Nothing ``N``-sized is written between the stages,
  and one call per control step leaves the shell of a single env (``N = 1``: a block of one)
  little to do;
- :func:`commands` then the backend's ``simulate_packed`` then :func:`finish`: any other backend
  (kuka, a full impedance model), the packed trace in between.

Both compute the same numbers, bit for bit (tested): the lockstep form does each env's
operations in the order of the per-env stages here. The per-env records are numpy structured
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

from hri_games.envs.lanes import LANES, lanes_scratch, step_block
from hri_games.envs.stage_ops import (
    NO_SUMS,
    NO_TERMS,
    add_sample,
    close_costs,
    command_axis,
    state_axis,
    state_clock,
    weigh_axis,
    weigh_full,
)
from hri_games.trajectory import block_scratch, evaluate_window_block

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
    "joint_columns",
    "point_step",
    "reset_row",
    "result_columns",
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
    ``noisy``: sensor noise is added; ``substeps``: physics steps per control step; ``codes``:
    the safety codes (ok, workspace, force). (Values enter as data, not globals: numba's cache
    would keep an imported global's old value.)
    """
    return np.dtype(
        [("scale", _F8, (width,)), ("offset", _F8, (width,)), ("weights", _F8, (2, 4, m, m)),
         ("full", _B1), ("general", _B1), ("log_stiffness", _B1), ("robot_force", _B1),
         ("human_force", _B1), ("noisy", _B1), ("damping_time", _F8), ("physics_dt", _F8),
         ("control_dt", _F8), ("substeps", _I8), ("codes", _I8, (3,))],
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
    """What one control step gives per env, all float64 (so a row reads as one flat vector: the
    shell of one env takes every number with one ``tolist``): per agent ``reward``, ``cost``
    ``(2,)`` and ``terms`` ``(2, 4)`` (:data:`TERMS` order); ``u_mean``, ``f_mean`` ``(m,)``: the
    robot and human forces averaged over the physics steps; the ``safety`` code; ``terminated``
    (a safety stop) and ``truncated``, 1.0 or 0.0."""
    return np.dtype(
        [("reward", _F8, (2,)), ("cost", _F8, (2,)), ("terms", _F8, (2, 4)),
         ("u_mean", _F8, (m,)), ("f_mean", _F8, (m,)), ("safety", _F8), ("terminated", _F8),
         ("truncated", _F8)],
        align=True,
    )  # fmt: skip


def result_columns(m: int) -> dict[str, slice]:
    """The columns of each :func:`result_dtype` field in a row read as flat float64."""
    fields = result_dtype(m).fields
    assert fields is not None  # a structured dtype
    out = {}
    for name, (field, offset, *_) in fields.items():
        start = offset // 8
        out[name] = slice(start, start + field.itemsize // 8)
    return out


# -- the stages, for one env -------------------------------------------------------------------
# Each takes the batch's arrays and the env's index ``i`` (no per-env array views: a view costs a
# reference count, more than the arithmetic of an env), the env's records, and small scratch
# arrays: the command ``(6, m)`` (the fields of PhysicsCommand) and the trace ``(4, n, m)``
# (position, velocity, u, f per physics step).
@njit(cache=True, inline="always", error_model="numpy")
def command_env(actions, i, c, episode, out):
    """Env ``i``'s joint action -> the command ``out`` ``(6, m)``, clipped to [-1, 1] then
    scaled. Columns are ``[robot | human]`` blocks of ``m``: the robot's force or (log)
    stiffness, then the human's force, or arm offset and stiffness; the arm's damping is
    ``damping_time`` times its stiffness. Force mode has no arm: the point is ``x`` and the
    spring and damper are off."""
    m = out.shape[1]
    for a in range(m):
        fields = command_axis(actions, i, c, a, m, episode.x[a])
        for field in range(6):
            out[field, a] = fields[field]


@njit(cache=True, inline="always", error_model="numpy")
def integrate_env(c, episode, trace, x_h, x_d, row, column, sums, out):
    """Costs, mean forces, safety and rewards of one env's control step into ``out`` (its
    :func:`result_dtype` record) from its physics ``trace`` ``(4, n, m)``; ``episode.x``,
    ``episode.v``: the state the step started from.

    ``x_h``, ``x_d``: the window's tables, sample ``j`` (the start of physics step ``j``) at
    ``[row + j, column, a]``; ``sums``: ``(5, m, m)`` scratch (full weights only). Per axis, the
    samples of each term (``x - x_h``, ``x'``, ``u``, ``f``, ``x - x_d``) are summed over the
    physics steps in time order (:func:`~hri_games.envs.stage_ops.add_sample`), then weighted
    (:func:`_add_axis`);
    :func:`_close_step` finishes. (:mod:`~hri_games.envs.lanes` is the same fused with the
    point physics, in lockstep.)
    """
    n, m = trace.shape[1], trace.shape[2]
    outside = forced = False
    force_limit = episode.force_limit
    terms = NO_TERMS
    for a in range(m):
        low, high = episode.low[a], episode.high[a]
        sample = NO_SUMS
        xa, va = episode.x[a], episode.v[a]  # the sample physics step j starts at
        for j in range(n):
            u, f = trace[2, j, a], trace[3, j, a]
            target = x_d[row + j, column, a]
            sample = add_sample(sample, xa, va, u, f, x_h[row + j, column, a], target)
            forced |= abs(f) > force_limit
            xa, va = trace[0, j, a], trace[1, j, a]  # the limits hold at every sample
            outside |= (xa < low) | (xa > high)
        terms = _add_axis(c, a, sample, n, terms, sums, out)
    _close_step(c, episode, trace, x_h, x_d, row, column, terms, outside, forced, sums, out)


@njit(cache=True, inline="always", error_model="numpy")
def _add_axis(c, a, sample, n, terms, sums, out):
    """Axis ``a``'s sums into the step: its mean forces into ``out``; with diagonal weights its
    weighted squares added to ``terms`` (axis after axis: the order of a sum over the weights'
    diagonal); with full weights its squares into ``sums``' diagonal (:func:`_close_step`
    weighs them). The robot's tracking term is on ``x - x_d`` (the fifth sum)."""
    s0, s1, s2, s3, s4, u_sum, f_sum = sample
    out.u_mean[a] = u_sum / n
    out.f_mean[a] = f_sum / n
    if c.full:
        sums[0, a, a], sums[1, a, a], sums[2, a, a] = s0, s1, s2
        sums[3, a, a], sums[4, a, a] = s3, s4
        return terms
    return weigh_axis(c, a, sample, terms)


@njit(cache=True, inline="always", error_model="numpy")
def _close_step(c, episode, trace, x_h, x_d, row, column, terms, outside, forced, sums, out):
    """The step's terms, costs, safety code and rewards into ``out``, from the diagonal
    ``terms`` of :func:`_add_axis`, or with full weights from ``sums`` and the cross products
    of the trace's samples (summed in time order); ``outside``, ``forced``: a sample left the
    workspace box, a force exceeded the limit."""
    n, m = trace.shape[1], trace.shape[2]
    if c.full:
        for t in range(5):
            for a in range(m):
                for b in range(m):
                    if a != b:
                        sums[t, a, b] = 0.0
        for j in range(n):
            for a in range(m):
                for b in range(m):
                    if a != b:
                        sa = _samples(episode, trace, x_h, x_d, row + j, column, j, a)
                        sb = _samples(episode, trace, x_h, x_d, row + j, column, j, b)
                        for t in range(5):
                            sums[t, a, b] += sa[t] * sb[t]
        terms = weigh_full(c, sums)
    close_costs(c, episode, terms, outside, forced, out)


@njit(cache=True, inline="always")
def _samples(episode, trace, x_h, x_d, row, column, j, a):
    """The samples of the cost terms at the start of physics step ``j``, axis ``a`` (the
    window's sample at ``[row, column]``)."""
    xa = episode.x[a] if j == 0 else trace[0, j - 1, a]
    va = episode.v[a] if j == 0 else trace[1, j - 1, a]
    return (xa - x_h[row, column, a], va, trace[2, j, a], trace[3, j, a], xa - x_d[row, column, a])


@njit(cache=True, inline="always")
def state_row(state, i, c, episode, window, end, column, last, noise, drift):
    """Env ``i``'s global state row ``state[i]``, in the order of :mod:`hri_games.envs.spaces`.

    ``window``: the tables ``(x_d, x_h, x_d_dot, x_h_dot, engaged)``, read at ``[end, column]``
    (the step's end); ``last`` ``(6, m)``: the sensed force, ``f`` and ``u`` of the last physics
    sample, then the robot stiffness, the arm's stiffness and point; ``noise``, ``drift``:
    ``(N, m)``.
    """
    x_d, x_h, x_d_dot, x_h_dot, engaged = window
    m = last.shape[1]
    for a in range(m):
        reference = (x_d[end, column, a], x_d_dot[end, column, a], x_h[end, column, a],
                     x_h_dot[end, column, a])  # fmt: skip
        state_axis(state, i, c, m, a, episode.x[a], episode.v[a], reference, last[0, a],
                   last[1, a], last[2, a], (last[3, a], last[4, a], last[5, a]), noise,
                   drift)  # fmt: skip
    state_clock(state, i, c, m, engaged[end, column], episode)


@njit(cache=True, inline="always")
def _end_step(episode, trace, out):
    """The episode after a control step of ``n`` physics steps (the ``trace`` ``(4, n, m)``)."""
    n, m = trace.shape[1], trace.shape[2]
    for a in range(m):
        episode.x[a], episode.v[a] = trace[0, n - 1, a], trace[1, n - 1, a]
    episode.k += n
    episode.steps += 1
    out.truncated = 1.0 if episode.steps >= episode.horizon else 0.0


@njit(cache=True, inline="always")
def _last_samples(c, episode, command, trace, out):
    """``out`` ``(6, m)`` for :func:`state_row` after a step: the sensed force (here the last
    ``f``: the point backend senses the true force), the trace's last ``f`` and ``u``, then the
    command's stiffnesses and the arm's point (``x`` in force mode: no arm)."""
    n, m = trace.shape[1], trace.shape[2]
    for a in range(m):
        out[0, a], out[1, a], out[2, a] = trace[3, n - 1, a], trace[3, n - 1, a], trace[2, n - 1, a]
        out[3, a], out[4, a] = command[1, a], command[4, a]
        out[5, a] = episode.x[a] if c.human_force else command[3, a]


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


@njit(cache=True)
def joint_columns(actions, first, out):
    """Copy one agent's actions ``(N, w)`` into columns ``first .. first + w`` of the joint
    actions ``out`` ``(N, width)`` (as float64); True if every entry is finite (the vector
    env's check and copy in one pass)."""
    finite = True
    for i in range(actions.shape[0]):
        for j in range(actions.shape[1]):
            value = np.float64(actions[i, j])
            out[i, first + j] = value
            finite = finite and math.isfinite(value)
    return finite


# -- the drivers -----------------------------------------------------------------------------
# ``window``: the :class:`~hri_games.envs.references.Window`'s tables ``(x_d, x_h, x_d_dot,
# x_h_dot, engaged)`` and per-env ``start``, ``limit``, ``column`` (its docstring says how they
# are read).
@njit(cache=True, error_model="numpy")
def point_step(actions, constants, episodes, physics, window, start, limit, column, paths, noise,
               drift, state, results):  # fmt: skip
    """One control step of ``N`` envs on the point backend with a diagonal model, the four
    stages in lockstep over blocks of :data:`~hri_games.envs.lanes.LANES` envs
    (:func:`~hri_games.envs.lanes.step_block`). ``actions`` ``(N, width)``; ``physics``: the
    backend's records (:func:`~hri_games.envs.backends.point.physics_dtype`); ``noise``,
    ``drift`` ``(N, m)``; writes ``state`` ``(N, size)`` and ``results`` ``(N,)``.

    ``paths`` None: the window's tables hold every env's samples (a grid). Else a live window
    (:meth:`~hri_games.envs.references.References.step_window`): the tables hold one block of
    ``B`` envs, evaluated here from ``paths`` (``(reference, intent, start, release)``,
    :attr:`~hri_games.envs.references.References.path_tables`) before each block steps. (None
    rather than a flag: numba compiles the grid case without the paths, whose eight arrays
    cost the one-env step a microsecond of argument checks.)
    """
    c, N, m = constants[0], episodes.shape[0], noise.shape[1]
    lanes, rows = lanes_scratch(m, c.substeps, c.full)
    if paths is None:  # a grid: no evaluation
        for j0 in range(0, N, LANES):
            step_block(actions, c, episodes, physics, window, start, limit, column, noise,
                       drift, state, results, j0, min(j0 + LANES, N), lanes, rows)  # fmt: skip
        return
    # The window's scratch lives in this branch only: a variable that one branch leaves
    # undefined cost numba's loops a quarter of the vector env's step.
    B = window[0].shape[1]  # envs per window block
    k, at, scratch = np.empty(B, np.int64), np.empty(B, np.int64), block_scratch(B, m)
    for j0 in range(0, N, B):
        j1 = min(j0 + B, N)
        _evaluate_block(paths, episodes, j0, j1, c.substeps, c.physics_dt, window, at, k,
                        scratch)  # fmt: skip
        for k0 in range(j0, j1, LANES):  # env i's samples at column column[i] = i % B
            step_block(actions, c, episodes, physics, window, start, limit, column, noise,
                       drift, state, results, k0, min(k0 + LANES, j1), lanes, rows)  # fmt: skip


@njit(cache=True, error_model="numpy", _nrt=False)
def _evaluate_block(paths, episodes, j0, j1, n, dt, window, rows, k, scratch):
    """The live window of envs ``j0 .. j1`` at their physics indices into the one-block
    ``window`` (env ``j0 + b`` at column ``b``), as the window of every env
    (:meth:`~hri_games.scenarios.ScenarioBatch.window`) computes it. (Without reference
    counting, as :func:`~hri_games.envs.lanes.step_block`: the two dozen arrays it passes on
    were counted per block.)"""
    reference, intent, start, release = paths
    x_d, x_h, x_d_dot, x_h_dot, engaged = window
    for b in range(j1 - j0):
        rows[b], k[b] = j0 + b, episodes[j0 + b].k
    out = (x_d, x_h, x_d_dot[n], x_h_dot[n], engaged[n])
    evaluate_window_block(reference, intent, start, release, rows, k, n, dt, out, 0, j1 - j0,
                          scratch)  # fmt: skip


@njit(cache=True, error_model="numpy")
def commands(actions, constants, episodes, out):
    """Stage 1 for ``N`` envs: ``out`` ``(6, N, m)``, the command fields."""
    c, m = constants[0], out.shape[2]
    command = np.empty((6, m))
    for i in range(episodes.shape[0]):
        command_env(actions, i, c, episodes[i], command)
        out[:, i] = command


@njit(cache=True, error_model="numpy")
def finish(constants, episodes, command, trace, window, start, limit, column, noise, drift, state,
           results):  # fmt: skip
    """Stages 3 and 4 for ``N`` envs after the backend's ``simulate_packed``: ``command``
    ``(6, N, m)`` as :func:`commands` wrote it, ``trace`` ``(n, N, 5, m)`` (position, velocity,
    robot force, human force, sensed force along axis 2); the rest as :func:`point_step`."""
    c, (n, N, _, m) = constants[0], trace.shape
    own, scratch, last = np.empty((6, m)), np.empty((4, n, m)), np.empty((6, m))
    sums = np.empty((5, m, m))
    x_d, x_h = window[0], window[1]
    for i in range(N):
        episode, row, col = episodes[i], min(start[i], limit), column[i]
        own[:] = command[:, i]
        for j in range(n):
            for t in range(4):
                for a in range(m):
                    scratch[t, j, a] = trace[j, i, t, a]
        integrate_env(c, episode, scratch, x_h, x_d, row, col, sums, results[i])
        _end_step(episode, scratch, results[i])
        _last_samples(c, episode, own, scratch, last)
        for a in range(m):  # the backend's sensed force (kuka: the joint-torque estimate)
            last[0, a] = trace[n - 1, i, 4, a]
        state_row(state, i, c, episode, window, row + n, col, last, noise, drift)


@njit(cache=True)
def reset_row(state, i, constants, episodes, window, start, limit, column, noise, drift):
    """The first state row ``state[i]`` of env ``i``'s episode: nothing integrated, no forces
    yet, the arm's point at ``x``; ``noise[i]`` the first sensor noise (0 without noise); the
    window (``n = 0``) holds the current samples of env ``i`` at its first entries."""
    c, episode = constants[0], episodes[i]
    last = np.zeros((6, noise.shape[1]))
    last[0] = noise[i]  # the measured force: the noise alone (added once: not as "noisy")
    last[5] = episode.x
    state_row(state, i, c, episode, window, min(start[0], limit), column[0], last,
              np.zeros_like(noise),
              drift)  # fmt: skip
