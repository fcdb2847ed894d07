"""Tables from a fixed record set against a hand-written golden file, and the intervals.

The golden numbers are computed by hand. Percentile-bootstrap intervals of two-valued data are
exact whatever the resampling: for A's effort {0, 0, 0, 1} a resampled mean is k/4 with
k ~ Binomial(4, 1/4); P(k = 0) = 0.32 puts the 2.5 % quantile at 0 and P(k <= 2) = 0.949,
P(k <= 3) = 0.996 put the 97.5 % quantile at 3/4. The resampled IQM (mean of the middle two of
four) is 0 for k <= 1, 1/2 for k = 2, 1 for k >= 3: quantiles 0 and 1. For {0, 1}: means
0, 1/2, 1 with probabilities 1/4, 1/2, 1/4, so [0, 1].

A's seed 1 ended in a safety stop: it is counted (``terminated`` 1/4, the mark ``✗1``) and left
out of every value, so A's effort is over {0, 0, 1}: mean 1/3, a resampled mean is k/3 with
k ~ Binomial(3, 1/3), P(k = 0) = 8/27 = 0.30 and P(k <= 2) = 26/27 = 0.963 < 0.975 put the
interval at [0, 1]; trim_mean(0.25) of three values trims none, so the IQM is the mean.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from hri_games.benchmarks.report import paper_report, seeds_line
from hri_games.benchmarks.tables import MetricSpec, condition_columns, render_tables, summarize

GOLDEN = Path(__file__).parent / "golden"
NAN = math.nan
METRICS = (
    MetricSpec("human_effort", "human effort", "N s"),
    MetricSpec("final_error", "final error", "m"),
    MetricSpec("terminated", "terminated", rate=True),
    MetricSpec("intent_time", "time to 2 cm", "s"),
)


def _rec(robot, seed, effort, final, terminated=0.0):
    return {
        "cell_id": f"{robot}-{seed}",
        "scenario": "case2",
        "backend": "point",
        "robot": robot,
        "human": "corrective",
        "seed": seed,
        "env.force_noise_std": 0.0,
        "human_effort": effort,
        "final_error": final,
        "terminated": terminated,
        "intent_time": NAN,
    }


RECORDS = [
    _rec("adaptive", 0, 0.0, 0.5),
    _rec("adaptive", 1, 0.0, 0.5, terminated=1.0),
    _rec("adaptive", 2, 0.0, 0.5),
    _rec("adaptive", 3, 1.0, 0.5),
    _rec("stiff", 0, 0.0, 2.0),
    _rec("stiff", 1, 1.0, 2.0),
    _rec("compliant", 0, 3.0, 2.0),
]


def test_tables_match_the_golden_file():
    markdown, _ = render_tables(
        RECORDS, command="hri-games bench --spec golden.toml", groups=[("test", METRICS)]
    )
    assert markdown.strip() == (GOLDEN / "tables_case2.md").read_text(encoding="utf-8").strip()


def test_tables_do_not_depend_on_record_order_and_reproduce():
    a, _ = render_tables(RECORDS, command="c", groups=[("test", METRICS)])
    b, _ = render_tables(RECORDS[::-1], command="c", groups=[("test", METRICS)])
    # rows follow the records' order (the runner passes them in suite order); every value,
    # bootstrap intervals included, is the same whatever that order
    assert a != b and sorted(a.splitlines()) == sorted(b.splitlines())


def test_constant_kwargs_are_not_conditions_but_varying_ones_are():
    assert condition_columns(RECORDS) == ["scenario", "backend", "robot", "human"]
    varied = [{**r, "env.force_noise_std": r["seed"] % 2 * 0.1} for r in RECORDS]
    assert condition_columns(varied)[-1] == "env.force_noise_std"


def test_stratified_bootstrap_resamples_within_strata():
    # One robot against two humans, two seeds each: H1 {0, 1}, H2 {10, 11}. Resampled within
    # each stratum the mean is (h1 + h2)/2 with h1 in {0, .5, 1}, h2 in {10, 10.5, 11}: 5 and 6
    # each with probability 1/16 > 2.5 %, so the interval is exactly [5, 6]. Pooled, resamples
    # can draw only H1 values, so the interval reaches far below 5.
    rows = [
        {"robot": "r", "human": h, "seed": s, "cell_id": f"{h}{s}", "m": v}
        for h, values in (("H1", (0.0, 1.0)), ("H2", (10.0, 11.0)))
        for s, v in enumerate(values)
    ]
    spec = [MetricSpec("m", "m")]
    (strat,) = summarize(rows, spec, by=["robot"], strata=["human"])
    (pooled,) = summarize(rows, spec, by=["robot"])
    assert strat["mean"] == pooled["mean"] == pytest.approx(5.5)
    assert (strat["mean_lo"], strat["mean_hi"]) == pytest.approx((5.0, 6.0))
    assert pooled["mean_lo"] < 4.0 and pooled["mean_hi"] > 7.0
    assert strat["n"] == 4


def test_iqm_table_only_where_it_trims_something():
    three = [r for r in RECORDS if not (r["robot"] == "adaptive" and r["seed"] == 3)]
    markdown, summary = render_tables(three, command="c", groups=[("test", METRICS)])
    assert max(r["n"] for r in summary) == 3 and "IQM" not in markdown  # n = 3: IQM = mean
    markdown, _ = render_tables(RECORDS, command="c", groups=[("test", METRICS)])
    assert "IQM (trim_mean 0.25)" in markdown  # the adaptive row has n = 4: one cut per end


def test_iqm_is_scipy_trim_mean():
    from scipy.stats import trim_mean

    values = np.array([9.0, 1.0, 2.0, 3.0, 4.0, 100.0, 5.0, 6.0])
    rows = [{"robot": "r", "cell_id": str(i), "m": v} for i, v in enumerate(values)]
    (row,) = summarize(rows, [MetricSpec("m", "m")], by=["robot"])
    assert row["iqm"] == pytest.approx(trim_mean(values, 0.25))
    assert row["iqm"] == pytest.approx(np.mean(np.sort(values)[2:6]))  # middle half by hand
    assert row["mean_lo"] <= row["mean"] <= row["mean_hi"]


def _paper_record(robot, scenario, seed, **metrics):
    base = {
        "backend": "point",
        "robot": robot,
        "scenario": scenario,
        "seed": seed,
        "human": "h",
        "cell_id": f"{robot}{scenario}{seed}",
        "status": "ok",
        "diverged": 0.0,
        "terminated": 0.0,
        "tracking_rms": 0.004,
        "final_error": 0.001,
        "stiffness_min_x": 290.0,
        "stiffness_min_y": 295.0,
        "stiffness_final_x": 300.0,
        "stiffness_final_y": 300.0,
        "stiffness_engaged_min_x": NAN,
        "stiffness_release_x": NAN,
        "felt_stiffness": NAN,
        "human_effort": 0.0,
    }
    base.update(metrics)
    return base


def test_paper_report_verdicts():
    case2 = {
        "stiffness_engaged_min_x": 60.0,
        "stiffness_release_x": 60.0,
        "stiffness_final_x": 62.0,
        "stiffness_min_y": 280.0,
        "felt_stiffness": 90.0,
    }
    records = [
        _paper_record("adaptive_optimal", "case1", 0),
        _paper_record("adaptive_optimal", "case1", 1, final_error=0.05),  # fails C1
        _paper_record("adaptive_optimal", "case2", 0, **case2),
        _paper_record("adaptive_optimal", "case2", 1, **case2, diverged=1.0),
        _paper_record("stiff", "case2", 0, felt_stiffness=250.0),
        _paper_record("stiff", "case2", 1, felt_stiffness=250.0),
    ]
    text = paper_report(records, command="hri-games bench")
    lines = {line.split(":")[0].strip("| "): line for line in text.splitlines() if "| C" in line}
    assert "partly (1/2)" in lines["C1"]
    assert "holds (2/2)" in lines["C2"]
    for key in ("C3", "C4", "C5", "C6", "C7"):
        assert "partly (1/2)" in lines[key]  # seed 1 diverged: fails every claim
    assert lines["C1"].rstrip(" |").endswith("n/a (not run)")  # no adaptive_robust records
    assert "vs stiff 250" in lines["C7"]


def test_paper_report_states_the_seeds_each_cell_group_ran():
    case1 = [_paper_record(robot, "case1", 0) for robot in ("adaptive_optimal", "stiff")]
    case2 = [_paper_record(r, "case2", s) for r in ("adaptive_optimal", "stiff") for s in (0, 1, 2)]
    text = paper_report(case1 + case2, command="hri-games bench")
    assert "Seeds: case1: 0; case2: 0, 1, 2." in text
    assert "Seeds: 0, 1, 2" not in text  # what it said before: case 1 never ran seeds 1 and 2
    same = [_paper_record("stiff", sc, s) for sc in ("case1", "case2") for s in (0, 1)]
    assert seeds_line(same) == "Seeds: 0, 1."
    # seeds that differ by robot inside a scenario are listed at that level
    mixed = [*case1, _paper_record("stiff", "case1", 1)]
    assert seeds_line(mixed) == "Seeds: case1/point/adaptive_optimal: 0; case1/point/stiff: 0, 1."
