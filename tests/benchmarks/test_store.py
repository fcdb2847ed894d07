"""Result files are created with the user's umask, like any file ``open()`` creates."""

from __future__ import annotations

import os
import stat

import pytest

from hri_games.benchmarks import store
from hri_games.benchmarks.outputs import write_outputs


@pytest.fixture(params=[0o022, 0o077, 0o002], ids=lambda m: f"umask{m:03o}")
def umask(request):
    old = os.umask(request.param)
    yield request.param
    os.umask(old)


def _record(seed: int) -> dict:
    identity = {"scenario": "case2", "backend": "point", "robot": "stiff", "human": "corrective"}
    return {"cell_id": f"c{seed}", **identity, "seed": seed, "status": "ok", "human_effort": seed}


def test_result_files_follow_the_umask(tmp_path, umask):
    store.write_cell(tmp_path, _record(0))
    store.write_records(tmp_path, [_record(0), _record(1)])
    store.atomic_write_bytes(tmp_path / "raw.bin", b"\x00")
    write_outputs(tmp_path, [_record(0), _record(1)], command="test", report=None, figures=False)
    (tmp_path / "reference").touch()  # what open() creates under this umask
    want = stat.S_IMODE((tmp_path / "reference").stat().st_mode)
    assert want == 0o666 & ~umask
    files = [p for p in tmp_path.rglob("*") if p.is_file()]
    suffixes = {p.suffix for p in files}
    assert {".json", ".csv", ".jsonl", ".md", ".bin"} <= suffixes
    modes = {p.relative_to(tmp_path).as_posix(): oct(stat.S_IMODE(p.stat().st_mode)) for p in files}
    assert set(modes.values()) == {oct(want)}, modes
    assert not [p for p in files if p.name.startswith(".")]  # no temporary file left behind
