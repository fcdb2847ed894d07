"""Discrete-time (sampled) LQ games: exact ZOH discretisation with Van Loan's cost integral."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import (
    block_diag,
    solve_discrete_lyapunov,
)

from hri_games._validation import (
    as_matrix,
    check_positive_definite,
    check_positive_scalar,
    check_positive_semidefinite,
    check_square,
)
from hri_games.games._common import (
    BestResponse,
    NashSolution,
    TeamSolution,
    _check_player,
    _riccati,
    _sym,
    _TwoPlayerGame,
    _unstable_loop_error,
    spectral_radius,
)

# --- discrete time ---------------------------------------------------------------------------


@dataclass(frozen=True)
class DiscreteLQGame(_TwoPlayerGame):
    """Two-player discrete-time LQ game with a joint quadratic stage cost.

    ``x[k+1] = A x[k] + B1 u1[k] + B2 u2[k]``, ``J_i = sum_k w_k' S_i w_k`` with
    ``w = [x; u1; u2]``. ``S_i`` may couple state and inputs, as the exactly sampled cost of a
    continuous game does (:func:`discretize_lq_game`).

    Args:
        A, B1, B2: sampled dynamics. S1, S2: ``(n + m1 + m2)`` square PSD stage weights; the
            block of player ``i``'s own input must be PD. dt: sample time (s), informative.
    """

    A: np.ndarray
    B1: np.ndarray
    B2: np.ndarray
    S1: np.ndarray
    S2: np.ndarray
    dt: float | None = None

    def __post_init__(self) -> None:
        A = check_square(self.A, "A")
        n = A.shape[0]
        B1, B2 = as_matrix(self.B1, "B1", (n, None)), as_matrix(self.B2, "B2", (n, None))
        N = n + B1.shape[1] + B2.shape[1]
        values = {"A": A, "B1": B1, "B2": B2}
        for i, name in ((1, "S1"), (2, "S2")):
            S = check_positive_semidefinite(getattr(self, name), name, N)
            block = self._block(i)
            check_positive_definite(S[block, block], f"{name}[u{i}, u{i}] (own input block)")
            values[name] = S
        for name, value in values.items():
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        if self.dt is not None:
            object.__setattr__(self, "dt", check_positive_scalar(self.dt, "dt"))

    @classmethod
    def from_weights(cls, A, B1, B2, Q1, Q2, R11, R12, R21, R22, dt=None) -> DiscreteLQGame:
        """Stage cost ``x'Q_i x + u1'R_i1 u1 + u2'R_i2 u2`` without cross terms."""
        return cls(A, B1, B2, block_diag(Q1, R11, R12), block_diag(Q2, R21, R22), dt)

    def _block(self, i: int) -> slice:
        n, (m1, m2) = np.shape(self.A)[0], (np.shape(self.B1)[1], np.shape(self.B2)[1])
        return slice(n, n + m1) if i == 1 else slice(n + m1, n + m1 + m2)

    def _embed(self, K1, K2) -> np.ndarray:
        """``E`` with ``w = E x`` under ``u_i = -K_i x``."""
        return np.vstack([np.eye(self.n), -K1, -K2])

    def team_optimum(self) -> TeamSolution:
        """Team optimum of a common stage cost, see :func:`discrete_team_optimum`."""
        return discrete_team_optimum(self)

    def best_response(self, player: int, K_other) -> BestResponse:
        """Best response of ``player`` against ``u_other = -K_other x``."""
        return discrete_best_response(self, player, K_other)

    def policy_value_matrices(self, K1, K2) -> tuple[np.ndarray, np.ndarray]:
        """``(P1, P2)`` with ``J_i = x0' P_i x0``, from two discrete Lyapunov equations."""
        K1, K2 = self.check_gains(K1, K2)
        Acl = self.closed_loop(K1, K2)
        if not self._is_stable(Acl):
            raise _unstable_loop_error("Schur stable", spectral_radius(Acl), "spectral radius")
        E = self._embed(K1, K2)
        P1, P2 = (_sym(solve_discrete_lyapunov(Acl.T, E.T @ S @ E)) for S in (self.S1, self.S2))
        return P1, P2

    def _is_stable(self, Acl) -> bool:
        return spectral_radius(Acl) < 1.0

    def _summed_team_gains(self):
        team = discrete_team_optimum(
            DiscreteLQGame(self.A, self.B1, self.B2, self.S1 + self.S2, self.S1 + self.S2)
        )
        return team.K1, team.K2

    def _gains_from_values(self, P1, P2):
        """Both players' stationarity conditions, one linear system in ``[K1; K2]``."""
        n, m1 = self.n, self.input_sizes[0]
        B = np.hstack([self.B1, self.B2])
        rows = []
        for i, S, P in ((1, self.S1, P1), (2, self.S2, P2)):
            b = self._block(i)
            Bi = B[:, b.start - n : b.stop - n]
            rows.append((S[b, n:] + Bi.T @ P @ B, S[b, :n] + Bi.T @ P @ self.A))
        K = np.linalg.solve(np.vstack([r[0] for r in rows]), np.vstack([r[1] for r in rows]))
        return K[:m1], K[m1:]

    def _residual_terms(self, P1, P2):
        K1, K2 = self._gains_from_values(P1, P2)
        Acl = self.A - self.B1 @ K1 - self.B2 @ K2
        E = self._embed(K1, K2)
        return tuple([Acl.T @ P @ Acl, E.T @ S @ E, -P] for P, S in ((P1, self.S1), (P2, self.S2)))


def _as_discrete(game) -> DiscreteLQGame:
    if not isinstance(game, DiscreteLQGame):
        raise TypeError(f"game must be a DiscreteLQGame, got {type(game).__name__}")
    return game


def discrete_team_optimum(game: DiscreteLQGame) -> TeamSolution:
    """Team optimum of a common stage cost (``S1 == S2``): one DARE on ``[B1 B2]``.

    ``scipy.linalg.solve_discrete_are(A, B, S_xx, S_uu, s=S_xu)``;
    ``K = (S_uu + B'PB)^-1 (B'PA + S_ux)``.
    """
    game = _as_discrete(game)
    if not np.array_equal(game.S1, game.S2):
        raise ValueError("discrete_team_optimum needs a common stage cost (S1 == S2)")
    n, m1 = game.n, game.input_sizes[0]
    B = np.hstack([game.B1, game.B2])
    S = game.S1
    check_positive_definite(S[n:, n:], "S1[u, u] (the team's input weight)")
    P = _riccati(game.A, B, S[:n, :n], S[n:, n:], S[:n, n:], "(A, [B1 B2])", discrete=True)
    K = np.linalg.solve(S[n:, n:] + B.T @ P @ B, B.T @ P @ game.A + S[n:, :n])
    return TeamSolution(P=P, K1=K[:m1], K2=K[m1:])


def discrete_best_response(game: DiscreteLQGame, player: int, K_other) -> BestResponse:
    """Player ``player``'s optimal gain against ``u_other = -K_other x``: one DARE.

    With ``w = E [x; u_self]`` (the partner's input substituted), the stage weight ``E' S E``
    gives the DARE's ``q, s, r`` on the system ``(A - B_other K_other, B_self)``.
    """
    game = _as_discrete(game)
    player = _check_player(player)
    n, (m1, m2) = game.n, game.input_sizes
    m_self, m_other = (m1, m2) if player == 1 else (m2, m1)
    K_other = as_matrix(K_other, "K_other", (m_other, n))
    B_self, B_other = (game.B1, game.B2) if player == 1 else (game.B2, game.B1)
    E = np.zeros((n + m1 + m2, n + m_self))
    E[:n, :n] = np.eye(n)
    E[game._block(player), n:] = np.eye(m_self)
    E[game._block(3 - player), :n] = -K_other
    T = E.T @ (game.S1 if player == 1 else game.S2) @ E
    q, s, r = T[:n, :n], T[:n, n:], T[n:, n:]
    Ac = game.A - B_other @ K_other
    P = _riccati(Ac, B_self, q, r, s, "(A - B_other K_other, B_self)", discrete=True)
    K = np.linalg.solve(r + B_self.T @ P @ B_self, B_self.T @ P @ Ac + s.T)
    return BestResponse(K=K, P=P)


def discrete_lq_nash(game: DiscreteLQGame, **kwargs) -> NashSolution:
    """Feedback Nash equilibrium of the discrete game (coupled discrete Riccati equations).

    ``P_i = Acl' P_i Acl + E' S_i E`` with the gains from both players' one-step stationarity
    conditions (one linear system in ``[K1; K2]``); starts, Newton's method and keyword
    arguments as :func:`lq_nash`.
    """
    return _as_discrete(game).nash(**kwargs)


def discrete_policy_value_matrices(game: DiscreteLQGame, K1, K2):
    """``(P1, P2)`` of the pair; raises if ``A - B1 K1 - B2 K2`` is not Schur stable."""
    return _as_discrete(game).policy_value_matrices(K1, K2)


def discrete_policy_cost(game: DiscreteLQGame, K1, K2, x0) -> tuple[float, float]:
    """Each player's cost ``x0' P_i x0``; ``+inf`` if the loop is not Schur stable."""
    return _as_discrete(game).policy_cost(K1, K2, x0)


def discrete_exploitability(game: DiscreteLQGame, K1, K2, x0) -> tuple[float, float]:
    """Per player, cost minus best-response cost from ``x0`` (>= 0, zero at Nash)."""
    return _as_discrete(game).exploitability(K1, K2, x0)
