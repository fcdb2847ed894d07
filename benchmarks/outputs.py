"""Everything a run writes after its cells: tables, summary CSV, report, figures.

``write_outputs`` is what ``hri-games bench`` calls at the end of a run (and ``hri-games tables
DIR`` on an existing folder). Files, under the run's folder:

- ``tables.md`` (the Markdown printed in the terminal) and ``summary.csv`` (long format: every
  condition x metric with n, mean, IQM and their 95% intervals);
- ``report.md``: the paper-reproduction report (suites with ``report = "paper"``);
- ``figures/``: Fig. 2 and Fig. 3 layouts per backend (paper suite, first seed), bar charts of
  headline metrics, the robustness map (suites with ``report = "robustness"``), the cross-play
  heatmap (``report = "crossplay"``, with ``crossplay.md``: :mod:`hri_games.benchmarks.crossplay`).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from pathlib import Path

from hri_games.benchmarks import store
from hri_games.benchmarks.outcomes import describe_failures, episode_outcome, is_ok
from hri_games.benchmarks.report import paper_report
from hri_games.benchmarks.series import TimeSeries
from hri_games.benchmarks.tables import (
    HUMAN_METRICS,
    ROBOT_METRICS,
    condition_columns,
    render_tables,
    summarize,
    summary_csv,
)

__all__ = ["bar_failures", "write_outputs"]

FIG_ROBOTS = {
    "adaptive_optimal": "proposed (literal)",
    "adaptive_robust": "proposed (stabilised)",
    "stiff": "impedance control 300 N/m",
}
BAR_METRICS = ("human_effort", "felt_stiffness", "tracking_rms", "stiffness_min_x")


def _series(out: Path, record: dict) -> TimeSeries | None:
    """The record's time series if its file checks out (SHA-256 in the record), else None with
    a notice: a bad file never crashes the figures (``hri-games bench --resume`` re-runs it)."""
    rel = record.get("timeseries")
    if not isinstance(rel, str) or not rel:
        return None
    problem = store.series_problem(out, record) if record.get("timeseries_sha256") else ""
    if not problem:
        try:
            return TimeSeries.load(out / rel)
        except Exception as exc:  # a truncated or foreign file: numpy/zipfile raise many types
            problem = f"time series {rel} unreadable ({type(exc).__name__}: {exc})"
    print(
        f"figures: cell {record.get('cell_id')}: {problem}; left out (re-run it with "
        "hri-games bench --resume)",
        file=sys.stderr,
    )
    return None


def _paper_figures(out: Path, records: Sequence[dict]) -> dict[str, Path]:
    files: dict[str, Path] = {}
    seed = min(int(r["seed"]) for r in records)
    for backend in dict.fromkeys(r["backend"] for r in records):
        for scenario, fig in (("case1", "fig2"), ("case2", "fig3")):
            series, failures = {}, {}
            for robot, label in FIG_ROBOTS.items():
                for r in records:
                    if (r["backend"], r["scenario"], r["robot"], int(r["seed"])) == (
                        backend,
                        scenario,
                        robot,
                        seed,
                    ):
                        ts = _series(out, r)
                        if ts is not None and len(ts):
                            series[label] = ts
                            if not is_ok(r):
                                failures[label] = episode_outcome(r)
            if series:
                name = f"{fig}_{scenario}_{backend}.png"
                files[name] = _figure(
                    out / "figures" / name, series, scenario, backend, seed, failures
                )
    return files


def _figure(path: Path, series, scenario: str, backend: str, seed: int, failures) -> Path:
    from hri_games.benchmarks.plots import figure_case

    fig = "Fig. 2" if scenario == "case1" else "Fig. 3"
    title = f"{fig} layout: {scenario}, backend {backend}, seed {seed}"
    return figure_case(series, path, title=title, force=scenario != "case1", failures=failures)


def bar_failures(records: Sequence[dict], by: Sequence[str]) -> dict[str, str]:
    """``{condition label: "diverged 1/3, ..."}`` for the conditions of a bar chart (labels are
    the ``by`` values joined by "/", as :func:`~hri_games.benchmarks.plots.metric_bars` draws
    them) in which some episode failed."""
    groups: dict[str, list[dict]] = {}
    for r in records:
        groups.setdefault("/".join(str(r.get(c)) for c in by), []).append(r)
    described = {label: describe_failures(group) for label, group in groups.items()}
    return {label: text for label, text in described.items() if text}


def _robustness_figures(out: Path, records: Sequence[dict]) -> dict[str, Path]:
    from hri_games.benchmarks.plots import robustness_map

    swept = [c for c in condition_columns(records) if "." in c]
    preferred = (
        "env.force_noise_std",
        "human.stiffness",
    )  # the axes of docs/paper_notes.md, then the rest
    swept = [c for c in preferred if c in swept] + [c for c in swept if c not in preferred]
    if len(swept) < 2:
        return {}
    x, y = swept[0], swept[1]
    panel = swept[2] if len(swept) > 2 else None
    files = {}
    for metric, label in (
        ("stiffness_engaged_min_x", "min X stiffness while engaged (N/m)"),
        ("human_peak_force", "peak human force (N)"),
        ("diverged", "fraction of seeds diverged"),
        ("fast_loop_eigenvalue", "fast-loop stability margin on X (1/s)"),
        ("fast_loop_fast_eigenvalue", "fast eigenvalue of the loop on X (1/s)"),
    ):
        name = f"robustness_{metric}.png"
        files[name] = robustness_map(
            records, out / "figures" / name, metric=metric, x=x, y=y, panel=panel, label=label
        )
    return files


def write_outputs(
    out: str | Path,
    records: Sequence[dict],
    *,
    command: str,
    report: str | None,
    figures: bool = True,
) -> tuple[str, dict[str, Path]]:
    """Write the files of the module docstring; returns the tables' Markdown and the paths."""
    out = Path(out)
    markdown, summary = render_tables(records, command=command)
    files = {"tables.md": out / "tables.md", "summary.csv": out / "summary.csv"}
    store.atomic_write_text(files["tables.md"], markdown)
    store.atomic_write_text(files["summary.csv"], summary_csv(summary))
    if report == "paper":
        files["report.md"] = out / "report.md"
        store.atomic_write_text(files["report.md"], paper_report(records, command=command))
    if report == "crossplay":
        from hri_games.benchmarks.crossplay import crossplay_markdown

        files["crossplay.md"] = out / "crossplay.md"
        store.atomic_write_text(files["crossplay.md"], crossplay_markdown(records, command=command))
    if figures and records:
        from hri_games.benchmarks.plots import metric_bars

        for scenario in dict.fromkeys(r["scenario"] for r in records):
            members = [r for r in records if r["scenario"] == scenario]
            by = [c for c in condition_columns(members) if c != "scenario"]
            varying = [c for c in by if len({str(r.get(c)) for r in members}) > 1] or by
            metrics = [m for m in (*HUMAN_METRICS, *ROBOT_METRICS) if m.name in BAR_METRICS]
            rows = summarize(members, metrics, by)
            usable = [m for m in BAR_METRICS if _has_values(rows, m)]
            if usable:
                name = f"bars_{scenario}.png"
                files[name] = metric_bars(
                    rows,
                    out / "figures" / name,
                    metrics=usable,
                    by=varying,
                    failures=bar_failures(members, varying),
                )
        if report == "paper":
            files.update(_paper_figures(out, records))
        if report == "robustness":
            files.update(_robustness_figures(out, records))
        if report == "crossplay":
            from hri_games.benchmarks.crossplay import heatmap

            name = "crossplay_coordination_cost.png"
            files[name] = heatmap(records, out / "figures" / name)
    return markdown, files


def _has_values(rows, metric: str) -> bool:
    return any(r["metric"] == metric and r["n"] > 0 and math.isfinite(r["mean"]) for r in rows)
