"""Single-agent Gymnasium views of the CoAssembly ParallelEnv: one agent learns, a policy plays
the other.

:class:`SingleAgentView` knows only the policy protocol (duck-typed): ``predict(observation,
state=None, episode_start=None, deterministic=True) -> (action, state)`` and, optionally,
``reset(seed=None)``, which SB3 models and the classical agents of :mod:`hri_games.agents` share.
The factories that pick a partner by name live in :mod:`hri_games.agents.partnered`, so envs never
import agents.

The learner's action is validated (numeric, the action space's shape, finite) before the partner
acts, so a bad action that the caller catches leaves the episode and a stateful partner exactly
as they were. Seeds follow the ParallelEnv's rules (None, an int >= 0 that is not a bool, or a
``SeedSequence``; anything else raises naming ``seed``).

Seeding: ``reset(seed=s)`` splits ``numpy.random.SeedSequence(s)`` into the env's generator and an
integer seed for the partner's ``reset``; ``reset(seed=None)`` continues both (the partner is
reset with ``seed=None``: new episode, same stream). A ``SeedSequence`` is accepted as a seed too,
which is how the native vector env's sub-envs reproduce single views exactly; it is not
changed (its children are spawned from a copy), so the same ``SeedSequence`` gives the same
episode every time.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from hri_games._validation import check_bool, check_options, check_seed
from hri_games.envs.spaces import check_action_shape
from hri_games.errors import NonFiniteError

__all__ = ["SingleAgentView", "spawn_unchanged", "split_seed"]


def spawn_unchanged(seq: np.random.SeedSequence, n: int) -> list[np.random.SeedSequence]:
    """``seq.spawn(n)`` without changing ``seq``: ``spawn`` advances ``n_children_spawned``, so a
    caller's SeedSequence used twice would seed two different episodes. Spawned from a copy, the
    children are those ``seq.spawn(n)`` would give now, every time."""
    copy = np.random.SeedSequence(
        seq.entropy,
        spawn_key=seq.spawn_key,
        pool_size=seq.pool_size,
        n_children_spawned=seq.n_children_spawned,
    )
    return copy.spawn(n)


def split_seed(seed) -> tuple[np.random.SeedSequence, int]:
    """``(env seed sequence, partner int seed)`` of a view's seed (int or SeedSequence; a
    SeedSequence is left unchanged)."""
    root = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    env_seq, partner_seq = spawn_unchanged(root, 2)
    return env_seq, int(partner_seq.generate_state(1, np.uint32)[0])


class SingleAgentView(gym.Env):
    """The ParallelEnv seen by ``agent``, with ``partner_policy`` playing the other agent.

    Args:
        parallel_env: a CoAssembly ParallelEnv (owned: ``close`` closes it).
        agent: ``"robot"`` or ``"human"``, the learner.
        partner_policy: any object with SB3's ``predict`` (and optionally ``reset(seed=)``).
        deterministic_partner: passed to the partner's ``predict`` as ``deterministic``.
        recreate: ``(factory, kwargs)`` that rebuilds this view; pickling then stores only
            these (SubprocVecEnv), else the view pickles whole.
    """

    def __init__(
        self,
        parallel_env,
        agent: str,
        partner_policy,
        *,
        deterministic_partner: bool = True,
        recreate: tuple[Any, dict] | None = None,
    ) -> None:
        agents = list(parallel_env.possible_agents)
        if agent not in agents:
            raise ValueError(f"agent must be one of {agents}, got {agent!r}")
        if not callable(getattr(partner_policy, "predict", None)):
            raise TypeError(
                f"partner_policy must have a predict(observation, state, episode_start, "
                f"deterministic) method, got {type(partner_policy).__name__}"
            )
        self.env = parallel_env
        self.agent = agent
        self.partner = next(a for a in agents if a != agent)
        self.partner_policy = partner_policy
        self.deterministic_partner = check_bool(deterministic_partner, "deterministic_partner")
        self.observation_space = parallel_env.observation_space(agent)
        self.action_space = parallel_env.action_space(agent)
        self.metadata = dict(parallel_env.metadata)
        self.render_mode = parallel_env.render_mode
        self._recreate = recreate
        self._partner_obs = None
        self._partner_state = None
        self._episode_start = np.ones(1, dtype=bool)

    def reset(self, *, seed=None, options=None):
        """Start an episode (seeding: module docstring); ``options`` go to the ParallelEnv."""
        seed = check_seed(seed, "seed")  # the ParallelEnv's rules, before anything changes
        check_options(options)  # before the view's own seeding: a refused reset changes nothing
        env_seed, partner_seed = (None, None) if seed is None else split_seed(seed)
        super().reset(seed=int(seed) if isinstance(seed, (int, np.integer)) else None)
        observations, infos = self.env.reset(seed=env_seed, options=options)
        reset_partner = getattr(self.partner_policy, "reset", None)
        if callable(reset_partner):
            reset_partner(seed=partner_seed)
        self._partner_obs = observations[self.partner]
        self._partner_state = None
        self._episode_start = np.ones(1, dtype=bool)
        return observations[self.agent], infos[self.agent]

    def step(self, action):
        """One control step: the learner's ``action`` and the partner's ``predict``."""
        if self._partner_obs is None:
            raise RuntimeError("step() called before reset()")
        # Refused before the partner acts: a refused step leaves a stateful partner as it was
        if self._closed:
            raise RuntimeError("step() called after close(): make a new env")
        if not self.env.agents:
            raise RuntimeError("step() called after the episode ended: call reset() first")
        self._check_action(action)
        partner_action, self._partner_state = self.partner_policy.predict(
            self._partner_obs,
            state=self._partner_state,
            episode_start=self._episode_start,
            deterministic=self.deterministic_partner,
        )
        self._episode_start = np.zeros(1, dtype=bool)
        observations, rewards, terminations, truncations, infos = self.env.step(
            {self.agent: action, self.partner: partner_action}
        )
        self._partner_obs = observations[self.partner]
        agent = self.agent
        return (
            observations[agent],
            rewards[agent],
            terminations[agent],
            truncations[agent],
            infos[agent],
        )

    def _check_action(self, action) -> None:
        """The ParallelEnv's checks of the learner's action (its messages name the agent)."""
        a = check_action_shape(self.agent, action, self.action_space.shape)
        if not np.all(np.isfinite(a)):
            raise NonFiniteError(
                f"action of agent {self.agent!r} must be finite (no NaN or inf), got {a}"
            )

    def state(self) -> np.ndarray:
        """The ParallelEnv's global state (for critics that see everything)."""
        return self.env.state()

    def render(self):
        return self.env.render()

    _closed = False  # set by close() (a class default: an unpickled view is open)

    def close(self) -> None:
        self._closed = True
        self.env.close()

    # -- pickling (SubprocVecEnv): rebuild from the factory arguments when known -------------
    def __getstate__(self):
        if self._recreate is None:
            return self.__dict__
        return {"_recreate": self._recreate}

    def __setstate__(self, state) -> None:
        recreate = state.get("_recreate")
        if recreate is not None and len(state) == 1:
            factory, kwargs = recreate
            state = factory(**kwargs).__dict__
        self.__dict__.update(state)
