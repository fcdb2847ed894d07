"""Fault 2: a cell that fails is counted and marked, never tabled as a number."""

from __future__ import annotations

import math

import pytest

from hri_games.benchmarks.runner import run_suite
from hri_games.benchmarks.tables import SAFETY_METRICS, markdown_table, summarize
from hri_games.errors import NonFiniteError


class _FailsAtFirstStep:
    """The real env, whose first step raises: its physics went non-finite before any step (or,
    with ``error = RuntimeError``, a bug)."""

    error = None

    def __init__(self, **kwargs):
        from hri_games.envs import coassembly_v1

        self.env = coassembly_v1.parallel_env(**kwargs)

    def __getattr__(self, name):
        return getattr(self.env, name)

    def step(self, actions):
        raise self.error("simulated: the first step fails")


@pytest.mark.parametrize(
    ("error", "outcome"),
    [(NonFiniteError, "diverged"), (RuntimeError, "error")],
    ids=["non-finite", "bug"],
)
def test_a_cell_that_errors_before_stepping_is_counted_not_tabled_as_zero(
    tiny_suite, tmp_path, monkeypatch, error, outcome
):
    monkeypatch.setattr(_FailsAtFirstStep, "error", error)
    result = run_suite(tiny_suite, tmp_path / "run", env_factory=_FailsAtFirstStep, progress=False)
    record = result.records[0]
    assert (record["status"], record["outcome"]) == ("error", outcome)
    assert record.get("steps", 0.0) == 0.0
    assert math.isnan(record.get("coordination_cost", math.nan))
    assert math.isnan(record.get("human_effort", math.nan))
    rows = summarize(result.records, [*SAFETY_METRICS[:1]], by=["scenario", "robot"])
    assert all(r["count"] == 1 and r["n"] == 1 for r in rows)  # errors: 1/1 per condition
    from hri_games.benchmarks.tables import ROBOT_METRICS

    cost = [m for m in ROBOT_METRICS if m.name == "coordination_cost"]
    rows = summarize(result.records, cost, by=["scenario", "robot"])
    table = markdown_table(rows, ["scenario", "robot"], cost)
    assert all(r["n"] == 0 and r["failed"] == 1 for r in rows)
    assert "✗ 1 failed" in table and "0 (n=1)" not in table


def test_a_safety_stop_and_a_divergence_are_counted_and_left_out_of_means():
    base = {"scenario": "case2", "robot": "r", "status": "ok", "terminated": 0.0, "diverged": 0.0}
    records = [
        {**base, "cell_id": "a", "human_effort": 1.0},
        {**base, "cell_id": "b", "human_effort": 3.0},
        {**base, "cell_id": "c", "human_effort": 500.0, "terminated": 1.0},
        {**base, "cell_id": "d", "human_effort": 0.0, "diverged": 1.0},
    ]
    from hri_games.benchmarks.tables import HUMAN_METRICS

    effort = [m for m in HUMAN_METRICS if m.name == "human_effort"]
    (row,) = summarize(records, effort, by=["robot"])
    assert (row["n"], row["mean"], row["n_safety_stop"], row["n_diverged"]) == (2, 2.0, 1, 1)
    assert markdown_table([row], ["robot"], effort).splitlines()[-1].startswith("| r | 4 | 2 [")
    assert "✗2" in markdown_table([row], ["robot"], effort)
