"""One benchmark cell (an episode to run), its config hash, and the spec error type.

The parts of a spec both :mod:`.spec` (the file format) and :mod:`.spec_blocks` (a block's
expansion) build on.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from hri_games.scenarios import Intervention, Scenario, get_scenario

__all__ = ["Cell", "SpecError", "apply_scenario_changes", "canonical", "config_hash"]


class SpecError(ValueError):
    """A benchmark spec is malformed; the message says where and lists the valid choices."""


def canonical(value: Any) -> Any:
    """JSON-ready, order-independent form (tuples -> lists, numpy scalars -> Python)."""
    if isinstance(value, Mapping):
        return {str(k): canonical(v) for k, v in sorted(value.items())}
    if isinstance(value, list | tuple | np.ndarray):
        return [canonical(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def config_hash(config: Mapping) -> str:
    """First 16 hex digits of the SHA-256 of the canonical JSON of ``config``."""
    text = json.dumps(canonical(config), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Cell:
    """One episode to run: scenario x backend x robot x human x per-cell kwargs x seed."""

    suite: str
    scenario: str  # label
    scenario_base: str
    scenario_changes: Mapping[str, Any]
    backend: str
    robot: str  # label
    robot_name: str
    robot_kwargs: Mapping[str, Any]
    human: str  # label
    human_name: str
    human_kwargs: Mapping[str, Any]
    env_kwargs: Mapping[str, Any]
    control_dt: float
    seed: int
    swept: tuple[str, ...] = ()  # grid keys, e.g. "env.force_noise_std"
    timeseries: bool = True
    exploitability: Mapping[str, Any] | None = None  # the suite's trained best response, if any

    def config(self) -> dict[str, Any]:
        """Everything that determines the episode (not the suite's name, not the storage)."""
        extra = {} if self.exploitability is None else {"exploitability": self.exploitability}
        return canonical(
            {
                **extra,
                "scenario": self.scenario_base,
                "scenario_changes": dict(self.scenario_changes),
                "backend": self.backend,
                "robot": self.robot_name,
                "robot_kwargs": dict(self.robot_kwargs),
                "human": self.human_name,
                "human_kwargs": dict(self.human_kwargs),
                "env_kwargs": dict(self.env_kwargs),
                "control_dt": self.control_dt,
                "seed": self.seed,
            }
        )

    @property
    def cell_id(self) -> str:
        """Config hash: equal configs share an id (and a result file) across suites."""
        return config_hash(self.config())

    def sub_seeds(self) -> dict[str, int]:
        """``SeedSequence(seed).spawn(3)`` -> integer seeds for env, robot and human."""
        children = np.random.SeedSequence(self.seed).spawn(3)
        return {
            who: int(child.generate_state(1, dtype=np.uint32)[0])
            for who, child in zip(("env", "robot", "human"), children, strict=True)
        }

    def build_scenario(self) -> str | Scenario:
        """The env's ``scenario`` argument: the name, or the changed Scenario."""
        if not self.scenario_changes:
            return self.scenario_base
        return apply_scenario_changes(get_scenario(self.scenario_base), self.scenario_changes)

    def swept_values(self) -> dict[str, Any]:
        """The grid parameters of this cell, ``{"env.force_noise_std": 0.3, ...}``."""
        tables = {
            "env": self.env_kwargs,
            "robot": self.robot_kwargs,
            "human": self.human_kwargs,
            "scenario": self.scenario_changes,
        }
        out = {}
        for key in self.swept:
            prefix, name = key.split(".", 1)
            out[key] = tables[prefix][name]
        return out


def apply_scenario_changes(base: Scenario, changes: Mapping[str, Any]) -> Scenario:
    """``base`` with Scenario fields and ``intervention.<field>`` entries replaced."""
    scenario_fields = {f.name for f in dataclasses.fields(Scenario)}
    iv_fields = {f.name for f in dataclasses.fields(Intervention)}
    top: dict[str, Any] = {}
    iv: dict[str, Any] = {}
    for key, value in changes.items():
        value = tuple(value) if isinstance(value, list) else value
        if key.startswith("intervention."):
            if key[13:] not in iv_fields:
                raise SpecError(
                    f"unknown scenario change {key!r}; intervention fields: {sorted(iv_fields)}"
                )
            iv[key[13:]] = value
        elif key in scenario_fields - {"intervention"}:
            top[key] = tuple(map(tuple, value)) if key == "via_points" else value
        else:
            raise SpecError(
                f"unknown scenario change {key!r}; valid: {sorted(scenario_fields)} or "
                f"intervention.<{'|'.join(sorted(iv_fields))}>"
            )
    if iv:
        if base.intervention is None:
            raise SpecError(f"scenario {base.name!r} has no intervention to change ({sorted(iv)})")
        top["intervention"] = dataclasses.replace(base.intervention, **iv)
    return base.with_changes(**top)
