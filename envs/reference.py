"""The scenarios' paths for a batch of envs, on the physics grid ``t = k physics_dt``.

Every env has its own :class:`~hri_games.scenarios.Scenario` (randomised variants differ). This
module evaluates the robot's path ``x_d(t)``, the human's intent ``x_h(t)`` and ``engaged(t)`` for
all envs at once with the same arithmetic as :class:`~hri_games.trajectory.MinimumJerkTrajectory`
and :meth:`Scenario.intent`, operation for operation, so a batched value equals the scalar one
bit for bit (tested). Two ways to get a control step's window of samples:

- a *grid*: every sample of an episode precomputed at reset (one env, or many envs that share
  one scenario); a window is then a slice or a gather;
- *live*: evaluated per control step from per-env knot tables (randomised scenarios in a large
  vector env, where per-env grids would not fit in memory).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hri_games.scenarios import Scenario
from hri_games.trajectory import MinimumJerkTrajectory

__all__ = ["Grid", "Knots", "PathTable", "References", "Window"]


@dataclass
class Window:
    """A control step's samples: positions at the ``n + 1`` physics instants ``k .. k + n``
    (``(n + 1, N, m)``) and the end instant's velocities ``(N, m)`` and ``engaged`` ``(N,)``."""

    x_d: np.ndarray
    x_h: np.ndarray
    x_d_dot: np.ndarray
    x_h_dot: np.ndarray
    engaged: np.ndarray


class Knots:
    """Padded knot tables ``(N, J)`` of minimum-jerk paths, one path per row."""

    def __init__(self, num_envs: int, m: int, size: int = 2) -> None:
        self.times = np.full((num_envs, size), np.inf)
        self.points = np.zeros((num_envs, size, m))
        self.last = np.ones(num_envs, dtype=np.intp)  # index of the last segment's start

    def set(self, i: int, path: MinimumJerkTrajectory) -> None:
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

    def __call__(self, t: np.ndarray, rows=None, velocity: str = "all"):
        """``(pos, vel)`` at times ``t`` ``(T, N)`` (time-major) for rows ``rows`` (all by
        default): ``pos`` ``(T, N, m)``, ``vel`` ``(T, N, m)`` or, with ``velocity="last"``,
        ``(1, N, m)`` at the last sample only; as :meth:`MinimumJerkTrajectory.__call__`,
        operation for operation. Time-major keeps the env axis innermost, where numpy is fast."""
        rows = np.arange(len(self.times)) if rows is None else np.asarray(rows)
        times, last = self.times[rows], self.last[rows]
        # searchsorted(times, t, side="right") - 1, clipped to the real segments. A window
        # rarely crosses a knot: one segment per row from its first sample, and a per-sample
        # search only for the rows whose last sample lies in another segment.
        seg = self._segment(times, t[:1], last)[0]
        across = seg != self._segment(times, t[-1:], last)[0]
        last_only = velocity == "last"
        pos, vel = self._evaluate(t, rows, seg, last_only)
        if across.any():
            sub = self._segment(times[across], t[:, across], last[across])
            pos[:, across], vel[:, across] = self._evaluate(
                t[:, across], rows[across], sub, last_only
            )
        return pos, vel

    def _evaluate(self, t: np.ndarray, rows: np.ndarray, seg: np.ndarray, last_only: bool):
        """The segment polynomial; ``seg`` is ``(N,)`` (one per row) or ``(T, N)``."""
        t0, t1 = self.times[rows, seg], self.times[rows, seg + 1]  # (N,) or (T, N)
        tau = (t - t0) / (t1 - t0)
        p0 = self.points[rows, seg]  # (N, m) or (T, N, m)
        delta = self.points[rows, seg + 1] - p0
        delta_v, duration = delta, t1 - t0
        if last_only:  # the velocity at the last sample only: its profile there only
            s, ds = _profile(tau, tau[-1:])
            if seg.ndim == 2:
                delta_v, duration = delta[-1:], duration[-1:]
        else:
            s, ds = _profile(tau, tau)
        m = p0.shape[-1]
        pos, vel = np.empty((*t.shape, m)), np.empty((*ds.shape, m))
        for a in range(m):  # per axis: (T, N) arrays, the env axis innermost
            pos[..., a] = p0[..., a] + delta[..., a] * s
            vel[..., a] = delta_v[..., a] * ds / duration
        return pos, vel

    @staticmethod
    def _segment(times: np.ndarray, t: np.ndarray, last: np.ndarray) -> np.ndarray:
        """Segment indices ``(T, N)`` of times ``t`` ``(T, N)`` in knot rows ``times`` (N, J)."""
        # Column by column: a count over the short knot axis innermost is slow for large N.
        seg = np.less_equal(times[:, 0], t).astype(np.intp)
        for j in range(1, times.shape[1]):
            seg += times[:, j] <= t
        seg -= 1
        return np.clip(seg, 0, last)


def _profile(tau: np.ndarray, tau_v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``s`` at ``tau`` and ``ds/dtau`` at ``tau_v`` (a part of ``tau``): the arithmetic of
    :func:`~hri_games.trajectory.minimum_jerk` operation for operation, without the unused
    acceleration (and, for a window, without the velocities of all but the last sample)."""
    tau = np.clip(tau, 0.0, 1.0)
    t2 = tau * tau
    s = t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)
    if tau_v is not tau:
        tau = np.clip(tau_v, 0.0, 1.0)
        t2 = tau * tau
    return s, 30.0 * t2 * (1.0 - 2.0 * tau + t2)


class PathTable:
    """Per-env scenario paths: knots of ``x_d`` and of the intent, and the engagement window."""

    def __init__(self, num_envs: int, m: int) -> None:
        self.reference = Knots(num_envs, m)
        self.intent = Knots(num_envs, m)
        self.start = np.full(num_envs, np.inf)
        self.release = np.full(num_envs, np.inf)

    def set(self, i: int, scenario: Scenario) -> None:
        self.reference.set(i, scenario.reference)
        iv = scenario.intervention
        if iv is None:
            self.start[i] = self.release[i] = np.inf
            self.intent.set(i, scenario.reference)
        else:
            self.start[i], self.release[i] = iv.start, iv.release
            path = scenario.intent_path
            assert path is not None  # a scenario with an intervention has an intent path
            self.intent.set(i, path)

    def evaluate(self, t: np.ndarray, rows=None, velocity: str = "all"):
        """``x_d, x_d', x_h, x_h', engaged`` at times ``t`` ``(T, N)``, as
        :meth:`Scenario.intent`; positions ``(T, N, m)``, velocities as in
        :meth:`Knots.__call__`, ``engaged`` ``(T, N)``."""
        rows = np.arange(len(self.start)) if rows is None else np.asarray(rows)
        engaged = ((t >= self.start[rows]) & (t < self.release[rows])).astype(float)
        x_d, v_d = self.reference(t, rows, velocity)
        # The intent differs from x_d only where engaged: evaluate it for those rows only.
        # Without any, x_h is x_d itself (windows are read-only).
        on = engaged > 0
        busy = np.flatnonzero(np.logical_or.reduce(on, axis=0))
        x_h, v_h = x_d, v_d
        on_v = on if velocity == "all" else on[-1:]
        if 2 * busy.size >= len(rows):  # most rows: all of them, without gathers and scatters
            x_i, v_i = self.intent(t, rows, velocity)
            if np.logical_and.reduce(on, axis=None):  # engaged throughout: x_h is the intent
                return x_d, v_d, x_i, v_i, engaged
            x_h = np.where(on[..., None], x_i, x_d)
            v_h = np.where(on_v[..., None], v_i, v_d)
        elif busy.size:
            x_h, v_h = x_d.copy(), v_d.copy()
            x_i, v_i = self.intent(t[:, busy], rows[busy], velocity)
            on_busy = on[:, busy]
            x_h[:, busy] = np.where(on_busy[..., None], x_i, x_d[:, busy])
            on_v = on_busy if velocity == "all" else on_busy[-1:]
            v_h[:, busy] = np.where(on_v[..., None], v_i, v_d[:, busy])
        return x_d, v_d, x_h, v_h, engaged

    def window(self, k: np.ndarray, n: int, physics_dt: float, rows=None) -> Window:
        """The window ``k .. k + n`` (physics indices ``k``: ``(N,)``), evaluated live."""
        t = (k + np.arange(n + 1)[:, None]) * physics_dt  # (n + 1, N)
        x_d, v_d, x_h, v_h, engaged = self.evaluate(t, rows, velocity="last")
        return Window(x_d=x_d, x_h=x_h, x_d_dot=v_d[-1], x_h_dot=v_h[-1], engaged=engaged[-1])


class Grid:
    """One scenario's samples at ``k = 0 .. length - 1``, stored ``(length, 1, m)`` (a slice of
    rows is then directly the window of a batch of one) and ``(length, 1)``."""

    def __init__(self, paths: PathTable, row: int, length: int, physics_dt: float) -> None:
        t = (np.arange(length) * physics_dt)[:, None]
        self.x_d, self.x_d_dot, self.x_h, self.x_h_dot, self.engaged = paths.evaluate(t, [row])
        self.length = length
        self.users = 0  # envs whose current episode reads this grid


class References:
    """Each env's reference samples per control step, from a grid when it has one (one env, or
    envs sharing a fixed scenario), else evaluated live from the knot tables.

    Args:
        num_envs, m: batch size and axes.
        physics_dt: physics step (s); ``substeps``: physics steps per control step.
    """

    def __init__(self, num_envs: int, m: int, physics_dt: float, substeps: int) -> None:
        self.N, self.m, self.physics_dt, self.n = num_envs, m, physics_dt, substeps
        self.paths = PathTable(num_envs, m)
        self._grids: list[Grid | None] = [None] * num_envs
        self._cache: dict[int, Grid] = {}  # id(scenario) -> grid, while some env uses it

    def start(self, i: int, scenario: Scenario, steps: int, grid: bool) -> None:
        """Env ``i`` starts an episode of ``steps`` physics steps; ``grid``: precompute them."""
        self.paths.set(i, scenario)
        old = self._grids[i]
        if old is not None:
            old.users -= 1
            if old.users == 0:  # a random variant's grid is never seen again
                self._cache = {key: g for key, g in self._cache.items() if g is not old}
        new = None
        if grid:
            new = self._cache.get(id(scenario))
            if new is None or new.length < steps + 1:
                new = self._cache[id(scenario)] = Grid(self.paths, i, steps + 1, self.physics_dt)
            new.users += 1
        self._grids[i] = new

    def window(self, k: np.ndarray, rows=None, end_only: bool = False) -> Window:
        """Samples at ``k .. k + n`` (physics indices ``k`` ``(N,)``) for all envs, or the
        current sample (``end_only``) of ``rows``."""
        n = 0 if end_only else self.n
        if rows is not None:
            k = k[rows]
        grids = self._grids if rows is None else [self._grids[i] for i in rows]
        grid = grids[0]
        if grid is None or (len(grids) > 1 and grid.users != self.N):
            return self.paths.window(k, n, self.physics_dt, rows)
        if len(grids) == 1:
            return self._slice(grid, int(k[0]), n)
        if k.min() == k.max():  # all envs in lockstep: one slice, repeated
            # Finished envs (vector env, about to be reset: their step is discarded) read the
            # last samples. Repeated, not broadcast: stride-0 operands slow numpy down.
            w = self._slice(grid, min(int(k[0]), grid.length - 1 - n), n)
            N = len(grids)
            return Window(
                np.repeat(w.x_d, N, axis=1),
                np.repeat(w.x_h, N, axis=1),
                np.repeat(w.x_d_dot, N, axis=0),
                np.repeat(w.x_h_dot, N, axis=0),
                np.repeat(w.engaged, N, axis=0),
            )
        sel = np.minimum(k[None, :] + np.arange(n + 1)[:, None], grid.length - 1)
        end = sel[-1]
        return Window(
            np.take(grid.x_d[:, 0], sel, axis=0),
            np.take(grid.x_h[:, 0], sel, axis=0),
            np.take(grid.x_d_dot[:, 0], end, axis=0),
            np.take(grid.x_h_dot[:, 0], end, axis=0),
            np.take(grid.engaged[:, 0], end),
        )

    @staticmethod
    def _slice(grid: Grid, k0: int, n: int) -> Window:
        end = k0 + n
        return Window(
            grid.x_d[k0 : end + 1],
            grid.x_h[k0 : end + 1],
            grid.x_d_dot[end],
            grid.x_h_dot[end],
            grid.engaged[end],
        )
