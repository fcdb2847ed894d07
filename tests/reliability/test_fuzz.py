"""Property-based fuzzing (hypothesis) of env kwargs, actions, seeds, options and specs.

Two properties per target, so that each half is reached on every example:

- valid input only (drawn from what the spec page allows) must work: the env builds, resets
  and steps with finite float32 observations and finite rewards; a spec parses into the
  number of cells its lists multiply to;
- valid input with exactly one bad value injected must raise TypeError or ValueError (a spec:
  SpecError) whose message names that value's argument: the kwarg, ``seed``, ``options`` or
  the option, the agent of the action, the spec's key (and block).

Never another exception, a non-finite number or a hang. Profiles (examples per target): see
conftest.py.
"""

from __future__ import annotations

import copy
import math
import re

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from hri_games.agents.registry import HUMANS, ROBOTS
from hri_games.benchmarks.spec import SpecError, parse_spec
from hri_games.envs import coassembly_v1
from hri_games.envs.config import GAMES, HUMAN_ACTIONS, MAX_FORCE_NOISE_STD, ROBOT_ACTIONS
from hri_games.envs.spaces import action_space
from hri_games.scenarios import SCENARIOS

AGENTS = ("robot", "human")
_NAN, _INF = math.nan, math.inf
_JUNK = st.one_of(
    st.booleans(),
    st.text(max_size=4),
    st.none(),
    st.lists(st.integers(-3, 3), max_size=3),
    st.sampled_from([_NAN, _INF, -_INF]),
    st.floats(-1e300, 1e300),
    st.integers(-(10**20), 10**20),
)


def _names(message: str, name: str) -> bool:
    """``name`` appears in ``message`` as a whole word (``seed`` is not found in ``seeds``)."""
    return re.search(rf"(?<!\w){re.escape(name)}(?!\w)", message) is not None


def _error(call, *args, errors=(TypeError, ValueError), **kwargs) -> str:
    with pytest.raises(errors) as info:
        call(*args, **kwargs)
    return str(info.value)


def _assert_finite(obs: dict, rewards: dict | None = None) -> None:
    for agent in AGENTS:
        assert obs[agent].dtype == np.float32 and np.all(np.isfinite(obs[agent])), obs
        assert rewards is None or math.isfinite(rewards[agent]), rewards


def _finite_step(env, actions) -> tuple[dict, dict]:
    obs, rewards, *_ = env.step(actions)
    _assert_finite(obs, rewards)
    return obs, rewards


def _zeros(env) -> dict[str, np.ndarray]:
    return {a: np.zeros(env.action_space(a).shape) for a in env.possible_agents}


# -- env kwargs ----------------------------------------------------------------------------------
_STD = st.floats(0.0, MAX_FORCE_NOISE_STD)
_VALID_KWARGS = {  # each optional; control_dt is drawn as a multiple of physics_dt (below)
    "physics_dt": st.sampled_from([1e-3, 5e-4, 2e-3]),
    "force_noise_std": st.one_of(
        _STD, st.integers(0, 10**4), st.lists(_STD, min_size=2, max_size=2), st.tuples(_STD, _STD)
    ),
    "force_noise_lowpass_std": _STD,
    "force_noise_bandwidth_hz": st.floats(0.1, 50.0),
    "randomize": st.booleans(),
    "robot_action": st.sampled_from(ROBOT_ACTIONS),
    "human_action": st.sampled_from(HUMAN_ACTIONS),
    "game": st.sampled_from(GAMES),
    "scenario": st.sampled_from(sorted(SCENARIOS)),
    "max_cycles": st.one_of(st.none(), st.integers(1, 10**6)),
    "termination_penalty": st.one_of(st.just("auto"), st.floats(0.0, 1e6)),
}
# Values refused whatever the other (valid) kwargs are; each error must name its kwarg.
_BAD_KWARGS = {
    # 1e-9 s: 1.2e10 physics steps per episode (more than MAX_PHYSICS_STEPS_PER_EPISODE)
    "physics_dt": st.sampled_from([0.0, -1e-3, 1e-9, _NAN, _INF, "1e-3", True, None, [1e-3]]),
    # 1.3e-3 is no multiple of any physics_dt drawn, 1e-4 below all, 1e3 over MAX_SUBSTEPS
    "control_dt": st.sampled_from(
        [0.0, -0.01, _NAN, _INF, "0.01", True, [0.01], 1.3e-3, 1e-4, 1e3]
    ),
    "force_noise_std": st.sampled_from(
        [-1.0, _NAN, _INF, 1e5, "1", True, None, [1.0], [1.0, 2.0, 3.0], [1.0, _NAN], [-1, 0]]
    ),
    "force_noise_lowpass_std": st.sampled_from([-1.0, _NAN, _INF, 1e5, "1", True, None, [1, 1]]),
    "force_noise_bandwidth_hz": st.sampled_from([0.0, -2.0, _NAN, _INF, "2", True, None]),
    "randomize": st.sampled_from([0, 1, "yes", None, _NAN]),
    "robot_action": st.sampled_from(["", "stiff", "Force", None, 1, _NAN, ["force"]]),
    "human_action": st.sampled_from(["", "stiffness", None, 1, ["force"]]),
    "game": st.sampled_from(["", "zero_sum", None, 0, ["coordination"]]),
    "scenario": st.sampled_from(["case3", "", None, 1, ["case1"]]),
    "max_cycles": st.sampled_from([0, -1, 1.5, True, "3", _NAN]),
    "termination_penalty": st.sampled_from([-1.0, _NAN, _INF, "none", "AUTO", True, None]),
    # an unknown keyword (TypeError naming it), whatever its value
    "physics": _JUNK,
    "seed": _JUNK,
}


@st.composite
def _valid_kwargs(draw) -> dict:
    kwargs = draw(st.fixed_dictionaries({}, optional=_VALID_KWARGS))
    physics_dt = kwargs.get("physics_dt", 1e-3)
    substeps = st.integers(1, 20).map(lambda k: k * physics_dt)
    control_dt = draw(st.one_of(st.just("default"), st.none(), substeps))
    if control_dt != "default":
        kwargs["control_dt"] = control_dt
    return kwargs


@st.composite
def _kwargs_with_one_bad(draw) -> tuple[dict, str]:
    kwargs = draw(_valid_kwargs())
    name = draw(st.sampled_from(sorted(_BAD_KWARGS)))
    kwargs[name] = draw(_BAD_KWARGS[name])
    return kwargs, name


@given(_valid_kwargs())
def test_valid_env_kwargs_build_an_env_that_steps_finitely(kwargs):
    env = coassembly_v1.parallel_env(**kwargs)
    try:
        obs, _ = env.reset(seed=0)
        _assert_finite(obs)
        assert env.agents == list(AGENTS)
        for _ in range(3):
            _finite_step(env, _zeros(env))
            if not env.agents:  # max_cycles = 1, or a safety stop under strong noise
                break
    finally:
        env.close()


@given(_kwargs_with_one_bad())
def test_one_bad_env_kwarg_is_named_in_the_error(case):
    kwargs, name = case
    message = _error(coassembly_v1.parallel_env, **kwargs)
    assert _names(message, name), (kwargs, name, message)


# -- actions -------------------------------------------------------------------------------------
_MODES = st.tuples(st.sampled_from(ROBOT_ACTIONS), st.sampled_from(HUMAN_ACTIONS))


def _size(agent: str, modes: tuple[str, str]) -> int:
    return action_space(agent, modes[AGENTS.index(agent)]).shape[0]


def _valid_action(size: int):
    """Any finite numbers of the action's shape: a list, or a float32/float64/int array (the
    env clips each entry to the Box [-1, 1])."""
    values = st.lists(st.floats(-1e6, 1e6), min_size=size, max_size=size)
    return st.one_of(
        values,
        values.map(lambda v: np.asarray(v, dtype=np.float64)),
        values.map(lambda v: np.asarray(v, dtype=np.float32)),
        st.lists(st.integers(-3, 3), min_size=size, max_size=size).map(np.asarray),
    )


def _bad_action(size: int):
    """An action refused whatever the other agent does: a wrong shape, non-numbers, NaN/inf."""

    def with_non_finite(values_and_index):
        values, index, bad = values_and_index
        values[index] = bad
        return values

    non_finite = st.tuples(
        st.lists(st.floats(-1.0, 1.0), min_size=size, max_size=size),
        st.integers(0, size - 1),
        st.sampled_from([_NAN, _INF, -_INF]),
    ).map(with_non_finite)
    wrong_length = st.integers(0, 6).filter(lambda k: k != size)
    return st.one_of(
        non_finite,
        non_finite.map(np.asarray),
        wrong_length.flatmap(lambda k: st.lists(st.floats(-1, 1), min_size=k, max_size=k)),
        st.floats(-1.0, 1.0),  # a scalar: shape ()
        st.sampled_from([np.zeros((1, size)), np.zeros((size, 1))]),
        st.text(max_size=size),
        st.none(),
        st.dictionaries(st.text(max_size=2), st.floats(-1, 1), max_size=2),
        st.lists(st.text(max_size=2), min_size=size, max_size=size),
        st.just([10**30] * size),  # no numpy number type holds it: an object array
    )


@st.composite
def _valid_steps(draw) -> tuple[tuple[str, str], list[dict]]:
    modes = draw(_MODES)
    steps = [{a: draw(_valid_action(_size(a, modes))) for a in AGENTS} for _ in range(2)]
    return modes, steps


@st.composite
def _actions_with_one_bad(draw) -> tuple[tuple[str, str], dict, str]:
    modes = draw(_MODES)
    actions = {a: draw(_valid_action(_size(a, modes))) for a in AGENTS}
    agent = draw(st.sampled_from(AGENTS))
    actions[agent] = draw(_bad_action(_size(agent, modes)))
    return modes, actions, agent


def _env(modes: tuple[str, str]):
    env = coassembly_v1.parallel_env(
        robot_action=modes[0], human_action=modes[1], force_noise_std=0.1
    )
    env.reset(seed=1)
    return env


@given(_valid_steps())
def test_valid_actions_step_finitely_as_their_clipped_values(case):
    modes, steps = case
    env, clipped = _env(modes), _env(modes)  # the same seed: the same noise
    for actions in steps:
        obs, rewards = _finite_step(env, actions)
        # the spec page: each entry is clipped to [-1, 1] (the same step, bit for bit)
        same_obs, same_rewards, *_ = clipped.step(
            {a: np.clip(np.asarray(x, dtype=np.float64), -1.0, 1.0) for a, x in actions.items()}
        )
        for agent in AGENTS:
            np.testing.assert_array_equal(obs[agent], same_obs[agent])
        assert rewards == same_rewards
        assert env.agents == clipped.agents
        if not env.agents:  # a safety stop
            break


@given(_actions_with_one_bad())
def test_one_bad_action_names_its_agent(case):
    modes, actions, agent = case
    message = _error(_env(modes).step, actions, errors=ValueError)
    (other,) = set(AGENTS) - {agent}
    assert f"agent {agent!r}" in message and f"agent {other!r}" not in message, (actions, message)


# -- seeds and options of reset ------------------------------------------------------------------
_VALID_SEED = st.one_of(
    st.none(),
    st.integers(0, 2**128),
    st.integers(0, 2**63 - 1).map(np.int64),
    st.integers(0, 2**64).map(np.random.SeedSequence),
)
_SPAN = 1.0  # m: the largest workspace side of case 1 and 2 (the bound of initial_offset)
_VALID_OPTIONS = st.one_of(
    st.none(),
    st.fixed_dictionaries(
        {},
        optional={
            "initial_offset": st.one_of(st.floats(0.0, _SPAN), st.integers(0, 1)),
            "randomize": st.booleans(),
            "scenario": st.sampled_from(sorted(SCENARIOS)),
            "unrelated": _JUNK,  # other keys are ignored (PettingZoo's API test passes some)
        },
    ),
)
_BAD_RESET = {
    "seed": st.one_of(
        st.integers(max_value=-1),
        st.booleans(),
        st.floats(),  # even 1.0: a seed is an int
        st.text(max_size=3),
        st.lists(st.integers(0, 3), max_size=2),
        st.sampled_from([np.bool_(True), np.float64(1.0)]),
    ),
    "options": st.one_of(
        st.lists(st.integers(0, 3), max_size=2),
        st.text(max_size=3),
        st.integers(),
        st.booleans(),
        st.just(_NAN),
    ),
    "options['initial_offset']": st.one_of(
        st.floats(max_value=-1e-12),
        st.integers(max_value=-1),
        st.sampled_from([_NAN, _INF, 1e300, 2 * _SPAN, "far", True, None, [0.1]]),
    ),
    "options['randomize']": st.one_of(st.integers(), st.text(max_size=3), st.none(), st.floats()),
    "options['scenario']": st.one_of(
        st.text(max_size=5).filter(lambda s: s not in SCENARIOS),
        st.none(),
        st.integers(),
        st.just(["case1"]),
    ),
}


@st.composite
def _reset_with_one_bad(draw) -> tuple[object, object, str]:
    seed = draw(_VALID_SEED)
    options = draw(_VALID_OPTIONS)
    name = draw(st.sampled_from(sorted(_BAD_RESET)))
    bad = draw(_BAD_RESET[name])
    if name == "seed":
        seed = bad
    elif name == "options":
        options = bad
    else:
        options = {**(options or {}), name[len("options['") : -len("']")]: bad}
    return seed, options, name


@given(_VALID_SEED, _VALID_OPTIONS)
def test_valid_seeds_and_options_reset_finitely_and_repeat(seed, options):
    env = coassembly_v1.parallel_env()
    obs, _ = env.reset(seed=seed, options=copy.deepcopy(options))
    _assert_finite(obs)
    assert env.agents == list(AGENTS)
    if seed is not None:  # the same seed and options: the same episode
        again, _ = env.reset(seed=seed, options=copy.deepcopy(options))
        for agent in AGENTS:
            np.testing.assert_array_equal(obs[agent], again[agent])
    _finite_step(env, _zeros(env))


@given(_reset_with_one_bad())
# fault 12's inputs, tried in every profile (a few dozen generated examples may miss them)
@example(case=(-1, None, "seed"))
@example(case=(0, {"initial_offset": "far"}, "options['initial_offset']"))
@example(case=(0, {"initial_offset": 1e300}, "options['initial_offset']"))
def test_one_bad_seed_or_option_is_named_and_starts_no_episode(case):
    seed, options, name = case
    env = coassembly_v1.parallel_env()
    message = _error(env.reset, seed=seed, options=options)
    assert _names(message, name), (seed, options, name, message)
    assert env.agents == []


# -- specs ---------------------------------------------------------------------------------------
_SEEDS = st.lists(st.integers(0, 2**32), min_size=1, max_size=3, unique=True)  # below 2**33
_NOISE = st.floats(0.0, 10.0)


def _names_or_list(names):
    """One registered name, or a list of distinct ones (equal entries would repeat a cell)."""
    names = sorted(names)
    return st.one_of(
        st.sampled_from(names),
        st.lists(st.sampled_from(names), min_size=1, max_size=2, unique=True),
    )


def _block(own_seeds: bool):
    optional = {
        "env": st.fixed_dictionaries({}, optional={"force_noise_lowpass_std": _NOISE}),
        "grid": st.fixed_dictionaries(
            {},
            optional={
                "env.force_noise_std": st.lists(_NOISE, min_size=1, max_size=2, unique=True),
                "human.stiffness": st.lists(
                    st.floats(50.0, 500.0), min_size=1, max_size=2, unique=True
                ),
            },
        ),
        "control_dt": st.sampled_from([0.001, 0.01, 0.05]),
        "robot_args": st.just({}),
        "human_args": st.just({}),
    }
    required = {
        "scenario": _names_or_list(SCENARIOS),
        "backend": _names_or_list(["point", "kuka"]),
        "robot": _names_or_list(ROBOTS),
        "human": _names_or_list(HUMANS),
    }
    if own_seeds:  # seeds no other block has: no cell of this block repeats another block's
        required["seeds"] = st.lists(
            st.integers(2**33, 2**33 + 9), min_size=1, max_size=2, unique=True
        )
    return st.fixed_dictionaries(required, optional=optional)


_VALID_SPEC = st.fixed_dictionaries(
    {
        "name": st.text(min_size=1, max_size=8),
        "seeds": _SEEDS,
        "cells": st.one_of(
            st.tuples(_block(own_seeds=False)), st.tuples(_block(False), _block(True))
        ).map(list),
    },
    optional={
        "description": st.text(max_size=8),
        "control_dt": st.floats(1e-4, 1.0),
        "timeseries": st.booleans(),
        "report": st.sampled_from(["paper", "robustness", "crossplay"]),
    },
)


def _cell_count(spec: dict) -> int:
    """The cells a spec lists: per block, the product of its lists' lengths times its seeds."""

    def length(value) -> int:
        return len(value) if isinstance(value, list) else 1

    total = 0
    for block in spec["cells"]:
        count = len(block.get("seeds", spec["seeds"]))
        for key in ("scenario", "backend", "robot", "human"):
            count *= length(block[key])
        for values in block.get("grid", {}).values():
            count *= len(values)
        total += count
    return total


_MISSING = object()  # a bad "value": the key removed
# (key, refused values): at the top of the spec, and in a [[cells]] block
_BAD_TOP = {
    "name": st.sampled_from(["", 1, None, ["s"], _MISSING]),
    "seeds": st.sampled_from([[], [-1], [1.5], [True], [0, 0], "0", None, _MISSING]),
    "control_dt": st.sampled_from([0.0, -1e-3, _NAN, "0.01", True, None]),
    "report": st.sampled_from(["paperz", "", 1, ["paper"]]),
    "timeseries": st.sampled_from(["yes", 1, 0, None]),
    "[[cells]]": st.sampled_from([[], {}, "x", None, [1], _MISSING]),
    "exploitability": st.sampled_from(["x", 1, {"nope": 1}]),
    "extra": _JUNK,  # an unknown key
}
_BAD_BLOCK = {
    "scenario": st.sampled_from(
        [
            "case9",
            1,
            None,
            [],
            {"base": "case9"},
            {"label": "x"},
            {"base": "case1", "nope": 1},
            _MISSING,
        ]
    ),
    "backend": st.sampled_from(["pybullet", 1, None, [], ["point", "mujoco"], _MISSING]),
    "robot": st.sampled_from(["nope", 1, None, {"label": "x"}, ["stiff", "nope"], _MISSING]),
    "human": st.sampled_from(["nope", 1, None, {"label": "x"}, _MISSING]),
    "env": st.sampled_from(["x", 1, {"backend": "point"}, {"control_dt": 0.01}]),
    "grid": st.sampled_from(
        ["x", {"env.force_noise_std": []}, {"bad": [1]}, {"env.x": 1}, {"env.scenario": ["case1"]}]
    ),
    "robot_args": st.sampled_from(["x", 1, [1]]),
    "control_dt": st.sampled_from([0.0, -1.0, "0.01", True, None]),
    "seeds": st.sampled_from([[], [-1], [0, 0], "0", None]),
    "extra": _JUNK,  # an unknown key
}


def _put(table: dict, key: str, value) -> None:
    if value is _MISSING:
        table.pop(key, None)
    else:
        table[key] = value


@st.composite
def _spec_with_one_bad(draw) -> tuple[dict, list[str]]:
    """A valid spec with one key of it refused; the words its SpecError must contain."""
    spec = draw(_VALID_SPEC)
    if draw(st.booleans()):
        key = draw(st.sampled_from(sorted(_BAD_TOP)))
        _put(spec, "cells" if key == "[[cells]]" else key, draw(_BAD_TOP[key]))
        return spec, [key]
    index = draw(st.integers(0, len(spec["cells"]) - 1))
    key = draw(st.sampled_from(sorted(_BAD_BLOCK)))
    _put(spec["cells"][index], key, draw(_BAD_BLOCK[key]))
    return spec, [f"block {index}", key]


@given(_VALID_SPEC)
def test_valid_specs_parse_into_the_cells_they_list(spec):
    suite = parse_spec(copy.deepcopy(spec))
    assert len(suite.cells) == _cell_count(spec)
    assert len({c.cell_id for c in suite.cells}) == len(suite.cells)
    assert suite.name == spec["name"]
    assert set(suite.seeds) == {
        s for block in spec["cells"] for s in block.get("seeds", spec["seeds"])
    }


@given(_spec_with_one_bad())
# fault 10's cell cap, tried in every profile (generated specs stay small)
@example(
    case=(
        {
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
        },
        ["more than 1000 cells", "block 0"],
    )
)
def test_one_bad_spec_value_raises_a_spec_error_naming_it(case):
    spec, words = case
    message = _error(parse_spec, spec, max_cells=1000, errors=SpecError)
    assert all(_names(message, word) for word in words), (spec, words, message)
