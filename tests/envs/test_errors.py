"""Bad actions, bad keyword arguments and misuse raise clear errors naming the culprit."""

import re

import numpy as np
import pytest

from hri_games.agents.partnered import robot_view
from hri_games.envs import coassembly_v1
from hri_games.envs.backends.point import PointBackend
from hri_games.envs.config import VALID_KWARGS
from hri_games.envs.spaces import state_slices
from hri_games.envs.vector import CoAssemblyVectorEnv
from hri_games.envs.views import SingleAgentView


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


# The expected values are the spec page's table (coassembly_v1, "Action Space"): clipped to
# [-1, 1], K_h = 500 (a_k + 1) in [0, 1000] N/m, p = x + 0.1 a_p, f = 100 a in [-100, 100] N.
@pytest.mark.parametrize(
    "stiffness_action, expected", [([9.0, -9.0], [1000.0, 0.0]), ([-4.0, 3.0], [0.0, 1000.0])]
)
def test_the_humans_impedance_actions_are_clipped(env, stiffness_action, expected):
    _, _, _, _, infos = env.step({"robot": np.zeros(2), "human": [0, 0, *stiffness_action]})
    for agent in ("robot", "human"):
        np.testing.assert_array_equal(infos[agent]["human_stiffness"], expected)


def test_the_humans_arm_offset_is_clipped_to_its_reach():
    env = coassembly_v1.parallel_env()
    _, infos = env.reset(seed=0)
    start = infos["human"]["x"]  # p is x at the start of the control step plus the offset
    env.step({"robot": np.zeros(2), "human": np.array([9.0, -9.0, 1.0, 1.0])})
    point = env.state()[state_slices()["human_point"]]  # float32, as all of state()
    np.testing.assert_allclose(point, start + np.array([0.1, -0.1]), rtol=0, atol=1e-7)


def test_force_actions_are_clipped_to_the_force_scale():
    env = coassembly_v1.parallel_env(robot_action="force", human_action="force")
    env.reset(seed=0)
    _, _, _, _, infos = env.step({"robot": np.array([-7.0, 2.0]), "human": np.array([9.0, -9.0])})
    # the step's mean forces of a held force: u, f at the scale's bounds
    np.testing.assert_allclose(infos["human"]["f"], [100.0, -100.0], rtol=1e-12)
    np.testing.assert_allclose(infos["robot"]["u"], [-100.0, 100.0], rtol=1e-12)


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


@pytest.mark.parametrize("make", ["parallel", "view", "vector"])
@pytest.mark.parametrize("options", ["scenario", [1], ("scenario", "case2"), 0])
def test_reset_options_must_be_a_dict(make, options):
    env = {
        "parallel": coassembly_v1.parallel_env,
        "view": robot_view,
        "vector": lambda: CoAssemblyVectorEnv(2, "robot", _Zero()),
    }[make]()
    with pytest.raises(TypeError, match=r"options must be a dict or None, got "):
        env.reset(seed=0, options=options)
    env.close()


def test_view_step_before_reset():
    view = robot_view()
    with pytest.raises(RuntimeError, match=r"step\(\) called before reset\(\)"):
        view.step(np.zeros(2))


@pytest.mark.parametrize("bad", ["no", 0, 1, None, "False"])
def test_deterministic_partner_must_be_a_bool(bad):
    match = r"deterministic_partner must be True or False, got "
    with pytest.raises(TypeError, match=match):
        CoAssemblyVectorEnv(2, "robot", _Zero(), deterministic_partner=bad)
    with pytest.raises(TypeError, match=match):
        SingleAgentView(coassembly_v1.parallel_env(), "robot", _Zero(), deterministic_partner=bad)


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


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"agent": "cobot"}, ValueError, r"agent must be 'robot' or 'human', got 'cobot'"),
        ({"partner_policy": object()}, TypeError, r"partner_policy needs a predict method"),
        ({"render_mode": "rgb_array"}, ValueError, r"render_mode: the native vector env does not"),
    ],
)
def test_vector_env_constructor_errors(kwargs, error, match):
    arguments = {"num_envs": 2, "agent": "robot", "partner_policy": _Zero(), **kwargs}
    with pytest.raises(error, match=match):
        CoAssemblyVectorEnv(**arguments)


@pytest.mark.parametrize("seed", [1.5, "3", True, {0: 1}, np.float64(2.0)])
def test_vector_env_seed_of_the_wrong_type(seed):
    vec = CoAssemblyVectorEnv(3, "robot", _Zero())
    message = r"seed must be an int, a list of 3 ints, a SeedSequence or None, got "
    with pytest.raises(TypeError, match=message):
        vec.reset(seed=seed)


@pytest.mark.parametrize("backend", ["point", pytest.param("kuka", marks=pytest.mark.kuka)])
def test_a_closed_env_refuses_step_and_reset(backend):
    env = coassembly_v1.parallel_env(backend=backend)
    env.reset(seed=0)
    env.close()
    env.close()  # twice is harmless (Gymnasium's env checker asks it)
    with pytest.raises(RuntimeError, match=r"^step\(\) called after close\(\): make a new env$"):
        env.step(good_actions())
    closed = (
        rf"^reset\(\) on a closed {backend} backend \(env.close\(\) was called\): make a new env$"
    )
    with pytest.raises(RuntimeError, match=closed):
        env.reset(seed=0)
    with pytest.raises(RuntimeError, match=r"^step\(\) called after close\(\)"):
        env.step(good_actions())  # the refused reset started nothing


def test_a_closed_vector_env_refuses_step_and_reset():
    vec = CoAssemblyVectorEnv(2, "robot", _Zero())
    vec.reset(seed=0)
    vec.close()
    vec.close()
    with pytest.raises(RuntimeError, match=r"^step\(\) called after close\(\): make a new env$"):
        vec.step(np.zeros((2, 2)))
    with pytest.raises(RuntimeError, match=r"^reset\(\) on a closed point backend"):
        vec.reset(seed=0)


@pytest.mark.parametrize(
    "bad", [{"seed": 1.5}, {"seed": -1}, {"options": "case2"}, {"options": {"scenario": "case9"}}]
)
def test_a_refused_reset_ends_the_running_episode(env, bad):
    env.reset(seed=0)
    with pytest.raises((TypeError, ValueError)):
        env.reset(**bad)
    assert env.agents == []  # no half-reset episode to step on
    with pytest.raises(RuntimeError, match="without a running episode"):
        env.step({"robot": np.zeros(2), "human": np.zeros(4)})


class _CountingHuman:
    """A partner that counts its predict calls (a stateful partner's state, in one number)."""

    def __init__(self) -> None:
        self.calls = 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.calls += 1
        return np.zeros(4), state


@pytest.mark.parametrize("how", ["ended", "closed"])
def test_a_view_refuses_a_step_after_the_episode_or_the_env_ended_before_the_partner_acts(how):
    partner = _CountingHuman()
    view = SingleAgentView(coassembly_v1.parallel_env(max_cycles=2), "robot", partner)
    view.reset(seed=0)
    view.step(np.zeros(2))
    _, _, terminated, truncated, _ = view.step(np.zeros(2))
    assert truncated and not terminated and partner.calls == 2  # max_cycles ended it
    if how == "closed":
        view.close()
    message = "after close" if how == "closed" else "after the episode ended: call reset"
    with pytest.raises(RuntimeError, match=message):
        view.step(np.zeros(2))
    assert partner.calls == 2  # the refused step did not move the partner
