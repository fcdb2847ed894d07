"""The kuka backend's input checks: the arguments of the batched contract as the plain floats and
C-ordered float64 arrays its loop takes, with errors that name the argument.

The contract's ``N = 1``: every command field and state argument is ``(1, 2)``, ``x_d`` is
``(n, 1, 2)``. A non-finite command is a :class:`~hri_games.errors.NonFiniteError` (an agent's
output); a non-finite ``x_d`` a ValueError (the env's own reference).
"""

from __future__ import annotations

from math import isfinite

import numpy as np

from hri_games._validation import as_numbers, as_vector
from hri_games.envs.backends.base import COMMAND_FIELDS, PhysicsCommand
from hri_games.errors import NonFiniteError

__all__ = ["one_row", "raise_non_finite", "unpack_command", "unpack_packed", "unpack_x_d"]

_FLOAT = np.dtype(np.float64)


def unpack_command(command: PhysicsCommand, m: int = 2) -> tuple[float, ...]:
    """The command's six ``(1, m)`` fields as 12 plain floats, field after field, checked."""
    c = command
    try:  # fast path, ~1 us: real arrays of shape (1, 2); the loop below has the last word
        ((a0, a1),), ((b0, b1),), ((c0, c1),), ((d0, d1),), ((e0, e1),), ((f0, f1),) = (
            c.robot_force.tolist(), c.robot_stiffness.tolist(), c.human_force.tolist(),
            c.human_point.tolist(), c.human_stiffness.tolist(), c.human_damping.tolist(),
        )  # fmt: skip
        values = (a0, a1, b0, b1, c0, c1, d0, d1, e0, e1, f0, f1)
        # sum() refuses complex and str; ints and bools are the floats asarray would give
        if m == 2 and isfinite(sum(values)):
            return values
    except (AttributeError, TypeError, ValueError):  # not arrays, another shape, not real
        pass
    for name in COMMAND_FIELDS:
        value = np.asarray(getattr(command, name), dtype=float)
        if value.shape != (1, m):
            raise ValueError(
                f"command.{name} must have shape (1, {m}) (a batch of the kuka backend's one "
                f"env), got {value.shape}"
            )
        if not np.all(np.isfinite(value)):
            raise NonFiniteError(f"command.{name} must be finite, got {value}")
    rows = np.array([getattr(command, name)[0] for name in COMMAND_FIELDS], dtype=float)
    return tuple(rows.ravel().tolist())


def unpack_packed(command: np.ndarray, m: int = 2) -> np.ndarray:
    """The packed command ``(6, 1, m)`` (the fields of :class:`PhysicsCommand` in order) as a
    C-ordered float64 array, checked as :func:`unpack_command` checks the named tuple."""
    command = np.asarray(command)
    if command.ndim != 3 or command.shape[0] != len(COMMAND_FIELDS):
        raise ValueError(
            f"command must have shape (6, 1, {m}) (the PhysicsCommand fields of the kuka "
            f"backend's one env), got {command.shape}"
        )
    return np.array(unpack_command(PhysicsCommand(*command), m), _FLOAT).reshape(6, 1, m)


def unpack_x_d(x_d: np.ndarray, m: int = 2) -> np.ndarray:
    """``x_d`` ``(n, 1, m)``, finite, as a C-ordered float64 ``(n, 1, m)``."""
    x_d = np.asarray(x_d, dtype=float)
    if x_d.ndim != 3 or x_d.shape[1:] != (1, m) or x_d.shape[0] == 0:
        raise ValueError(f"x_d must have shape (n, 1, {m}) with n >= 1, got {x_d.shape}")
    if not np.isfinite(x_d).all():
        # a ValueError, not NonFiniteError: x_d is the env's reference, never an agent's output
        raise ValueError(f"x_d must be finite, got {x_d.reshape(-1, m).tolist()}")
    return np.ascontiguousarray(x_d)


def raise_non_finite(command: np.ndarray, x_d: np.ndarray) -> None:
    """The error of the first non-finite input (the command's, then ``x_d``'s), where the
    compiled control law found one."""
    unpack_packed(command)
    unpack_x_d(x_d)
    raise AssertionError("unreachable: control found a non-finite input")  # pragma: no cover


def one_row(value, name: str, m: int = 2) -> np.ndarray:
    """A ``(1, m)`` argument of the batched contract as its one finite ``(m,)`` row."""
    array = as_numbers(value, name)
    if array.shape != (1, m):
        raise ValueError(
            f"{name} must have shape (1, {m}) (a batch of the kuka backend's one env), "
            f"got {array.shape}"
        )
    return as_vector(array[0], name, m)
