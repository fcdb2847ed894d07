"""The ``hri-games`` command line: bench on a tiny spec, errors, help, the train hand-off."""

from __future__ import annotations

import json
import os
import re
import stat
import sys

import numpy as np
import pytest

from hri_games.benchmarks.cli import main

SPEC = """
name = "clitest"
seeds = [0]
control_dt = 0.001
report = "paper"

[[cells]]
scenario = { base = "case2", label = "case2", duration = 2.5 }
backend = "point"
robot = ["stiff", "compliant"]
human = "corrective"
"""


def test_bench_on_a_spec_file_writes_everything(tmp_path, capsys):
    spec = tmp_path / "tiny.toml"
    spec.write_text(SPEC)
    out = tmp_path / "out"
    argv = ["bench", "--spec", str(spec), "--out", str(out), "--workers", "1"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    for name in (
        "records.csv",
        "records.jsonl",
        "tables.md",
        "summary.csv",
        "report.md",
        "manifest.json",
        "figures/bars_case2.png",
        "figures/fig3_case2_point.png",
    ):
        assert (out / name).is_file(), name
    assert f"writing to {out}/" in printed
    umask = os.umask(0o022)
    os.umask(umask)
    modes = {str(p): stat.S_IMODE(p.stat().st_mode) for p in out.rglob("*") if p.is_file()}
    assert set(modes.values()) == {0o666 & ~umask}, modes  # the user's umask, as open() does
    assert f"Reproduce: `hri-games bench --spec {spec} --out {out}`" in printed
    assert "| point | stiff | corrective | 1 |" in printed
    # rebuilding the tables from the folder gives the same Markdown
    before = (out / "tables.md").read_text()
    assert main(["tables", str(out), "--no-figures"]) == 0
    assert (out / "tables.md").read_text() == before
    # --resume runs nothing again (--rerun-stale too: the records are this commit's)
    assert main([*argv, "--resume", "--rerun-stale", "--quiet"]) == 0
    assert "0 cells run, 2 reused" in capsys.readouterr().out


def test_bad_filters_and_suites_are_clear_errors(capsys):
    assert main(["bench", "--suite", "smoke", "--robot", "nobody"]) == 2
    err = capsys.readouterr().err
    assert "--robot nobody: not in suite 'smoke'; its robots are ['stiff', 'compliant']" in err
    assert main(["bench", "--suite", "nope"]) == 2
    assert "unknown suite 'nope'; valid names:" in capsys.readouterr().err
    assert main(["bench", "--suite", "smoke", "--seeds", "x"]) == 2


def test_bench_help_documents_suites_and_options(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["bench", "--help"])
    assert exit_.value.code == 0
    text = capsys.readouterr().out
    for word in (
        "paper",
        "population",
        "robustness",
        "--robot",
        "--human",
        "--backend",
        "--seeds",
        "--out",
        "--workers",
        "--resume",
        "--spec",
        "./results/<suite>",
    ):
        assert word in text, word


def test_train_parses_its_flags_and_calls_train(monkeypatch, capsys):
    import hri_games.agents.training as training

    calls = []

    def fake_train(*args, **kwargs):
        calls.append((args, kwargs))
        config = {"wall_time_s": 1.23, "evaluations": {"mean_return": [-2.0, -1.5]}}
        return training.TrainResult(None, config, None, None, None)

    monkeypatch.setattr(training, "train", fake_train)
    argv = ["train", "--algo", "sac", "--timesteps", "10", "--env-kwargs", '{"scenario": "case1"}',
            "--population", '[{"weight": 1.0}]', "--no-progress-bar"]  # fmt: skip
    assert main(argv) == 0
    ((args, kwargs),) = calls
    assert args[:4] == ("sac", "hri_games/CoAssemblyRobot-v1", {"scenario": "case1"}, 10)
    assert kwargs["population"] == [{"weight": 1.0}] and kwargs["progress_bar"] is False
    assert '"last_eval_mean_return": -1.5' in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["train", "--algo", "a2c"])
    assert "invalid choice: 'a2c'" in capsys.readouterr().err


def test_train_with_the_native_vector_env_writes_a_checkpoint_like_dummy(tmp_path, capsys):
    """``--vec-env native`` trains (same-step autoreset through the SB3 adapter) and saves the
    same checkpoint format as the default ``dummy``; the saved model loads and acts."""
    from hri_games.agents.learned import load

    configs = {}
    for vec_env in ("native", "dummy"):
        out = tmp_path / vec_env
        argv = ["train", "--algo", "ppo", "--timesteps", "128", "--seed", "0", "--n-envs", "2",
                "--vec-env", vec_env, "--hyperparams",
                '{"n_steps": 64, "batch_size": 64, "n_epochs": 1}', "--out", str(out),
                "--no-progress-bar"]  # fmt: skip
        assert main(argv) == 0
        summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert summary["model"] == str(out.with_suffix(".zip"))
        configs[vec_env] = json.loads(out.with_suffix(".json").read_text())
        action, _ = load(out).predict(np.zeros(10, np.float32))
        assert np.isfinite(action).all()
    assert configs["native"].keys() == configs["dummy"].keys()
    assert configs["native"]["vec_env"] == "native" and configs["dummy"]["vec_env"] == "dummy"


def test_bench_with_worker_processes_from_the_checkout_root(tmp_path):
    """What `make bench` does: the console script with worker processes, run from the root of
    the checkout (the workers import the package from there too)."""
    import shutil
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    script = shutil.which("hri-games", path=str(Path(sys.executable).parent))
    assert script, "the hri-games console script is not installed next to this Python"
    out = tmp_path / "smoke"
    result = subprocess.run(
        [script, "bench", "--suite", "smoke", "--workers", "2", "--out", str(out), "--quiet"],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert "2 cells run, 0 reused, 0 with errors" in result.stdout
    assert (out / "records.jsonl").read_text(encoding="utf-8").count("\n") == 2


def test_version_and_python_dash_m_run_the_command_line(tmp_path, capsys):
    import subprocess
    from importlib import metadata

    version = f"hri-games {metadata.version('hri-games')}\n"
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0 and capsys.readouterr().out == version
    run = subprocess.run(
        [sys.executable, "-m", "hri_games", "--version"],
        cwd=tmp_path, capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert (run.returncode, run.stdout) == (0, version), run.stderr
    run = subprocess.run(
        [sys.executable, "-m", "hri_games", "bench", "--suite", "nope"],
        cwd=tmp_path, capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert run.returncode == 2 and "unknown suite 'nope'" in run.stderr  # same exit codes
    # the core stays below the command line: importing it (and __main__) imports no CLI
    code = (
        "import sys, hri_games, hri_games.__main__\n"
        "print(sorted(m for m in sys.modules if m.startswith(('hri_games.cli', "
        "'hri_games.benchmarks'))))"
    )
    run = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, timeout=120, check=True)  # fmt: skip
    assert run.stdout.strip() == "[]"


@pytest.mark.parametrize("command", ["bench", "tables", "demo", "train", "perf"])
def test_every_subcommand_has_its_name_and_a_description_in_its_help(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([command, "--help"])
    assert exit_.value.code == 0
    text = capsys.readouterr().out
    assert text.startswith(f"usage: hri-games {command} ")
    description = text.split("\n\n")[1]  # argparse: usage, blank line, description
    assert not description.startswith(("options:", "positional arguments:")), text
    assert len(description.split()) >= 5, description


@pytest.mark.kuka
def test_demo_prints_the_outcome_the_benchmark_gives(capsys):
    """Case 2 on kuka, seed 0: the literal law diverges (stiffness off STIFFNESS_RANGE, 28 cm
    final error), which the demo used to report as "status ok"."""
    assert main(["demo", "--backend", "kuka", "--seed", "0"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "rerun: hri-games demo --backend kuka --robot adaptive_optimal --seed 0" in lines[0]
    assert lines[1].startswith("adaptive_optimal:") and lines[1].endswith("; status diverged")
    rows = {line.split()[0]: line for line in lines[2:]}
    assert rows["adaptive_optimal"].endswith(", diverged") and rows["stiff"].endswith(", ok")


@pytest.mark.parametrize(
    "options",
    [
        [],
        ["--max-cells", "60000"],
        ["--no-timeseries"],
        ["--robot", "stiff", "compliant", "--seeds", "0-2", "--max-cells", "3", "--no-timeseries"],
    ],
)
def test_the_reproduce_command_round_trips_the_options_that_change_cells(tmp_path, options):
    """The printed command, parsed again by the CLI's parser, asks for the same run."""
    import shlex
    from pathlib import Path

    from hri_games.benchmarks.cli import _parser, _reproduce_command

    argv = ["bench", "--spec", str(tmp_path / "big spec.toml"), *options, "--workers", "2"]
    args = _parser().parse_args(argv)
    command = _reproduce_command(args, "ignored", Path(tmp_path / "out"))
    words = shlex.split(command)
    assert words[:2] == ["hri-games", "bench"]
    again = _parser().parse_args(words[1:])
    same = ("spec", "suite", "robot", "human", "backend", "scenario", "seeds", "max_cells",
            "no_timeseries")  # fmt: skip
    assert {k: getattr(again, k) for k in same} == {k: getattr(args, k) for k in same}
    assert again.out == str(tmp_path / "out")


def _exit_code(argv) -> int:
    """``main(argv)``'s exit status, whether it returns it or argparse raises SystemExit."""
    try:
        return main(argv)
    except SystemExit as exit_:
        return exit_.code


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--timesteps", "-5"], "argument --timesteps: expected a positive integer, got -5"),
        (["--n-envs", "0"], "argument --n-envs: expected a positive integer, got 0"),
        (["--eval-episodes", "0"], "argument --eval-episodes: expected a positive integer"),
        (["--eval-freq", "-1"], "argument --eval-freq: expected a non-negative integer"),
        (["--torch-threads", "0"], "argument --torch-threads: expected a positive integer"),
        (["--seed", "-1"], "argument --seed: seed must be a non-negative integer, got -1"),
        (["--termination-penalty", "-1"], "argument --termination-penalty: expected 'auto' or"),
        (["--population", "nope"], "argument --population: population must be one of"),
        (["--population", "[1"], "argument --population: not valid JSON"),
        (["--env-kwargs", "[1]"], "argument --env-kwargs: expected a JSON object"),
        (["--hyperparams", "{"], "argument --hyperparams: not valid JSON"),
        # found while setting up: the message names the flags, no traceback
        (["--env", "hri_games/Nope-v1"], "error: --env hri_games/Nope-v1: Environment `Nope"),
        (["--env", "CartPole-v1"], "--env CartPole-v1: CartPole-v1 is not a CoAssembly"),
        (["--vec-env", "native", "--population", "default"],
         "train: error: --population needs --vec-env dummy or subproc"),
        (["--env-kwargs", '{"scenario": "x"}'],
         """train: error: --env hri_games/CoAssemblyRobot-v1 --env-kwargs {"scenario": "x"}: """
         "scenario: unknown scenario 'x'"),
        (["--env-kwargs", '{"foo": 1}'], "unknown keyword argument(s) ['foo']"),
        (["--action-transform", '{"name": "log"}'], "train: error: --action-transform {'name'"),
        (["--action-transform", '{"name": "log_stiffness"}'], "no key 'low'"),
        (["--env", "hri_games/CoAssemblyHuman-v1", "--action-transform",
          '{"name": "log_stiffness", "low": 10, "high": 3000}'],
         "--action-transform needs the robot's stiffness action mode"),
    ],
)  # fmt: skip
def test_bad_train_arguments_are_usage_errors_naming_the_flag(flags, message, monkeypatch, capsys):
    import hri_games.agents.training as training

    monkeypatch.setattr(training, "train", lambda *a, **k: pytest.fail("train was called"))
    assert _exit_code(["train", "--algo", "ppo", "--no-progress-bar", *flags]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err, err
    assert err.startswith(("usage: hri-games train ", "hri-games train: error: ")), err


def test_train_keeps_the_traceback_of_an_error_inside_training(monkeypatch):
    """Only the set-up's input errors become usage errors: a bug in training stays a bug."""
    import hri_games.agents.training as training

    def broken_train(*args, **kwargs):
        raise ValueError("a bug inside training")

    monkeypatch.setattr(training, "train", broken_train)
    with pytest.raises(ValueError, match="a bug inside training"):
        main(["train", "--algo", "ppo", "--timesteps", "8", "--no-progress-bar"])


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--seed", "-3"], "argument --seed: seed must be a non-negative integer, got -3"),
        (["--seed", "x"], "argument --seed: seed must be an integer, got 'x'"),
        (["--robot", "ppo"], "argument --robot: invalid choice: 'ppo' (choose from "
                             "'adaptive_optimal', 'adaptive_robust')"),
        (["--robot", "stiff"], "argument --robot: invalid choice: 'stiff'"),
    ],
)  # fmt: skip
def test_bad_demo_arguments_are_usage_errors_before_the_banner(flags, message, capsys):
    assert _exit_code(["demo", *flags]) == 2
    printed = capsys.readouterr()
    assert message in printed.err and printed.out == "", printed


def test_the_demo_robots_are_the_paper_suites_adaptive_ones(capsys):
    """What ``--robot`` accepts is what the demo can compare with its fixed 300 N/m robot."""
    from hri_games.benchmarks.cli import DEMO_ROBOTS
    from hri_games.benchmarks.spec import load_suite

    case2 = load_suite("paper").filter(scenarios=["case2"])
    assert set(DEMO_ROBOTS) == {c.robot for c in case2.cells} - {"stiff"}
    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    assert "--robot {adaptive_optimal,adaptive_robust}" in capsys.readouterr().out


def test_rerun_stale_without_resume_is_refused(tmp_path, capsys):
    argv = ["bench", "--suite", "smoke", "--rerun-stale", "--out", str(tmp_path / "out")]
    assert _exit_code(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: hri-games bench ")
    assert "error: --rerun-stale acts only with --resume" in err
    assert not (tmp_path / "out").exists()


def test_the_top_level_help_lists_every_command_in_plain_text(capsys):
    from hri_games.benchmarks.cli import _parser

    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    text = capsys.readouterr().out
    assert "``" not in text
    words = set(re.findall(r"[\w-]+", text.split("\n\n")[1]))  # the description
    (subparsers,) = (a for a in _parser()._actions if a.dest == "command")
    assert set(subparsers.choices) <= words, (sorted(subparsers.choices), words)


def test_one_cell_is_one_cell_in_the_bench_output(tmp_path, capsys):
    spec = tmp_path / "tiny.toml"
    spec.write_text(SPEC)
    argv = ["bench", "--spec", str(spec), "--robot", "stiff", "--out", str(tmp_path / "out"),
            "--workers", "1", "--quiet", "--no-figures"]  # fmt: skip
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "suite 'clitest', 1 cell, seeds [0]" in out
    assert "1 cell run, 0 reused, 0 with errors" in out
