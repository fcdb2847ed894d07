"""Figures (PNG, matplotlib's Agg backend): the paper's Figs. 2-3, the robustness map, bars.

- :func:`figure_case` -- Fig. 2 (case 1: position and stiffness per axis) and Fig. 3 (case 2:
  position, interaction force and stiffness per axis), X in the upper row and Y in the lower, as
  in the paper; every robot given is overlaid ("proposed" against "impedance control").
- :func:`robustness_map` -- a heatmap of a metric over two swept kwargs (noise level x human
  stiffness), one panel per robot and value of a third (force level).
- :func:`metric_bars` -- bar charts of metrics with their 95% intervals.

Failed episodes (diverged, errored or safety-stopped: :mod:`.outcomes`) are never drawn as
results: their curves carry the outcome in the legend, their bars are grey and hatched with the
outcome written on them (``FAILED_STYLE``; with no value left, a placeholder bar the height of
the axes, out of the value scale), their map cells carry a ✗. A stiffness excursion far outside
the other curves (the literal law's spike to the top of ``STIFFNESS_RANGE``) is clipped, so the
others stay readable, and annotated with its extreme value and time. Axes show absolute values
(no offset such as "+3e2"). A bar panel whose results are all exactly 0 (human effort in case 1,
where no human acts) says so in words instead of a scale around 0. The case figures' force
column draws the true human force ``f`` over the measured one in grey (``f_measured``, with
the env's sensor noise: Fig. 3's noise on Y), and their one legend sits below the panels, where it
hides no curve.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only; never a window
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle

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
FORCE_TITLE = "human force (N): true f, measured in grey"
# the measured force, drawn under the true one
MEASURED_STYLE: dict[str, Any] = {"color": "0.55", "lw": 0.5, "alpha": 0.5}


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
    columns = ["position (m)", *([FORCE_TITLE] if force else []), "stiffness (N/m)"]
    fig, axes = plt.subplots(
        2, len(columns), figsize=(4.2 * len(columns), 6.2), squeeze=False, layout="constrained"
    )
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
        for n, (label, ts) in enumerate(series.items()):
            colour = f"C{n % 10}"
            ax.plot(ts.t, ts.x[:, row], lw=1.2, color=colour, label=names[label])
            if force:  # what the robot's sensor reads (with the env's noise) under the true f
                axes[row, 1].plot(ts.t, ts.f_measured[:, row], **MEASURED_STYLE)
                axes[row, 1].plot(ts.t, ts.f[:, row], lw=1, color=colour)
            axes[row, -1].plot(ts.t, ts.stiffness[:, row], lw=1.2, color=colour)
        curves = {k: (ts.t, ts.stiffness[:, row]) for k, ts in series.items()}
        _clip_excursions(axes[row, -1], curves, unit="N/m")
        for col, name in enumerate(columns):
            axes[row, col].set_title(f"{name}, {axis_name} axis", fontsize=9)
            axes[row, col].set_xlabel("t (s)")
            axes[row, col].grid(alpha=0.3)
            axes[row, col].ticklabel_format(axis="y", useOffset=False)
    # One legend for every panel (a robot has one colour throughout), outside the axes: inside
    # one it covered x_h or a stiffness curve.
    handles, labels = axes[0, 0].get_legend_handles_labels()
    if force:
        handles.append(Line2D([], [], **{**MEASURED_STYLE, "lw": 1.5}))
        labels.append("measured force (sensor noise), all robots")
    ncol = len(labels) if len(labels) <= 4 else math.ceil(len(labels) / 2)
    fig.legend(handles, labels, loc="outside lower center", ncol=ncol, fontsize=8)
    fig.suptitle(title, fontsize=10)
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
        unit = rows[0]["unit"] if rows else ""
        if _all_zero([values[k] for k in labels if k in values and k not in failures]):
            _mark_all_zero(ax, unit, others=any(k in failures for k in labels))
        ticks = [f"{label} {FAILED_MARK}" if label in failures else label for label in labels]
        ax.set_xticks(range(len(labels)), ticks, rotation=60, ha="right", fontsize=7)
        ax.set_xlim(-0.6, len(labels) - 0.4)
        ax.set_title(f"{metric}" + (f" ({unit})" if unit else ""), fontsize=9)
        ax.grid(axis="y", alpha=0.3)
        ax.ticklabel_format(axis="y", useOffset=False)
    if failures:
        note = f"grey hatched, {FAILED_MARK}: episodes that diverged, errored or hit a safety limit"
        note += "; their values are not results (a full-height bar: no value left)"
        fig.text(0.5, 0.01, note, ha="center", fontsize=7)
    fig.tight_layout(rect=(0, 0.04 if failures else 0, 1, 1))
    return fig


def _all_zero(rows: Sequence[dict]) -> bool:
    """Whether some result is drawn and every one is exactly 0 (its interval too)."""
    bounds = [r[k] for r in rows for k in ("mean_lo", "mean_hi") if not math.isnan(r[k])]
    return bool(rows) and all(r["mean"] == 0 for r in rows) and all(b == 0 for b in bounds)


def _mark_all_zero(ax, unit: str, *, others: bool) -> None:
    """An all-zero panel: a scale around 0 says nothing, so keep only the 0 tick and write the
    value on it (the panel stays, so the figure's layout does not depend on the data)."""
    ax.set_ylim(-0.05, 1.0)
    ax.set_yticks([0.0])
    text = "0" + (f" {unit}" if unit else "") + " for every entry"
    text += f" without {FAILED_MARK}" if others else ""  # failed entries are no results
    box = {"fc": "w", "ec": "none", "alpha": 0.8, "pad": 1}
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", fontsize=9,
            color="0.2", bbox=box)  # fmt: skip


def _bar(ax, i: int, row: dict | None, failure: str | None) -> None:
    """One condition's bar (with its interval), greyed and labelled if episodes failed in it;
    a failed condition with no value left gets a grey hatched placeholder the height of the
    axes, drawn in axes coordinates so it sets no end of the value scale."""
    mean = row["mean"] if row is not None else math.nan
    if row is not None and math.isfinite(mean):
        lo = row["mean_lo"] if math.isfinite(row["mean_lo"]) else mean
        hi = row["mean_hi"] if math.isfinite(row["mean_hi"]) else mean
        style = FAILED_STYLE if failure else {"color": "C0"}
        ax.bar([i], [mean], yerr=[[mean - lo], [hi - mean]], capsize=3, **style)
    elif failure:
        ax.add_patch(Rectangle((i - 0.4, 0.0), 0.8, 1.0, transform=ax.get_xaxis_transform(),
                               facecolor=FAILED_STYLE["color"], hatch=FAILED_STYLE["hatch"],
                               edgecolor=FAILED_STYLE["edgecolor"]))  # fmt: skip
    if failure:
        ax.text(
            i, 0.03, f"{FAILED_MARK} {failure}", transform=ax.get_xaxis_transform(), rotation=90,
            ha="center", va="bottom", fontsize=7, color="0.1",
            bbox={"fc": "w", "ec": "none", "alpha": 0.8, "pad": 1},
        )  # fmt: skip
