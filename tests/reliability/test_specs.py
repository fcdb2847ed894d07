"""Fault 10 and the CLI's edge: specs are validated before anything runs."""

from __future__ import annotations

import copy

import pytest

from hri_games.benchmarks.cli import main as cli
from hri_games.benchmarks.executors import SerialExecutor
from hri_games.benchmarks.runner import run_suite
from hri_games.benchmarks.spec import MAX_CELLS, SpecError, load_suite, parse_spec

from .conftest import TINY_SPEC


class _Counting(SerialExecutor):
    def __init__(self):
        self.items = 0

    def map_unordered(self, fn, items):
        for item in items:
            self.items += 1
            yield fn(item)


def _with_env(env):
    spec = copy.deepcopy(TINY_SPEC)
    spec["cells"][0]["env"] = env
    spec["cells"].append({**spec["cells"][0], "env": {}})  # good cells listed too
    return parse_spec(spec)


@pytest.mark.parametrize(
    ("env", "message"),
    [
        ({"force_noise_std": "high"}, "force_noise_std must be a number"),
        ({"physics_dt": 0.003}, "control_dt must be a positive integer multiple of physics_dt"),
        ({"colour": "red"}, "unknown keyword argument"),
    ],
    ids=["type", "dt-ratio", "unknown"],
)
def test_bad_env_kwargs_fail_before_any_cell_runs(tmp_path, env, message):
    counter = _Counting()
    with pytest.raises(SpecError, match=message):
        run_suite(_with_env(env), tmp_path / "run", executor=counter, progress=False)
    assert counter.items == 0 and not (tmp_path / "run").exists()


def test_toml_syntax_errors_name_the_file_and_the_line(tmp_path):
    spec = tmp_path / "broken.toml"
    spec.write_text('name = "x"\nseeds = [0]\n[[cells]]\nscenario = "case1\n')
    with pytest.raises(SpecError, match=r"broken\.toml:4:\d+: TOML syntax error"):
        load_suite(spec)


def test_a_spec_directory_is_named_as_such(tmp_path, capsys):
    (tmp_path / "a.toml").write_text('name = "a"')
    assert cli(["bench", "--spec", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "is a directory, not a TOML file; the TOML files in it: ['a.toml']" in (
        capsys.readouterr().err
    )


def test_the_cell_count_is_capped_before_expansion_and_the_cap_can_be_raised(monkeypatch):
    from hri_games.benchmarks import spec_blocks

    spec = copy.deepcopy(TINY_SPEC)
    spec["cells"][0]["grid"] = {"human.stiffness": [100.0 + i for i in range(MAX_CELLS)]}
    with monkeypatch.context() as patch:  # refused from the lists' lengths, nothing expanded
        patch.setattr(spec_blocks, "expand_block", lambda *a: pytest.fail("expanded"))
        with pytest.raises(SpecError, match=rf"more than {MAX_CELLS} cells .*--max-cells"):
            parse_spec(spec)
    small = copy.deepcopy(TINY_SPEC)
    small["cells"][0]["grid"] = {"human.stiffness": [100.0, 200.0]}
    with pytest.raises(SpecError, match="more than 4 cells"):
        parse_spec(small, max_cells=4)
    assert len(parse_spec(small, max_cells=8).cells) == 8


def test_workers_zero_is_refused(tmp_path, capsys):
    assert cli(["bench", "--suite", "smoke", "--workers", "0", "--out", str(tmp_path)]) == 2
    assert "--workers must be a positive integer, got 0" in capsys.readouterr().err
