"""Desired trajectories ``x_d(t)``: via points joined by minimum-jerk segments.

The paper writes the reference as an autonomous system ``x_d' = F(x_d)`` (3); a via-point path is
time-varying, so here ``x_d(t)`` is given explicitly (docs/paper_notes.md, item 8). Rests are
consecutive equal
via points. Each segment is the minimum-jerk polynomial (Flash and Hogan, 1985)::

    x(t) = p0 + (p1 - p0) s(tau),  s = 10 tau^3 - 15 tau^4 + 6 tau^5,  tau = (t - t0) / (t1 - t0)

which starts and ends at rest with zero acceleration, so the path is C^2 across via points.

One evaluator serves every caller: :class:`PathBatch` holds the knots of ``N`` paths (one per
env of a batch) and evaluates them at ``(T, N)`` times; a :class:`MinimumJerkTrajectory` call is
its one-path case, so a batched value equals the scalar one bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numba import njit

from hri_games._validation import as_matrix, as_vector

__all__ = [
    "WINDOW_BLOCK",
    "MinimumJerkTrajectory",
    "PathBatch",
    "block_scratch",
    "evaluate_window_block",
    "minimum_jerk",
]


def minimum_jerk(tau) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``s, ds/dtau, d2s/dtau2`` of the minimum-jerk profile, ``tau`` clipped to [0, 1]."""
    tau = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    t2 = tau * tau
    s = t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)
    ds = 30.0 * t2 * (1.0 - 2.0 * tau + t2)
    dds = 60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2)
    return s, ds, dds


@njit(cache=True, error_model="numpy", inline="always")
def _segment(times, last, row, time, seg):
    """``searchsorted(times[row], time, side="right") - 1`` clipped to the real segments
    ``[0, last[row]]``, scanning forward from ``seg``, a segment at or before the answer (0
    always is; a later sample of sorted times starts from the previous one's). The knots are
    strictly increasing (the padding is +inf, never <= time), so the first knot past ``time``
    ends the scan."""
    while seg < last[row] and times[row, seg + 1] <= time:
        seg += 1
    return seg


@njit(cache=True, error_model="numpy", inline="always")
def _profile(times, row, seg, time):
    """``s, ds/dtau, d2s/dtau2`` and the duration of segment ``seg`` of row ``row`` at ``time``:
    :func:`minimum_jerk`'s profile written out (a numpy call per time would cost more than the
    arithmetic); tests hold the two, and the textbook formula, equal."""
    t0 = times[row, seg]
    duration = times[row, seg + 1] - t0
    tau = min(max((time - t0) / duration, 0.0), 1.0)
    t2 = tau * tau
    s = t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)
    ds = 30.0 * t2 * (1.0 - 2.0 * tau + t2)
    dds = 60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2)
    return s, ds, dds, duration


@njit(cache=True, error_model="numpy")
def _evaluate(times, points, last, rows, t, velocity_last, pos, vel, acc):
    """The segment polynomials at times ``t`` ``(T, R)`` of knot rows ``rows``: positions
    ``pos`` ``(T, R, m)``, velocities ``vel`` (``(1, R, m)``, the last time only, if
    ``velocity_last``) and accelerations ``acc`` (skipped if it has no rows)."""
    T, R = t.shape
    m = points.shape[2]
    for k in range(R):
        row = rows[k]
        seg, previous = 0, -np.inf
        for i in range(T):
            time = t[i, k]
            if not time >= previous:  # unsorted (or NaN): scan from the first segment again
                seg = 0
            seg = _segment(times, last, row, time, seg)
            previous = time
            s, ds, dds, duration = _profile(times, row, seg, time)
            for a in range(m):
                p0 = points[row, seg, a]
                delta = points[row, seg + 1, a] - p0
                pos[i, k, a] = p0 + delta * s
                if not velocity_last:
                    vel[i, k, a] = delta * ds / duration
                elif i == T - 1:
                    vel[0, k, a] = delta * ds / duration
                if acc.shape[0]:
                    acc[i, k, a] = delta * dds / (duration * duration)


@njit(cache=True, error_model="numpy", inline="always")
def _knot_after(times, last, row, seg):
    """The knot that ends segment ``seg`` of row ``row``: the first time at which
    :func:`_segment` moves on (+inf on the last segment, which extends past its end)."""
    return times[row, seg + 1] if seg < last[row] else np.inf


@njit(cache=True, error_model="numpy", inline="always")
def _velocity(points, row, seg, ds, duration, vel, j):
    """``vel[j] = (p1 - p0) ds / duration`` on segment ``seg`` of row ``row``."""
    for a in range(points.shape[2]):
        p0 = points[row, seg, a]
        vel[j, a] = (points[row, seg + 1, a] - p0) * ds / duration


@njit(cache=True, error_model="numpy")
def _row_positions(times, points, last, row, k, n, dt, on, start, release, pos, j):
    """``pos[i, j]`` at ``t = (k + i) dt`` for the ``i = 0 .. n`` with ``on`` false or
    ``start <= t < release``, one time after the other (any number of knots crossed); returns
    the last instant's segment. ``pos[i, j] = p0 + (p1 - p0) s`` as in :func:`_evaluate`."""
    seg, knot = 0, -np.inf  # the first time scans from the first segment
    for i in range(n + 1):
        time = (k + i) * dt
        if on and not (time >= start and time < release):
            continue
        if knot <= time:
            seg = _segment(times, last, row, time, seg)
            knot = _knot_after(times, last, row, seg)
        s = _profile(times, row, seg, time)[0]
        for a in range(points.shape[2]):
            p0 = points[row, seg, a]
            pos[i, j, a] = p0 + (points[row, seg + 1, a] - p0) * s
    return seg


@njit(cache=True, error_model="numpy", inline="always")
def _block_constants(times, points, last, row, t_first, t_last, b, t0, duration, p0, delta):
    """Segment constants of row ``row`` at ``t_first`` into column ``b`` of the scratch rows
    ``t0``, ``duration`` ``(B,)``, ``p0``, ``delta`` ``(m, B)``; returns whether the segment
    changes by ``t_last`` (the window crosses a knot)."""
    seg = _segment(times, last, row, t_first, 0)
    t0[b] = times[row, seg]
    duration[b] = times[row, seg + 1] - t0[b]
    for a in range(points.shape[2]):
        p0[a, b] = points[row, seg, a]
        delta[a, b] = points[row, seg + 1, a] - p0[a, b]
    return _knot_after(times, last, row, seg) <= t_last


@njit(cache=True, error_model="numpy")
def block_scratch(B, m):
    """:func:`_block`'s scratch for ``B`` rows: ``(B,)`` rows ``t0, duration, s`` of each
    path, ``t_on, t_off, engaged``, int64 ``k``; ``(m, B)`` ``p0, delta`` of each path; the
    bool ``(B,)`` mask of the rows whose window crosses a knot. Separate arrays, not views of
    one: the compiler then knows that they do not overlap and vectorises the loops over rows."""
    rows = (np.empty(B), np.empty(B), np.empty(B), np.empty(B), np.empty(B), np.empty(B),
            np.empty(B), np.empty(B), np.empty(B), np.empty(B, np.int64))  # fmt: skip
    axes = (np.empty((m, B)), np.empty((m, B)), np.empty((m, B)), np.empty((m, B)))
    return rows, axes, np.empty(B, np.bool_)


@njit(cache=True, error_model="numpy", _nrt=False)
def _block(base, override, start, release, rows, k, n, dt, out, j0, j1, scratch):
    """:func:`_evaluate_window` for rows ``j0 .. j1``, right for those whose window crosses
    no knot of either path (one segment per path throughout; the others are redone one by
    one): per instant the profiles of all rows in one loop (it vectorises), then the axes.
    Every output element is written once, in order. Writes which rows cross a knot into the
    scratch's mask (its first ``j1 - j0`` entries). ``scratch``: :func:`block_scratch`,
    ``B >= j1 - j0``. (Compiled without reference counting: :func:`evaluate_window_block`.)"""
    pos, pos_over, vel, vel_over, on = out
    times, points, last = base
    times_o, points_o, last_o = override
    nb, m = j1 - j0, points.shape[2]
    t0, duration, s, t0_o, duration_o, s_o, t_on, t_off, engaged, kb = scratch[0]
    p0, delta, p0_o, delta_o = scratch[1]
    crossing = scratch[2]
    for b in range(nb):
        j = j0 + b
        row, t_first, t_last = rows[j], k[j] * dt, (k[j] + n) * dt
        crossing[b] = _block_constants(times, points, last, row, t_first, t_last, b, t0,
                                       duration, p0, delta)  # fmt: skip
        crossing[b] |= _block_constants(times_o, points_o, last_o, row, t_first, t_last, b,
                                        t0_o, duration_o, p0_o, delta_o)  # fmt: skip
        kb[b], t_on[b], t_off[b] = k[j], start[row], release[row]
    for i in range(n + 1):
        # _profile's s, written out so that the loop vectorises
        for b in range(nb):
            time = (kb[b] + i) * dt
            tau = min(max((time - t0[b]) / duration[b], 0.0), 1.0)
            t2 = tau * tau
            s[b] = t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)
            tau_o = min(max((time - t0_o[b]) / duration_o[b], 0.0), 1.0)
            t2_o = tau_o * tau_o
            s_o[b] = t2_o * tau_o * (10.0 - 15.0 * tau_o + 6.0 * t2_o)
            engaged[b] = (time >= t_on[b]) & (time < t_off[b])
        for a in range(m):  # axis-major: measured faster than row-major
            for b in range(nb):
                x = p0[a, b] + delta[a, b] * s[b]
                pos[i, j0 + b, a] = x
                pos_over[i, j0 + b, a] = p0_o[a, b] + delta_o[a, b] * s_o[b] if engaged[b] else x
    ds, ds_o = s, s_o  # _profile's ds at the last instant
    for b in range(nb):
        time = (kb[b] + n) * dt
        tau = min(max((time - t0[b]) / duration[b], 0.0), 1.0)
        t2 = tau * tau
        ds[b] = 30.0 * t2 * (1.0 - 2.0 * tau + t2)
        tau_o = min(max((time - t0_o[b]) / duration_o[b], 0.0), 1.0)
        t2_o = tau_o * tau_o
        ds_o[b] = 30.0 * t2_o * (1.0 - 2.0 * tau_o + t2_o)
    for a in range(m):
        for b in range(nb):
            v = delta[a, b] * ds[b] / duration[b]
            vel[j0 + b, a] = v
            vel_over[j0 + b, a] = delta_o[a, b] * ds_o[b] / duration_o[b] if engaged[b] else v
    for b in range(nb):
        on[j0 + b] = engaged[b]


@njit(cache=True, error_model="numpy")
def _row(base, override, start, release, row, k, n, dt, out, j):
    """:func:`_evaluate_window` for the one row ``j``, one instant after the other (any
    number of knots crossed)."""
    pos, pos_over, vel, vel_over, on = out
    m = pos.shape[2]
    t_last = (k + n) * dt
    seg = _row_positions(*base, row, k, n, dt, False, 0.0, 0.0, pos, j)
    for i in range(n + 1):
        for a in range(m):
            pos_over[i, j, a] = pos[i, j, a]
    _, ds, _, duration = _profile(base[0], row, seg, t_last)
    _velocity(base[1], row, seg, ds, duration, vel, j)
    seg = _row_positions(*override, row, k, n, dt, True, start[row], release[row], pos_over, j)
    engaged = t_last >= start[row] and t_last < release[row]
    if engaged:
        _, ds, _, duration = _profile(override[0], row, seg, t_last)
        _velocity(override[1], row, seg, ds, duration, vel_over, j)
    else:
        for a in range(m):
            vel_over[j, a] = vel[j, a]
    on[j] = 1.0 if engaged else 0.0


# Rows per block of a window evaluation: the block's scratch stays in the L1 cache.
WINDOW_BLOCK = 64


@njit(cache=True, error_model="numpy", _nrt=False)
def evaluate_window_block(base, override, start, release, rows, k, n, dt, out, j0, j1, scratch):
    """:func:`_evaluate_window` for its rows ``j0 .. j1`` (at most :data:`WINDOW_BLOCK`):
    :func:`_block`, then :func:`_row` for the rows whose window crosses a knot. ``scratch``:
    :func:`block_scratch` of ``WINDOW_BLOCK`` rows. The compiled point step calls it block by
    block into tables of one block (:mod:`hri_games.envs.stages`).

    It and :func:`_block` are compiled without numba's reference counting (``_nrt=False``, as
    numba's own string and sort kernels are; they allocate nothing): the dozens of arrays
    passed down per block, and per row to :func:`_block`'s inlined helpers, were counted up
    and down with atomic operations, 6% of the vector env's compiled step (perf)."""
    _block(base, override, start, release, rows, k, n, dt, out, j0, j1, scratch)
    crossing = scratch[2]
    for b in range(j1 - j0):
        if crossing[b]:
            _row(base, override, start, release, rows[j0 + b], k[j0 + b], n, dt, out, j0 + b)


@njit(cache=True, error_model="numpy")
def _evaluate_window(base, override, start, release, rows, k, n, dt, out):
    """Two path batches on the physics grid ``t = (k + i) dt``, ``i = 0 .. n``, for knot rows
    ``rows`` (``k`` ``(R,)``, one per row), into ``out = (pos, pos_over, vel, vel_over, on)``:
    ``pos`` ``(n + 1, R, m)`` of ``base``; ``pos_over``, the same except that ``override``
    replaces ``base`` on ``start <= t < release``; ``vel``, ``vel_over`` ``(R, m)`` and ``on``
    ``(R,)`` (1.0 or 0.0) at the last instant only. ``base`` and ``override`` are
    ``(times, points, last)``.

    The times ``(k + i) dt`` are those of numpy's ``(k + arange(n + 1)) * dt`` (the same int64
    sum, converted, times ``dt``) and increase with ``i``, so a path's segment only changes
    where a time reaches the knot after it; a 10-ms window rarely does. By blocks of rows
    (:func:`evaluate_window_block`: :func:`_block`, then again one by one the rows whose window
    crosses a knot, :func:`_row`). The arithmetic is :func:`_evaluate`'s, operation for
    operation: the values are its, bit for bit, whatever the blocks.
    """
    R, m = rows.shape[0], base[1].shape[2]
    B = WINDOW_BLOCK
    scratch = block_scratch(B, m)
    for j0 in range(0, R, B):
        evaluate_window_block(base, override, start, release, rows, k, n, dt, out, j0,
                              min(j0 + B, R), scratch)  # fmt: skip


class PathBatch:
    """The knots of ``N`` minimum-jerk paths, padded into ``(N, J)`` tables, evaluated together.

    Args:
        num_paths: ``N``; every row starts as the constant path at the origin.
        m: Cartesian axes.

    Row ``i`` is (re)filled by :meth:`set`. Times are time-major ``(T, N)``. :meth:`__call__` is
    one compiled loop over rows and times; :meth:`MinimumJerkTrajectory.__call__` is its one-row
    case.
    """

    def __init__(self, num_paths: int, m: int) -> None:
        self.times = np.full((num_paths, 2), np.inf)
        self.times[:, 0] = 0.0
        self.points = np.zeros((num_paths, 2, m))
        self.last = np.zeros(num_paths, dtype=np.intp)  # index of the last segment's start

    @classmethod
    def of(cls, path: MinimumJerkTrajectory) -> PathBatch:
        """A batch of the one path ``path``."""
        batch = cls(1, path.m)
        batch.set(0, path)
        return batch

    def set(self, i: int, path: MinimumJerkTrajectory) -> None:
        """Row ``i`` becomes ``path``."""
        times, points = path.times, path.points
        if len(times) == 1:  # a constant path: one segment that never moves
            times, points = np.array([times[0], times[0] + 1.0]), np.repeat(points, 2, axis=0)
        J = len(times)
        if self.times.shape[1] < J:
            pad = J - self.times.shape[1]
            self.times = np.pad(self.times, ((0, 0), (0, pad)), constant_values=np.inf)
            self.points = np.pad(self.points, ((0, 0), (0, pad), (0, 0)))
        self.times[i] = np.inf
        self.times[i, :J] = times
        self.points[i] = points[-1]
        self.points[i, :J] = points
        self.last[i] = J - 2

    @property
    def tables(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(times, points, last)``: the padded knot tables, as the compiled loops take them."""
        return self.times, self.points, self.last

    def __call__(self, t: np.ndarray, rows=None, velocity: str = "all", acceleration=False):
        """``(pos, vel, acc)`` at times ``t`` ``(T, N)`` of rows ``rows`` (all by default).

        ``pos`` is ``(T, N, m)``; ``vel`` is ``(T, N, m)``, or ``(1, N, m)`` at the last time only
        with ``velocity="last"``; ``acc`` is ``(T, N, m)`` if ``acceleration`` else None.
        """
        N = len(self.times)
        rows = np.arange(N) if rows is None else np.asarray(rows, dtype=np.intp)
        t = np.ascontiguousarray(t, dtype=float)
        if rows.ndim != 1 or np.any((rows < 0) | (rows >= N)):
            raise ValueError(f"rows must be indices in [0, {N}), got {rows}")
        if t.ndim != 2 or t.shape[1] != len(rows):
            raise ValueError(
                f"t must have shape (T, {len(rows)}) (one column per row), got {t.shape}"
            )
        T, R, m = t.shape[0], t.shape[1], self.points.shape[2]
        last_only = velocity == "last"
        pos, vel = np.empty((T, R, m)), np.empty((1 if last_only else T, R, m))
        acc = np.empty((T if acceleration else 0, R, m))
        _evaluate(*self.tables, rows, t, last_only, pos, vel, acc)
        return pos, vel, (acc if acceleration else None)


@dataclass(frozen=True)
class MinimumJerkTrajectory:
    """Piecewise minimum-jerk path through ``points`` reached at ``times``.

    Args:
        points: ``(k, m)`` via points in m; two equal consecutive points make a rest.
        times: ``(k,)`` strictly increasing times in s at which each point is reached. Before
            ``times[0]`` the path rests at ``points[0]``; after ``times[-1]`` at ``points[-1]``.
    """

    points: np.ndarray
    times: np.ndarray

    def __post_init__(self) -> None:
        points = as_matrix(self.points, "points")
        times = as_vector(self.times, "times")
        if points.shape[0] != times.shape[0]:
            raise ValueError(
                f"points and times must have the same length, got {points.shape[0]} points "
                f"and {times.shape[0]} times"
            )
        if points.shape[0] < 1:
            raise ValueError("points must hold at least one via point")
        if np.any(np.diff(times) <= 0.0):
            raise ValueError(f"times must be strictly increasing, got {times}")
        for arr in (points, times):
            arr.setflags(write=False)
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "times", times)

    @classmethod
    def from_segments(
        cls, points, move_durations, rest_durations=None, start_time: float = 0.0
    ) -> MinimumJerkTrajectory:
        """Build from ``k`` points, ``k-1`` move durations and ``k`` rests (s) at each point."""
        points = as_matrix(points, "points")
        moves = as_vector(move_durations, "move_durations", points.shape[0] - 1)
        rests = (
            np.zeros(points.shape[0])
            if rest_durations is None
            else as_vector(rest_durations, "rest_durations", points.shape[0])
        )
        if np.any(moves <= 0.0) or np.any(rests < 0.0):
            raise ValueError("move_durations must be > 0 and rest_durations >= 0")
        via, times, t = [], [], float(start_time)
        for i, p in enumerate(points):
            via.append(p)
            times.append(t)
            if rests[i] > 0.0:
                t += rests[i]
                via.append(p)
                times.append(t)
            if i < len(moves):
                t += moves[i]
        return cls(np.array(via), np.array(times))

    @property
    def m(self) -> int:
        """Number of Cartesian axes."""
        return self.points.shape[1]

    @property
    def duration(self) -> float:
        """Time at which the last via point is reached (s)."""
        return float(self.times[-1])

    def __call__(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x_d, x_d', x_d'')`` at time(s) ``t``: shapes ``(m,)`` or ``(T, m)`` for ``(T,)``."""
        t_arr = np.asarray(t, dtype=float)
        if not np.all(np.isfinite(t_arr)):
            raise ValueError("t must be finite")
        scalar = t_arr.ndim == 0
        times = np.atleast_1d(t_arr).reshape(-1, 1)  # (T, 1): a batch of this one path
        pos, vel, acc = self._batch(times, acceleration=True)
        assert acc is not None
        pos, vel, acc = pos[:, 0], vel[:, 0], acc[:, 0]
        if scalar:
            return pos[0], vel[0], acc[0]
        return pos, vel, acc

    @cached_property
    def _batch(self) -> PathBatch:
        return PathBatch.of(self)
