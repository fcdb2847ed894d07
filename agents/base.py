"""The agent protocol and the base class of the agents (their names: :mod:`.registry`).

Everything the runner runs, classical controller, human model or stable-baselines3 model, speaks
SB3's policy protocol::

    action, state = agent.predict(observation, state=None, episode_start=None, deterministic=True)
    agent.reset(seed=None)

so SB3's ``evaluate_policy`` runs classical and learned agents through the same code. Classical
agents also declare ``action_mode`` (the env's ``robot_action`` / ``human_action`` they emit).
Public ``predict`` validates and converts; the protected ``_act`` holds the control law.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from hri_games.errors import NonFiniteError
from hri_games.interface import ObservationLayout

__all__ = ["Agent", "Policy", "partner_action", "play_episode"]


@runtime_checkable
class Policy(Protocol):
    """SB3's protocol (``BasePolicy.predict`` / ``BaseAlgorithm.predict``) plus ``reset``."""

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]: ...


def partner_action(env_kwargs: dict, side: str, mode: str | None) -> dict[str, str]:
    """``{"<side>_action": mode}``: the env keyword that makes ``side``'s action mode the one of
    the model played on that side (its ``action_mode``; None: the model declares none, ``{}``).
    A different ``<side>_action`` in the user's ``env_kwargs`` contradicts the model: ValueError
    (the env would otherwise take the model's mode without a word)."""
    if mode is None:
        return {}
    key = f"{side}_action"
    if key in env_kwargs and env_kwargs[key] != mode:
        raise ValueError(
            f"{key}={env_kwargs[key]!r} contradicts the {side} model's action_mode {mode!r}; "
            f"leave {key} out (it follows the model)"
        )
    return {key: mode}


def play_episode(policy: Policy, env: Any, observation, *, deterministic: bool = True):
    """Play a single-agent Gymnasium env to the end of its episode from ``observation`` (the
    one its ``reset`` returned): ``policy.predict`` then ``env.step`` until terminated or
    truncated. Returns ``(summed reward, whether the episode ended terminated)``."""
    total, terminated, truncated = 0.0, False, False
    while not (terminated or truncated):
        action, _ = policy.predict(observation, deterministic=deterministic)
        observation, reward, terminated, truncated, _ = env.step(action)
        total += float(reward)
    return total, bool(terminated)


class Agent:
    """Base class of the classical agents: validation in ``predict``, the law in ``_act``.

    Subclasses set ``role`` ("robot" or "human"), ``action_mode`` and implement ``_act(obs)`` on a
    float64 observation of shape ``(N, n)``, returning ``(N, action_dim)`` actions in [-1, 1].
    Agents with memory (adaptive laws, delays) support ``N = 1`` only and say so.
    """

    role: str = "robot"
    action_mode: str = "force"
    batched: bool = True

    def __init__(self, *, m: int = 2) -> None:
        self.layout = ObservationLayout(m)  # checks m (a positive integer)
        self.m = self.layout.m

    @property
    def observation_size(self) -> int:
        """Expected observation length for this agent's role."""
        return self.layout.robot_size if self.role == "robot" else self.layout.human_size

    def reset(self, *, seed: int | None = None) -> None:
        """Start a new episode; ``seed`` seeds any randomness the agent has."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """SB3-style ``(action, state)`` for one ``(n,)`` or a batch ``(N, n)`` of observations."""
        batch, single = self._check_observation(observation)
        action = np.asarray(self._act(batch), dtype=np.float32)
        return (action[0] if single else action), state

    def _check_observation(self, observation) -> tuple[np.ndarray, bool]:
        """``(batch, single)``: the observation as a float64 ``(N, n)`` batch, validated."""
        if (
            isinstance(observation, tuple)
            and len(observation) == 2
            and isinstance(observation[1], dict)
        ):
            raise ValueError(
                f"{self._who()}.predict got an (obs, info) tuple: pass only the "
                "observation (did you forget to unpack env.reset()?)"
            )
        obs = np.asarray(observation, dtype=float)
        single = obs.ndim == 1
        batch = obs[None] if single else obs
        if batch.ndim != 2 or batch.shape[1] != self.observation_size:
            raise ValueError(
                f"{self._who()} ({self.role}) expects observations of shape "
                f"({self.observation_size},) or (N, {self.observation_size}), got {obs.shape}"
            )
        if not np.all(np.isfinite(batch)):
            raise NonFiniteError(f"{self._who()} got a non-finite observation: {obs}")
        if not self.batched and batch.shape[0] != 1:
            raise ValueError(f"{self._who()} keeps per-episode state: one env at a time")
        return batch, single

    def _who(self) -> str:
        """How errors name this agent."""
        return type(self).__name__

    def _act(self, obs: np.ndarray) -> np.ndarray:
        raise NotImplementedError
