"""The arithmetic of the control step's stages, per env and axis: one implementation, two forms.

The stages (:mod:`hri_games.envs.stages`) run in two forms: env after env (the kuka branch's and
a full impedance model's :func:`~hri_games.envs.stages.commands` and
:func:`~hri_games.envs.stages.finish`) and in lockstep over blocks of envs (the compiled point
step, :mod:`hri_games.envs.lanes`). Both call the functions here for every number they compute,
so the two forms agree bit for bit by construction: the per-axis command (:func:`command_axis`),
the cost terms' samples and their sums (:func:`term_samples`, :func:`add_sample`; the physics
sample itself is :func:`~hri_games.envs.backends.point.physics_sample`), the mean forces and
weighted terms (:func:`close_axis`, :func:`weigh_axis`, :func:`full_sums`, :func:`weigh_full`),
the costs, safety code and rewards (:func:`close_costs`), the episode's clock
(:func:`end_episode`) and the state row (:func:`state_axis`, :func:`arm_point`,
:func:`state_clock`). Each is inlined where it is called (a tuple in, a tuple out: the compiler
keeps the values in registers, and vectorises a loop over envs that calls it).
"""

from __future__ import annotations

import math

from numba import njit

__all__ = [
    "NO_SUMS",
    "NO_TERMS",
    "add_sample",
    "arm_point",
    "close_axis",
    "close_costs",
    "command_axis",
    "end_episode",
    "full_sums",
    "state_axis",
    "state_clock",
    "term_samples",
    "weigh_axis",
    "weigh_full",
]

# An axis's running sums (x - x_h, x', u, f, x - x_d squared, then u, f), and the weighted terms
# (robot's four, human's four, in TERMS order) before the first sample and axis.
NO_SUMS = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
NO_TERMS = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@njit(cache=True, inline="always", error_model="numpy")
def command_axis(actions, i, c, a, m, x):
    """Stage 1 for env ``i``, axis ``a`` (at position ``x``): ``(robot force, K, human force,
    arm point, K_h, D_h)``, the :class:`~hri_games.envs.backends.base.PhysicsCommand` fields,
    from the joint action clipped to [-1, 1] then scaled (``c``: the constants' record).
    Columns are ``[robot | human]`` blocks of ``m``: the robot's force or (log) stiffness, then
    the human's force, or arm offset and stiffness; the arm's damping is ``damping_time`` times
    its stiffness. Force mode has no arm: the point is ``x`` and the spring and damper are
    off."""
    robot = _scaled(actions, i, c, a)
    if c.log_stiffness:
        robot = math.exp(robot)
    robot_force, K = (robot, 0.0) if c.robot_force else (0.0, robot)
    if c.human_force:
        return robot_force, K, _scaled(actions, i, c, m + a), x, 0.0, 0.0
    stiffness, offset = _scaled(actions, i, c, 2 * m + a), _scaled(actions, i, c, m + a)
    return robot_force, K, 0.0, x + offset, stiffness, c.damping_time * stiffness


@njit(cache=True, inline="always", error_model="numpy")
def _scaled(actions, i, c, column):
    value = min(max(actions[i, column], -1.0), 1.0)  # the documented clipping
    return value * c.scale[column] + c.offset[column]


@njit(cache=True, inline="always")
def term_samples(xa, va, u, f, human_target, target):
    """The samples of the cost terms at the start of a physics step, axis by axis: ``(x - x_h,
    x', u, f, x - x_d)`` from the position ``xa``, velocity ``va``, the forces ``u``, ``f`` and
    the window's ``x_h``, ``x_d`` there (the order of the sums of :data:`NO_SUMS`)."""
    return xa - human_target, va, u, f, xa - target


@njit(cache=True, inline="always")
def add_sample(sums, samples):
    """An axis's sums after one more physics step's ``samples`` (:func:`term_samples`), in time
    order from :data:`NO_SUMS`."""
    s0, s1, s2, s3, s4, u_sum, f_sum = sums
    eh, va, u, f, er = samples
    return (s0 + eh * eh, s1 + va * va, s2 + u * u, s3 + f * f, s4 + er * er, u_sum + u,
            f_sum + f)  # fmt: skip


@njit(cache=True, inline="always", error_model="numpy")
def close_axis(c, a, sample, n, terms, out):
    """Axis ``a``'s sums (``sample``, :data:`NO_SUMS`' order) after ``n`` physics steps into
    the step: its mean forces into the result record ``out``, and with diagonal weights its
    weighted squares added to ``terms`` (:func:`weigh_axis`), which it returns. (Full weights
    weigh every axis's samples together: :func:`full_sums`, :func:`weigh_full`.)"""
    out.u_mean[a] = sample[5] / n
    out.f_mean[a] = sample[6] / n
    return terms if c.full else weigh_axis(c, a, sample, terms)


@njit(cache=True, inline="always", error_model="numpy")
def weigh_axis(c, a, sample, terms):
    """Diagonal weights: axis ``a``'s weighted squares added to the ``terms`` (axis after axis
    from :data:`NO_TERMS`: the order of a sum over the weights' diagonal). The robot's tracking
    term is on ``x - x_d`` (the fifth sum)."""
    s0, s1, s2, s3, s4, _, _ = sample
    w = c.weights
    r0, r1, r2, r3, h0, h1, h2, h3 = terms
    return (r0 + w[0, 0, a, a] * s4, r1 + w[0, 1, a, a] * s1, r2 + w[0, 2, a, a] * s2,
            r3 + w[0, 3, a, a] * s3, h0 + w[1, 0, a, a] * s0, h1 + w[1, 1, a, a] * s1,
            h2 + w[1, 2, a, a] * s2, h3 + w[1, 3, a, a] * s3)  # fmt: skip


@njit(cache=True, inline="always", error_model="numpy")
def full_sums(samples, sums):
    """Full weights: the ``sums`` ``(5, m, m)`` of the products of one env's ``samples``
    ``(m, 5, n)`` (sample ``t`` of axis ``a`` at physics step ``j``: ``samples[a, t, j]``,
    :func:`term_samples`' order), ``sums[t, a, e] = sum_j samples[a, t, j] samples[e, t, j]``
    from zero in time order (the diagonal: :func:`add_sample`'s squares, the same sums)."""
    m, n = samples.shape[0], samples.shape[2]
    for t in range(5):
        for a in range(m):
            for e in range(m):
                total = 0.0  # a local: stores to sums could alias the samples
                for j in range(n):
                    total += samples[a, t, j] * samples[e, t, j]
                sums[t, a, e] = total


@njit(cache=True, inline="always", error_model="numpy")
def weigh_full(c, sums):
    """Full weights: the eight terms (TERMS order, robot first) from the ``(5, m, m)`` sums of
    the samples' products (``x - x_h``, ``x'``, ``u``, ``f``, ``x - x_d``), each weighted in
    index order from zero; the robot's tracking term on ``x - x_d``."""
    w = c.weights  # (agent, term, sample): robot x - x_d, x', u, f; human x - x_h, x', u, f
    return (_weighted(w, sums, 0, 0, 4), _weighted(w, sums, 0, 1, 1), _weighted(w, sums, 0, 2, 2),
            _weighted(w, sums, 0, 3, 3), _weighted(w, sums, 1, 0, 0), _weighted(w, sums, 1, 1, 1),
            _weighted(w, sums, 1, 2, 2), _weighted(w, sums, 1, 3, 3))  # fmt: skip


@njit(cache=True, inline="always", error_model="numpy")
def _weighted(w, sums, agent, term, sample):
    """One full-weight term: ``sum_ae w[agent, term, a, e] sums[sample, a, e]``, in index
    order from zero."""
    m = sums.shape[1]
    total = 0.0
    for a in range(m):
        for e in range(m):
            total += w[agent, term, a, e] * sums[sample, a, e]
    return total


@njit(cache=True, inline="always", error_model="numpy")
def close_costs(c, episode, terms, outside, forced, out):
    """The end of stage 3 into the result record ``out``: the agents' ``terms`` (TERMS order,
    robot first; in coordination the robot bears the human's), each cost summed from zero in
    that order, the safety code (``outside``: a sample left the workspace box, ``forced``: a
    force exceeded the limit) and the rewards ``-(cost + the penalty on a safety stop)``."""
    r0, r1, r2, r3, h0, h1, h2, h3 = terms
    if not c.general:  # coordination: the robot bears the human's cost
        r0, r1, r2, r3 = h0, h1, h2, h3
    out.terms[0, 0], out.terms[0, 1], out.terms[0, 2], out.terms[0, 3] = r0, r1, r2, r3
    out.terms[1, 0], out.terms[1, 1], out.terms[1, 2], out.terms[1, 3] = h0, h1, h2, h3
    robot_cost, human_cost = 0.0 + r0 + r1 + r2 + r3, 0.0 + h0 + h1 + h2 + h3
    out.cost[0], out.cost[1] = robot_cost, human_cost
    codes = c.codes
    safety = codes[1] if outside else (codes[2] if forced else codes[0])
    out.safety = safety
    stopped = safety != codes[0]
    out.terminated = 1.0 if stopped else 0.0
    # a safety stop costs the agent its penalty on top
    robot_stop, human_stop = (episode.penalty[0], episode.penalty[1]) if stopped else (0.0, 0.0)
    out.reward[0], out.reward[1] = -(robot_cost + robot_stop), -(human_cost + human_stop)


@njit(cache=True, inline="always")
def end_episode(episode, n, out):
    """The episode's clock after a control step of ``n`` physics steps (the caller writes its
    ``x``, ``v``): the physics index, the control steps taken, and ``out.truncated`` (the
    horizon's step truncates)."""
    episode.k += n
    episode.steps += 1
    out.truncated = 1.0 if episode.steps >= episode.horizon else 0.0


@njit(cache=True, inline="always")
def arm_point(c, x, point):
    """The arm's point in a state row after a step: the command's ``point``, or in force mode
    (no arm) the position ``x`` at the row's time."""
    return x if c.human_force else point


@njit(cache=True, inline="always")
def state_axis(state, i, c, m, a, x, v, reference, sensed, f, u, command, noise, drift):
    """Axis ``a``'s entries of env ``i``'s global state row, in the order of
    :mod:`hri_games.envs.spaces`: position ``x``, velocity ``v``; ``reference``: the window's
    ``(x_d, x_d', x_h, x_h')`` at the step's end; the ``sensed`` force (plus the sensor noise),
    the last sample's ``f`` and ``u``; ``command``: the robot stiffness, the arm's stiffness and
    point; the drift."""
    x_d, x_d_dot, x_h, x_h_dot = reference
    base = 7 * m + 1  # the first column after engaged
    state[i, a], state[i, m + a] = x, v
    state[i, 2 * m + a], state[i, 3 * m + a] = x_d, x_d_dot
    state[i, 4 * m + a] = sensed + noise[i, a] if c.noisy else sensed
    state[i, 5 * m + a], state[i, 6 * m + a] = x_h, x_h_dot
    state[i, base + a], state[i, base + m + a] = f, u
    for field in range(3):  # robot stiffness, arm stiffness, arm point
        state[i, base + (2 + field) * m + a] = command[field]
    state[i, base + 5 * m + a] = drift[i, a]


@njit(cache=True, inline="always")
def state_clock(state, i, c, m, engaged, episode):
    """The state row's entries after the axes' (:func:`state_axis`): ``engaged`` at the step's
    end, then the time and the time remaining."""
    base = 7 * m + 1
    state[i, 7 * m] = engaged
    state[i, base + 6 * m] = episode.steps * c.control_dt
    state[i, base + 6 * m + 1] = (episode.horizon - episode.steps) * c.control_dt
