"""Each env's reference samples per control step, on the physics grid ``t = k physics_dt``.

Every env has its own :class:`~hri_games.scenarios.Scenario` (randomised variants differ); the
paths ``x_d(t)``, ``x_h(t)`` and ``engaged(t)`` are evaluated by
:class:`~hri_games.scenarios.ScenarioBatch` (the scalar :meth:`Scenario.intent` is its one-row
case). This module only decides *when* to evaluate them. A control step's window of samples comes

- from a *grid*: every sample of an episode evaluated once (one env, or many envs that share one
  scenario) and cached per scenario, so a reset of an unchanged scenario costs nothing; a window
  is then the grid itself with each env's start row;
- or *live*: evaluated per control step (randomised scenarios in a large vector env, where
  per-env grids would not fit in memory). The compiled point step evaluates a live window itself,
  block by block of :data:`~hri_games.trajectory.WINDOW_BLOCK` envs, into tables of one block
  (:meth:`References.step_window`): the samples are written and read while in the cache, and no
  ``N``-sized table is.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import NamedTuple

import numpy as np

from hri_games.scenarios import Scenario, ScenarioBatch
from hri_games.trajectory import WINDOW_BLOCK

__all__ = ["Grid", "References", "Window"]

# Grids of fixed scenarios kept for later episodes (a 12-s episode at 1 kHz: about 1 MB each).
_CACHED_GRIDS = 4


class Window(NamedTuple):
    """A control step's samples, as tables and per-env indices (no copy of a cached grid): env
    ``i``'s samples come from row ``r = min(start[i], limit)`` of its column ``column[i]``: its
    position sample ``j = 0 .. n`` (physics instant ``k + j``) is ``x_d[r + j, column[i]]`` (and
    ``x_h``), its end instant's velocities and ``engaged`` are ``x_d_dot[r + n, column[i]]``
    (and ``x_h_dot``, ``engaged``).

    Tables are ``(T, G, m)`` (``engaged`` ``(T, G)``): a grid (``G = 1``, ``start`` the envs'
    physics indices ``k``, ``limit`` the last start the grid holds: a finished env reads its last
    samples) or a live window (``T = n + 1``, ``G = N``, ``start = 0``, ``column = i``; only its
    last row of velocities and ``engaged`` is written). The compiled point step's live window
    (:meth:`References.step_window`) is one block: ``G = min(WINDOW_BLOCK, N)``, ``column = i %
    G``, filled block by block inside the step, so only that step reads it (:meth:`desired` and
    :meth:`samples` read the others).
    """

    x_d: np.ndarray
    x_h: np.ndarray
    x_d_dot: np.ndarray
    x_h_dot: np.ndarray
    engaged: np.ndarray
    start: np.ndarray
    limit: int
    column: np.ndarray

    @property
    def tables(self) -> tuple[np.ndarray, ...]:
        """``(x_d, x_h, x_d_dot, x_h_dot, engaged)``."""
        return self[:5]

    def desired(self, n: int) -> np.ndarray:
        """``x_d`` at the starts of the ``n`` physics steps, ``(n, N, m)``: what a backend's
        ``simulate`` takes (a view where the tables allow, else a gather)."""
        if self.x_d.shape[1] == len(self.start) and self.limit == 0:  # live: one column per env
            return self.x_d[:n]
        if len(self.start) == 1:  # one env on a grid
            first = min(int(self.start[0]), self.limit)
            return self.x_d[first : first + n]
        return self.samples(n)[0][:n]

    def samples(self, n: int) -> tuple[np.ndarray, ...]:
        """``x_d``, ``x_h`` ``(n + 1, N, m)``, ``x_d_dot``, ``x_h_dot`` ``(N, m)``, ``engaged``
        ``(N,)``: the window materialised (for callers outside the compiled step)."""
        first = np.minimum(self.start, self.limit)
        rows = first[None, :] + np.arange(n + 1)[:, None]
        column, end = self.column, first + n
        return (self.x_d[rows, column], self.x_h[rows, column], self.x_d_dot[end, column],
                self.x_h_dot[end, column], self.engaged[end, column])  # fmt: skip


class Grid:
    """One scenario's samples at ``k = 0 .. length - 1``, stored ``(length, 1, m)`` and
    ``(length, 1)``: the tables of a grid :class:`Window` (one column, read from each env's start
    row)."""

    def __init__(self, scenario: Scenario, length: int, physics_dt: float) -> None:
        paths = ScenarioBatch(1, scenario.reference.m)
        paths.set(0, scenario)
        t = (np.arange(length) * physics_dt)[:, None]
        self.x_d, self.x_d_dot, self.x_h, self.x_h_dot, self.engaged = paths.evaluate(t)
        self.length = length
        self.users = 0  # envs whose current episode reads this grid


class References:
    """Each env's reference samples per control step (module docstring).

    Args:
        num_envs, m: batch size and axes.
        physics_dt: physics step (s); ``substeps``: physics steps per control step.
    """

    def __init__(self, num_envs: int, m: int, physics_dt: float, substeps: int) -> None:
        self.N, self.m, self.physics_dt, self.substeps = num_envs, m, physics_dt, substeps
        self.paths = ScenarioBatch(num_envs, m)
        self._grids: list[Grid | None] = [None] * num_envs
        # id(scenario) -> (scenario, grid), least recently used first; the scenario is kept so
        # that its id is not reused while the entry lives.
        self._cache: OrderedDict[int, tuple[Scenario, Grid]] = OrderedDict()
        # The live window of every env, rewritten in place by the next one (window()).
        self._buffers: tuple[np.ndarray, ...] | None = None
        self._zeros = np.zeros(num_envs, np.int64)  # a grid's column (its one) for every env
        self._columns = np.arange(num_envs)  # a live window's column per env
        self._block: Window | None = None  # step_window's live window of one block
        self._grid_window: Window | None = None  # step_window's grid window, until a grid changes

    def start(self, i: int, scenario: Scenario, steps: int, grid: bool, cache: bool) -> None:
        """Env ``i`` starts an episode of ``steps`` physics steps of ``scenario``.

        ``grid``: evaluate every sample now (else live, per step); ``cache``: keep the grid for
        later episodes of the same scenario object (fixed scenarios, not random variants).
        """
        self.paths.set(i, scenario)
        old = self._grids[i]
        if old is not None:
            old.users -= 1
        new = None
        if grid:
            entry = self._cache.get(id(scenario))
            if entry is not None and entry[1].length >= steps + 1:
                new = entry[1]
                self._cache.move_to_end(id(scenario))
            else:
                new = Grid(scenario, steps + 1, self.physics_dt)
                if cache:
                    self._cache[id(scenario)] = (scenario, new)
                    if len(self._cache) > _CACHED_GRIDS:
                        self._cache.popitem(last=False)
            new.users += 1
        self._grids[i] = new
        if new is not old:  # the grid window (step_window's) holds until a grid changes
            self._grid_window = None

    def window(self, k: np.ndarray, rows=None, end_only: bool = False) -> Window:
        """Samples at ``k .. k + substeps`` (physics indices ``k`` ``(N,)``) for all envs, or the
        current sample (``end_only``) of ``rows``.

        Lifetime: the arrays are read-only, and a live window of every env (``rows=None``) is
        written into buffers that the next such call overwrites (fresh arrays for every step
        cost more than the evaluation, in page faults): read it before the next ``window``
        call, or copy it.
        """
        n = 0 if end_only else self.substeps
        if rows is not None:
            k = k[rows]
        grids = self._grids if rows is None else [self._grids[i] for i in rows]
        grid = grids[0]
        if grid is None or (len(grids) > 1 and grid.users != self.N):  # not all on one grid
            return self._live(k, n, rows)
        # Finished envs (vector env, about to be reset: their step is discarded) read the last
        # samples of the grid.
        column = self._zeros if len(k) == self.N else np.zeros(len(k), np.int64)
        limit = grid.length - 1 - n
        return Window(grid.x_d, grid.x_h, grid.x_d_dot, grid.x_h_dot, grid.engaged, k, limit,
                      column)  # fmt: skip

    @property
    def grid_window(self) -> Window | None:
        """The grid window :meth:`step_window` returned last, while it holds (None once a grid
        changes, and while the envs are not all on one grid)."""
        return self._grid_window

    def step_window(self, k: np.ndarray) -> tuple[Window, bool]:
        """The window of the compiled point step (:func:`~hri_games.envs.stages.point_step`)
        for every env at physics indices ``k``, and whether it is live: the grid window
        (False), as :meth:`window`, or (True) tables of one block of ``B = min(WINDOW_BLOCK,
        N)`` columns, env ``i`` at column ``i % B`` (``start = 0``), which the step fills from
        :attr:`path_tables` before each block of envs."""
        grid = self._grids[0]
        if grid is not None and (self.N == 1 or grid.users == self.N):  # window()'s test
            # The same window every step of the same grids: the caller's ``k`` is a view that
            # the steps advance (building the window cost the one-env step 0.6 us).
            if self._grid_window is None or self._grid_window.start is not k:
                self._grid_window = self.window(k)
            return self._grid_window, False
        n, B = self.substeps, min(WINDOW_BLOCK, self.N)
        if self._block is None or self._block.x_d.shape[0] != n + 1:
            x_d, x_h, v_d, v_h = (np.empty((n + 1, B, self.m)) for _ in range(4))
            engaged = np.empty((n + 1, B))
            self._block = Window(x_d, x_h, v_d, v_h, engaged, self._zeros, 0, self._columns % B)
        return self._block, True

    @property
    def path_tables(self) -> tuple:
        """``(reference, intent, start, release)``: the paths' knot tables
        (:attr:`~hri_games.trajectory.PathBatch.tables`) and the intervention times, row ``i``
        env ``i``'s, as the compiled window evaluation takes them."""
        paths = self.paths
        return paths.reference.tables, paths.intent.tables, paths.start, paths.release

    def _live(self, k: np.ndarray, n: int, rows) -> Window:
        """The window ``k .. k + n`` evaluated from the paths."""
        R = self.N if rows is None else len(rows)
        if rows is None:  # every env: into the buffers of the last such window
            if self._buffers is None or self._buffers[0].shape[0] != n + 1:
                shapes = ((n + 1, R, self.m),) * 4 + ((n + 1, R),)
                self._buffers = tuple(np.empty(shape) for shape in shapes)
            tables = self._buffers
        else:
            tables = tuple(np.empty(shape) for shape in ((n + 1, R, self.m),) * 4 + ((n + 1, R),))
        x_d, x_h, v_d, v_h, engaged = tables
        self.paths.window(k, n, self.physics_dt, rows, (x_d, x_h, v_d[n], v_h[n], engaged[n]))
        columns = self._columns if rows is None else np.arange(R)
        return Window(x_d, x_h, v_d, v_h, engaged, np.zeros(R, np.int64), 0, columns)
