"""The compiled stages of one control step, written for one env, and the drivers over ``N`` envs.

A control step of :class:`~hri_games.envs.simulation.Simulation` is four stages per env, their
arithmetic the shared functions of :mod:`hri_games.envs.stage_ops`:

1. command: the joint action in [-1, 1] (clipped) -> the physical command (the scales of
   hri_games/interface.py; :func:`~hri_games.envs.stage_ops.command_axis`);
2. physics: ``substeps`` physics steps with the command held and ``x_d`` sampled per physics step
   (the backend);
3. integration: each agent's cost (5) integrated over the physics steps, the mean forces, the
   safety limits (workspace box, force limit) at every physics sample, and the reward
   ``-(cost + termination penalty on a safety stop)``;
4. outputs: the episode's clock and the global state row (:mod:`hri_games.envs.spaces`), whose
   first entries are the agents' observations.

Two drivers run them for ``N`` envs:

- :func:`point_step`: the point backend with a diagonal model (diagonal ``M_d`` and ``C_d``),
  all four stages in one compiled call, in lockstep over blocks of envs
  (:func:`~hri_games.envs.lanes.step_block`: each stage for a block of envs before the next,
  over per-quantity rows, so that the loops over envs vectorise), stages 2 and 3 fused per
  physics step (each sample summed as it is made). It calls the functions of
  :mod:`~hri_games.envs.stage_ops` and the point backend's
  :func:`~hri_games.envs.backends.point.discretise_axis` and
  :func:`~hri_games.envs.backends.point.physics_sample` directly, none of the per-env stages
  below. Nothing ``N``-sized is written between the stages, and one call per control step
  leaves the shell of a single env (``N = 1``: a block of one) little to do;
- :func:`commands` (stage 1, :func:`command_env` per env), then the backend's
  ``simulate_packed`` (stage 2: the kuka backend, or the point backend with a full ``M_d`` or
  ``C_d`` or without the compiled step, through
  :meth:`~hri_games.envs.backends.point.PointBackend.simulate`), then :func:`finish` (stages 3
  and 4: :func:`integrate_env`, :func:`state_row`), the packed trace in between.
  (:func:`~hri_games.envs.kuka_step.kuka_step` runs the three in one compiled call.)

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
    arm_point,
    close_axis,
    close_costs,
    command_axis,
    end_episode,
    full_sums,
    state_axis,
    state_clock,
    term_samples,
    weigh_full,
)
from hri_games.trajectory import block_scratch, evaluate_window_block

__all__ = [
    "AGENTS",
    "TERMS",
    "commands",
    "constants_dtype",
    "episode_dtype",
    "finish",
    "joint_action",
    "joint_columns",
    "point_step",
    "reset_row",
    "result_column",
    "result_columns",
    "result_dtype",
]

AGENTS = ("robot", "human")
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


_PER_AGENT = ("reward", "cost", "terms")  # the result fields with an agent axis first


def result_column(columns: dict[str, slice], field: str, agent: str | None = None) -> int:
    """The column of ``field`` in a result row read as flat float64 (``columns``:
    :func:`result_columns`): of ``agent``'s entry for ``reward``, ``cost``, a :data:`TERMS` name
    (that agent's term) or ``terms`` (its first term), else the field's first column."""
    name = "terms" if field in TERMS else field
    if name not in columns:
        raise ValueError(f"field must be a result field or a term {TERMS}, got {field!r}")
    start = columns[name].start
    if name not in _PER_AGENT:
        if agent is not None:
            raise ValueError(f"agent must be None for field {field!r} (no agent axis)")
        return start
    if agent not in AGENTS:
        raise ValueError(f"agent must be one of {AGENTS} for field {field!r}, got {agent!r}")
    width = (columns[name].stop - start) // len(AGENTS)
    term = TERMS.index(field) if field in TERMS else 0
    return start + AGENTS.index(agent) * width + term


# -- the stages, for one env -------------------------------------------------------------------
# Each takes the batch's arrays and the env's index ``i`` (no per-env array views: a view costs a
# reference count, more than the arithmetic of an env), the env's records, and small scratch
# arrays: the command ``(6, m)`` (the fields of PhysicsCommand) and the trace ``(4, n, m)``
# (position, velocity, u, f per physics step).
@njit(cache=True, inline="always", error_model="numpy")
def command_env(actions, i, c, episode, out):
    """Env ``i``'s joint action -> the command ``out`` ``(6, m)`` (the fields of
    :func:`~hri_games.envs.stage_ops.command_axis`, axis after axis)."""
    m = out.shape[1]
    for a in range(m):
        fields = command_axis(actions, i, c, a, m, episode.x[a])
        for field in range(6):
            out[field, a] = fields[field]


@njit(cache=True, inline="always", error_model="numpy")
def integrate_env(c, episode, trace, x_h, x_d, row, column, samples, sums, out):
    """Costs, mean forces, safety and rewards of one env's control step into ``out`` (its
    :func:`result_dtype` record) from its physics ``trace`` ``(4, n, m)``; ``episode.x``,
    ``episode.v``: the state the step started from.

    ``x_h``, ``x_d``: the window's tables, sample ``j`` (the start of physics step ``j``) at
    ``[row + j, column, a]``; ``samples`` ``(m, 5, n)``, ``sums`` ``(5, m, m)``: scratch (full
    weights only). Per axis, the samples of each term
    (:func:`~hri_games.envs.stage_ops.term_samples`) are summed over the physics steps in time
    order (:func:`~hri_games.envs.stage_ops.add_sample`), then closed
    (:func:`~hri_games.envs.stage_ops.close_axis`); with full weights the samples' products
    (:func:`~hri_games.envs.stage_ops.full_sums`) are weighed together
    (:func:`~hri_games.envs.stage_ops.weigh_full`);
    :func:`~hri_games.envs.stage_ops.close_costs` finishes. (:mod:`~hri_games.envs.lanes` is
    the same fused with the point physics, in lockstep.)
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
            at = term_samples(xa, va, u, f, x_h[row + j, column, a], x_d[row + j, column, a])
            sample = add_sample(sample, at)
            if c.full:
                for t in range(5):
                    samples[a, t, j] = at[t]
            forced |= abs(f) > force_limit
            xa, va = trace[0, j, a], trace[1, j, a]  # the limits hold at every sample
            outside |= (xa < low) | (xa > high)
        terms = close_axis(c, a, sample, n, terms, out)
    if c.full:
        full_sums(samples, sums)
        terms = weigh_full(c, sums)
    close_costs(c, episode, terms, outside, forced, out)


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
    scratch, last = np.empty((4, n, m)), np.empty((6, m))
    samples, sums = np.empty((m, 5, n)), np.empty((5, m, m))
    x_d, x_h = window[0], window[1]
    for i in range(N):
        episode, row, col = episodes[i], min(start[i], limit), column[i]
        for j in range(n):
            for t in range(4):
                for a in range(m):
                    scratch[t, j, a] = trace[j, i, t, a]
        integrate_env(c, episode, scratch, x_h, x_d, row, col, samples, sums, results[i])
        for a in range(m):  # the episode after the step
            episode.x[a], episode.v[a] = scratch[0, n - 1, a], scratch[1, n - 1, a]
        end_episode(episode, n, results[i])
        for a in range(m):  # state_row's last samples and command
            last[0, a] = trace[n - 1, i, 4, a]  # the backend's sensed force (kuka: the torques')
            last[1, a], last[2, a] = scratch[3, n - 1, a], scratch[2, n - 1, a]  # f, u
            last[3, a], last[4, a] = command[1, i, a], command[4, i, a]
            last[5, a] = arm_point(c, episode.x[a], command[3, i, a])
        state_row(state, i, c, episode, window, row + n, col, last, noise, drift)


@njit(cache=True)
def reset_row(state, constants, episodes, window, start, limit, column, noise, drift):
    """The first state row of an episode, of the one env the arrays hold (the caller passes
    one-row views): nothing integrated, no forces yet, the arm's point at ``x``; ``noise[0]``
    the first sensor noise (0 without noise); the window (``n = 0``) holds the env's current
    samples at its first entries."""
    c, episode = constants[0], episodes[0]
    last = np.zeros((6, noise.shape[1]))
    last[0] = noise[0]  # the measured force: the noise alone (added once: not as "noisy")
    last[5] = episode.x
    state_row(state, 0, c, episode, window, min(start[0], limit), column[0], last,
              np.zeros_like(noise), drift)  # fmt: skip
