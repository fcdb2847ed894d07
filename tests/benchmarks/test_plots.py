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
    assert sorted(bars) == [0, 1, 2]
    assert bars[0].get_hatch() is None and bars[0].get_facecolor() == to_rgba("C0")
    for failed in (1, 2):  # with a value (kuka/lit) or without one (kuka/rob): grey, hatched
        assert bars[failed].get_hatch() == "//" and bars[failed].get_facecolor() == to_rgba("0.8")
    # the cell without a value is a placeholder the height of the axes, out of the value scale
    fig.canvas.draw()
    box, frame = bars[2].get_window_extent(), ax.get_window_extent()
    assert (box.y0, box.y1) == (frame.y0, frame.y1)
    assert ax.get_ylim()[1] < 40.0  # set by the bars 31 + 1 high, not by the placeholder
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
    (legend,) = fig.legends  # one legend for the figure (a robot has one colour throughout)
    texts = [t.get_text() for t in legend.get_texts()]
    assert texts[-3:-1] == ["literal ✗ diverged", "stabilised"]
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


def test_an_all_zero_panel_says_so_and_keeps_its_place():
    zero = [{**_row(label, 0.0), "mean_lo": 0.0, "mean_hi": 0.0} for label in ("point/a", "kuka/a")]
    tracking = [{**_row(label, 2.0), "metric": "tracking_rms", "unit": "m"}
                for label in ("point/a", "kuka/a")]  # fmt: skip
    fig = bars_figure(zero + tracking, metrics=["human_effort", "tracking_rms"],
                      by=["backend", "robot"])  # fmt: skip
    effort, track = fig.axes
    assert [t.get_text() for t in effort.texts] == ["0 N s for every entry"]
    assert list(effort.get_yticks()) == [0.0]  # no scale of +-0.04 around nothing
    assert not track.texts and len(track.get_yticks()) > 2  # a panel with values is unchanged
    fig.canvas.draw()
    (note,) = effort.texts
    extent = note.get_window_extent()
    assert fig.bbox.contains(extent.x0, extent.y0) and fig.bbox.contains(extent.x1, extent.y1)
    # the panel keeps its place and size: the figure's layout does not depend on the values
    assert np.isclose(effort.get_window_extent().width, track.get_window_extent().width)
    plt.close(fig)


def test_a_panel_with_one_nonzero_value_is_not_called_all_zero():
    rows = [_row("point/a", 0.0, n=1), {**_row("kuka/a", 0.0), "mean_hi": 0.2}]
    rows[0].update(mean_lo=np.nan, mean_hi=np.nan)
    fig = bars_figure(rows, metrics=["human_effort"], by=["backend", "robot"])
    assert not fig.axes[0].texts
    plt.close(fig)


def _noisy_series(k0: float, seed: int) -> TimeSeries:
    """_series with a true force on X and the measured force = true + 0.5 N noise on Y."""
    ts = _series(k0)
    f = np.zeros_like(ts.x)
    f[:, 0] = 15.0 * ts.engaged
    measured = f + np.stack(
        [np.zeros(ts.t.size), np.random.default_rng(seed).normal(0, 0.5, ts.t.size)], axis=1
    )
    return TimeSeries(**{**ts.to_dict(), "dt": ts.dt, "f": f, "f_measured": measured})


def _overlaps(a, b) -> bool:
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


def test_the_case_figure_legend_hides_no_data_and_the_force_panel_says_what_it_draws():
    series = {"a": _noisy_series(300.0, 0), "b": _noisy_series(80.0, 1)}
    fig = case_figure(series, title="t", force=True)
    fig.canvas.draw()
    (legend,) = fig.legends
    assert all(ax.get_legend() is None for ax in fig.axes)
    box = legend.get_window_extent()
    assert fig.bbox.contains(box.x0, box.y0) and fig.bbox.contains(box.x1, box.y1)
    assert not any(_overlaps(box, ax.get_window_extent()) for ax in fig.axes)  # outside them all
    texts = [t.get_text() for t in legend.get_texts()]
    assert texts == ["x_d (prescribed)", "x_h (intent)", "a", "b",
                     "measured force (sensor noise), all robots"]  # fmt: skip
    force_y = fig.axes[4]  # row Y, column force
    assert "true f" in force_y.get_title() and "measured" in force_y.get_title()
    drawn = [line.get_ydata() for line in force_y.get_lines()]
    for ts in series.values():  # both are drawn: the true force (0 on Y) and the noisy reading
        assert any(np.array_equal(y, ts.f[:, 1]) for y in drawn)
        assert any(np.array_equal(y, ts.f_measured[:, 1]) for y in drawn)
    lo, hi = force_y.get_ylim()
    assert lo < -1.0 and hi > 1.0  # the 0.5 N noise is on the axis, not a flat 0
    for text in [t for ax in fig.axes for t in (ax.title, ax.xaxis.label)] + [fig._suptitle]:
        extent = text.get_window_extent()
        assert fig.bbox.contains(extent.x0, extent.y0) and fig.bbox.contains(extent.x1, extent.y1)
    plt.close(fig)
