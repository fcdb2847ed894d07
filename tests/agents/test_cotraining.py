"""Co-training without Ray: the CoTrainingEnv against the env it wraps, the zoo, the loader of
exported policies (a TorchScript built here, so these run in the base environment)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hri_games.agents import make_human, make_robot
from hri_games.agents.cotrained import describe_space, load
from hri_games.agents.cotraining_env import CoTrainingEnv, make_game, observation_scale
from hri_games.agents.learned import apply_action_transform
from hri_games.agents.zoo import HUMAN_ZOO, SPLITS, zoo_members

ENV = {"scenario": "case2", "control_dt": 0.01}


def test_robot_learner_sees_the_wrapped_game_with_the_partner_inside():
    env = CoTrainingEnv(learners=("robot",), partner={"name": "corrective", "kwargs": {}},
                        env_kwargs=ENV)  # fmt: skip
    game = make_game(**ENV)
    human = make_human("corrective", dt=0.01)
    obs, _ = env.reset(seed=3)
    # The wrapper seeds its game from its own generator: replay that seed on a twin.
    game_seed = int(np.random.default_rng(3).integers(2**31 - 1))
    ref, _ = game.reset(seed=game_seed)
    np.testing.assert_array_equal(obs["robot"] * observation_scale("robot"), ref["robot"])
    action = np.array([0.3, -0.5], np.float32)
    for _ in range(50):
        obs, rewards, *_ = env.step({"robot": action})
        a_h, _ = human.predict(ref["human"])
        a_r = apply_action_transform(action, env.action_transform)
        ref, ref_rewards, _, _, _ = game.step({"robot": a_r, "human": a_h})
        assert rewards["robot"] == ref_rewards["robot"]
        np.testing.assert_allclose(obs["robot"] * observation_scale("robot"), ref["robot"],
                                   rtol=1e-6)  # fmt: skip
    assert list(obs) == ["robot"] and env.possible_agents == ["robot"]


def test_population_draws_are_seeded_and_cover_the_split():
    env = CoTrainingEnv(learners=("robot",), population=zoo_members("train"), env_kwargs=ENV)
    draws = []
    for seed in range(12):
        env.reset(seed=seed)
        draws.append(env.member)
    again = []
    for seed in range(12):
        env.reset(seed=seed)
        again.append(env.member)
    assert draws == again and set(draws) == {0, 1, 2}
    assert set(SPLITS["train"]).isdisjoint(SPLITS["test"])
    assert set(SPLITS["train"]) | set(SPLITS["test"]) == set(HUMAN_ZOO)


def test_bad_input_names_the_argument():
    with pytest.raises(ValueError, match="unknown population member 'grandma'"):
        zoo_members(["corrective_300", "grandma"])
    with pytest.raises(ValueError, match="population must be one of"):
        zoo_members("validation")
    with pytest.raises(ValueError, match="learners must be a non-empty subset"):
        CoTrainingEnv(learners=("robot", "cobot"), env_kwargs=ENV)
    with pytest.raises(ValueError, match="give exactly one of partner or population"):
        CoTrainingEnv(learners=("robot",), env_kwargs=ENV)
    with pytest.raises(ValueError, match="partner and population must be None"):
        CoTrainingEnv(partner={"name": "passive"}, env_kwargs=ENV)
    with pytest.raises(ValueError, match="unknown human 'grandma'"):
        CoTrainingEnv(learners=("robot",), partner={"name": "grandma"}, env_kwargs=ENV)
    with pytest.raises(ValueError, match="share an action_mode"):
        CoTrainingEnv(learners=("robot",), env_kwargs=ENV, population=[
            {"name": "passive", "kwargs": {"action_mode": "force"}},
            {"name": "corrective", "kwargs": {}}])  # fmt: skip


def _fake_export(tmp_path, role="robot", action_mode="stiffness"):
    """An exported policy as rllib_training writes it: a traced linear map and its config."""
    import torch

    game = make_game(**ENV)
    n = game.observation_space(role).shape[0]
    k = game.action_space(role).shape[0]
    torch.manual_seed(0)
    net = torch.nn.Linear(n, 2 * k).double()
    traced = torch.jit.trace(net, torch.zeros(1, n, dtype=torch.float64))
    torch.jit.save(traced, str(tmp_path / f"{role}.pt"))
    config = {"algo": "ppo", "role": role, "action_mode": action_mode, "control_dt": 0.01,
              "distribution": "TorchDiagGaussian",
              "spaces": {"observation": describe_space(game.observation_space(role)),
                         "action": describe_space(game.action_space(role))},
              "observation_scale": observation_scale(role).tolist(),
              "action_transform": None}  # fmt: skip
    (tmp_path / f"{role}.json").write_text(json.dumps(config))
    return net, config


def test_loader_runs_the_exported_map(tmp_path):
    import torch

    net, _ = _fake_export(tmp_path)
    agent = load(tmp_path, "robot")
    partner = {"name": "cotrained", "kwargs": {"path": str(tmp_path)}}
    env = CoTrainingEnv(learners=("human",), partner=partner, env_kwargs=ENV)
    assert env.partners[0].role == "robot"
    obs = np.random.default_rng(0).normal(size=(5, 10))
    action, state = agent.predict(obs)
    with torch.no_grad():
        mean = net(torch.as_tensor(obs / observation_scale("robot")))[:, :2].numpy()
    np.testing.assert_array_equal(action, np.clip(mean, -1, 1).astype(np.float32))
    assert state is None
    np.testing.assert_array_equal(agent.predict(obs[2])[0], action[2])  # batch-independent


def test_loader_refuses_missing_and_incompatible_checkpoints(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"robot\.pt not found"):
        load(tmp_path, "robot")
    _fake_export(tmp_path)
    with pytest.raises(ValueError, match="is a 'robot' policy, not a 'human'"):
        load(tmp_path / "robot.json", "human")
    with pytest.raises(ValueError, match=r"m = 3 .* expects \{'observation': \{'shape': \[15\]"):
        load(tmp_path, "robot", m=3)
    _fake_export(tmp_path, role="human", action_mode="impedance")
    config = json.loads((tmp_path / "human.json").read_text())
    config["action_mode"] = "force"  # a 4-dim impedance policy declared as a 2-dim force one
    (tmp_path / "human.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match=r"trained on other spaces.*'action': \{'shape': \[2\]"
                       r".*the checkpoint has .*'action': \{'shape': \[4\]"):  # fmt: skip
        load(tmp_path, "human")


@pytest.mark.kuka
def test_kuka_backend_steps_through_the_wrapper():
    env = CoTrainingEnv(learners=("robot",), population=zoo_members("test"),
                        env_kwargs={**ENV, "backend": "kuka"})  # fmt: skip
    try:
        obs, _ = env.reset(seed=0)
        for _ in range(5):
            obs, rewards, *_ = env.step({"robot": np.zeros(2, np.float32)})
        assert np.isfinite(obs["robot"]).all() and rewards["robot"] <= 0
    finally:
        env.close()


def test_shipped_cotrained_robot_beats_fixed_300_on_held_out_humans():
    # The acceptance claim, re-checked on the shipped policy: mean bare coordination cost
    # over the same 3 episodes (seeds) with each of the zoo's held-out humans. (Per episode it
    # may lose some.) The robot never met these humans: it was co-trained with a learning human.
    from hri_games.agents.rllib_training import evaluate

    robot = make_robot("ppo_cotrained")
    human = make_human("ppo_cotrained")
    assert (robot.role, human.role) == ("robot", "human")
    assert robot.config["run"] == human.config["run"]  # one co-training run, both learning
    assert robot.config["run"]["env_config"]["learners"] == ["robot", "human"]
    env_kwargs = {**ENV, "randomize": True}
    ours = evaluate(robot, zoo_members("test"), env_kwargs, episodes=3, seed=0)
    fixed = evaluate(make_robot("fixed_impedance", stiffness=300.0, dt=0.01),
                     zoo_members("test"), env_kwargs, episodes=3, seed=0)  # fmt: skip
    for label in SPLITS["test"]:
        assert ours[label]["terminated"] == 0
        assert ours[label]["robot_cost"] < fixed[label]["robot_cost"]
