"""What outside learners rely on: a safety stop never pays, and uniformly random play reaches the
task (so PettingZoo's battery, run in test_rl_clients.py, exercises whole episodes)."""

from functools import cache

import numpy as np
import pytest

from hri_games.agents import ROBOTS, make_human, make_robot
from hri_games.envs import SAFETY_OK, coassembly_v1
from hri_games.envs.config import config_from_kwargs, termination_penalties
from hri_games.interface import MAX_HUMAN_FORCE, MAX_ROBOT_FORCE
from hri_games.scenarios import CASE1, CASE2

DT = 0.01
BACKENDS = ["point", pytest.param("kuka", marks=pytest.mark.kuka)]
GAMES = ["coordination", "general_sum"]
# The paper's scenarios: case 1 with a passive hand, case 2 with the corrective human of Fig. 3.
PARTNERS = {"case1": "passive", "case2": "corrective"}


def play(env, robot, human, seed):
    """Return of each agent over one episode, the number of steps and the last infos."""
    obs, _ = env.reset(seed=seed)
    for agent, s in ((robot, seed), (human, seed + 1)):
        agent.reset(seed=s)
    returns, steps = {"robot": 0.0, "human": 0.0}, 0
    while env.agents:
        actions = {"robot": robot.predict(obs["robot"])[0], "human": human.predict(obs["human"])[0]}
        obs, rewards, _, _, infos = env.step(actions)
        for agent, r in rewards.items():
            returns[agent] += r
        steps += 1
    return returns, steps, infos


def fixed_300_returns(backend, game, scenario):
    robot = make_robot("fixed_impedance", dt=DT)  # the paper's 300 N/m
    human = make_human(PARTNERS[scenario], dt=DT)
    env = coassembly_v1.parallel_env(backend=backend, game=game, scenario=scenario, control_dt=DT,
                                     robot_action=robot.action_mode,
                                     human_action=human.action_mode)  # fmt: skip
    returns, _, infos = play(env, robot, human, seed=0)
    env.close()
    assert infos["robot"]["safety"] == SAFETY_OK  # the reference completes its episode
    return returns


class SpringThenPush:
    """Force-mode robot and hand: the robot holds the paper's 300 N/m spring on x_d (the hand
    stays off) until control step ``push_at``; then both push at full force towards the nearest
    side of the workspace box."""

    def __init__(self, push_at: int) -> None:
        self.push_at, self.k = push_at, 0

    def actions(self, obs):
        x, x_d = obs["robot"][:2], obs["robot"][4:6]
        if self.k >= self.push_at:
            low, high = np.array(CASE2.workspace_low), np.array(CASE2.workspace_high)
            gaps = np.concatenate([x - low, high - x])  # -X, -Y, +X, +Y
            side = int(np.argmin(gaps))
            push = np.zeros(2, np.float32)
            push[side % 2] = -1.0 if side < 2 else 1.0
            return {"robot": push, "human": push}
        self.k += 1
        u = 300.0 * (x_d - x) / MAX_ROBOT_FORCE
        return {"robot": u.astype(np.float32), "human": np.zeros(2, np.float32)}


def tripped_returns(backend, game, scenario, push_at):
    env = coassembly_v1.parallel_env(backend=backend, game=game, scenario=scenario, control_dt=DT,
                                     robot_action="force", human_action="force")  # fmt: skip
    obs, _ = env.reset(seed=0)
    pair, returns, steps = SpringThenPush(push_at), {"robot": 0.0, "human": 0.0}, 0
    while env.agents:
        obs, rewards, terminations, _, infos = env.step(pair.actions(obs))
        steps += 1
        for agent, r in rewards.items():
            returns[agent] += r
    env.close()
    assert terminations["robot"] and infos["robot"]["safety"] != SAFETY_OK, "no safety stop"
    return returns, steps, infos


@pytest.mark.parametrize("game", GAMES)
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("scenario", ["case1", "case2"])
def test_a_safety_stop_at_any_step_returns_less_than_completing_with_300_n_per_m(
    scenario, backend, game
):
    reference = fixed_300_returns(backend, game, scenario)
    horizon = round(12.0 / DT)
    push_steps = (0, horizon - 25) if backend == "kuka" else (0, horizon // 2, horizon - 3)
    for push_at in push_steps:
        returns, steps, infos = tripped_returns(backend, game, scenario, push_at)
        assert steps <= horizon - 1 or push_at == 0  # stopped before the episode's end
        for agent in ("robot", "human"):
            assert returns[agent] < reference[agent], (agent, push_at, returns, reference)
            assert infos[agent]["termination_penalty"] > 0.0


def test_auto_penalty_is_the_cost_of_holding_the_force_limit_for_the_episode():
    config = config_from_kwargs({"game": "general_sum"})
    penalties = termination_penalties(config, CASE2)
    # Closed form with the paper's R2 = 3e-4 per axis, 150 N and 12 s.
    assert penalties == {"robot": pytest.approx(12.0 * 150.0**2 * 6e-4)} | {
        "human": pytest.approx(162.0)
    }
    assert termination_penalties(config_from_kwargs({"termination_penalty": 5}), CASE1) == {
        "robot": 5.0,
        "human": 5.0,
    }


def test_termination_penalty_zero_gives_the_bare_cost():
    env = coassembly_v1.parallel_env(scenario="case1", control_dt=DT, termination_penalty=0,
                                     robot_action="force", human_action="force")  # fmt: skip
    env.reset(seed=0)
    push = np.array([0.0, -1.0], np.float32)
    while env.agents:
        _, rewards, terminations, _, infos = env.step({"robot": push, "human": push})
    assert terminations["robot"] and rewards["robot"] == -infos["robot"]["cost"]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"termination_penalty": -1.0}, "termination_penalty"),
        ({"termination_penalty": "big"}, "termination_penalty must be 'auto' or"),
        ({"termination_penalty": True}, "termination_penalty"),
        ({"termination_penalty": float("inf")}, "termination_penalty"),
        ({"max_cycles": 0}, "max_cycles must be a positive integer"),
        ({"max_cycles": 2.5}, "max_cycles"),
        ({"max_cycles": True}, "max_cycles"),
    ],
)
def test_bad_new_kwargs_are_clear_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        coassembly_v1.parallel_env(**kwargs)


def test_max_cycles_truncates_after_that_many_control_steps():
    env = coassembly_v1.parallel_env(control_dt=DT, max_cycles=7)
    env.reset(seed=0)
    steps = 0
    while env.agents:
        _, _, terminations, truncations, _ = env.step(
            {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}
        )
        steps += 1
    assert steps == 7 and truncations["robot"] and not terminations["robot"]


@cache
def random_episodes(backend, episodes):
    """Returns and lengths of uniformly random joint play (action spaces seeded per episode)."""
    env = coassembly_v1.parallel_env(backend=backend, control_dt=DT)
    returns, lengths = [], []
    for seed in range(episodes):
        env.reset(seed=seed)
        for i, agent in enumerate(env.possible_agents):
            env.action_space(agent).seed(1000 * seed + i)
        total, steps = 0.0, 0
        while env.agents:
            _, rewards, _, _, _ = env.step({a: env.action_space(a).sample() for a in env.agents})
            total += rewards["robot"]
            steps += 1
        returns.append(total)
        lengths.append(steps)
    env.close()
    return np.array(returns), np.array(lengths)


@pytest.mark.parametrize(
    ("backend", "episodes"), [("point", 50), pytest.param("kuka", 5, marks=pytest.mark.kuka)]
)
def test_uniformly_random_play_usually_completes_the_episode(backend, episodes):
    _, lengths = random_episodes(backend, episodes)
    assert np.median(lengths) == round(12.0 / DT)  # the whole case 2 scenario (1200 steps)
    assert np.mean(lengths >= 1000) >= 0.9


def test_the_human_arm_cannot_reach_the_force_limit_by_its_spring():
    """Largest spring force of the impedance action (offset x stiffness at their bounds) against
    the 150 N limit: below it, with the same 100 N as the force mode."""
    from hri_games.interface import HUMAN_OFFSET_SCALE, HUMAN_STIFFNESS_RANGE

    assert HUMAN_OFFSET_SCALE * HUMAN_STIFFNESS_RANGE[1] == pytest.approx(MAX_HUMAN_FORCE)
    assert CASE2.force_limit > MAX_HUMAN_FORCE


def test_random_play_scores_below_every_shipped_baseline():
    """50 seeded episodes of uniformly random robot and human (case 2, point) against every
    shipped robot with the corrective human, and the shipped learned human with 300 N/m."""
    random_returns, _ = random_episodes("point", 50)
    baselines = {}
    for name in sorted(ROBOTS):  # every registered robot, classical and learned
        robot = make_robot(name, dt=DT)
        env = coassembly_v1.parallel_env(control_dt=DT, robot_action=robot.action_mode)
        baselines[name] = play(env, robot, make_human("corrective", dt=DT), seed=0)[0]["robot"]
        env.close()
    human = make_human("ppo_human", dt=DT)
    env = coassembly_v1.parallel_env(control_dt=DT, human_action=human.action_mode)
    baselines["ppo_human"] = play(env, make_robot("fixed_impedance", dt=DT), human, 0)[0]["human"]
    env.close()
    assert random_returns.mean() < min(baselines.values()), (random_returns.mean(), baselines)


def test_log_stiffness_action_renders_the_documented_scale():
    """K = K_min (K_max / K_min)^((a + 1)/2) per axis, clipped like every action."""
    from hri_games.interface import LOG_STIFFNESS_RANGE

    low, high = LOG_STIFFNESS_RANGE
    env = coassembly_v1.parallel_env(control_dt=DT, robot_action="log_stiffness")
    env.reset(seed=0)
    for a in ([-1.0, 1.0], [0.0, 0.5], [-3.0, 7.0]):
        robot = np.array(a, np.float32)
        _, _, _, _, infos = env.step({"robot": robot, "human": np.zeros(4, np.float32)})
        expected = low * (high / low) ** ((np.clip(robot, -1, 1).astype(float) + 1) / 2)
        np.testing.assert_allclose(infos["robot"]["robot_stiffness"], expected, rtol=1e-12)
