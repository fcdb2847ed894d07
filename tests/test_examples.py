"""The README's SB3 recipe (examples/sb3_ppo_robot.py) runs end to end with a tiny budget and
writes what it promises: the held-out comparison, the learning curve, logs under --out only."""

import json
import subprocess
import sys
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_sb3_recipe_runs_and_writes_its_summary_and_curve(tmp_path):
    out = tmp_path / "recipe"
    result = subprocess.run(
        [sys.executable, str(EXAMPLES / "sb3_ppo_robot.py"), "--timesteps", "1024",
         "--episodes", "2", "--evaluations", "2", "--eval-episodes", "1", "--out", str(out)],
        cwd=tmp_path, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["timesteps"] == 1024 and summary["held_out_episodes"] == 2
    # minus the coordination cost: negative, and the fixed 300 N/m robot's is reproducible
    assert summary["learned_mean_return"] < 0 and summary["fixed_300_mean_return"] < 0
    assert (out / "learning_curve.png").stat().st_size > 10_000
    assert list((out / "logs").glob("progress.csv"))
