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

__all__ = ["MinimumJerkTrajectory", "PathBatch", "minimum_jerk"]


def minimum_jerk(tau) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``s, ds/dtau, d2s/dtau2`` of the minimum-jerk profile, ``tau`` clipped to [0, 1]."""
    tau = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    t2 = tau * tau
    s = t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)
    ds = 30.0 * t2 * (1.0 - 2.0 * tau + t2)
    dds = 60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2)
    return s, ds, dds


@njit(cache=True, error_model="numpy")
def _evaluate(times, points, last, rows, t, velocity_last, pos, vel, acc):
    """The segment polynomials at times ``t`` ``(T, R)`` of knot rows ``rows``: positions
    ``pos`` ``(T, R, m)``, velocities ``vel`` (``(1, R, m)``, the last time only, if
    ``velocity_last``) and accelerations ``acc`` (skipped if it has no rows). The profile is
    :func:`minimum_jerk`'s, written out in the loop (a call per time would cost more than the
    arithmetic); tests hold the two, and the textbook formula, equal."""
    T, R = t.shape
    m = points.shape[2]
    for k in range(R):
        row = rows[k]
        for i in range(T):
            time = t[i, k]
            # searchsorted(times, time, side="right") - 1, clipped to the real segments (the
            # padding is +inf, never <= time)
            seg = -1
            for j in range(times.shape[1]):
                if times[row, j] <= time:
                    seg += 1
            seg = min(max(seg, 0), last[row])
            t0 = times[row, seg]
            duration = times[row, seg + 1] - t0
            tau = min(max((time - t0) / duration, 0.0), 1.0)
            t2 = tau * tau
            s = t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)
            ds = 30.0 * t2 * (1.0 - 2.0 * tau + t2)
            dds = 60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2)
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
        _evaluate(self.times, self.points, self.last, rows, t, last_only, pos, vel, acc)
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
