"""The Ray executor: same records as the process executor, a killed worker loses and repeats
nothing, clear errors for an unreachable cluster and a missing Ray.

The tests marked ``ray`` need Ray (the hri-games[ray] extra); ``make test`` runs them in its
second environment, ``.venv-rllib``. Each starts its own Ray on loopback with its session folder
in a short temporary folder (Ray's unix sockets must stay under ~107 characters, longer than
pytest's tmp_path allows), and ends it: ``ray.shutdown`` for the local one, the ``ray start
--block`` process group (its own session, by id) for a head.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

from hri_games.benchmarks import store
from hri_games.benchmarks.executors import ExecutorError, ProcessExecutor, make_executor
from hri_games.benchmarks.runner import run_suite
from hri_games.benchmarks.spec import load_suite, parse_spec

HAVE_RAY = importlib.util.find_spec("ray") is not None
_skip = pytest.mark.skipif(not HAVE_RAY, reason="Ray is not installed (hri-games[ray])")


def needs_ray(test):
    """Mark ``ray`` (make test runs these in .venv-rllib); skip only where Ray is missing."""
    return pytest.mark.ray(_skip(test))


TIMING = ("wall_time", "time_env", "time_agents", "checksum")  # the checksum covers the timings


def _without_timing(records):
    return [store.to_json({k: v for k, v in r.items() if k not in TIMING}) for r in records]


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def ray_tmp():
    """A short session folder for Ray, removed afterwards."""
    folder = tempfile.mkdtemp(prefix="hri-ray-", dir="/tmp")
    yield folder
    shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture
def ray_head(ray_tmp):
    """``ray start --head --block`` on loopback in its own session; yields its address."""
    port = _closed_port()
    ray_cli = Path(sys.executable).with_name("ray")
    head = subprocess.Popen(
        [str(ray_cli), "start", "--head", "--block", "--port", str(port),
         "--node-ip-address", "127.0.0.1", "--num-cpus", "2", "--include-dashboard=false",
         "--object-store-memory", str(100 * 1024**2), "--temp-dir", ray_tmp,
         "--disable-usage-stats"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError as exc:
                if head.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"ray start --head did not come up: {exc}") from exc
                time.sleep(0.5)
        yield f"127.0.0.1:{port}"
    finally:
        import ray

        ray.shutdown()
        os.killpg(head.pid, signal.SIGTERM)  # the head's own session: only what it started
        try:
            head.wait(10)  # a graceful stop waits on idle workers for ~30 s
        except subprocess.TimeoutExpired:
            os.killpg(head.pid, signal.SIGKILL)
            head.wait(10)


class PidReportingEnv:
    """Env factory for the runner that logs every construction (one per cell attempt) as
    ``start.<pid>.<ns>`` and makes the first one the victim: it writes its worker's pid to
    ``victim`` and waits to be killed."""

    def __init__(self, folder: str) -> None:
        self.folder = folder

    def __call__(self, **kwargs):
        from hri_games.benchmarks.episode import default_env_factory

        folder = Path(self.folder)
        (folder / f"start.{os.getpid()}.{time.monotonic_ns()}").touch()
        try:
            fd = os.open(folder / "victim", os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            return default_env_factory(**kwargs)
        os.write(fd, str(os.getpid()).encode())
        os.close(fd)
        time.sleep(300)  # the test kills this worker meanwhile
        raise RuntimeError("the test did not kill this worker")


def tiny_suite():
    return parse_spec(
        {
            "name": "tiny",
            "seeds": [0, 1],
            "cells": [
                {
                    "scenario": {"base": "case2", "label": "short", "duration": 1.0},
                    "backend": "point",
                    "robot": ["stiff", "compliant"],
                    "human": "corrective",
                    "human_args": {"force_noise_std": 0.3},  # motor noise: seeds matter
                }
            ],
        }
    )


@needs_ray
def test_local_ray_gives_the_process_executors_records(tmp_path, ray_tmp):
    suite = load_suite("smoke")
    pooled = run_suite(suite, tmp_path / "p", executor=ProcessExecutor(2), progress=False)
    executor = make_executor(2, kind="ray", temp_dir=ray_tmp)
    distributed = run_suite(suite, tmp_path / "r", executor=executor, progress=False)
    assert distributed.ran == len(suite.cells) == 2
    assert _without_timing(distributed.records) == _without_timing(pooled.records)
    import ray

    assert not ray.is_initialized()  # the executor shut down the Ray it started


@needs_ray
def test_a_killed_worker_loses_and_repeats_nothing(tmp_path, ray_head):
    import ray.cloudpickle

    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # workers lack this module
    suite = tiny_suite()
    log = tmp_path / "attempts"
    log.mkdir()
    killed: list[int] = []

    def kill_the_victim():
        deadline = time.monotonic() + 240
        while not (log / "victim").exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(0.2)  # the pid is written right after the file is created
        pid = int((log / "victim").read_text())
        os.kill(pid, signal.SIGKILL)  # the Ray worker running the victim cell, by its pid
        killed.append(pid)

    killer = threading.Thread(target=kill_the_victim, daemon=True)
    killer.start()
    executor = make_executor(2, kind="ray", address=ray_head)
    out = tmp_path / "run"
    result = run_suite(suite, out, executor=executor, env_factory=PidReportingEnv(str(log)),
                       progress=False)  # fmt: skip
    killer.join(10)
    assert len(killed) == 1
    # Nothing lost: every cell has its record, equal to an undisturbed serial run's.
    serial = run_suite(suite, tmp_path / "serial", progress=False)
    assert result.ran == len(suite.cells) == 4
    assert _without_timing(result.records) == _without_timing(serial.records)
    assert sorted(p.stem for p in (out / "cells").glob("*.json")) == sorted(
        c.cell_id for c in suite.cells
    )
    # Nothing repeated: one attempt per cell, plus the retry of the killed one (on a new worker).
    attempts = [p.name.split(".") for p in log.glob("start.*")]
    assert len(attempts) == len(suite.cells) + 1
    assert sum(int(pid) == killed[0] for _, pid, _ in attempts) == 1
    # Resume: a finished run reruns nothing.
    again = run_suite(suite, out, executor=make_executor(2, kind="ray", address=ray_head),
                      resume=True, progress=False)  # fmt: skip
    assert again.ran == 0 and again.reused == 4
    assert _without_timing(again.records) == _without_timing(result.records)


@needs_ray
def test_an_unreachable_cluster_is_a_clear_error(tmp_path):
    port = _closed_port()
    with pytest.raises(ExecutorError, match=rf"no Ray cluster answers at 127\.0\.0\.1:{port}"):
        make_executor(2, kind="ray", address=f"127.0.0.1:{port}")
    with pytest.raises(ExecutorError, match="must be 'auto' or HOST:PORT, got 'nowhere'"):
        make_executor(2, kind="ray", address="nowhere")


@needs_ray
def test_the_cli_reports_an_unreachable_cluster(tmp_path, capsys):
    from hri_games.benchmarks.cli import main

    port = _closed_port()
    argv = ["bench", "--suite", "smoke", "--address", f"127.0.0.1:{port}", "--out",
            str(tmp_path / "out"), "--quiet"]  # fmt: skip
    assert main(argv) == 2
    assert f"no Ray cluster answers at 127.0.0.1:{port}" in capsys.readouterr().err
    assert not (tmp_path / "out" / "cells").exists()


def test_without_ray_the_error_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    with pytest.raises(ExecutorError, match=r"pip install 'hri-games\[ray\]'"):
        make_executor(2, kind="ray")


def test_bad_executor_arguments():
    with pytest.raises(ValueError, match=r"one of \('process', 'ray'\), got 'dask'"):
        make_executor(2, kind="dask")
    with pytest.raises(ValueError, match=r"address '127\.0\.0\.1:1' needs the ray executor"):
        make_executor(2, address="127.0.0.1:1")
