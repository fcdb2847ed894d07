"""The two-agent game as the co-trainer sees it: a PettingZoo ParallelEnv over CoAssembly.

:class:`CoTrainingEnv` exposes the ``learners`` (``("robot", "human")`` for co-training / self-
play of both, or one of them) and plays the other agent itself with a project agent: a fixed
``partner`` (any registered name, e.g. ``make_human("corrective")``, or a co-trained policy) or
a ``population`` whose member is drawn per episode from the env's seeded generator. What the
learners see and get, each a documented choice saved in the checkpoint's config:

- ``observation / observation_scale`` (:func:`observation_scale`): forces are divided by 10 N
  so that every entry is O(1) (positions in m and velocities in m/s already are);
- the robot acts through ``action_transform`` (default: the log-stiffness scale of
  :func:`hri_games.agents.learned.apply_action_transform`, 10-3000 N/m);
- rewards ``reward_scale *`` the env's rewards, which include the env's ``termination_penalty``
  on the step a safety limit ends the episode (rewards are negative costs: without the penalty
  ending the episode early is the cheapest policy; measured: RLlib then collapses to 2-step
  episodes).

Seeding: ``reset(seed=s)`` reseeds the generator that draws the population member, the
partner's seed and the env's seed; ``reset()`` continues it. Nothing here imports Ray.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from hri_games.agents.base import partner_action
from hri_games.agents.learned import apply_action_transform
from hri_games.agents.registry import make_human, make_robot
from hri_games.interface import MAX_HUMAN_FORCE, ObservationLayout

__all__ = ["AGENTS", "DEFAULT_ACTION_TRANSFORM", "CoTrainingEnv", "make_game", "observation_scale"]

AGENTS = ("robot", "human")
FORCE_SCALE = MAX_HUMAN_FORCE / 10.0  # N: the interaction forces of the task are tens of N
DEFAULT_ACTION_TRANSFORM = {"name": "log_stiffness", "low": 10.0, "high": 3000.0}


def make_game(**kwargs) -> ParallelEnv:
    """The project's CoAssembly ParallelEnv."""
    from hri_games.envs import coassembly_v1

    return coassembly_v1.parallel_env(**kwargs)


def observation_scale(role: str, m: int = 2) -> np.ndarray:
    """Divisors of the ``role``'s observation entries: ``FORCE_SCALE`` for ``f_measured``, 1."""
    layout = ObservationLayout(m)
    size = layout.robot_size if role == "robot" else layout.human_size
    scale = np.ones(size)
    scale[layout.slices["f_measured"]] = FORCE_SCALE
    return scale


def _build(role: str, name: str, kwargs: dict, dt: float):
    """A partner by registered name, or ``"cotrained"`` with ``path``: an exported policy."""
    if name == "cotrained":
        from hri_games.agents.cotrained import load

        if set(kwargs) != {"path"}:
            raise ValueError(f"partner 'cotrained' takes exactly path=..., got {sorted(kwargs)}")
        return load(kwargs["path"], role)
    make = make_robot if role == "robot" else make_human
    return make(name, dt=dt, **kwargs)


class CoTrainingEnv(ParallelEnv):
    """CoAssembly with ``learners`` exposed and the other agent played inside (module doc).

    Args:
        learners: the agents the trainer controls, a non-empty subset of ``("robot", "human")``.
        partner: ``{"name": ..., "kwargs": {...}}``, the fixed agent for the other role.
        population: members ``{"label", "name", "kwargs", "weight"}`` for the other role, one
            drawn per episode (:func:`hri_games.agents.zoo.zoo_members` builds them).
        env_kwargs: CoAssembly keyword arguments (backend, scenario, game, control_dt, ...); the
            other agent's ``<role>_action`` follows its partners' ``action_mode`` (a different
            one given here is refused).
        action_transform: the robot learner's action parametrisation (None: the env's).
        reward_scale: rewards are the env's times this (module doc).
    """

    metadata: ClassVar[dict] = {"name": "hri_games_cotraining", "render_modes": [],
                                "is_parallelizable": True}  # fmt: skip

    def __init__(
        self,
        *,
        learners=AGENTS,
        partner: dict | None = None,
        population: list[dict] | None = None,
        env_kwargs: dict | None = None,
        action_transform: dict | None = DEFAULT_ACTION_TRANSFORM,
        reward_scale: float = 1.0,
    ) -> None:
        learners = tuple(learners)
        if not learners or set(learners) - set(AGENTS) or len(set(learners)) != len(learners):
            raise ValueError(f"learners must be a non-empty subset of {AGENTS}, got {learners!r}")
        others = [a for a in AGENTS if a not in learners]
        if others and (partner is None) == (population is None):
            raise ValueError(
                f"the {others[0]} is not learning: give exactly one of partner or population"
            )
        if not others and (partner is not None or population is not None):
            raise ValueError("both agents learn (self-play): partner and population must be None")
        if not float(reward_scale) > 0:
            raise ValueError(f"reward_scale must be > 0, got {reward_scale!r}")
        self.learners, self.other = learners, (others[0] if others else None)
        self.reward_scale = float(reward_scale)
        self.action_transform = action_transform if "robot" in learners else None
        kwargs = dict(env_kwargs or {})
        dt = kwargs.get("control_dt") or kwargs.get("physics_dt") or 1e-3
        members: list[dict] = []
        if self.other is not None:
            members = population or [{**(partner or {}), "label": "partner"}]
        self.labels: list[str] = [str(m.get("label", m["name"])) for m in members]
        other = self.other or ""  # no members when both learn
        self.partners = [_build(other, m["name"], m.get("kwargs", {}), dt) for m in members]
        weights = np.array([float(m.get("weight", 1.0)) for m in members])
        self._p = weights / weights.sum() if members else None
        if self.partners:
            found = {lab: getattr(p, "action_mode", None) for lab, p in
                     zip(self.labels, self.partners, strict=True)}  # fmt: skip
            modes = set(found.values())
            if len(modes) != 1 or None in modes:
                raise ValueError(f"the {self.other} partners must share an action_mode: {found}")
            kwargs.update(partner_action(kwargs, other, modes.pop()))
        self.game = make_game(**kwargs)
        self.config = self.game.config
        self.possible_agents = list(learners)
        self.agents: list[str] = []
        m = self.config.m
        self._scale = {a: observation_scale(a, m) for a in AGENTS}
        self._observation_spaces = {
            a: spaces.Box(-np.inf, np.inf, self.game.observation_space(a).shape, np.float32)
            for a in learners
        }
        self._action_spaces = {a: self.game.action_space(a) for a in learners}
        self._rng = np.random.default_rng()
        self._partner: Any = None
        self._partner_obs = None
        self.member: int | None = None

    def observation_space(self, agent: str):
        return self._observation_spaces[agent]

    def action_space(self, agent: str):
        return self._action_spaces[agent]

    def _scaled(self, observations: dict) -> dict[str, np.ndarray]:
        self._partner_obs = observations.get(self.other)
        return {a: (observations[a] / self._scale[a]).astype(np.float32) for a in self.learners}

    def reset(self, seed=None, options=None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        game_seed = int(self._rng.integers(2**31 - 1))
        if self.partners:
            self.member = int(self._rng.choice(len(self.partners), p=self._p))
            self._partner = self.partners[self.member]
            if hasattr(self._partner, "reset"):
                self._partner.reset(seed=int(self._rng.integers(2**31 - 1)))
        observations, infos = self.game.reset(seed=game_seed, options=options)
        self.agents = list(self.learners)
        infos = {a: {**infos[a], "member": self.member} for a in self.learners}
        return self._scaled(observations), infos

    def step(self, actions: dict):
        missing = set(self.agents) - set(actions)
        if missing or set(actions) - set(self.agents):
            raise ValueError(f"actions must have the agents {self.agents}, got {sorted(actions)}")
        joint: dict[str, Any] = dict(actions)
        if "robot" in joint and self.action_transform is not None:
            joint["robot"] = apply_action_transform(joint["robot"], self.action_transform)
        if self.other is not None:
            joint[self.other], _ = self._partner.predict(self._partner_obs, deterministic=True)
        observations, rewards, terminations, truncations, infos = self.game.step(joint)
        out_rewards = {a: self.reward_scale * rewards[a] for a in self.learners}
        if not self.game.agents:
            self.agents = []
        pick = lambda d: {a: d[a] for a in self.learners}  # noqa: E731
        return (self._scaled(observations), out_rewards, pick(terminations), pick(truncations),
                pick(infos))  # fmt: skip

    def close(self) -> None:
        self.game.close()
