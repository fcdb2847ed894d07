"""Figures render to readable PNG files from synthetic records and series."""

from __future__ import annotations

import itertools

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import to_rgba
from matplotlib.image import imread

from hri_games.benchmarks.outputs import bar_failures
from hri_games.benchmarks.plots import (
    bars_figure,
    case_figure,
    figure_case,
    metric_bars,
    robustness_figure,
    robustness_map,
)
from hri_games.benchmarks.series import TimeSeries


def _series(k0: float) -> TimeSeries:
    t = 1e-3 * np.arange(1, 2001)
    x = np.stack([0.5 + 0.05 * np.sin(t), np.zeros_like(t)], axis=1)
    on = ((t > 0.5) & (t < 1.5)).astype(float)
    k = np.full((t.size, 2), k0)
    z = np.zeros_like(x)
    return TimeSeries(1e-3, x[0], t, x, z, x, x, on, z, z, z, k, t * 0, t * 0)


def test_figures_are_written(tmp_path):
    paths = [
        figure_case(
            {"a": _series(300.0), "b": _series(80.0)}, tmp_path / "f3.png", title="t", force=True
        ),
        figure_case({"a": _series(300.0)}, tmp_path / "f2.png", title="t", force=False),
    ]
    records = [
        {
            "robot": r,
            "env.noise": n,
            "human.k": k,
            "scenario.target": p,
            "m": n * k,
            "diverged": float(n > 0.5),
        }
        for r, n, k, p in itertools.product(
            ("lit", "rob"), (0.0, 1.0), (100, 300, 1000), ("a", "b")
        )
    ]
    paths.append(
        robustness_map(
            records,
            tmp_path / "map.png",
            metric="m",
            x="env.noise",
            y="human.k",
            panel="scenario.target",
            label="m",
        )
    )
    summary = [
        {
            "robot": "lit",
            "metric": "m",
            "unit": "N",
            "n": 3,
            "mean": 1.0,
            "mean_lo": 0.5,
            "mean_hi": 1.5,
        },
        {
            "robot": "rob",
            "metric": "m",
            "unit": "N",
            "n": 1,
            "mean": 2.0,
            "mean_lo": np.nan,
            "mean_hi": np.nan,
        },
    ]
    paths.append(metric_bars(summary, tmp_path / "bars.png", metrics=["m"], by=["robot"]))
    images = {path.name: imread(path)[..., :3] for path in paths}
    for name, image in images.items():
        assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100, name
        ink = (image < 0.9).any(axis=-1).mean()  # pixels that are not (near) white
        assert 0.01 < ink < 0.9, (name, ink)  # something drawn, not a filled canvas
    # the force panel and the second robot add content: the two case figures differ
    assert images["f3.png"].shape != images["f2.png"].shape or not np.array_equal(
        images["f3.png"], images["f2.png"]
    )
    # the map is coloured by the metric: many distinct colours, not one flat fill
    assert len(np.unique(images["map.png"].reshape(-1, 3), axis=0)) > 50
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bars.png", "f2.png", "f3.png", "map.png"]


# -- failed cells, clipped excursions, absolute axes (what a reader of the figures sees) --------
def _row(label: str, mean: float, n: int = 3) -> dict:
    backend, robot = label.split("/")
    values = (mean, mean - 1.0, mean + 1.0) if n else (np.nan,) * 3
    row = {"backend": backend, "robot": robot, "metric": "human_effort", "unit": "N s", "n": n}
    return {**row, **dict(zip(("mean", "mean_lo", "mean_hi"), values, strict=True))}


def _bars_by_position(ax) -> dict[int, object]:
    return {round(p.get_x() + p.get_width() / 2): p for p in ax.patches}


def test_bars_of_failed_cells_are_greyed_hatched_and_labelled():
    rows = [_row("point/lit", 30.0), _row("kuka/lit", 7.0), _row("kuka/rob", 0.0, n=0)]
    failures = {"kuka/lit": "diverged 3/3", "kuka/rob": "error 1/1"}
    fig = bars_figure(rows, metrics=["human_effort"], by=["backend", "robot"], failures=failures)
    (ax,) = fig.axes
    bars = _bars_by_position(ax)
    assert sorted(bars) == [0, 1]  # the cell without a value draws no bar
    assert bars[0].get_hatch() is None and bars[0].get_facecolor() == to_rgba("C0")
    assert bars[1].get_hatch() == "//" and bars[1].get_facecolor() == to_rgba("0.8")
    marks = {round(t.get_position()[0]): t.get_text() for t in ax.texts}
    assert marks == {1: "✗ diverged 3/3", 2: "✗ error 1/1"}
    ticks = [t.get_text() for t in ax.get_xticklabels()]
    assert ticks == ["point/lit", "kuka/lit ✗", "kuka/rob ✗"]
    plt.close(fig)


def test_bar_failures_come_from_the_records_outcomes():
    def rec(backend, robot, seed, **flags):
        return {"backend": backend, "robot": robot, "seed": seed, "status": "ok", **flags}

    records = [rec("kuka", "lit", s, diverged=1.0) for s in range(3)]
    records += [
        rec("kuka", "rob", 0),
        rec("kuka", "rob", 1, status="error"),
        rec("point", "lit", 0),
    ]
    records += [rec("point", "rob", 0, terminated=1.0)]
    assert bar_failures(records, ["backend", "robot"]) == {
        "kuka/lit": "diverged 3/3",
        "kuka/rob": "error 1/2",
        "point/rob": "safety stop 1/1",
    }


def _stiffness_series(k: np.ndarray) -> TimeSeries:
    ts = _series(300.0)
    return TimeSeries(**{**ts.to_dict(), "dt": ts.dt, "stiffness": k})


def test_a_stiffness_spike_is_clipped_and_annotated_and_failed_curves_say_so():
    t = 1e-3 * np.arange(1, 2001)
    spike = np.full((t.size, 2), 300.0)
    spike[(t > 1.0) & (t < 1.01), 0] = 3000.0  # the literal law's excursion on X only
    spike[t >= 1.01, 0] = 0.0
    smooth = np.stack([300.0 - 220.0 * np.clip(t - 0.5, 0, 1), np.full(t.size, 290.0)], axis=1)
    series = {"literal": _stiffness_series(spike), "stabilised": _stiffness_series(smooth)}
    fig = case_figure(series, title="t", force=True, failures={"literal": "diverged"})
    k_x, k_y = fig.axes[2], fig.axes[5]  # stiffness column, X row then Y row
    lo, hi = k_x.get_ylim()
    assert lo <= 0.0 and 300.0 <= hi < 3000.0  # every other value stays on the axis
    (note,) = k_x.texts
    assert "off scale" in note.get_text() and "literal: 3000 N/m at t = 1" in note.get_text()
    assert not k_y.texts and k_y.get_ylim()[1] >= 300.0  # nothing to clip on Y
    legend = [t.get_text() for t in k_x.get_legend().get_texts()]
    assert legend == ["literal ✗ diverged", "stabilised"]
    plt.close(fig)


def test_axes_show_absolute_values_without_an_offset():
    t = 1e-3 * np.arange(1, 2001)
    k = np.stack([300.0 + 0.04 * t, 300.0 - 0.02 * t], axis=1)  # Fig. 2: within 0.1 N/m of 300
    fig = case_figure({"a": _stiffness_series(k)}, title="t", force=False)
    fig.canvas.draw()
    assert [ax.yaxis.get_offset_text().get_text() for ax in fig.axes] == [""] * 4
    labels = [lab.get_text() for lab in fig.axes[1].get_yticklabels()]
    assert all(float(text.replace("−", "-")) > 299 for text in labels if text), labels
    plt.close(fig)


def test_the_robustness_map_marks_errored_and_stopped_cells():
    records = [
        {"robot": "lit", "noise": n, "k": k, "m": 1.0, "status": "ok", "diverged": 0.0}
        for n, k in itertools.product((0.0, 1.0), (100, 300))
    ]
    records[1]["status"] = "error"
    records[2]["terminated"] = 1.0
    fig = robustness_figure(records, metric="m", x="noise", y="k", panel=None, label="m")
    texts = sorted(t.get_text() for t in fig.axes[0].texts)
    assert texts == ["1", "1", "1 ✗", "1 ✗"]
    plt.close(fig)
