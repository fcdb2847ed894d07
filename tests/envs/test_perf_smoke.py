"""The perf suite runs end to end in its quick mode (figures are not asserted: no timed tests)."""

import subprocess
import sys

import pytest

from hri_games.benchmarks import perf


def test_perf_quick_runs_every_case():
    result = subprocess.run(
        [sys.executable, "-m", "hri_games.benchmarks.perf", "--quick"],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("machine: ")  # the figures name their hardware
    for name in perf.CASES:
        assert name in result.stdout
    assert "ERROR" not in result.stdout, result.stdout


def test_case_registry_validates_references_and_targets():
    perf.register(perf.Case("smoke_reference", lambda quick: 2.0, "s"))
    perf.register(perf.Case("smoke_ratio", lambda quick: 3.0, "s", "smoke_reference", "<= 2"))
    try:
        rows = perf.run(["smoke_ratio"], quick=True)
        assert [r["name"] for r in rows] == ["smoke_reference", "smoke_ratio"]
        assert rows[1]["ratio"] == 1.5 and rows[1]["ok"] is True
        with pytest.raises(ValueError, match="unknown reference 'nothing'"):
            perf.register(perf.Case("bad", lambda q: 0.0, "s", reference="nothing"))
        with pytest.raises(ValueError, match="target must read like"):
            perf.register(perf.Case("bad", lambda q: 0.0, "s", target="about 3"))
    finally:
        perf.CASES.pop("smoke_reference")
        perf.CASES.pop("smoke_ratio")
