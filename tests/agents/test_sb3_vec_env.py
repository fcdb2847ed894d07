"""The SB3 adapter of the native vector env (same-step autoreset) equals SB3's DummyVecEnv of
single views transition for transition, and SB3's own wrappers and PPO run on it."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode
from stable_baselines3 import PPO
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.vec_env import (
    DummyVecEnv,
    VecCheckNan,
    VecMonitor,
    VecNormalize,
)

import hri_games
from hri_games.agents.sb3_vec_env import SB3VectorEnv
from hri_games.agents.training import make_training_env
from hri_games.scenarios import CASE2

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SHORT = CASE2.with_changes(
    name="short",
    move_durations=(0.3, 0.3),
    rest_durations=(0.05, 0.05, 0.05),
    duration=0.75,
    force_limit=40.0,  # some episodes end at the force limit (terminated), others run out of time
    intervention=CASE2.intervention.__class__(
        target=(0.6, 0.0), start=0.1, move_time=0.2, release=0.4
    ),
)
KW = dict(scenario=SHORT, randomize=True, force_noise_std=0.5)
LOG_STIFFNESS = {"name": "log_stiffness", "low": 10.0, "high": 3000.0}


def ppo(env):
    """A tiny PPO that logs nowhere (no SB3 folder in the temp folder)."""
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


def native(n, env_id=hri_games.ROBOT_VIEW_ID, **kw):
    venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point",
                        autoreset_mode=AutoresetMode.SAME_STEP, **{**KW, **kw})  # fmt: skip
    return SB3VectorEnv(venv)


def dummy(n, env_id=hri_games.ROBOT_VIEW_ID, **kw):
    return DummyVecEnv([lambda: gym.make(env_id, **{**KW, **kw}) for _ in range(n)])


def assert_info_equal(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b)
    for key, value in b.items():
        np.testing.assert_array_equal(a[key], value, err_msg=key)
        assert type(a[key]) is type(value), key


def step_both(ours, theirs, actions, steps):
    """Step both side by side; returns (terminated, truncated) episode ends counted."""
    for venv in (ours, theirs):
        venv.seed(5)
    np.testing.assert_array_equal(ours.reset(), theirs.reset())
    for a, b in zip(ours.reset_infos, theirs.reset_infos, strict=True):
        assert_info_equal(a, b)
    terminated = truncated = 0
    for t in range(steps):
        (o1, r1, d1, i1), (o2, r2, d2, i2) = ours.step(actions[t]), theirs.step(actions[t])
        np.testing.assert_array_equal(o1, o2)
        assert o1.dtype == o2.dtype and r1.dtype == r2.dtype and d1.dtype == d2.dtype
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(d1, d2)
        for a, b in zip(i1, i2, strict=True):
            assert_info_equal(a, b)  # terminal_observation and TimeLimit.truncated included
            if "terminal_observation" in b:
                terminated += not b["TimeLimit.truncated"]
                truncated += b["TimeLimit.truncated"]
        for a, b in zip(ours.reset_infos, theirs.reset_infos, strict=True):
            assert_info_equal(a, b)
    return terminated, truncated


@pytest.mark.parametrize(
    ("env_id", "force_limit", "scale"),
    [(hri_games.ROBOT_VIEW_ID, 40.0, 1.0), (hri_games.HUMAN_VIEW_ID, 110.0, 1.0)],
)
def test_adapter_equals_dummy_vec_env_of_views(env_id, force_limit, scale):
    n, steps = 3, 240
    scenario = SHORT.with_changes(force_limit=force_limit)
    ours, theirs = native(n, env_id, scenario=scenario), dummy(n, env_id, scenario=scenario)
    shape = (steps, n, *ours.action_space.shape)
    actions = np.random.default_rng(3).uniform(-scale, scale, shape).astype(np.float32)
    try:
        terminated, truncated = step_both(ours, theirs, actions, steps)
    finally:
        ours.close()
        theirs.close()
    assert terminated >= 2 and truncated >= 2, (terminated, truncated)


def test_training_envs_native_and_dummy_give_the_same_transitions():
    """What ``train`` trains on: make_training_env "native" (VecMonitor over the adapter) and
    "dummy" (Monitor-wrapped views), with the log-stiffness action transform."""
    n, steps = 2, 160
    ours, theirs = (
        make_training_env(hri_games.ROBOT_VIEW_ID, KW, n_envs=n, seed=9, vec_env=v,
                          action_transform=LOG_STIFFNESS)
        for v in ("native", "dummy")
    )  # fmt: skip
    actions = np.random.default_rng(4).uniform(-1, 1, (steps, n, 2)).astype(np.float32)
    try:
        np.testing.assert_array_equal(ours.reset(), theirs.reset())
        episodes = 0
        for t in range(steps):
            (o1, r1, d1, i1), (o2, r2, d2, i2) = ours.step(actions[t]), theirs.step(actions[t])
            np.testing.assert_array_equal(o1, o2)
            np.testing.assert_array_equal(r1, r2)
            np.testing.assert_array_equal(d1, d2)
            for a, b in zip(i1, i2, strict=True):
                assert a.keys() == b.keys()
                if "episode" in b:
                    episodes += 1
                    np.testing.assert_array_equal(a["terminal_observation"],
                                                  b["terminal_observation"])  # fmt: skip
                    assert a["episode"]["l"] == b["episode"]["l"]
                    assert a["episode"]["r"] == pytest.approx(b["episode"]["r"], rel=1e-6)
    finally:
        ours.close()
        theirs.close()
    assert episodes >= 4


def test_sb3_wrappers_evaluation_and_ppo_run_on_the_adapter():
    venv = VecNormalize(VecCheckNan(VecMonitor(native(4)), raise_exception=True), gamma=0.95)
    try:
        assert venv.get_attr("render_mode") == [None] * 4
        assert venv.get_attr("num_envs", indices=[0, 2]) == [4, 4]
        assert venv.env_is_wrapped(gym.Wrapper) == [False] * 4
        model = ppo(venv)
        model.learn(total_timesteps=512)
        assert model.num_timesteps == 512 and len(model.ep_info_buffer) >= 4
        venv.training = False
        mean, _ = evaluate_policy(model, venv, n_eval_episodes=4, warn=False)
        assert np.isfinite(mean)
    finally:
        venv.close()


def test_same_seed_same_training():
    def run():
        env = VecNormalize(VecMonitor(native(2)), gamma=0.95)
        env.seed(1)
        model = ppo(env)
        model.learn(total_timesteps=128)
        env.close()
        return {k: v.clone() for k, v in model.policy.state_dict().items()}

    p, q = run(), run()
    assert all(torch.equal(p[k], q[k]) for k in p)


def test_seed_none_uses_no_global_generator_and_the_attribute_contract():
    venv = native(2)
    try:
        state = np.random.get_state()[1].copy()  # noqa: NPY002 - SB3's default draws from it
        seeds = venv.seed(None)
        np.testing.assert_array_equal(np.random.get_state()[1], state)  # noqa: NPY002
        assert seeds[1] == seeds[0] + 1
        venv.set_attr("deterministic_partner", True)
        assert venv.venv.deterministic_partner is True
        with pytest.raises(ValueError, match="indices: the native vector env's sub-envs share"):
            venv.set_attr("deterministic_partner", False, indices=[0])
        with pytest.raises(NotImplementedError, match=r"env_method\('render'\)"):
            venv.env_method("render")
        venv.set_options([{"randomize": False}, {}])
        with pytest.raises(ValueError, match="set_options: the vector env resets every sub-env"):
            venv.reset()
    finally:
        venv.close()


def test_the_adapter_refuses_next_step_autoreset():
    venv = gym.make_vec(
        hri_games.ROBOT_VIEW_ID, num_envs=2, vectorization_mode="vector_entry_point"
    )
    with pytest.raises(ValueError, match="same-step autoreset"):
        SB3VectorEnv(venv)
    venv.close()
