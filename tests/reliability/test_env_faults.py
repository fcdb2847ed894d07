"""Faults 3, 4, 7, 8 and 12: envs that are in a valid state or refuse to step, bounds and
strict types at the edge, and views that check the learner's action before the partner acts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hri_games.agents.partnered import robot_view
from hri_games.agents.registry import make_human, make_robot
from hri_games.envs import coassembly_v1
from hri_games.envs.config import (
    MAX_FORCE_NOISE_STD,
    MAX_PHYSICS_STEPS_PER_EPISODE,
    MAX_SUBSTEPS,
)
from hri_games.envs.render import TopView
from hri_games.scenarios import get_scenario


def _zero_actions(env):
    return {a: np.zeros(env.action_space(a).shape, dtype=np.float32) for a in env.possible_agents}


@pytest.mark.parametrize("backend", ["point", pytest.param("kuka", marks=pytest.mark.kuka)])
def test_a_failed_reset_leaves_no_agents_and_step_refuses_until_a_reset_works(backend, monkeypatch):
    env = coassembly_v1.parallel_env(backend=backend)
    try:
        env.reset(seed=0)
        env.step(_zero_actions(env))  # an episode is running
        backend_reset = env._sim.backend.reset

        def unreachable(*args, **kwargs):  # the injected fault: IK finds no pose
            raise ValueError("position [9.0, 9.0] is not reachable (injected)")

        monkeypatch.setattr(env._sim.backend, "reset", unreachable)
        with pytest.raises(ValueError, match="injected"):
            env.reset(seed=1)
        assert env.agents == []
        with pytest.raises(RuntimeError, match="without a running episode"):
            env.step(_zero_actions(env))
        monkeypatch.setattr(env._sim.backend, "reset", backend_reset)
        obs, _ = env.reset(seed=0)
        assert env.agents == ["robot", "human"] and np.all(np.isfinite(obs["robot"]))
    finally:
        env.close()


@pytest.mark.parametrize("where", ["reset", "autoreset", "same_step_autoreset"])
def test_a_failed_sub_env_reset_makes_the_vector_env_refuse_to_step(where, monkeypatch):
    """The native vector env: a sub-env whose reset (or next-step or same-step autoreset)
    fails holds no valid episode, so the whole vector env refuses to step until a reset
    succeeds."""
    import gymnasium as gym

    import hri_games

    short = get_scenario("case2").with_changes(duration=0.02, intervention=None)
    mode = "SameStep" if where == "same_step_autoreset" else "NextStep"
    vec = gym.make_vec(hri_games.ROBOT_VIEW_ID, num_envs=3, vectorization_mode="vector_entry_point",
                       scenario=short, randomize=False, autoreset_mode=mode)  # fmt: skip
    zeros = np.zeros((3, 2), np.float32)
    sim_reset = vec._sim.reset_env

    def fail_for_env_1(i, *args, **kwargs):
        if i == 1:
            raise ValueError("sub-env 1 cannot be reset (injected)")
        return sim_reset(i, *args, **kwargs)

    try:
        vec.reset(seed=0)
        if where == "autoreset":
            for _ in range(2):  # 0.02 s at 10 ms: the second step ends every episode
                vec.step(zeros)
        elif where == "same_step_autoreset":
            vec.step(zeros)  # the next one ends every episode and resets at once
        monkeypatch.setattr(vec._sim, "reset_env", fail_for_env_1)
        with pytest.raises(ValueError, match="injected"):
            vec.reset(seed=1) if where == "reset" else vec.step(zeros)
        with pytest.raises(RuntimeError, match="after a reset or autoreset of a sub-env failed"):
            vec.step(zeros)
        monkeypatch.setattr(vec._sim, "reset_env", sim_reset)
        obs, _ = vec.reset(seed=0)
        assert np.isfinite(obs).all()
        vec.step(zeros)
    finally:
        vec.close()


@pytest.mark.kuka
def test_kuka_reset_after_close_says_the_env_is_closed():
    env = coassembly_v1.parallel_env(backend="kuka")
    env.reset(seed=0)
    env.close()
    with pytest.raises(RuntimeError, match="closed kuka backend"):
        env.reset(seed=0)


def test_force_noise_is_bounded_and_observations_stay_finite_at_the_bound():
    with pytest.raises(ValueError, match=r"force_noise_std must be a finite number <= 10000"):
        coassembly_v1.parallel_env(force_noise_std=1e39)  # above float32's range
    with pytest.raises(ValueError, match=r"force_noise_lowpass_std must be a finite number <="):
        coassembly_v1.parallel_env(force_noise_lowpass_std=10 * MAX_FORCE_NOISE_STD)
    env = coassembly_v1.parallel_env(force_noise_std=MAX_FORCE_NOISE_STD)
    obs, _ = env.reset(seed=3)
    for _ in range(20):
        obs, rewards, *_ = env.step(_zero_actions(env))
        assert all(np.all(np.isfinite(o)) for o in obs.values())
        assert all(math.isfinite(r) for r in rewards.values())


def test_the_top_view_clips_a_huge_force_arrow():
    view = TopView(get_scenario("case2"), 96, 96)
    frame = view.draw([0.5, 0.0], [0.5, 0.0], [0.5, 0.0], [1e14, 0.0], 1.0)  # 4e11 m of arrow
    green = np.all(frame == (20, 150, 40), axis=-1)
    assert frame.shape == (96, 96, 3) and green.any()
    _, cols = np.nonzero(green)
    assert cols.max() == 95  # the arrow runs to the image's edge in +X, clipped there
    lost = view.draw([np.inf, 0.0], [0.5, 0.0], [0.5, 0.0], [0.0, 0.0], 0.0)  # x off the plane
    assert not np.all(lost == (20, 150, 40), axis=-1).any()  # no arrow, and no crash


def test_physics_steps_per_episode_and_per_control_step_are_capped_by_name():
    with pytest.raises(ValueError, match="MAX_PHYSICS_STEPS_PER_EPISODE"):
        coassembly_v1.parallel_env(physics_dt=3e-7)  # was: 7 GB precomputed at reset
    with pytest.raises(ValueError, match="MAX_SUBSTEPS"):
        coassembly_v1.parallel_env(physics_dt=1e-4, control_dt=1e-4 * (MAX_SUBSTEPS + 1))
    env = coassembly_v1.parallel_env()
    long = get_scenario("case1").with_changes(duration=MAX_PHYSICS_STEPS_PER_EPISODE * 2e-3)
    with pytest.raises(ValueError, match=r"options: an episode of .* MAX_PHYSICS_STEPS"):
        env.reset(seed=0, options={"scenario": long})


def test_reaction_delay_is_bounded_by_name():
    with pytest.raises(ValueError, match=r"reaction_delay must be a finite number <= 5.0 s"):
        make_human("noisy_rational", reaction_delay=1e9)  # was: 14.6 TiB at the first predict
    with pytest.raises(ValueError, match="MAX_DELAY_STEPS"):
        make_human("noisy_rational", reaction_delay=2.0, dt=1e-5)
    assert make_human("noisy_rational", reaction_delay=0.2, dt=0.01).delay_steps == 20


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: coassembly_v1.parallel_env(physics_dt="0.001"), "physics_dt must be a positive"),
        (lambda: coassembly_v1.parallel_env(physics_dt=True), "physics_dt must be a positive"),
        (lambda: coassembly_v1.parallel_env(force_noise_std=True), "force_noise_std must be a nu"),
        (lambda: make_robot("fixed_impedance", stiffness="300"), "stiffness must be a number"),
        (lambda: make_human("corrective", stiffness=True), "stiffness must be a number"),
        (lambda: robot_view(deterministic_partner="no"), "deterministic_partner must be True"),
        (lambda: robot_view(human_stiffness_range=(100, math.inf)), "human_stiffness_range must"),
    ],
    ids=["dt-str", "dt-bool", "noise-bool", "stiffness-str", "human-bool", "partner-str", "inf"],
)
def test_loose_types_and_infinite_ranges_are_refused_naming_the_argument(make, message):
    with pytest.raises((TypeError, ValueError), match=message):
        make()


@pytest.mark.parametrize("seed", [True, [1, 2], 1.5, "3"])
def test_views_apply_the_parallel_envs_seed_rules(seed):
    view, env = robot_view(), coassembly_v1.parallel_env()
    for reset in (view.reset, env.reset):
        with pytest.raises(TypeError, match="seed must be an int"):
            reset(seed=seed)


def test_a_negative_seed_and_a_non_numeric_offset_are_named():
    env = coassembly_v1.parallel_env()
    with pytest.raises(ValueError, match="seed must be a non-negative integer, got -1"):
        env.reset(seed=-1)
    with pytest.raises(TypeError, match=r"options\['initial_offset'\] must be a number"):
        env.reset(seed=0, options={"initial_offset": "far"})
    with pytest.raises(ValueError, match=r"options\['initial_offset'\] must be a finite number <="):
        env.reset(seed=0, options={"initial_offset": 1e300})  # would overflow float32


class _CountingPartner:
    """A stateful partner: its action depends on how often it was asked."""

    def __init__(self):
        self.calls = 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.calls += 1
        return np.full(4, np.tanh(self.calls / 10.0), dtype=np.float32), state


@pytest.mark.parametrize(
    "bad", [np.array([np.nan, 0.0]), np.zeros(3), "stiff"], ids=["nan", "shape", "str"]
)
def test_the_view_checks_the_learners_action_before_the_partner_acts(bad):
    from hri_games.envs.coassembly import CoAssemblyEnv
    from hri_games.envs.views import SingleAgentView

    partner = _CountingPartner()
    view = SingleAgentView(CoAssemblyEnv(), "robot", partner)
    view.reset(seed=0)
    view.step(np.zeros(2, dtype=np.float32))
    with pytest.raises(ValueError, match="action of agent 'robot'"):
        view.step(bad)
    assert partner.calls == 1  # the refused action changed nothing, the partner included
