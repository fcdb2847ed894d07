"""The documented observation layout and action scales shared by envs and agents.

Agents see only observations and these documented conventions, never env internals, so a
controller can run without a simulator (feed it observations) and every backend speaks the same
language. All slices index the last axis, so they work on single ``(n,)`` and batched ``(N, n)``
observations alike.

Observation of the robot, ``(5m,)`` float32 (m = 2 in the plane):

====  ==============  =====================================  ======
slot  name            meaning                                unit
====  ==============  =====================================  ======
0     ``x``           end-effector position                  m
1     ``x_dot``       end-effector velocity                  m/s
2     ``x_d``         robot's desired position (prescribed)  m
3     ``x_d_dot``     desired velocity                       m/s
4     ``f_measured``  measured interaction force (noisy)     N
====  ==============  =====================================  ======

The human additionally sees its own intent: ``x_h`` (m), ``x_h_dot`` (m/s), the position it wants
the end-effector at (equal to ``x_d`` while it does not intervene), and ``engaged`` (1 while its
hand holds the end-effector, else 0), ``(7m + 1,)`` in all.

Actions are ``Box(-1, 1)`` float32; out-of-range values are clipped (documented). Scales:

- robot ``force``: ``u = MAX_ROBOT_FORCE * a`` (N).
- robot ``log_stiffness``: as ``stiffness`` with ``K = K_min (K_max / K_min)^((a + 1)/2)`` over
  ``LOG_STIFFNESS_RANGE`` (N/m): a scale on which learners explore stiffness ratios.
- robot ``stiffness``: per axis ``K = K_min + (a + 1)/2 (K_max - K_min)`` over ``STIFFNESS_RANGE``
  (N/m), rendered inside the physics step as ``u = K (x_d - x)``, the variable stiffness of (42).
- human ``force``: ``f = MAX_HUMAN_FORCE * a`` (N).
- human ``impedance``: ``a = [offset (m), stiffness (m)]``; a spring-damper arm pulls towards the
  virtual point ``p = x + HUMAN_OFFSET_SCALE * offset`` (fixed over the control step) with
  per-axis stiffness ``K_h`` over ``HUMAN_STIFFNESS_RANGE`` and damping
  ``D_h = HUMAN_DAMPING_TIME * K_h``, rendered inside the physics step. ``K_h = 0`` releases.
"""

from __future__ import annotations

import numpy as np

from hri_games._validation import check_count

__all__ = [
    "HUMAN_DAMPING_TIME",
    "HUMAN_OFFSET_SCALE",
    "HUMAN_STIFFNESS_RANGE",
    "LOG_STIFFNESS_RANGE",
    "MAX_HUMAN_FORCE",
    "MAX_ROBOT_FORCE",
    "SAFETY",
    "SAFETY_FORCE",
    "SAFETY_OK",
    "SAFETY_WORKSPACE",
    "STIFFNESS_RANGE",
    "ObservationLayout",
    "human_impedance_to_action",
    "stiffness_to_action",
]

MAX_ROBOT_FORCE = 100.0  # N, robot force-mode scale
STIFFNESS_RANGE = (0.0, 3000.0)  # N/m, robot stiffness-mode range
# N/m, robot log_stiffness-mode range: K = K_min (K_max / K_min)^((a + 1) / 2), so a = 0 is the
# geometric mean (173 N/m) and equal action steps are equal stiffness ratios (for learners).
LOG_STIFFNESS_RANGE = (10.0, 3000.0)
MAX_HUMAN_FORCE = 100.0  # N, human force-mode scale
# The human's arm reaches 10 cm from the hand with up to 1000 N/m, so its spring pulls with at
# most 100 N (MAX_HUMAN_FORCE, as in force mode): uniformly random play stays below the 150 N
# force limit and reaches the task (v0 had 0.2 m and 1500 N/m: random play tripped the limit
# within two steps).
HUMAN_OFFSET_SCALE = 0.1  # m, human impedance-mode virtual point offset scale
HUMAN_STIFFNESS_RANGE = (0.0, 1000.0)  # N/m, human arm stiffness range
HUMAN_DAMPING_TIME = 0.02  # s, human arm damping D_h = HUMAN_DAMPING_TIME * K_h

# info["safety"] is an integer code, SAFETY[code] its name (workspace wins if both trip).
SAFETY_OK, SAFETY_WORKSPACE, SAFETY_FORCE = 0, 1, 2
SAFETY = ("ok", "workspace", "force")

ROBOT_FIELDS = ("x", "x_dot", "x_d", "x_d_dot", "f_measured")
HUMAN_FIELDS = (*ROBOT_FIELDS, "x_h", "x_h_dot", "engaged")


class ObservationLayout:
    """Named slices of the robot and human observations for ``m`` axes.

    >>> layout = ObservationLayout(2)
    >>> layout.robot_size, layout.human_size, layout.slices["f_measured"]
    (10, 15, slice(8, 10, None))
    """

    def __init__(self, m: int = 2) -> None:
        # Every agent's layout is built here (Agent.__init__): the one check of the axis count.
        self.m = m = check_count(m, "m")
        self.slices: dict[str, slice] = {}
        for i, name in enumerate(HUMAN_FIELDS):
            width = 1 if name == "engaged" else m
            start = i * m
            self.slices[name] = slice(start, start + width)
        self.robot_size = len(ROBOT_FIELDS) * m
        self.human_size = (len(HUMAN_FIELDS) - 1) * m + 1

    def get(self, obs, name: str) -> np.ndarray:
        """The field ``name`` of a single or batched observation (a view, last axis sliced)."""
        return np.asarray(obs)[..., self.slices[name]]

    def split(self, obs) -> dict[str, np.ndarray]:
        """All fields present in ``obs`` (robot or human layout) as float64 copies."""
        obs = np.asarray(obs, dtype=float)
        names = ROBOT_FIELDS if obs.shape[-1] == self.robot_size else HUMAN_FIELDS
        if obs.shape[-1] not in (self.robot_size, self.human_size):
            raise ValueError(
                f"observation must have last axis {self.robot_size} (robot) or "
                f"{self.human_size} (human), got shape {obs.shape}"
            )
        return {name: obs[..., self.slices[name]].copy() for name in names}


def _to_unit(value, lo: float, hi: float) -> np.ndarray:
    return 2.0 * (np.asarray(value, dtype=float) - lo) / (hi - lo) - 1.0


def stiffness_to_action(stiffness) -> np.ndarray:
    """Inverse of the robot stiffness-mode scale: N/m per axis -> action in [-1, 1] (clipped)."""
    return np.clip(_to_unit(stiffness, *STIFFNESS_RANGE), -1.0, 1.0).astype(np.float32)


def human_impedance_to_action(virtual_point, position, stiffness) -> np.ndarray:
    """Human impedance-mode action for a virtual point (m), current ``x`` (m), ``K_h`` (N/m)."""
    offset = (np.asarray(virtual_point, dtype=float) - np.asarray(position)) / HUMAN_OFFSET_SCALE
    k = _to_unit(np.broadcast_to(stiffness, np.shape(offset)), *HUMAN_STIFFNESS_RANGE)
    return np.clip(np.concatenate([offset, k], axis=-1), -1.0, 1.0).astype(np.float32)
