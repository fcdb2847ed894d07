"""Faults 1, 6 and 11: records that prove themselves, cleanup under faults, one run per folder.

Each test damages an output folder the way the issue's probes did (a record copied under another
cell's name, ``{}``, an edited metric, binary garbage, another schema, another commit, a
truncated time series, a full disk, a stale temporary file, a second run) and checks what the
next run does against an undamaged run of the same cells.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
from pathlib import Path

import pytest

from hri_games.benchmarks import runner, store
from hri_games.benchmarks.outputs import write_outputs
from hri_games.benchmarks.series import TimeSeries

_VOLATILE = {"wall_time", "time_agents", "time_env", "checksum"}


def _run(suite, out, **kwargs):
    notices: list[str] = []
    result = runner.run_suite(suite, out, progress=False, say=notices.append, **kwargs)
    return result, "\n".join(notices)


def _stable(record: dict) -> dict:
    """A record without what differs between two runs of the same cell (timings)."""
    return {k: v for k, v in record.items() if k not in _VOLATILE}


def _same(a: dict, b: dict) -> bool:
    a, b = _stable(a), _stable(b)
    if a.keys() != b.keys():
        return False
    return all(x == y or (x != x and y != y) for x, y in ((a[k], b[k]) for k in a))  # NaN == NaN


@pytest.fixture
def finished(tiny_suite, tmp_path):
    """A finished run of the tiny suite: (suite, out folder, records by cell id)."""
    out = tmp_path / "run"
    result, _ = _run(tiny_suite, out)
    return tiny_suite, out, {r["cell_id"]: r for r in result.records}


def _json(out: Path, cell_id: str) -> Path:
    return store.cell_paths(out, cell_id)[0]


def test_resume_reruns_a_record_copied_under_another_cells_name(finished):
    suite, out, before = finished
    a, b = suite.cells[0].cell_id, suite.cells[1].cell_id
    shutil.copy(_json(out, a), _json(out, b))  # the probe that flipped claim C2
    result, notices = _run(suite, out, resume=True)
    assert result.ran == 1 and set(result.rerun) == {b}
    assert "record of another cell" in result.rerun[b] and b in notices
    assert _same(next(r for r in result.records if r["cell_id"] == b), before[b])


@pytest.mark.parametrize(
    ("damage", "problem"),
    [
        (lambda p: p.write_text("{}"), "schema version None"),
        (lambda p: p.write_bytes(os.urandom(64) + b"\xff\xfe"), "unreadable (UnicodeDecodeError"),
        (lambda p: p.write_text("[1, 2]"), "unreadable (a JSON list"),
        (lambda p: p.write_text(p.read_text()[:-9]), "unreadable (JSONDecodeError"),
    ],
    ids=["empty-object", "binary-garbage", "json-list", "truncated"],
)
def test_resume_reruns_an_unreadable_or_empty_record_and_says_why(finished, damage, problem):
    suite, out, before = finished
    cell_id = suite.cells[2].cell_id
    damage(_json(out, cell_id))
    result, notices = _run(suite, out, resume=True)
    assert result.ran == 1 and result.rerun[cell_id].startswith(problem)
    assert f"{cell_id}: {problem}" in notices
    assert _same(next(r for r in result.records if r["cell_id"] == cell_id), before[cell_id])


def test_resume_reruns_an_edited_record(finished):
    suite, out, before = finished
    cell_id = suite.cells[3].cell_id
    path = _json(out, cell_id)
    record = json.loads(path.read_text())
    record["coordination_cost"] = 300.0  # a better score, typed in
    path.write_text(json.dumps(record))
    result, _ = _run(suite, out, resume=True)
    assert result.rerun == {cell_id: result.rerun[cell_id]} and "checksum" in result.rerun[cell_id]
    rerun = next(r for r in result.records if r["cell_id"] == cell_id)
    assert rerun["coordination_cost"] == before[cell_id]["coordination_cost"] != 300.0


def test_resume_reruns_a_record_of_another_schema(finished):
    suite, out, _ = finished
    cell_id = suite.cells[0].cell_id
    path = _json(out, cell_id)
    record = json.loads(path.read_text())
    record["schema_version"] = store.SCHEMA_VERSION - 1
    record["checksum"] = store.checksum(record)  # a consistent record, of an older schema
    path.write_text(json.dumps(record))
    result, _ = _run(suite, out, resume=True)
    assert list(result.rerun) == [cell_id] and "schema version" in result.rerun[cell_id]


def test_resume_warns_about_records_of_another_commit_and_reruns_them_on_request(
    tiny_suite, tmp_path, monkeypatch
):
    out = tmp_path / "run"
    from hri_games.provenance import provenance

    other = {**provenance(), "git_commit": "0" * 40}
    with monkeypatch.context() as patch:
        patch.setattr(runner, "provenance", lambda: other)
        _run(tiny_suite, out)
    result, notices = _run(tiny_suite, out, resume=True)
    assert result.ran == 0 and len(result.stale) == len(tiny_suite.cells)
    assert "another commit or library versions" in notices and "--rerun-stale" in notices
    assert all(cell.cell_id in notices for cell in tiny_suite.cells)  # every one listed
    result, _ = _run(tiny_suite, out, resume=True, rerun_stale=True)
    assert result.ran == len(tiny_suite.cells)
    assert all(r["git_commit"] == provenance()["git_commit"] for r in result.records)


def test_resume_reruns_a_truncated_time_series(finished):
    suite, out, before = finished
    cell_id = suite.cells[1].cell_id
    npz = store.cell_paths(out, cell_id)[1]
    npz.write_bytes(npz.read_bytes()[:100])
    result, _ = _run(suite, out, resume=True)
    assert list(result.rerun) == [cell_id] and "fails its checksum" in result.rerun[cell_id]
    assert TimeSeries.load(npz).x.shape[0] == before[cell_id]["steps"]


def test_figures_skip_a_truncated_time_series_instead_of_crashing(finished, capsys):
    _, out, before = finished
    records = list(before.values())
    npz = store.cell_paths(out, records[0]["cell_id"])[1]
    npz.write_bytes(npz.read_bytes()[:100])
    _, files = write_outputs(out, records, command="c", report="paper", figures=True)
    assert "tables.md" in files
    assert f"cell {records[0]['cell_id']}: time series" in capsys.readouterr().err


@pytest.mark.parametrize("rerun", [(), (1,), (0,)], ids=["all-loaded", "second-rerun", "first"])
def test_records_csv_columns_keep_their_order_after_a_resume(finished, rerun):
    # the first row decides the column order: a loaded record (every one kept, or only a later
    # one re-run) must give the columns a freshly run one gives
    suite, out, _ = finished
    header = (out / "records.csv").read_text().splitlines()[0]
    for k in rerun:
        _json(out, suite.cells[k].cell_id).unlink()
    result, _ = _run(suite, out, resume=True)
    assert result.ran == len(rerun)
    assert (out / "records.csv").read_text().splitlines()[0] == header


def test_a_second_run_on_a_locked_folder_is_refused_with_a_clear_message(tiny_suite, tmp_path):
    out = tmp_path / "run"
    locked = pytest.raises(store.OutDirLockedError, match=r"in use by another run \(process \d+")
    with store.lock_out_dir(out), locked:  # another run holds the folder
        _run(tiny_suite, out)
    assert not (out / "cells").exists()  # refused before any cell ran
    result, _ = _run(tiny_suite, out)  # the lock went with its holder
    assert result.ran == len(tiny_suite.cells)


def test_a_full_disk_while_saving_a_time_series_leaves_no_temporary_file(
    tiny_suite, tmp_path, monkeypatch
):
    def full_disk(self, path):
        Path(path).write_bytes(b"PK\x03\x04 partial")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(TimeSeries, "save", full_disk)
    out = tmp_path / "run"
    with pytest.raises(OSError, match="No space left"):
        _run(tiny_suite, out)
    assert [p.name for p in (out / "cells").iterdir() if ".tmp" in p.name] == []


def test_a_run_sweeps_the_temporary_files_a_killed_run_left(tiny_suite, tmp_path):
    cells = tmp_path / "run" / "cells"
    cells.mkdir(parents=True)
    stale = [cells / ".abc.json.x1y2.tmp", cells / ".abc.123.tmp.npz", tmp_path / "run" / ".r.tmp"]
    for path in stale:
        path.write_bytes(b"left by kill -9")
    _, notices = _run(tiny_suite, tmp_path / "run")
    assert not any(p.exists() for p in stale)
    assert "removed 3 temporary file(s)" in notices
