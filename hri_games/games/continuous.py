"""Continuous-time LQ games: team optimum, best response, feedback Nash, policy cost."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.linalg import (
    block_diag,
    expm,
    solve_continuous_lyapunov,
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
    spectral_abscissa,
)
from hri_games.games.discrete import DiscreteLQGame

# --- continuous time -------------------------------------------------------------------------


@dataclass(frozen=True)
class LQGame(_TwoPlayerGame):
    """Two-player infinite-horizon continuous-time LQ game, validated on construction.

    Args:
        A: ``(n, n)`` dynamics. B1, B2: ``(n, m1)`` and ``(n, m2)`` input matrices.
        Q1, Q2: ``(n, n)`` PSD state weights of players 1 and 2.
        R11, R22: ``(m1, m1)``, ``(m2, m2)`` PD weights of each player on its own input.
        R12: ``(m2, m2)`` PSD weight of player 1 on ``u2``; R21: ``(m1, m1)`` PSD weight of
            player 2 on ``u1``.
    """

    A: np.ndarray
    B1: np.ndarray
    B2: np.ndarray
    Q1: np.ndarray
    Q2: np.ndarray
    R11: np.ndarray
    R12: np.ndarray
    R21: np.ndarray
    R22: np.ndarray

    def __post_init__(self) -> None:
        A = check_square(self.A, "A")
        n = A.shape[0]
        B1, B2 = as_matrix(self.B1, "B1", (n, None)), as_matrix(self.B2, "B2", (n, None))
        m1, m2 = B1.shape[1], B2.shape[1]
        values = {
            "A": A,
            "B1": B1,
            "B2": B2,
            "Q1": check_positive_semidefinite(self.Q1, "Q1", n),
            "Q2": check_positive_semidefinite(self.Q2, "Q2", n),
            "R11": check_positive_definite(self.R11, "R11", m1),
            "R12": check_positive_semidefinite(self.R12, "R12", m2),
            "R21": check_positive_semidefinite(self.R21, "R21", m1),
            "R22": check_positive_definite(self.R22, "R22", m2),
        }
        for name, value in values.items():
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    @property
    def is_common_cost(self) -> bool:
        """True when both players have the same cost (coordination, Definition 1)."""
        pairs = ((self.Q1, self.Q2), (self.R11, self.R21), (self.R12, self.R22))
        return all(np.array_equal(a, b) for a, b in pairs)

    def team_optimum(self) -> TeamSolution:
        """Team optimum of the common cost; only for a common-cost (coordination) game."""
        if not self.is_common_cost:
            raise ValueError(
                "team_optimum() needs a common cost (Q1 == Q2, R11 == R21, R12 == R22); build "
                "the game of the cost to optimise, LQGame(A, B1, B2, Q, Q, R1, R2, R1, R2)"
            )
        return _team_optimum(self.A, self.B1, self.B2, self.Q1, self.R11, self.R22)

    def best_response(self, player: int, K_other) -> BestResponse:
        """Best response of ``player`` (1 or 2) against ``u_other = -K_other x``."""
        if _check_player(player) == 1:
            return _best_response(self.A, self.B1, self.B2, K_other, self.Q1, self.R11, self.R12)
        return _best_response(self.A, self.B2, self.B1, K_other, self.Q2, self.R22, self.R21)

    def policy_value_matrices(self, K1, K2) -> tuple[np.ndarray, np.ndarray]:
        """``(P1, P2)`` with ``J_i = x0' P_i x0``, from two Lyapunov equations."""
        K1, K2 = self.check_gains(K1, K2)
        Acl = self.closed_loop(K1, K2)
        if not self._is_stable(Acl):
            raise _unstable_loop_error("Hurwitz", spectral_abscissa(Acl), "spectral abscissa")
        W1 = self.Q1 + K1.T @ self.R11 @ K1 + K2.T @ self.R12 @ K2
        W2 = self.Q2 + K1.T @ self.R21 @ K1 + K2.T @ self.R22 @ K2
        P1, P2 = (_sym(solve_continuous_lyapunov(Acl.T, -W)) for W in (W1, W2))
        return P1, P2

    def discretize(self, dt: float, method: str = "exact") -> DiscreteLQGame:
        """The sampled-data game at step ``dt``, see :func:`discretize_lq_game`."""
        return discretize_lq_game(self, dt, method=method)

    def _is_stable(self, Acl) -> bool:
        return spectral_abscissa(Acl) < 0.0

    def _summed_team_gains(self):
        team = _team_optimum(self.A, self.B1, self.B2, self.Q1 + self.Q2, self.R11, self.R22)
        return team.K1, team.K2

    def _gains_from_values(self, P1, P2):
        return np.linalg.solve(self.R11, self.B1.T @ P1), np.linalg.solve(self.R22, self.B2.T @ P2)

    def _residual_terms(self, P1, P2):
        K1, K2 = self._gains_from_values(P1, P2)
        Acl = self.A - self.B1 @ K1 - self.B2 @ K2
        terms = []
        for P, Q, Ra, Rb in ((P1, self.Q1, self.R11, self.R12), (P2, self.Q2, self.R21, self.R22)):
            terms.append([Acl.T @ P, P @ Acl, Q, K1.T @ Ra @ K1, K2.T @ Rb @ K2])
        return terms[0], terms[1]


def _team_optimum(A, B1, B2, Q, R1, R2) -> TeamSolution:
    """Team optimum of the common cost ``x'Qx + u1'R1u1 + u2'R2u2`` (coordination, Def. 1).

    One CARE on the stacked input ``[B1 B2]`` with ``R = blkdiag(R1, R2)``
    (``scipy.linalg.solve_continuous_are``); ``K = R^-1 [B1 B2]' P`` split into ``K1, K2``.
    """
    game = LQGame(A, B1, B2, Q, Q, R1, R2, R1, R2)
    B = np.hstack([game.B1, game.B2])
    R = block_diag(game.R11, game.R22)
    P = _riccati(game.A, B, game.Q1, R, None, "(A, [B1 B2])", discrete=False)
    K = np.linalg.solve(R, B.T @ P)
    m1 = game.input_sizes[0]
    return TeamSolution(P=P, K1=K[:m1], K2=K[m1:])


def _best_response(A, B_self, B_other, K_other, Q_self, R_self_self, R_self_other) -> BestResponse:
    """A player's optimal gain against a fixed linear partner ``u_other = -K_other x``.

    One CARE on ``A - B_other K_other`` with the state weight
    ``Q_self + K_other' R_self_other K_other`` (the partner's input, as this player weighs it,
    folded into the state cost) and input weight ``R_self_self``.
    """
    A = check_square(A, "A")
    n = A.shape[0]
    B_self = as_matrix(B_self, "B_self", (n, None))
    B_other = as_matrix(B_other, "B_other", (n, None))
    K_other = as_matrix(K_other, "K_other", (B_other.shape[1], n))
    Q = check_positive_semidefinite(Q_self, "Q_self", n)
    R = check_positive_definite(R_self_self, "R_self_self", B_self.shape[1])
    R_o = check_positive_semidefinite(R_self_other, "R_self_other", B_other.shape[1])
    Ac = A - B_other @ K_other
    P = _riccati(
        Ac,
        B_self,
        Q + K_other.T @ R_o @ K_other,
        R,
        None,
        "(A - B_other K_other, B_self)",
        discrete=False,
    )
    return BestResponse(K=np.linalg.solve(R, B_self.T @ P), P=P)


# The deprecated matrix forms: each function's matrices and the game form that replaces them.
_MATRIX_FORMS = {
    "team_optimum": (
        ("A", "B1", "B2", "Q", "R1", "R2"),
        "team_optimum(LQGame(A, B1, B2, Q, Q, R1, R2, R1, R2))",
    ),
    "best_response": (
        ("A", "B_self", "B_other", "K_other", "Q_self", "R_self_self", "R_self_other"),
        "best_response(LQGame(...), player, K_other)",
    ),
}


def _deprecated_matrices(name: str, first, args: tuple, kwargs: dict) -> tuple:
    """The matrices of the deprecated matrix form of ``name`` (:data:`_MATRIX_FORMS`), given
    positionally or by keyword, after a DeprecationWarning naming the game form; TypeError for
    anything else."""
    names, new = _MATRIX_FORMS[name]
    if first is not None:
        args = (first, *args)
    if len(args) + len(kwargs) != len(names) or set(kwargs) - set(names[len(args) :]):
        got = type(args[0]).__name__ if args else "no game"
        raise TypeError(f"{name}: game must be an LQGame, got {got}")
    warnings.warn(
        f"{name}({', '.join(names)}) is deprecated: pass the game, {new}, as the discrete "
        "functions take theirs",
        DeprecationWarning,
        stacklevel=3,
    )
    return (*args, *(kwargs[k] for k in names[len(args) :]))


def team_optimum(game=None, *args, **kwargs) -> TeamSolution:
    """Team optimum of a common-cost (coordination, Def. 1) game: ``team_optimum(game)``.

    The cost ``x'Qx + u1'R1u1 + u2'R2u2`` shared by both players is the game
    ``LQGame(A, B1, B2, Q, Q, R1, R2, R1, R2)``; a game without a common cost raises
    ValueError. One CARE on the stacked input ``[B1 B2]`` with ``R = blkdiag(R1, R2)``
    (``scipy.linalg.solve_continuous_are``); ``K = R^-1 [B1 B2]' P`` split into ``K1, K2``.
    The cost's matrices instead of the game, ``team_optimum(A, B1, B2, Q, R1, R2)``, is
    deprecated (DeprecationWarning).
    """
    if isinstance(game, LQGame):
        if args or kwargs:
            raise TypeError("team_optimum(game) takes only the game")
        return game.team_optimum()
    return _team_optimum(*_deprecated_matrices("team_optimum", game, args, kwargs))


def best_response(game=None, *args, **kwargs) -> BestResponse:
    """Player ``player``'s optimal gain against a fixed linear partner ``u_other = -K_other x``:
    ``best_response(game, player, K_other)``, as :meth:`LQGame.best_response`.

    One CARE on ``A - B_other K_other`` with the state weight
    ``Q_self + K_other' R_self_other K_other`` (the partner's input, as this player weighs it,
    folded into the state cost) and input weight ``R_self_self`` (player 1: ``B_self = B1``,
    ``Q_self = Q1``, ``R_self_self = R11``, ``R_self_other = R12``; player 2 likewise). The
    matrices instead of the game, ``best_response(A, B_self, B_other, K_other, Q_self,
    R_self_self, R_self_other)``, is deprecated (DeprecationWarning).
    """
    if isinstance(game, LQGame):
        try:
            bound = _bind_player_and_gain(*args, **kwargs)
        except TypeError:
            raise TypeError(
                "best_response(game, player, K_other) takes a player and a gain after the game"
            ) from None
        return game.best_response(*bound)
    return _best_response(*_deprecated_matrices("best_response", game, args, kwargs))


def _bind_player_and_gain(player, K_other):
    return player, K_other


_GAME_ARGS = ("A", "B1", "B2", "Q1", "Q2", "R11", "R12", "R21", "R22")


def _game_and_rest(name: str, first, rest: tuple, n_rest: int) -> tuple[LQGame, tuple]:
    """``(game, rest)`` for ``name(game, *rest)``, or for the deprecated ``name(A, B1, B2, Q1, Q2,
    R11, R12, R21, R22, *rest)`` (the game's nine matrices first; DeprecationWarning)."""
    if isinstance(first, LQGame):
        if len(rest) != n_rest:
            raise TypeError(f"{name}(game, ...) takes {n_rest} arguments after the game")
        return first, rest
    if len(rest) != len(_GAME_ARGS) - 1 + n_rest:
        raise TypeError(f"{name}: game must be an LQGame, got {type(first).__name__}")
    warnings.warn(
        f"{name}({', '.join(_GAME_ARGS)}, ...) is deprecated: pass the game, "
        f"{name}(LQGame(...), ...), as the discrete functions take theirs",
        DeprecationWarning,
        stacklevel=3,
    )
    return LQGame(first, *rest[: len(_GAME_ARGS) - 1]), rest[len(_GAME_ARGS) - 1 :]


def lq_nash(
    game=None,
    *matrices,
    initial_gains=None,
    tolerance: float = 1e-12,
    max_iterations: int = 50,
    best_response_sweeps: int = 30,
    **named_matrices,
) -> NashSolution:
    """Feedback Nash equilibrium of the two-player LQ game (coupled Riccati equations).

    Newton's method (module docstring) is tried from these stabilising starts in turn, the first
    that converges wins (``NashSolution.start`` says which):

    1. ``"sequential_best_response_1_then_2"``: player 1 best-responds to ``u2 = 0``, then
       player 2 to that (two CAREs; stabilising by construction).
    2. ``"best_response_iteration"``: from start 1, up to ``best_response_sweeps`` Gauss-Seidel
       sweeps of best responses (every iterate stabilising); they reach Newton's basin where
       start 1 alone does not (about 2% of random 4-state games). Converged sweeps are
       already a Nash pair.
    3. ``"sequential_best_response_2_then_1"``: start 1 in the other order.
    4. ``"team_optimum_of_summed_costs"``: the team optimum of ``Q1 + Q2``, ``blkdiag(R11,
       R22)`` (needs only ``(A, [B1 B2])`` stabilisable).

    Args:
        game: an :class:`LQGame` (its nine matrices instead, ``lq_nash(A, B1, ..., R22)``, is
            deprecated).
        initial_gains: a stabilising ``(K1, K2)`` to start from instead of the list above.
        tolerance: on the relative residual of each equation (see :class:`NashSolution`).
        max_iterations: Newton steps allowed per start.
        best_response_sweeps: sweeps of start 1 (0 for none).

    Raises:
        NashNotFoundError: no start converged to a stabilising solution; the message gives
            each start's reason (not stabilisable, no convergence, line search failure, or a
            non-stabilising limit).
    """
    if game is None and set(named_matrices) == set(_GAME_ARGS):  # lq_nash(A=..., ..., R22=...)
        game, matrices = named_matrices["A"], tuple(named_matrices[k] for k in _GAME_ARGS[1:])
    elif named_matrices:
        raise TypeError(f"lq_nash: unexpected keyword argument(s) {sorted(named_matrices)}")
    game, _ = _game_and_rest("lq_nash", game, matrices, 0)
    return game.nash(
        initial_gains=initial_gains,
        tolerance=tolerance,
        max_iterations=max_iterations,
        best_response_sweeps=best_response_sweeps,
    )


def policy_value_matrices(game, *args):
    """Value matrices ``(P1, P2)`` of ``u_i = -K_i x``: ``policy_value_matrices(game, K1, K2)``
    (Lyapunov equations); raises if the loop is unstable."""
    game, (K1, K2) = _game_and_rest("policy_value_matrices", game, args, 2)
    return game.policy_value_matrices(K1, K2)


def policy_cost(game, *args) -> tuple[float, float]:
    """Each player's infinite-horizon cost ``x0' P_i x0``: ``policy_cost(game, K1, K2, x0)``;
    ``+inf`` for a non-Hurwitz loop."""
    game, (K1, K2, x0) = _game_and_rest("policy_cost", game, args, 3)
    return game.policy_cost(K1, K2, x0)


def exploitability(game, *args) -> tuple[float, float]:
    """Per player, ``J_i(K_i, K_-i) - min_K J_i(K, K_-i)`` from ``x0``:
    ``exploitability(game, K1, K2, x0)``; >= 0, zero at Nash."""
    game, (K1, K2, x0) = _game_and_rest("exploitability", game, args, 3)
    return game.exploitability(K1, K2, x0)


# --- sampled data: the discrete game of a continuous one -------------------------------------


def discretize_lq_game(game: LQGame, dt: float, method: str = "exact") -> DiscreteLQGame:
    """The sampled-data game of a continuous one: inputs held constant over each step ``dt``.

    Dynamics: exact zero-order hold, ``expm([[A, B1, B2], [0, 0, 0]] dt)``. Cost, ``method``:

    - ``"exact"``: ``S_i = int_0^dt Phi(t)' blkdiag(Q_i, 0, 0) Phi(t) dt + dt blkdiag(0, R_i1,
      R_i2)`` with ``Phi(t) = expm([[A, B], [0, 0]] t)`` (Van Loan, IEEE TAC 1978), so the
      sampled cost of a held input sequence equals the continuous integral exactly. Van Loan's
      exponential is taken over a short step ``dt / 2^k`` (``k`` from ``dt ||F||_1``) and doubled
      with ``W(2t) = W(t) + Phi(t)' W(t) Phi(t)``, which stays accurate for stiff ``A``.
    - ``"rectangle"``: ``S_i = dt blkdiag(Q_i, R_i1, R_i2)``, the common first-order
      approximation (no state-input cross terms).
    """
    if not isinstance(game, LQGame):
        raise TypeError(f"game must be an LQGame, got {type(game).__name__}")
    dt = check_positive_scalar(dt, "dt")
    n, (m1, m2) = game.n, game.input_sizes
    N = n + m1 + m2
    F = np.zeros((N, N))
    F[:n] = np.hstack([game.A, game.B1, game.B2])
    input_costs = [
        dt * block_diag(np.zeros((n, n)), game.R11, game.R12),
        dt * block_diag(np.zeros((n, n)), game.R21, game.R22),
    ]
    if method == "exact":
        Phi, W = _van_loan_doubling(
            F, [block_diag(Q, np.zeros((N - n, N - n))) for Q in (game.Q1, game.Q2)], dt
        )
        S = [_sym(Wi) + Ci for Wi, Ci in zip(W, input_costs, strict=True)]
    elif method == "rectangle":
        Phi = expm(F * dt)
        S = [
            dt * block_diag(Q, np.zeros((N - n, N - n))) + C
            for Q, C in zip((game.Q1, game.Q2), input_costs, strict=True)
        ]
    else:
        raise ValueError(f"method must be 'exact' or 'rectangle', got {method!r}")
    return DiscreteLQGame(Phi[:n, :n], Phi[:n, n : n + m1], Phi[:n, n + m1 :], S[0], S[1], dt)


def _van_loan_doubling(F, weights, dt):
    """``Phi(dt)`` and ``int_0^dt Phi' W Phi`` for each weight, by Van Loan then doubling."""
    N = F.shape[0]
    k = max(0, math.ceil(math.log2(max(dt * np.linalg.norm(F, 1), 1e-300))))
    h = dt / 2**k
    integrals = []
    for W in weights:
        G = expm(np.block([[-F.T, W], [np.zeros((N, N)), F]]) * h)
        Phi = G[N:, N:]
        integrals.append(Phi.T @ G[:N, N:])
    for _ in range(k):
        integrals = [Wi + Phi.T @ Wi @ Phi for Wi in integrals]
        Phi = Phi @ Phi
    return Phi, integrals
