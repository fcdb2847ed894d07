"""The robots and humans by name: one explicit table each, no registration by import.

``make_robot(name, **kwargs)`` calls ``ROBOTS[name](**kwargs)``; the benchmark's specs and
command line use the same names. :func:`register_robot` / :func:`register_human` add a user's
agent to the table (the built-ins are listed here, nowhere else).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from hri_games.agents.adaptive import adaptive_optimal, adaptive_robust
from hri_games.agents.cotrained import cotrained_factory
from hri_games.agents.human_lq import LQOptimalHuman, NoisyRationalHuman
from hri_games.agents.humans import CorrectiveHuman, PassiveHuman, corrective_x
from hri_games.agents.impedance import FixedImpedance, HandGuiding, compliant, stiff
from hri_games.agents.learned import shipped_factory
from hri_games.agents.lq_nash import LQNashRobot

__all__ = ["HUMANS", "ROBOTS", "make_human", "make_robot", "register_human", "register_robot"]

ROBOTS: dict[str, Callable[..., Any]] = {
    "fixed_impedance": FixedImpedance,
    "stiff": stiff,
    "compliant": compliant,
    "hand_guiding": HandGuiding,
    "adaptive_optimal": adaptive_optimal,
    "adaptive_robust": adaptive_robust,
    "lq_nash": LQNashRobot,
    "ppo": shipped_factory("ppo"),
    "sac": shipped_factory("sac"),
    "ppo_cotrained": cotrained_factory("robot", "ppo_cotrained"),
}
HUMANS: dict[str, Callable[..., Any]] = {
    "passive": PassiveHuman,
    "corrective": CorrectiveHuman,
    "corrective_x": corrective_x,  # Sec. IV-B: pulls along X only, compliant along Y
    "lq_optimal": LQOptimalHuman,
    "noisy_rational": NoisyRationalHuman,
    "ppo_human": shipped_factory("ppo_human"),
    "ppo_cotrained": cotrained_factory("human", "ppo_cotrained"),
}


def _register(table: dict, kind: str, name: str, factory: Callable[..., Any]) -> None:
    if name in table and table[name] is not factory:
        raise ValueError(f"{kind} {name!r} is already registered")
    table[name] = factory


def register_robot(name: str, factory: Callable[..., Any]) -> None:
    """Make ``make_robot(name, **kwargs)`` call ``factory(**kwargs)``."""
    _register(ROBOTS, "robot", name, factory)


def register_human(name: str, factory: Callable[..., Any]) -> None:
    """Make ``make_human(name, **kwargs)`` call ``factory(**kwargs)``."""
    _register(HUMANS, "human", name, factory)


def _make(table: dict, kind: str, name: str, kwargs: dict) -> Any:
    if name not in table:
        raise ValueError(f"unknown {kind} {name!r}; valid names: {sorted(table)}")
    return table[name](**kwargs)


def make_robot(name: str, **kwargs) -> Any:
    """A robot agent by registered name, e.g. ``make_robot("fixed_impedance", stiffness=300)``."""
    return _make(ROBOTS, "robot", name, kwargs)


def make_human(name: str, **kwargs) -> Any:
    """A human model by registered name, e.g. ``make_human("corrective")``."""
    return _make(HUMANS, "human", name, kwargs)
