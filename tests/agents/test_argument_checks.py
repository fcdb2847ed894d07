"""Arguments the agents used to drop, override or take unchecked: each is now refused with an
error that names it (the axis count ``m``, a learned agent's ``dt``, ``reset`` seeds, a
partner's action mode, a stiffness beside a stiffness range, the ``train-ma`` options)."""

from __future__ import annotations

import argparse
import math

import gymnasium as gym
import numpy as np
import pytest

from hri_games.agents import make_human, make_robot
from hri_games.agents.cotraining_env import CoTrainingEnv
from hri_games.agents.partnered import (
    _StiffnessRandomizedHuman,
    human_vector_env,
    robot_vector_env,
    robot_view,
)
from hri_games.agents.registry import HUMANS, ROBOTS
from hri_games.interface import ObservationLayout

pytestmark = pytest.mark.usefixtures("one_torch_thread")

BAD_COUNTS = [0, -1, 2.5, "2", True, None]


@pytest.mark.parametrize("m", BAD_COUNTS)
def test_observation_layout_refuses_a_bad_axis_count(m):
    with pytest.raises(ValueError, match="m must be a positive integer"):
        ObservationLayout(m)


@pytest.mark.parametrize(
    "make, name", [(make_robot, n) for n in ROBOTS] + [(make_human, n) for n in HUMANS]
)
def test_every_registered_agent_refuses_a_bad_axis_count(make, name):
    """Every agent builds its layout through Agent.__init__, so each refuses m = 0 (the
    impedance robots took it and built an empty agent; lq_nash failed in a reduction) and
    m = 2.5 (a numpy shape error before) by name."""
    for m in (0, 2.5):
        with pytest.raises(ValueError, match="m must be a positive integer"):
            make(name, m=m)


def test_a_whole_float_axis_count_is_that_count():
    agent = make_robot("fixed_impedance", m=3.0)
    assert agent.m == 3 and type(agent.m) is int and agent.observation_size == 15


@pytest.mark.parametrize("name, make", [("ppo", make_robot), ("ppo_human", make_human),
                                        ("ppo_cotrained", make_robot)])  # fmt: skip
@pytest.mark.parametrize("dt", [0, -0.01, math.nan, math.inf, "0.01", True])
def test_learned_agents_refuse_a_bad_control_period(name, make, dt):
    with pytest.raises(ValueError, match="dt must be a"):
        make(name, dt=dt)


@pytest.mark.parametrize("name", ["ppo", "ppo_cotrained"])
def test_learned_agents_warn_off_their_trained_period(name):
    with pytest.warns(UserWarning, match=r"trained at control_dt = 0\.01 s, run at dt = 0\.001"):
        agent = make_robot(name, dt=0.001)
    assert agent.dt == 0.001
    assert make_robot(name).dt == 0.01  # the default: the trained period, no warning


def _stiffness_randomized():
    return _StiffnessRandomizedHuman("corrective", {"dt": 0.01}, (150.0, 800.0))


@pytest.mark.parametrize(
    "build",
    [
        lambda: make_human("corrective"),
        lambda: make_human("noisy_rational"),
        lambda: make_robot("ppo"),
        lambda: make_human("ppo_human"),
        lambda: make_robot("ppo_cotrained"),
        _stiffness_randomized,
    ],
    ids=["corrective", "noisy_rational", "ppo", "ppo_human", "ppo_cotrained", "randomized"],
)
def test_reset_checks_its_seed(build):
    agent = build()
    with pytest.raises(ValueError, match="seed must be a non-negative integer, got -1"):
        agent.reset(seed=-1)
    for seed in (True, 1.5, "3"):
        with pytest.raises(TypeError, match="seed must be an int or None"):
            agent.reset(seed=seed)
    agent.reset(seed=np.int64(3))  # numpy integers are seeds
    agent.reset(seed=None)


def test_a_partner_model_and_a_contradicting_action_mode_are_refused_alike():
    """The co-trainer took human_action='force' with a corrective (impedance) partner and
    built an impedance env without a word; it now says what the single views say (one check,
    agents.base.partner_action)."""
    with pytest.raises(ValueError) as cotraining:
        CoTrainingEnv(learners=("robot",), partner={"name": "corrective"},
                      env_kwargs={"human_action": "force", "control_dt": 0.01})  # fmt: skip
    with pytest.raises(ValueError) as view:
        robot_view(human="corrective", human_action="force")
    assert str(cotraining.value) == str(view.value)
    assert "human_action='force' contradicts the human model's action_mode 'impedance'" in str(
        view.value
    )
    env = CoTrainingEnv(learners=("robot",), partner={"name": "corrective"},
                        env_kwargs={"human_action": "impedance", "control_dt": 0.01})  # fmt: skip
    assert env.config.human_action == "impedance"  # the same mode, said twice, is fine
    env.close()


def test_a_stiffness_beside_a_stiffness_range_is_refused():
    """The range's draws replaced human_kwargs' stiffness (500 N/m asked, 404, 592, 668 N/m
    played after resets with seeds 0-2)."""
    with pytest.raises(ValueError, match=r"stiffness=500 contradicts human_stiffness_range"):
        robot_view(human_kwargs={"stiffness": 500}, human_stiffness_range=[150, 800])
    view = robot_view(human_kwargs={"force_noise_std": 0.0}, human_stiffness_range=[150, 800])
    view.close()


# -- train-ma's options, checked without Ray -----------------------------------------------
def _args(*argv: str) -> argparse.Namespace:
    from hri_games.agents.rllib_training import add_arguments

    return add_arguments(argparse.ArgumentParser()).parse_args(list(argv))


@pytest.fixture
def no_training(monkeypatch):
    """train_ma replaced by a stub that fails the test if the options reach the training."""
    from hri_games.agents import rllib_training

    def reached(*args, **kwargs):
        raise AssertionError(f"reached train_ma with {kwargs}")

    monkeypatch.setattr(rllib_training, "train_ma", reached)
    return rllib_training.run


@pytest.mark.parametrize(
    "argv, match",
    [
        (["--train", "robot", "--population", "train", "--partner-kwargs", '{"stiffness": 500}'],
         r"--partner-kwargs .* needs --partner"),
        (["--partner", "corrective", "--train", "robot", "--action-transform", "{bad"],
         r"^--action-transform must be a JSON object"),
        (["--partner", "corrective", "--train", "robot", "--hyperparams", "[1]"],
         r"^--hyperparams must be a JSON object, got '\[1\]'"),
        (["--partner", "corrective", "--train", "robot", "--partner-kwargs", "{"],
         r"^--partner-kwargs must be a JSON object"),
        (["--partner", "corrective", "--train", "robot", "--eval-episodes", "0"],
         r"--eval-episodes must be a positive integer, got 0"),
    ],
)  # fmt: skip
def test_train_ma_options_name_their_flag_before_training(no_training, argv, match):
    with pytest.raises(ValueError, match=match):
        no_training(_args(*argv))


def test_train_ma_passes_the_partner_kwargs_and_a_null_transform(monkeypatch):
    from hri_games.agents import rllib_training

    seen = {}

    def capture(algo, **kwargs):
        seen.update(kwargs)
        raise RuntimeError("stop")

    monkeypatch.setattr(rllib_training, "train_ma", capture)
    args = _args("--train", "robot", "--partner", "corrective", "--partner-kwargs",
                 '{"stiffness": 500}', "--action-transform", "null", "--seed", "3")  # fmt: skip
    with pytest.raises(RuntimeError, match="stop"):
        rllib_training.run(args)
    assert seen["partner"] == {"name": "corrective", "kwargs": {"stiffness": 500}}
    assert seen["action_transform"] is None and seen["seed"] == 3


def test_train_ma_and_evaluate_refuse_no_evaluation_episodes():
    """eval_episodes = 0 ran the whole training, then reported nan costs ("Mean of empty
    slice"); it is refused before the training (no Ray needed to get there)."""
    from hri_games.agents.rllib_training import evaluate, train_ma

    with pytest.raises(ValueError, match="eval_episodes must be a positive integer, got 0"):
        train_ma("ppo", learners=("robot",), partner="passive", eval_episodes=0)
    with pytest.raises(ValueError, match="episodes must be a positive integer, got 0"):
        evaluate(make_robot("fixed_impedance"), [{"name": "passive"}], {}, 0, seed=0)


@pytest.mark.parametrize(
    ("make", "own"),
    [
        (lambda **kw: gym.make("hri_games/CoAssemblyRobot-v1", **kw), "human_stiffness_range"),
        (lambda **kw: gym.make("hri_games/CoAssemblyHuman-v1", **kw), "robot_kwargs"),
        (lambda **kw: robot_vector_env(2, **kw), "human_kwargs"),
        (lambda **kw: human_vector_env(2, **kw), "robot_kwargs"),
    ],
)
def test_a_misspelt_view_keyword_is_refused_with_the_views_own_keywords_listed(make, own):
    # The env's own message listed only the env's keywords, as if "human" were wrong too.
    with pytest.raises(TypeError, match=r"unknown keyword argument\(s\) \['humann'\]") as err:
        make(humann="corrective")
    message = str(err.value)
    assert f"'{own}'" in message and "'deterministic_partner'" in message
    assert "'control_dt'" in message  # and the env's
