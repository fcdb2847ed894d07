"""hri_games: physical human-robot interaction as a two-agent differential game.

Importing the package registers the environments (:func:`register_envs`):

- PettingZoo: ``pettingzoo.make("parallel", "hri_games/CoAssembly-v1", **kwargs)`` and
  ``pettingzoo.make("aec", "hri_games/CoAssembly-v1", **kwargs)`` (PettingZoo >= 1.27 registry);
  the env modules work without it: ``hri_games.envs.coassembly_v1.parallel_env(**kwargs)``.
- Gymnasium: ``hri_games/CoAssemblyRobot-v1`` (the robot learns, a named human inside) and
  ``hri_games/CoAssemblyHuman-v1`` (the human learns, a named robot inside), each with a
  ``vector_entry_point`` (the native vector env of the point backend).

Entry points are strings, so registering imports neither the envs nor the agents. In a process that
never imported the package (a subprocess vector env's worker, a launcher), prefix the id with the
module, Gymnasium's convention: ``gymnasium.make("hri_games:hri_games/CoAssemblyRobot-v1")``
imports ``hri_games`` first, which registers the ids.

Imported from a checkout (its root on ``sys.path``), ``hri_games.envs``, ``hri_games.agents`` and
``hri_games.benchmarks`` resolve to the checkout's top-level folders as they do when installed
(:mod:`hri_games._source_tree`).
"""

from hri_games import _numba_cache, _source_tree

__version__ = "0.1.0"

_source_tree.install(__file__)
# before any module of the package compiles: every cached compiled function is stamped with all
# of the package's sources, so a change to a function it calls recompiles it (_numba_cache)
_numba_cache.install(_source_tree.folders(__file__))

PARALLEL_ID = "hri_games/CoAssembly-v1"
ROBOT_VIEW_ID = "hri_games/CoAssemblyRobot-v1"
HUMAN_VIEW_ID = "hri_games/CoAssemblyHuman-v1"


def register_envs() -> None:
    """Register the Gymnasium and PettingZoo ids; idempotent (``import hri_games`` calls it)."""
    import gymnasium

    if ROBOT_VIEW_ID not in gymnasium.registry:
        gymnasium.register(
            id=ROBOT_VIEW_ID,
            entry_point="hri_games.agents.partnered:robot_view",
            vector_entry_point="hri_games.agents.partnered:robot_vector_env",
        )
    if HUMAN_VIEW_ID not in gymnasium.registry:
        gymnasium.register(
            id=HUMAN_VIEW_ID,
            entry_point="hri_games.agents.partnered:human_view",
            vector_entry_point="hri_games.agents.partnered:human_vector_env",
        )
    try:
        import pettingzoo
    except ImportError:  # pragma: no cover - pettingzoo is a dependency
        return
    if hasattr(pettingzoo, "register"):  # the registry arrived in PettingZoo 1.27
        for env_type, attr in (("parallel", "parallel_env"), ("aec", "env")):
            registry = getattr(pettingzoo, f"{env_type}_registry")
            if PARALLEL_ID not in registry:
                pettingzoo.register(
                    env_type, PARALLEL_ID, entry_point=f"hri_games.envs.coassembly_v1:{attr}"
                )


register_envs()
