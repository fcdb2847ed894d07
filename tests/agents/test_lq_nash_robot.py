"""LQNashRobot: the oracle gain against independent solvers, and its simulated cost.

The closed loop runs on model (1) integrated exactly (:func:`hri_games.model.zoh_discretize`), the
robot's force held over each control step; the continuous cost (5) is integrated along the exact
intra-step trajectory by Simpson's rule on a fine grid (``scipy.integrate.simpson``), so the
simulated cost is independent of the Van Loan cost discretisation the oracle is designed with.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import simpson
from scipy.linalg import block_diag, solve_continuous_are, solve_discrete_are

from hri_games.agents import make_human, make_robot
from hri_games.agents.lq_nash import LQNashRobot
from hri_games.cost import QuadraticCost
from hri_games.envs import coassembly_v1
from hri_games.games import discrete_lq_nash, discrete_policy_cost, discrete_team_optimum
from hri_games.interface import MAX_ROBOT_FORCE
from hri_games.model import ImpedanceModel, zoh_discretize
from hri_games.scenarios import Intervention, Scenario

MODEL = ImpedanceModel.paper()
PAPER = QuadraticCost.paper()
# A general-sum robot: the human's state weights, its own effort 10x dearer, the human's 3x.
# (Robots that disagree on Q1 : Q2 can leave the sampled game without a Nash solution: see
# hri_games/agents/lq_nash.py.)
ROBOT_COST = QuadraticCost(Q1=100.0, Q2=1.0, R1=1e-4, R2=1e-3, m=2)
X_D = np.array([0.4, 0.1])  # m, a constant target (the game's linearisation)
E0 = np.array([0.03, -0.02, 0.1, 0.05])  # initial error [x - x_d; x'] (m, m/s)


def _grid_transitions(dt: float):
    """Exact ``(Phi(tau), Gamma(tau))`` on a Simpson grid over one step (h <= 20 us)."""
    n_sub = 2 * math.ceil(dt / 4e-5)
    h = dt / n_sub
    A, B = MODEL.state_space()
    Ah, Bh = zoh_discretize(A, B, h)
    Phi, Gam = [np.eye(4)], [np.zeros((4, 2))]
    for _ in range(n_sub):  # semigroup: Phi((j+1)h) = Ah Phi(jh), Gamma((j+1)h) = Ah Gamma + Bh
        Phi.append(Ah @ Phi[-1])
        Gam.append(Ah @ Gam[-1] + Bh)
    return np.array(Phi), np.array(Gam), h


def simulate_costs(robot, human_gain, costs, *, e0=E0, duration=2.0):
    """Run robot (observations) + LQ human ``f = -K_h e`` (or 0); integrate each cost (5).

    Returns the integrated costs, the final error and the robot forces (T, m).
    """
    dt = robot.dt
    Phi, Gam, h = _grid_transitions(dt)
    e = np.array(e0, dtype=float)
    totals = np.zeros(len(costs))
    forces = []
    for _ in range(round(duration / dt)):
        obs = np.concatenate([X_D + e[:2], e[2:], X_D, np.zeros(2), np.zeros(2)])
        if human_gain is not None:
            f = -human_gain @ e
            obs[8:] = f
        else:
            f = np.zeros(2)
        u = MAX_ROBOT_FORCE * np.asarray(robot.predict(obs)[0], dtype=float)
        path = Phi @ e + Gam @ (u + f)  # (n_sub + 1, 4) exact intra-step states
        for i, c in enumerate(costs):
            y = c(path[:, :2], path[:, 2:], np.zeros(2), u, f)  # target 0 in error coordinates
            totals[i] += simpson(y, dx=h)
        e = path[-1]
        forces.append(u)
    return totals, e, np.array(forces)


# --- the gain ---------------------------------------------------------------------------------


@pytest.mark.parametrize("dt", [1e-3, 1e-2])
def test_coordination_nash_equals_team_and_stabilises_the_zoh_plant(dt):
    # Common cost: the stabilising team optimum (one DARE) is the unique stabilising Nash
    # equilibrium (coupled Newton); two solvers, one answer.
    nash = LQNashRobot(dt=dt)
    team = LQNashRobot(dt=dt, solution="team")
    np.testing.assert_allclose(nash.gain, team.gain, rtol=1e-6, atol=1e-6 * team.stiffness[0])
    np.testing.assert_array_equal(team.gain, discrete_team_optimum(team.game).K1)
    np.testing.assert_array_equal(team.stiffness, np.diag(team.gain[:, :2]))
    Ad, Bd = MODEL.discretize(dt)  # the model's own exact ZOH, not the game's
    for K_h in (team.human_gain, np.zeros((2, 4))):  # with the LQ human and without
        assert np.max(np.abs(np.linalg.eigvals(Ad - Bd @ (team.gain + K_h)))) < 1.0


def test_general_sum_nash_gains_are_mutual_best_responses():
    robot = LQNashRobot(robot_cost=ROBOT_COST)
    np.testing.assert_array_equal(robot.gain, discrete_lq_nash(robot.game).K1)
    game, n = robot.game, 4
    gains = {1: robot.gain, 2: robot.human_gain}
    for player, S, B_self, B_other in (
        (1, game.S1, game.B1, game.B2),
        (2, game.S2, game.B2, game.B1),
    ):
        K_other = gains[3 - player]
        # Substitute u_other = -K_other x into w = [x; u1; u2], then one DARE (scipy).
        E = np.zeros((n + 4, n + 2))
        E[:n, :n] = np.eye(n)
        own, other = (slice(4, 6), slice(6, 8)) if player == 1 else (slice(6, 8), slice(4, 6))
        E[own, n:] = np.eye(2)
        E[other, :n] = -K_other
        T = E.T @ S @ E
        Ac = game.A - B_other @ K_other
        P = solve_discrete_are(Ac, B_self, T[:n, :n], T[n:, n:], s=T[:n, n:])
        K = np.linalg.solve(T[n:, n:] + B_self.T @ P @ B_self, B_self.T @ P @ Ac + T[:n, n:].T)
        np.testing.assert_allclose(gains[player], K, rtol=1e-7, atol=1e-7 * np.abs(K).max())
    Ad, Bd = MODEL.discretize(1e-3)
    assert np.max(np.abs(np.linalg.eigvals(Ad - Bd @ (robot.gain + robot.human_gain)))) < 1.0
    assert not np.allclose(robot.gain, LQNashRobot().gain)  # the robot's own weights matter


def test_sampled_design_versus_continuous_design():
    # Continuous team optimum by scipy's CARE on the paper's game, per axis closed form
    # K_p = sqrt(Q1 r) / R1 with r = (1/R1 + 1/R2)^-1 (the (1,1) entry of the CARE).
    A, B = MODEL.state_space()
    Bs = np.hstack([B, B])
    R = block_diag(PAPER.R1, PAPER.R2)
    P = solve_continuous_are(A, Bs, block_diag(PAPER.Q1, PAPER.Q2), R)
    K_cont = np.linalg.solve(R, Bs.T @ P)
    r = 1.0 / (1.0 / 1e-5 + 1.0 / 3e-4)
    np.testing.assert_allclose(np.diag(K_cont[:2, :2]), math.sqrt(100.0 * r) / 1e-5, rtol=1e-9)
    # docs/paper_notes.md, item 9: the continuous team stiffness (~3111 N/m) is far above 300 N/m...
    assert np.all(np.diag(K_cont[:2, :2]) > 10 * 300.0)
    # ...and the sampled design converges to it as dt -> 0 (the fast pole is ~1.1e5 rad/s).
    np.testing.assert_allclose(
        LQNashRobot(dt=1e-7, solution="team").gain, K_cont[:2], rtol=0.01, atol=1.0
    )
    # At 1 kHz the continuous gain is violently unstable on the exact ZOH plant; the sampled
    # design is stable and keeps the continuous loop's slow pole (~ -10 rad/s).
    Ad, Bd = MODEL.discretize(1e-3)
    assert np.max(np.abs(np.linalg.eigvals(Ad - Bd @ (K_cont[:2] + K_cont[2:])))) > 10.0
    robot = LQNashRobot(dt=1e-3, solution="team")
    z = np.linalg.eigvals(Ad - Bd @ (robot.gain + robot.human_gain))
    slow_discrete = np.max(np.log(np.abs(z))) / 1e-3
    slow_continuous = np.max(np.linalg.eigvals(A - Bs @ K_cont).real)
    np.testing.assert_allclose(slow_discrete, slow_continuous, rtol=1e-4)
    assert robot.stiffness[0] < 300.0  # so the sampled oracle is not "stiff"; see the docstring


# --- simulated cost = predicted cost ----------------------------------------------------------


@pytest.mark.parametrize("dt", [1e-3, 1e-2])
def test_team_simulated_cost_matches_policy_cost(dt):
    robot = LQNashRobot(dt=dt, solution="team")
    for K_h in (robot.human_gain, np.zeros((2, 4))):  # the human's team part, or no force
        (simulated,), e_end, _ = simulate_costs(robot, K_h, [PAPER])
        _, predicted = discrete_policy_cost(robot.game, robot.gain, K_h, E0)
        np.testing.assert_allclose(simulated, predicted, rtol=1e-6)
        assert np.max(np.abs(e_end)) < 1e-8
        if K_h is robot.human_gain:  # the pair reaches the team optimum e0' P e0
            np.testing.assert_allclose(simulated, E0 @ robot.solution.P @ E0, rtol=1e-6)


def test_nash_simulated_costs_match_policy_cost_for_both_players():
    robot = LQNashRobot(robot_cost=ROBOT_COST)
    simulated, _, _ = simulate_costs(robot, robot.human_gain, [ROBOT_COST, PAPER])
    predicted = discrete_policy_cost(robot.game, robot.gain, robot.human_gain, E0)
    np.testing.assert_allclose(simulated, predicted, rtol=1e-6)


def test_force_clip_binds_for_a_stiff_oracle_and_costs_more_than_the_optimum():
    # Without the velocity weight the sampled team stiffness is ~2700 N/m at 1 kHz: the 100 N
    # clip binds beyond a few cm of error. The clipped robot still converges with the LQ human,
    # but the pair no longer reaches the team optimum (a lower bound over all joint policies).
    cost = QuadraticCost(Q1=100.0, Q2=0.0, R1=1e-5, R2=3e-4, m=2)
    robot = LQNashRobot(human_cost=cost, solution="team")
    assert np.all(robot.saturation_error < 0.05)
    e0 = np.array([0.2, -0.1, 0.0, 0.0])
    (simulated,), e_end, u = simulate_costs(robot, robot.human_gain, [cost], e0=e0)
    assert np.all(np.abs(u) <= MAX_ROBOT_FORCE)
    assert np.any(np.abs(u) == MAX_ROBOT_FORCE)  # the clip bound
    assert np.max(np.abs(e_end)) < 1e-8
    optimum = e0 @ robot.solution.P @ e0
    assert simulated > 1.05 * optimum


# --- construction -----------------------------------------------------------------------------


def test_lq_nash_robot_rejects_bad_arguments():
    with pytest.raises(ValueError, match="solution"):
        LQNashRobot(solution="stackelberg")
    with pytest.raises(ValueError, match="robot_cost"):
        LQNashRobot(solution="team", robot_cost=ROBOT_COST)
    with pytest.raises(ValueError, match="model"):
        LQNashRobot(model=ImpedanceModel(mass=1.0, damping=1.0, m=3))
    with pytest.raises(TypeError, match="human_cost"):
        LQNashRobot(human_cost="paper")
    with pytest.raises(ValueError, match="dt"):
        LQNashRobot(dt=-1e-3)
    with pytest.raises(TypeError, match="gain"):
        make_robot("lq_nash", gain=np.zeros((2, 4)))


def test_lq_nash_robot_other_axis_counts():
    robot = LQNashRobot(m=3)
    assert robot.gain.shape == (3, 6)
    action, _ = robot.predict(np.zeros((4, 15)))
    assert action.shape == (4, 3) and np.all(action == 0.0)


# --- through the CoAssembly env ---------------------------------------------------------------


def _hold_scenario(duration=1.5):
    """A constant target with the human's hand on the end-effector throughout (x_h = x_d)."""
    point = tuple(map(float, X_D))
    return Scenario(
        name="hold",
        via_points=(point,),
        move_durations=(),
        rest_durations=(duration,),
        duration=duration,
        intervention=Intervention(target=point, start=0.0, move_time=0.1, release=duration),
    )


def _env_episode_cost(robot, human, physics_dt):
    env = coassembly_v1.parallel_env(
        scenario=_hold_scenario(), robot_action="force", human_action="force",
        physics_dt=physics_dt, control_dt=robot.dt,
    )  # fmt: skip
    obs, infos = env.reset(seed=7, options={"initial_offset": 0.05})
    e0 = np.r_[infos["robot"]["x"] - infos["robot"]["x_d"], infos["robot"]["x_dot"]]
    total = 0.0
    while env.agents:
        actions = {"robot": robot.predict(obs["robot"])[0], "human": human.predict(obs["human"])[0]}
        obs, rewards, _, _, infos = env.step(actions)
        total -= rewards["human"]
    env.close()
    return total, e0


def test_env_episode_cost_with_the_lq_human_matches_policy_cost():
    # The robot and the "lq_optimal" human (another module, same equilibrium) in the env. The
    # env integrates cost (5) by the rectangle rule at the physics rate: first order in
    # physics_dt, so the episode cost converges to the exact prediction as physics_dt -> 0.
    robot = LQNashRobot(dt=0.01)
    human = make_human("lq_optimal", dt=0.01)
    np.testing.assert_allclose(human.gain, robot.human_gain, rtol=1e-9, atol=1e-12)
    errors = []
    for physics_dt in (1e-3, 1e-4):
        cost, e0 = _env_episode_cost(robot, human, physics_dt)
        predicted = discrete_policy_cost(robot.game, robot.gain, robot.human_gain, e0)[1]
        errors.append(abs(cost - predicted) / predicted)
    assert errors[0] < 0.01
    assert errors[1] < errors[0] / 5.0
