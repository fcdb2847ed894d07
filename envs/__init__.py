"""Environments: the CoAssembly two-agent game (PettingZoo), single-agent views and a vector env.

- :mod:`~hri_games.envs.coassembly_v1`: the spec page; ``parallel_env``, ``env`` (AEC), ``raw_env``.
- :mod:`~hri_games.envs.views`: Gymnasium single-agent views (one agent learns, a policy plays
  the other); :mod:`~hri_games.envs.vector`: the native vector env of the point backend.
- :mod:`~hri_games.envs.backends`: physics by name, ``point`` (model (1), exact) and ``kuka``.
- Internals: :mod:`.config` (keywords), :mod:`.simulation` (the batched step), :mod:`.spaces`,
  :mod:`.references` (reference windows), :mod:`.noise` (sensor noise), :mod:`.render`.

Nothing here imports :mod:`hri_games.agents`: partners are any object with SB3's ``predict``.
``SAFETY`` names the integer codes of ``info["safety"]`` (``SAFETY[code]``).
"""

from hri_games.interface import SAFETY, SAFETY_FORCE, SAFETY_OK, SAFETY_WORKSPACE

__all__ = ["SAFETY", "SAFETY_FORCE", "SAFETY_OK", "SAFETY_WORKSPACE"]
