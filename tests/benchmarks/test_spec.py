"""Suite specs: expansion into cells, seeds, and clear errors for bad specs."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from hri_games.benchmarks.spec import (
    Cell,
    SpecError,
    list_suites,
    load_suite,
    parse_seeds,
    parse_spec,
)
from hri_games.scenarios import CASE2


def spec(**changes):
    base = {
        "name": "t",
        "seeds": [0, 1],
        "cells": [
            {
                "scenario": "case2",
                "backend": "point",
                "robot": ["stiff", "compliant"],
                "human": "corrective",
            }
        ],
    }
    base.update(changes)
    return base


def block(**changes):
    b = dict(spec()["cells"][0])
    b.update(changes)
    return spec(cells=[b])


def test_grid_is_the_product_of_its_lists():
    suite = parse_spec(
        block(
            scenario=["case1", "case2"],
            grid={"env.force_noise_std": [0.0, 0.1, 0.3], "human.stiffness": [100.0, 300.0]},
            human="corrective",
        )
    )
    assert len(suite.cells) == 2 * 2 * 3 * 2 * 2  # scenarios x robots x noise x K_h x seeds
    cell = suite.cells[0]
    assert cell.swept_values() == {"env.force_noise_std": 0.0, "human.stiffness": 100.0}
    assert len({c.cell_id for c in suite.cells}) == len(suite.cells)


def test_sub_seeds_come_from_seed_sequence_spawn():
    cell = parse_spec(spec()).cells[1]
    children = np.random.SeedSequence(cell.seed).spawn(3)
    expected = [int(c.generate_state(1, dtype=np.uint32)[0]) for c in children]
    assert list(cell.sub_seeds().values()) == expected
    assert len(set(expected)) == 3


def test_cell_id_ignores_suite_name_and_kwarg_order():
    a = parse_spec(block(env={"force_noise_std": 0.1, "game": "coordination"})).cells[0]
    b = parse_spec({**block(env={"game": "coordination", "force_noise_std": 0.1}), "name": "u"})
    assert a.cell_id == b.cells[0].cell_id
    assert a.cell_id != parse_spec(block(env={"force_noise_std": 0.2})).cells[0].cell_id


def test_scenario_changes_build_the_changed_scenario():
    entry = {"base": "case2", "label": "far", "intervention.target": [0.7, 0.0], "duration": 9}
    cell = parse_spec(block(scenario=entry)).cells[0]
    scenario = cell.build_scenario()
    assert cell.scenario == "far"
    assert scenario.intervention.target == (0.7, 0.0) and scenario.duration == 9
    assert scenario.intervention.release == CASE2.intervention.release


def test_robot_entries_with_kwargs_get_labels():
    cells = parse_spec(block(robot={"name": "fixed_impedance", "stiffness": 500.0})).cells
    assert cells[0].robot == "fixed_impedance(stiffness=500.0)"
    assert cells[0].robot_kwargs == {"stiffness": 500.0}


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (
            block(robot=["stiff", "no_such_robot"]),
            r"unknown robot 'no_such_robot'; valid names: \[.*'stiff'",
        ),
        (block(human="nobody"), r"unknown human 'nobody'; valid names: \[.*'corrective'"),
        (block(scenario="case9"), r"unknown scenario 'case9'; valid names: \['case1', 'case2'\]"),
        (block(backend="mujoco"), r"backend \['mujoco'\]; valid names: \['point', 'kuka'\]"),
        (spec(seeds=[]), r"lists no seeds"),
        ({k: v for k, v in spec().items() if k != "seeds"}, r"lists no seeds"),
        (spec(seeds=[0, -1]), r"non-negative integers"),
        (spec(seeds=[0, True, 2.0, None, "3"]), r"seeds must be .* got \[True, 2\.0, None, '3'\]"),
        (spec(colour="red"), r"unknown key\(s\) \['colour'\]; valid keys"),
        (spec(timeseries="false"), r"timeseries must be true or false, got 'false'"),
        (block(env={"backend": "kuka"}), r"runner sets from the cell"),
        (block(grid={"physics.dt": [1]}), r"grid key 'physics.dt'"),
        (block(scenario={"base": "case1", "intervention.target": [0.6, 0]}), r"no intervention"),
        (block(robot={"name": "stiff", "label": "a"}), None),
    ],
)
def test_bad_specs_raise_clear_errors(data, message):
    if message is None:  # a control: this one is fine
        parse_spec(data)
        return
    with pytest.raises(SpecError, match=message):
        parse_spec(data)


@pytest.mark.parametrize("max_cells", [0, -1, True, 1.5, "10", None])
def test_max_cells_must_be_a_positive_integer(max_cells):
    with pytest.raises(SpecError, match="max_cells must be a positive integer, got"):
        parse_spec(spec(), max_cells=max_cells)
    assert parse_spec(spec(), max_cells=100.0).cells == parse_spec(spec()).cells  # a count


def test_built_in_suites_parse_or_name_missing_agents():
    suites = list_suites()
    assert {"paper", "population", "robustness"} <= set(suites)
    smoke = load_suite("smoke")
    assert all(isinstance(c, Cell) for c in smoke.cells)
    with pytest.raises(SpecError, match=r"unknown suite 'nope'; valid names: \[.*'paper'"):
        load_suite("nope")


def test_filters_and_seed_lists():
    suite = parse_spec(spec())
    assert {c.robot for c in suite.filter(robots=["stiff"]).cells} == {"stiff"}
    with pytest.raises(SpecError, match=r"--robot lq: not in suite 't'; its robots are"):
        suite.filter(robots=["lq"])
    assert sorted({c.seed for c in suite.with_seeds([3, 4, 5]).cells}) == [3, 4, 5]
    assert len(suite.with_seeds([7]).cells) == 2
    assert parse_seeds("0-2,5") == [0, 1, 2, 5]
    with pytest.raises(SpecError, match="lists no seeds"):
        parse_seeds("")
    with pytest.raises(SpecError, match="cannot read"):
        parse_seeds("a-b")


def test_a_block_may_list_its_own_seeds():
    data = spec()
    data["cells"] = [dict(data["cells"][0], seeds=[5]), dict(data["cells"][0], scenario="case1")]
    suite = parse_spec(data)
    assert sorted({c.seed for c in suite.cells if c.scenario == "case2"}) == [5]
    assert sorted({c.seed for c in suite.cells if c.scenario == "case1"}) == [0, 1]
    assert suite.seeds == (0, 1, 5)
    with pytest.raises(SpecError, match="block 0 lists no seeds"):
        parse_spec({**data, "cells": [dict(data["cells"][0], seeds=[])]})


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        (  # probe2: the grid replaced the entry's 500 N/m and kept its label "k500"
            {"robot": {"name": "fixed_impedance", "label": "k500", "stiffness": 500.0},
             "grid": {"robot.stiffness": [100.0, 200.0]}},
            r"grid key 'robot.stiffness' clashes with 'stiffness' set by robot 'k500'",
        ),
        (
            {"robot": "fixed_impedance", "robot_args": {"stiffness": 500.0},
             "grid": {"robot.stiffness": [100.0]}},
            r"grid key 'robot.stiffness' clashes with 'stiffness' set in robot_args",
        ),
        (
            {"human_args": {"stiffness": 300.0}, "grid": {"human.stiffness": [100.0]}},
            r"grid key 'human.stiffness' clashes with 'stiffness' set in human_args",
        ),
        (
            {"env": {"force_noise_std": 0.1}, "grid": {"env.force_noise_std": [0.0, 0.3]}},
            r"grid key 'env.force_noise_std' clashes with 'force_noise_std' set in env",
        ),
        (
            {"scenario": {"base": "case2", "label": "far", "intervention.target": [0.7, 0.0]},
             "grid": {"scenario.intervention.target": [[0.6, 0.0]]}},
            r"grid key 'scenario.intervention.target' clashes with 'intervention.target' set "
            r"by scenario 'far'",
        ),
        (  # got past the reserved-key check, failed only at preflight ("multiple values")
            {"grid": {"env.control_dt": [0.01]}},
            r"grid key 'env.control_dt' sets 'control_dt', which the runner sets from the cell",
        ),
        *(({"grid": {f"env.{key}": ["x"]}}, rf"grid key 'env.{key}' sets '{key}', which the "
           "runner sets") for key in ("backend", "scenario", "robot_action", "human_action")),
    ],
)  # fmt: skip
def test_grid_keys_that_clash_with_fixed_arguments_are_refused(changes, message):
    with pytest.raises(SpecError, match=message):
        parse_spec(block(**changes))


def test_grid_keys_without_a_clash_still_expand_as_before():
    """Controls: a grid over a key the block does not fix, next to fixed ones."""
    suite = parse_spec(block(
        robot={"name": "fixed_impedance", "label": "k500", "stiffness": 500.0},
        human_args={"force_noise_std": 0.1}, env={"randomize": True},
        grid={"human.stiffness": [100.0, 200.0], "env.force_noise_std": [0.0, 0.3]},
    ))  # fmt: skip
    cell = suite.cells[0]
    assert cell.robot == "k500" and dict(cell.robot_kwargs) == {"stiffness": 500.0}
    assert dict(cell.human_kwargs) == {"force_noise_std": 0.1, "stiffness": 100.0}
    assert dict(cell.env_kwargs) == {"randomize": True, "force_noise_std": 0.0}
    assert len(suite.cells) == 2 * 2 * 2  # K_h x noise x seeds


def test_the_module_docstrings_example_spec_parses_into_its_product(tmp_path):
    from hri_games.benchmarks import spec as spec_module

    doc = spec_module.__doc__
    example = textwrap.dedent(doc[doc.index("    name =") : doc.index("\nRobot and human")])
    (tmp_path / "example.toml").write_text(example, encoding="utf-8")
    suite = load_suite(tmp_path / "example.toml")
    # 2 scenarios x 2 backends x 2 robots x 2 noise levels x 2 human stiffnesses, one seed
    assert len(suite.cells) == 32
    assert {c.env_kwargs["termination_penalty"] for c in suite.cells} == {0.0}


@pytest.mark.parametrize(("robots", "message"), [
    (["stiff", "stiff"], "2 cells repeat another cell's configuration"),  # one per seed
    (["stiff", "compliant", "stiff"], "2 cells repeat"),
])  # fmt: skip
def test_repeated_cells_are_refused_and_counted(robots, message):
    with pytest.raises(SpecError, match=message):
        parse_spec(block(robot=robots))


def test_one_repeated_cell_is_named_in_the_singular():
    with pytest.raises(SpecError, match="1 cell repeats another cell's configuration"):
        parse_spec(block(robot=["stiff", "stiff"], seeds=[0]))
