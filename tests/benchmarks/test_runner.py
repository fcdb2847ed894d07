"""The runner end to end on a tiny suite, and resuming an interrupted run."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hri_games.benchmarks import store
from hri_games.benchmarks.executors import ProcessExecutor, SerialExecutor
from hri_games.benchmarks.outputs import write_outputs
from hri_games.benchmarks.runner import run_suite
from hri_games.benchmarks.series import TimeSeries
from hri_games.benchmarks.spec import SpecError, parse_spec

TIMING = ("wall_time", "time_env", "time_agents", "checksum")  # the checksum covers the timings


def tiny_suite(seeds=(0, 1), duration=3.0, robots=("stiff", "compliant")):
    return parse_spec(
        {
            "name": "tiny",
            "seeds": list(seeds),
            "cells": [
                {
                    "scenario": {"base": "case2", "label": "short", "duration": duration},
                    "backend": "point",
                    "robot": list(robots),
                    "human": "corrective",
                    "env": {"force_noise_std": 0.2},
                    "human_args": {"force_noise_std": 0.3},  # motor noise: seeds matter
                }
            ],
        }
    )


class CountingExecutor(SerialExecutor):
    def __init__(self, fail_after: int | None = None):
        self.calls = 0
        self.fail_after = fail_after

    def map_unordered(self, fn, items):
        for item in items:
            if self.fail_after is not None and self.calls == self.fail_after:
                raise RuntimeError("simulated interruption")
            self.calls += 1
            yield fn(item)


def test_runner_end_to_end(tmp_path):
    suite = tiny_suite()
    result = run_suite(suite, tmp_path, executor=SerialExecutor(), progress=False)
    records = result.records
    assert result.ran == 4 and result.reused == 0 and len(records) == 4
    assert [(r["robot"], r["seed"]) for r in records] == [
        ("stiff", 0),
        ("stiff", 1),
        ("compliant", 0),
        ("compliant", 1),
    ]
    for r in records:
        assert r["status"] == "ok", r["error"]
        assert r["duration"] == pytest.approx(3.0) and r["truncated"] == 1.0
        assert r["config_hash"] == r["cell_id"] and isinstance(r["git_commit"], str)
        assert "numpy" in r["versions"] and r["env.force_noise_std"] == 0.2
        ts = TimeSeries.load(tmp_path / r["timeseries"])
        assert len(ts) == 3000 and ts.t[-1] == pytest.approx(3.0)
        # the fixed impedance robots' stiffness is what the env rendered
        want = 300.0 if r["robot"] == "stiff" else 50.0  # through a float32 action
        np.testing.assert_allclose(ts.stiffness, want, rtol=1e-5)
    by = {(r["robot"], r["seed"]): r for r in records}
    for seed in (0, 1):
        # Physics, not bookkeeping: a softer robot lets the human pull it farther (closer to
        # its target) and resists less per unit of displacement.
        assert by["compliant", seed]["intent_closest"] < by["stiff", seed]["intent_closest"]
        assert by["compliant", seed]["felt_stiffness"] < by["stiff", seed]["felt_stiffness"]
    # tidy files: one row per cell, identity and provenance columns
    csv_lines = (tmp_path / "records.csv").read_text().splitlines()
    assert len(csv_lines) == 5 and csv_lines[0].startswith("cell_id,suite,scenario,backend,robot")
    assert len(store.read_records(tmp_path)) == 4
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["seeds"] == [0, 1] and manifest["cells"] == 4


def test_same_seed_same_episode_other_seed_other_noise(tmp_path):
    kwargs = {"executor": SerialExecutor(), "progress": False}
    suite = tiny_suite(seeds=(0, 1), duration=2.5)  # the human engages at 2 s
    a = run_suite(suite, tmp_path / "a", **kwargs).records
    b = run_suite(suite, tmp_path / "b", **kwargs).records
    for ra, rb in zip(a, b, strict=True):
        same_a, same_b = ({k: v for k, v in r.items() if k not in TIMING} for r in (ra, rb))
        assert store.to_json(same_a) == store.to_json(same_b)  # NaN == NaN as JSON null
    assert a[0]["human_effort"] != a[1]["human_effort"]  # seeds 0 and 1: different noise


def test_interrupted_run_resumes_without_loss_or_repeat(tmp_path):
    suite = tiny_suite(seeds=(0, 1, 2), duration=1.0)  # 6 cells
    interrupted = CountingExecutor(fail_after=4)
    with pytest.raises(RuntimeError, match="simulated interruption"):
        run_suite(suite, tmp_path, executor=interrupted, progress=False)
    saved = sorted((tmp_path / "cells").glob("*.json"))
    assert interrupted.calls == 4 and len(saved) == 4
    before = {p.name: p.read_text() for p in saved}

    resumed = CountingExecutor()
    result = run_suite(suite, tmp_path, executor=resumed, resume=True, progress=False)
    assert resumed.calls == 2 and result.ran == 2 and result.reused == 4
    assert len(result.records) == 6 == len({r["cell_id"] for r in result.records})
    assert {p.name: p.read_text() for p in saved} == before  # finished cells untouched
    assert len(list((tmp_path / "cells").glob("*.json"))) == 6

    again = CountingExecutor()
    run_suite(suite, tmp_path, executor=again, resume=True, progress=False)
    assert again.calls == 0
    fresh = CountingExecutor()
    run_suite(suite, tmp_path, executor=fresh, progress=False)
    assert fresh.calls == 6  # without --resume every cell runs again


def test_an_episode_that_fails_is_recorded_as_an_error(tmp_path, exploding_env):
    result = run_suite(
        tiny_suite(seeds=(0,), robots=("stiff",)),
        tmp_path,
        executor=SerialExecutor(),
        env_factory=exploding_env,
        progress=False,
    )
    (r,) = result.records
    assert r["status"] == "error" and "non-finite" in r["error"]
    assert r["diverged"] == 1.0 and r["steps"] == 500  # the failing step is not recorded
    assert math.isfinite(r["human_effort"])
    assert "traceback" not in r


def test_an_unexpected_exception_is_an_error_with_its_traceback_not_a_result(tmp_path, buggy_env):
    result = run_suite(
        tiny_suite(seeds=(0,), robots=("stiff",)),
        tmp_path,
        executor=SerialExecutor(),
        env_factory=buggy_env,
        progress=False,
    )
    (r,) = result.records
    assert r["status"] == "error" and r["error"] == "KeyError: 'simulated bug'"
    assert "Traceback" in r["traceback"] and "raise self.error" in r["traceback"]
    for metric in ("human_effort", "diverged", "steps", "tracking_rms"):
        assert metric not in r, metric  # no numbers for a failed run
    assert r["timeseries"] == ""
    markdown, _ = write_outputs(tmp_path, result.records, command="", report="paper", figures=False)
    # no seed scored in the tables: the failed seed is counted and marked, never a number
    assert "| point | stiff | corrective | 1 | ✗ 1 failed |" in markdown


def test_bad_agent_kwargs_fail_before_any_cell_runs(tmp_path):
    suite = parse_spec(
        {
            "name": "bad",
            "seeds": [0],
            "cells": [
                {
                    "scenario": "case1",
                    "backend": "point",
                    "robot": {"name": "stiff", "colour": "red"},
                    "human": "passive",
                }
            ],
        }
    )
    counter = CountingExecutor()
    with pytest.raises(SpecError, match="cannot build robot 'stiff"):
        run_suite(suite, tmp_path, executor=counter, progress=False)
    assert counter.calls == 0


def test_process_pool_gives_the_serial_results(tmp_path):
    suite = tiny_suite(seeds=(0, 1), duration=2.5, robots=("stiff",))
    serial = run_suite(suite, tmp_path / "s", executor=SerialExecutor(), progress=False)
    pooled = run_suite(suite, tmp_path / "p", executor=ProcessExecutor(2), progress=False)
    assert pooled.ran == 2
    for a, b in zip(serial.records, pooled.records, strict=True):
        same = [{k: v for k, v in r.items() if k not in TIMING} for r in (a, b)]
        assert store.to_json(same[0]) == store.to_json(same[1])
