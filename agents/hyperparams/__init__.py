"""Per-algorithm default hyperparameters of the learned baselines (one small file each).

``get_hyperparams(algo)`` returns a fresh dict of stable-baselines3 constructor keyword arguments
(``policy_kwargs`` included); ``training.train`` merges user overrides on top and saves the result
with every checkpoint. The defaults were chosen for the CoAssembly views at ``control_dt = 0.01 s``
(episodes of about 1200 steps): ``gamma = 0.95`` is a horizon of about 0.2 s, several times the
settling time of the end-effector under a stiffness (``C_d / K`` = 33 ms at 300 N/m: the
interaction is nearly quasi-static), and small ``[64, 64]`` MLPs keep every shipped checkpoint
under 1 MB.
"""

from __future__ import annotations

import copy
from typing import TYPE_CHECKING

from hri_games.agents.hyperparams import ppo, sac, td3

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm

__all__ = ["ALGORITHMS", "get_hyperparams", "sb3_algorithm"]

ALGORITHMS: dict[str, dict] = {
    "ppo": ppo.HYPERPARAMS,
    "sac": sac.HYPERPARAMS,
    "td3": td3.HYPERPARAMS,
}


def _check(algo: str) -> None:
    if algo not in ALGORITHMS:
        raise ValueError(f"algo must be one of {sorted(ALGORITHMS)}, got {algo!r}")


def get_hyperparams(algo: str) -> dict:
    """A deep copy of the defaults of ``algo`` ("ppo", "sac" or "td3")."""
    _check(algo)
    return copy.deepcopy(ALGORITHMS[algo])


def sb3_algorithm(algo: str) -> type[BaseAlgorithm]:
    """The stable-baselines3 class of ``algo``: its name upper-cased (``"ppo"`` -> ``sb3.PPO``)."""
    import stable_baselines3 as sb3  # torch is imported only when an algorithm is needed

    _check(algo)
    return getattr(sb3, algo.upper())
