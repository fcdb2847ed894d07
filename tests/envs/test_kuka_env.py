"""The CoAssembly env on the kuka backend: physics clients do not leak across create/close."""

import pybullet
import pytest

from hri_games.envs import coassembly_v1

pytestmark = pytest.mark.kuka


def _free_client_id() -> int:
    """The id PyBullet hands to the next connection (the lowest free one)."""
    client = pybullet.connect(pybullet.DIRECT)
    pybullet.disconnect(client)
    return client


def test_create_close_cycles_leak_no_physics_client():
    """30 cycles here (cheap); the perf suite runs 1000."""
    before = _free_client_id()
    ids = set()
    for _ in range(30):
        env = coassembly_v1.parallel_env(backend="kuka")
        ids.add(env._sim.backend.sim.client_id)
        env.close()
        env.close()  # twice is harmless
    assert _free_client_id() == before
    assert all(not pybullet.getConnectionInfo(i)["isConnected"] for i in ids)


def _kuka_options(env):
    return env._sim.backend.options


def test_backend_options_reach_the_kuka_backend_from_make_and_specs():
    import gymnasium as gym

    import hri_games
    from hri_games.benchmarks.episode import default_env_factory
    from hri_games.benchmarks.spec import parse_spec

    env = coassembly_v1.parallel_env(backend="kuka", backend_options={"added_damping": 5.0})
    assert _kuka_options(env).added_damping == 5.0
    # the rendered damping is the model's C_d plus the added damping (N s/m)
    assert env._sim.backend._C[0][0] == env._sim.config.impedance.damping[0, 0] + 5.0
    env.close()
    view = gym.make(hri_games.ROBOT_VIEW_ID, backend="kuka", backend_options={"posture_damping": 3})
    assert _kuka_options(view.unwrapped.env).posture_damping == 3
    view.close()
    cells = [{"scenario": "case1", "backend": "kuka", "robot": "stiff", "human": "passive",
              "env": {"backend_options": {"joint_damping": 0.5}}}]  # fmt: skip
    spec = {"name": "opts", "seeds": [0], "cells": cells}  # as read from a TOML spec
    (cell,) = parse_spec(spec).cells
    env = default_env_factory(backend=cell.backend, **cell.env_kwargs)
    assert _kuka_options(env).joint_damping == 0.5
    env.close()


@pytest.mark.parametrize(
    ("backend", "options", "message"),
    [
        ("kuka", {"colour": 1}, r"unknown kuka option\(s\) \['colour'\]"),
        ("kuka", {"added_damping": -1.0}, "added_damping must be >= 0"),
        ("point", {"added_damping": 1.0}, "'point' backend has no options"),
        ("kuka", [("added_damping", 1.0)], "must be a dict or None"),
    ],
)
def test_bad_backend_options_are_refused_naming_the_argument(backend, options, message):
    with pytest.raises(ValueError, match=r"backend_options") as err:
        coassembly_v1.parallel_env(backend=backend, backend_options=options)
    assert err.match(message)
