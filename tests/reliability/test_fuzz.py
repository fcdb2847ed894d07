"""Property-based fuzzing (hypothesis) of env kwargs, actions, seeds, options and specs.

The property everywhere: bad input raises TypeError or ValueError whose message names the
argument (a kwarg, ``seed``, an option, the agent of an action, a spec's location); good input
gives finite float32 observations and finite rewards. Never another exception, a non-finite
number or a hang. Profiles (examples per target): see conftest.py.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import example, given
from hypothesis import strategies as st

from hri_games.benchmarks.spec import SpecError, parse_spec
from hri_games.envs import coassembly_v1

_JUNK = st.one_of(
    st.booleans(),
    st.text(max_size=4),
    st.none(),
    st.lists(st.integers(-3, 3), max_size=3),
    st.just(math.nan),
    st.just(math.inf),
    st.just(-math.inf),
    st.floats(-1e300, 1e300),
    st.integers(-(10**20), 10**20),
)
_KWARGS = {
    "physics_dt": st.one_of(st.sampled_from([1e-3, 5e-4, 2e-3]), st.just(1e-9), _JUNK),
    "control_dt": st.one_of(st.sampled_from([None, 1e-3, 4e-3, 0.01]), _JUNK),
    "force_noise_std": st.one_of(st.floats(0.0, 1e4), _JUNK),
    "force_noise_lowpass_std": st.one_of(st.floats(0.0, 1e4), _JUNK),
    "force_noise_bandwidth_hz": st.one_of(st.floats(0.1, 50.0), _JUNK),
    "randomize": st.one_of(st.booleans(), _JUNK),
    "robot_action": st.one_of(st.sampled_from(["stiffness", "force"]), _JUNK),
    "human_action": st.one_of(st.sampled_from(["impedance", "force"]), _JUNK),
    "game": st.one_of(st.sampled_from(["coordination", "general_sum"]), _JUNK),
    "scenario": st.one_of(st.sampled_from(["case1", "case2"]), _JUNK),
}
_ACTION = st.one_of(
    st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=0, max_size=5),
    st.lists(st.floats(-1e6, 1e6), min_size=2, max_size=2),
    st.lists(st.floats(-1e6, 1e6), min_size=4, max_size=4),
    _JUNK,
)


def _finite_step(env, actions) -> None:
    obs, rewards, *_ = env.step(actions)
    for agent in env.possible_agents:
        assert obs[agent].dtype == np.float32 and np.all(np.isfinite(obs[agent])), obs
        assert math.isfinite(rewards[agent]), rewards


def _names(message: str, names) -> bool:
    return any(name in message for name in names)


@given(st.fixed_dictionaries({}, optional=_KWARGS))
def test_env_kwargs_either_build_a_finite_env_or_name_the_argument(kwargs):
    try:
        env = coassembly_v1.parallel_env(**kwargs)
    except (TypeError, ValueError) as exc:
        assert _names(str(exc), [*kwargs, "scenario"]), (kwargs, exc)
        return
    try:
        env.reset(seed=0)
        zeros = {a: np.zeros(env.action_space(a).shape) for a in env.possible_agents}
        for _ in range(3):
            if not env.agents:  # a long physics_dt ends the episode in one step
                break
            _finite_step(env, zeros)
    finally:
        env.close()


@given(_ACTION, _ACTION)
def test_actions_either_step_finitely_or_name_the_agent(robot, human):
    env = coassembly_v1.parallel_env(force_noise_std=0.1)
    env.reset(seed=1)
    try:
        _finite_step(env, {"robot": robot, "human": human})
    except (TypeError, ValueError) as exc:
        assert "agent 'robot'" in str(exc) or "agent 'human'" in str(exc), exc


_OPTIONS = st.fixed_dictionaries(
    {},
    optional={
        "initial_offset": st.one_of(st.floats(0.0, 0.3), _JUNK),
        "randomize": st.one_of(st.booleans(), _JUNK),
        "scenario": st.one_of(st.sampled_from(["case1", "case2"]), _JUNK),
        "unrelated": _JUNK,
    },
)
_SEED = st.one_of(st.none(), st.integers(-5, 2**64), st.booleans(), st.floats(), st.text())


@given(_SEED, st.one_of(_OPTIONS, _JUNK))
# fault 12's inputs, tried in every profile (a few dozen generated examples may miss them)
@example(seed=-1, options=None)
@example(seed=0, options={"initial_offset": "far"})
@example(seed=0, options={"initial_offset": 1e300})
def test_seeds_and_options_either_reset_finitely_or_name_what_is_wrong(seed, options):
    env = coassembly_v1.parallel_env()
    try:
        obs, _ = env.reset(seed=seed, options=options)
    except (TypeError, ValueError) as exc:
        assert _names(str(exc), ["seed", "options"]), (seed, options, exc)
        assert env.agents == []
        return
    assert all(np.all(np.isfinite(o)) for o in obs.values())
    _finite_step(env, {a: np.zeros(env.action_space(a).shape) for a in env.possible_agents})


_VALUE = st.recursive(
    st.one_of(_JUNK, st.sampled_from(["case1", "point", "kuka", "stiff", "passive"])),
    lambda inner: st.one_of(
        st.lists(inner, max_size=3), st.dictionaries(st.text(max_size=6), inner, max_size=3)
    ),
    max_leaves=6,
)
_BLOCK = st.fixed_dictionaries(
    {},
    optional={
        key: _VALUE
        for key in ("scenario", "backend", "robot", "human", "env", "grid", "seeds", "control_dt")
    },
)


@given(
    st.fixed_dictionaries(
        {},
        optional={
            "name": st.one_of(st.just("s"), _JUNK),
            "seeds": st.one_of(st.just([0, 1]), _VALUE),
            "control_dt": st.one_of(st.just(0.01), _VALUE),
            "timeseries": _VALUE,
            "report": st.one_of(st.sampled_from(["paper", "robustness"]), _VALUE),
            "cells": st.one_of(st.lists(_BLOCK, max_size=2), _VALUE),
            "extra": _VALUE,
        },
    )
)
# fault 10's cell cap, tried in every profile (generated specs stay small)
@example(
    spec={
        "name": "s",
        "seeds": [0],
        "cells": [
            {
                "scenario": "case1",
                "backend": "point",
                "robot": "stiff",
                "human": "corrective",
                "grid": {"human.stiffness": [100.0 + i for i in range(1001)]},
            }
        ],
    }
)
def test_specs_either_parse_or_raise_a_spec_error(spec):
    try:
        suite = parse_spec(spec, max_cells=1000)
    except SpecError:
        return
    assert 0 < len(suite.cells) <= 1000
    assert len({c.cell_id for c in suite.cells}) == len(suite.cells)
