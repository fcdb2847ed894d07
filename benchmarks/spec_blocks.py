"""Expansion of one ``[[cells]]`` block of a spec into cell templates (see :mod:`.spec`)."""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from typing import Any

from hri_games.agents.registry import HUMANS, ROBOTS
from hri_games.benchmarks.cells import SpecError, apply_scenario_changes
from hri_games.envs.backends import BACKENDS
from hri_games.scenarios import SCENARIOS

__all__ = ["RUNNER_ENV_KWARGS", "count_block", "expand_block"]

# The runner sets these env kwargs itself (from the cell and the agents' action modes).
RUNNER_ENV_KWARGS = ("backend", "scenario", "robot_action", "human_action", "control_dt")


def _as_list(value: Any) -> list:
    return list(value) if isinstance(value, list) else [value]


def _format(value: Any) -> str:
    return ",".join(map(_format, value)) if isinstance(value, list | tuple) else f"{value}"


def _label(base: str, kwargs: Mapping[str, Any]) -> str:
    if not kwargs:
        return base
    return f"{base}(" + ";".join(f"{k}={_format(v)}" for k, v in sorted(kwargs.items())) + ")"


def _registry(kind: str) -> dict:
    return ROBOTS if kind == "robot" else HUMANS


def _agents(block: Mapping, kind: str, where: str) -> list[dict]:
    """Robot or human entries -> ``{label, name, kwargs}`` (names checked in the registry)."""
    if kind not in block:
        raise SpecError(f'{where}: needs {kind} = "name" or a list of names')
    registry = _registry(kind)
    fixed = block.get(f"{kind}_args", {})
    if not isinstance(fixed, Mapping):
        raise SpecError(f"{where}: {kind}_args must be a table of keyword arguments")
    out = []
    for entry in _as_list(block[kind]):
        if isinstance(entry, str):
            name, label, kwargs = entry, None, {}
        elif isinstance(entry, Mapping) and isinstance(entry.get("name"), str):
            kwargs = {k: v for k, v in entry.items() if k not in ("name", "label")}
            name, label = entry["name"], entry.get("label")
        else:
            raise SpecError(
                f"{where}: a {kind} is a name or a table {{name = ..., ...}}, got {entry!r}"
            )
        if name not in registry:
            raise SpecError(f"{where}: unknown {kind} {name!r}; valid names: {sorted(registry)}")
        clash = sorted(set(kwargs) & set(fixed))
        if clash:
            raise SpecError(f"{where}: {kind} {name!r} sets {clash} also set in {kind}_args")
        merged = {**fixed, **kwargs}
        label = label or _label(name, kwargs)
        out.append({"label": label, "name": name, "kwargs": merged, "own": kwargs})
    return out


def _scenarios(block: Mapping, where: str) -> list[dict]:
    """Scenario entries -> ``{label, base, changes}`` (checked by building the Scenario)."""
    out = []
    for entry in _as_list(block.get("scenario", [])):
        if isinstance(entry, str):
            base, label, changes = entry, None, {}
        elif isinstance(entry, Mapping) and isinstance(entry.get("base"), str):
            changes = {k: v for k, v in entry.items() if k not in ("base", "label")}
            base, label = entry["base"], entry.get("label")
        else:
            raise SpecError(f"{where}: a scenario is a name or {{base = ..., ...}}, got {entry!r}")
        if base not in SCENARIOS:
            raise SpecError(f"{where}: unknown scenario {base!r}; valid names: {sorted(SCENARIOS)}")
        try:
            apply_scenario_changes(SCENARIOS[base], changes)
        except (TypeError, ValueError) as exc:
            raise SpecError(f"{where}: scenario {base!r} with {changes}: {exc}") from exc
        label = label or _label(base, changes)
        out.append({"label": label, "base": base, "changes": changes, "own": changes})
    if not out:
        raise SpecError(f'{where}: needs scenario = "name"; valid names: {sorted(SCENARIOS)}')
    return out


def _grid(block: Mapping, where: str) -> list[dict[str, Any]]:
    """The product of the ``grid`` lists as ``[{"env.force_noise_std": 0.3, ...}, ...]``."""
    grid = block.get("grid", {})
    if not isinstance(grid, Mapping):
        raise SpecError(f"{where}: grid must be a table of lists")
    for key, values in grid.items():
        prefix, _, name = key.partition(".")
        if prefix not in ("env", "robot", "human", "scenario") or not name:
            raise SpecError(
                f"{where}: grid key {key!r} must be env.<kwarg>, robot.<kwarg>, "
                "human.<kwarg> or scenario.<change>"
            )
        if not isinstance(values, list) or not values:
            raise SpecError(f"{where}: grid {key!r} must be a non-empty list of values")
    keys = list(grid)
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*grid.values())]


def _check_grid_clashes(block: Mapping, entries: Mapping[str, list[dict]], where: str) -> None:
    """Refuse a grid key that sets what the block fixes already (an entry's own kwargs or
    changes, ``robot_args`` / ``human_args``, ``env``) or an env kwarg the runner sets: the grid
    value would replace the fixed one while the cell kept the fixed one's label."""
    fixed = {"env": block.get("env", {}), "robot": block.get("robot_args", {}),
             "human": block.get("human_args", {})}  # fmt: skip
    for key in block.get("grid", {}):
        prefix, name = key.split(".", 1)
        if prefix == "env" and name in RUNNER_ENV_KWARGS:
            raise SpecError(
                f"{where}: grid key {key!r} sets {name!r}, which the runner sets from the cell "
                "(use backend/scenario entries and the spec's control_dt)"
            )
        if name in fixed.get(prefix, {}):
            table = "env" if prefix == "env" else f"{prefix}_args"
            raise SpecError(f"{where}: grid key {key!r} clashes with {name!r} set in {table}")
        for entry in entries.get(prefix, []):
            if name in entry["own"]:
                raise SpecError(
                    f"{where}: grid key {key!r} clashes with {name!r} set by {prefix} "
                    f"{entry['label']!r}"
                )


def count_block(block: Mapping, where: str) -> int:
    """How many cell templates :func:`expand_block` would make (the lists' lengths multiplied),
    without making them: the spec's cell cap is checked before any expansion."""
    count = 1
    for key in ("scenario", "backend", "robot", "human"):
        count *= max(1, len(_as_list(block.get(key, []))))
    grid = block.get("grid", {})
    if not isinstance(grid, Mapping):
        raise SpecError(f"{where}: grid must be a table of lists")
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise SpecError(f"{where}: grid {key!r} must be a non-empty list of values")
        count *= len(values)
    return count


def expand_block(block: Mapping, where: str) -> list[dict[str, Any]]:
    """The Cell keyword arguments (all but suite, control_dt, seed, timeseries) of a block."""
    backends = _as_list(block.get("backend", []))
    bad = [b for b in backends if b not in BACKENDS]
    if not backends or bad:
        raise SpecError(f"{where}: unknown or missing backend {bad}; valid names: {list(BACKENDS)}")
    env = block.get("env", {})
    if not isinstance(env, Mapping):
        raise SpecError(f"{where}: env must be a table of env keyword arguments")
    reserved = sorted(set(env) & set(RUNNER_ENV_KWARGS))
    if reserved:
        raise SpecError(
            f"{where}: env sets {reserved}, which the runner sets from the cell "
            "(use backend/scenario entries and the spec's control_dt)"
        )
    robots, humans = _agents(block, "robot", where), _agents(block, "human", where)
    scenarios, grid = _scenarios(block, where), _grid(block, where)
    _check_grid_clashes(block, {"robot": robots, "human": humans, "scenario": scenarios}, where)
    out = []
    for scenario, backend, robot, human, point in itertools.product(
        scenarios, backends, robots, humans, grid
    ):
        tables = {
            "env": dict(env),
            "robot": dict(robot["kwargs"]),
            "human": dict(human["kwargs"]),
            "scenario": dict(scenario["changes"]),
        }
        for key, value in point.items():
            prefix, name = key.split(".", 1)
            tables[prefix][name] = value
        if any(k.startswith("scenario.") for k in point):
            try:
                apply_scenario_changes(SCENARIOS[scenario["base"]], tables["scenario"])
            except (TypeError, ValueError) as exc:
                raise SpecError(f"{where}: {scenario['base']!r} with {point}: {exc}") from exc
        out.append(
            {
                "scenario": scenario["label"],
                "scenario_base": scenario["base"],
                "scenario_changes": tables["scenario"],
                "backend": backend,
                "robot": robot["label"],
                "robot_name": robot["name"],
                "robot_kwargs": tables["robot"],
                "human": human["label"],
                "human_name": human["name"],
                "human_kwargs": tables["human"],
                "env_kwargs": tables["env"],
                "swept": tuple(point),
            }
        )
    return out
