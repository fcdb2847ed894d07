"""Desired trajectories ``x_d(t)``: via points joined by minimum-jerk segments.

The paper writes the reference as an autonomous system ``x_d' = F(x_d)`` (3); a via-point path is
time-varying, so here ``x_d(t)`` is given explicitly (docs/paper_notes.md, item 8). Rests are
consecutive equal
via points. Each segment is the minimum-jerk polynomial (Flash and Hogan, 1985)::

    x(t) = p0 + (p1 - p0) s(tau),  s = 10 tau^3 - 15 tau^4 + 6 tau^5,  tau = (t - t0) / (t1 - t0)

which starts and ends at rest with zero acceleration, so the path is C^2 across via points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hri_games._validation import as_matrix, as_vector

__all__ = ["MinimumJerkTrajectory", "minimum_jerk"]


def minimum_jerk(tau) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``s, ds/dtau, d2s/dtau2`` of the minimum-jerk profile, ``tau`` clipped to [0, 1]."""
    tau = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    t2 = tau * tau
    s = t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)
    ds = 30.0 * t2 * (1.0 - 2.0 * tau + t2)
    dds = 60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2)
    return s, ds, dds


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
        t_arr = np.atleast_1d(t_arr)
        if len(self.times) == 1:
            pos = np.broadcast_to(self.points[0], (t_arr.size, self.m)).copy()
            zero = np.zeros_like(pos)
            return (pos[0], zero[0], zero[0]) if scalar else (pos, zero, zero.copy())
        seg = np.clip(np.searchsorted(self.times, t_arr, side="right") - 1, 0, len(self.times) - 2)
        t0, t1 = self.times[seg], self.times[seg + 1]
        T = (t1 - t0)[:, None]
        s, ds, dds = minimum_jerk((t_arr - t0) / (t1 - t0))
        delta = self.points[seg + 1] - self.points[seg]
        pos = self.points[seg] + delta * s[:, None]
        vel = delta * ds[:, None] / T
        acc = delta * dds[:, None] / T**2
        if scalar:
            return pos[0], vel[0], acc[0]
        return pos, vel, acc
