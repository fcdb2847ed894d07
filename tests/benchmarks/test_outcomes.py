"""One classification of how an episode ended, shared by the report, the figures and the demo."""

from __future__ import annotations

import math

import pytest

from hri_games.benchmarks.outcomes import describe_failures, episode_outcome, is_ok

OK = {"status": "ok", "diverged": 0.0, "terminated": 0.0}


@pytest.mark.parametrize(
    ("changes", "outcome"),
    [
        ({}, "ok"),
        ({"diverged": 1.0}, "diverged"),
        ({"status": "error", "error": "ValueError: non-finite", "diverged": 1.0}, "diverged"),
        ({"status": "error", "error": "KeyError: 'x'"}, "error"),
        ({"terminated": 1.0}, "safety stop"),
        ({"terminated": 1.0, "diverged": 1.0}, "diverged"),
        ({"diverged": math.nan, "terminated": math.nan}, "ok"),  # null in JSON: not measured
    ],
)
def test_outcome_follows_the_documented_precedence(changes, outcome):
    record = {**OK, **changes}
    assert episode_outcome(record) == outcome
    assert is_ok(record) == (outcome == "ok")


def test_failures_are_counted_per_outcome():
    records = [OK, {**OK, "diverged": 1.0}, {**OK, "terminated": 1.0}, {**OK, "diverged": 1.0}]
    assert describe_failures(records) == "diverged 2/4, safety stop 1/4"
    assert describe_failures([OK, OK]) == ""
