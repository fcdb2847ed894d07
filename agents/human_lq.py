"""LQ humans: the equilibrium policy of the linearised co-assembly game, exact and noisy.

The human plays around its own target ``x_h`` on the error state ``s = [x - x_h; x']`` of
:func:`hri_games.games.coassembly_game` with its TRUE weights (cost (5) with ``e = x - x_h``).
Its gain is designed for the SAMPLED system it acts on (docs/paper_notes.md, "Sampled-data
caution"): the exact discretisation of the game at the agent's ``dt`` (:func:`hri_games.games.
discretize_lq_game`: ZOH dynamics, cost integrated exactly). A continuous-time gain fed back
every 1 ms is unstable here (the robot-human Nash pair of the paper's weights: spectral radius
about 30; see the tests).

``solution`` says which robot the human believes it plays against:

- ``"nash"``: the robot plays its own feedback Nash gain of the same game (coordination by
  default, ``robot_cost=None``; otherwise the robot's weights but the same target ``x_h``):
  ``f = -K2 s`` from :func:`hri_games.games.discrete_lq_nash`.
- ``"best_response"``: a fixed-impedance robot ``u = K_r (x_d - x)`` of known stiffness, rendered
  inside the physics step (the env's stiffness action mode), pulling towards ``x_d``. With
  ``r = x_d - x_h`` constant, the spring force is ``K_r (r - e)``: the best response is the
  static optimum ``(e*, f*)`` of cost (5) at rest (``u + f = 0``, so
  ``e* = (Q1 + K_r'(R1 + R2)K_r)^-1 K_r'(R1 + R2)K_r r``, ``f* = -K_r (r - e*)``) plus the LQ
  regulator of the deviation, ``f = f* - K2 (s - [e*; 0])``; ``K2`` is the discrete best response
  (one DARE) on the plant with the spring, the robot's effort ``u' R1 u`` folded into the state
  cost. Deviation from the infinite-horizon reading: with ``x_d != x_h`` every policy has an
  infinite cost; this is the overtaking-optimal one (the constant part telescopes).

The moving intent is treated quasi-statically (the game's target is constant). Released
(``engaged == 0``): no force.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import block_diag

from hri_games import games
from hri_games._validation import check_number, per_axis
from hri_games.agents.humans import HumanModel
from hri_games.cost import QuadraticCost
from hri_games.model import ImpedanceModel

__all__ = ["MAX_DELAY_STEPS", "MAX_REACTION_DELAY", "LQOptimalHuman", "NoisyRationalHuman"]

# Human reaction delays are 0.1-0.3 s; 5 s is a generous ceiling. The delay line keeps
# delay_steps x rows x m floats, so the steps are capped too (1e5: 1.6 MB per planar row).
MAX_REACTION_DELAY = 5.0  # s
MAX_DELAY_STEPS = 100_000

_SOLUTIONS = ("nash", "best_response")


def _check_cost(cost, name: str, m: int) -> QuadraticCost:
    """A QuadraticCost for ``m`` axes; ``None`` is the paper's (per axis, Section IV-A)."""
    if cost is None:
        return QuadraticCost.paper(m)
    if not isinstance(cost, QuadraticCost):
        raise TypeError(f"{name} must be a QuadraticCost, got {type(cost).__name__}")
    if cost.m != m:
        raise ValueError(f"{name} must have m = {m} axes, got m = {cost.m}")
    return cost


class LQOptimalHuman(HumanModel):
    """A human that plays its LQ equilibrium policy from its true cost weights (force mode).

    Args:
        cost: the human's TRUE weights, a :class:`~hri_games.cost.QuadraticCost` (Q1 in 1/m^2,
            Q2 in s^2/m^2, R1 and R2 in 1/N^2); default the paper's, Section IV-A.
        solution: ``"nash"`` (default) or ``"best_response"`` (module docstring).
        robot_cost: for ``"nash"``, the robot's weights (None = coordination, Definition 1).
        robot_stiffness: for ``"best_response"``, ``K_r`` in N/m, scalar or per axis (300), >= 0.
        model: impedance model (1) (default ``M_d = 3e-3 kg``, ``C_d = 10 N s/m`` per axis).
        force_noise_std: white motor noise added to ``f`` while engaged, std in N (default 0).
        dt: control period in s (the game is discretised at it). m: number of axes.

    Attributes:
        true_cost, theta: the weights, and Remark 1's ``[diag Q1, diag Q2, diag R1, diag R2]``,
            against which a robot's estimate of the human's cost is scored.
        gain: ``K2`` ``(m, 2m)`` in N/m and N s/m on ``s = [x - x_h; x']``.
        value_matrix: ``P`` with the sampled cost of the deviation ``s0' P s0`` (units of cost).
        robot_gain: the robot's assumed gain, on ``s`` (``"nash"``) or ``[K_r, 0]`` on
            ``[x - x_d; x']`` (``"best_response"``). game: the :class:`DiscreteLQGame` designed on.
    """

    action_modes = ("force",)

    def __init__(
        self,
        *,
        cost: QuadraticCost | None = None,
        solution: str = "nash",
        robot_cost: QuadraticCost | None = None,
        robot_stiffness=300.0,
        model: ImpedanceModel | None = None,
        force_noise_std=0.0,
        dt: float = 1e-3,
        m: int = 2,
    ) -> None:
        super().__init__(action_mode="force", dt=dt, m=m)
        self.true_cost = _check_cost(cost, "cost", self.m)
        if solution not in _SOLUTIONS:
            raise ValueError(f"solution must be one of {_SOLUTIONS}, got {solution!r}")
        self.solution = solution
        self.model = ImpedanceModel.paper(self.m) if model is None else model
        if not isinstance(self.model, ImpedanceModel) or self.model.m != self.m:
            raise ValueError(f"model must be an ImpedanceModel with m = {self.m}, got {model!r}")
        self.force_noise_std = per_axis(force_noise_std, "force_noise_std", self.m)
        if solution == "nash":
            self.robot_stiffness = None
            self._design_nash(
                None if robot_cost is None else _check_cost(robot_cost, "robot_cost", self.m)
            )
        else:
            if robot_cost is not None:
                raise ValueError(
                    "robot_cost is used by solution='nash' only; got one with "
                    "solution='best_response'"
                )
            self.robot_stiffness = per_axis(robot_stiffness, "robot_stiffness", self.m)
            self._design_best_response()

    @property
    def theta(self) -> np.ndarray:
        """Remark 1's true weights ``[diag Q1, diag Q2, diag R1, diag R2]`` (4m,)."""
        return self.true_cost.to_theta()

    def _design_nash(self, robot_cost) -> None:
        game = games.coassembly_game(self.model, self.true_cost, robot_cost)
        self.game = games.discretize_lq_game(game, self.dt)
        sol = games.discrete_lq_nash(self.game)
        self.robot_gain, self.gain = sol.K1, sol.K2
        self.value_matrix = sol.P2
        self._offset_gain = np.zeros((self.m, self.m))  # e* = 0: both regulate to x_h

    def _robot_stiffness(self) -> np.ndarray:
        """``K_r`` of the best-response solution (set whenever ``solution`` needs it)."""
        if self.robot_stiffness is None:
            raise RuntimeError("robot_stiffness is set only for solution='best_response'")
        return self.robot_stiffness

    def _design_best_response(self) -> None:
        c, m = self.true_cost, self.m
        A, B = self.model.state_space()
        Kr = np.hstack([np.diag(self._robot_stiffness()), np.zeros((m, m))])
        # The spring is part of the plant (rendered in the physics step); the human pays for
        # its force u = -Kr s through R1, integrated exactly with the state cost.
        Q_h = block_diag(c.Q1, c.Q2) + Kr.T @ c.R1 @ Kr
        game = games.LQGame(A - B @ Kr, B, B, Q_h, Q_h, c.R1, c.R2, c.R1, c.R2)
        self.game = games.discretize_lq_game(game, self.dt)
        br = games.discrete_best_response(self.game, 2, np.zeros((m, 2 * m)))
        self.gain, self.value_matrix, self.robot_gain = br.K, br.P, Kr
        W = np.diag(self._robot_stiffness()) @ (c.R1 + c.R2) @ np.diag(self._robot_stiffness())
        self._offset_gain = np.linalg.lstsq(c.Q1 + W, W, rcond=None)[0]  # e* = G r

    def set_point(self, x_d, x_h) -> tuple[np.ndarray, np.ndarray]:
        """The static optimum ``(x*, f*)`` (m, N) the policy regulates to, for ``x_d``, ``x_h``."""
        x_d, x_h = np.asarray(x_d, dtype=float), np.asarray(x_h, dtype=float)
        e_star = (x_d - x_h) @ self._offset_gain.T
        if self.robot_stiffness is None:
            return x_h + e_star, np.zeros_like(e_star)
        return x_h + e_star, -self.robot_stiffness * (x_d - x_h - e_star)

    def _force(self, obs: np.ndarray) -> np.ndarray:
        """Engaged force in N (noise included), before any delay."""
        o = self._fields(obs)
        x_star, f_star = self.set_point(o["x_d"], o["x_h"])
        s = np.concatenate([o["x"] - x_star, o["x_dot"]], axis=-1)
        f = f_star - s @ self.gain.T + self._noise(self.force_noise_std, s.shape[0])
        return o["engaged"] * f

    def _act(self, obs: np.ndarray) -> np.ndarray:
        return self._force_action(self._force(obs))


class NoisyRationalHuman(LQOptimalHuman):
    """The LQ-optimal human with motor noise and a reaction delay.

    The force of :class:`LQOptimalHuman` (noise drawn when the action is decided) goes through a
    FIFO of ``reaction_delay / dt`` control steps: the action emitted at step k is the one decided
    at step ``k - d``; the first ``d`` actions of an episode are zero (the hand has not reacted).
    The delay also postpones the release. Memory is per batch row, cleared by ``reset`` and by
    ``episode_start``; ``reset(seed=)`` seeds the noise.

    Args:
        force_noise_std: motor noise std in N (default 1.0).
        reaction_delay: in s, a whole number of control steps (default 0.1 s), at most
            :data:`MAX_REACTION_DELAY` and :data:`MAX_DELAY_STEPS` steps.
        Others: as :class:`LQOptimalHuman`.
    """

    def __init__(self, *, force_noise_std=1.0, reaction_delay: float = 0.1, dt=1e-3, **kwargs):
        super().__init__(force_noise_std=force_noise_std, dt=dt, **kwargs)
        delay = check_number(
            reaction_delay, "reaction_delay", low=0.0, high=MAX_REACTION_DELAY, unit="s"
        )
        steps = round(delay / self.dt)
        if steps > MAX_DELAY_STEPS:
            raise ValueError(
                f"reaction_delay = {delay} s is {steps} control steps of dt = {self.dt} s, more "
                f"than MAX_DELAY_STEPS = {MAX_DELAY_STEPS} (the delay line's memory): raise dt"
            )
        if delay < 0 or steps < 0 or not np.isclose(steps * self.dt, delay, rtol=1e-9, atol=0):
            raise ValueError(
                f"reaction_delay must be >= 0 and a whole number of control steps dt = {self.dt}"
                f" s, got {reaction_delay!r}"
            )
        self.reaction_delay = delay
        self.delay_steps = int(steps)

    def _act(self, obs: np.ndarray) -> np.ndarray:
        f = self._force(obs)
        if self.delay_steps:
            if "fifo" not in self._memory:
                self._head = 0  # a new episode: the ring buffer starts empty (zeros)
            fifo = self._state("fifo", (self.delay_steps,), f.shape[0])
            k = self._head
            f, fifo[k] = fifo[k].copy(), f
            self._head = (k + 1) % self.delay_steps
        return self._force_action(f)
