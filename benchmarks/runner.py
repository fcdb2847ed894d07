"""The benchmark runner: a suite's cells through an executor, each saved as soon as it ends.

``run_suite(suite, out)`` plays every cell (:func:`~hri_games.benchmarks.episode.run_episode`)
and writes, under ``out`` (see :mod:`hri_games.benchmarks.store` for the layout), one record per
cell atomically the moment it arrives, then ``records.csv`` / ``records.jsonl`` for the whole
grid. ``resume=True`` keeps the cells already finished in ``out`` and runs only the others: an
interrupted run (Ctrl-C, a crash, a killed machine) loses only the cells in flight.

A kept record must prove itself (:func:`hri_games.benchmarks.store.check_cell`): a record that is
unreadable, of another cell, of another schema version, fails its checksum or whose time series
is missing or changed is re-run, and the run says so. Records made by another git commit or
other library versions are kept with a warning that lists them (``rerun_stale=True`` re-runs
them too). Before anything runs the suite is validated (:func:`preflight`: every distinct robot,
human and env configuration is built once), the output folder is locked against a second run
and the temporary files of a killed run are swept.
"""

from __future__ import annotations

import sys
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

__all__ = ["PRELOAD", "RunResult", "cell_columns", "preflight", "run_cell", "run_suite"]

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
    rerun: dict[str, str] = field(default_factory=dict)  # cell id -> why its record was not kept
    stale: dict[str, str] = field(default_factory=dict)  # cell id -> other commit / versions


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
    record["timeseries"] = record["timeseries_sha256"] = ""
    if task.cell.timeseries and result.series is not None:  # None: a bug ended the cell
        rel, digest = store.write_series(task.out, task.cell.cell_id, result.series)
        record["timeseries"], record["timeseries_sha256"] = rel, digest
    return {"cell_id": task.cell.cell_id, **record}


def _provenance(cell: Cell) -> dict[str, Any]:
    return {
        "config_hash": cell.cell_id,
        **provenance(),
    }


def _env_config(cell: Cell, robot, human) -> None:
    """Validate the env keyword arguments the runner would pass (no physics client made)."""
    from hri_games.benchmarks.episode import _action_mode
    from hri_games.envs.config import config_from_kwargs

    config_from_kwargs(
        dict(
            backend=cell.backend,
            scenario=cell.build_scenario(),
            robot_action=_action_mode(robot, "robot", cell.robot),
            human_action=_action_mode(human, "human", cell.human),
            control_dt=cell.control_dt,
            **cell.env_kwargs,
        )
    )


def preflight(cells: list[Cell], *, check_env: bool = True) -> None:
    """Build each distinct robot, human and env configuration once, so that a bad spec fails
    here with a :class:`SpecError` naming the cell, before any cell runs."""
    agents_seen: dict[str, tuple] = {}
    envs_seen: set[str] = set()
    for cell in cells:
        agents = (cell.robot_name, cell.robot_kwargs, cell.human_name, cell.human_kwargs)
        key = repr((*agents, cell.control_dt))
        try:
            if key not in agents_seen:
                agents_seen[key] = build_agents(cell)
            robot, human = agents_seen[key]
            env_key = repr((key, cell.backend, cell.scenario_base, cell.scenario_changes,
                            sorted(cell.env_kwargs.items())))  # fmt: skip
            if check_env and env_key not in envs_seen:
                envs_seen.add(env_key)
                _env_config(cell, robot, human)
        except (TypeError, ValueError, OverflowError, MemoryError) as exc:
            raise SpecError(
                f"cannot build robot {cell.robot!r}, human {cell.human!r} or the env (suite "
                f"{cell.suite!r}, scenario {cell.scenario!r}, backend {cell.backend!r}, env "
                f"{dict(cell.env_kwargs)}, control_dt = {cell.control_dt} s): {exc}"
            ) from exc


def _say(message: str) -> None:
    tqdm.write(message, file=sys.stderr)


def _stale(record: dict[str, Any]) -> str:
    """Why a trusted record's provenance differs from this run's ("" if it does not)."""
    parts, now = [], provenance()
    if record.get("git_commit") != now["git_commit"]:
        parts.append(f"commit {record.get('git_commit')}")
    theirs, ours = record.get("versions"), now["versions"]
    if theirs != ours:
        if isinstance(theirs, dict):
            changed = sorted(k for k in set(theirs) | set(ours) if theirs.get(k) != ours.get(k))
            parts.append("versions of " + ", ".join(changed))
        else:
            parts.append("unknown versions")
    return "; ".join(parts)


def _kept_records(cells, out: Path, rerun_stale: bool, say) -> tuple[dict, dict, dict]:
    """Trusted records of a resumed run, the cells to re-run (with why) and the stale ones."""
    done, rerun, stale = {}, {}, {}
    for cell in cells:
        found = store.check_cell(out, cell.cell_id)  # its time series too, if it names one
        record = found.record or {}
        # (a bug's record, with its traceback, has no series to keep)
        if (
            found.ok
            and cell.timeseries
            and not record.get("timeseries")
            and "traceback" not in record
        ):
            found = store.CellCheck(record, "no time series (this run keeps them)")
        if not found.ok:
            if found.problem != "missing":
                rerun[cell.cell_id] = found.problem
            continue
        assert found.record is not None  # found.ok
        why = _stale(found.record)
        if why:
            stale[cell.cell_id] = why
            if rerun_stale:
                rerun[cell.cell_id] = f"made by another {why}"
                continue
        done[cell.cell_id] = found.record
    if rerun:
        say(f"--resume: re-running {len(rerun)} cell(s) whose record cannot be kept:")
        for cell_id, why in rerun.items():
            say(f"  {cell_id}: {why}")
    if stale and not rerun_stale:
        say(
            f"--resume: warning: {len(stale)} kept record(s) come from another commit or "
            "library versions (re-run them with --rerun-stale):"
        )
        for cell_id, why in stale.items():
            say(f"  {cell_id}: {why}")
    return done, rerun, stale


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
    rerun_stale: bool = False,
    say: Callable[[str], None] = _say,
) -> RunResult:
    """Run ``suite`` into ``out``; see the module docstring.

    ``say`` receives the run's notices (re-run records, stale records, swept temporary files);
    by default they go to stderr.
    """
    cells = list(suite.cells)
    preflight(cells, check_env=env_factory is None)
    with store.lock_out_dir(out):
        return _run_locked(
            suite, cells, Path(out), executor=executor, workers=workers, resume=resume,
            env_factory=env_factory, progress=progress, command=command,
            rerun_stale=rerun_stale, say=say,
        )  # fmt: skip


def _run_locked(
    suite, cells, out: Path, *, executor, workers, resume, env_factory, progress, command,
    rerun_stale, say,
) -> RunResult:  # fmt: skip
    start = time.perf_counter()
    swept = store.sweep_temporary(out)
    if swept:
        say(f"removed {len(swept)} temporary file(s) left by an interrupted run in {out}")
    done: dict[str, dict[str, Any]] = {}
    rerun: dict[str, str] = {}
    stale: dict[str, str] = {}
    if resume:
        done, rerun, stale = _kept_records(cells, out, rerun_stale, say)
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
            record = store.stamp({**cell_columns(cell), **record, **_provenance(cell)})
            store.write_cell(out, record)
            done[cell.cell_id] = record
            bar.update(1)
    finally:
        bar.close()
    records = [{**done[c.cell_id], **cell_columns(c)} for c in cells]
    first = list(dict.fromkeys(k for c in cells for k in cell_columns(c)))
    csv_path, jsonl_path = store.write_records(out, records, first=first)
    return RunResult(
        out=out,
        records=records,
        ran=len(todo),
        reused=len(cells) - len(todo),
        wall_time=time.perf_counter() - start,
        files={"records.csv": csv_path, "records.jsonl": jsonl_path},
        rerun=rerun,
        stale=stale,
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
