"""Kill -9 mid-run: the resumed records equal an uninterrupted run's, and workers die with their
parent (faults 1 and 6)."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from hri_games.benchmarks import store
from hri_games.benchmarks.runner import run_suite
from hri_games.benchmarks.series import TimeSeries
from hri_games.benchmarks.spec import load_suite

SPEC = """\
name = "killme"
seeds = [0, 1]
control_dt = 0.02
[[cells]]
scenario = ["case1", "case2"]
backend = "point"
robot = ["stiff", "compliant"]
human = "corrective"
"""
_VOLATILE = {"wall_time", "time_agents", "time_env", "checksum"}
_PATIENCE = 240.0  # s: a liveness bound on a loaded 2-core machine, not a speed assertion


def _wait(condition, what: str):
    deadline = time.monotonic() + _PATIENCE
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail(f"gave up waiting for {what}")
        time.sleep(0.05)


def _equal(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def test_a_run_killed_mid_way_resumes_to_the_records_of_an_uninterrupted_run(tmp_path):
    spec = tmp_path / "killme.toml"
    spec.write_text(SPEC)
    killed = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "hri_games.benchmarks.cli", "bench", "--spec", str(spec), "--out",
         str(killed), "--workers", "1", "--quiet", "--no-figures"],
        cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        _wait(lambda: len(list((killed / "cells").glob("*.json"))) >= 2, "two finished cells")
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    suite = load_suite(spec)
    finished = len(list((killed / "cells").glob("*.json")))
    assert 2 <= finished < len(suite.cells)  # the kill landed mid-run
    resumed = run_suite(suite, killed, resume=True, progress=False, say=lambda _: None)
    assert resumed.reused == finished and resumed.ran == len(suite.cells) - finished
    reference = run_suite(suite, tmp_path / "reference", progress=False, say=lambda _: None)
    for a, b in zip(resumed.records, reference.records, strict=True):
        keys = set(a) - _VOLATILE
        assert keys == set(b) - _VOLATILE
        assert all(_equal(a[k], b[k]) for k in keys), a["cell_id"]
        ts_a = TimeSeries.load(killed / a["timeseries"]).to_dict()
        ts_b = TimeSeries.load(tmp_path / "reference" / b["timeseries"]).to_dict()
        assert all(np.array_equal(ts_a[k], ts_b[k], equal_nan=True) for k in ts_a)
    assert (killed / "records.csv").read_text().splitlines()[0] == (
        (tmp_path / "reference" / "records.csv").read_text().splitlines()[0]
    )
    assert not [p for p in (killed / "cells").iterdir() if ".tmp" in p.name]
    assert store.check_cell(killed, resumed.records[0]["cell_id"]).ok


_PARENT = """\
import os, sys, time
sys.path.insert(0, {folder!r})
from hri_games.benchmarks.executors import ProcessExecutor
import sleeper
list(ProcessExecutor(2).map_unordered(sleeper.sleep, [{folder!r}] * 2))
"""
_SLEEPER = """\
import os, time
def sleep(folder):
    with open(os.path.join(folder, f"worker-{os.getpid()}"), "w"):
        pass
    time.sleep(600)
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as fh:  # a zombie is dead, only not yet reaped
        return fh.read().split()[2] != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_workers_end_when_their_parent_is_killed(tmp_path):
    (tmp_path / "sleeper.py").write_text(_SLEEPER)
    parent = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(_PARENT.format(folder=str(tmp_path)))],
        cwd=tmp_path,
    )
    try:
        _wait(lambda: len(list(tmp_path.glob("worker-*"))) == 2, "two workers")
        workers = [int(p.name.split("-")[1]) for p in tmp_path.glob("worker-*")]
        assert all(_alive(pid) for pid in workers)
        parent.send_signal(signal.SIGKILL)
        parent.wait(timeout=60)
        _wait(lambda: not any(_alive(pid) for pid in workers), "the workers to end")
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
        for path in tmp_path.glob("worker-*"):
            pid = int(path.name.split("-")[1])
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
