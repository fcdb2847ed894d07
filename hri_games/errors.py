"""Exception types shared by the layers (raised by envs and agents, caught by the runner)."""

from __future__ import annotations

__all__ = ["NonFiniteError"]


class NonFiniteError(ValueError):
    """A value that must be finite is NaN or infinite: an action, an observation, a command.

    The benchmark runner reads it as a diverged episode (a law feeding NaN back), unlike any other
    exception, which it records as an error with its traceback.
    """
