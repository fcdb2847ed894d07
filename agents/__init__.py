"""Agents: robot controllers and human models behind one SB3-style protocol.

The built-in agents by name (``make_robot("adaptive_optimal")``, ``make_human("corrective")``, the
names of the benchmark's specs and command line) are the tables of :mod:`.registry`.
"""

from hri_games.agents.base import Agent, Policy
from hri_games.agents.registry import (
    HUMANS,
    ROBOTS,
    make_human,
    make_robot,
    register_human,
    register_robot,
)

__all__ = [
    "HUMANS",
    "ROBOTS",
    "Agent",
    "Policy",
    "make_human",
    "make_robot",
    "register_human",
    "register_robot",
]
