"""The README's SB3 recipe (examples/sb3_ppo_robot.py) runs end to end with a tiny budget and
writes what it promises: the held-out comparison, the learning curve, logs under --out only.
The examples refuse bad arguments as usage errors naming the flag, and show their defaults."""

import importlib.util
import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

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


def _example(name: str):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    ("name", "flags", "message"),
    [
        ("sb3_ppo_robot", ["--timesteps", "-5"], "argument --timesteps: expected an integer >= 1"),
        ("sb3_ppo_robot", ["--timesteps", "0"], "argument --timesteps: expected an integer >= 1"),
        ("sb3_ppo_robot", ["--episodes", "1"], "argument --episodes: expected an integer >= 2"),
        ("sb3_ppo_robot", ["--evaluations", "0"], "argument --evaluations: expected an integer"),
        ("sb3_ppo_robot", ["--eval-episodes", "0"], "argument --eval-episodes: expected an"),
        ("sb3_ppo_robot", ["--seed", "-1"], "argument --seed: expected an integer >= 0"),
        ("held_out_checkpoints", ["--episodes", "0"], "argument --episodes: expected a positive"),
        ("held_out_checkpoints", ["--episodes", "-1"], "argument --episodes: expected a positive"),
    ],
)
def test_examples_refuse_bad_arguments_naming_the_flag(name, flags, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        _example(name).main([*flags, "--out", str(tmp_path / "out")] if "sb3" in name else flags)
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("name", "defaults"),
    [
        ("sb3_ppo_robot", ["(default: 100000)", "(default: 20)", "(default: results/recipe)"]),
        ("held_out_checkpoints", ["(default: 20)"]),
    ],
)
def test_example_help_shows_the_defaults(name, defaults, capsys):
    with pytest.raises(SystemExit) as exit_:
        _example(name).main(["--help"])
    assert exit_.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    for default in defaults:
        assert default in text, default


def test_held_out_table_cells_show_a_spread_only_from_two_episodes():
    """One episode: the mean alone (no NaN, no numpy warning); two or more: mean ± SEM."""
    module = _example("held_out_checkpoints")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert module.mean_and_sem(np.array([2.5])) == "2.5"
        assert module.mean_and_sem(np.array([1.0, 3.0])) == "2 ± 1"  # SEM = sqrt(2) / sqrt(2)
        line = module.row("x", [np.array([1.0]), np.array([3.0])], [0.5, 0.5], 0, 2)
    assert line == "| `x` | 1 | 3 | 2 | 0 / 2 |"
