"""Impedance-control baselines: fixed stiffness and a hand-guiding heuristic.

Both command the spring of conventional impedance control (Section IV of Li et al., IROS 2015)::

    M_d x'' + C_d x' = u + f,   u = K (x_d - x) + D (x_d' - x')

``K`` (N/m) per axis; ``D`` (N s/m) is damping on the velocity error *beyond* the model's own
``C_d`` (which the plant always has). With ``D = 0`` this is the paper's comparison "impedance
control" (``M_d x'' + C_d x' + K (x - x_d) = 0`` for ``f = 0``, Section IV), at 300 N/m.

Action modes (hri_games/interface.py):

- ``"stiffness"``: the action is ``stiffness_to_action(K)``; the env renders ``u = K (x_d - x)``
  inside every physics step (exact, whatever ``K``). That action space has no damping channel,
  so ``damping`` must be 0 in this mode.
- ``"force"``: the agent computes ``u`` from the observation and emits ``u / MAX_ROBOT_FORCE``,
  clipped to [-1, 1] per axis: ``|u|`` saturates at ``MAX_ROBOT_FORCE`` (100 N). The spring is
  then fed back at the control rate only (docs/paper_notes.md, "Sampled-data caution"): with the
  paper's model the sampled loop is ``x[k+1] ~ (1 - K dt / C_d) x[k]``, stable only for ``K dt / C_d
  < 2``.

Stiffness is exposed as ``stiffness`` (N/m per axis) for plots and the benchmark's metrics.
"""

from __future__ import annotations

import numpy as np

from hri_games._validation import check_positive_scalar, per_axis
from hri_games.agents.base import Agent
from hri_games.interface import MAX_ROBOT_FORCE, STIFFNESS_RANGE, stiffness_to_action

__all__ = ["FixedImpedance", "HandGuiding", "impedance_force"]

ROBOT_ACTION_MODES = ("stiffness", "force")


def _check_mode(action_mode: str) -> str:
    if action_mode not in ROBOT_ACTION_MODES:
        raise ValueError(f"action_mode must be one of {ROBOT_ACTION_MODES}, got {action_mode!r}")
    return action_mode


def impedance_force(layout, obs: np.ndarray, stiffness, damping) -> np.ndarray:
    """``u = K (x_d - x) + D (x_d' - x')`` (N) for a batch ``(N, 5m)`` of robot observations."""
    fields = layout.split(obs)
    return stiffness * (fields["x_d"] - fields["x"]) + damping * (
        fields["x_d_dot"] - fields["x_dot"]
    )


class _ImpedanceRobot(Agent):
    """Shared plumbing: mode, dt, and the action for a given per-axis stiffness."""

    role = "robot"

    def __init__(self, *, action_mode: str, damping, dt: float, m: int) -> None:
        super().__init__(m=m)
        self.dt = check_positive_scalar(dt, "dt")
        self.action_mode = _check_mode(action_mode)
        self.damping = per_axis(damping, "damping", self.m)
        if self.action_mode == "stiffness" and np.any(self.damping != 0.0):
            raise ValueError(
                f"damping must be 0 with action_mode='stiffness' (got {self.damping}): the "
                "stiffness action space has no damping channel; use action_mode='force'"
            )

    def _check_stiffness(self, value, name: str, low: float = 0.0) -> np.ndarray:
        """A per-axis stiffness (N/m) >= ``low``: at most the stiffness action's top in stiffness
        mode (the action cannot ask for more), unbounded as a force-mode spring."""
        high = STIFFNESS_RANGE[1] if self.action_mode == "stiffness" else np.inf
        return per_axis(value, name, self.m, low=low, high=high)

    def _action(self, obs: np.ndarray, stiffness: np.ndarray) -> np.ndarray:
        if self.action_mode == "stiffness":
            return np.broadcast_to(stiffness_to_action(stiffness), (obs.shape[0], self.m))
        u = impedance_force(self.layout, obs, stiffness, self.damping)
        return np.clip(u / MAX_ROBOT_FORCE, -1.0, 1.0)  # documented saturation at 100 N


class FixedImpedance(_ImpedanceRobot):
    """Constant stiffness ``K`` (and optional extra damping ``D``): conventional impedance control.

    Args:
        stiffness: ``K`` in N/m, scalar or ``(m,)``; within ``STIFFNESS_RANGE`` (0-3000 N/m) in
            stiffness mode, any value >= 0 in force mode.
        damping: ``D`` in N s/m on the velocity error ``x_d' - x'`` beyond ``C_d``; scalar or
            ``(m,)``, >= 0; must be 0 in stiffness mode.
        action_mode: ``"stiffness"`` (rendered in the physics step) or ``"force"`` (sampled,
            ``|u|`` clipped at ``MAX_ROBOT_FORCE``).
        dt: control period in s (unused: the law is static; accepted for uniformity).
        m: number of axes.

    Stateless, so batched observations ``(N, 5m)`` are supported.
    """

    def __init__(
        self,
        *,
        stiffness=300.0,
        damping=0.0,
        action_mode: str = "stiffness",
        dt: float = 1e-3,
        m: int = 2,
    ) -> None:
        super().__init__(action_mode=action_mode, damping=damping, dt=dt, m=m)
        self._stiffness = self._check_stiffness(stiffness, "stiffness", low=STIFFNESS_RANGE[0])

    @property
    def stiffness(self) -> np.ndarray:
        """``K`` in N/m per axis (a copy)."""
        return self._stiffness.copy()

    def _act(self, obs: np.ndarray) -> np.ndarray:
        return self._action(obs, self._stiffness)


class HandGuiding(_ImpedanceRobot):
    """A practical hand-guiding heuristic: go compliant while the human pushes, recover after.

    Per axis, a two-state machine on ``|f_measured|`` (N) with hysteresis:

    - *tracking* -> *guided* as soon as ``|f| >= engage_force``: the stiffness drops at once to
      ``compliant_stiffness`` (yielding immediately is the safe choice);
    - *guided* stays guided while ``|f| > release_force`` (the low threshold, so force noise
      around one threshold does not chatter);
    - *guided* -> *tracking* once ``|f| <= release_force`` has held for ``dwell_time`` s; the
      stiffness then rises back to ``stiffness`` at no more than ``recovery_rate`` N/m per s
      (a rate limit, so the restoring force grows smoothly instead of snapping back).
      A new push during the recovery drops it again.

    The stiffness always lies in ``[compliant_stiffness, stiffness]``. Not part of the paper: a
    rule-based baseline between fixed impedance and the adaptive law (Fig. 3's drop by design).

    Args:
        stiffness: nominal ``K`` in N/m, scalar or ``(m,)``.
        compliant_stiffness: ``K`` while guided, N/m, ``<= stiffness``.
        engage_force: high threshold on ``|f_measured|`` in N.
        release_force: low threshold in N, ``< engage_force``.
        dwell_time: s below ``release_force`` before recovery starts (>= 0).
        recovery_rate: N/m per s, the largest stiffness increase rate during recovery (> 0).
        damping: extra damping in N s/m (force mode only), as :class:`FixedImpedance`.
        action_mode: ``"stiffness"`` or ``"force"``, as :class:`FixedImpedance`.
        dt: control period in s: the time one ``predict`` call advances the state machine.
        m: number of axes.

    Keeps per-episode state, so one observation at a time (``batched = False``); ``reset()`` or an
    SB3 ``episode_start`` flag (as ``evaluate_policy`` passes) starts a new episode.
    """

    batched = False

    def __init__(
        self,
        *,
        stiffness=300.0,
        compliant_stiffness=50.0,
        engage_force=5.0,
        release_force=2.0,
        dwell_time: float = 0.2,
        recovery_rate=1000.0,
        damping=0.0,
        action_mode: str = "stiffness",
        dt: float = 1e-3,
        m: int = 2,
    ) -> None:
        super().__init__(action_mode=action_mode, damping=damping, dt=dt, m=m)
        self.nominal_stiffness = self._check_stiffness(stiffness, "stiffness")
        self.compliant_stiffness = self._check_stiffness(compliant_stiffness, "compliant_stiffness")
        if np.any(self.compliant_stiffness > self.nominal_stiffness):
            raise ValueError(
                f"compliant_stiffness {self.compliant_stiffness} must not exceed stiffness "
                f"{self.nominal_stiffness}"
            )
        self.engage_force = per_axis(engage_force, "engage_force", m)
        self.release_force = per_axis(release_force, "release_force", m)
        if np.any(self.release_force >= self.engage_force):
            raise ValueError(
                f"release_force {self.release_force} must be below engage_force "
                f"{self.engage_force} (hysteresis)"
            )
        self.dwell_time = float(per_axis(dwell_time, "dwell_time", 1)[0])  # s, >= 0
        self.recovery_rate = per_axis(recovery_rate, "recovery_rate", m)
        if np.any(self.recovery_rate <= 0.0):
            raise ValueError(f"recovery_rate must be > 0 N/m/s, got {self.recovery_rate}")
        self.reset()

    @property
    def stiffness(self) -> np.ndarray:
        """Current ``K`` in N/m per axis (a copy)."""
        return self._stiffness.copy()

    @property
    def guided(self) -> np.ndarray:
        """Per axis: True while the human is judged to be guiding (a copy)."""
        return self._guided.copy()

    def reset(self, *, seed: int | None = None) -> None:
        """New episode: nominal stiffness, not guided. The heuristic has no randomness."""
        self._stiffness = self.nominal_stiffness.copy()
        self._guided = np.zeros(self.m, dtype=bool)
        self._quiet_time = np.zeros(self.m)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """As :meth:`Agent.predict`; a true ``episode_start`` resets the state first."""
        if episode_start is not None and np.any(episode_start):
            self.reset()
        return super().predict(observation, state, episode_start, deterministic)

    def _update(self, force: np.ndarray) -> None:
        magnitude = np.abs(force)
        self._guided |= magnitude >= self.engage_force
        quiet = magnitude <= self.release_force
        self._quiet_time = np.where(quiet, self._quiet_time + self.dt, 0.0)
        # Released after ceil(dwell_time / dt) quiet samples; the slack absorbs the rounding of
        # the accumulated dt.
        self._guided &= ~(quiet & (self._quiet_time >= self.dwell_time - 1e-9 * self.dt))
        rise = np.minimum(self._stiffness + self.recovery_rate * self.dt, self.nominal_stiffness)
        self._stiffness = np.where(self._guided, self.compliant_stiffness, rise)

    def _act(self, obs: np.ndarray) -> np.ndarray:
        self._update(self.layout.get(obs[0], "f_measured"))
        return self._action(obs, self._stiffness)


def stiff(*, damping=0.0, action_mode: str = "stiffness", dt: float = 1e-3, m: int = 2):
    """Preset: the paper's comparison, fixed 300 N/m (Section IV, "impedance control")."""
    return FixedImpedance(stiffness=300.0, damping=damping, action_mode=action_mode, dt=dt, m=m)


def compliant(*, damping=0.0, action_mode: str = "stiffness", dt: float = 1e-3, m: int = 2):
    """Preset: a compliant fixed impedance, 50 N/m (easy to move, slow to track)."""
    return FixedImpedance(stiffness=50.0, damping=damping, action_mode=action_mode, dt=dt, m=m)
