"""Cross-play matrix: entries are the per-(robot, human) means of the records, held-out humans
are the zoo's test split, the suite runs end to end on a slice and writes matrix and heatmap."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from hri_games.agents.zoo import HUMAN_ZOO, SPLITS
from hri_games.benchmarks.crossplay import METRICS, crossplay_markdown, crossplay_matrix, heatmap
from hri_games.benchmarks.outputs import write_outputs
from hri_games.benchmarks.runner import run_suite
from hri_games.benchmarks.spec import load_suite


def _records():
    rng = np.random.default_rng(0)
    records = []
    for robot in ("stiff", "learned"):
        for human in ("corrective_300", "passive", "corrective_1000"):
            for seed in range(4):
                records.append({"cell_id": f"{robot}-{human}-{seed}", "robot": robot,
                                "human": human, "seed": seed,
                                "coordination_cost": float(rng.gamma(2.0))})  # fmt: skip
    return records


def test_matrix_entries_are_the_means_and_held_out_is_the_test_split():
    records = _records()
    m = crossplay_matrix(records, METRICS[0])
    assert m["held_out"] == ["corrective_1000"]
    for (robot, human), row in m["cells"].items():
        values = [r["coordination_cost"] for r in records if (r["robot"], r["human"]) ==
                  (robot, human)]  # fmt: skip
        assert row["mean"] == np.mean(values) and row["mean_lo"] <= row["mean"] <= row["mean_hi"]
    train = [r["coordination_cost"] for r in records if r["robot"] == "stiff"
             and r["human"] != "corrective_1000"]  # fmt: skip
    assert m["pooled"][("stiff", "not held out")]["mean"] == np.mean(train)
    text = crossplay_markdown(records)
    assert "corrective_1000 †" in text and "held-out humans" in text


def test_suite_humans_are_the_zoos(tmp_path):
    suite = load_suite("crossplay")
    for cell in suite.cells:
        if cell.human in HUMAN_ZOO:
            name, kwargs = HUMAN_ZOO[cell.human]
            assert (cell.human_name, cell.human_kwargs) == (name, kwargs)
    assert {c.human for c in suite.cells} == {*SPLITS["all"], "ppo_human", "ppo_cotrained"}


def test_crossplay_slice_writes_matrix_and_heatmap(tmp_path):
    suite = load_suite("crossplay").with_seeds([0, 1]).filter(
        robots=["stiff", "compliant"], humans=["corrective_300", "corrective_1000"])  # fmt: skip
    result = run_suite(suite, tmp_path, progress=False)
    _, files = write_outputs(tmp_path, result.records, command="test", report="crossplay")
    text = files["crossplay.md"].read_text()
    row = next(line for line in text.splitlines() if line.startswith("| stiff |"))
    costs = [r["coordination_cost"] for r in result.records
             if (r["robot"], r["human"]) == ("stiff", "corrective_300")]  # fmt: skip
    assert row.split("|")[2].strip().startswith(f"{np.mean(costs):.3g} [")
    assert files["crossplay_coordination_cost.png"].stat().st_size > 0
    assert heatmap(result.records, tmp_path / "again.png").is_file()


def _records_with_failures():
    """stiff x corrective_1000: 3 seeds, 2 diverged, the one left the lowest cost (probe4);
    compliant x corrective_1000: every seed hit a safety stop."""
    records = []
    for robot in ("stiff", "compliant"):
        for human in ("corrective_300", "corrective_1000"):
            for seed in range(3):
                bad = human == "corrective_1000" and (robot == "compliant" or seed > 0)
                records.append({"cell_id": f"{robot}-{human}-{seed}", "robot": robot,
                                "human": human, "seed": seed, "status": "ok",
                                "diverged": int(bad and robot == "stiff"),
                                "terminated": int(bad and robot == "compliant"),
                                "coordination_cost": 1.0 if human == "corrective_1000"
                                else 3.0 + seed + 3.0 * (robot == "compliant")})  # fmt: skip
    return records


def _row(text: str, robot: str) -> list[str]:
    line = next(line for line in text.splitlines() if line.startswith(f"| {robot} |"))
    return [cell.strip() for cell in line.split("|")[2:-1]]


def test_markdown_marks_failed_seeds_and_never_shows_them_as_results():
    text = crossplay_markdown(_records_with_failures())
    # columns: corrective_300, corrective_1000 †, not held out, held-out humans
    stiff, compliant = _row(text, "stiff"), _row(text, "compliant")
    assert stiff[1] == "1 (n=1) ✗2"  # the one ok seed's cost, 2 seeds failed
    assert stiff[3] == "1 (n=1) ✗2"  # the held-out pool folds in the same one seed, marked
    assert compliant[1] == "✗ 3 failed" and compliant[3] == "✗ 3 failed"
    assert "✗" not in stiff[0] + stiff[2] + compliant[0] + compliant[2]
    assert "✗k: k seeds ended in an error, a divergence or a safety stop" in text


def test_markdown_without_failures_is_unchanged_by_the_failure_marks():
    text = crossplay_markdown(_records())
    assert "✗" not in text


def test_heatmap_greys_failed_cells_out_of_the_colour_scale(tmp_path, monkeypatch):
    from hri_games.benchmarks import plots

    figures = []
    saved = plots.save_figure
    monkeypatch.setattr(plots, "save_figure", lambda fig, path, dpi=110: (
        figures.append(fig), saved(fig, path, dpi))[1])  # fmt: skip
    assert heatmap(_records_with_failures(), tmp_path / "h.png").is_file()
    (ax, _colorbar) = figures[0].axes
    values = ax.images[0].get_array()
    # rows stiff, compliant; columns corrective_300, corrective_1000: only column 0 is a result
    assert np.ma.getmaskarray(values).tolist() == [[False, True], [False, True]]
    assert values[0, 0] == np.mean([3.0, 4.0, 5.0])
    norm = ax.images[0].norm  # the failed cells' cost 1 sets no end of the colour scale
    assert (norm.vmin, norm.vmax) == (4.0, 7.0)
    texts = [t.get_text() for t in ax.texts]
    assert "1 (n=1)\n✗ diverged 2/3" in texts and "✗ safety stop 3/3" in texts
    hatched = [p.get_xy() for p in ax.patches if p.get_hatch()]
    assert sorted(hatched) == [(0.5, -0.5), (0.5, 0.5)]  # the two corrective_1000 cells


def _heatmap_figure(records, tmp_path, monkeypatch):
    """The figure heatmap() would save, drawn on its canvas (so the extents are final)."""
    from hri_games.benchmarks import plots

    figures = []
    monkeypatch.setattr(plots, "save_figure", lambda fig, path, dpi=110: figures.append(fig))
    heatmap(records, tmp_path / "h.png")
    figures[0].canvas.draw()
    return figures[0]


def _inside(fig, artist) -> bool:
    box = artist.get_window_extent()
    return fig.bbox.contains(box.x0, box.y0) and fig.bbox.contains(box.x1, box.y1)


def test_heatmap_labels_fit_and_the_title_promises_intervals_only_where_cells_show_them(
    tmp_path, monkeypatch
):
    one_seed = [r for r in _records() if r["seed"] == 0]
    for records, promise in (
        (one_seed, "mean over seeds (one seed per cell: no interval)"),
        (_records(), "mean [95% bootstrap interval]"),  # 4 seeds a cell: every cell has one
        (_records_with_failures(), "mean [95% bootstrap interval where a cell has several seeds]"),
    ):
        fig = _heatmap_figure(records, tmp_path, monkeypatch)
        ax, colorbar = fig.axes
        title = ax.title.get_text()
        assert title.splitlines()[1] == promise, title
        intervals = [t.get_text() for t in ax.texts if "[" in t.get_text()]
        assert bool(intervals) == ("95%" in title)
        assert "(mean over seeds)" in colorbar.yaxis.label.get_text()
        labels = [ax.title, colorbar.yaxis.label, *ax.get_xticklabels(), *ax.get_yticklabels()]
        assert [label.get_text() for label in labels if not _inside(fig, label)] == []
        plt.close(fig)
