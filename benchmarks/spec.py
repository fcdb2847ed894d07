"""Benchmark suites as data: a TOML spec expands into a grid of :class:`Cell`.

A spec (``benchmarks/suites/*.toml`` or any file given to ``hri-games bench --spec``)::

    name = "mysuite"
    description = "what it measures"
    seeds = [0, 1, 2]          # required: every seed explicitly (a block may list its own)
    control_dt = 0.001         # s, the agents' control period (env control_dt)
    timeseries = true          # keep each cell's time series (.npz) for plots
    report = "paper"           # optional: "paper" (reproduction report), "robustness", "crossplay"

    [[cells]]                  # one block = the product of its lists
    scenario = ["case1", {base = "case2", label = "far", "intervention.target" = [0.7, 0.0]}]
    backend = ["point", "kuka"]
    robot = ["adaptive_optimal", {name = "fixed_impedance", label = "k500", stiffness = 500.0}]
    human = "passive"
    env = {force_noise_std = 0.1}              # env keyword arguments, fixed
    human_args = {}                            # human factory kwargs, fixed
    robot_args = {}                            # robot factory kwargs, fixed (every robot)
    grid = {"env.force_noise_std" = [0.0, 0.3], "human.stiffness" = [100.0, 400.0]}  # swept
    control_dt = 0.01                          # optional: this block's control period
    seeds = [0]                                # optional: this block's seeds (explicit too)

Robot and human entries are a registered name or a table ``{name, label, **kwargs}``; scenario
entries a name or ``{base, label, **changes}`` where a change names a
:class:`~hri_games.scenarios.Scenario` field or ``intervention.<field>``. ``grid`` keys are
``env.<kwarg>``, ``robot.<kwarg>``, ``human.<kwarg>`` or ``scenario.<change>``.

Seeds: each cell's seed goes through ``numpy.random.SeedSequence(seed).spawn(3)``, one child each
for the env, the robot and the human (:meth:`Cell.sub_seeds`); cells that differ only in the
robot share the env's noise (common random numbers), so robots are compared on equal terms.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hri_games.benchmarks.cells import Cell, SpecError, canonical
from hri_games.benchmarks.spec_blocks import expand_block
from hri_games.envs.backends import BACKENDS

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10 needs the tomli backport
    import tomli as tomllib  # type: ignore[no-redef]

__all__ = ["BACKENDS", "Cell", "SpecError", "Suite", "list_suites", "load_suite", "parse_seeds"]

_TOP_KEYS = {"name", "description", "seeds", "control_dt", "timeseries", "report", "cells"}
_BLOCK_KEYS = {
    "scenario",
    "backend",
    "robot",
    "human",
    "env",
    "robot_args",
    "human_args",
    "grid",
    "control_dt",
    "seeds",
}
_REPORTS = ("paper", "robustness", "crossplay")
_GRID_PREFIXES = ("env", "robot", "human", "scenario")


@dataclass(frozen=True)
class Suite:
    """A parsed spec: its cells, seeds and options."""

    name: str
    description: str
    seeds: tuple[int, ...]
    cells: tuple[Cell, ...]
    report: str | None = None
    timeseries: bool = True
    source: str = ""
    spec: Mapping[str, Any] = field(default_factory=dict)

    def labels(self, attribute: str) -> list[str]:
        """Distinct values of a Cell attribute, in order of appearance."""
        return list(dict.fromkeys(getattr(c, attribute) for c in self.cells))

    def filter(
        self,
        *,
        robots: Iterable[str] | None = None,
        humans: Iterable[str] | None = None,
        backends: Iterable[str] | None = None,
        scenarios: Iterable[str] | None = None,
    ) -> Suite:
        """The cells whose labels are in every given list (unknown labels raise SpecError)."""
        cells = self.cells
        for attribute, wanted in (
            ("robot", robots),
            ("human", humans),
            ("backend", backends),
            ("scenario", scenarios),
        ):
            if not wanted:
                continue
            wanted = list(wanted)
            valid = list(dict.fromkeys(getattr(c, attribute) for c in self.cells))
            unknown = [w for w in wanted if w not in valid]
            if unknown:
                raise SpecError(
                    f"--{attribute} {', '.join(unknown)}: not in suite {self.name!r}; "
                    f"its {attribute}s are {valid}"
                )
            cells = tuple(c for c in cells if getattr(c, attribute) in wanted)
        return dataclasses.replace(self, cells=cells)

    def with_seeds(self, seeds: Iterable[int]) -> Suite:
        """The same grid over other seeds (replaces the spec's list)."""
        seeds = _check_seeds(list(seeds), f"suite {self.name!r}")
        unique: dict[str, Cell] = {}
        for cell in self.cells:
            template = dataclasses.replace(cell, seed=0)
            unique.setdefault(template.cell_id, template)
        cells = tuple(dataclasses.replace(c, seed=s) for c in unique.values() for s in seeds)
        return dataclasses.replace(self, seeds=tuple(seeds), cells=cells)


def parse_seeds(text: str) -> list[int]:
    """``"0,1,2"``, ``"0-4"`` or ``"0-2,7"`` -> explicit list of seeds."""
    seeds: list[int] = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        try:
            lo, _, hi = part.partition("-")
            seeds.extend(range(int(lo), int(hi) + 1) if hi else [int(lo)])
        except ValueError:
            raise SpecError(f"--seeds: cannot read {part!r}; use e.g. 0,1,2 or 0-4") from None
    return _check_seeds(seeds, "--seeds")


def _check_seeds(seeds, where: str) -> list[int]:
    if not isinstance(seeds, list) or not seeds:
        raise SpecError(f"{where} lists no seeds: give them explicitly, e.g. seeds = [0, 1, 2]")
    bad = [s for s in seeds if isinstance(s, bool) or not isinstance(s, int) or s < 0]
    if bad:
        raise SpecError(f"{where}: seeds must be non-negative integers, got {bad}")
    if len(set(seeds)) != len(seeds):
        raise SpecError(f"{where}: repeated seeds {seeds}")
    return seeds


def _suites_dir():
    """The package-data folder of the built-in suites."""
    return importlib.resources.files("hri_games.benchmarks").joinpath("suites")


def list_suites() -> dict[str, str]:
    """Built-in suite names -> their one-line description."""
    out = {}
    for entry in sorted(_suites_dir().iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".toml"):
            data = tomllib.loads(entry.read_text(encoding="utf-8"))
            out[entry.name[:-5]] = str(data.get("description", "")).strip().split("\n")[0]
    return out


def load_suite(name_or_path: str | Path) -> Suite:
    """A built-in suite by name (``paper``, ...) or a TOML spec file by path."""
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise SpecError(f"spec file {str(path)!r} does not exist")
        return parse_spec(tomllib.loads(path.read_text(encoding="utf-8")), source=str(path))
    suites = list_suites()
    if str(name_or_path) not in suites:
        raise SpecError(f"unknown suite {str(name_or_path)!r}; valid names: {sorted(suites)}")
    text = _suites_dir().joinpath(f"{name_or_path}.toml").read_text(encoding="utf-8")
    return parse_spec(tomllib.loads(text), source=f"suite:{name_or_path}")


def _check_dt(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        raise SpecError(f"{where}: control_dt must be a positive number of s, got {value!r}")
    return float(value)


def parse_spec(data: Mapping[str, Any], *, source: str = "<spec>") -> Suite:
    """Validate a spec dict (as read from TOML) and expand it into cells."""
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise SpecError(f"{source}: unknown key(s) {unknown}; valid keys: {sorted(_TOP_KEYS)}")
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise SpecError(f'{source}: needs name = "..."')
    where = f"spec {name!r}"
    seeds = _check_seeds(data.get("seeds"), where)
    control_dt = _check_dt(data.get("control_dt", 1e-3), where)
    report = data.get("report")
    if report is not None and report not in _REPORTS:
        raise SpecError(f"{where}: report must be one of {list(_REPORTS)}, got {report!r}")
    blocks = data.get("cells")
    if not isinstance(blocks, list) or not blocks:
        raise SpecError(f"{where}: needs at least one [[cells]] block")
    timeseries = data.get("timeseries", True)
    if not isinstance(timeseries, bool):
        raise SpecError(f"{where}: timeseries must be true or false, got {timeseries!r}")
    cells: list[Cell] = []
    for i, block in enumerate(blocks):
        if not isinstance(block, Mapping):
            raise SpecError(f"{where}: [[cells]] block {i} must be a table")
        bad = sorted(set(block) - _BLOCK_KEYS)
        if bad:
            raise SpecError(
                f"{where}, block {i}: unknown key(s) {bad}; valid: {sorted(_BLOCK_KEYS)}"
            )
        block_dt = _check_dt(block.get("control_dt", control_dt), f"{where}, block {i}")
        block_seeds = _check_seeds(block.get("seeds", seeds), f"{where}, block {i}")
        block = {k: v for k, v in block.items() if k not in ("control_dt", "seeds")}
        for template in expand_block(block, f"{where}, block {i}"):
            for seed in block_seeds:
                cells.append(
                    Cell(
                        suite=name,
                        control_dt=block_dt,
                        seed=seed,
                        timeseries=timeseries,
                        **template,
                    )
                )
    duplicates = len(cells) - len({c.cell_id for c in cells})
    if duplicates:
        raise SpecError(f"{where}: {duplicates} cells repeat another cell's configuration")
    return Suite(
        name=name,
        description=str(data.get("description", "")).strip(),
        seeds=tuple(sorted({c.seed for c in cells})),
        cells=tuple(cells),
        report=report,
        timeseries=timeseries,
        source=source,
        spec=canonical(dict(data)),
    )
