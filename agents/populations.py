"""Training partners and training-only wrappers of the single-agent views.

- :data:`POPULATIONS` and :class:`HumanPopulationEnv`: the partner drawn per episode.
- :class:`PolicyAction`: the policy acts through an action parametrization
  (:func:`hri_games.agents.learned.apply_action_transform`, e.g. log stiffness).
- :func:`wrap_for_training`: as :func:`hri_games.agents.training.train` applies it.
"""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np

from hri_games.agents.learned import apply_action_transform

__all__ = [
    "POPULATIONS",
    "HumanPopulationEnv",
    "PolicyAction",
    "population_spec",
    "wrap_for_training",
]


# A population: members ``{"weight": w, "env_kwargs": {...}}``, each a view of ``env_id`` built
# with these kwargs on top of the run's. The robot view draws the corrective human's stiffness
# K_h per episode itself (``human_stiffness_range``) and, with ``randomize`` (its default), a
# random scenario variant (via points, durations, the human's target, start and hold times).
# Passive humans never intervene, so they go with case 1 (their intent x_h equals x_d).
POPULATIONS: dict[str, list[dict]] = {
    "default": [
        {
            "weight": 0.75,
            "env_kwargs": {"human": "corrective", "human_stiffness_range": [150.0, 800.0],
                           "scenario": "case2", "randomize": True},
        },
        {
            "weight": 0.25,
            "env_kwargs": {"human": "passive", "scenario": "case1", "randomize": True},
        },
    ],
}  # fmt: skip


def population_spec(population: str | list) -> list[dict]:
    """A validated member list (a JSON-clean deep copy) for a population name or list."""
    if isinstance(population, str):
        if population not in POPULATIONS:
            raise ValueError(f"population must be one of {sorted(POPULATIONS)}, got {population!r}")
        population = POPULATIONS[population]
    if not isinstance(population, (list, tuple)) or not population:
        raise TypeError(f"population must be a name or a non-empty list, got {population!r}")
    spec = json.loads(json.dumps(list(population)))
    for i, member in enumerate(spec):
        if not isinstance(member, dict) or set(member) - {"weight", "env_kwargs"}:
            raise ValueError(f"population[{i}] must be {{'weight': w, 'env_kwargs': {{...}}}}")
        if not float(member.setdefault("weight", 1.0)) > 0.0:
            raise ValueError(f"population[{i}].weight must be > 0, got {member['weight']}")
        member.setdefault("env_kwargs", {})
    return spec


class HumanPopulationEnv(gym.Env):
    """A mixture of views: each ``reset`` draws a member (with this env's generator) and resets
    its env. Members are built once; a member's env is seeded from this env's generator the first
    time it is used after a seeded ``reset`` and continues its own streams afterwards, so the
    mixture is deterministic under ``reset(seed=...)``. Picklable (SubprocVecEnv).

    ``info`` of ``reset`` gains ``"member"`` (the index of this episode's member).
    """

    def __init__(self, env_id: str, env_kwargs: dict | None, population: str | list) -> None:
        self.population = population_spec(population)
        weights = np.array([m["weight"] for m in self.population], dtype=float)
        self._p = weights / weights.sum()
        base = dict(env_kwargs or {})
        self._envs = [
            gym.make(env_id, disable_env_checker=True, **{**base, **m["env_kwargs"]})
            for m in self.population
        ]
        first = self._envs[0]
        for i, env in enumerate(self._envs[1:], 1):
            if env.observation_space != first.observation_space or (
                env.action_space != first.action_space
            ):
                raise ValueError(f"population[{i}] has other spaces than population[0]")
        self.observation_space, self.action_space = first.observation_space, first.action_space
        self.metadata, self.render_mode = first.metadata, first.render_mode
        self._seeded = [False] * len(self._envs)
        self._env = first

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._seeded = [False] * len(self._envs)
        index = int(self.np_random.choice(len(self._envs), p=self._p))
        inner_seed = None
        if not self._seeded[index]:
            inner_seed, self._seeded[index] = int(self.np_random.integers(2**31 - 1)), True
        self._env = self._envs[index]
        obs, info = self._env.reset(seed=inner_seed, options=options)
        return obs, {**info, "member": index}

    def step(self, action):
        return self._env.step(action)

    def close(self) -> None:
        for env in self._envs:
            env.close()


class PolicyAction(gym.ActionWrapper):
    """The policy acts through ``learned.apply_action_transform`` (e.g. log stiffness)."""

    def __init__(self, env: gym.Env, transform: dict) -> None:
        super().__init__(env)
        self.transform = transform
        apply_action_transform(np.zeros(env.action_space.shape), transform)  # validates

    def action(self, action):
        return apply_action_transform(action, self.transform)


def wrap_for_training(env: gym.Env, action_transform: dict | None = None) -> gym.Env:
    """``PolicyAction`` if ``action_transform``."""
    if action_transform is not None:
        env = PolicyAction(env, action_transform)
    return env
