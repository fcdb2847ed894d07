"""Bad actions, bad keyword arguments and misuse raise clear errors naming the culprit."""

import re

import numpy as np
import pytest

from hri_games.envs import coassembly_v1
from hri_games.envs.backends.point import PointBackend
from hri_games.envs.config import VALID_KWARGS
from hri_games.envs.vector import CoAssemblyVectorEnv


def good_actions():
    return {"robot": np.zeros(2, np.float32), "human": np.zeros(4, np.float32)}


@pytest.fixture
def env():
    env = coassembly_v1.parallel_env()
    env.reset(seed=0)
    return env


@pytest.mark.parametrize("agent", ["robot", "human"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_actions_name_the_agent(env, agent, bad):
    actions = good_actions()
    actions[agent][1] = bad
    with pytest.raises(ValueError, match=f"action of agent '{agent}' must be finite"):
        env.step(actions)


@pytest.mark.parametrize("agent, shape", [("robot", (3,)), ("human", (2,)), ("robot", ())])
def test_wrong_shape_names_agent_and_shapes(env, agent, shape):
    actions = good_actions()
    actions[agent] = np.zeros(shape)
    expected = env.action_space(agent).shape
    message = f"agent '{agent}' must have shape {expected}, got {shape}"
    with pytest.raises(ValueError, match=re.escape(message)):
        env.step(actions)


def test_non_numeric_action(env):
    actions = good_actions()
    actions["human"] = "push"
    with pytest.raises(ValueError, match="agent 'human' must be a numeric array"):
        env.step(actions)


def test_missing_and_unknown_agents(env):
    with pytest.raises(ValueError, match=r"missing action for agent\(s\) \['human'\]"):
        env.step({"robot": np.zeros(2)})
    with pytest.raises(ValueError, match=r"unknown agent\(s\) 'cobot'"):
        env.step({**good_actions(), "cobot": np.zeros(2)})
    with pytest.raises(ValueError, match="actions must be a dict"):
        env.step([np.zeros(2), np.zeros(4)])
    with pytest.raises(ValueError, match="unknown agent 'cobot'"):
        env.action_space("cobot")


def test_out_of_range_actions_are_clipped_not_rejected(env):
    _, _, _, _, infos = env.step(
        {"robot": np.array([5.0, -5.0]), "human": np.array([0, 0, -9, -9])}
    )
    np.testing.assert_allclose(infos["robot"]["robot_stiffness"], [3000.0, 0.0])


def test_step_before_reset_and_after_the_end():
    env = coassembly_v1.parallel_env(scenario="case1", control_dt=0.5)
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(good_actions())
    env.reset(seed=0)
    while env.agents:
        env.step(good_actions())
    with pytest.raises(RuntimeError, match=r"episode .*ended.*call reset"):
        env.step(good_actions())


def test_unknown_kwargs_raise_type_error_listing_the_valid_ones():
    with pytest.raises(TypeError, match=r"unknown keyword argument\(s\) \['noise'\]") as err:
        coassembly_v1.parallel_env(noise=1.0)
    for name in VALID_KWARGS:
        assert name in str(err.value)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"backend": "mujoco"}, "backend must be one of"),
        ({"game": "zero_sum"}, "game must be one of"),
        ({"robot_action": "torque"}, "robot_action must be one of"),
        ({"human_action": "position"}, "human_action must be one of"),
        ({"physics_dt": -1e-3}, "physics_dt must be a finite number > 0"),
        ({"control_dt": 0.0015}, "control_dt must be a positive integer multiple of physics_dt"),
        ({"force_noise_std": -1.0}, "force_noise_std must be a finite number >= 0"),
        ({"force_noise_lowpass_std": np.nan}, "force_noise_lowpass_std must be"),
        ({"force_noise_bandwidth_hz": 0.0}, "force_noise_bandwidth_hz must be"),
        ({"randomize": 1}, "randomize must be a bool"),
        ({"scenario": "case3"}, "scenario: unknown scenario 'case3'"),
        ({"scenario": 3}, "scenario must be a scenario name or a Scenario"),
        ({"human_cost": {"Q1": 1}}, "human_cost must be a QuadraticCost"),
        ({"robot_cost": 1.0}, "robot_cost must be a QuadraticCost"),
        ({"impedance": 3e-3}, "impedance must be an ImpedanceModel"),
        ({"render_mode": "ansi"}, "render_mode must be one of"),
    ],
)
def test_bad_kwarg_values_name_the_argument(kwargs, match):
    with pytest.raises(ValueError, match=match):
        coassembly_v1.parallel_env(**kwargs)


def test_bad_reset_arguments(env):
    with pytest.raises(ValueError, match=r"options\['randomize'\] must be a bool"):
        env.reset(options={"randomize": "yes"})
    for offset in (-0.1, np.float32(-1.0), float("nan"), 5.0):  # one check, one message
        with pytest.raises(ValueError, match=r"options\['initial_offset'\] must be a finite"):
            env.reset(options={"initial_offset": offset})
    with pytest.raises(ValueError, match=r"options\['scenario'\]: unknown scenario"):
        env.reset(options={"scenario": "case9"})
    with pytest.raises(TypeError, match="seed must be an int, a SeedSequence or None"):
        env.reset(seed=1.5)


class _Zero:
    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.zeros((len(observation), 4)), state


def test_vector_env_errors():
    vec = CoAssemblyVectorEnv(3, "robot", _Zero())
    with pytest.raises(RuntimeError, match="before reset"):
        vec.step(np.zeros((3, 2)))
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions of agent 'robot' must have shape \(3, 2\)"):
        vec.step(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="agent 'robot' must be finite; sub-env"):
        vec.step(np.array([[0.0, 0.0], [np.nan, 0.0], [0.0, 0.0]]))
    for bad in ([["a", "b"]] * 3, np.ones((3, 2), complex)):  # refused, as by the ParallelEnv
        with pytest.raises(ValueError, match=r"agent 'robot' must be a numeric array of shape"):
            vec.step(bad)
    for bad in (None, 0, 2.5, True, "3", float("nan")):
        with pytest.raises(ValueError, match=r"num_envs must be a positive integer, got"):
            CoAssemblyVectorEnv(bad, "robot", _Zero())
        with pytest.raises(ValueError, match=r"num_envs must be a positive integer, got"):
            PointBackend(1e-3, num_envs=bad)
    whole = CoAssemblyVectorEnv(2.0, "robot", _Zero())  # a whole float is a count
    assert whole.num_envs == 2
    whole.close()
    with pytest.raises(ValueError, match="a list needs 3 seeds"):
        vec.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="backend: the native vector env runs 'point' only"):
        CoAssemblyVectorEnv(2, "robot", _Zero(), backend="kuka")
    with pytest.raises(TypeError, match="unknown keyword"):
        CoAssemblyVectorEnv(2, "robot", _Zero(), stiffnes=3)
