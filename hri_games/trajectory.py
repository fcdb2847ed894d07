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

from hri_games._validation import as_matrix, as_vector

__all__ = ["MinimumJerkTrajectory", "PathBatch", "minimum_jerk"]


def minimum_jerk(tau) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``s, ds/dtau, d2s/dtau2`` of the minimum-jerk profile, ``tau`` clipped to [0, 1]."""
    s, ds, dds = _profile(np.asarray(tau, dtype=float), acceleration=True)
    assert dds is not None
    return s, ds, dds


def _profile(tau: np.ndarray, tau_v: np.ndarray | None = None, acceleration: bool = False):
    """``s`` at ``tau``, ``ds/dtau`` at ``tau_v`` (default ``tau``; a window needs the velocity
    of its last sample only) and, if asked, ``d2s/dtau2`` at ``tau``."""
    tau = np.clip(tau, 0.0, 1.0)
    t2 = tau * tau
    s = t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)
    dds = 60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2) if acceleration else None
    if tau_v is not None:
        tau = np.clip(tau_v, 0.0, 1.0)
        t2 = tau * tau
    return s, 30.0 * t2 * (1.0 - 2.0 * tau + t2), dds


class PathBatch:
    """The knots of ``N`` minimum-jerk paths, padded into ``(N, J)`` tables, evaluated together.

    Args:
        num_paths: ``N``; every row starts as the constant path at the origin.
        m: Cartesian axes.

    Row ``i`` is (re)filled by :meth:`set`. Times are time-major ``(T, N)``, so the env axis is
    innermost, where numpy is fast; :meth:`__call__` is the arithmetic of
    :meth:`MinimumJerkTrajectory.__call__`, which is its one-row case.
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

    def __call__(
        self, t: np.ndarray, rows=None, velocity: str = "all", acceleration=False,
        increasing: bool = False,
    ):  # fmt: skip
        """``(pos, vel, acc)`` at times ``t`` ``(T, N)`` of rows ``rows`` (all by default).

        ``pos`` is ``(T, N, m)``; ``vel`` is ``(T, N, m)``, or ``(1, N, m)`` at the last time only
        with ``velocity="last"``; ``acc`` is ``(T, N, m)`` if ``acceleration`` else None.
        ``increasing``: the times increase along the first axis (a window, a grid), so a
        column whose first and last times share a segment lies in it entirely.
        """
        rows = np.arange(len(self.times)) if rows is None else np.asarray(rows)
        times, last = self.times[rows], self.last[rows]
        last_only = velocity == "last"
        if not increasing:
            return self._evaluate(t, rows, _segment(times, t, last), last_only, acceleration)
        # The segment of each time: searchsorted(times, t, side="right") - 1, clipped to the
        # real segments. A control step's window rarely crosses a knot: one segment per row
        # from its first time, and a per-time search only for the rows whose last time lies in
        # another segment.
        seg = _segment(times, t[:1], last)[0]
        across = seg != _segment(times, t[-1:], last)[0]
        out = self._evaluate(t, rows, seg, last_only, acceleration)
        if across.any():
            sub = _segment(times[across], t[:, across], last[across])
            parts = self._evaluate(t[:, across], rows[across], sub, last_only, acceleration)
            for whole, part in zip(out, parts, strict=True):
                if whole is not None:
                    whole[:, across] = part
        return out

    def _evaluate(self, t, rows, seg, last_only: bool, acceleration: bool):
        """The segment polynomial; ``seg`` is ``(N,)`` (one per row) or ``(T, N)``."""
        t0, t1 = self.times[rows, seg], self.times[rows, seg + 1]  # (N,) or (T, N)
        tau = (t - t0) / (t1 - t0)
        p0 = self.points[rows, seg]  # (N, m) or (T, N, m)
        delta = self.points[rows, seg + 1] - p0
        delta_v, duration = delta, t1 - t0
        if last_only and seg.ndim == 2:
            delta_v, duration = delta[-1:], duration[-1:]
        s, ds, dds = _profile(tau, tau[-1:] if last_only else None, acceleration)
        m = p0.shape[-1]
        pos, vel = np.empty((*t.shape, m)), np.empty((*ds.shape, m))
        acc = None if dds is None else np.empty((*t.shape, m))
        for a in range(m):  # per axis: (T, N) arrays, the env axis innermost
            pos[..., a] = p0[..., a] + delta[..., a] * s
            vel[..., a] = delta_v[..., a] * ds / duration
            if acc is not None:
                acc[..., a] = delta[..., a] * dds / duration**2
        return pos, vel, acc


def _segment(times: np.ndarray, t: np.ndarray, last: np.ndarray) -> np.ndarray:
    """Segment indices ``(T, N)`` of times ``t`` ``(T, N)`` in knot rows ``times`` ``(N, J)``."""
    # Column by column: a count over the short knot axis innermost is slow for large N.
    seg = np.less_equal(times[:, 0], t).astype(np.intp)
    for j in range(1, times.shape[1]):
        seg += times[:, j] <= t
    seg -= 1
    return np.clip(seg, 0, last)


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
