"""The native vector env equals N single views step for step, exactly, autoresets included."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import hri_games
from hri_games.agents.partnered import human_view, robot_view
from hri_games.scenarios import CASE2

SHORT = CASE2.with_changes(
    name="short",
    move_durations=(0.3, 0.3),
    rest_durations=(0.05, 0.05, 0.05),
    duration=0.75,
    intervention=CASE2.intervention.__class__(
        target=(0.6, 0.0), start=0.1, move_time=0.2, release=0.4
    ),
)


def compare(vec, views, seeds, actions_of, steps):
    """Step ``vec`` and single ``views`` side by side (next-step autoreset emulated); ``views``
    is a list (one per sub-env) or a dict {sub-env index: view} for a sample of them."""
    views = views if isinstance(views, dict) else dict(enumerate(views))
    obs, _ = vec.reset(seed=seeds)
    for i, view in views.items():
        np.testing.assert_array_equal(obs[i], view.reset(seed=seeds[i])[0])
    done = np.zeros(vec.num_envs, dtype=bool)
    episodes = 0
    for t in range(steps):
        actions = actions_of(t, vec.num_envs)
        obs, rewards, terms, truncs, infos = vec.step(actions)
        for i, view in views.items():
            if done[i]:
                o, info = view.reset()
                r, te, tr = 0.0, False, False
                episodes += 1
            else:
                o, r, te, tr, info = view.step(actions[i])
            np.testing.assert_array_equal(obs[i], o)
            assert (rewards[i], terms[i], truncs[i]) == (r, te, tr)
            for key in ("x", "u", "f", "f_measured", "cost"):
                np.testing.assert_array_equal(infos[key][i], info[key])
            assert infos["safety"][i] == info["safety"]
        done = terms | truncs
    return episodes


def test_make_vec_uses_the_native_vector_env():
    vec = gym.make_vec(hri_games.ROBOT_VIEW_ID, num_envs=4, vectorization_mode="vector_entry_point")
    assert vec.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    assert vec.observation_space.shape == (4, 10) and vec.action_space.shape == (4, 2)
    obs, infos = vec.reset(seed=0)
    assert obs.dtype == np.float32 and infos["_x"].all()
    vec.close()


def test_robot_vector_env_equals_single_views_with_random_scenarios_and_noise():
    kw = dict(scenario=SHORT, randomize=True, force_noise_std=0.5, force_noise_lowpass_std=0.2)
    vec = hri_games.agents.partnered.robot_vector_env(5, **kw)
    views = [robot_view(**kw) for _ in range(5)]
    rng = np.random.default_rng(0)
    table = rng.uniform(-1, 1, (300, 5, 2)).astype(np.float32)
    episodes = compare(vec, views, [11, 12, 13, 14, 15], lambda t, n: table[t], 300)
    assert episodes >= 10  # several autoresets per sub-env


def test_a_large_batch_equals_single_views():
    """Past 64 envs (WINDOW_BLOCK) the live window is evaluated block by block, and the
    lockstep blocks of 16 envs end in a partial one (70 = 4 x 16 + 6): views 0, 37 and 69
    sit in the first, a middle and the partial block."""
    kw = dict(scenario=SHORT, randomize=True, force_noise_std=0.5)
    N = 70
    vec = hri_games.agents.partnered.robot_vector_env(N, **kw)
    views = {i: robot_view(**kw) for i in (0, 37, 69)}
    table = np.random.default_rng(1).uniform(-1, 1, (160, N, 2)).astype(np.float32)
    episodes = compare(vec, views, list(range(100, 100 + N)), lambda t, n: table[t], 160)
    assert episodes >= 3


def test_human_vector_env_equals_single_views_out_of_lockstep():
    """Some sub-envs leave the workspace early: the shared reference grid is then gathered."""
    kw = dict(scenario=SHORT, human_action="force", control_dt=0.005)
    vec = hri_games.agents.partnered.human_vector_env(4, **kw)
    views = [human_view(**kw) for _ in range(4)]
    push = np.array([[1.0, 0.0], [0.0, -0.6], [0.05, 0.0], [0.0, 0.0]], np.float32)
    episodes = compare(vec, views, [1, 2, 3, 4], lambda t, n: push * (1 + (t % 3) / 3), 400)
    assert episodes >= 4


def test_int_seed_reproduces_gymnasiums_sync_vector_env():
    """Gymnasium's convention: an int seed s seeds sub-env i with s + i, so the native vector env
    and SyncVectorEnv of views (gymnasium.make_vec "sync") give the same episodes."""
    kw = dict(scenario=SHORT, randomize=True, force_noise_std=0.3)
    native = gym.make_vec(hri_games.ROBOT_VIEW_ID, num_envs=3,
                          vectorization_mode="vector_entry_point", **kw)  # fmt: skip
    sync = gym.make_vec(hri_games.ROBOT_VIEW_ID, num_envs=3, vectorization_mode="sync", **kw)
    assert sync.metadata["autoreset_mode"] is native.metadata["autoreset_mode"]
    obs_native, _ = native.reset(seed=42)
    obs_sync, _ = sync.reset(seed=42)
    np.testing.assert_array_equal(obs_native, obs_sync)
    assert not np.array_equal(obs_native[0], obs_native[1])
    rng = np.random.default_rng(0)
    for _ in range(120):  # through an autoreset (0.75 s episodes at 10 ms)
        actions = rng.uniform(-1, 1, (3, 2)).astype(np.float32)
        out_native, out_sync = native.step(actions), sync.step(actions)
        for a, b in zip(out_native[:4], out_sync[:4], strict=True):
            np.testing.assert_array_equal(a, b)
    native.close()
    sync.close()


def _until_truncated(vec, limit: int = 200):
    """Reset with seed 0 and step with zero actions until a sub-env truncates; that step."""
    vec.reset(seed=0)
    for _ in range(limit):
        out = vec.step(np.zeros(vec.action_space.shape, np.float32))
        if out[3].any():
            return out
    pytest.fail(f"no truncation in {limit} steps")


def test_next_step_autoreset():
    vec = hri_games.agents.partnered.robot_vector_env(2, scenario=SHORT, randomize=False)
    obs, rewards, terms, truncs, _ = _until_truncated(vec)
    assert truncs.all() and not terms.any() and rewards[0] < 0
    obs, rewards, terms, truncs, infos = vec.step(np.zeros((2, 2), np.float32))
    np.testing.assert_array_equal(rewards, [0.0, 0.0])
    assert not (terms.any() or truncs.any()) and np.all(infos["t"] == 0.0)
    np.testing.assert_allclose(obs[:, :2], np.array([SHORT.via_points[0]] * 2), rtol=1e-7)


def test_batched_partner_is_required():
    with pytest.raises(ValueError, match="batched = False"):
        gym.make_vec(hri_games.HUMAN_VIEW_ID, num_envs=2, vectorization_mode="vector_entry_point",
                     robot="hand_guiding")  # fmt: skip


def test_a_constructor_error_leaves_nothing_to_fail_on_close():
    # Gymnasium < 1.3's VectorEnv.__del__ calls close() on the half-built object.
    from hri_games.envs.vector import CoAssemblyVectorEnv

    partner = hri_games.agents.make_human("passive")
    with pytest.raises(ValueError, match="backend: the native vector env runs 'point' only"):
        CoAssemblyVectorEnv(2, "robot", partner, backend="kuka")
    half_built = CoAssemblyVectorEnv.__new__(CoAssemblyVectorEnv)  # what __del__ sees
    half_built.close()
    assert half_built.closed


# -- same-step autoreset: equal to gymnasium's SyncVectorEnv of views -----------------------------


def assert_infos_equal(ours: dict, theirs: dict, where: str = "infos") -> None:
    """Batched infos, recursively: the same keys, masks and values (``final_obs`` per sub-env)."""
    assert sorted(ours) == sorted(theirs), where
    for key, value in theirs.items():
        if isinstance(value, dict):
            assert_infos_equal(ours[key], value, f"{where}[{key!r}]")
        elif key == "final_obs":
            assert ours[key].dtype == object and len(ours[key]) == len(value)
            for a, b in zip(ours[key], value, strict=True):
                assert (a is None) == (b is None), where
                if b is not None:
                    np.testing.assert_array_equal(a, b)
                    assert a.dtype == b.dtype
        else:
            np.testing.assert_array_equal(ours[key], value, err_msg=f"{where}[{key!r}]")


def compare_with_sync(env_id, kw, seed, actions_of, steps, mode=AutoresetMode.SAME_STEP):
    """Step the native vector env and ``SyncVectorEnv`` of views (``mode``) side by side;
    returns the (terminations, truncations) counted."""
    n = 4
    native = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point",
                          autoreset_mode=mode, **kw)  # fmt: skip
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": mode}, **kw)  # fmt: skip
    assert native.metadata["autoreset_mode"] is sync.metadata["autoreset_mode"] is mode
    try:
        (obs_a, info_a), (obs_b, info_b) = native.reset(seed=seed), sync.reset(seed=seed)
        np.testing.assert_array_equal(obs_a, obs_b)
        assert_infos_equal(info_a, info_b)
        ends = np.zeros(2, dtype=int)
        for t in range(steps):
            actions = actions_of(t, n)
            ours, theirs = native.step(actions), sync.step(actions)
            for a, b in zip(ours[:4], theirs[:4], strict=True):
                np.testing.assert_array_equal(a, b)
                assert a.dtype == b.dtype
            assert_infos_equal(ours[4], theirs[4])
            ends += [theirs[2].sum(), theirs[3].sum()]
        return tuple(ends)
    finally:
        native.close()
        sync.close()


def test_same_step_robot_equals_sync_vector_env_of_views():
    """A 40 N force limit: some episodes end at it (terminated), the others run out of time."""
    kw = dict(scenario=SHORT.with_changes(force_limit=40.0), randomize=True, force_noise_std=0.5,
              force_noise_lowpass_std=0.2)  # fmt: skip
    table = np.random.default_rng(2).uniform(-1, 1, (250, 4, 2)).astype(np.float32)
    terminated, truncated = compare_with_sync(
        hri_games.ROBOT_VIEW_ID, kw, 21, lambda t, n: table[t], 250
    )
    assert terminated >= 4 and truncated >= 4, (terminated, truncated)


def test_same_step_human_equals_sync_vector_env_of_views_ending_by_termination():
    """Some sub-envs leave the workspace (terminated), the others run out of time (truncated)."""
    kw = dict(scenario=SHORT, human_action="force", control_dt=0.005)
    push = np.array([[1.0, 0.0], [0.0, -0.6], [0.05, 0.0], [0.0, 0.0]], np.float32)
    terminated, truncated = compare_with_sync(
        hri_games.HUMAN_VIEW_ID, kw, [1, 2, 3, 4], lambda t, n: push * (1 + (t % 3) / 3), 400
    )
    assert terminated >= 2 and truncated >= 2, (terminated, truncated)


def test_next_step_with_infos_equals_sync_vector_env_of_views():
    kw = dict(scenario=SHORT, human_action="force", control_dt=0.005)
    push = np.array([[1.0, 0.0], [0.0, -0.6], [0.05, 0.0], [0.0, 0.0]], np.float32)
    terminated, truncated = compare_with_sync(
        hri_games.HUMAN_VIEW_ID, kw, 5, lambda t, n: push, 400, mode=AutoresetMode.NEXT_STEP
    )
    assert terminated >= 2 and truncated >= 2, (terminated, truncated)


def test_same_step_autoreset_returns_the_first_observation_at_once():
    vec = hri_games.agents.partnered.robot_vector_env(
        2, scenario=SHORT, randomize=False, autoreset_mode="SameStep"
    )
    assert vec.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    assert type(vec).metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP  # per instance
    obs, rewards, terms, truncs, infos = _until_truncated(vec)
    assert truncs.all() and not terms.any() and rewards[0] < 0
    assert infos["_final_obs"].all() and infos["_final_info"].all()
    np.testing.assert_array_equal(infos["t"], [0.0, 0.0])
    assert np.all(infos["final_info"]["t"] > 0.7)
    np.testing.assert_allclose(obs[:, :2], np.array([SHORT.via_points[0]] * 2), rtol=1e-7)
    obs, rewards, terms, truncs, infos = vec.step(np.zeros((2, 2), np.float32))
    assert "final_obs" not in infos and not (terms.any() or truncs.any())
    assert np.all(rewards < 0)  # a real step of the new episodes
    vec.close()


@pytest.mark.parametrize("bad", ["same_step", AutoresetMode.DISABLED, None, 1])
def test_a_bad_autoreset_mode_names_the_argument_and_the_valid_values(bad):
    with pytest.raises(ValueError, match=r"autoreset_mode must be one of .*'NextStep'.*'SameStep'"):
        gym.make_vec(hri_games.ROBOT_VIEW_ID, num_envs=2, vectorization_mode="vector_entry_point",
                     autoreset_mode=bad)  # fmt: skip


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_returned_arrays_are_not_written_by_later_steps(mode):
    """The step's arrays reuse the memory of earlier steps' only when nothing holds them: kept
    observations and infos (and views of them) stay as they were returned, through later steps,
    autoresets and resets."""
    kw = dict(scenario=SHORT, randomize=True)
    vec = gym.make_vec(hri_games.ROBOT_VIEW_ID, num_envs=3, vectorization_mode="vector_entry_point",
                       autoreset_mode=mode, **kw)  # fmt: skip
    rng = np.random.default_rng(5)
    kept, copies = [], []

    def keep(obs, infos):
        kept.append((obs, infos))
        copies.append((np.copy(obs), _copies(infos)))

    keep(*vec.reset(seed=1))
    keep(*vec.reset(seed=2))  # a reset right after a reset (the infos of state fields are views
    for t in range(120):  # of the state rows, which resets write)
        obs, _, _, _, infos = vec.step(rng.uniform(-1, 1, vec.action_space.shape))
        if t % 3 == 0:
            keep(obs, infos)
        elif t % 3 == 1:
            keep(obs[1:], infos["x"].T)  # views only
    for _ in range(30):
        vec.step(rng.uniform(-1, 1, vec.action_space.shape))
    vec.reset(seed=3)
    vec.step(rng.uniform(-1, 1, vec.action_space.shape))
    for (a, b), (a0, b0) in zip(kept, copies, strict=True):
        np.testing.assert_array_equal(a, a0)
        assert_same(_copies(b), b0)
    vec.close()


def _copies(value):
    """Deep copies of arrays, object arrays (``final_obs``) and dicts of them."""
    if isinstance(value, dict):
        return {key: _copies(v) for key, v in value.items()}
    if value.dtype == object:
        return [None if v is None else np.copy(v) for v in value]
    return np.copy(value)


def assert_same(ours, theirs):
    if isinstance(theirs, dict):
        assert ours.keys() == theirs.keys()
        for key in theirs:
            assert_same(ours[key], theirs[key])
    elif isinstance(theirs, list):
        for a, b in zip(ours, theirs, strict=True):
            assert (a is None) == (b is None)
            if b is not None:
                np.testing.assert_array_equal(a, b)
    else:
        np.testing.assert_array_equal(ours, theirs)
