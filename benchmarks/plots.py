"""Figures (PNG, matplotlib's Agg backend): the paper's Figs. 2-3, the robustness map, bars.

- :func:`figure_case` -- Fig. 2 (case 1: position and stiffness per axis) and Fig. 3 (case 2:
  position, interaction force and stiffness per axis), X in the upper row and Y in the lower, as
  in the paper; every robot given is overlaid ("proposed" against "impedance control").
- :func:`robustness_map` -- a heatmap of a metric over two swept kwargs (noise level x human
  stiffness), one panel per robot and value of a third (force level).
- :func:`metric_bars` -- bar charts of metrics with their 95% intervals.

Failed episodes (diverged, errored or safety-stopped: :mod:`.outcomes`) are never drawn as
results: their curves carry the outcome in the legend, their bars are grey and hatched with the
outcome written on them (or only the outcome when they have no value), their map cells carry a
✗. A stiffness excursion far outside the other curves (the literal law's spike to the top of
``STIFFNESS_RANGE``) is clipped, so the others stay readable, and annotated with its extreme
value and time. Axes show absolute values (no offset such as "+3e2").
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; never a window
import matplotlib.pyplot as plt
import numpy as np

from hri_games.benchmarks.outcomes import episode_outcome
from hri_games.benchmarks.series import TimeSeries

__all__ = [
    "bars_figure",
    "case_figure",
    "figure_case",
    "metric_bars",
    "robustness_figure",
    "robustness_map",
    "save_figure",
]

_AXES = ("X", "Y")
FAILED_STYLE = {"color": "0.8", "hatch": "//", "edgecolor": "0.35"}  # bars of failed cells
FAILED_MARK = "✗"
# A curve is clipped where it leaves the span of the bulk of every curve (its 1st-99th
# percentiles) by more than this share of that span.
CLIP_SLACK = 0.25


def figure_case(
    series: dict[str, TimeSeries],
    path: str | Path,
    *,
    title: str,
    force: bool,
    failures: Mapping[str, str] | None = None,
) -> Path:
    """Fig. 2 (``force=False``) or Fig. 3 (``force=True``) layout for ``{label: series}``, as
    a PNG; ``failures`` maps a label to its episode's outcome when that is not "ok"."""
    return save_figure(case_figure(series, title=title, force=force, failures=failures), path)


def case_figure(
    series: dict[str, TimeSeries],
    *,
    title: str,
    force: bool,
    failures: Mapping[str, str] | None = None,
):
    """The matplotlib figure of :func:`figure_case`."""
    failures = dict(failures or {})
    columns = ["position (m)", *(["interaction force f (N)"] if force else []), "stiffness (N/m)"]
    fig, axes = plt.subplots(2, len(columns), figsize=(4.2 * len(columns), 5.6), squeeze=False)
    first = next(iter(series.values()))
    names = {
        label: f"{label} {FAILED_MARK} {failures[label]}" if label in failures else label
        for label in series
    }
    for row, axis_name in enumerate(_AXES):
        ax = axes[row, 0]
        ax.plot(first.t, first.x_d[:, row], "k--", lw=1, label="x_d (prescribed)")
        if np.any(first.engaged > 0.5):
            ax.plot(first.t, first.x_h[:, row], ":", color="grey", lw=1, label="x_h (intent)")
        for label, ts in series.items():
            ax.plot(ts.t, ts.x[:, row], lw=1.2, label=names[label])
            if force:
                axes[row, 1].plot(ts.t, ts.f[:, row], lw=1, label=names[label])
            axes[row, -1].plot(ts.t, ts.stiffness[:, row], lw=1.2, label=names[label])
        curves = {k: (ts.t, ts.stiffness[:, row]) for k, ts in series.items()}
        _clip_excursions(axes[row, -1], curves, unit="N/m")
        for col, name in enumerate(columns):
            axes[row, col].set_title(f"{name}, {axis_name} axis", fontsize=9)
            axes[row, col].set_xlabel("t (s)")
            axes[row, col].grid(alpha=0.3)
            axes[row, col].ticklabel_format(axis="y", useOffset=False)
    axes[0, 0].legend(fontsize=7)
    axes[0, -1].legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def _clip_excursions(ax, curves: dict[str, tuple[np.ndarray, np.ndarray]], unit: str) -> None:
    """Clip the y-axis to the bulk of the ``{label: (t, y)}`` curves when one leaves it far,
    marking each clipped extreme on the edge and listing it (module docstring)."""
    finite = [y[np.isfinite(y)] for _, y in curves.values()]
    bulk = [np.percentile(y, (1, 99)) for y in finite if y.size]
    if not bulk:
        return
    lo, hi = min(b[0] for b in bulk), max(b[1] for b in bulk)
    span = max(hi - lo, 0.05 * max(abs(hi), abs(lo)), 1e-9)
    lo, hi = lo - CLIP_SLACK * span, hi + CLIP_SLACK * span
    notes = []
    for label, (t, y) in curves.items():
        y = np.where(np.isfinite(y), y, np.nan)
        if np.all(np.isnan(y)):
            continue
        top, bottom = int(np.nanargmax(y)), int(np.nanargmin(y))
        for k, off, edge, marker in (
            (top, y[top] > hi, hi, "^"),
            (bottom, y[bottom] < lo, lo, "v"),
        ):
            if off:
                notes.append(f"{label}: {y[k]:.4g} {unit} at t = {t[k]:.3g} s")
                ax.plot([t[k]], [edge], marker, color="k", ms=5, clip_on=False)
    if notes:
        ax.set_ylim(lo, hi)
        note = "off scale (clipped):\n" + "\n".join(notes)
        box = {"fc": "w", "ec": "0.6", "alpha": 0.9}
        ax.text(
            0.99, 0.97, note, transform=ax.transAxes, ha="right", va="top", fontsize=6, bbox=box
        )


def save_figure(fig, path: str | Path, dpi: int = 110) -> Path:
    """Write ``fig`` to ``path`` (parents created; through a temporary file, so a reader never
    sees half a PNG) and close it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=dpi)
    plt.close(fig)
    tmp.replace(path)
    return path


def _as_float(value) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def _distinct(records, key) -> list:
    return sorted({str(r.get(key)) for r in records}, key=lambda v: (_as_float(v), v))


def robustness_map(
    records: Sequence[dict],
    path: str | Path,
    *,
    metric: str,
    x: str,
    y: str,
    panel: str | None,
    label: str,
) -> Path:
    """Mean of ``metric`` over seeds on the ``x`` by ``y`` grid; rows = robots, cols = ``panel``;
    a cell in which some seed failed is marked ✗. Written as a PNG."""
    fig = robustness_figure(records, metric=metric, x=x, y=y, panel=panel, label=label)
    return save_figure(fig, path)


def robustness_figure(
    records: Sequence[dict], *, metric: str, x: str, y: str, panel: str | None, label: str
):
    """The matplotlib figure of :func:`robustness_map`."""
    robots = list(dict.fromkeys(r["robot"] for r in records))
    panels = _distinct(records, panel) if panel else ["all"]
    xs, ys = _distinct(records, x), _distinct(records, y)
    size = (3.8 * len(panels) + 1.2, 3.2 * len(robots) + 0.6)
    fig, axes = plt.subplots(
        len(robots), len(panels), squeeze=False, figsize=size, layout="constrained"
    )
    sums = np.zeros((len(robots), len(panels), len(ys), len(xs)))
    counts, bad = np.zeros_like(sums), np.zeros_like(sums, dtype=bool)
    for r in records:
        j = panels.index(str(r.get(panel))) if panel else 0
        idx = (robots.index(r["robot"]), j, ys.index(str(r.get(y))), xs.index(str(r.get(x))))
        v = _as_float(r.get(metric))
        if math.isfinite(v):
            sums[idx] += v
            counts[idx] += 1
        bad[idx] |= episode_outcome(r) != "ok"
    with np.errstate(invalid="ignore", divide="ignore"):
        values = np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)
    finite = values[np.isfinite(values)]
    vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    for i, robot in enumerate(robots):
        for j, p in enumerate(panels):
            ax = axes[i, j]
            im = ax.imshow(
                values[i, j], origin="lower", aspect="auto", vmin=vmin, vmax=vmax, cmap="viridis"
            )
            for k in range(len(ys)):
                for m in range(len(xs)):
                    v = values[i, j, k, m]
                    text = f"{v:.3g}" if math.isfinite(v) else "–"
                    text += " ✗" if bad[i, j, k, m] else ""
                    light = math.isfinite(v) and v > (vmin + vmax) / 2  # dark text on light
                    ax.text(
                        m,
                        k,
                        text,
                        ha="center",
                        va="center",
                        fontsize=7,
                        color="k" if light else "w",
                    )
            ax.set_xticks(range(len(xs)), xs, fontsize=7)
            ax.set_yticks(range(len(ys)), ys, fontsize=7)
            ax.set_xlabel(x, fontsize=8)
            ax.set_ylabel(y, fontsize=8)
            ax.set_title(f"{robot}" + (f", {panel} = {p}" if panel else ""), fontsize=8)
    fig.colorbar(im, ax=axes.ravel().tolist(), label=label)
    fig.suptitle(f"{label}; {FAILED_MARK} = diverged, error or safety stop in a seed", fontsize=9)
    return fig


def metric_bars(
    summary: Sequence[dict],
    path: str | Path,
    *,
    metrics: Sequence[str],
    by: Sequence[str],
    failures: Mapping[str, str] | None = None,
) -> Path:
    """One panel per metric: a bar per condition (mean) with its 95% bootstrap interval, as a
    PNG. ``failures`` maps a condition's label (its ``by`` values joined by "/") to what failed
    in it (``"diverged 3/3"``, :func:`~hri_games.benchmarks.outcomes.describe_failures`)."""
    return save_figure(bars_figure(summary, metrics=metrics, by=by, failures=failures), path)


def bars_figure(
    summary: Sequence[dict],
    *,
    metrics: Sequence[str],
    by: Sequence[str],
    failures: Mapping[str, str] | None = None,
):
    """The matplotlib figure of :func:`metric_bars`."""
    failures = dict(failures or {})
    fig, axes = plt.subplots(1, len(metrics), figsize=(3.4 * len(metrics), 3.9), squeeze=False)
    for ax, metric in zip(axes[0], metrics, strict=True):
        rows = [r for r in summary if r["metric"] == metric]
        values = {"/".join(str(r[c]) for c in by): r for r in rows if r["n"] > 0}
        labels = list(dict.fromkeys([*("/".join(str(r[c]) for c in by) for r in rows), *failures]))
        for i, label in enumerate(labels):
            _bar(ax, i, values.get(label), failures.get(label))
        ticks = [f"{label} {FAILED_MARK}" if label in failures else label for label in labels]
        ax.set_xticks(range(len(labels)), ticks, rotation=60, ha="right", fontsize=7)
        ax.set_xlim(-0.6, len(labels) - 0.4)
        unit = rows[0]["unit"] if rows else ""
        ax.set_title(f"{metric}" + (f" ({unit})" if unit else ""), fontsize=9)
        ax.grid(axis="y", alpha=0.3)
        ax.ticklabel_format(axis="y", useOffset=False)
    if failures:
        note = f"grey hatched, {FAILED_MARK}: episodes that diverged, errored or hit a safety limit"
        fig.text(0.5, 0.01, note + "; their values are not results", ha="center", fontsize=7)
    fig.tight_layout(rect=(0, 0.04 if failures else 0, 1, 1))
    return fig


def _bar(ax, i: int, row: dict | None, failure: str | None) -> None:
    """One condition's bar (with its interval), greyed and labelled if episodes failed in it."""
    mean = row["mean"] if row is not None else math.nan
    if row is not None and math.isfinite(mean):
        lo = row["mean_lo"] if math.isfinite(row["mean_lo"]) else mean
        hi = row["mean_hi"] if math.isfinite(row["mean_hi"]) else mean
        style = FAILED_STYLE if failure else {"color": "C0"}
        ax.bar([i], [mean], yerr=[[mean - lo], [hi - mean]], capsize=3, **style)
    if failure:
        ax.text(
            i, 0.03, f"{FAILED_MARK} {failure}", transform=ax.get_xaxis_transform(), rotation=90,
            ha="center", va="bottom", fontsize=7, color="0.1",
            bbox={"fc": "w", "ec": "none", "alpha": 0.8, "pad": 1},
        )  # fmt: skip
