"""Co-training with RLlib: the CLI and Python API, exports equal to RLlib's own modules, seeding,
the frozen-partner and population modes, bad input. Marked ``rllib``: ``make test`` runs them in
.venv-rllib; they skip only where RLlib is not installed. Runs are one tiny iteration each (the
learning itself is measured by the co-training run of the closing note, not here)."""

from __future__ import annotations

import importlib.util
import json
import shutil
import sys
import tempfile

import numpy as np
import pytest

from hri_games.agents.cotrained import load
from hri_games.agents.cotraining_env import DEFAULT_ACTION_TRANSFORM, observation_scale

HAVE_RLLIB = importlib.util.find_spec("ray") is not None and (
    importlib.util.find_spec("ray.rllib") is not None
)
_skip = pytest.mark.skipif(not HAVE_RLLIB, reason="RLlib is not installed (hri-games[rllib])")


def needs_rllib(test):
    """Mark ``rllib`` (make test runs these in .venv-rllib); skip only where RLlib is missing."""
    return pytest.mark.rllib(_skip(test))


TINY_PPO = {"train_batch_size_per_learner": 400, "minibatch_size": 200, "num_epochs": 1}
ENV = {"scenario": "case2", "control_dt": 0.01}


@pytest.fixture(scope="module")
def ray_session():
    """One local Ray for the module (the trainer then leaves it running), in a short folder."""
    if not HAVE_RLLIB:
        pytest.skip("RLlib is not installed (hri-games[rllib])")
    from hri_games import _ray

    folder = tempfile.mkdtemp(prefix="hri-ray-", dir="/tmp")
    ray = _ray.init_local(1, folder, extra="rllib")
    yield ray
    ray.shutdown()
    shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(scope="module")
def selfplay_run(ray_session, tmp_path_factory):
    """``hri-games train-ma`` co-training both agents for one iteration."""
    from hri_games.benchmarks.cli import main

    out = tmp_path_factory.mktemp("selfplay")
    argv = ["train-ma", "--train", "robot", "human", "--iterations", "1", "--seed", "5",
            "--hyperparams", json.dumps(TINY_PPO), "--eval-population", "none",
            "--out", str(out), "--quiet"]  # fmt: skip
    assert main(argv) == 0
    return out


def _rllib_actions(run_dir, role: str, raw_obs: np.ndarray) -> np.ndarray:
    """The deterministic action of RLlib's own saved RLModule (float32, RLlib's code)."""
    import torch
    from ray.rllib.core.rl_module.rl_module import RLModule

    module = RLModule.from_checkpoint(run_dir / "rllib" / "learner_group" / "learner" /
                                      "rl_module" / role)  # fmt: skip
    obs = torch.as_tensor(raw_obs / observation_scale(role), dtype=torch.float32)
    with torch.no_grad():
        inputs = module.forward_inference({"obs": obs})["action_dist_inputs"]
        dist = module.get_inference_action_dist_cls().from_logits(inputs)
        mode = dist.to_deterministic().sample()
        if type(dist).__name__ == "TorchSquashedGaussian":  # its to_deterministic() is the
            mode = torch.tanh(mode)  # pre-squash mean; the mode of the policy is squashed
        return np.clip(mode.numpy(), -1.0, 1.0)


def _observations(role: str, n: int = 6) -> np.ndarray:
    size = observation_scale(role).size
    return np.random.default_rng(1).normal(scale=[0.3] * 8 + [20.0] * 2 + [0.3] * (size - 10),
                                           size=(n, size))  # fmt: skip


@needs_rllib
@pytest.mark.parametrize("role", ["robot", "human"])
def test_exported_policies_act_as_rllibs_modules(selfplay_run, role):
    agent = load(selfplay_run, role)
    obs = _observations(role)
    ours, _ = agent.predict(obs)
    theirs = _rllib_actions(selfplay_run, role, obs)
    if role == "robot":  # ours maps through the log-stiffness scale the robot trained with
        from hri_games.agents.learned import apply_action_transform

        theirs = apply_action_transform(theirs, agent.action_transform)
    np.testing.assert_allclose(ours, theirs, rtol=1e-5, atol=1e-6)


@needs_rllib
def test_run_record_and_same_seed_same_policy(selfplay_run, tmp_path):
    from hri_games.agents.rllib_training import train_ma

    run = json.loads((selfplay_run / "run.json").read_text())
    assert run["seed"] == 5 and len(run["learning_curve"]) == 1
    assert run["learning_curve"][0]["env_steps"] >= TINY_PPO["train_batch_size_per_learner"]
    assert run["provenance"]["versions"]["torch"].startswith("2.13.0")
    assert run["command"].startswith("hri-games train-ma --algo ppo --train robot human")
    again = train_ma("ppo", learners=("robot", "human"), iterations=1, seed=5,
                     hyperparams=TINY_PPO, eval_population=None, progress=False)  # fmt: skip
    obs = _observations("robot")
    np.testing.assert_array_equal(again.agents["robot"].predict(obs)[0],
                                  load(selfplay_run, "robot").predict(obs)[0])  # fmt: skip


@needs_rllib
def test_sac_robot_against_the_population_evaluated_on_held_out_humans(ray_session, tmp_path):
    from hri_games.agents.rllib_training import train_ma
    from hri_games.agents.zoo import SPLITS

    hyperparams = {"num_steps_sampled_before_learning_starts": 90,  # 10 updates in 100 steps
                   "train_batch_size_per_learner": 32}  # fmt: skip
    result = train_ma("sac", learners=("robot",), population="train", iterations=1, seed=0,
                      hyperparams=hyperparams, eval_population="test", eval_episodes=1,
                      out=tmp_path, progress=False)  # fmt: skip
    assert set(result.config["evaluations"]["humans"]) == set(SPLITS["test"])
    assert result.agents["robot"].config["distribution"] == "TorchSquashedGaussian"
    obs = _observations("robot")
    theirs = _rllib_actions(tmp_path, "robot", obs)
    from hri_games.agents.learned import apply_action_transform

    ours = load(tmp_path, "robot").predict(obs)[0]
    expected = apply_action_transform(theirs, DEFAULT_ACTION_TRANSFORM)
    np.testing.assert_allclose(ours, expected, rtol=1e-5)


@needs_rllib
def test_human_against_a_frozen_cotrained_robot(ray_session, selfplay_run, tmp_path):
    from hri_games.agents.rllib_training import train_ma

    frozen = {"name": "cotrained", "kwargs": {"path": str(selfplay_run)}}
    result = train_ma("ppo", learners=("human",), partner=frozen, iterations=1, seed=1,
                      hyperparams=TINY_PPO, out=tmp_path, progress=False)  # fmt: skip
    assert set(result.agents) == {"human"} and (tmp_path / "human.pt").is_file()
    assert result.config["env_config"]["partner"] == frozen


def test_bad_input_before_any_training(monkeypatch):
    from hri_games.agents.rllib_training import train_ma

    with pytest.raises(ValueError, match=r"algo must be one of \('ppo', 'sac'\), got 'dqn'"):
        train_ma("dqn", learners=("robot",), partner="passive")
    with pytest.raises(ValueError, match="unknown population member 'grandma'"):
        train_ma("ppo", learners=("robot",), population=["grandma"])
    with pytest.raises(ValueError, match="only 'robot' learns: give a partner or a population"):
        train_ma("ppo", learners=("robot",))
    with pytest.raises(ValueError, match="unknown robot 'r2d2'"):
        train_ma("ppo", learners=("human",), partner="r2d2")
    monkeypatch.setitem(sys.modules, "ray", None)
    from hri_games._ray import RayMissingError

    with pytest.raises(RayMissingError, match=r"pip install 'hri-games\[rllib\]'"):
        train_ma("ppo", learners=("robot",), partner="passive")
