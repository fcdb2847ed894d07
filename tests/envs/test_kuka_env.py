"""The CoAssembly env on the kuka backend: physics clients do not leak across create/close, and a
copy is an arm of its own that steps as the original."""

import pickle
from copy import deepcopy

import numpy as np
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


@pytest.mark.parametrize("control_dt", [1e-3, 1e-2])
def test_a_copied_kuka_env_is_an_arm_of_its_own_that_steps_as_the_original(control_dt):
    """A copy (pickle, deepcopy; cloudpickle, as SuperSuit's vector envs make them) gets its own
    PyBullet client in the original's joint state and law, mid-episode and mid-refresh-cycle:
    it steps bit for bit as the original and leaves the original's simulation alone; closing
    every one frees every client."""
    before = _free_client_id()
    env = coassembly_v1.parallel_env(backend="kuka", control_dt=control_dt)
    env.reset(seed=0)
    env.action_space("robot").seed(1)
    env.action_space("human").seed(2)
    actions = [{a: env.action_space(a).sample() for a in env.possible_agents} for _ in range(80)]
    for t in range(37):  # 37 physics steps at 1 kHz: between two refreshes of the maps
        env.step(actions[t])
    copies = [pickle.loads(pickle.dumps(env)), deepcopy(env)]
    ids = {e._sim.backend.sim.client_id for e in (env, *copies)}
    assert len(ids) == 3
    for t in range(37, 80):
        outs = [e.step(actions[t]) for e in (env, *copies)]
        for copied in outs[1:]:
            for a in env.possible_agents:
                np.testing.assert_array_equal(copied[0][a], outs[0][0][a], err_msg=f"step {t}")
                assert copied[1][a] == outs[0][1][a]
    for e in (env, *copies):
        e.close()
    assert _free_client_id() == before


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
        ("kuka", {"c_api": "no"}, "c_api must be True or False, got 'no'"),
        ("point", {"added_damping": 1.0}, "'point' backend has no options"),
        ("kuka", [("added_damping", 1.0)], "must be a dict or None"),
    ],
)
def test_bad_backend_options_are_refused_naming_the_argument(backend, options, message):
    with pytest.raises(ValueError, match=r"backend_options") as err:
        coassembly_v1.parallel_env(backend=backend, backend_options=options)
    assert err.match(message)


@pytest.mark.parametrize(
    ("control_dt", "refresh", "cap"), [(1e-3, 10, 100.0), (1e-2, 10, 100.0), (1e-2, 7, 100.0),
                                       (1e-3, 10, 2.0)],
)  # fmt: skip
def test_the_one_call_step_through_the_c_api_is_the_python_loops_bit_for_bit(control_dt, refresh,
                                                                               cap):  # fmt: skip
    """The env's kuka step in one compiled call through PyBullet's C API (envs/kuka_step.py)
    against the same env stepping pybullet's Python functions (``c_api=False``): seeded
    episodes in force mode, the robot pushing out along X into the reach wall (whose steps the
    compiled call hands to the Python loop) and the human at random, with a reset; a refresh
    every 7 physics steps falls inside the calls of 10 (the Python loop takes it too), one at
    the end of a call is made in C; with a 2 kg cap on the task inertia (3 to 9 kg here) every
    refresh in C declines and the numpy path takes it. Every observation, reward, flag and
    info, bit for bit; and the backend's state, which the C API loop reads from its step
    vectors only when asked, is the simulator's."""
    import sys

    import numpy as np

    if not sys.platform.startswith("linux"):
        pytest.skip("the C API loop finds pybullet's client table in Linux builds only")
    twins = [coassembly_v1.parallel_env(backend="kuka", control_dt=control_dt,
                                        robot_action="force", human_action="force",
                                        backend_options={"c_api": c_api,
                                                         "inertia_refresh_steps": refresh,
                                                         "max_task_inertia": cap})
             for c_api in (True, False)]  # fmt: skip
    try:
        assert twins[0]._sim.backend._api is not None and twins[1]._sim.backend._api is None
        rng = np.random.default_rng(5)
        outputs = [[env.reset(seed=7)] for env in twins]
        reach = 0.0
        steps = 700 if control_dt == 1e-3 else 120
        for i in range(steps):
            actions = {"robot": np.array([1.0, rng.uniform(-0.2, 0.2)]),  # out along X
                       "human": rng.uniform(-1, 1, 2)}  # fmt: skip
            for env, out in zip(twins, outputs, strict=True):
                reset = not env.agents or i == 2 * steps // 3  # a reset, from the wall
                out.append(env.reset(seed=8) if reset else env.step(actions))
            reach = max(reach, float(np.hypot(*twins[0]._sim.backend.position()[0])))
            if i % 25 == 0:  # the state a compiled call leaves in its step vectors, when asked:
                arm, twin = twins[0]._sim.backend, twins[1]._sim.backend  # the simulator's own
                states = arm.sim.client.getJointStates(arm._body, arm._joints)
                np.testing.assert_array_equal(arm.joint_positions(), [s[0] for s in states])
                pose, twin_pose = arm.end_effector_pose(), twin.end_effector_pose()
                for got, want in zip(pose, twin_pose, strict=True):
                    np.testing.assert_array_equal(got, want)
        assert reach > 0.735  # pushed to the wall's radius (0.74 m)
        for got, want in zip(*outputs, strict=True):
            _assert_identical(got, want)
    finally:
        for env in twins:
            env.close()


def _assert_identical(got, want) -> None:
    """Equal values of equal types, nested (arrays: equal dtypes, bits and sign bits)."""
    import numpy as np

    assert type(got) is type(want)
    if isinstance(got, dict):
        assert list(got) == list(want)
        for key in got:
            _assert_identical(got[key], want[key])
    elif isinstance(got, tuple | list):
        assert len(got) == len(want)
        for a, b in zip(got, want, strict=True):
            _assert_identical(a, b)
    elif isinstance(got, np.ndarray):
        assert got.dtype == want.dtype and got.shape == want.shape
        np.testing.assert_array_equal(got, want)
        assert np.array_equal(np.signbit(got), np.signbit(want))
    else:
        assert got == want or (got != got and want != want)
