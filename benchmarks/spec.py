"""Benchmark suites as data: a TOML spec expands into a grid of :class:`Cell`.

A spec (``benchmarks/suites/*.toml`` or any file given to ``hri-games bench --spec``)::

    name = "mysuite"
    description = "what it measures"
    seeds = [0, 1, 2]          # required: every seed explicitly (a block may list its own)
    control_dt = 0.001         # s, the agents' control period (env control_dt)
    timeseries = true          # keep each cell's time series (.npz) for plots
    report = "paper"           # optional: "paper" (reproduction report), "robustness", "crossplay"
    exploitability = {algo = "ppo", timesteps = 20000, agents = ["robot", "human"]}
                               # optional, costly: a trained best response per cell and agent

    [[cells]]                  # one block = the product of its lists
    scenario = ["case1", {base = "case2", label = "far", "intervention.target" = [0.7, 0.0]}]
    backend = ["point", "kuka"]
    robot = ["adaptive_optimal", {name = "fixed_impedance", label = "k500", stiffness = 500.0}]
    human = "passive"
    env = {termination_penalty = 0.0}          # env keyword arguments, fixed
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
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hri_games._validation import check_count, check_seed
from hri_games.benchmarks.cells import Cell, SpecError, canonical
from hri_games.benchmarks.spec_blocks import count_block, expand_block
from hri_games.envs.backends import BACKENDS

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10 needs the tomli backport
    import tomli as tomllib  # type: ignore[no-redef]

__all__ = [
    "BACKENDS",
    "MAX_CELLS",
    "Cell",
    "SpecError",
    "Suite",
    "list_suites",
    "load_suite",
    "parse_seeds",
]

# A spec expands to at most this many cells unless the caller raises the cap (--max-cells):
# a few lists of a few kB already multiply into 10^6 cells (about 1.6 kB of memory each).
MAX_CELLS = 50_000

_TOP_KEYS = {
    "name", "description", "seeds", "control_dt", "timeseries", "report", "cells",
    "exploitability",
}  # fmt: skip
_EXPLOITABILITY_KEYS = {"algo", "timesteps", "agents", "hyperparams"}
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


def _is_seed(value) -> bool:
    try:
        check_seed(value, sequence=False, none=False)
    except ValueError:  # (a WrongTypeError is one too)
        return False
    return True


def _check_seeds(seeds, where: str) -> list[int]:
    if not isinstance(seeds, list) or not seeds:
        raise SpecError(f"{where} lists no seeds: give them explicitly, e.g. seeds = [0, 1, 2]")
    bad = [s for s in seeds if not _is_seed(s)]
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


def _read_toml(text: str, source: str) -> dict[str, Any]:
    """Parse TOML; a syntax error becomes ``SpecError("<source>:<line>:<column>: <message>")``."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        message = str(exc)
        found = re.search(r"\(at line (\d+), column (\d+)\)", message)
        if found is None:  # "(at end of document)"
            line = text.count("\n") + 1
            where = f"{source}:{line}"
        else:
            where = f"{source}:{found.group(1)}:{found.group(2)}"
        message = re.sub(r"\s*\(at [^)]*\)\s*$", "", message)
        raise SpecError(f"{where}: TOML syntax error: {message}") from None


def load_suite(name_or_path: str | Path, *, max_cells: int = MAX_CELLS) -> Suite:
    """A built-in suite by name (``paper``, ...) or a TOML spec file by path.

    ``max_cells`` caps the number of cells the spec may expand to (:data:`MAX_CELLS`).
    """
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        if path.is_dir():
            specs = sorted(p.name for p in path.glob("*.toml"))
            hint = f"; the TOML files in it: {specs}" if specs else ""
            raise SpecError(f"spec {str(path)!r} is a directory, not a TOML file{hint}")
        if not path.is_file():
            raise SpecError(f"spec file {str(path)!r} does not exist")
        try:
            text = path.read_bytes().decode("utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise SpecError(f"cannot read spec file {str(path)!r}: {exc}") from None
        return parse_spec(_read_toml(text, str(path)), source=str(path), max_cells=max_cells)
    suites = list_suites()
    if str(name_or_path) not in suites:
        raise SpecError(f"unknown suite {str(name_or_path)!r}; valid names: {sorted(suites)}")
    text = _suites_dir().joinpath(f"{name_or_path}.toml").read_text(encoding="utf-8")
    source = f"suite:{name_or_path}"
    return parse_spec(_read_toml(text, source), source=source, max_cells=max_cells)


def _check_dt(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        raise SpecError(f"{where}: control_dt must be a positive number of s, got {value!r}")
    return float(value)


def _check_exploitability(value, where: str) -> dict[str, Any] | None:
    """The optional ``exploitability`` table: algo, timesteps, agents (validated here, so a bad
    budget fails before any cell runs)."""
    if value is None:
        return None
    if not isinstance(value, Mapping):
        raise SpecError(f"{where}: exploitability must be a table, got {value!r}")
    bad = sorted(set(value) - _EXPLOITABILITY_KEYS)
    if bad:
        raise SpecError(f"{where}: exploitability: unknown key(s) {bad}; valid: "
                        f"{sorted(_EXPLOITABILITY_KEYS)}")  # fmt: skip
    from hri_games.agents.exploitability import AGENTS, BestResponseBudget

    out = {"algo": "ppo", "agents": list(AGENTS), "hyperparams": {}, **dict(value)}
    if "timesteps" not in value:
        raise SpecError(f"{where}: exploitability needs timesteps (the training budget)")
    try:
        BestResponseBudget(out["timesteps"], (0,), out["algo"], dict(out["hyperparams"]))
    except (TypeError, ValueError) as err:
        raise SpecError(f"{where}: exploitability: {err}") from None
    agents = out["agents"]
    if not isinstance(agents, list) or not agents or any(a not in AGENTS for a in agents):
        raise SpecError(f"{where}: exploitability.agents must be a non-empty subset of "
                        f"{list(AGENTS)}, got {agents!r}")  # fmt: skip
    return canonical(out)


def parse_spec(
    data: Mapping[str, Any], *, source: str = "<spec>", max_cells: int = MAX_CELLS
) -> Suite:
    """Validate a spec dict (as read from TOML) and expand it into cells.

    The number of cells is computed from the lists' lengths before anything is expanded, and a
    spec with more than ``max_cells`` raises :class:`SpecError` (say how to raise the cap).
    """
    try:
        max_cells = check_count(max_cells, "max_cells")
    except ValueError as exc:
        raise SpecError(str(exc)) from None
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
    exploitability = _check_exploitability(data.get("exploitability"), where)
    cells: list[Cell] = []
    total = 0
    for i, block in enumerate(blocks):
        if not isinstance(block, Mapping):
            raise SpecError(f"{where}: [[cells]] block {i} must be a table")
        bad = sorted(set(block) - _BLOCK_KEYS)
        if bad:
            raise SpecError(
                f"{where}, block {i}: unknown key(s) {bad}; valid: {sorted(_BLOCK_KEYS)}"
            )
        block_seeds = _check_seeds(block.get("seeds", seeds), f"{where}, block {i}")
        total += count_block(block, f"{where}, block {i}") * len(block_seeds)
        if total > max_cells:
            raise SpecError(
                f"{where}: expands to more than {max_cells} cells (at least {total} by block "
                f"{i}); split the spec or raise the cap (--max-cells N)"
            )
    for i, block in enumerate(blocks):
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
                        exploitability=exploitability,
                        **template,
                    )
                )
    duplicates = len(cells) - len({c.cell_id for c in cells})
    if duplicates:
        repeat = "cell repeats" if duplicates == 1 else "cells repeat"
        raise SpecError(f"{where}: {duplicates} {repeat} another cell's configuration")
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
