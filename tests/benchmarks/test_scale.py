"""The scale measurement (``python -m hri_games.benchmarks.scale``) leaves no folder behind."""

from __future__ import annotations

import tempfile

from hri_games.benchmarks import executors, scale
from hri_games.benchmarks.spec import parse_spec

TINY = {
    "name": "tiny",
    "seeds": [0],
    "control_dt": 0.01,
    "timeseries": False,
    "cells": [{"scenario": {"base": "case2", "duration": 0.5}, "backend": "point",
               "robot": "stiff", "human": "corrective"}],
}  # fmt: skip


def test_bench_rates_removes_its_default_temporary_folder(tmp_path, monkeypatch):
    temp = tmp_path / "temp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))  # where mkdtemp / TemporaryDirectory go
    monkeypatch.setattr(scale, "_slice", lambda: parse_spec(TINY))
    # both executor kinds in this process: what is checked is the folder, not the executors
    monkeypatch.setattr(executors, "make_executor", lambda *a, **k: executors.SerialExecutor())
    rows = scale.bench_rates(workers=(1,))
    assert [(r["executor"], r["cells"], r["same_records"]) for r in rows] == [
        ("process", 1, True),
        ("ray", 1, True),
    ]
    assert list(temp.iterdir()) == []


def test_bench_rates_keeps_an_out_folder_it_is_given(tmp_path, monkeypatch):
    monkeypatch.setattr(scale, "_slice", lambda: parse_spec(TINY))
    monkeypatch.setattr(executors, "make_executor", lambda *a, **k: executors.SerialExecutor())
    scale.bench_rates(workers=(1,), out=tmp_path / "runs")
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == ["process1", "ray1"]
