"""Inverse LQR for linear humans: the derived cost (5) against forward Riccati solves.

Independent references: the project's LQ game oracles (:func:`hri_games.games.best_response` on
:func:`hri_games.games.coassembly_game`, the continuous ARE; :func:`hri_games.games.
discrete_best_response` on :func:`hri_games.games.discretize_lq_game`, the sampled DARE) solved
forward with the derived weights must give back the human's gain; a gain made optimal for known
weights must give those weights back.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import block_diag

from hri_games import games
from hri_games.agents.equivalent_cost import corrective_gain, equivalent_cost
from hri_games.agents.humans import CorrectiveHuman, corrective_x
from hri_games.cost import QuadraticCost
from hri_games.model import ImpedanceModel

MODEL = ImpedanceModel.paper(2)
ROBOT_300 = np.hstack([300.0 * np.eye(2), np.zeros((2, 2))])


@pytest.mark.parametrize(
    "K, D, k1, d1",
    [(300.0, 6.0, 300.0, 0.0), (800.0, 16.0, 300.0, 0.0), (150.0, 3.0, 500.0, 2.0)],
)
def test_continuous_weights_are_exact_and_match_the_closed_form(K, D, k1, d1):
    human = CorrectiveHuman(stiffness=K, damping=D, action_mode="force", allow_unstable=True)
    robot = np.hstack([k1 * np.eye(2), d1 * np.eye(2)])
    out = equivalent_cost(human, robot, None)
    assert out.exact
    # forward: the continuous ARE of the project's game with the derived weights
    br = games.best_response(games.coassembly_game(MODEL, out.cost), 2, robot)
    np.testing.assert_allclose(br.K, corrective_gain(human), rtol=1e-7, atol=1e-9)
    # the per-axis closed form of the module docstring
    M, C, R1, R2 = 3e-3, 10.0, 1e-5, 3e-4
    q1 = R2 * (K**2 + 2 * k1 * K) - R1 * k1**2
    q2 = R2 * (D**2 + 2 * (C + d1) * D - 2 * M * K) - R1 * d1**2
    np.testing.assert_allclose(np.diag(out.cost.Q1), q1, rtol=1e-8)
    np.testing.assert_allclose(np.diag(out.cost.Q2), q2, rtol=1e-8)


@pytest.mark.parametrize("dt", [1e-3, 1e-2])
def test_sampled_zoh_recovers_the_weights_of_an_optimal_gain(dt):
    truth = QuadraticCost(Q1=[100.0, 40.0], Q2=[1.0, 0.3], R1=1e-5, R2=3e-4)
    game = games.discretize_lq_game(games.coassembly_game(MODEL, truth), dt)
    K_h = games.discrete_best_response(game, 2, ROBOT_300).K
    out = equivalent_cost(K_h, ROBOT_300, dt, hold="zoh")
    assert out.exact
    np.testing.assert_allclose(np.diag(out.cost.Q1), [100.0, 40.0], rtol=1e-6)
    np.testing.assert_allclose(np.diag(out.cost.Q2), [1.0, 0.3], rtol=1e-6)


def test_sampled_rendered_robot_recovers_the_weights_of_an_optimal_gain():
    # The robot's spring inside the step: fold it into (2) before sampling, a game whose robot
    # then plays K = 0 (its force cost K1'R1 K1 moved into the human's state weight).
    dt, truth = 1e-2, QuadraticCost(Q1=[100.0, 40.0], Q2=[1.0, 0.3], R1=1e-5, R2=3e-4)
    A, B = MODEL.state_space()
    Qh = block_diag(truth.Q1, truth.Q2) + ROBOT_300.T @ truth.R1 @ ROBOT_300
    folded = games.LQGame(A - B @ ROBOT_300, B, B, Qh, Qh, truth.R1, truth.R2, truth.R1, truth.R2)
    K_h = games.discrete_best_response(games.discretize_lq_game(folded, dt), 2, np.zeros((2, 4))).K
    out = equivalent_cost(K_h, ROBOT_300, dt, hold="continuous")
    assert out.exact
    np.testing.assert_allclose(np.diag(out.cost.Q1), [100.0, 40.0], rtol=1e-6)
    np.testing.assert_allclose(np.diag(out.cost.Q2), [1.0, 0.3], rtol=1e-6)
    # the same weights through the zoh model give a different gain: the hold matters
    assert equivalent_cost(K_h, ROBOT_300, dt, hold="zoh").gain_error > 1e-3


@pytest.mark.parametrize("dt", [1e-3, 1e-2])
def test_a_held_paper_arm_has_no_exact_cost_and_the_nearest_is_reported(dt):
    human = CorrectiveHuman(action_mode="force", dt=dt)  # 300 N/m, 6 N s/m, held
    out = equivalent_cost(human, ROBOT_300, dt, hold="zoh")
    assert not out.exact
    # the returned gain is the forward DARE optimum of the returned weights
    game = games.discretize_lq_game(games.coassembly_game(MODEL, out.cost), dt)
    np.testing.assert_allclose(games.discrete_best_response(game, 2, ROBOT_300).K, out.gain,
                               rtol=1e-6, atol=1e-9)  # fmt: skip
    # stiffness matched, damping short of 6 N s/m: no (5) cost asks for that much held damping
    np.testing.assert_allclose(np.diag(out.gain[:, :2]), 300.0, rtol=0.02)
    assert np.all(np.diag(out.gain[:, 2:]) < 3.0)
    assert out.gain_error > 0.3


def test_compliant_axis_is_near_zero_weights():
    out = equivalent_cost(corrective_x(), ROBOT_300, None)
    assert not out.exact  # the robot's force costs it R1 > 0 on Y: it would rather help
    np.testing.assert_allclose(np.diag(out.cost.Q1), [80.1, 0.0], atol=1e-6)
    assert out.gain_error < 0.05
    np.testing.assert_allclose(out.gain[0], [300.0, 0.0, 6.0, 0.0], rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"human": CorrectiveHuman(integral_gain=100.0)}, "integral_gain"),
        ({"robot_gain": np.eye(2)}, "robot_gain"),
        ({"R2": 0.0}, "R2"),
        ({"R1": -1.0}, "R1"),
        ({"hold": "foh"}, "hold"),
        ({"dt": -1e-3}, "dt"),
        ({"robot_gain": np.hstack([-2000.0 * np.eye(2), np.zeros((2, 2))])}, "human"),
        ({"model": ImpedanceModel.paper(1)}, "model"),
    ],
)
def test_bad_input_names_the_argument(kwargs, match):
    args = {"human": CorrectiveHuman(), "robot_gain": ROBOT_300, "dt": None, **kwargs}
    with pytest.raises((ValueError, TypeError), match=match):
        equivalent_cost(args.pop("human"), args.pop("robot_gain"), args.pop("dt"), **args)
