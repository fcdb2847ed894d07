"""The point step's stages in lockstep: each stage runs for a block of envs at once.

:func:`~hri_games.envs.stages.point_step` steps its envs block by block of :data:`LANES`; per
block, :func:`step_block` runs the four stages of :mod:`hri_games.envs.stages` (command,
physics, integration, outputs), each stage for every env of the block before the next stage.
A stage's values live in *lanes*: one flat float64 scratch, per axis :data:`_AXIS_FIELDS` rows
of :data:`LANES` values (a row per quantity, an entry per env), so that a stage's loop runs over
the envs of a block with unit stride and no branch, and LLVM vectorises it (4 doubles a lane with
AVX2). Why lockstep: written env after env, the physics steps of one env are one chain of
dependent multiply-adds (each step starts from the last: some 12 cycles of latency per step
and axis), which the processor cannot overlap with the next env's; across envs they are
independent.

The rows sit a constant multiple of :data:`LANES` apart in one array (module constants, which
numba compiles in), so the compiler can prove that a row's stores do not overlap another row's
loads; separate arrays, or rows a run-time distance apart, would need run-time overlap checks,
and with a few dozen rows it gives up vectorising. For the same reason every quantity the
physics loop reads is a row of the axis's own block (the force limit and the safety flags are
repeated per axis).

Bit for bit: each env's operations are the same IEEE operations in the same order as the
per-env stages' (:mod:`~hri_games.envs.stages` and :mod:`~hri_games.envs.backends.point`
documents them; no fastmath: numba never contracts or reorders without it); vector lanes compute
exactly what scalar code does. Branches on a value (safety limits) become selects. What cannot
vectorise stays scalar: the discretisation's cache check and recomputation (a call), the gather
of each env's reference samples from its row of the window, and the writing of the records and
state rows, whose env-major layout is the callers'.

Every number comes from the functions the per-env stages call too (:mod:`~hri_games.envs.
stage_ops`, and the point backend's :func:`~hri_games.envs.backends.point.physics_sample` and
:func:`~hri_games.envs.backends.point.discretise_axis`): one implementation per stage, in two
forms (the kuka branch's :func:`~hri_games.envs.stages.commands` and
:func:`~hri_games.envs.stages.finish` are the per-env form); tests compare them bit for bit.

Why it pays: with several physics steps a control step the vector physics saves more than the
inputs' copies into the lanes cost; with one physics step (1 kHz) there is little to vectorise,
and the two about cancel (measured by phase: `docs/performance.md`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from hri_games.envs.backends.point import discretise_axis, physics_sample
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

__all__ = ["LANES", "lanes_scratch", "step_block"]

# Envs per block: small enough that a block's lanes and records stay in the L1 cache while its
# stages run. 16 to 32 were fastest (kernel A/B at 1 kHz and on case 2, 16 by a hair at 1 kHz);
# at 64 the lanes alone are 30 kB and 1 kHz took 10% longer. A live window's block of
# WINDOW_BLOCK envs is stepped in blocks of LANES.
LANES = 16

# The rows of an axis's block of lanes: the command (the robot force, K, the arm's point, K_h,
# D_h: PhysicsCommand's fields but the human force, which enters as f0 = f_h + K_h p), the ZOH
# rows (physics_dtype's P, Q, B), the state, the running sums of stage_ops.add_sample (x - x_h,
# x', u, f, x - x_d squared, then u, f), the last sample's forces, the workspace box and force
# limit, the safety flags (1.0: tripped), and the current physics step's reference samples.
(_RF, _K, _PT, _KH, _DH, _F0, _P0, _Q0, _B0, _P1, _Q1, _B1, _X, _V, _S0, _S1, _S2, _S3, _S4,
 _US, _FS, _UL, _FL, _LOW, _HIGH, _LIMIT, _FORCED, _OUTSIDE, _TD, _TH) = range(30)  # fmt: skip
_AXIS_FIELDS = 30
_SAMPLE_TERMS = 5  # full weights: stage_ops.term_samples per physics step (_samples_block)


@njit(cache=True, error_model="numpy")
def lanes_scratch(m, n, full):
    """The scratch of :func:`step_block`: the lanes, and each env's row of the window
    ``(LANES,)`` int64. The lanes are ``m * _AXIS_FIELDS * LANES`` values, then with full
    weights every physics step's samples (:func:`_samples_block`) and the ``(5, m, m)`` sums
    of :func:`~hri_games.envs.stage_ops.full_sums`. (Two arrays: an allocation costs the
    one-env step more than the arithmetic of its env.)"""
    size = m * _AXIS_FIELDS * LANES
    if full:
        size += m * _SAMPLE_TERMS * n * LANES + _SAMPLE_TERMS * m * m
    return np.empty(size), np.empty(LANES, np.int64)


@njit(cache=True, error_model="numpy", _nrt=False)
def step_block(actions, c, episodes, physics, window, start, limit, column, noise, drift, state,
               results, j0, j1, lanes, rows):  # fmt: skip
    """One control step of envs ``j0 .. j1`` (at most :data:`LANES`), stage after stage over
    the block (module docstring); the arguments as :func:`~hri_games.envs.stages.point_step`'s
    (``c``: the constants' record), the scratch from :func:`lanes_scratch`.

    Compiled without numba's reference counting (``_nrt=False``, as numba's own string and
    sort kernels are): every array an inlined stage takes is a new variable to numba, counted
    up and down with atomic operations (40% of the per-env step at 1 kHz, by perf). So nothing
    here allocates: the scratch comes from the caller."""
    n, m, nb = c.substeps, noise.shape[1], j1 - j0
    x_d, x_h = window[0], window[1]
    G = x_d.shape[1]  # the window's columns
    for b in range(nb):
        _load_env(actions, c, episodes, physics, j0 + b, b, lanes)
        # the env's first sample, as a row of the window's (T * G) columns
        rows[b] = min(start[j0 + b], limit) * G + column[j0 + b]
    for a in range(m):
        L, o = lanes, a * _AXIS_FIELDS * LANES
        for j in range(n):
            for b in range(nb):  # the reference samples of physics step j
                sample = (rows[b] + j * G) * m + a
                L[o + _TD * LANES + b] = x_d.flat[sample]
                L[o + _TH * LANES + b] = x_h.flat[sample]
            if c.full:
                _record_samples(L, o, a, j, n, m, nb)
            _physics_lanes(L, o, nb, j == 0)
    for b in range(nb):
        _close_env(c, episodes, physics, window, rows, noise, drift, state, results, j0, b,
                   lanes)  # fmt: skip


@njit(cache=True, inline="always", error_model="numpy")
def _load_env(actions, c, episodes, physics, i, b, L):
    """Env ``i``'s inputs into column ``b`` of the lanes, every axis: its command
    (:func:`~hri_games.envs.stage_ops.command_axis`), its ZOH
    (:func:`~hri_games.envs.backends.point.discretise_axis`: recomputed where the total
    stiffness or the human damping changed), its state (the episode's ``x``, ``v``: the
    physics record's are the same numbers, written with them by :func:`_close_env` and the
    backend's reset) and limits (the sums and flags start with the first physics step:
    :func:`_physics_lanes`). Env after env (scalar): the records are env-major, and each is
    read once. (Per axis, every value is read before the first store: the compiler must assume
    that a store to the lanes may change any record, and would read again what it read
    before.)"""
    m = episodes[i].x.shape[0]
    episode, env = episodes[i], physics[i]
    force_limit, h = episode.force_limit, c.physics_dt
    for a in range(m):
        x, v, low, high = episode.x[a], episode.v[a], episode.low[a], episode.high[a]
        robot_force, K, human, point, K_h, D_h = command_axis(actions, i, c, a, m, x)
        discretise_axis(env, a, K + K_h, D_h, h)
        p0, q0, b0 = env.P[0, a], env.Q[0, a], env.B[0, a]
        p1, q1, b1 = env.P[1, a], env.Q[1, a], env.B[1, a]
        o = a * _AXIS_FIELDS * LANES + b
        L[o + _RF * LANES], L[o + _K * LANES] = robot_force, K
        L[o + _PT * LANES], L[o + _KH * LANES], L[o + _DH * LANES] = point, K_h, D_h
        # axis_map's f0: the human force is f0 - K_h x - D_h x'
        L[o + _F0 * LANES] = human + K_h * point
        L[o + _P0 * LANES], L[o + _Q0 * LANES], L[o + _B0 * LANES] = p0, q0, b0
        L[o + _P1 * LANES], L[o + _Q1 * LANES], L[o + _B1 * LANES] = p1, q1, b1
        L[o + _X * LANES], L[o + _V * LANES] = x, v
        L[o + _LOW * LANES], L[o + _HIGH * LANES], L[o + _LIMIT * LANES] = low, high, force_limit


@njit(cache=True, inline="always", error_model="numpy")
def _physics_lanes(L, o, nb, first):
    """One physics step of axis block ``o`` for the block's envs: per env
    :func:`~hri_games.envs.backends.point.physics_sample` (the forces at the step's start, then
    the exact map) and :func:`~hri_games.envs.stage_ops.add_sample` (the sums), the limits
    checked at the step's end. ``first``: the control step's first physics step, whose sums
    start from :data:`~hri_games.envs.stage_ops.NO_SUMS` (not from stores that would clear
    them) and whose flags are set, not updated."""
    if first:
        for b in range(nb):
            x1, v1, u, f, sums, forced, outside = _sample_lanes(L, o, b, NO_SUMS)
            _store_sums(L, o, b, sums)
            L[o + _FORCED * LANES + b] = 1.0 if forced else 0.0
            L[o + _OUTSIDE * LANES + b] = 1.0 if outside else 0.0
            L[o + _X * LANES + b], L[o + _V * LANES + b] = x1, v1
            L[o + _UL * LANES + b], L[o + _FL * LANES + b] = u, f
        return
    for b in range(nb):
        x1, v1, u, f, sums, forced, outside = _sample_lanes(L, o, b, _sums(L, o, b))
        _store_sums(L, o, b, sums)
        # the flags as selects of loaded values (a load inside a branch would not vectorise)
        L[o + _FORCED * LANES + b] = max(L[o + _FORCED * LANES + b], 1.0 if forced else 0.0)
        L[o + _OUTSIDE * LANES + b] = max(L[o + _OUTSIDE * LANES + b], 1.0 if outside else 0.0)
        L[o + _X * LANES + b], L[o + _V * LANES + b] = x1, v1
        L[o + _UL * LANES + b], L[o + _FL * LANES + b] = u, f


@njit(cache=True, inline="always", error_model="numpy")
def _sample_lanes(L, o, b, sums):
    """Env ``b``'s physics sample on axis block ``o``: the state at the step's end, the forces
    ``u``, ``f`` at its start, the ``sums`` with the sample added, and whether the force or the
    end state breaks a limit."""
    xe, ve, target = L[o + _X * LANES + b], L[o + _V * LANES + b], L[o + _TD * LANES + b]
    u, f, x1, v1 = physics_sample(_axis(L, o, b), xe, ve, target)
    sums = add_sample(sums, term_samples(xe, ve, u, f, L[o + _TH * LANES + b], target))
    forced = abs(f) > L[o + _LIMIT * LANES + b]
    outside = (x1 < L[o + _LOW * LANES + b]) | (x1 > L[o + _HIGH * LANES + b])
    return x1, v1, u, f, sums, forced, outside


@njit(cache=True, inline="always")
def _axis(L, o, b):
    """Env ``b``'s axis constants as :func:`~hri_games.envs.backends.point.axis_map` gives
    them: ``(p0, q0, b0, p1, q1, b1, K, robot force, f0, K_h, D_h)``."""
    return (L[o + _P0 * LANES + b], L[o + _Q0 * LANES + b], L[o + _B0 * LANES + b],
            L[o + _P1 * LANES + b], L[o + _Q1 * LANES + b], L[o + _B1 * LANES + b],
            L[o + _K * LANES + b], L[o + _RF * LANES + b], L[o + _F0 * LANES + b],
            L[o + _KH * LANES + b], L[o + _DH * LANES + b])  # fmt: skip


@njit(cache=True, inline="always")
def _sums(L, o, b):
    """Env ``b``'s running sums on axis block ``o`` (:data:`~hri_games.envs.stage_ops.
    NO_SUMS`' order)."""
    return (L[o + _S0 * LANES + b], L[o + _S1 * LANES + b], L[o + _S2 * LANES + b],
            L[o + _S3 * LANES + b], L[o + _S4 * LANES + b], L[o + _US * LANES + b],
            L[o + _FS * LANES + b])  # fmt: skip


@njit(cache=True, inline="always")
def _store_sums(L, o, b, sums):
    s0, s1, s2, s3, s4, u_sum, f_sum = sums
    L[o + _S0 * LANES + b], L[o + _S1 * LANES + b], L[o + _S2 * LANES + b] = s0, s1, s2
    L[o + _S3 * LANES + b], L[o + _S4 * LANES + b] = s3, s4
    L[o + _US * LANES + b], L[o + _FS * LANES + b] = u_sum, f_sum


@njit(cache=True, inline="always")
def _samples_block(L, m, n):
    """Full weights: the block's samples of every physics step, after the axes' lanes, as
    ``(m, 5, n, LANES)`` (axis, :func:`~hri_games.envs.stage_ops.term_samples`' term, physics
    step, env): env ``b``'s ``[:, :, :, b]`` is the ``samples`` of
    :func:`~hri_games.envs.stage_ops.full_sums`, as the per-env stages record them."""
    first = m * _AXIS_FIELDS * LANES
    return L[first : first + m * _SAMPLE_TERMS * n * LANES].reshape(m, _SAMPLE_TERMS, n, LANES)


@njit(cache=True, inline="always", error_model="numpy")
def _record_samples(L, o, a, j, n, m, nb):
    """Full weights: the samples of physics step ``j`` (before it) of axis ``a`` into
    :func:`_samples_block`, for the products of :func:`~hri_games.envs.stage_ops.full_sums`."""
    samples = _samples_block(L, m, n)
    for b in range(nb):
        xe, ve, target = L[o + _X * LANES + b], L[o + _V * LANES + b], L[o + _TD * LANES + b]
        u, f, _, _ = physics_sample(_axis(L, o, b), xe, ve, target)
        at = term_samples(xe, ve, u, f, L[o + _TH * LANES + b], target)
        for t in range(_SAMPLE_TERMS):
            samples[a, t, j, b] = at[t]


@njit(cache=True, inline="always", error_model="numpy")
def _close_env(c, episodes, physics, window, rows, noise, drift, state, results, j0, b, L):
    """Env ``j0 + b``'s step from the lanes: its mean forces and terms
    (:func:`~hri_games.envs.stage_ops.close_axis`, :func:`~hri_games.envs.stage_ops.full_sums`,
    :func:`~hri_games.envs.stage_ops.weigh_full`), costs, safety code and rewards
    (:func:`~hri_games.envs.stage_ops.close_costs`), its episode and physics state
    (:func:`~hri_games.envs.stage_ops.end_episode`) and its state row
    (:func:`~hri_games.envs.stage_ops.state_axis`), as the per-env stages compute them."""
    i, n, m = j0 + b, c.substeps, noise.shape[1]
    episode, out, env = episodes[i], results[i], physics[i]
    terms = NO_TERMS
    outside = forced = False
    for a in range(m):
        o = a * _AXIS_FIELDS * LANES
        terms = close_axis(c, a, _sums(L, o, b), n, terms, out)
        outside |= L[o + _OUTSIDE * LANES + b] != 0.0
        forced |= L[o + _FORCED * LANES + b] != 0.0
    if c.full:  # the (5, m, m) sums after the samples
        first = m * _AXIS_FIELDS * LANES + m * _SAMPLE_TERMS * n * LANES
        sums = L[first : first + _SAMPLE_TERMS * m * m].reshape(_SAMPLE_TERMS, m, m)
        full_sums(_samples_block(L, m, n)[:, :, :, b], sums)
        terms = weigh_full(c, sums)
    close_costs(c, episode, terms, outside, forced, out)
    # the episode after the step
    for a in range(m):
        o = a * _AXIS_FIELDS * LANES
        x, v = L[o + _X * LANES + b], L[o + _V * LANES + b]
        env.x[a], env.v[a] = x, v
        episode.x[a], episode.v[a] = x, v
    end_episode(episode, n, out)
    # the state row at the window's end instant (the point senses the true force)
    x_d, x_h, x_d_dot, x_h_dot, engaged = window
    end = rows[b] + n * x_d.shape[1]  # the end instant's column of the window's (T * G)
    for a in range(m):
        o, at = a * _AXIS_FIELDS * LANES, end * m + a
        reference = (x_d.flat[at], x_d_dot.flat[at], x_h.flat[at], x_h_dot.flat[at])
        f_last = L[o + _FL * LANES + b]
        point = arm_point(c, episode.x[a], L[o + _PT * LANES + b])
        command = (L[o + _K * LANES + b], L[o + _KH * LANES + b], point)
        state_axis(state, i, c, m, a, episode.x[a], episode.v[a], reference, f_last, f_last,
                   L[o + _UL * LANES + b], command, noise, drift)  # fmt: skip
    state_clock(state, i, c, m, engaged.flat[end], episode)
