"""Co-assembly scenarios of Section IV as data: the robot's path and the human's intent.

The robot carries a workpiece P0 -> P1 -> P2 in a horizontal plane (world X, Y in m; the kuka
backend adds the plane's height). In ``case2`` the human takes the end-effector to P1' beyond P1
along X while the robot moves P0 -> P1, holds it there and releases (Fig. 1).

The paper's cost (5) measures tracking against ``x_d``; the human of case 2 wants to be elsewhere,
so a scenario also gives the human's intent ``x_h(t)``: equal to ``x_d(t)`` while the human does
not intervene, and a minimum-jerk path from where the robot should be to the human's target during
the intervention. Coordination (Definition 1) rewards both agents with the human's cost on
``x - x_h``. The human's arm (stiffness, damping, noise) belongs to the human model, not here.

:class:`ScenarioBatch` evaluates the paths of ``N`` scenarios at once (one per env of a batch);
:meth:`Scenario.intent` is its one-scenario case.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from hri_games._validation import as_vector, check_positive_scalar
from hri_games.trajectory import MinimumJerkTrajectory, PathBatch, _evaluate_window

__all__ = [
    "SCENARIOS",
    "Intervention",
    "Scenario",
    "ScenarioBatch",
    "get_scenario",
    "randomize",
]


@dataclass(frozen=True)
class Intervention:
    """The human's correction: reach ``target`` in ``move_time`` from ``start``, release at
    ``release`` (all s, m)."""

    target: tuple[float, float]
    start: float
    move_time: float
    release: float

    def __post_init__(self) -> None:
        as_vector(self.target, "intervention.target", 2)
        check_positive_scalar(self.move_time, "intervention.move_time")
        if not 0.0 <= self.start < self.start + self.move_time <= self.release:
            raise ValueError(
                "intervention needs 0 <= start < start + move_time <= release, got "
                f"start={self.start}, move_time={self.move_time}, release={self.release}"
            )


@dataclass(frozen=True)
class Scenario:
    """A co-assembly episode.

    Args:
        name: label used in tables.
        via_points: ``(k, 2)`` P0, P1, ... in m.
        move_durations: ``(k-1,)`` s per segment (minimum jerk).
        rest_durations: ``(k,)`` s of rest at each via point.
        duration: episode length in s (time limit -> truncation).
        intervention: the human's correction, or None (case 1).
        workspace_low, workspace_high: safety box in m (leaving it terminates).
        force_limit: |interaction force| per axis in N beyond which the episode terminates.
    """

    name: str
    via_points: tuple[tuple[float, float], ...]
    move_durations: tuple[float, ...]
    rest_durations: tuple[float, ...]
    duration: float
    intervention: Intervention | None = None
    workspace_low: tuple[float, float] = (0.15, -0.5)
    workspace_high: tuple[float, float] = (0.8, 0.5)
    force_limit: float = 150.0

    def __post_init__(self) -> None:
        check_positive_scalar(self.duration, "duration")
        check_positive_scalar(self.force_limit, "force_limit")
        low, high = np.asarray(self.workspace_low), np.asarray(self.workspace_high)
        if low.shape != (2,) or high.shape != (2,) or np.any(low >= high):
            raise ValueError(f"workspace_low < workspace_high (2,) needed, got {low}, {high}")
        pts = np.asarray(self.via_points, dtype=float)
        for label, p in [("via point", q) for q in pts] + (
            [("intervention target", np.asarray(self.intervention.target))]
            if self.intervention
            else []
        ):
            if np.any(p <= low) or np.any(p >= high):
                raise ValueError(f"{label} {p} lies outside the workspace [{low}, {high}]")
        _ = self.reference  # validates shapes and timing

    @cached_property
    def reference(self) -> MinimumJerkTrajectory:
        """The robot's prescribed path ``x_d(t)``."""
        return MinimumJerkTrajectory.from_segments(
            self.via_points, self.move_durations, self.rest_durations
        )

    @cached_property
    def intent_path(self) -> MinimumJerkTrajectory | None:
        """The human's virtual path during the intervention (None without one)."""
        iv = self.intervention
        if iv is None:
            return None
        start_point = self.reference(iv.start)[0]
        return MinimumJerkTrajectory(
            np.array([start_point, iv.target]), np.array([iv.start, iv.start + iv.move_time])
        )

    def engaged(self, t) -> np.ndarray:
        """1.0 while the human's hand holds the end-effector, else 0.0."""
        t = np.asarray(t, dtype=float)
        iv = self.intervention
        if iv is None:
            return np.zeros_like(t)
        return ((t >= iv.start) & (t < iv.release)).astype(float)

    def intent(self, t) -> tuple[np.ndarray, np.ndarray]:
        """``(x_h, x_h')``: the human's wanted position, ``x_d`` outside the intervention."""
        t = np.asarray(t, dtype=float)
        if not np.all(np.isfinite(t)):
            raise ValueError("t must be finite")
        _, _, x_h, v_h, _ = self._batch.evaluate(t.reshape(-1, 1))
        if t.ndim == 0:
            return x_h[0, 0], v_h[0, 0]
        return x_h[:, 0], v_h[:, 0]

    @cached_property
    def _batch(self) -> ScenarioBatch:
        batch = ScenarioBatch(1, self.reference.m)
        batch.set(0, self)
        return batch

    def with_changes(self, **changes) -> Scenario:
        """A copy with fields replaced (validated again)."""
        return replace(self, **changes)


class ScenarioBatch:
    """The paths of ``N`` scenarios (one per env): ``x_d``, the intent and the engagement window.

    Args:
        num_envs: ``N``; row ``i`` is filled by :meth:`set`.
        m: Cartesian axes.
    """

    def __init__(self, num_envs: int, m: int) -> None:
        self.reference = PathBatch(num_envs, m)
        self.intent = PathBatch(num_envs, m)
        self.start = np.full(num_envs, np.inf)
        self.release = np.full(num_envs, np.inf)

    def set(self, i: int, scenario: Scenario) -> None:
        """Row ``i`` becomes ``scenario``."""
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
        """``x_d, x_d', x_h, x_h', engaged`` at times ``t`` ``(T, N)``: positions ``(T, N, m)``,
        velocities as :meth:`PathBatch.__call__` gives them, ``engaged`` ``(T, N)``; ``x_h`` is
        the intent where engaged and ``x_d`` elsewhere."""
        rows = np.arange(len(self.start)) if rows is None else np.asarray(rows)
        engaged = ((t >= self.start[rows]) & (t < self.release[rows])).astype(float)
        x_d, v_d, _ = self.reference(t, rows, velocity)
        # The intent differs from x_d only where engaged: evaluate it for those rows only.
        # Without any, x_h is x_d itself (read-only by convention).
        on = engaged > 0
        busy = np.flatnonzero(np.logical_or.reduce(on, axis=0))
        x_h, v_h = x_d, v_d
        on_v = on if velocity == "all" else on[-1:]
        if 2 * busy.size >= len(rows):  # most rows: all of them, without gathers and scatters
            x_i, v_i, _ = self.intent(t, rows, velocity)
            if np.logical_and.reduce(on, axis=None):  # engaged throughout: x_h is the intent
                return x_d, v_d, x_i, v_i, engaged
            x_h = np.where(on[..., None], x_i, x_d)
            v_h = np.where(on_v[..., None], v_i, v_d)
        elif busy.size:
            x_h, v_h = x_d.copy(), v_d.copy()
            x_i, v_i, _ = self.intent(t[:, busy], rows[busy], velocity)
            on_busy = on[:, busy]
            x_h[:, busy] = np.where(on_busy[..., None], x_i, x_d[:, busy])
            on_v = on_busy if velocity == "all" else on_busy[-1:]
            v_h[:, busy] = np.where(on_v[..., None], v_i, v_d[:, busy])
        return x_d, v_d, x_h, v_h, engaged

    def window(self, k: np.ndarray, n: int, dt: float, rows=None, out=None):
        """``x_d, x_h`` ``(n + 1, R, m)`` at the instants ``t = (k + i) dt``, ``i = 0 .. n``, and
        ``x_d', x_h'`` ``(R, m)`` and ``engaged`` ``(R,)`` at the last: :meth:`evaluate` at
        ``(k + arange(n + 1)[:, None]) * dt`` with ``velocity="last"``, its values bit for bit,
        in one compiled pass (no ``(n + 1, R)`` times, no second call for the intent, no
        merges). ``k``: ``(R,)`` integer indices, one per row of ``rows`` (all by default).

        ``out``: the five float64 arrays to write them into (as returned: C-contiguous, those
        shapes), else new ones.
        """
        N = len(self.start)
        if rows is None:
            rows = np.arange(N)
        else:
            rows = np.asarray(rows, dtype=np.intp)
            if rows.ndim != 1 or np.any((rows < 0) | (rows >= N)):
                raise ValueError(f"rows must be indices in [0, {N}), got {rows}")
        k = np.ascontiguousarray(k, dtype=np.int64)
        if k.shape != rows.shape:
            raise ValueError(f"k must have shape {rows.shape} (one per row), got {k.shape}")
        R, m = len(rows), self.reference.points.shape[2]
        shapes = ((n + 1, R, m), (n + 1, R, m), (R, m), (R, m), (R,))
        if out is None:
            out = tuple(np.empty(shape) for shape in shapes)
        elif [a.shape for a in out] != list(shapes) or not all(
            a.dtype == np.float64 and a.flags.c_contiguous for a in out
        ):
            raise ValueError(f"out must be C-contiguous float64 arrays of shapes {shapes}")
        x_d, x_h, v_d, v_h, engaged = out
        _evaluate_window(self.reference.tables, self.intent.tables, self.start, self.release,
                         rows, k, int(n), float(dt), (x_d, x_h, v_d, v_h, engaged))  # fmt: skip
        return x_d, x_h, v_d, v_h, engaged


_P0, _P1, _P2 = (0.40, -0.20), (0.50, 0.0), (0.40, 0.20)
_P1_PRIME = (0.60, 0.0)

CASE1 = Scenario(
    name="case1",
    via_points=(_P0, _P1, _P2),
    move_durations=(4.0, 4.0),
    rest_durations=(1.0, 2.0, 1.0),
    duration=12.0,
)
CASE2 = replace(
    CASE1,
    name="case2",
    intervention=Intervention(target=_P1_PRIME, start=2.0, move_time=2.5, release=7.0),
)
SCENARIOS: dict[str, Scenario] = {"case1": CASE1, "case2": CASE2}


def get_scenario(scenario: str | Scenario) -> Scenario:
    """A scenario by name (``case1``, ``case2``) or the Scenario itself."""
    if isinstance(scenario, Scenario):
        return scenario
    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}; valid names: {sorted(SCENARIOS)}")
    return SCENARIOS[scenario]


def randomize(base: Scenario, rng: np.random.Generator, *, spread: float = 0.05) -> Scenario:
    """A random variant of ``base``: via points jittered by up to ``spread`` m, durations by up
    to 20 %, and (with an intervention) the human's target, start and hold time varied."""
    pts = np.asarray(base.via_points) + rng.uniform(-spread, spread, (len(base.via_points), 2))
    moves = np.asarray(base.move_durations) * rng.uniform(0.8, 1.2, len(base.move_durations))
    rests = np.asarray(base.rest_durations) * rng.uniform(0.8, 1.2, len(base.rest_durations))
    duration = float(moves.sum() + rests.sum())
    iv = base.intervention
    if iv is not None:
        target = np.asarray(iv.target) + rng.uniform(-2 * spread, 2 * spread, 2)
        start = float(rng.uniform(0.5, 1.5) * iv.start)
        move_time = float(rng.uniform(0.8, 1.2) * iv.move_time)
        release = (
            start
            + move_time
            + float(rng.uniform(0.5, 1.5) * (iv.release - iv.start - iv.move_time))
        )
        x, y = map(float, target)
        iv = Intervention((x, y), start, move_time, min(release, duration))
    return replace(
        base,
        name=f"{base.name}_random",
        via_points=tuple((float(p[0]), float(p[1])) for p in pts),
        move_durations=tuple(map(float, moves)),
        rest_durations=tuple(map(float, rests)),
        duration=duration,
        intervention=iv,
    )
