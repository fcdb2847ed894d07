"""Cross-play: every robot with every human, as a matrix with bootstrap intervals and a heatmap.

For suites with ``report = "crossplay"`` (the built-in ``crossplay`` suite), ``write_outputs``
adds ``crossplay.md`` and ``figures/crossplay_<metric>.png``: rows are robots, columns humans,
each entry the metric's mean over seeds with its 95% percentile-bootstrap interval
(:func:`hri_games.benchmarks.tables.summarize`, ``scipy.stats.bootstrap``). Humans of the zoo's
``test`` split (:mod:`hri_games.agents.zoo`) are marked held out; two pooled columns give each
robot's mean over the other humans and over the held-out ones (bootstrap stratified by
human), the zero-shot question. Where both policies are linear the records carry the exact
exploitability, tabulated next to the cost.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hri_games.agents.zoo import SPLITS
from hri_games.benchmarks.tables import MetricSpec, summarize

__all__ = ["METRICS", "crossplay_markdown", "crossplay_matrix", "heatmap"]

METRICS = (
    MetricSpec("coordination_cost", "coordination cost (human's cost (5))", ""),
    MetricSpec("exploitability_robot", "robot exploitability", ""),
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
    if row is None or row["n"] == 0 or not math.isfinite(row["mean"]):
        return "–"
    if math.isfinite(row["mean_lo"]) and row["n"] > 1:
        return f"{row['mean']:.3g} [{row['mean_lo']:.3g}, {row['mean_hi']:.3g}]"
    return f"{row['mean']:.3g} (n={row['n']})"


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
    return "\n".join(out)


def heatmap(records: Sequence[dict], path: str | Path, metric: MetricSpec = METRICS[0]) -> Path:
    """The robot x human matrix of ``metric`` as an annotated heatmap (mean and interval)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    import numpy as np

    from hri_games.benchmarks.plots import save_figure

    m: Any = crossplay_matrix(records, metric)
    robots, humans = m["robots"], m["humans"]
    grid = np.full((len(robots), len(humans)), np.nan)
    for i, robot in enumerate(robots):
        for j, human in enumerate(humans):
            row = m["cells"].get((robot, human))
            if row is not None:
                grid[i, j] = row["mean"]
    fig, ax = plt.subplots(figsize=(1.9 * len(humans) + 2.5, 0.75 * len(robots) + 2.0))
    image = ax.imshow(grid, cmap="viridis_r", aspect="auto")
    low = float(np.nanmin(grid)) if np.isfinite(grid).any() else 0.0
    span = float(np.nanmax(grid)) - low if np.isfinite(grid).any() else 1.0
    fig.colorbar(image, ax=ax, label=f"{metric.label} (mean over seeds)")
    ax.set_xticks(range(len(humans)), [f"{h} †" if h in m["held_out"] else h for h in humans],
                  rotation=30, ha="right")  # fmt: skip
    ax.set_yticks(range(len(robots)), robots)
    for i, robot in enumerate(robots):
        for j, human in enumerate(humans):
            row = m["cells"].get((robot, human))
            if row is not None and math.isfinite(row["mean"]):
                label = f"{row['mean']:.3g}"
                if math.isfinite(row["mean_lo"]) and row["n"] > 1:
                    label += f"\n[{row['mean_lo']:.3g}, {row['mean_hi']:.3g}]"
                light = (row["mean"] - low) < 0.5 * span  # viridis_r: low values are light
                ax.text(j, i, label, ha="center", va="center", fontsize=7,
                        color="k" if light else "w")  # fmt: skip
    ax.set_title(f"Cross-play: {metric.label}; † held-out humans; 95% bootstrap intervals")
    fig.tight_layout()
    return save_figure(fig, path, dpi=120)
