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

The stages' per-env definitions stay those of :mod:`~hri_games.envs.stages` (the kuka branch's
:func:`~hri_games.envs.stages.commands` and :func:`~hri_games.envs.stages.finish` run them);
tests compare both paths bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hri_games.envs.backends.point import _zoh_2x2

__all__ = ["LANES", "lanes_scratch", "step_block"]

# Envs per block. Small enough that a block's lanes and records stay in the L1 cache while its
# stages run (16 to 32 were fastest, kernel A/B at 1 kHz and on case 2: at 64 the lanes alone
# are 30 kB and 1 kHz took 10% longer); a live window's block of WINDOW_BLOCK envs is stepped
# in blocks of LANES.
LANES = 24

# The rows of an axis's block of lanes: the command (the robot force, K, the arm's point, K_h,
# D_h: PhysicsCommand's fields but the human force, which enters as f0 = f_h + K_h p), the ZOH
# rows (physics_dtype's P, Q, B), the state, the running sums of stages._add_sample (x - x_h,
# x', u, f, x - x_d squared, then u, f), the last sample's forces, the workspace box and force
# limit, the safety flags (1.0: tripped), and the current physics step's reference samples.
(_RF, _K, _PT, _KH, _DH, _F0, _P0, _Q0, _B0, _P1, _Q1, _B1, _X, _V, _S0, _S1, _S2, _S3, _S4,
 _US, _FS, _UL, _FL, _LOW, _HIGH, _LIMIT, _FORCED, _OUTSIDE, _TD, _TH) = range(30)  # fmt: skip
_AXIS_FIELDS = 30
_SAMPLE_TERMS = 5  # full weights: x - x_h, x', u, f, x - x_d per physics step (_close_env)


@njit(cache=True, error_model="numpy")
def lanes_scratch(m, n, full):
    """The scratch of :func:`step_block`: the lanes, and each env's row of the window
    ``(LANES,)`` int64. The lanes are ``m * _AXIS_FIELDS * LANES`` values, then with full
    weights every physics step's samples (:func:`_record_samples`) and the ``(5, m, m)`` sums
    of :func:`_full_terms`. (Two arrays: an allocation costs the one-env step more than the
    arithmetic of its env.)"""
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
    (:func:`~hri_games.envs.stages.command_env`: each action clipped to [-1, 1] then scaled),
    its ZOH (:func:`~hri_games.envs.backends.point.discretise_env`: recomputed where the total
    stiffness or the human damping changed), its state and limits (the sums and flags start
    with the first physics step: :func:`_physics_lanes`). Env after env (scalar): the records
    are env-major, and each is read once. (Per axis, every value is read before the first
    store: the compiler must assume that a store to the lanes may change any record, and would
    read again what it read before.)"""
    m = episodes[i].x.shape[0]
    episode, env = episodes[i], physics[i]
    log_stiffness, robot_mode, human_mode = c.log_stiffness, c.robot_force, c.human_force
    force_limit, damping_time, h = episode.force_limit, c.damping_time, c.physics_dt
    for a in range(m):
        robot = _scaled(actions, i, c, a)
        second = _scaled(actions, i, c, m + a)
        third = second if human_mode else _scaled(actions, i, c, 2 * m + a)
        x, v, low, high = env.x[a], env.v[a], episode.low[a], episode.high[a]
        x0, seen_k, seen_d = episode.x[a], env.seen_k[a], env.seen_d[a]
        if log_stiffness:
            robot = math.exp(robot)
        robot_force, K = (robot, 0.0) if robot_mode else (0.0, robot)
        if human_mode:  # force mode has no arm: the point is x, spring and damper off
            human, point, K_h, D_h = second, x0, 0.0, 0.0
        else:
            human, point, K_h = 0.0, x0 + second, third
            D_h = damping_time * K_h
        stiffness = K + K_h
        if not (stiffness == seen_k and D_h == seen_d):
            env.seen_k[a], env.seen_d[a] = stiffness, D_h
            a11, a12, a21, a22, b1, b2 = _zoh_2x2(env.mass[a], env.damping[a] + D_h, stiffness, h)
            env.P[0, a], env.Q[0, a], env.B[0, a] = a11, a12, b1
            env.P[1, a], env.Q[1, a], env.B[1, a] = a21, a22, b2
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
def _scaled(actions, i, c, column):
    value = min(max(actions[i, column], -1.0), 1.0)  # the documented clipping
    return value * c.scale[column] + c.offset[column]


@njit(cache=True, inline="always", error_model="numpy")
def _physics_lanes(L, o, nb, first):
    """One physics step of axis block ``o`` for the block's envs: per env
    :func:`~hri_games.envs.backends.point.physics_sample` (the forces at the step's start, then
    the exact map), the sums of :func:`~hri_games.envs.stages._add_sample` and the limits
    checked at the step's end, the operations in their order. ``first``: the control step's
    first physics step, whose sums are ``0.0 + sample`` (what adding to the zero sums computes,
    without the stores that would clear them) and whose flags are set, not updated."""
    if first:
        for b in range(nb):
            x1, v1, u, f, e0, e1, e2, e3, e4, forced, outside = _sample_lanes(L, o, b)
            L[o + _S0 * LANES + b], L[o + _S1 * LANES + b] = 0.0 + e0, 0.0 + e1
            L[o + _S2 * LANES + b], L[o + _S3 * LANES + b] = 0.0 + e2, 0.0 + e3
            L[o + _S4 * LANES + b], L[o + _US * LANES + b] = 0.0 + e4, 0.0 + u
            L[o + _FS * LANES + b] = 0.0 + f
            L[o + _FORCED * LANES + b] = 1.0 if forced else 0.0
            L[o + _OUTSIDE * LANES + b] = 1.0 if outside else 0.0
            L[o + _X * LANES + b], L[o + _V * LANES + b] = x1, v1
            L[o + _UL * LANES + b], L[o + _FL * LANES + b] = u, f
        return
    for b in range(nb):
        x1, v1, u, f, e0, e1, e2, e3, e4, forced, outside = _sample_lanes(L, o, b)
        L[o + _S0 * LANES + b] += e0
        L[o + _S1 * LANES + b] += e1
        L[o + _S2 * LANES + b] += e2
        L[o + _S3 * LANES + b] += e3
        L[o + _S4 * LANES + b] += e4
        L[o + _US * LANES + b] += u
        L[o + _FS * LANES + b] += f
        # the flags as selects of loaded values (a load inside a branch would not vectorise)
        L[o + _FORCED * LANES + b] = max(L[o + _FORCED * LANES + b], 1.0 if forced else 0.0)
        L[o + _OUTSIDE * LANES + b] = max(L[o + _OUTSIDE * LANES + b], 1.0 if outside else 0.0)
        L[o + _X * LANES + b], L[o + _V * LANES + b] = x1, v1
        L[o + _UL * LANES + b], L[o + _FL * LANES + b] = u, f


@njit(cache=True, inline="always", error_model="numpy")
def _sample_lanes(L, o, b):
    """Env ``b``'s physics sample on axis block ``o``: the state at the step's end, the forces
    ``u``, ``f`` at its start, the squares the sums add (x - x_h, x', u, f, x - x_d) and whether
    the force or the end state breaks a limit."""
    xe, ve, target = L[o + _X * LANES + b], L[o + _V * LANES + b], L[o + _TD * LANES + b]
    K, robot_force, f0 = L[o + _K * LANES + b], L[o + _RF * LANES + b], L[o + _F0 * LANES + b]
    u = (target - xe) * K + robot_force
    f = f0 - (L[o + _KH * LANES + b] * xe + L[o + _DH * LANES + b] * ve)
    r = K * target + (robot_force + f0)
    x1 = L[o + _P0 * LANES + b] * xe + L[o + _Q0 * LANES + b] * ve + L[o + _B0 * LANES + b] * r
    v1 = L[o + _P1 * LANES + b] * xe + L[o + _Q1 * LANES + b] * ve + L[o + _B1 * LANES + b] * r
    eh, er = xe - L[o + _TH * LANES + b], xe - target
    forced = abs(f) > L[o + _LIMIT * LANES + b]
    outside = (x1 < L[o + _LOW * LANES + b]) | (x1 > L[o + _HIGH * LANES + b])
    return x1, v1, u, f, eh * eh, ve * ve, u * u, f * f, er * er, forced, outside


@njit(cache=True, inline="always", error_model="numpy")
def _record_samples(L, o, a, j, n, m, nb):
    """Full weights: the samples of physics step ``j`` (before it), as
    :func:`~hri_games.envs.stages._samples` gives them, for the cross products: sample ``t``
    of axis ``a`` at ``(a, t, j)`` of the ``(m, 5, n)`` rows after the axes' lanes."""
    first = m * _AXIS_FIELDS * LANES + ((a * _SAMPLE_TERMS) * n + j) * LANES
    for b in range(nb):
        xe, ve, target = L[o + _X * LANES + b], L[o + _V * LANES + b], L[o + _TD * LANES + b]
        K, robot_force, f0 = L[o + _K * LANES + b], L[o + _RF * LANES + b], L[o + _F0 * LANES + b]
        L[first + b] = xe - L[o + _TH * LANES + b]
        L[first + n * LANES + b] = ve
        L[first + 2 * n * LANES + b] = (target - xe) * K + robot_force
        L[first + 3 * n * LANES + b] = f0 - (L[o + _KH * LANES + b] * xe
                                             + L[o + _DH * LANES + b] * ve)  # fmt: skip
        L[first + 4 * n * LANES + b] = xe - target


@njit(cache=True, inline="always", error_model="numpy")
def _close_env(c, episodes, physics, window, rows, noise, drift, state, results, j0, b, L):
    """Env ``j0 + b``'s step from the lanes: its terms, costs, safety code and rewards (as
    :func:`~hri_games.envs.stages._add_axis` and :func:`~hri_games.envs.stages._close_step`),
    its episode and physics state (:func:`~hri_games.envs.stages._end_step`) and its state row
    (:func:`~hri_games.envs.stages.state_row` with :func:`~hri_games.envs.stages._last_samples`'s
    values), in their order of operations."""
    i, n, m = j0 + b, c.substeps, noise.shape[1]
    episode, out, env = episodes[i], results[i], physics[i]
    w = c.weights
    sums = m * _AXIS_FIELDS * LANES + m * _SAMPLE_TERMS * n * LANES  # full weights: (5, m, m)
    r0 = r1 = r2 = r3 = h0 = h1 = h2 = h3 = 0.0
    outside = forced = False
    for a in range(m):
        o = a * _AXIS_FIELDS * LANES
        s0, s1, s2 = L[o + _S0 * LANES + b], L[o + _S1 * LANES + b], L[o + _S2 * LANES + b]
        s3, s4 = L[o + _S3 * LANES + b], L[o + _S4 * LANES + b]
        out.u_mean[a] = L[o + _US * LANES + b] / n
        out.f_mean[a] = L[o + _FS * LANES + b] / n
        outside |= L[o + _OUTSIDE * LANES + b] != 0.0
        forced |= L[o + _FORCED * LANES + b] != 0.0
        if c.full:
            diagonal = sums + a * m + a  # entry (t, a, a) at diagonal + t m m
            L[diagonal], L[diagonal + m * m], L[diagonal + 2 * m * m] = s0, s1, s2
            L[diagonal + 3 * m * m], L[diagonal + 4 * m * m] = s3, s4
        else:  # axis after axis: the order of a sum over the weights' diagonal
            r0, r1, r2, r3 = (r0 + w[0, 0, a, a] * s4, r1 + w[0, 1, a, a] * s1,
                              r2 + w[0, 2, a, a] * s2, r3 + w[0, 3, a, a] * s3)  # fmt: skip
            h0, h1, h2, h3 = (h0 + w[1, 0, a, a] * s0, h1 + w[1, 1, a, a] * s1,
                              h2 + w[1, 2, a, a] * s2, h3 + w[1, 3, a, a] * s3)  # fmt: skip
    if c.full:
        _full_terms(c, L, b, n, m, out)
        if not c.general:  # coordination: the robot bears the human's cost
            for t in range(4):
                out.terms[0, t] = out.terms[1, t]
        r0, r1, r2, r3 = out.terms[0, 0], out.terms[0, 1], out.terms[0, 2], out.terms[0, 3]
        h0, h1, h2, h3 = out.terms[1, 0], out.terms[1, 1], out.terms[1, 2], out.terms[1, 3]
    elif not c.general:
        r0, r1, r2, r3 = h0, h1, h2, h3
    out.terms[0, 0], out.terms[0, 1], out.terms[0, 2], out.terms[0, 3] = r0, r1, r2, r3
    out.terms[1, 0], out.terms[1, 1], out.terms[1, 2], out.terms[1, 3] = h0, h1, h2, h3
    # each cost summed from zero in TERMS order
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
    # the episode after the step
    for a in range(m):
        o = a * _AXIS_FIELDS * LANES
        x, v = L[o + _X * LANES + b], L[o + _V * LANES + b]
        env.x[a], env.v[a] = x, v
        episode.x[a], episode.v[a] = x, v
    episode.k += n
    episode.steps += 1
    out.truncated = 1.0 if episode.steps >= episode.horizon else 0.0
    # the state row, in the order of hri_games.envs.spaces, at the window's end instant
    x_d, x_h, x_d_dot, x_h_dot, engaged = window
    G = x_d.shape[1]
    end = rows[b] + n * G  # the end instant's column of the (T * G) columns
    base = 7 * m + 1  # the first column after engaged
    for a in range(m):
        o = a * _AXIS_FIELDS * LANES
        f_last = L[o + _FL * LANES + b]
        measured = f_last + noise[i, a] if c.noisy else f_last  # the point senses the true f
        state[i, a], state[i, m + a] = episode.x[a], episode.v[a]
        state[i, 2 * m + a] = x_d.flat[end * m + a]
        state[i, 3 * m + a] = x_d_dot.flat[end * m + a]
        state[i, 4 * m + a], state[i, 5 * m + a] = measured, x_h.flat[end * m + a]
        state[i, 6 * m + a] = x_h_dot.flat[end * m + a]
        state[i, base + a], state[i, base + m + a] = f_last, L[o + _UL * LANES + b]
        state[i, base + 2 * m + a] = L[o + _K * LANES + b]  # robot stiffness
        state[i, base + 3 * m + a] = L[o + _KH * LANES + b]  # arm stiffness
        # the arm's point (x in force mode: no arm)
        state[i, base + 4 * m + a] = episode.x[a] if c.human_force else L[o + _PT * LANES + b]
        state[i, base + 5 * m + a] = drift[i, a]
    state[i, 7 * m] = engaged.flat[end]
    state[i, base + 6 * m] = episode.steps * c.control_dt
    state[i, base + 6 * m + 1] = (episode.horizon - episode.steps) * c.control_dt


@njit(cache=True, inline="always", error_model="numpy")
def _full_terms(c, L, b, n, m, out):
    """Full weights: :func:`~hri_games.envs.stages._close_step`'s terms, the cross products
    of env ``b``'s samples (:func:`_record_samples`) summed in time order into the ``(5, m,
    m)`` sums (whose diagonal holds the axes' sums), then weighted in index order."""
    first = m * _AXIS_FIELDS * LANES
    sums = first + m * _SAMPLE_TERMS * n * LANES
    for t in range(5):
        for a in range(m):
            for e in range(m):
                if a != e:
                    L[sums + (t * m + a) * m + e] = 0.0
    for j in range(n):
        for a in range(m):
            for e in range(m):
                if a != e:
                    for t in range(5):
                        sa = L[first + ((a * _SAMPLE_TERMS + t) * n + j) * LANES + b]
                        se = L[first + ((e * _SAMPLE_TERMS + t) * n + j) * LANES + b]
                        L[sums + (t * m + a) * m + e] += sa * se
    for agent in range(2):
        for t in range(4):
            source = 4 if (agent == 0 and t == 0) else t  # the robot tracks x_d
            term = 0.0
            for a in range(m):
                for e in range(m):
                    term += c.weights[agent, t, a, e] * L[sums + (source * m + a) * m + e]
            out.terms[agent, t] = term
