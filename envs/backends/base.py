"""The backend contract: what the CoAssembly env asks of a physics engine.

An env control step is ``n = control_dt / physics_dt`` physics steps with one held
:class:`PhysicsCommand`. Impedance-type commands (robot stiffness, human arm spring-damper) are
rendered *inside* every physics step by the backend, because a stiff spring fed back only at the
control rate is not the physics (docs/paper_notes.md, "Sampled-data caution"). The desired position
``x_d`` is sampled once per physics step (zero-order hold at the physics rate).

The contract is batched: a backend steps ``N = num_envs`` envs (the point backend any ``N``, the
kuka backend ``N = 1``, one arm per PyBullet client). Commands and states are ``(N, m)``, the
desired positions and the trace time-major ``(n, N, m)``; there is no unbatched ``(m,)`` form.

Forces inside one physics step (per axis, m axes):

    u = robot_force + robot_stiffness * (x_d - x)                       robot command
    f = human_force + human_stiffness * (human_point - x) - human_damping * x'   human hand
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import NamedTuple

import numpy as np

__all__ = ["COMMAND_FIELDS", "TRACE_FIELDS", "Backend", "PhysicsCommand", "StepTrace"]


class PhysicsCommand(NamedTuple):
    """Inputs held over one control step; every field is ``(N, m)`` float64, one row per env.
    Immutable (a named tuple: built once per control step, at a third of a dataclass's cost)."""

    robot_force: np.ndarray  # N, feed-forward robot force (force action mode)
    robot_stiffness: np.ndarray  # N/m, spring towards x_d (stiffness action mode)
    human_force: np.ndarray  # N, direct human force (force action mode)
    human_point: np.ndarray  # m, virtual point of the human arm (impedance mode)
    human_stiffness: np.ndarray  # N/m, human arm stiffness (0 = released)
    human_damping: np.ndarray  # N s/m, human arm damping


class StepTrace(NamedTuple):
    """Per-physics-step record of one control step, time-major: every field is ``(n, N, m)``.

    ``position`` and ``velocity`` are taken after each physics step; ``robot_force``,
    ``human_force`` and ``sensed_force`` at its start (the sample the physics step begins from).
    ``sensed_force`` is the interaction force as the robot's sensing sees it before sensor noise:
    the true human force on the point backend; the joint-torque / force-sensor estimate on kuka.
    """

    position: np.ndarray
    velocity: np.ndarray
    robot_force: np.ndarray
    human_force: np.ndarray
    sensed_force: np.ndarray


# The field names in order (positional construction, batch slicing, validation).
COMMAND_FIELDS: tuple[str, ...] = PhysicsCommand._fields
TRACE_FIELDS: tuple[str, ...] = StepTrace._fields


class Backend(ABC):
    """A physics engine for ``num_envs`` planar end-effectors, batched (module docstring).

    One instance per env (or vector env); not shared. Shapes: ``N = num_envs``, ``m`` axes,
    ``n`` physics steps per call.
    """

    m: int = 2
    num_envs: int
    physics_dt: float

    @abstractmethod
    def reset(self, position: np.ndarray, velocity: np.ndarray, envs=None) -> None:
        """Place end-effectors at ``position`` (m) with ``velocity`` (m/s), at rest otherwise.

        ``envs``: None (all ``N``; ``position`` and ``velocity`` are ``(N, m)``) or an index
        array / boolean mask selecting ``k`` envs (``(k, m)`` rows, in selection order).
        """

    @abstractmethod
    def simulate(self, command: PhysicsCommand, x_d: np.ndarray) -> StepTrace:
        """Run ``len(x_d)`` physics steps under ``command`` (``(N, m)`` fields); ``x_d`` is
        ``(n, N, m)`` (m). Returns a :class:`StepTrace` of ``(n, N, m)`` fields."""

    def simulate_packed(self, command: np.ndarray, x_d: np.ndarray) -> np.ndarray:
        """:meth:`simulate` on packed arrays, for the env's own step: ``command`` ``(6, N, m)``,
        the :class:`PhysicsCommand` fields stacked in order; returns the trace ``(n, N, 5, m)``,
        the :class:`StepTrace` fields in order along axis 2 (read it before the next call). This
        default stacks :meth:`simulate`'s; a backend may override it to skip the named tuples."""
        return np.stack(self.simulate(PhysicsCommand(*command), x_d), axis=2)

    def compiled_physics(self, n: int) -> tuple | None:
        """The arguments with which a compiled control step runs this backend's ``n`` physics
        steps inside it (the kuka backend's, :mod:`hri_games.envs.kuka_step`; its
        ``end_compiled`` follows the call), or None: the env calls :meth:`simulate_packed` (the
        default)."""
        return None

    @abstractmethod
    def position(self) -> np.ndarray:
        """End-effector positions in the plane (m), ``(N, m)``, a copy."""

    @abstractmethod
    def velocity(self) -> np.ndarray:
        """End-effector velocities in the plane (m/s), ``(N, m)``, a copy."""

    def render(self, width: int, height: int) -> np.ndarray:
        """An ``(height, width, 3)`` uint8 image; the env draws the point backend's top view."""
        raise NotImplementedError(f"{type(self).__name__} does not render itself")

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release resources; calling it twice is harmless."""
