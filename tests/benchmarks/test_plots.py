"""Figures render to readable PNG files from synthetic records and series."""

from __future__ import annotations

import itertools

import numpy as np
from matplotlib.image import imread

from hri_games.benchmarks.plots import figure_case, metric_bars, robustness_map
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
