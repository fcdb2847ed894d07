"""Agents: robot controllers and human models behind one SB3-style protocol.

Importing this package registers every built-in agent by name, so ``make_robot("adaptive_optimal")``
and ``make_human("corrective")`` work, as do the names in the benchmark's keyword arguments and
command line.
"""

from hri_games.agents import (  # noqa: F401 - registers
    adaptive,
    cotrained,
    humans,
    impedance,
    learned,
    lq_nash,
)
from hri_games.agents.base import (
    HUMANS,
    ROBOTS,
    Agent,
    Policy,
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
