"""Every registered robot speaks the SB3 protocol: registry, predict's checks, evaluate_policy.

``evaluate_policy`` runs on a small Gymnasium env written here that exposes the robot's
observation layout (hri_games/interface.py) over the exact plant (model (1), ZOH at the physics
rate, stiffness actions rendered inside the physics step), and on the registered robot view
``hri_games/CoAssemblyRobot-v1`` (case 2, the default human inside).
"""

from __future__ import annotations

from typing import ClassVar

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_checker import check_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from hri_games import ROBOT_VIEW_ID
from hri_games.agents import ROBOTS, Policy, make_robot
from hri_games.agents.base import play_episode
from hri_games.cost import QuadraticCost
from hri_games.interface import MAX_ROBOT_FORCE, STIFFNESS_RANGE
from hri_games.model import ImpedanceModel, zoh_discretize
from hri_games.scenarios import get_scenario

ROBOT_NAMES = sorted(ROBOTS)
CLASSICAL = ["compliant", "fixed_impedance", "hand_guiding", "lq_nash", "stiff"]  # this issue's
CONTROL_DT = 0.01  # s, the Gym views' default control period
OBS = np.array([0.42, 0.08, 0.01, -0.02, 0.4, 0.1, 0.0, 0.0, 1.5, -0.5], dtype=np.float32)


class PointRobotEnv(gym.Env):
    """Robot view stand-in: observation ``[x, x', x_d, x_d', f_measured]`` over model (1).

    A constant target ``x_d``; the episode starts off target and a scripted human pushes along X
    with ``push_force`` N during ``push_window`` s. Reward ``-cost * dt`` of the paper's cost (5)
    (rectangle rule at the physics rate). Deterministic: no randomness at all.
    """

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(self, robot_action="force", control_dt=CONTROL_DT, physics_dt=1e-3,
                 duration=1.5, push_force=8.0, push_window=(0.3, 0.8)):  # fmt: skip
        self.robot_action = robot_action
        self.control_dt, self.physics_dt = control_dt, physics_dt
        self.substeps = round(control_dt / physics_dt)
        self.max_steps = round(duration / control_dt)
        self.push_force, self.push_window = push_force, push_window
        self.model = ImpedanceModel.paper()
        self.cost = QuadraticCost.paper()
        self.x_d = np.array([0.4, 0.1])
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (10,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._free = self._step_matrices(np.zeros(2))
        self._cache: dict[bytes, tuple] = {}

    def _step_matrices(self, stiffness):
        A, _ = self.model.state_space()
        Minv = np.linalg.inv(self.model.M)
        A = A.copy()
        A[2:, :2] = -Minv * stiffness
        B = np.zeros((4, 4))
        B[2:, :2], B[2:, 2:] = Minv * stiffness, Minv
        return zoh_discretize(A, B, self.physics_dt)

    def _obs(self):
        return np.concatenate([self.x, self.v, self.x_d, np.zeros(2), self.f]).astype(np.float32)

    def _human(self, t):
        lo, hi = self.push_window
        return np.array([self.push_force, 0.0]) if lo <= t < hi else np.zeros(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.k, self.x, self.v = 0, self.x_d + np.array([0.05, -0.03]), np.zeros(2)
        self.f = np.zeros(2)
        return self._obs(), {}

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        if self.robot_action == "stiffness":
            K = STIFFNESS_RANGE[0] + (a + 1.0) / 2.0 * (STIFFNESS_RANGE[1] - STIFFNESS_RANGE[0])
            if K.tobytes() not in self._cache:
                self._cache[K.tobytes()] = self._step_matrices(K)
            (Ad, Bd), u_ff = self._cache[K.tobytes()], np.zeros(2)
        else:
            K, (Ad, Bd), u_ff = np.zeros(2), self._free, MAX_ROBOT_FORCE * a
        cost = 0.0
        for j in range(self.substeps):
            t = self.k * self.control_dt + j * self.physics_dt
            self.f = self._human(t)
            u = u_ff + K * (self.x_d - self.x)
            cost += float(self.cost(self.x, self.v, self.x_d, u, self.f)) * self.physics_dt
            z = Ad @ np.r_[self.x, self.v] + Bd @ np.r_[self.x_d, u_ff + self.f]
            self.x, self.v = z[:2], z[2:]
        self.k += 1
        return self._obs(), -cost, False, self.k >= self.max_steps, {}


def _rollout_returns(agent, env, episodes):
    """The same episodes by hand: reset, then predict/step until the end."""
    returns = []
    for _ in range(episodes):
        agent.reset(seed=None)
        obs, _ = env.reset()
        returns.append(play_episode(agent, env, obs)[0])
    return np.array(returns)


# --- registry ---------------------------------------------------------------------------------


def test_registry_names_the_built_in_robots():
    assert set(CLASSICAL) <= set(ROBOTS)


def test_unknown_robot_name_lists_the_valid_ones():
    with pytest.raises(ValueError, match="unknown robot 'no_such_robot'") as info:
        make_robot("no_such_robot")
    for name in ROBOT_NAMES:
        assert repr(name) in str(info.value)


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_unknown_keyword_raises_type_error_naming_it(name):
    with pytest.raises(TypeError, match="not_a_parameter"):
        make_robot(name, not_a_parameter=1.0)


# --- predict ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def robots():
    return {name: make_robot(name, dt=CONTROL_DT) for name in ROBOT_NAMES}


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_robot_satisfies_the_protocol(robots, name):
    agent = robots[name]
    assert isinstance(agent, Policy)
    assert agent.role == "robot"
    assert agent.action_mode in ("force", "stiffness")
    agent.reset(seed=None)
    agent.reset(seed=123)
    action, state = agent.predict(OBS, state=None, episode_start=None, deterministic=True)
    assert state is None
    assert action.shape == (2,) and action.dtype == np.float32
    assert np.all(np.isfinite(action)) and np.all(np.abs(action) <= 1.0)
    if getattr(agent, "batched", True):
        batch, _ = agent.predict(np.stack([OBS, OBS, OBS]))
        assert batch.shape == (3, 2)
        np.testing.assert_array_equal(batch[0], action)
    if hasattr(agent, "stiffness"):
        assert np.shape(agent.stiffness) == (2,)


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_predict_rejects_an_obs_info_tuple(robots, name):
    with pytest.raises(ValueError, match="tuple"):
        robots[name].predict((OBS, {}))


@pytest.mark.parametrize("name", ROBOT_NAMES)
@pytest.mark.parametrize("shape", [(9,), (11,), (15,), (2, 3, 10), ()])
def test_predict_rejects_wrong_shapes(robots, name, shape):
    with pytest.raises(ValueError):
        robots[name].predict(np.zeros(shape, dtype=np.float32))


@pytest.mark.parametrize("name", CLASSICAL)
def test_predict_rejects_non_finite_observations(robots, name):
    bad = OBS.copy()
    bad[3] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        robots[name].predict(bad)


# --- evaluate_policy --------------------------------------------------------------------------


def test_stand_in_env_passes_sb3_check_env():
    check_env(PointRobotEnv(), warn=True)


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_evaluate_policy_on_the_exact_plant(name):
    agent = make_robot(name, dt=CONTROL_DT)
    env = PointRobotEnv(robot_action=agent.action_mode)
    returns, lengths = evaluate_policy(
        agent, Monitor(env), n_eval_episodes=2, deterministic=True, return_episode_rewards=True
    )
    assert lengths == [env.max_steps] * 2
    assert np.all(np.isfinite(returns)) and np.all(np.array(returns) < 0.0)
    # SB3's batched path (VecEnv, episode_start flags) gives exactly the hand-run episodes.
    np.testing.assert_allclose(returns, _rollout_returns(agent, env, 2), atol=1e-6)  # Monitor: 6 dp


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_evaluate_policy_on_the_registered_robot_view(name):
    # hri_games/CoAssemblyRobot-v1: the first 6 s of case 2 (the human pushes from t = 2 s) with
    # the default "corrective" human, 100 Hz control.
    agent = make_robot(name, dt=CONTROL_DT)
    scenario = get_scenario("case2").with_changes(duration=6.0)
    kwargs = {"robot_action": agent.action_mode, "randomize": False, "scenario": scenario}
    venv = DummyVecEnv([lambda: Monitor(gym.make(ROBOT_VIEW_ID, **kwargs))])
    venv.seed(5)
    returns, lengths = evaluate_policy(
        agent, venv, n_eval_episodes=1, deterministic=True, return_episode_rewards=True
    )
    venv.close()
    env = gym.make(ROBOT_VIEW_ID, **kwargs)
    horizon = round(scenario.duration / CONTROL_DT)
    assert lengths == [horizon]  # no safety termination
    agent.reset(seed=None)
    obs, _ = env.reset(seed=5)
    total, done = 0.0, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(agent.predict(obs)[0])
        total += reward
        done = terminated or truncated
    env.close()
    assert np.isfinite(total) and total < 0.0
    np.testing.assert_allclose(returns, [total], atol=1e-6)  # Monitor rounds to 6 dp


class _CountingEnv:
    """Rewards 1, 2, 3, ... for the actions seen; ends after ``length`` steps, terminated or
    truncated."""

    def __init__(self, length, terminate):
        self.length, self.terminate, self.actions = length, terminate, []

    def step(self, action):
        self.actions.append(float(action[0]))
        k = len(self.actions)
        end = k >= self.length
        terminated, truncated = end and self.terminate, end and not self.terminate
        return np.array([float(k)]), float(k), terminated, truncated, {}


class _EchoPolicy:
    def __init__(self):
        self.flags = []

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.flags.append(deterministic)
        return np.asarray(observation) * 10.0, None


@pytest.mark.parametrize("terminate", [True, False])
def test_play_episode_sums_the_rewards_and_reports_a_termination(terminate):
    env, policy = _CountingEnv(4, terminate), _EchoPolicy()
    total, terminated = play_episode(policy, env, np.array([0.5]), deterministic=False)
    assert total == 1 + 2 + 3 + 4 and terminated is terminate
    assert env.actions == [5.0, 10.0, 20.0, 30.0]  # each action from the latest observation
    assert policy.flags == [False] * 4
