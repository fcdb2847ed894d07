"""How an episode ended, read off its record: the one classification every output uses.

The runner (:mod:`.episode`) writes ``status`` ("ok" or "error"), ``diverged`` (1 when the state,
the forces or the robot's stiffness went non-finite or left ``STIFFNESS_RANGE``, see
:mod:`.metrics`) and ``terminated`` (1 when the env stopped the episode at a safety limit: the
env terminates for nothing else). :func:`episode_outcome` turns these into one word, in this
order of precedence:

=================  ==========================================================================
outcome            meaning
=================  ==========================================================================
``diverged``       ``diverged`` is set (an error about non-finite values sets it too)
``error``          ``status`` is not "ok": an exception ended the episode
``safety stop``    ``terminated`` is set: a safety limit ended the episode
``ok``             the episode ran to its end within every bound
=================  ==========================================================================

Only ``ok`` episodes are results; the report fails every claim of the others, the figures mark
them, the demo prints the outcome.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

__all__ = ["FAILED_OUTCOMES", "OUTCOMES", "describe_failures", "episode_outcome", "is_ok"]

OUTCOMES = ("ok", "diverged", "error", "safety stop")
FAILED_OUTCOMES = OUTCOMES[1:]


def _flag(value: Any) -> bool:
    """A record's 0/1 flag (NaN, None and missing count as unset)."""
    if isinstance(value, bool):
        return value
    try:
        number = float(value)
    except (TypeError, ValueError):
        return False
    return math.isfinite(number) and number != 0.0


def episode_outcome(record: Mapping[str, Any]) -> str:
    """``"diverged"``, ``"error"``, ``"safety stop"`` or ``"ok"`` (module docstring)."""
    if _flag(record.get("diverged")):
        return "diverged"
    if record.get("status", "ok") != "ok":
        return "error"
    if _flag(record.get("terminated")):
        return "safety stop"
    return "ok"


def is_ok(record: Mapping[str, Any]) -> bool:
    """True for an episode that ran to its end within every bound."""
    return episode_outcome(record) == "ok"


def describe_failures(records: Iterable[Mapping[str, Any]]) -> str:
    """``"diverged 1/3, safety stop 1/3"`` for the failed outcomes among ``records``; ``""``
    when every episode is ok."""
    outcomes = [episode_outcome(r) for r in records]
    return ", ".join(
        f"{name} {outcomes.count(name)}/{len(outcomes)}"
        for name in FAILED_OUTCOMES
        if name in outcomes
    )
