"""Cross-play matrix: entries are the per-(robot, human) means of the records, held-out humans
are the zoo's test split, the suite runs end to end on a slice and writes matrix and heatmap."""

from __future__ import annotations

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
