"""Estimation accuracy: the adaptive controller's cost estimate against the human's truth."""

from __future__ import annotations

import numpy as np
import pytest

from hri_games.agents.humans import CorrectiveHuman
from hri_games.benchmarks.estimation import (
    EstimationRun,
    estimation_runs,
    estimation_table,
    plot_estimation,
    true_theta,
)
from hri_games.scenarios import CASE2

SHORT = CASE2.with_changes(name="case2_short", duration=2.5)


def test_ratios_start_at_the_initial_guess_over_the_truth(tmp_path):
    runs = estimation_runs(scenarios=(SHORT,), backends=("point",), robots=("adaptive_robust",),
                           seed=0, progress=False)  # fmt: skip
    by_human = {r.human: r for r in runs}
    assert [r.outcome for r in runs] == ["ok"] * 3
    # Initial estimates: the paper's weights (Q1 100, Q2 1, R1 1e-5, R2 3e-4 per axis).
    np.testing.assert_allclose(by_human["lq_paper"].ratio[0], 1.0, rtol=1e-3)
    shifted = np.array([100 / 300, 100 / 300, 1, 1, 1, 1, 3e-4 / 1e-4, 3e-4 / 1e-4])
    np.testing.assert_allclose(by_human["lq_shifted"].ratio[0], shifted, rtol=1e-3)
    assert np.all(np.isfinite(by_human["lq_shifted"].worst_log_error))
    # The corrective arm's truth: the closed form of inverse LQR against the robot's initial
    # 300 N/m spring (M 3 g, C 10, arm 300 N/m and 6 N s/m, R1 1e-5, R2 3e-4 fixed).
    q1 = 3e-4 * (300.0**2 + 2 * 300.0 * 300.0) - 1e-5 * 300.0**2
    q2 = 3e-4 * (6.0**2 + 2 * 10.0 * 6.0 - 2 * 3e-3 * 300.0)
    expected = np.array([100 / q1, 100 / q1, 1 / q2, 1 / q2, 1, 1, 1, 1])
    np.testing.assert_allclose(by_human["corrective_300"].ratio[0], expected, rtol=1e-3)
    table = estimation_table(runs, times=(0.0, 2.0))
    assert table.count("\n") == 2 + 3 * 2  # header, rule, two times per run
    assert "| case2_short | point | stabilised | lq_shifted | 0.00 | 0.333 |" in table
    path = plot_estimation(runs, "case2_short", tmp_path / "est.png")
    assert path.stat().st_size > 1000


def test_a_failed_run_is_one_row_marked_with_its_outcome_and_no_estimates():
    t = np.array([0.0, 1.0, 2.0])
    ratio = np.array([np.ones(8), np.full(8, 2.0), np.full(8, np.nan)])
    outcomes = {"adaptive_optimal": "diverged", "adaptive_robust": "ok"}
    runs = [EstimationRun("case2", "kuka", name, "lq_paper", t, ratio, outcome)
            for name, outcome in outcomes.items()]  # fmt: skip
    rows = estimation_table(runs, times=(0.0, 1.0)).splitlines()[2:]
    assert rows[0] == "| case2 | kuka | literal | lq_paper | – | – | – | – | – | ✗ diverged |"
    assert rows[1:] == [  # the ok run: its estimates at both times, the worst factor
        "| case2 | kuka | stabilised | lq_paper | 0.00 | 1 | 1 | 1 | 1 | 1 |",
        "| case2 | kuka | stabilised | lq_paper | 1.00 | 2 | 2 | 2 | 2 | 2 |",
    ]


def test_a_human_without_exact_equivalent_weights_has_no_truth():
    assert true_theta(CorrectiveHuman()).shape == (8,)
    with pytest.raises(ValueError, match="human"):  # the compliant Y axis: not exact
        true_theta(CorrectiveHuman(engaged_axes=(True, False)))
