"""The LQ-game oracle robot: the exact Nash (or team-optimal) gain of the linearised game.

The robot knows the human's TRUE cost weights (5) and plays its part of the feedback Nash
equilibrium of the linear-quadratic game of Li et al. (IROS 2015), eqs (9)-(10), built by
:func:`hri_games.games.coassembly_game` in error coordinates ``e = [x - x_d; x']`` (a constant
target, ``F = 0`` in eq (3)): ``u = -K e``. It is the benchmark's oracle, what the adaptive law
(13)-(21) would converge to if it learnt the exact weights and value function.

Sampled-data design (docs/paper_notes.md, "Sampled-data caution"). The gain is designed for the
SAMPLED system the agent acts on: the exact zero-order-hold game at the agent's ``dt``
(:func:`hri_games.games.discretize_lq_game`, cost integrated exactly), solved by
:func:`~hri_games.games.discrete_lq_nash` or :func:`~hri_games.games.discrete_team_optimum`.
This matters a great deal for the paper's model: the continuous-time team gain (about
3111 N/m and 302 N s/m per axis with the paper's weights, docs/paper_notes.md, item 9) places a
closed-loop pole near -1.1e5 rad/s, and applied at 1 kHz it is violently unstable (spectral radius
about 30). The sampled design keeps the slow closed-loop pole (about -10 rad/s) with a much smaller
position gain: about 116 N/m at 1 kHz and 94 N/m at 100 Hz. Its ``stiffness`` is therefore
*not* the "far above 300 N/m" of the continuous design; the tests measure both.

Saturation: the action is ``u / MAX_ROBOT_FORCE`` clipped to [-1, 1] per axis, so ``|u|``
saturates at 100 N, for position errors beyond ``saturation_error = MAX_ROBOT_FORCE / K_p``
per axis (about 0.86 m at 1 kHz with the paper's weights, larger than the workspace, so the
clip does not bind there; with lighter velocity weights it does, see the tests). While it binds
the robot no longer plays the equilibrium and its cost exceeds the LQ prediction.

Existence: in a general-sum game both players push through the same force channel
(``B1 = B2``). When the robot's weights disagree with the human's on the balance of ``Q1`` and
``Q2``, best-response iteration of the sampled game turns into a tug of war (gains of opposite
signs growing past 1e5 N/m) and no stabilising Nash solution may be found: the solver's
:class:`~hri_games.games.NashNotFoundError` is raised, naming what was tried.

Moving targets: the linearisation holds ``x_d`` constant, and cost (5) weighs ``x'`` rather
than ``x' - x_d'``, so the observation's ``x_d_dot`` is not used and the robot lags a moving
``x_d`` by about ``(C_d + K_v) x_d' / K_p`` (deviation from pure tracking, faithful to (5)).
"""

from __future__ import annotations

import numpy as np

from hri_games._validation import check_positive_scalar
from hri_games.agents.base import Agent
from hri_games.cost import QuadraticCost
from hri_games.games import (
    coassembly_game,
    discrete_lq_nash,
    discrete_team_optimum,
    discretize_lq_game,
)
from hri_games.interface import MAX_ROBOT_FORCE
from hri_games.model import ImpedanceModel

__all__ = ["LQNashRobot"]

SOLUTIONS = ("nash", "team")


class LQNashRobot(Agent):
    """Oracle robot ``u = -K [x - x_d; x']`` from the sampled LQ game, force action mode.

    Args:
        human_cost: the human's true weights (:class:`~hri_games.cost.QuadraticCost`); default
            the paper's (Section IV-A).
        robot_cost: the robot's weights for a general-sum game; ``None`` = coordination
            (Definition 1): the robot uses the human's cost.
        solution: ``"nash"`` (feedback Nash of the discrete game) or ``"team"`` (team optimum of
            the human's cost; needs ``robot_cost=None``). In a coordination game the two
            coincide: the stabilising team solution is the unique stabilising Nash one.
        model: the :class:`~hri_games.model.ImpedanceModel` (1); default the paper's.
        dt: control period in s, the sample time the gain is designed for (match the env's
            ``control_dt``).
        m: number of axes.

    Attributes:
        gain: ``K`` (m, 2m), ``u = -K e`` (N per m and per m/s).
        human_gain: the human's equilibrium gain ``K_h`` (m, 2m), ``f = -K_h e``, the part an
            LQ human plays in the same equilibrium.
        game: the :class:`~hri_games.games.DiscreteLQGame` solved (for policy costs).
        solution: the solver's result (value matrices ``P``, ``P1``/``P2``).

    Stateless: batched observations ``(N, 5m)`` are supported.
    """

    role = "robot"
    action_mode = "force"

    def __init__(
        self,
        *,
        human_cost: QuadraticCost | None = None,
        robot_cost: QuadraticCost | None = None,
        solution: str = "nash",
        model: ImpedanceModel | None = None,
        dt: float = 1e-3,
        m: int = 2,
    ) -> None:
        super().__init__(m=m)
        self.m = m
        self.dt = check_positive_scalar(dt, "dt")
        if solution not in SOLUTIONS:
            raise ValueError(f"solution must be one of {SOLUTIONS}, got {solution!r}")
        if solution == "team" and robot_cost is not None:
            raise ValueError(
                "solution='team' optimises the human's cost (coordination): robot_cost must be "
                "None; use solution='nash' for a general-sum game"
            )
        self.model = ImpedanceModel.paper(m) if model is None else model
        if getattr(self.model, "m", None) != m:
            raise ValueError(f"model must have m = {m} axes, got {getattr(self.model, 'm', None)}")
        self.human_cost = QuadraticCost.paper(m) if human_cost is None else human_cost
        self.robot_cost = robot_cost
        self.solution_kind = solution
        self.game = discretize_lq_game(
            coassembly_game(self.model, self.human_cost, robot_cost), self.dt
        )
        self.solution = (
            discrete_team_optimum(self.game) if solution == "team" else discrete_lq_nash(self.game)
        )
        self._K = np.array(self.solution.K1, dtype=float)
        self._K_h = np.array(self.solution.K2, dtype=float)

    @property
    def gain(self) -> np.ndarray:
        """``K`` (m, 2m): ``u = -K [x - x_d; x']`` (a copy)."""
        return self._K.copy()

    @property
    def human_gain(self) -> np.ndarray:
        """The human's equilibrium gain ``K_h`` (m, 2m): ``f = -K_h [x - x_d; x']`` (a copy)."""
        return self._K_h.copy()

    @property
    def stiffness_matrix(self) -> np.ndarray:
        """The position block ``K_p = K[:, :m]`` (N/m)."""
        return self._K[:, : self.m].copy()

    @property
    def stiffness(self) -> np.ndarray:
        """The implied stiffness: the diagonal of the position block, N/m per axis."""
        return np.diag(self._K[:, : self.m]).copy()

    @property
    def velocity_gain(self) -> np.ndarray:
        """The velocity block ``K_v = K[:, m:]`` (N s/m), damping on top of ``C_d``."""
        return self._K[:, self.m :].copy()

    @property
    def saturation_error(self) -> np.ndarray:
        """Per axis, the position error (m) beyond which ``|u|`` alone hits MAX_ROBOT_FORCE."""
        with np.errstate(divide="ignore"):
            return MAX_ROBOT_FORCE / np.abs(self.stiffness)

    def error(self, obs: np.ndarray) -> np.ndarray:
        """``e = [x - x_d; x']`` (N, 2m) of a batch of robot observations."""
        fields = self.layout.split(obs)
        return np.concatenate([fields["x"] - fields["x_d"], fields["x_dot"]], axis=-1)

    def _act(self, obs: np.ndarray) -> np.ndarray:
        u = -self.error(obs) @ self._K.T
        return np.clip(u / MAX_ROBOT_FORCE, -1.0, 1.0)  # documented saturation at 100 N
