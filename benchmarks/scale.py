"""Scale figures: benchmark cells/s against workers per executor, RLlib's sampling overhead.

``python -m hri_games.benchmarks.scale [--workers 1 2] [--out DIR]`` measures on this machine:

1. cells/s of ``hri-games bench`` on a slice of the ``crossplay`` suite (24 cells at 10 ms
   control) with the process executor and the Ray executor (a local Ray started for the run,
   its start-up included: that is what a user waits for) at each worker count;
2. env steps/s of the co-training env stepped bare (:class:`~hri_games.agents.cotraining_env.
   CoTrainingEnv`, a fixed action, the partner inside) and through one RLlib env runner
   (``EnvRunner.sample``: the PPO module's forward pass and RLlib's connectors per step), and
   their ratio, RLlib's overhead;
3. a projection to 100 cores, as arithmetic on those numbers (printed with the formula).

It prints a Markdown table; timings are wall-clock on a shared machine, so read them as ratios.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

__all__ = ["bench_rates", "main", "rllib_rates"]


def _slice():
    from hri_games.benchmarks.spec import load_suite

    return load_suite("crossplay").with_seeds([0, 1]).filter(robots=["stiff", "compliant"])


def bench_rates(workers=(1, 2), out: str | Path | None = None) -> list[dict]:
    """Cells/s per (executor, workers) on :func:`_slice`, records checked equal across runs;
    the runs write under ``out`` (default: a temporary folder, removed afterwards)."""
    from hri_games.benchmarks import store
    from hri_games.benchmarks.executors import make_executor
    from hri_games.benchmarks.runner import PRELOAD, run_suite

    suite = _slice()
    if out is None:  # the records are only compared here: a temporary folder, removed after
        with tempfile.TemporaryDirectory(prefix="hri-scale-") as folder:
            return bench_rates(workers, folder)
    root = Path(out)
    rows, reference = [], None
    timing = ("wall_time", "time_env", "time_agents", "checksum")  # checksum covers timings
    for kind in ("process", "ray"):
        for n in workers:
            temp = tempfile.mkdtemp(prefix="hri-ray-", dir="/tmp") if kind == "ray" else None
            try:
                executor = make_executor(n, PRELOAD, kind=kind, temp_dir=temp)
                start = time.perf_counter()
                result = run_suite(suite, root / f"{kind}{n}", executor=executor, progress=False)
                wall = time.perf_counter() - start
            finally:
                if temp is not None:
                    shutil.rmtree(temp, ignore_errors=True)
            same = [store.to_json({k: v for k, v in r.items() if k not in timing})
                    for r in result.records]  # fmt: skip
            reference = reference or same
            rows.append({"executor": kind, "workers": n, "cells": len(result.records),
                         "wall_s": wall, "cells_per_s": len(result.records) / wall,
                         "same_records": same == reference})  # fmt: skip
    return rows


def rllib_rates(steps: int = 2000) -> dict:
    """Env steps/s bare and through one RLlib env runner (PPO robot vs the train humans)."""
    import numpy as np

    from hri_games import _ray
    from hri_games.agents import rllib_training as rt
    from hri_games.agents.cotraining_env import CoTrainingEnv
    from hri_games.agents.zoo import zoo_members

    env_kwargs = {"control_dt": 0.01, "scenario": "case2", "randomize": True}
    env_config: dict[str, Any] = {
        "learners": ("robot",),
        "partner": None,
        "population": zoo_members("train"),
        "env_kwargs": env_kwargs,
    }
    env = CoTrainingEnv(**env_config)
    env.reset(seed=0)
    action = {"robot": np.zeros(2, np.float32)}
    start = time.perf_counter()
    for _ in range(steps):
        if not env.agents:
            env.reset()
        env.step(action)
    bare = steps / (time.perf_counter() - start)
    folder = tempfile.mkdtemp(prefix="hri-ray-", dir="/tmp")
    ray = _ray.init_local(1, folder, extra="rllib")
    try:
        import torch

        torch.set_num_threads(1)
        config = rt.build_config("ppo", env_config, ("robot",), 0,
                                 rt.DEFAULT_HYPERPARAMS["ppo"], (64, 64))  # fmt: skip
        algo = config.build_algo()
        runner = algo.env_runner_group.local_env_runner
        runner.sample(num_timesteps=200, explore=True)  # warm-up
        start = time.perf_counter()
        runner.sample(num_timesteps=steps, explore=True)
        sampled = steps / (time.perf_counter() - start)
        algo.stop()
    finally:
        ray.shutdown()
        shutil.rmtree(folder, ignore_errors=True)
    return {"bare_steps_per_s": bare, "rllib_steps_per_s": sampled, "overhead": bare / sampled}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hri_games.benchmarks.scale",
                                description=__doc__.split("\n")[0])  # fmt: skip
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    p.add_argument("--out", help="folder for the runs' records (default: a temporary one, "
                   "removed afterwards)")  # fmt: skip
    p.add_argument("--no-rllib", action="store_true", help="skip the RLlib measurement")
    args = p.parse_args(argv)
    rows = bench_rates(args.workers, args.out)
    print("| executor | workers | cells | wall (s) | cells/s | records equal |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['executor']} | {r['workers']} | {r['cells']} | {r['wall_s']:.1f} | "
              f"{r['cells_per_s']:.2f} | {r['same_records']} |")  # fmt: skip
    best = {r["executor"]: r for r in rows if r["workers"] == max(args.workers)}
    one = {r["executor"]: r for r in rows if r["workers"] == min(args.workers)}
    for kind, r in best.items():
        per = r["cells_per_s"] / r["workers"]
        eff = r["cells_per_s"] / (one[kind]["cells_per_s"] * r["workers"] / one[kind]["workers"])
        print(f"{kind}: per worker {per:.3f} cells/s at {r['workers']} workers (efficiency "
              f"{eff:.2f} of linear from {one[kind]['workers']}); 100 cores: 100 x {per:.3f} = "
              f"{100 * per:.1f} cells/s if the per-worker rate holds")  # fmt: skip
    if not args.no_rllib:
        rates = rllib_rates()
        print(f"RLlib: bare env {rates['bare_steps_per_s']:.0f} steps/s, one env runner "
              f"{rates['rllib_steps_per_s']:.0f} steps/s: overhead x{rates['overhead']:.2f}; "
              f"100 env runners: 100 x {rates['rllib_steps_per_s']:.0f} = "
              f"{100 * rates['rllib_steps_per_s']:.0f} env steps/s sampled")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
