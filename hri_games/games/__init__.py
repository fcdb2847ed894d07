"""Linear-quadratic game oracles: team optimum, feedback Nash, best response, policy cost.

Two players act on ``x' = A x + B1 u1 + B2 u2``; player ``i`` pays
``J_i = int_0^inf (x' Q_i x + u1' R_i1 u1 + u2' R_i2 u2) dt``: eqs (9)-(10) of Li et al. (IROS
2015) with a quadratic state cost, ``R_ij`` being the weight player ``i`` puts on player ``j``'s
input. Policies are linear, ``u_i = -K_i x``. In :func:`coassembly_game` player 1 is the robot
(``u``) and player 2 the human (``f``).

The feedback Nash equilibrium solves the coupled algebraic Riccati equations (Engwerda, *LQ
Dynamic Optimization and Differential Games*, 2005, ch. 8), ``i = 1, 2``::

    F_i = Acl' P_i + P_i Acl + Q_i + K1' R_i1 K1 + K2' R_i2 K2 = 0,
    K_i = R_ii^-1 B_i' P_i,   Acl = A - B1 K1 - B2 K2 Hurwitz.

:func:`lq_nash` applies Newton's method to ``(P1, P2)`` (exact Jacobian by complex-step
differentiation, exact for these rational maps) with a backtracking line search that keeps a
stabilising iterate stabilising. It starts from the value matrices of a stabilising pair
(best-response sweeps, else other starts listed in :func:`lq_nash`), so without cross-coupling
its first step is Kleinman's. The equations can have several stabilising solutions; the one
returned is the one reached from that start (pass ``initial_gains`` to choose another).

Sampled data (docs/paper_notes.md, "Sampled-data caution"): with ``C_d/M_d = 3333 rad/s`` a gain
designed in continuous time need not be right when held between 1 kHz samples.
:func:`discretize_lq_game` gives the exact sampled game (ZOH dynamics, cost integrated exactly by
Van Loan's method), whose stage cost couples state and inputs; :class:`DiscreteLQGame` and the
``discrete_*`` functions solve it.

Everything here is numpy/scipy; the free functions are the documented entry points and the
methods of :class:`LQGame` / :class:`DiscreteLQGame` are thin conveniences over the same code.
"""

from hri_games.games._common import (
    BestResponse,
    NashNotFoundError,
    NashSolution,
    NoStabilisingSolutionError,
    TeamSolution,
    spectral_abscissa,
    spectral_radius,
)
from hri_games.games.coassembly import coassembly_game, reference_tracking_game
from hri_games.games.continuous import (
    LQGame,
    best_response,
    discretize_lq_game,
    exploitability,
    lq_nash,
    policy_cost,
    policy_value_matrices,
    team_optimum,
)
from hri_games.games.discrete import (
    DiscreteLQGame,
    discrete_best_response,
    discrete_exploitability,
    discrete_lq_nash,
    discrete_policy_cost,
    discrete_policy_value_matrices,
    discrete_team_optimum,
)

__all__ = [
    "BestResponse",
    "DiscreteLQGame",
    "LQGame",
    "NashNotFoundError",
    "NashSolution",
    "NoStabilisingSolutionError",
    "TeamSolution",
    "best_response",
    "coassembly_game",
    "discrete_best_response",
    "discrete_exploitability",
    "discrete_lq_nash",
    "discrete_policy_cost",
    "discrete_policy_value_matrices",
    "discrete_team_optimum",
    "discretize_lq_game",
    "exploitability",
    "lq_nash",
    "policy_cost",
    "policy_value_matrices",
    "reference_tracking_game",
    "spectral_abscissa",
    "spectral_radius",
    "team_optimum",
]
