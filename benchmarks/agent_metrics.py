"""Metrics read off the agents at the end of an episode: cost estimation and exploitability.

=================================  =====  =======================================================
metric                             unit   definition
=================================  =====  =======================================================
``cost_estimation_error``          1      ``||theta_hat - theta|| / ||theta||``: the robot's
                                          estimate (``estimated_cost``) of Remark 1's weights
                                          ``[diag Q1, diag Q2, diag R1, diag R2]`` against the
                                          human's true ``theta``, at the episode's end
``cost_estimation_max_rel_error``  1      ``max_i |theta_hat_i - theta_i| / |theta_i|`` (the
                                          weights span 7 decades, so the norm is dominated by Q1)
``exploitability_robot``           s      robot's cost minus its best-response cost on the
                                          linearised game, from ``e0`` (below); 0 at Nash
``exploitability_human``           s      the same for the human
=================================  =====  =======================================================

NaN where it does not apply: estimation needs a robot with ``estimated_cost`` (a
:class:`~hri_games.cost.QuadraticCost` or a ``(4m,)`` vector) and a human with ``theta``, or a
corrective arm with exact equivalent weights (:func:`hri_games.benchmarks.estimation.true_theta`:
continuous-time inverse LQR against the 300 N/m design spring; none for an arm with integral
action or a compliant axis).
Exploitability needs linear policies on ``e = [x - x_d; x']``: a robot with ``gain`` (``u = -K1
e``) or a fixed ``stiffness`` (``K1 = [diag K, diag D]`` with its ``damping``, if any) and a
human with ``gain`` (``f = -K2 e``). Only :class:`~hri_games.agents.impedance.FixedImpedance`
counts as fixed: the adaptive and hand-guiding robots expose a ``stiffness`` that varies.

The game is :func:`hri_games.games.coassembly_game` (coordination: both players on the human's
weights, its ``true_cost`` if it has one, else the paper's), with the paper's model ``M_d = 3 g``,
``C_d = 10 N s/m``, discretised exactly at the cell's control period (the sampled system the
agents' gains are designed for; a spring the env renders inside the physics step is thereby
treated as sampled, an approximation). ``e0 = [0.1, 0.1, 0, 0]`` (m, m/s): a 10 cm offset per
axis at rest, the size of the case-2 correction.
"""

from __future__ import annotations

import numpy as np

from hri_games import games
from hri_games.agents.humans import CorrectiveHuman
from hri_games.cost import QuadraticCost
from hri_games.model import ImpedanceModel

__all__ = ["EXPLOITABILITY_OFFSET", "agent_metrics", "estimation_error", "linear_robot_gain"]

EXPLOITABILITY_OFFSET = 0.1  # m, initial position error per axis of e0


def _theta(value) -> np.ndarray:
    if isinstance(value, QuadraticCost):
        return value.to_theta()
    return np.asarray(value, dtype=float).reshape(-1)


def estimation_error(estimate, truth) -> tuple[float, float]:
    """Relative norm error and largest elementwise relative error of Remark 1's weights."""
    theta_hat, theta = _theta(estimate), _theta(truth)
    if theta_hat.shape != theta.shape:
        raise ValueError(
            f"estimated weights have shape {theta_hat.shape}, true weights {theta.shape}"
        )
    norm = float(np.linalg.norm(theta_hat - theta) / np.linalg.norm(theta))
    with np.errstate(divide="ignore", invalid="ignore"):
        worst = float(np.max(np.abs(theta_hat - theta) / np.abs(theta)))
    return norm, worst


def linear_robot_gain(robot, m: int) -> np.ndarray | None:
    """``K1`` (m, 2m) on ``[x - x_d; x']`` if the robot's policy is linear and fixed, else None."""
    if hasattr(robot, "estimated_cost"):
        return None
    gain = getattr(robot, "gain", None)
    if gain is not None:
        gain = np.asarray(gain, dtype=float)
        return gain if gain.shape == (m, 2 * m) else None
    from hri_games.agents.impedance import FixedImpedance  # hand guiding switches: not linear

    if not isinstance(robot, FixedImpedance):
        return None
    stiffness = robot.stiffness
    damping = np.broadcast_to(np.asarray(getattr(robot, "damping", 0.0), dtype=float), (m,))
    return np.hstack([np.diag(np.broadcast_to(stiffness, (m,))), np.diag(damping)])


def exploitability(robot, human, dt: float, m: int) -> tuple[float, float]:
    """``(robot, human)`` exploitability on the sampled linearised game, NaN if not linear."""
    nan = (float("nan"), float("nan"))
    K1 = linear_robot_gain(robot, m)
    K2 = getattr(human, "gain", None)
    if K1 is None or K2 is None or np.shape(K2) != (m, 2 * m):
        return nan
    cost = getattr(human, "true_cost", None)
    cost = cost if isinstance(cost, QuadraticCost) else QuadraticCost.paper(m)
    model = ImpedanceModel.paper(m)
    game = games.discretize_lq_game(games.coassembly_game(model, cost), dt)
    e0 = np.concatenate([np.full(m, EXPLOITABILITY_OFFSET), np.zeros(m)])
    try:
        return games.discrete_exploitability(game, K1, np.asarray(K2, dtype=float), e0)
    except (ValueError, np.linalg.LinAlgError):
        return nan


def _true_theta(human):
    """The human's ``theta``, or a corrective arm's exact equivalent weights (None without)."""
    truth = getattr(human, "theta", None)
    if truth is not None or not isinstance(human, CorrectiveHuman):
        return truth
    from hri_games.benchmarks.estimation import true_theta  # imports the env: only when needed

    try:
        return true_theta(human)
    except ValueError:  # integral action, a compliant axis, or not two axes: no exact truth
        return None


def agent_metrics(robot, human, dt: float, m: int) -> dict[str, float]:
    """The metrics of the module docstring for one episode's agents (at its end)."""
    nan = float("nan")
    out = {"cost_estimation_error": nan, "cost_estimation_max_rel_error": nan}
    estimate, truth = getattr(robot, "estimated_cost", None), _true_theta(human)
    if estimate is not None and truth is not None:
        try:
            err = estimation_error(estimate, truth)
        except ValueError:
            err = (nan, nan)
        out["cost_estimation_error"], out["cost_estimation_max_rel_error"] = err
    out["exploitability_robot"], out["exploitability_human"] = exploitability(robot, human, dt, m)
    return out
