"""What the LQ game solvers return or raise: solutions and errors."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_COMPLEX_STEP = 1e-30  # complex-step size: no subtractive cancellation, so it can be tiny


class NoStabilisingSolutionError(ValueError):
    """A Riccati equation has no stabilising solution (the data are not stabilisable)."""


class NashNotFoundError(NoStabilisingSolutionError):
    """The coupled Riccati equations gave no stabilising feedback Nash equilibrium."""


@dataclass(frozen=True)
class TeamSolution:
    """Team (coordination) optimum: common value ``x' P x``, gains ``u_i = -K_i x``."""

    P: np.ndarray
    K1: np.ndarray
    K2: np.ndarray


@dataclass(frozen=True)
class BestResponse:
    """One player's optimal gain ``K`` against a fixed partner, and its value matrix ``P``."""

    K: np.ndarray
    P: np.ndarray


@dataclass(frozen=True)
class NashSolution:
    """Feedback Nash equilibrium: values ``x' P_i x``, gains ``u_i = -K_i x``.

    ``residual_norms``: Frobenius norms of the coupled Riccati residuals ``F_1, F_2`` (absolute);
    ``relative_residuals``: each divided by the sum of the norms of its equation's terms (the
    convergence test); ``iterations``: Newton steps taken; ``start``: which stabilising start
    Newton's method converged from (see :func:`lq_nash`).
    """

    P1: np.ndarray
    P2: np.ndarray
    K1: np.ndarray
    K2: np.ndarray
    residual_norms: tuple[float, float]
    relative_residuals: tuple[float, float]
    iterations: int
    start: str
