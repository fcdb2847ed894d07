"""Shared pieces of the LQ games: helpers and the two-player base class (results and errors:
:mod:`._solutions`)."""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import (
    solve_continuous_are,
    solve_discrete_are,
)

from hri_games._validation import (
    as_matrix,
    as_vector,
    check_positive_scalar,
)
from hri_games.games._newton import _newton_nash
from hri_games.games._solutions import (
    BestResponse,
    NashNotFoundError,
    NashSolution,
    NoStabilisingSolutionError,
    TeamSolution,
)

__all__ = [
    "BestResponse",
    "NashNotFoundError",
    "NashSolution",
    "NoStabilisingSolutionError",
    "TeamSolution",
    "spectral_abscissa",
    "spectral_radius",
]

_RANK_RTOL = 1e-10  # relative singular-value threshold of the PBH stabilisability test
# --- helpers ---------------------------------------------------------------------------------


def spectral_abscissa(M) -> float:
    """Largest real part of the eigenvalues of ``M`` (continuous-time stable iff < 0)."""
    return float(np.max(np.linalg.eigvals(M).real))


def spectral_radius(M) -> float:
    """Largest eigenvalue modulus of ``M`` (discrete-time stable iff < 1)."""
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def _sym(P: np.ndarray) -> np.ndarray:
    return 0.5 * (P + P.T)


def _check_stabilisable(A, B, what: str, discrete: bool) -> None:
    """PBH test: every eigenvalue on or outside the stability boundary is controllable."""
    n = A.shape[0]
    scale = max(1.0, float(np.linalg.norm(A, 2)), float(np.linalg.norm(B, 2)))
    for lam in np.linalg.eigvals(A):
        margin = 1.0 - abs(lam) if discrete else -lam.real
        if margin > _RANK_RTOL * scale:
            continue
        s = np.linalg.svd(np.hstack([A - lam * np.eye(n), B]), compute_uv=False)
        if s[n - 1] <= _RANK_RTOL * scale:
            raise NoStabilisingSolutionError(
                f"{what} is not stabilisable: the eigenvalue {lam:.6g} is not controllable "
                "(PBH rank test), so no stabilising Riccati solution exists"
            )


def _riccati(A, B, Q, R, S, what: str, discrete: bool) -> np.ndarray:
    """Stabilising ARE solution (scipy), or a :class:`NoStabilisingSolutionError` saying why."""
    _check_stabilisable(A, B, what, discrete)
    solver = solve_discrete_are if discrete else solve_continuous_are
    try:
        P = solver(A, B, Q, R, s=S)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise NoStabilisingSolutionError(
            f"no stabilising Riccati solution for {what}: {exc} (an unobservable mode of "
            "(A, Q) on the stability boundary?)"
        ) from exc
    return _sym(P)


def _check_player(player) -> int:
    if player not in (1, 2):
        raise ValueError(f"player must be 1 or 2, got {player!r}")
    return int(player)


# --- behaviour shared by the continuous- and discrete-time games ------------------------------


class _TwoPlayerGame:
    """Policy cost, exploitability and the Nash solver, on top of each game's primitives."""

    A: np.ndarray
    B1: np.ndarray
    B2: np.ndarray

    @property
    def n(self) -> int:
        """State dimension."""
        return self.A.shape[0]

    @property
    def input_sizes(self) -> tuple[int, int]:
        """``(m1, m2)``."""
        return self.B1.shape[1], self.B2.shape[1]

    def check_gains(self, K1, K2) -> tuple[np.ndarray, np.ndarray]:
        """Validate ``K1 (m1, n)`` and ``K2 (m2, n)``."""
        m1, m2 = self.input_sizes
        return as_matrix(K1, "K1", (m1, self.n)), as_matrix(K2, "K2", (m2, self.n))

    def closed_loop(self, K1, K2) -> np.ndarray:
        """``A - B1 K1 - B2 K2``."""
        K1, K2 = self.check_gains(K1, K2)
        return self.A - self.B1 @ K1 - self.B2 @ K2

    def policy_cost(self, K1, K2, x0) -> tuple[float, float]:
        """Each player's cost ``x0' P_i x0`` of the pair; ``+inf`` for an unstable loop.

        Documented choice: ``+inf`` whenever the closed loop is unstable, even if ``x0`` happens
        to lie in its stable subspace.
        """
        x0 = as_vector(x0, "x0", self.n)
        if not self._is_stable(self.closed_loop(K1, K2)):
            return (math.inf, math.inf)
        P1, P2 = self.policy_value_matrices(K1, K2)
        return float(x0 @ P1 @ x0), float(x0 @ P2 @ x0)

    def exploitability(self, K1, K2, x0) -> tuple[float, float]:
        """Per player: its cost minus its best-response cost from ``x0`` (>= 0, 0 at Nash)."""
        K1, K2 = self.check_gains(K1, K2)
        costs = self.policy_cost(K1, K2, x0)
        x0 = as_vector(x0, "x0", self.n)
        out = []
        for player, cost, K_other in ((1, costs[0], K2), (2, costs[1], K1)):
            if not math.isfinite(cost):
                out.append(math.inf)  # the best response stabilises, so any finite cost is less
                continue
            P = self.best_response(player, K_other).P
            out.append(max(0.0, cost - float(x0 @ P @ x0)))
        return out[0], out[1]

    def nash(
        self,
        *,
        initial_gains=None,
        tolerance: float = 1e-12,
        max_iterations: int = 50,
        best_response_sweeps: int = 30,
    ) -> NashSolution:
        """Feedback Nash equilibrium by Newton's method; see :func:`lq_nash`."""
        tolerance = check_positive_scalar(tolerance, "tolerance")
        for name, value in (
            ("max_iterations", max_iterations),
            ("best_response_sweeps", best_response_sweeps),
        ):
            if not isinstance(value, int | np.integer) or value < 0:
                raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
        reasons = []
        for name, start in self._starts(initial_gains, best_response_sweeps):
            try:
                return _newton_nash(self, start(), name, tolerance, max_iterations)
            except NoStabilisingSolutionError as exc:
                reasons.append(f"from {name}: {exc}")
        raise NashNotFoundError(
            "no stabilising feedback Nash equilibrium found; " + "; ".join(reasons)
        )

    def _starts(self, initial_gains, sweeps: int):
        """Candidate stabilising starts ``(name, thunk)`` for Newton's method, in order."""
        if initial_gains is not None:
            return [("initial_gains", lambda: self._checked_start(initial_gains))]
        first = {}

        def sequential_1_then_2():
            first["gains"] = self._sequential(1)
            return first["gains"]

        def best_response_iteration():
            return self._sweeps(first.get("gains") or self._sequential(1), sweeps)

        return [
            ("sequential_best_response_1_then_2", sequential_1_then_2),
            ("best_response_iteration", best_response_iteration),
            ("sequential_best_response_2_then_1", lambda: self._sequential(2)),
            ("team_optimum_of_summed_costs", self._summed_team_gains),
        ]

    def _checked_start(self, initial_gains):
        K1, K2 = self.check_gains(*initial_gains)
        if not self._is_stable(self.closed_loop(K1, K2)):
            raise NashNotFoundError("initial_gains do not stabilise the closed loop")
        return K1, K2

    def _sequential(self, first: int):
        """Player ``first`` best-responds to a zero partner, then the other to it."""
        m_other = self.input_sizes[2 - first]
        K_first = self.best_response(first, np.zeros((m_other, self.n))).K
        K_second = self.best_response(3 - first, K_first).K
        return (K_first, K_second) if first == 1 else (K_second, K_first)

    def _sweeps(self, gains, sweeps: int):
        """Gauss-Seidel best-response sweeps; every iterate is stabilising by construction."""
        K1, K2 = gains
        for _ in range(sweeps):
            K1_new = self.best_response(1, K2).K
            K2_new = self.best_response(2, K1_new).K
            change = max(np.abs(K1_new - K1).max(), np.abs(K2_new - K2).max())
            K1, K2 = K1_new, K2_new
            if change <= 1e-8 * max(1.0, np.abs(K1).max(), np.abs(K2).max()):
                break
        return K1, K2

    # Primitives each game provides.
    def _is_stable(self, Acl: np.ndarray) -> bool:
        raise NotImplementedError

    def best_response(self, player: int, K_other) -> BestResponse:
        raise NotImplementedError

    def policy_value_matrices(self, K1, K2) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def _summed_team_gains(self) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def _gains_from_values(self, P1, P2) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def _residual_terms(self, P1, P2) -> tuple[list, list]:
        raise NotImplementedError


def _unstable_loop_error(what: str, value: float, bound: str) -> ValueError:
    return ValueError(
        f"the closed loop A - B1 K1 - B2 K2 is not {what} ({bound} {value:.6g}): the costs are "
        "infinite, there is no value matrix"
    )
