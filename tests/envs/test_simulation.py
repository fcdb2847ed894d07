"""The simulation's step result and reference caching (envs/simulation.py, envs/references.py)."""

import pickle
from copy import deepcopy

import numpy as np
import pytest

from hri_games.cost import QuadraticCost
from hri_games.envs.backends.point import PointBackend
from hri_games.envs.config import config_from_kwargs
from hri_games.envs.simulation import AGENTS, Simulation, StepResult

# Weights with off-diagonal entries (the compiled step's cross products of the samples)
_FULL_COST = QuadraticCost(Q1=[[50.0, 10.0], [10.0, 20.0]], Q2=[[2.0, 0.5], [0.5, 1.0]],
                           R1=[1e-4, 2e-4], R2=[1e-3, 5e-4])  # fmt: skip


def _snapshot(result: StepResult) -> dict:
    return {name: np.array(getattr(result, name), copy=True) for name in StepResult._fields}


def test_step_result_is_frozen_and_kept_by_later_steps_and_resets():
    sim = Simulation(config_from_kwargs({"control_dt": 1e-2}), num_envs=3)
    for i in range(3):
        sim.reset_env(i, seed=i)
    rng = np.random.default_rng(0)
    width = sim.robot_dim + sim.human_dim
    result = sim.step(rng.uniform(-1, 1, (3, width)))
    with pytest.raises(AttributeError):
        result.state = None  # type: ignore[misc]
    before = _snapshot(result)
    assert result.reward.shape == (3, len(AGENTS)) and result.state.shape == (3, sim.state_size)
    first = sim.reset_env(1, seed=9)  # a reset writes the current rows, not the result's
    np.testing.assert_array_equal(sim.state[1], first)
    sim.step(rng.uniform(-1, 1, (3, width)))
    for key, value in _snapshot(result).items():
        np.testing.assert_array_equal(value, before[key], err_msg=key)


def test_reference_grid_of_a_fixed_scenario_is_reused_and_random_variants_are_not_kept():
    fixed = Simulation(config_from_kwargs({}), num_envs=1)
    fixed.reset_env(0, seed=0)
    grid = fixed.references._grids[0]
    fixed.reset_env(0, seed=1)
    assert fixed.references._grids[0] is grid  # the unchanged scenario's samples, not rebuilt
    random = Simulation(config_from_kwargs({"randomize": True}), num_envs=1)
    random.reset_env(0, seed=0)
    first = random.references._grids[0]
    random.reset_env(0, seed=1)
    assert random.references._grids[0] is not first
    assert not random.references._cache  # variants are never seen again: not kept


def test_live_window_equals_the_formula_path_and_its_buffers_last_until_the_next_call():
    """Live windows of random variants (all envs, and one env's current sample) equal
    ScenarioBatch.evaluate at (k + arange(n + 1)) physics_dt bit for bit; an all-env window's
    arrays are reused by the next all-env window, not by a rows window."""
    from hri_games.envs.references import References
    from hri_games.scenarios import SCENARIOS, randomize

    rng = np.random.default_rng(3)
    refs = References(6, 2, 1e-3, 10)
    for i in range(6):
        scenario = randomize(SCENARIOS["case2" if i % 2 else "case1"], rng)
        refs.start(i, scenario, 12000, grid=False, cache=False)
    k = rng.integers(0, 12000, 6)
    win = refs.window(k)
    kept = [np.copy(a) for a in win.samples(10)]
    t = (k + np.arange(11)[:, None]) * 1e-3
    x_d, v_d, x_h, v_h, engaged = refs.paths.evaluate(t, velocity="last")
    names = ("x_d", "x_h", "x_d_dot", "x_h_dot", "engaged")
    for name, got, want in zip(names, win.samples(10),
                               (x_d, x_h, v_d[-1], v_h[-1], engaged[-1]), strict=True):  # fmt: skip
        np.testing.assert_array_equal(got, want, err_msg=name)
    one = refs.window(k + 5, rows=[4], end_only=True).samples(0)
    want = refs.paths.evaluate(((k[4] + 5) * 1e-3) * np.ones((1, 1)), rows=[4], velocity="last")
    np.testing.assert_array_equal(one[1], want[2])
    np.testing.assert_array_equal(one[3], want[3][-1])
    for name, got, value in zip(names, win.samples(10), kept, strict=True):
        np.testing.assert_array_equal(got, value, err_msg=name)  # a rows window left them alone
    assert refs.window(k + 10).x_d is win.x_d  # the next all-env window rewrites them


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2"])
def test_point_backend_refuses_a_bad_batch_size(bad):
    with pytest.raises((ValueError, TypeError), match="num_envs"):
        PointBackend(1e-3, num_envs=bad)


def test_bad_shapes_are_refused_with_the_argument_named():
    from hri_games.envs.backends import PhysicsCommand
    from hri_games.scenarios import SCENARIOS
    from hri_games.trajectory import PathBatch

    backend = PointBackend(1e-3, num_envs=2)
    good = PhysicsCommand(*(np.zeros((2, 2)) for _ in range(6)))
    with pytest.raises(ValueError, match=r"command.human_point must have shape \(2, 2\)"):
        backend.simulate(good._replace(human_point=np.zeros((1, 2))), np.zeros((3, 2, 2)))
    with pytest.raises(ValueError, match=r"x_d must have shape \(n, 2, 2\)"):
        backend.simulate(good, np.zeros((3, 5000, 2)))
    batch = PathBatch(3, 2)
    with pytest.raises(ValueError, match=r"t must have shape \(T, 3\)"):
        batch(np.zeros((2, 5)))
    with pytest.raises(ValueError, match="rows must be indices"):
        batch(np.zeros((2, 1)), rows=[7])
    with pytest.raises(ValueError, match="t must be finite"):
        SCENARIOS["case2"].intent(np.nan)
    sim = Simulation(config_from_kwargs({}), num_envs=1)
    sim.reset_env(0, seed=0)
    with pytest.raises(ValueError, match=r"actions must have shape \(1, 6\)"):
        sim.step(np.zeros((1, 8)))


def test_a_one_env_native_vector_env_steps_past_truncation():
    """Next-step autoreset with N = 1: the step after a truncation resets (it read past the
    reference grid once)."""
    import gymnasium as gym

    import hri_games

    vec = gym.make_vec(hri_games.ROBOT_VIEW_ID, num_envs=1, vectorization_mode="vector_entry_point",
                       randomize=False, max_cycles=2)  # fmt: skip
    try:
        vec.reset(seed=0)
        action = np.zeros(vec.action_space.shape, np.float32)
        truncated = [bool(vec.step(action)[3][0]) for _ in range(5)]
        assert truncated == [False, True, False, False, True]  # the third step is the reset's
    finally:
        vec.close()


@pytest.mark.parametrize(
    "kwargs",
    [
        {"control_dt": 1e-2, "randomize": True, "force_noise_std": 0.3},
        {"game": "general_sum", "robot_action": "log_stiffness", "human_action": "force"},
        {"robot_action": "force", "control_dt": 5e-3, "force_noise_lowpass_std": 0.2},
    ],
    ids=["random-noisy", "general-force-human", "force-robot-lowpass"],
)
def test_compiled_step_equals_the_backend_trace_path_bit_for_bit(kwargs):
    """The point backend's physics inside the compiled step and the same backend through
    ``simulate`` and its trace (the kuka path) give the same numbers, exactly."""
    config = config_from_kwargs(kwargs)
    sims = [Simulation(config, num_envs=3, compiled_step=flag) for flag in (True, False)]
    assert sims[0]._compiled and not sims[1]._compiled
    rng = np.random.default_rng(3)
    width = sims[0].robot_dim + sims[0].human_dim
    for sim in sims:
        for i in range(3):
            sim.reset_env(i, seed=10 + i)
    for _ in range(150):
        actions = rng.uniform(-1.2, 1.2, (3, width))
        results = [sim.step(actions) for sim in sims]
        for name in StepResult._fields:
            np.testing.assert_array_equal(*(getattr(r, name) for r in results), err_msg=name)
    for i in range(3):  # and the episodes that follow a reset
        rows = [sim.reset_env(i, seed=99) for sim in sims]
        np.testing.assert_array_equal(*rows)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"control_dt": 1e-3, "randomize": False},
        {"randomize": True, "game": "general_sum", "robot_cost": _FULL_COST},
        {"robot_action": "log_stiffness", "human_cost": _FULL_COST, "force_noise_std": 0.2},
    ],
    ids=["1khz-grid", "random-full-weights", "log-stiffness-noisy-full-weights"],
)
def test_lockstep_blocks_equal_the_backend_trace_path_bit_for_bit(kwargs):
    """The compiled step runs its stages in lockstep over blocks of envs (envs/lanes.py): with
    two full blocks and a partial one (and a live window's block split into them), every env
    gives the per-env stages' numbers through the backend's trace, exactly; full weights (the
    cross products of the samples) and safety stops included."""
    from hri_games.envs.lanes import LANES

    config = config_from_kwargs(kwargs)
    N = 2 * LANES + 5
    sims = [Simulation(config, num_envs=N, compiled_step=flag) for flag in (True, False)]
    rng = np.random.default_rng(11)
    width = sims[0].robot_dim + sims[0].human_dim
    for sim in sims:
        for i in range(N):
            sim.reset_env(i, seed=i)
    stops = 0
    for _ in range(40):
        actions = rng.uniform(-1.5, 1.5, (N, width))
        results = [sim.step(actions) for sim in sims]
        for name in StepResult._fields:
            np.testing.assert_array_equal(*(getattr(r, name) for r in results), err_msg=name)
        stops += int(results[0].terminated.sum())
        for i in np.flatnonzero(results[0].terminated | results[0].truncated):
            for sim in sims:
                sim.reset_env(int(i))
    assert stops > 0  # the safety codes were exercised


@pytest.mark.parametrize("num_envs", [1, 3])
def test_compiled_step_reads_the_new_grid_after_a_reset_changes_the_scenario(num_envs):
    """The compiled step keeps its grid window between steps; a reset to another scenario (all
    envs, then one of them: no longer on one grid) must not leave it reading the old one. The
    trace path builds its window afresh every step: the reference."""
    config = config_from_kwargs({"control_dt": 0.01})  # 3.5 s a phase: case 2's human moves at 2 s
    sims = [Simulation(config, num_envs, compiled_step=flag) for flag in (True, False)]
    rng = np.random.default_rng(5)
    width = sims[0].robot_dim + sims[0].human_dim
    plan = [list(range(num_envs))] * 2 + [[0]]  # every env to case 1, back to case 2, env 0 alone
    for envs, scenario in zip(plan, ("case1", "case2", "case1"), strict=True):
        for sim in sims:
            for i in envs:
                sim.reset_env(i, seed=i, options={"scenario": scenario})
        for _ in range(350):
            actions = rng.uniform(-1.0, 1.0, (num_envs, width))
            results = [sim.step(actions) for sim in sims]
            np.testing.assert_array_equal(results[0].state, results[1].state, err_msg=scenario)


@pytest.mark.parametrize(
    "num_envs, kwargs",
    [(1, {"control_dt": 0.01}), (3, {"control_dt": 0.01}),
     (3, {"control_dt": 0.01, "randomize": True}), (1, {"control_dt": 0.001})],
    ids=["one-env", "grid", "random-variants", "1kHz"],
)  # fmt: skip
@pytest.mark.parametrize("copy", ["pickle", "deepcopy"])
def test_a_copied_simulation_steps_and_resets_as_the_original(num_envs, kwargs, copy):
    """A copy (what SubprocVecEnv and SuperSuit ship to their workers, or a deepcopy) steps as
    the original, bit for bit, through resets, once the reference moves (the first second of
    case 2 is at rest: a copy that reads a frozen reference index would pass until then).
    The one-env step's compiled entry point does not pickle: the copy takes its own."""
    sim = Simulation(config_from_kwargs(kwargs), num_envs=num_envs)
    for i in range(num_envs):
        sim.reset_env(i, seed=4 + i)
    rng = np.random.default_rng(8)
    width = sim.robot_dim + sim.human_dim
    sim.step(rng.uniform(-1, 1, (num_envs, width)))  # the entry point is taken at the first step
    clone = pickle.loads(pickle.dumps(sim)) if copy == "pickle" else deepcopy(sim)
    steps = round(2.5 / sim.config.control_dt)  # the reference starts moving at 1 s
    for t in range(steps):
        if t == steps // 5:  # a reset of env 0 in both, at 0.5 s: it then runs 2 s
            np.testing.assert_array_equal(sim.reset_env(0, seed=1), clone.reset_env(0, seed=1))
        actions = rng.uniform(-1, 1, (num_envs, width))
        a, b = sim.step(actions), clone.step(actions)
        np.testing.assert_array_equal(a.state, b.state, err_msg=f"step {t}")
        np.testing.assert_array_equal(a.flat, b.flat, err_msg=f"step {t}")
    assert sim.episodes["k"].min() > round(1.5 / sim.config.physics_dt)  # and it moved
