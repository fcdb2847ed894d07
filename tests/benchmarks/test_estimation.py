"""Estimation accuracy: the adaptive controller's cost estimate against the LQ human's truth."""

from __future__ import annotations

import numpy as np

from hri_games.benchmarks.estimation import estimation_runs, estimation_table, plot_estimation
from hri_games.scenarios import CASE2

SHORT = CASE2.with_changes(name="case2_short", duration=2.5)


def test_ratios_start_at_the_initial_guess_over_the_truth(tmp_path):
    runs = estimation_runs(scenarios=(SHORT,), backends=("point",), robots=("adaptive_robust",),
                           seed=0, progress=False)  # fmt: skip
    by_human = {r.human: r for r in runs}
    # Initial estimates: the paper's weights (Q1 100, Q2 1, R1 1e-5, R2 3e-4 per axis).
    np.testing.assert_allclose(by_human["lq_paper"].ratio[0], 1.0, rtol=1e-3)
    shifted = np.array([100 / 300, 100 / 300, 1, 1, 1, 1, 3e-4 / 1e-4, 3e-4 / 1e-4])
    np.testing.assert_allclose(by_human["lq_shifted"].ratio[0], shifted, rtol=1e-3)
    assert np.all(np.isfinite(by_human["lq_shifted"].worst_log_error))
    table = estimation_table(runs, times=(0.0, 2.0))
    assert table.count("\n") == 2 + 2 * 2  # header, rule, two times per run
    assert "| case2_short | point | stabilised | lq_shifted | 0.00 | 0.333 |" in table
    path = plot_estimation(runs, "case2_short", tmp_path / "est.png")
    assert path.stat().st_size > 1000
