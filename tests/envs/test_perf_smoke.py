"""The perf suite runs end to end in its quick mode (figures are not asserted: no timed tests)."""

import subprocess
import sys

import numpy as np
import pytest

from hri_games.benchmarks import perf


def test_perf_quick_runs_every_case():
    result = subprocess.run(
        [sys.executable, "-m", "hri_games.benchmarks.perf", "--quick"],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("machine: ")  # the figures name their hardware
    for name in perf.CASES:
        assert name in result.stdout
    assert "ERROR" not in result.stdout, result.stdout


def test_case_registry_validates_references_and_targets():
    perf.register(perf.Case("smoke_reference", lambda quick: 2.0, "s"))
    perf.register(perf.Case("smoke_ratio", lambda quick: 3.0, "s", "smoke_reference", "<= 2"))
    try:
        rows = perf.run(["smoke_ratio"], quick=True)
        assert [r["name"] for r in rows] == ["smoke_reference", "smoke_ratio"]
        assert rows[1]["ratio"] == 1.5 and rows[1]["ok"] is True
        with pytest.raises(ValueError, match="unknown reference 'nothing'"):
            perf.register(perf.Case("bad", lambda q: 0.0, "s", reference="nothing"))
        with pytest.raises(ValueError, match="target must read like"):
            perf.register(perf.Case("bad", lambda q: 0.0, "s", target="about 3"))
    finally:
        perf.CASES.pop("smoke_reference")
        perf.CASES.pop("smoke_ratio")


def test_api_floor_env_returns_what_the_point_env_returns():
    """The floor reference is only a floor if it builds the same outputs: the same agents,
    observation shapes and dtypes, info keys, and which info values are arrays."""
    from hri_games.envs import coassembly_v1

    floor, env = perf.api_floor_parallel_env(), coassembly_v1.parallel_env()
    floor.reset()
    env.reset(seed=0)
    ours = floor.step(None)
    theirs = env.step({a: env.action_space(a).sample() for a in env.possible_agents})
    for mine, real in zip(ours, theirs, strict=True):
        assert mine.keys() == real.keys() == {"robot", "human"}
    for agent in ("robot", "human"):
        assert ours[0][agent].shape == theirs[0][agent].shape
        assert ours[0][agent].dtype == theirs[0][agent].dtype
        mine, real = ours[4][agent], theirs[4][agent]
        assert mine.keys() == real.keys()
        for key in real:
            assert isinstance(mine[key], np.ndarray) == isinstance(real[key], np.ndarray), key
    assert not np.shares_memory(ours[0]["robot"], ours[0]["human"])
