"""Comparison tables from records: mean and IQM with 95% bootstrap intervals over seeds.

Aggregation (rliable's recipe): per condition (every identity column that varies in the
records: scenario, backend, robot, human, swept kwargs) and metric, over the seeds,

- ``mean`` and ``IQM`` = ``scipy.stats.trim_mean(values, 0.25)`` (the mean of the middle half);
- 95% percentile-bootstrap intervals (``scipy.stats.bootstrap``). When a condition pools several
  strata (``strata=["human"]``: a robot over every human model) the bootstrap is stratified:
  each stratum is resampled within itself (one bootstrap sample per stratum);
- with one value, the value and ``n=1`` instead of an interval. NaN values (a metric that does
  not apply, e.g. the intent without an intervention) are left out; ``n`` counts the rest.

Failed episodes are never numbers: a record whose outcome
(:func:`hri_games.benchmarks.outcomes.episode_outcome`) is a divergence, an error or a safety
stop gives no value to any metric; it is
counted instead. Every summary row carries ``n_error``, ``n_diverged`` and ``n_safety_stop`` (and
``failed``, their sum, for the metrics they are left out of); a table cell with failed seeds is
marked ``✗k`` after its value, or reads ``✗ k failed`` when no seed is left. Rate metrics
(``errors``, ``terminated``, ``diverged``) count every seed, as ``k/n``. The bootstrap generator is
seeded from the records themselves (the sorted cell ids), so the same records always give the
same table, and no seed is hidden in the code; pass ``rng`` to choose another.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

from hri_games.benchmarks.outcomes import episode_outcome
from hri_games.benchmarks.store import records_to_csv
from hri_games.seeding import bootstrap_rng_kwargs

__all__ = [
    "HUMAN_METRICS",
    "ROBOT_METRICS",
    "SAFETY_METRICS",
    "MetricSpec",
    "bootstrap_rng",
    "condition_columns",
    "markdown_table",
    "render_tables",
    "summarize",
]

IDENTITY = ("scenario", "backend", "robot", "human")
_KWARG_PREFIXES = ("scenario.", "env.", "robot.", "human.")
N_RESAMPLES = 2000
CONFIDENCE = 0.95


@dataclass(frozen=True)
class MetricSpec:
    """A metric column: record key, header label, unit; ``rate`` metrics print as ``k/n``."""

    name: str
    label: str
    unit: str = ""
    rate: bool = False

    @property
    def header(self) -> str:
        return f"{self.label} ({self.unit})" if self.unit else self.label


# Every metric column in table order: group, record key, header label, unit, and whether it
# is a rate (printed as k/n). The groups below are its rows, in this order.
_METRIC_TABLE = (
    ("human", "human_effort", "human effort", "N s", False),
    ("human", "human_peak_force", "peak force", "N", False),
    ("human", "human_work", "human work", "J", False),
    ("human", "felt_stiffness", "felt stiffness", "N/m", False),
    ("human", "intent_closest", "closest to target", "m", False),
    ("human", "intent_time", "time to 2 cm", "s", False),
    ("robot", "tracking_rms", "tracking RMS", "m", False),
    ("robot", "settling_time", "settling", "s", False),
    ("robot", "final_error", "final error", "m", False),
    ("robot", "robot_effort", "robot effort", "N s", False),
    ("robot", "stiffness_min_x", "K min X", "N/m", False),
    ("robot", "stiffness_final_x", "K final X", "N/m", False),
    ("robot", "stiffness_min_y", "K min Y", "N/m", False),
    ("robot", "coordination_cost", "coord. cost", "s", False),
    ("safety", "error", "errors", "", True),
    ("safety", "terminated", "terminated", "", True),
    ("safety", "diverged", "diverged", "", True),
    ("safety", "cost_estimation_error", "theta error", "1", False),
    ("safety", "exploitability_robot", "exploit. robot", "s", False),
    ("safety", "exploitability_human", "exploit. human", "s", False),
    ("safety", "exploitability_local_robot", "local exploit. robot", "s", False),
    ("safety", "exploitability_local_human", "local exploit. human", "s", False),
    # the finite-horizon bracket (hri_games.agents.finite_horizon): oracle above, causal below
    ("safety", "exploitability_tv_robot", "finite-horizon oracle robot (upper)", "s", False),
    ("safety", "exploitability_causal_robot", "finite-horizon causal robot (lower)", "s", False),
    ("safety", "exploitability_tv_human", "finite-horizon oracle human (upper)", "s", False),
    ("safety", "exploitability_causal_human", "finite-horizon causal human (lower)", "s", False),
    ("safety", "exploitability_trained_robot", "trained exploit. robot", "s", False),
    ("safety", "exploitability_trained_human", "trained exploit. human", "s", False),
    ("safety", "fast_loop_eigenvalue", "fast-loop margin", "1/s", False),
    ("safety", "fast_loop_fast_eigenvalue", "fast eig.", "1/s", False),
)


def _metric_group(group: str) -> tuple[MetricSpec, ...]:
    return tuple(MetricSpec(*row[1:]) for row in _METRIC_TABLE if row[0] == group)


HUMAN_METRICS = _metric_group("human")
ROBOT_METRICS = _metric_group("robot")
SAFETY_METRICS = _metric_group("safety")


def _key(value: Any) -> str:
    return "" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value}"


def condition_columns(records: Sequence[dict]) -> list[str]:
    """Identity columns plus every kwarg column whose value varies across ``records``."""
    cols = [c for c in IDENTITY if any(c in r for r in records)]
    keys = dict.fromkeys(k for r in records for k in r if k.startswith(_KWARG_PREFIXES))
    cols += [k for k in keys if len({_key(r.get(k)) for r in records}) > 1]
    return cols


def bootstrap_rng(records: Iterable[dict]) -> np.random.Generator:
    """A generator seeded from the sorted cell ids of ``records`` (reproducible tables)."""
    ids = sorted(str(r.get("cell_id", "")) for r in records)
    digest = hashlib.sha256("\n".join(ids).encode()).hexdigest()
    return np.random.default_rng(int(digest[:16], 16))


IQM_TRIM = 0.25  # the fraction cut from each end: the mean of the middle half


def _iqm(*samples, axis=-1):
    return stats.trim_mean(np.concatenate(samples, axis=axis), IQM_TRIM, axis=axis)


def iqm_trims(n: int) -> bool:
    """Whether the IQM of ``n`` values drops any (``trim_mean`` cuts ``int(0.25 n)`` per end):
    below n = 4 it equals the mean, so the tables show it only from there."""
    return int(IQM_TRIM * n) >= 1


def _mean(*samples, axis=-1):
    return np.mean(np.concatenate(samples, axis=axis), axis=axis)


def _interval(samples: list[np.ndarray], statistic, rng) -> tuple[float, float]:
    if sum(s.size for s in samples) < 2:
        return math.nan, math.nan
    samples = [s for s in samples if s.size]
    if all(s.size == 1 for s in samples) or all(np.ptp(s) == 0 for s in samples):
        value = float(statistic(*samples))  # nothing to resample: the interval is the value
        return value, value
    res = stats.bootstrap(
        tuple(samples),
        statistic,
        n_resamples=N_RESAMPLES,
        vectorized=True,
        confidence_level=CONFIDENCE,
        method="percentile",
        **bootstrap_rng_kwargs(rng),
    )
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def _aggregate(values: dict[str, list[float]], rng) -> dict[str, float]:
    samples = [np.asarray([v for v in vs if math.isfinite(v)]) for vs in values.values()]
    n = int(sum(s.size for s in samples))
    out = {"n": n, "mean": math.nan, "iqm": math.nan}
    out.update(mean_lo=math.nan, mean_hi=math.nan, iqm_lo=math.nan, iqm_hi=math.nan)
    if n == 0:
        return out
    nonempty = [s for s in samples if s.size]
    out["mean"], out["iqm"] = float(_mean(*nonempty)), float(_iqm(*nonempty))
    out["mean_lo"], out["mean_hi"] = _interval(samples, _mean, rng)
    out["iqm_lo"], out["iqm_hi"] = _interval(samples, _iqm, rng)
    out["count"] = float(np.sum(np.concatenate(nonempty) > 0.5))
    return out


# Outcomes that give no metric a value, as summary keys (n_error, n_diverged, n_safety_stop).
FAILURES = {"error": "n_error", "diverged": "n_diverged", "safety stop": "n_safety_stop"}


def _number(record: dict, name: str) -> float:
    if name == "error":  # the errors column: 1 for a record that ended in an error
        return float(record.get("status", "ok") != "ok")
    try:
        value = float(record.get(name, math.nan))
    except (TypeError, ValueError):
        return math.nan
    return value


def summarize(
    records: Sequence[dict],
    metrics: Iterable[MetricSpec],
    by: Sequence[str] | None = None,
    *,
    strata: Sequence[str] = (),
    rng: np.random.Generator | None = None,
) -> list[dict[str, Any]]:
    """Long-format rows: ``by`` values, metric, unit, n, mean, IQM and their intervals."""
    by = list(condition_columns(records) if by is None else by)
    rng = bootstrap_rng(records) if rng is None else rng
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        groups.setdefault(tuple(_key(r.get(c)) for c in by), []).append(r)
    rows = []
    for key, members in groups.items():
        outcomes = [episode_outcome(r) for r in members]  # the one classification
        counts = {key: outcomes.count(o) for o, key in FAILURES.items()}
        for metric in metrics:
            strata_values: dict[str, list[float]] = {}
            for r, result in zip(members, outcomes, strict=True):
                if not metric.rate and result != "ok":
                    continue  # a failed episode is counted, never averaged
                stratum = "|".join(_key(r.get(s)) for s in strata)
                strata_values.setdefault(stratum, []).append(_number(r, metric.name))
            agg = _aggregate(strata_values, rng)
            rows.append(
                {
                    **dict(zip(by, key, strict=True)),
                    "metric": metric.name,
                    "unit": metric.unit,
                    **agg,
                    **counts,
                    "n_ok": outcomes.count("ok"),
                    "failed": 0 if metric.rate else sum(counts.values()),
                }
            )
    return rows


def _fmt(value: float) -> str:
    return "–" if not math.isfinite(value) else f"{value:.3g}"


def _cell_text(row: dict, stat: str, rate: bool) -> str:
    failed = int(row.get("failed", 0))
    mark = f" ✗{failed}" if failed else ""
    if row["n"] == 0:  # every seed failed, or the metric does not apply to the others
        return f"✗ {failed} failed" if failed and not row.get("n_ok") else "–" + mark
    if rate:
        return f"{int(row['count'])}/{row['n']}"
    if row["n"] == 1:
        return f"{_fmt(row[stat])} (n=1){mark}"
    return f"{_fmt(row[stat])} [{_fmt(row[stat + '_lo'])}, {_fmt(row[stat + '_hi'])}]{mark}"


def markdown_table(
    summary: Sequence[dict], by: Sequence[str], metrics: Sequence[MetricSpec], stat: str = "mean"
) -> str:
    """A Markdown table: one row per condition, one column per metric, ``stat [95% CI]``."""
    cells: dict[tuple, dict[str, dict]] = {}
    for row in summary:
        cells.setdefault(tuple(row[c] for c in by), {})[row["metric"]] = row
    header = [*by, "n", *(m.header for m in metrics)]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for key, per_metric in cells.items():
        n = max((r["n"] + r.get("failed", 0) for r in per_metric.values()), default=0)
        texts = [
            _cell_text(per_metric[m.name], stat, m.rate) if m.name in per_metric else "–"
            for m in metrics
        ]
        lines.append("| " + " | ".join([*key, str(n), *texts]) + " |")
    return "\n".join(lines)


GROUPS = (
    ("human side", HUMAN_METRICS),
    ("robot side", ROBOT_METRICS),
    ("safety and oracles", SAFETY_METRICS),
)


def render_tables(
    records: Sequence[dict],
    *,
    command: str,
    groups: Sequence[tuple[str, Sequence[MetricSpec]]] = GROUPS,
    section_by: str = "scenario",
    stats_shown: Sequence[str] = ("mean", "iqm"),
    rng: np.random.Generator | None = None,
) -> tuple[str, list[dict]]:
    """Markdown tables (one section per ``section_by`` value) and the long summary rows."""
    rng = bootstrap_rng(records) if rng is None else rng
    sections = list(dict.fromkeys(_key(r.get(section_by)) for r in records))
    parts, summary = [], []
    for section in sections:
        members = [r for r in records if _key(r.get(section_by)) == section]
        seeds = sorted({int(r["seed"]) for r in members if "seed" in r})
        by = condition_columns(members)  # kwargs that vary within this section
        rows_by = [c for c in by if c != section_by]
        parts.append(f"## {section_by} {section}\n")
        for title, metrics in groups:
            rows = summarize(members, metrics, by, rng=rng)
            summary += rows
            trims = any(iqm_trims(r["n"]) for r in rows)  # else the IQM table is the mean's
            shown = stats_shown if trims and any(not m.rate for m in metrics) else ("mean",)
            for stat in shown:
                label = "mean" if stat == "mean" else f"IQM (trim_mean {IQM_TRIM})"
                parts.append(f"### {section}: {title}, {label} [95% bootstrap CI] over seeds\n")
                parts.append(markdown_table(rows, rows_by, metrics, stat) + "\n")
                parts.append(
                    f"n = seeds per row (seeds {_seed_text(seeds)}); ✗k: k seeds ended in an "
                    f"error, a divergence or a safety stop and are left out of the value. "
                    f"Reproduce: `{command}`\n"
                )
    return "\n".join(parts), summary


def _seed_text(seeds: list[int]) -> str:
    return ", ".join(map(str, seeds)) if len(seeds) <= 8 else f"{seeds[0]}..{seeds[-1]}"


def summary_csv(summary: Sequence[dict]) -> str:
    """The long summary rows as CSV text."""
    return records_to_csv(summary)
