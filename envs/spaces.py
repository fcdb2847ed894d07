"""Spaces of the CoAssembly env and the layout of its global state.

The observation layouts are those of :mod:`hri_games.interface` (the conventions agents rely on).
The global state (``env.state()``, for centralised critics and oracles) starts with the human's
observation, so the robot's observation is its first ``5m`` entries and the human's its first
``7m + 1``; the rest is what neither agent observes:

=====  ===================  ===================================================  =======
width  name                 meaning                                              unit
=====  ===================  ===================================================  =======
m      ``x``                end-effector position                                m
m      ``x_dot``            end-effector velocity                                m/s
m      ``x_d``              robot's desired position                             m
m      ``x_d_dot``          desired velocity                                     m/s
m      ``f_measured``       measured interaction force (with sensor noise)       N
m      ``x_h``              human's intent                                       m
m      ``x_h_dot``          intent velocity                                      m/s
1      ``engaged``          1 while the hand holds the end-effector              -
m      ``human_force``      true human force, last physics sample                N
m      ``robot_force``      robot force ``u``, last physics sample               N
m      ``robot_stiffness``  robot spring ``K`` of the last step (0: force mode)  N/m
m      ``human_stiffness``  human arm ``K_h`` of the last step                   N/m
m      ``human_point``      human arm's virtual point (force mode: ``x``)        m
m      ``force_drift``      low-pass part of the sensor noise                    N
1      ``t``                time since the episode start                         s
1      ``time_remaining``   time left before truncation                          s
=====  ===================  ===================================================  =======

Unbounded physical quantities have infinite bounds (as Gymnasium's MuJoCo envs): the point model
puts no bound on a position or a force, and a clipped observation would hide the state.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from hri_games.interface import HUMAN_FIELDS, HUMAN_STIFFNESS_RANGE, STIFFNESS_RANGE

__all__ = [
    "STATE_FIELDS",
    "action_space",
    "check_action_shape",
    "observation_space",
    "state_slices",
    "state_space",
]


def check_action_shape(agent: str, action, shape: tuple[int, ...] | None) -> np.ndarray:
    """``action`` as an array, checked to be numeric and of ``shape`` (errors name the agent);
    finiteness is the caller's check (the ParallelEnv tests both agents' actions at once)."""
    a = np.asarray(action)
    if a.dtype.kind not in "biuf":
        raise ValueError(
            f"action of agent {agent!r} must be a numeric array of shape {shape}, got {action!r}"
        )
    if a.shape != shape:
        raise ValueError(f"action of agent {agent!r} must have shape {shape}, got {a.shape}")
    return a


STATE_FIELDS = (
    *HUMAN_FIELDS,
    "human_force",
    "robot_force",
    "robot_stiffness",
    "human_stiffness",
    "human_point",
    "force_drift",
    "t",
    "time_remaining",
)
_SCALARS = {"engaged", "t", "time_remaining"}
_BOUNDS = {
    "engaged": (0.0, 1.0),
    "robot_stiffness": STIFFNESS_RANGE,
    "human_stiffness": HUMAN_STIFFNESS_RANGE,
    "t": (0.0, np.inf),
    "time_remaining": (0.0, np.inf),
}


def state_slices(m: int = 2) -> dict[str, slice]:
    """Name -> slice of the global state vector."""
    out, start = {}, 0
    for name in STATE_FIELDS:
        width = 1 if name in _SCALARS else m
        out[name] = slice(start, start + width)
        start += width
    return out


def _box(names, m: int) -> spaces.Box:
    slices = state_slices(m)
    size = slices[names[-1]].stop
    low, high = np.full(size, -np.inf), np.full(size, np.inf)
    for name in names:
        lo, hi = _BOUNDS.get(name, (-np.inf, np.inf))
        low[slices[name]], high[slices[name]] = lo, hi
    return spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)


def observation_space(agent: str, m: int = 2) -> spaces.Box:
    """The robot's ``(5m,)`` or the human's ``(7m + 1,)`` observation space."""
    names = HUMAN_FIELDS if agent == "human" else HUMAN_FIELDS[: HUMAN_FIELDS.index("x_h")]
    return _box(names, m)


def state_space(m: int = 2) -> spaces.Box:
    """The global state space (module docstring)."""
    return _box(STATE_FIELDS, m)


def action_space(agent: str, mode: str, m: int = 2) -> spaces.Box:
    """``Box(-1, 1)``: ``m`` entries, or ``2m`` (offset, stiffness) for the human's impedance."""
    size = 2 * m if (agent == "human" and mode == "impedance") else m
    return spaces.Box(-1.0, 1.0, shape=(size,), dtype=np.float32)
