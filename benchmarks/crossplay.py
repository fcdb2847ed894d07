"""Cross-play: every robot with every human, as a matrix with bootstrap intervals and a heatmap.

For suites with ``report = "crossplay"`` (the built-in ``crossplay`` suite), ``write_outputs``
adds ``crossplay.md`` and ``figures/crossplay_<metric>.png``: rows are robots, columns humans,
each entry the metric's mean over seeds with its 95% percentile-bootstrap interval
(:func:`hri_games.benchmarks.tables.summarize`, ``scipy.stats.bootstrap``). Humans of the zoo's
``test`` split (:mod:`hri_games.agents.zoo`) are marked held out; two pooled columns give each
robot's mean over the other humans and over the held-out ones (bootstrap stratified by
human), the zero-shot question. Where both policies are linear the records carry the exact
exploitability, tabulated next to the cost.

Failed episodes (diverged, errored, safety-stopped: :mod:`.outcomes`) are never results: a
matrix entry with failed seeds is marked ``✗k`` after the value of the other seeds (``✗ k
failed`` when none is left), and the heatmap greys and hatches such a cell, leaves it out of
the colour scale and writes what failed on it (:func:`~.outcomes.describe_failures`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hri_games.agents.zoo import SPLITS
from hri_games.benchmarks.outcomes import describe_failures
from hri_games.benchmarks.tables import MetricSpec, summarize

__all__ = ["METRICS", "crossplay_markdown", "crossplay_matrix", "heatmap"]

METRICS = (
    MetricSpec("coordination_cost", "coordination cost (human's cost (5))", ""),
    MetricSpec("exploitability_robot", "robot exploitability", ""),
)

FAILED_NOTE = (
    "✗k: k seeds ended in an error, a divergence or a safety stop; they are left out of the "
    "value (the pooled columns too)."
)


def _ordered(records: Sequence[dict], key: str) -> list[str]:
    return list(dict.fromkeys(str(r[key]) for r in records))


def crossplay_matrix(records: Sequence[dict], metric: MetricSpec) -> dict[str, Any]:
    """``{"robots", "humans", "held_out", "cells": {(robot, human): row}, "pooled": {...}}``."""
    rows = summarize(records, [metric], ["robot", "human"])
    held_out = [h for h in _ordered(records, "human") if h in SPLITS["test"]]
    pooled = {}
    for split, keep in (("not held out", False), ("held-out humans", True)):
        members = [r for r in records if (str(r["human"]) in held_out) == keep]
        if members:
            for row in summarize(members, [metric], ["robot"], strata=["human"]):
                pooled[(row["robot"], split)] = row
    return {
        "robots": _ordered(records, "robot"),
        "humans": _ordered(records, "human"),
        "held_out": held_out,
        "cells": {(r["robot"], r["human"]): r for r in rows},
        "pooled": pooled,
    }


def _text(row: Any) -> str:
    """``mean [lo, hi]`` or ``mean (n=1)``, then ``✗k`` for k failed seeds (as the tables)."""
    failed = 0 if row is None else int(row.get("failed", 0))
    mark = f" ✗{failed}" if failed else ""
    if row is None or row["n"] == 0 or not math.isfinite(row["mean"]):
        return f"✗ {failed} failed" if failed and not row.get("n_ok") else "–" + mark
    if math.isfinite(row["mean_lo"]) and row["n"] > 1:
        return f"{row['mean']:.3g} [{row['mean_lo']:.3g}, {row['mean_hi']:.3g}]{mark}"
    return f"{row['mean']:.3g} (n={row['n']}){mark}"


def crossplay_markdown(records: Sequence[dict], *, command: str = "") -> str:
    """The matrices (one per metric with values) as Markdown."""
    out = ["# Cross-play", ""]
    if command:
        out += [f"Command: `{command}`", ""]
    out += [
        "Rows: robots; columns: humans († held out: the zoo's test split, never met in "
        "training). Entry: mean over seeds [95% bootstrap interval]; lower is better.",
        "",
    ]
    for metric in METRICS:
        m: Any = crossplay_matrix(records, metric)
        if not any(math.isfinite(r["mean"]) for r in m["cells"].values()):
            continue
        heads = [f"{h} †" if h in m["held_out"] else h for h in m["humans"]]
        pooled = [s for s in ("not held out", "held-out humans") if any(
            k[1] == s for k in m["pooled"])]  # fmt: skip
        out += [f"## {metric.label}", ""]
        out.append("| robot | " + " | ".join(heads + pooled) + " |")
        out.append("|---" * (1 + len(heads) + len(pooled)) + "|")
        for robot in m["robots"]:
            cells = [_text(m["cells"].get((robot, h))) for h in m["humans"]]
            cells += [_text(m["pooled"].get((robot, s))) for s in pooled]
            out.append(f"| {robot} | " + " | ".join(cells) + " |")
        out.append("")
        if any(row.get("failed", 0) for row in m["cells"].values()):
            out += [FAILED_NOTE, ""]
    return "\n".join(out)


def _failures_by_cell(records: Sequence[dict]) -> dict[tuple[str, str], str]:
    """``{(robot, human): "diverged 2/3"}`` for the matrix entries in which some seed failed."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in records:
        groups.setdefault((str(r["robot"]), str(r["human"])), []).append(r)
    described = {key: describe_failures(group) for key, group in groups.items()}
    return {key: text for key, text in described.items() if text}


def heatmap(records: Sequence[dict], path: str | Path, metric: MetricSpec = METRICS[0]) -> Path:
    """The robot x human matrix of ``metric`` as an annotated heatmap (mean, and its interval
    where the cell has several seeds: the title says which); a
    cell with failed seeds is grey and hatched, out of the colour scale, marked ✗ with what
    failed (the mean of its other seeds, if any, written above)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.patches import Rectangle

    from hri_games.benchmarks.plots import FAILED_MARK, FAILED_STYLE, save_figure

    m: Any = crossplay_matrix(records, metric)
    robots, humans = m["robots"], m["humans"]
    failures = _failures_by_cell(records)
    grid = np.full((len(robots), len(humans)), np.nan)
    for i, robot in enumerate(robots):
        for j, human in enumerate(humans):
            row = m["cells"].get((robot, human))
            if row is not None and (robot, human) not in failures:
                grid[i, j] = row["mean"]
    # constrained layout makes room for the colorbar's label (tight_layout clipped it)
    size = (1.9 * len(humans) + 2.5, max(0.75 * len(robots) + 2.0, 3.6))
    fig, ax = plt.subplots(figsize=size, layout="constrained")
    cmap = plt.get_cmap("viridis_r").with_extremes(bad=FAILED_STYLE["color"])
    image = ax.imshow(np.ma.masked_invalid(grid), cmap=cmap, aspect="auto")
    low = float(np.nanmin(grid)) if np.isfinite(grid).any() else 0.0
    span = float(np.nanmax(grid)) - low if np.isfinite(grid).any() else 1.0
    fig.colorbar(image, ax=ax).set_label(f"{metric.label}\n(mean over seeds)", fontsize=9)
    ax.set_xticks(range(len(humans)), [f"{h} †" if h in m["held_out"] else h for h in humans],
                  rotation=30, ha="right")  # fmt: skip
    ax.set_yticks(range(len(robots)), robots)
    intervals = 0  # cells that show an interval (none has one with a single seed)
    for i, robot in enumerate(robots):
        for j, human in enumerate(humans):
            row = m["cells"].get((robot, human))
            failure = failures.get((robot, human))
            label = ""
            if row is not None and math.isfinite(row["mean"]):
                label = f"{row['mean']:.3g}"
                if math.isfinite(row["mean_lo"]) and row["n"] > 1:
                    label += f"\n[{row['mean_lo']:.3g}, {row['mean_hi']:.3g}]"
                    intervals += 1
                elif failure:
                    label += f" (n={row['n']})"
            if failure:  # not a result: hatched grey, what failed written on it
                ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, linewidth=0,
                                       hatch=FAILED_STYLE["hatch"],
                                       edgecolor=FAILED_STYLE["edgecolor"]))  # fmt: skip
                label = f"{label}\n{FAILED_MARK} {failure}".strip()
                ax.text(j, i, label, ha="center", va="center", fontsize=7, color="k",
                        bbox={"fc": "w", "ec": "none", "alpha": 0.8, "pad": 1})  # fmt: skip
            elif label:
                light = (row["mean"] - low) < 0.5 * span  # viridis_r: low values are light
                ax.text(j, i, label, ha="center", va="center", fontsize=7,
                        color="k" if light else "w")  # fmt: skip
    title = f"Cross-play: {metric.label}; † held-out humans\n"
    shown = [r for r in m["cells"].values() if math.isfinite(r["mean"])]
    if intervals and intervals == len(shown):  # the title promises only what the cells show
        title += "mean [95% bootstrap interval]"
    elif intervals:
        title += "mean [95% bootstrap interval where a cell has several seeds]"
    elif all(r["n"] <= 1 for r in shown):
        title += "mean over seeds (one seed per cell: no interval)"
    else:
        title += "mean over seeds"
    if failures:
        title += f"\n{FAILED_MARK}, grey hatched: seeds diverged, errored or hit a safety limit"
    ax.set_title(title, fontsize=10)
    return save_figure(fig, path, dpi=120)
