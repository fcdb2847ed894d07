"""The reliability suite: one regression test per fault of the reliability issue, property-based
fuzzing (hypothesis) and a kill-and-resume comparison.

Fuzzing profiles: ``ci`` (the default: a few dozen examples per target, seconds in all) and
``long`` (10^4 examples per target), chosen by ``HRI_GAMES_FUZZ=long`` or hypothesis's own
``pytest --hypothesis-profile long``. Neither keeps an example database (tests write only under
pytest's tmp_path).
"""

from __future__ import annotations

import os

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci",
    max_examples=30,
    deadline=None,
    database=None,
    derandomize=True,  # the same examples every run: CI failures reproduce
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile(
    "long",
    max_examples=10_000,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile(os.environ.get("HRI_GAMES_FUZZ", "ci"))


TINY_SPEC = {
    "name": "tiny",
    "seeds": [0],
    "control_dt": 0.05,
    "cells": [
        {
            "scenario": ["case1", "case2"],
            "backend": "point",
            "robot": ["stiff", "compliant"],
            "human": "corrective",
        }
    ],
}


@pytest.fixture
def tiny_suite():
    """Four short point cells (case 1 and 2, two robots, one seed, 20 Hz control)."""
    from hri_games.benchmarks.spec import parse_spec

    return parse_spec(TINY_SPEC, source="<tiny>")
