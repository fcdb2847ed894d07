"""A ``SeedSequence`` seed is the caller's and is not changed: the same one gives the same episode
every time, and its first use is the one of the code before the fix (``spawn`` on the caller's
object, which advanced its ``n_children_spawned``)."""

import numpy as np
import pytest

from hri_games.agents.partnered import robot_vector_env, robot_view
from hri_games.envs.views import spawn_unchanged

# The first observation x of reset(seed=SeedSequence(2024)) (randomize=True: the start depends on
# the seed), recorded with the code at commit 291f5d2, before the fix: the first use must stay.
MAIN_VIEW_X = [0.41505695732025216, -0.19704298805076792]
MAIN_VECTOR_X = [
    [0.4451916225014148, -0.16926636345259688],
    [0.3587423341313808, -0.19654399657395175],
]


def _episode(env, seed, actions):
    """The reset and the steps under ``actions`` (copies), from ``reset(seed=seed)``."""
    out = [env.reset(seed=seed)]
    out += [env.step(a) for a in actions]
    return [
        [
            np.copy(v) if not isinstance(v, dict) else {k: np.copy(w) for k, w in v.items()}
            for v in o
        ]
        for o in out
    ]


def _assert_same(first, second):
    for a, b in zip(first, second, strict=True):
        for p, q in zip(a, b, strict=True):
            if isinstance(p, dict):
                assert p.keys() == q.keys()
                for key in p:
                    np.testing.assert_array_equal(p[key], q[key], err_msg=key)
            else:
                np.testing.assert_array_equal(p, q)


def test_spawn_unchanged_is_spawn_without_the_side_effect():
    seq = np.random.SeedSequence(7, spawn_key=(3,))
    seq.spawn(2)  # a sequence that has spawned before: its next children are 2, 3, ...
    state = (seq.entropy, seq.spawn_key, seq.pool_size, seq.n_children_spawned)
    children = spawn_unchanged(seq, 3)
    assert (seq.entropy, seq.spawn_key, seq.pool_size, seq.n_children_spawned) == state
    expected = seq.spawn(3)  # the spawn of numpy itself, now
    for child, want in zip(children, expected, strict=True):
        assert child.spawn_key == want.spawn_key
        np.testing.assert_array_equal(child.generate_state(4), want.generate_state(4))


@pytest.mark.parametrize("make", ["view", "vector"])
def test_the_same_seed_sequence_gives_the_same_episode(make):
    env = robot_view(control_dt=0.05) if make == "view" else robot_vector_env(2, control_dt=0.05)
    rng = np.random.default_rng(0)
    actions = [rng.uniform(-1, 1, env.action_space.shape) for _ in range(15)]
    seq = np.random.SeedSequence(2024)
    first = _episode(env, seq, actions)
    assert seq.n_children_spawned == 0  # the caller's object is left as it was
    _assert_same(first, _episode(env, seq, actions))
    _assert_same(first, _episode(env, np.random.SeedSequence(2024), actions))  # an equal one
    env.close()


def test_first_use_of_a_seed_sequence_is_mains():
    view = robot_view()
    np.testing.assert_array_equal(
        view.reset(seed=np.random.SeedSequence(2024))[1]["x"], MAIN_VIEW_X
    )
    vector = robot_vector_env(2)
    np.testing.assert_array_equal(
        vector.reset(seed=np.random.SeedSequence(2024))[1]["x"], MAIN_VECTOR_X
    )
    view.close()
    vector.close()
