"""The benchmark runner: a suite's cells through an executor, each saved as soon as it ends.

``run_suite(suite, out)`` plays every cell (:func:`~hri_games.benchmarks.episode.run_episode`)
and writes, under ``out`` (see :mod:`hri_games.benchmarks.store` for the layout), one record per
cell atomically the moment it arrives, then ``records.csv`` / ``records.jsonl`` for the whole
grid. ``resume=True`` keeps the cells already finished in ``out`` (same config hash) and runs only
the others: an interrupted run (Ctrl-C, a crash, a killed machine) loses only the cells in
flight and repeats none.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from hri_games.benchmarks import store
from hri_games.benchmarks.episode import build_agents, run_episode
from hri_games.benchmarks.executors import Executor, make_executor
from hri_games.benchmarks.spec import Cell, SpecError, Suite
from hri_games.provenance import provenance

__all__ = ["PRELOAD", "RunResult", "cell_columns", "run_cell", "run_suite"]

PRELOAD = ("hri_games.benchmarks.episode", "hri_games.agents", "hri_games.envs")


@dataclass
class RunResult:
    """What a run produced: the records in grid order and where they are."""

    out: Path
    records: list[dict[str, Any]]
    ran: int
    reused: int
    wall_time: float
    files: dict[str, Path] = field(default_factory=dict)


def cell_columns(cell: Cell) -> dict[str, Any]:
    """Identity columns of a cell's record, kwargs flattened as ``env.<k>``, ``human.<k>``..."""
    out: dict[str, Any] = {
        "cell_id": cell.cell_id,
        "suite": cell.suite,
        "scenario": cell.scenario,
        "backend": cell.backend,
        "robot": cell.robot,
        "human": cell.human,
        "seed": cell.seed,
        "control_dt": cell.control_dt,
        "scenario_base": cell.scenario_base,
        "robot_name": cell.robot_name,
        "human_name": cell.human_name,
    }
    for prefix, table in (
        ("scenario", cell.scenario_changes),
        ("env", cell.env_kwargs),
        ("robot", cell.robot_kwargs),
        ("human", cell.human_kwargs),
    ):
        out.update({f"{prefix}.{k}": v for k, v in sorted(table.items())})
    return out


@dataclass(frozen=True)
class _Task:
    cell: Cell
    out: str
    env_factory: Callable[..., Any] | None = None


def run_cell(task: _Task) -> dict[str, Any]:
    """Worker side: play one cell, save its time series (atomically), return its record."""
    result = run_episode(task.cell, task.env_factory)
    record = dict(result.record)
    record["timeseries"] = ""
    if task.cell.timeseries and result.series is not None:
        _, npz = store.cell_paths(task.out, task.cell.cell_id)
        npz.parent.mkdir(parents=True, exist_ok=True)
        tmp = npz.with_name(f".{npz.stem}.{time.monotonic_ns()}.tmp.npz")
        result.series.save(tmp)
        tmp.replace(npz)  # os.replace: readers see the whole file or none
        record["timeseries"] = str(npz.relative_to(task.out))
    return {"cell_id": task.cell.cell_id, **record}


def _provenance(cell: Cell) -> dict[str, Any]:
    return {
        "config_hash": cell.cell_id,
        **provenance(),
    }


def _preflight(cells: list[Cell]) -> None:
    """Build each distinct robot and human once here, so a bad kwarg fails before the pool."""
    seen: set[str] = set()
    for cell in cells:
        key = repr(
            (
                cell.robot_name,
                cell.robot_kwargs,
                cell.human_name,
                cell.human_kwargs,
                cell.control_dt,
            )
        )
        if key not in seen:
            seen.add(key)
            try:
                build_agents(cell)
            except (TypeError, ValueError) as exc:
                raise SpecError(
                    f"cannot build robot {cell.robot!r} or human {cell.human!r} "
                    f"(control_dt = {cell.control_dt} s): {exc}"
                ) from exc


def run_suite(
    suite: Suite,
    out: str | Path,
    *,
    executor: Executor | None = None,
    workers: int = 1,
    resume: bool = False,
    env_factory: Callable[..., Any] | None = None,
    progress: bool = True,
    command: str = "",
) -> RunResult:
    """Run ``suite`` into ``out``; see the module docstring."""
    start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cells = list(suite.cells)
    _preflight(cells)
    done: dict[str, dict[str, Any]] = {}
    if resume:
        for cell in cells:
            record = store.read_cell(out, cell.cell_id)
            if record is not None:
                done[cell.cell_id] = record
    todo = [c for c in cells if c.cell_id not in done]
    todo.sort(key=lambda c: c.backend != "kuka")  # slowest first: better load balance
    store.atomic_write_text(out / "manifest.json", _manifest(suite, command))
    executor = executor or make_executor(workers, PRELOAD)
    by_id = {c.cell_id: c for c in cells}
    tasks = [_Task(c, str(out), env_factory) for c in todo]
    bar = tqdm(
        total=len(cells),
        initial=len(done),
        desc=suite.name,
        unit="cell",
        disable=not progress,
        leave=False,
    )
    try:
        for record in executor.map_unordered(run_cell, tasks):
            cell = by_id[record["cell_id"]]
            record = {**cell_columns(cell), **record, **_provenance(cell)}
            store.write_cell(out, record)
            done[cell.cell_id] = record
            bar.update(1)
    finally:
        bar.close()
    records = [{**done[c.cell_id], **cell_columns(c)} for c in cells]
    csv_path, jsonl_path = store.write_records(out, records)
    return RunResult(
        out=out,
        records=records,
        ran=len(todo),
        reused=len(cells) - len(todo),
        wall_time=time.perf_counter() - start,
        files={"records.csv": csv_path, "records.jsonl": jsonl_path},
    )


def _manifest(suite: Suite, command: str) -> str:
    import json

    return json.dumps(
        {
            "suite": suite.name,
            "description": suite.description,
            "source": suite.source,
            "seeds": list(suite.seeds),
            "cells": len(suite.cells),
            "command": command,
            **provenance(),
            "spec": suite.spec,
        },
        indent=2,
        default=str,
    )
