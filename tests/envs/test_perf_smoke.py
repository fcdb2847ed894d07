"""The perf suite runs end to end in its quick mode (figures are not asserted: no timed tests)."""

import subprocess
import sys

import numpy as np
import pytest

from hri_games.benchmarks import perf


def test_perf_quick_runs_every_case(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "hri_games.benchmarks.perf", "--quick"],
        cwd=tmp_path,  # outside the checkout: the installed package runs, as a user's would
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


def test_rounds_report_medians_ranges_and_the_rounds_that_met(capsys):
    """Three interleaved rounds: each ratio against its own round's reference, the median of
    the ratios judged, the range and the count of rounds that met printed; a broken case is
    reported once; rounds must be a positive int (the CLI says so too)."""
    reference, case = iter([2.0, 4.0, 1.0]), iter([3.0, 10.0, 2.0])  # ratios 1.5, 2.5, 2.0
    calls = {"broken": 0}

    def broken(quick):
        calls["broken"] += 1
        raise RuntimeError("no such device")

    perf.register(perf.Case("smoke_reference", lambda quick: next(reference), "s"))
    perf.register(perf.Case("smoke_ratio", lambda quick: next(case), "s", "smoke_reference",
                            "<= 2"))  # fmt: skip
    perf.register(perf.Case("smoke_broken", broken, "s"))
    try:
        rows = perf.run(["smoke_ratio", "smoke_broken"], quick=True, rounds=3)
        ref, ratio, bad = rows
        assert ref["value"] == 2.0 and ref["ratio"] is None  # the median value
        assert ratio["ratios"] == [1.5, 2.5, 2.0] and ratio["ratio"] == 2.0
        assert ratio["value"] == 3.0 and ratio["ok"] is True and ratio["met"] == 2
        assert bad == {"name": "smoke_broken", "error": "RuntimeError: no such device"}
        assert calls["broken"] == 1
        table = perf._format(rows)
        assert "1.5-2.5x" in table and "2/3" in table and "ERROR RuntimeError" in table
        for rounds in (0, 1.5, True):
            with pytest.raises(ValueError, match="rounds must be a positive integer"):
                perf.run(["smoke_ratio"], quick=True, rounds=rounds)
        with pytest.raises(SystemExit):
            perf.main(["--rounds", "0", "--only", "smoke_ratio"])
        assert "must be an int >= 1, got '0'" in capsys.readouterr().err
    finally:
        for name in ("smoke_reference", "smoke_ratio", "smoke_broken"):
            perf.CASES.pop(name)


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
