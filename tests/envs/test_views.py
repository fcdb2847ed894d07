"""Single-agent views and the registered ids, through Gymnasium's and SB3's checkers."""

import pickle

import gymnasium as gym
import numpy as np
import pettingzoo
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import hri_games
from hri_games.agents import make_human
from hri_games.agents.partnered import robot_view
from hri_games.envs import coassembly_v1
from hri_games.envs.views import SingleAgentView

# The checkers advise against unbounded Boxes: position, velocity and force have no bound here.
pytestmark = pytest.mark.filterwarnings("ignore:.*infinity")

IDS = [hri_games.ROBOT_VIEW_ID, hri_games.HUMAN_VIEW_ID]


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_and_sb3_checkers(env_id):
    env = gym.make(env_id)
    gym_check_env(env.unwrapped, skip_render_check=True)  # "human" needs a display
    sb3_check_env(env.unwrapped)
    env.close()


def test_view_defaults_and_partner_modes():
    robot = gym.make(hri_games.ROBOT_VIEW_ID).unwrapped
    config = robot.env.config
    assert (config.robot_action, config.control_dt, config.randomize) == ("stiffness", 0.01, True)
    assert config.human_action == robot.partner_policy.action_mode == "impedance"
    human = gym.make(hri_games.HUMAN_VIEW_ID, robot_kwargs={"action_mode": "force"}).unwrapped
    assert human.env.config.robot_action == "force" and human.partner_policy.dt == 0.01
    with pytest.raises(ValueError, match="human_action='force' contradicts"):
        gym.make(hri_games.ROBOT_VIEW_ID, human_action="force")


def test_pettingzoo_registry():
    env = pettingzoo.make("parallel", hri_games.PARALLEL_ID, scenario="case1")
    assert isinstance(env, coassembly_v1.raw_env) and env.config.scenario.name == "case1"
    aec = pettingzoo.make("aec", hri_games.PARALLEL_ID)
    aec.reset(seed=0)
    assert aec.agent_selection == "robot"
    hri_games.register_envs()  # idempotent: no override warning, same spec
    assert hri_games.PARALLEL_ID in pettingzoo.parallel_registry


class Duck:
    """A tiny duck-typed partner: predict only (no reset), like an SB3 model."""

    def __init__(self):
        self.calls = []

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.calls.append((observation.shape, bool(episode_start[0]), deterministic))
        return np.array([0.0, 0.0, -1.0, -1.0], np.float32), state


def test_view_with_a_duck_typed_partner():
    partner = Duck()
    view = SingleAgentView(coassembly_v1.parallel_env(control_dt=0.01), "robot", partner)
    obs, info = view.reset(seed=0)
    for _ in range(3):
        obs, reward, _, _, info = view.step(np.zeros(2, np.float32))
    assert partner.calls == [((15,), True, True), ((15,), False, True), ((15,), False, True)]
    assert obs.shape == (10,) and info["human_stiffness"].tolist() == [0.0, 0.0]
    assert reward == -info["cost"] and view.state().shape == (29,)
    with pytest.raises(TypeError, match="partner_policy must have a predict"):
        SingleAgentView(coassembly_v1.parallel_env(), "robot", object())


def trajectory(env, seed, steps=60):
    out = [env.reset(seed=seed)[0]]
    for _ in range(steps):
        out.append(env.step(np.full(env.action_space.shape, 0.1, np.float32))[0])
    return np.array(out)


def test_seeded_views_reproduce_with_a_noisy_partner():
    kw = dict(human_kwargs={"force_noise_std": 2.0}, force_noise_std=0.5)
    a, b = robot_view(**kw), robot_view(**kw)
    np.testing.assert_array_equal(trajectory(a, 3), trajectory(b, 3))
    assert not np.array_equal(trajectory(a, 3), trajectory(a, 4))


def test_pickled_view_is_recreated_from_its_arguments():
    view = gym.make(hri_games.ROBOT_VIEW_ID, human="corrective", scenario="case1").unwrapped
    clone = pickle.loads(pickle.dumps(view))
    assert clone is not view and clone.env is not view.env
    np.testing.assert_array_equal(trajectory(view, 1), trajectory(clone, 1))


def test_subproc_vec_env_runs_views():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    vec = make_vec_env(hri_games.ROBOT_VIEW_ID, n_envs=2, seed=0, vec_env_cls=SubprocVecEnv,
                       vec_env_kwargs={"start_method": "fork"})  # fmt: skip
    try:
        obs = vec.reset()
        obs, rewards, _, _ = vec.step(np.zeros((2, 2), np.float32))
        assert obs.shape == (2, 10) and np.all(np.isfinite(rewards))
    finally:
        vec.close()


def test_human_stiffness_range_draws_per_episode():
    view = robot_view(human_stiffness_range=(100.0, 1000.0), scenario="case2")
    drawn = []
    for seed in (0, None, None):
        view.reset(seed=seed)
        drawn.append(float(view.partner_policy.stiffness[0]))
    assert len(set(drawn)) == 3 and all(100.0 <= k <= 1000.0 for k in drawn)
    again = robot_view(human_stiffness_range=(100.0, 1000.0), scenario="case2")
    replay = []
    for seed in (0, None, None):
        again.reset(seed=seed)
        replay.append(float(again.partner_policy.stiffness[0]))
    assert replay == drawn
    with pytest.raises(ValueError, match="human_stiffness_range"):
        robot_view(human_stiffness_range=(500.0, 100.0))


def test_the_registered_human_acts_inside_the_view():
    """With the corrective human, the case-2 intervention pulls x towards P1' (x_h)."""
    view = robot_view(scenario="case2", randomize=False)
    _, info = view.reset(seed=0)
    while info["t"] < 4.5:
        _, _, _, _, info = view.step(np.full(2, -0.8, np.float32))  # 300 N/m
    assert info["engaged"] == 1.0 and info["human_stiffness"][0] > 0.0
    assert info["x"][0] > info["x_d"][0] + 0.02  # dragged along X beyond the robot's path
    assert make_human("corrective").action_mode == "impedance"
