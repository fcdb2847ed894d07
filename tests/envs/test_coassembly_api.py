"""The CoAssembly ParallelEnv against PettingZoo's conformance suite, and its documented behaviour
(rewards against hri_games.cost, termination, truncation, seeding, noise statistics)."""

import doctest
import itertools
import math

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test
from pettingzoo.test.state_test import state_test

import hri_games.envs.coassembly_v1 as coassembly_v1
from hri_games.cost import QuadraticCost
from hri_games.envs import SAFETY_FORCE, SAFETY_OK, SAFETY_WORKSPACE
from hri_games.envs.simulation import COST_TERM_KEYS
from hri_games.envs.spaces import state_slices
from hri_games.interface import MAX_HUMAN_FORCE, human_impedance_to_action, stiffness_to_action
from hri_games.scenarios import CASE1, CASE2, Scenario

# PettingZoo's checkers advise on naming and unbounded spaces; the agents are "robot"/"human" by
# contract and position, velocity and force have no physical bound in model (1).
pytestmark = [
    pytest.mark.filterwarnings("ignore:We recommend agents to be named"),
    pytest.mark.filterwarnings("ignore:.*(infinity|different observation space|different shapes)"),
]

MODES = list(itertools.product(["coordination", "general_sum"], ["stiffness", "force"],
                               ["impedance", "force"]))  # fmt: skip
FORCE = state_slices()["human_force"]  # the true human force in the global state
SHORT = CASE2.with_changes(
    name="short",
    move_durations=(0.2, 0.2),
    rest_durations=(0.05, 0.05, 0.05),
    duration=0.5,
    intervention=None,
)


def kwargs_of(game, robot_action, human_action, **extra):
    return dict(game=game, robot_action=robot_action, human_action=human_action, **extra)


@pytest.mark.parametrize("game, robot_action, human_action", MODES)
def test_parallel_api_point(game, robot_action, human_action):
    env = coassembly_v1.parallel_env(**kwargs_of(game, robot_action, human_action, control_dt=0.01))
    parallel_api_test(env, num_cycles=300)


@pytest.mark.parametrize("game, robot_action, human_action", MODES)
def test_parallel_seed_point(game, robot_action, human_action):
    kw = kwargs_of(game, robot_action, human_action, randomize=True, force_noise_std=0.5,
                   force_noise_lowpass_std=0.3)  # fmt: skip
    parallel_seed_test(lambda: coassembly_v1.parallel_env(**kw), num_cycles=100)


@pytest.mark.kuka
@pytest.mark.parametrize("game, robot_action, human_action", MODES)
def test_parallel_api_and_seed_kuka(game, robot_action, human_action):
    kw = kwargs_of(game, robot_action, human_action, backend="kuka", control_dt=0.01)
    parallel_api_test(coassembly_v1.parallel_env(**kw), num_cycles=5)
    parallel_seed_test(lambda: coassembly_v1.parallel_env(**kw, force_noise_std=0.5), num_cycles=5)


def test_aec_api_and_state():
    api_test(coassembly_v1.env(control_dt=0.01), num_cycles=100)
    state_test(coassembly_v1.env(), coassembly_v1.parallel_env(), num_cycles=20)


def test_spec_page_doctest_runs():
    result = doctest.testmod(coassembly_v1, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0


def test_metadata_and_agents():
    env = coassembly_v1.parallel_env(control_dt=0.02)
    assert env.metadata == {"render_modes": ["human", "rgb_array"], "render_fps": 50,
                            "name": "coassembly_v1", "is_parallelizable": True}  # fmt: skip
    assert coassembly_v1.raw_env.metadata["render_fps"] == 1000  # the class dict is untouched
    _, infos = env.reset(seed=0)
    assert env.agents == env.possible_agents and env.agents is not env.possible_agents
    keys = {
        "t",
        "x",
        "x_dot",
        "x_d",
        "x_d_dot",
        "x_h",
        "engaged",
        "u",
        "f",
        "f_measured",
        "robot_stiffness",
        "human_stiffness",
        "cost",
        "cost_tracking",
        "cost_velocity",
        "cost_robot_effort",
        "cost_human_effort",
        "termination_penalty",
        "safety",
    }  # the spec page's Rewards section
    _, _, _, _, step_infos = env.step(passive(env))
    for info in (*infos.values(), *step_infos.values()):
        assert set(info) == keys
        assert all(info[k].dtype == np.float64 for k in keys if isinstance(info[k], np.ndarray))
        assert type(info["safety"]) is int and info["safety"] == SAFETY_OK
    assert env.observation_space("robot") is env.observation_space("robot")
    assert env.state_space.shape == env.state().shape == (29,)


def passive(env):
    """The paper's fixed 300 N/m robot and a released hand (or zero force)."""
    robot = (
        stiffness_to_action([300.0, 300.0])
        if env.config.robot_action == "stiffness"
        else np.zeros(2)
    )
    x = np.zeros(2)
    human = human_impedance_to_action(x, x, 0.0) if env.config.human_action == "impedance" else x
    return {"robot": robot, "human": human}


def rollout(env, seed, steps, policy=None):
    obs, info = env.reset(seed=seed)
    out = [(obs, info, env.state())]
    rng = np.random.default_rng(1)
    for _ in range(steps):
        if not env.agents:
            break
        actions = policy(env) if policy else {a: rng.uniform(-1, 1, env.action_space(a).shape)
                                              for a in env.agents}  # fmt: skip
        *step, infos = env.step(actions)
        out.append((*step, infos, env.state()))
    return out


def test_two_instances_same_seed_identical_and_no_shared_memory():
    kw = dict(randomize=True, force_noise_std=1.0, force_noise_lowpass_std=0.5, control_dt=0.005)
    a, b = (coassembly_v1.parallel_env(**kw) for _ in range(2))
    ra, rb = rollout(a, 7, 200, passive), rollout(b, 7, 200, passive)
    assert len(ra) == len(rb) > 100
    for sa, sb in zip(ra, rb, strict=True):
        for xa, xb in zip(sa, sb, strict=True):
            if isinstance(xa, dict):
                for agent in xa:
                    _assert_same(xa[agent], xb[agent])
            else:
                np.testing.assert_array_equal(xa, xb)
    obs1, obs2 = ra[-2][0]["robot"], ra[-1][0]["robot"]
    assert not np.shares_memory(obs1, obs2)
    assert not np.shares_memory(ra[-1][0]["robot"], ra[-1][0]["human"])
    before = a.state().copy()
    ra[-1][0]["human"][:] = 123.0  # mutating an observation or an info does not touch the env
    ra[-1][4]["robot"]["x"][:] = 123.0
    ra[-1][5][:] = 123.0
    np.testing.assert_array_equal(a.state(), before)


def _assert_same(x, y):
    if isinstance(x, dict):
        assert x.keys() == y.keys()
        for k in x:
            _assert_same(x[k], y[k])
    else:
        np.testing.assert_array_equal(x, y)


def test_fresh_entropy_and_no_reseeding_between_episodes():
    kw = dict(randomize=True, scenario=SHORT, control_dt=0.01)
    first = [rollout(coassembly_v1.parallel_env(**kw), None, 3)[0][0]["robot"] for _ in range(2)]
    assert not np.array_equal(first[0], first[1])  # seed=None on a new env: fresh entropy
    env = coassembly_v1.parallel_env(**kw)
    starts = []
    for seed in (5, None, None):
        obs, _ = env.reset(seed=seed)
        starts.append(obs["robot"])
    assert not np.array_equal(starts[0], starts[1]) and not np.array_equal(starts[1], starts[2])
    again = coassembly_v1.parallel_env(**kw)
    replay = [again.reset(seed=s)[0]["robot"] for s in (5, None, None)]
    np.testing.assert_array_equal(np.array(starts), np.array(replay))


@pytest.mark.parametrize("game", ["coordination", "general_sum"])
def test_rewards_are_the_integrated_cost_of_hri_games_cost(game):
    """At control_dt = physics_dt the reward is -c(x, x', target, u, f) dt with the samples the
    step starts from (hri_games.cost.QuadraticCost); over 10 substeps it is the sum of those."""
    robot_cost = QuadraticCost(Q1=[50.0, 20.0], Q2=[2.0, 1.0], R1=[1e-4, 2e-4], R2=[1e-3, 5e-4])
    env = coassembly_v1.parallel_env(game=game, robot_cost=robot_cost, human_action="force")
    human_cost = QuadraticCost.paper()
    _, info = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(2500):  # into case 2's intervention, where x_h != x_d
        prev = info["robot"]
        actions = {"robot": rng.uniform(-0.9, -0.7, 2), "human": rng.uniform(-0.2, 0.2, 2)}
        _, rewards, _, _, info = env.step(actions)
        u, f = info["robot"]["u"], info["human"]["f"]
        args = (prev["x"], prev["x_dot"])
        c_h = human_cost(*args, prev["x_h"], u, f) * 1e-3
        assert rewards["human"] == pytest.approx(-c_h, rel=1e-12, abs=1e-300)
        if game == "coordination":
            assert rewards["robot"] == rewards["human"]
        else:
            c_r = robot_cost(*args, prev["x_d"], u, f) * 1e-3
            assert rewards["robot"] == pytest.approx(-c_r, rel=1e-12, abs=1e-300)
        np.testing.assert_allclose(f, MAX_HUMAN_FORCE * np.clip(actions["human"], -1, 1))
    assert info["human"]["engaged"] == 1.0 and not np.allclose(prev["x_h"], prev["x_d"])


def test_control_step_reward_sums_its_physics_steps():
    fine = coassembly_v1.parallel_env(human_action="force", robot_action="force")
    coarse = coassembly_v1.parallel_env(human_action="force", robot_action="force", control_dt=0.01)
    fine.reset(seed=0)
    coarse.reset(seed=0)
    rng = np.random.default_rng(2)
    for _ in range(30):
        actions = {a: rng.uniform(-0.3, 0.3, 2) for a in ("robot", "human")}
        total = sum(fine.step(actions)[1]["robot"] for _ in range(10))
        _, rewards, _, _, infos = coarse.step(actions)
        assert rewards["robot"] == pytest.approx(total, rel=1e-12)
        np.testing.assert_allclose(coarse.state(), fine.state(), rtol=1e-6, atol=1e-6)
    terms = sum(infos["robot"][key] for key in COST_TERM_KEYS)
    assert terms == pytest.approx(-rewards["robot"], rel=1e-12)


def test_starting_state_and_options():
    env = coassembly_v1.parallel_env(scenario="case1")
    _, info = env.reset(seed=0)
    np.testing.assert_array_equal(info["robot"]["x"], CASE1.via_points[0])
    np.testing.assert_array_equal(info["robot"]["x_dot"], [0.0, 0.0])
    _, info = env.reset(seed=0, options={"initial_offset": 0.01})
    offset = info["robot"]["x"] - np.array(CASE1.via_points[0])
    assert np.all(np.abs(offset) <= 0.01) and np.any(offset != 0)
    _, info = env.reset(seed=0, options={"scenario": "case2", "randomize": True})
    assert env._sim.scenarios[0].name == "case2_random"
    _, info = env.reset(seed=0, options={"scenario": SHORT, "unknown": 1})  # others ignored
    assert env._sim.scenarios[0] is SHORT


def test_truncation_at_the_scenario_duration():
    env = coassembly_v1.parallel_env(scenario=SHORT, control_dt=0.03)
    rollout_ = rollout(env, 0, 100, passive)
    steps = len(rollout_) - 1
    assert steps == math.ceil(0.5 / 0.03)  # the first step with t >= duration truncates
    _, _, terminations, truncations, infos = rollout_[-1][:5]
    assert truncations == {"robot": True, "human": True} and not any(terminations.values())
    assert infos["robot"]["t"] == pytest.approx(steps * 0.03) and env.agents == []
    assert infos["robot"]["safety"] == SAFETY_OK and infos["robot"]["termination_penalty"] == 0


def test_termination_on_leaving_the_workspace_and_on_the_force_limit():
    env = coassembly_v1.parallel_env(robot_action="force", human_action="force")
    env.reset(seed=0)
    for _ in range(5000):
        _, _, terminations, _, infos = env.step(
            {"robot": np.zeros(2), "human": np.array([1.0, 0.0])}
        )
        if not env.agents:
            break
    assert terminations["robot"] and infos["robot"]["safety"] == SAFETY_WORKSPACE
    assert infos["robot"]["x"][0] > CASE2.workspace_high[0]  # 100 N along +X: out at x = 0.8
    limited = CASE2.with_changes(force_limit=50.0)
    env = coassembly_v1.parallel_env(scenario=limited, human_action="force")
    env.reset(seed=0)
    _, _, terminations, truncations, infos = env.step(
        {"robot": np.zeros(2), "human": np.array([0.6, 0.0])}
    )
    assert (
        terminations["human"]
        and infos["human"]["safety"] == SAFETY_FORCE
        and not truncations["human"]
    )


def test_measured_force_noise_statistics():
    """White std and first-order low-pass (stationary std, lag-1 correlation exp(-2 pi fc dt))."""
    dt, fc = 0.01, 2.0
    env = coassembly_v1.parallel_env(
        scenario="case1",
        control_dt=dt,
        force_noise_std=0.5,
        force_noise_lowpass_std=2.0,
        force_noise_bandwidth_hz=fc,
    )
    env.reset(seed=3)
    noise = []
    for _ in range(1000):
        _, _, _, _, infos = env.step(passive(env))
        noise.append(infos["robot"]["f_measured"] - env.state()[FORCE])  # minus the true force
    noise = np.array(noise)
    assert noise.std() == pytest.approx(np.hypot(0.5, 2.0), rel=0.15)
    a = math.exp(-2 * math.pi * fc * dt)
    lag1 = np.mean([np.corrcoef(noise[:-1, i], noise[1:, i])[0, 1] for i in range(2)])
    assert lag1 == pytest.approx(a * 4.0 / 4.25, abs=0.06)  # white noise dilutes the correlation
    quiet = coassembly_v1.parallel_env(scenario="case1", control_dt=dt)
    quiet.reset(seed=3)
    _, _, _, _, infos = quiet.step(passive(quiet))
    np.testing.assert_array_equal(infos["robot"]["f_measured"], quiet.state()[FORCE])


def test_full_case2_episode_at_1khz_runs_without_nan():
    env = coassembly_v1.parallel_env(scenario="case2")
    obs, _ = env.reset(seed=0)
    steps = 0
    while env.agents:
        x, x_h = obs["human"][:2], obs["human"][10:12]
        human = human_impedance_to_action(x_h, x, 300.0 * obs["human"][14])
        obs, rewards, _, truncations, _ = env.step(
            {"robot": stiffness_to_action([300.0, 300.0]), "human": human}
        )
        assert np.isfinite(obs["human"]).all() and math.isfinite(rewards["robot"])
        steps += 1
    assert steps == 12000 and truncations["robot"]
    assert np.linalg.norm(obs["robot"][:2] - CASE2.via_points[2]) < 0.01


def test_randomized_scenario_keeps_the_documented_contract():
    env = coassembly_v1.parallel_env(randomize=True, control_dt=0.01)
    for seed in range(3):
        _, info = env.reset(seed=seed)
        scenario = env._sim.scenarios[0]
        assert isinstance(scenario, Scenario) and scenario.name == "case2_random"
        np.testing.assert_array_equal(info["robot"]["x"], scenario.via_points[0])
