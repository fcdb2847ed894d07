"""Learned baselines: training is deterministic, checkpoints load by name and beat chance."""

import json
import sys
from importlib import resources

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

import hri_games
from hri_games.agents import make_human, make_robot
from hri_games.agents.base import Agent
from hri_games.agents.learned import SHIPPED, apply_action_transform, load
from hri_games.agents.populations import HumanPopulationEnv
from hri_games.agents.sb3_vec_env import SB3VectorEnv
from hri_games.agents.training import EVAL_SEED_OFFSET, make_training_env, train
from hri_games.benchmarks.cli import main
from hri_games.interface import stiffness_to_action
from hri_games.scenarios import get_scenario

pytestmark = [
    pytest.mark.filterwarnings("ignore:.*infinity"),
    pytest.mark.usefixtures("one_torch_thread"),
]

HELD_OUT_SEED = 7 * EVAL_SEED_OFFSET  # disjoint from every training (0..) and evaluation seed
TINY = {
    "ppo": {"n_steps": 64, "batch_size": 64, "n_epochs": 2},
    "sac": {"learning_starts": 64, "batch_size": 32},
    "td3": {"learning_starts": 64, "batch_size": 32},
}


def _tiny(algo: str, seed: int, **kwargs):
    return train(
        algo, hri_games.ROBOT_VIEW_ID, {}, total_timesteps=256, seed=seed, n_envs=2,
        population="default", hyperparams=TINY[algo], **kwargs,
    )  # fmt: skip


def _parameters(model) -> dict:
    return {k: v.clone() for k, v in model.policy.state_dict().items()}


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_tiny_training_is_deterministic_under_a_seed(algo):
    first, again = _tiny(algo, seed=3), _tiny(algo, seed=3)
    p, q = _parameters(first.model), _parameters(again.model)
    assert p.keys() == q.keys() and all(torch.equal(p[k], q[k]) for k in p)
    obs = np.random.default_rng(0).normal(size=(8, 10)).astype(np.float32)
    a1, _ = first.model.predict(obs, deterministic=True)
    a2, _ = again.model.predict(obs, deterministic=True)
    np.testing.assert_array_equal(a1, a2)
    if algo == "ppo":  # the comparison can fail: another seed trains other parameters
        other = _parameters(_tiny(algo, seed=4).model)
        assert not all(torch.equal(p[k], other[k]) for k in p)


def test_subproc_vec_env_trains_exactly_like_dummy_vec_env():
    p = _parameters(_tiny("ppo", seed=3).model)
    q = _parameters(_tiny("ppo", seed=3, vec_env="subproc").model)  # envs pickled to workers
    assert all(torch.equal(p[k], q[k]) for k in p)


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_checkpoint_round_trip_applies_the_saved_normalisation(tmp_path, algo):
    result = _tiny(algo, seed=0, out=tmp_path / "robot", eval_freq=128, n_eval_episodes=1)
    config = json.loads((tmp_path / "robot.json").read_text())
    assert (config["role"], config["action_mode"], config["control_dt"]) == (
        "robot", "stiffness", 0.01,
    )  # fmt: skip
    assert config["evaluations"]["timesteps"] == [128, 256]
    assert set(config["provenance"]["versions"]) >= {"stable-baselines3", "torch", "gymnasium"}
    assert config["command"].startswith(f"hri-games train --algo {algo}")
    agent = load(tmp_path / "robot.zip")
    assert agent.algo == algo
    obs = np.random.default_rng(1).normal([0.5, 0, 0, 0, 0.5, 0, 0, 0, 5, 5], 0.1, (6, 10))
    expected, _ = result.model.predict(
        result.vec_normalize.normalize_obs(obs.astype(np.float32)), deterministic=True
    )  # SB3's own VecNormalize, independent of the agent's copy of the statistics
    np.testing.assert_allclose(agent.predict(obs)[0], expected, atol=1e-5)
    batch, _ = agent.predict(obs)
    rows = [agent.predict(row)[0] for row in obs]  # a row's action does not depend on the batch
    np.testing.assert_array_equal(batch, rows)
    assert agent.predict(obs[0])[0].shape == (2,)
    with pytest.raises(ValueError, match=r"\(obs, info\) tuple"):
        agent.predict((obs[0], {}))
    with pytest.raises(ValueError, match=r"shape \(10,\) or \(N, 10\)"):
        agent.predict(np.zeros(15))


def test_force_action_mode_trains_and_refuses_the_stiffness_transform():
    result = train("td3", hri_games.ROBOT_VIEW_ID, {"robot_action": "force"}, 128,
                   hyperparams=TINY["td3"])  # fmt: skip
    assert result.config["action_mode"] == "force"
    with pytest.raises(ValueError, match="log_stiffness needs the robot's stiffness"):
        train("td3", hri_games.ROBOT_VIEW_ID, {"robot_action": "force"}, 128,
              action_transform={"name": "log_stiffness", "low": 10.0, "high": 3000.0})  # fmt: skip


def test_cli_trains_and_writes_the_checkpoint(tmp_path, capsys):
    out = tmp_path / "cli"
    argv = ["train", "--algo", "ppo", "--timesteps", "64", "--n-envs", "1",
            "--hyperparams", json.dumps(TINY["ppo"]), "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["model"] == str(out.with_suffix(".zip"))
    assert "64/64" in captured.err  # the progress bar reached the end
    assert json.loads(out.with_suffix(".json").read_text())["total_timesteps"] == 64


def test_bad_arguments_name_the_argument(monkeypatch):
    with pytest.raises(ValueError, match="algo must be one of"):
        train("dqn", hri_games.ROBOT_VIEW_ID)
    with pytest.raises(ValueError, match="vec_env must be one of"):
        make_training_env(hri_games.ROBOT_VIEW_ID, {}, n_envs=1, seed=0, vec_env="ray")
    with pytest.raises(ValueError, match="population must be one of"):
        HumanPopulationEnv(hri_games.ROBOT_VIEW_ID, {}, "crowd")
    monkeypatch.setitem(sys.modules, "tensorboard", None)  # as without the tensorboard extra
    with pytest.raises(ImportError, match="tensorboard"):
        train("ppo", hri_games.ROBOT_VIEW_ID, tensorboard_log="tb")


def test_population_draws_members_reproducibly():
    env = HumanPopulationEnv(hri_games.ROBOT_VIEW_ID, {}, "default")

    def episodes(seed):
        first = env.reset(seed=seed)
        rest = [env.reset() for _ in range(15)]
        return [(info["member"], obs.tobytes()) for obs, info in [first, *rest]]

    a, b = episodes(5), episodes(5)
    assert a == b and a != episodes(6)
    members = [m for m, _ in a]
    assert set(members) == {0, 1}  # corrective and passive both drawn (p = 0.75^16 ~ 1 %)
    env.close()


def _short_case1():
    return get_scenario("case1").with_changes(duration=0.25)  # 25 control steps


def test_sb3_adapter_of_a_gymnasium_vector_env_equals_dummy_vec_env():
    """Same-step autoreset through the adapter == SB3's own DummyVecEnv, across resets."""
    kwargs = {"scenario": _short_case1(), "randomize": False, "human": "passive"}
    fns = [lambda: gym.make(hri_games.ROBOT_VIEW_ID, **kwargs) for _ in range(2)]
    ours = SB3VectorEnv(SyncVectorEnv(fns, autoreset_mode=AutoresetMode.SAME_STEP))
    theirs = DummyVecEnv(fns)
    for venv in (ours, theirs):
        venv.seed(11)
    obs = [ours.reset(), theirs.reset()]
    np.testing.assert_array_equal(*obs)
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(60):
        action = rng.uniform(-1, 1, (2, 2)).astype(np.float32)
        (o1, r1, d1, i1), (o2, r2, d2, i2) = ours.step(action), theirs.step(action)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_allclose(r1, r2, rtol=1e-6)
        np.testing.assert_array_equal(d1, d2)
        for a, b in zip(i1, i2, strict=True):
            assert a["TimeLimit.truncated"] == b["TimeLimit.truncated"]
            if "terminal_observation" in b:
                np.testing.assert_array_equal(a["terminal_observation"], b["terminal_observation"])
                ends += 1
    assert ends >= 4  # episode boundaries were crossed


def test_native_vector_env_trains_deterministically_and_refuses_a_population():
    """vec_env="native": the package's vector env in same-step autoreset, through the SB3
    adapter (transitions equal to DummyVecEnv's: tests/agents/test_sb3_vec_env.py)."""

    def tiny_native():
        return train("ppo", hri_games.ROBOT_VIEW_ID, {}, total_timesteps=256, seed=0, n_envs=2,
                     vec_env="native", hyperparams=TINY["ppo"])  # fmt: skip

    first, again = tiny_native(), tiny_native()
    p, q = _parameters(first.model), _parameters(again.model)
    assert all(torch.equal(p[k], q[k]) for k in p)
    assert first.config["vec_env"] == "native" and "--vec-env native" in first.config["command"]
    with pytest.raises(ValueError, match="population needs vec_env='dummy' or 'subproc'"):
        make_training_env(hri_games.ROBOT_VIEW_ID, {}, n_envs=2, seed=0, vec_env="native",
                          population="default")  # fmt: skip


# -- the shipped checkpoints ----------------------------------------------------------------


def _shipped(name: str):
    return make_robot(name) if SHIPPED[name][0] == "robot" else make_human(name)


def _env_of(config: dict, **overrides) -> gym.Env:
    kwargs = dict(config["env_kwargs"])
    if config["population"]:
        kwargs.update(config["population"][0]["env_kwargs"])
    return gym.make(config["env_id"], **{**kwargs, **overrides})


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_shipped_checkpoint_forward_pass_is_sb3s(name):
    """The agent's float64 copy of the actor gives SB3's own ``predict`` on every checkpoint."""
    agent = _shipped(name)
    assert isinstance(agent, Agent)
    env = _env_of(agent.config)
    obs = [env.reset(seed=HELD_OUT_SEED + i)[0] for i in range(4)]
    env.action_space.seed(0)
    for _ in range(40):  # states away from the start too
        o, _, terminated, truncated, _ = env.step(env.action_space.sample())
        obs.append(o)
        if terminated or truncated:
            env.reset()
    env.close()
    obs = np.array(obs)
    policy_action, _ = agent.model.predict(
        agent.normalize(obs).astype(np.float32), deterministic=True
    )
    expected = apply_action_transform(policy_action, agent.action_transform)
    np.testing.assert_allclose(agent.predict(obs)[0], expected, atol=1e-5)


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_shipped_checkpoint_loads_by_name_and_acts_in_the_action_space(name):
    agent = _shipped(name)
    stem = SHIPPED[name][1]
    root = resources.files("hri_games.agents.checkpoints")
    assert len((root / f"{stem}.zip").read_bytes()) < 1_000_000  # small MLPs
    config = json.loads((root / f"{stem}.json").read_text())
    assert agent.role == SHIPPED[name][0] == config["role"]
    assert agent.action_mode == config["action_mode"]
    assert config["provenance"]["git_commit"] and config["provenance"]["versions"]["torch"]
    env = _env_of(config)
    obs, _ = env.reset(seed=HELD_OUT_SEED)
    agent.reset(seed=0)
    for step in range(150):
        action, _ = agent.predict(obs, deterministic=step % 2 == 0)
        assert env.action_space.contains(action), action
        obs, *_ = env.step(action)
    env.close()
    agent.reset(seed=0)  # stochastic actions come from the agent's own seeded generator
    again = [agent.predict(obs, deterministic=False)[0] for _ in range(3)]
    agent.reset(seed=0)
    np.testing.assert_array_equal(
        again, [agent.predict(obs, deterministic=False)[0] for _ in range(3)]
    )
    assert not np.array_equal(again[0], again[1])
    if config["action_mode"] == "stiffness":  # the commanded stiffness, in the env's scale
        np.testing.assert_allclose(stiffness_to_action(agent.stiffness), again[-1], atol=1e-6)


class RandomPolicy:
    """Uniform actions from a seeded copy of the action space (SB3 protocol)."""

    def __init__(self, space, seed: int) -> None:
        self.space = space
        self.space.seed(seed)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.stack([self.space.sample() for _ in range(len(observation))]), state


def _mean_cost(policy, config: dict, episodes: int = 4) -> float:
    """Mean episode cost on held-out seeds: minus the env's return, the coordination cost plus
    the env's termination penalty for an episode ended by a safety limit."""
    if config["population"]:
        inner = HumanPopulationEnv(config["env_id"], config["env_kwargs"], config["population"])
    else:
        inner = gym.make(config["env_id"], **config["env_kwargs"])
    env = DummyVecEnv([lambda: Monitor(inner)])
    env.seed(HELD_OUT_SEED)
    returns, _ = evaluate_policy(policy, env, n_eval_episodes=episodes, return_episode_rewards=True)
    env.close()
    return -float(np.mean(returns))


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_learned_agent_beats_a_random_policy_on_held_out_seeds(name):
    """The learned agent pays at most half of what uniform random actions pay."""
    agent = _shipped(name)
    learned = _mean_cost(agent, agent.config)
    chance = _mean_cost(RandomPolicy(agent.action_space, seed=0), agent.config)
    assert learned < 0.5 * chance, (learned, chance)


def test_cli_with_eval_freq_beyond_the_run_saves_and_says_no_evaluation_ran(tmp_path, capsys):
    argv = ["train", "--algo", "ppo", "--timesteps", "64", "--n-envs", "1", "--seed", "0",
            "--hyperparams", json.dumps(TINY["ppo"]), "--no-progress-bar"]  # fmt: skip
    assert main([*argv, "--eval-freq", "1000", "--out", str(tmp_path / "none")]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert (summary["evaluations"], summary["last_eval_mean_return"]) == (0, None)
    assert "no evaluation ran: one runs every --eval-freq 1000 steps" in captured.err
    assert json.loads((tmp_path / "none.json").read_text())["evaluations"]["timesteps"] == []
    assert (tmp_path / "none.zip").is_file()
    assert main([*argv, "--eval-freq", "32", "--eval-episodes", "1"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["evaluations"] == 2 and np.isfinite(summary["last_eval_mean_return"])


def test_training_writes_nothing_to_the_system_temp_folder(tmp_path, monkeypatch, capsys):
    temp = tmp_path / "system-temp"
    temp.mkdir()
    monkeypatch.setattr("tempfile.tempdir", str(temp))
    monkeypatch.delenv("SB3_LOGDIR", raising=False)
    train("ppo", hri_games.ROBOT_VIEW_ID, {}, 64, seed=0, hyperparams=TINY["ppo"], verbose=1)
    assert list(temp.iterdir()) == []
    assert "total_timesteps" in capsys.readouterr().out  # verbose=1 still logs to stdout
