"""Registered single-agent envs: a CoAssembly view with a named partner inside.

The envs package knows only the policy protocol (:class:`~hri_games.envs.views.SingleAgentView`,
:class:`~hri_games.envs.vector.CoAssemblyVectorEnv`); this module composes them with
:func:`~hri_games.agents.registry.make_human` / :func:`~hri_games.agents.registry.make_robot`.
They are the entry points of the Gymnasium ids registered by :func:`hri_games.register_envs`:

- ``hri_games/CoAssemblyRobot-v1``: the robot learns against ``human`` (default
  ``"corrective"``); defaults ``robot_action="stiffness"``, ``control_dt=0.01`` and
  ``randomize=True`` (a random scenario variant per episode, for learning);
  ``human_stiffness_range=(low, high)`` draws the human's stiffness ``K_h`` (N/m, both axes)
  uniformly per episode (single views only; ``human_kwargs`` then leaves out ``stiffness``).
- ``hri_games/CoAssemblyHuman-v1``: the human learns against ``robot`` (default
  ``"fixed_impedance"``); defaults ``human_action="impedance"``, ``control_dt=0.01``.

The partner's ``action_mode`` sets the env's action mode on its side (a contradicting
``human_action`` / ``robot_action`` is refused), and the partner is built
with ``dt=control_dt``. Views pickle as their factory arguments (SubprocVecEnv re-creates them).
"""

from __future__ import annotations

import numpy as np

from hri_games._validation import as_vector, check_seed
from hri_games.agents.base import partner_action
from hri_games.agents.registry import make_human, make_robot
from hri_games.envs.coassembly import CoAssemblyEnv
from hri_games.envs.config import VALID_KWARGS
from hri_games.envs.vector import CoAssemblyVectorEnv
from hri_games.envs.views import SingleAgentView

__all__ = ["human_vector_env", "human_view", "robot_vector_env", "robot_view"]

VIEW_DEFAULTS = {"control_dt": 0.01}
ROBOT_DEFAULTS = {**VIEW_DEFAULTS, "robot_action": "stiffness", "randomize": True}
HUMAN_DEFAULTS = {**VIEW_DEFAULTS, "human_action": "impedance"}
# Each entry point's own keywords (the rest go to the env; the vector env's own autoreset_mode
# passes through)
_ROBOT_SIDE = ("human", "human_kwargs", "deterministic_partner")
_HUMAN_SIDE = ("robot", "robot_kwargs", "deterministic_partner")


def _check_keywords(env_kwargs: dict, own: tuple[str, ...], env_id: str) -> None:
    """A name neither the entry point's nor the env's raises TypeError listing both (the env's
    own message would list only the env's, as if the entry point's were wrong too)."""
    unknown = sorted(set(env_kwargs) - set(VALID_KWARGS) - set(own))
    if unknown:
        raise TypeError(
            f"unknown keyword argument(s) {unknown} for {env_id}; valid: its own "
            f"{sorted(own)} and the CoAssembly env's {sorted(VALID_KWARGS)}"
        )


def _env_kwargs(defaults: dict, env_kwargs: dict, partner_side: str, partner) -> dict:
    """Defaults, then the user's keywords; the partner's side takes the partner's action mode."""
    mode = getattr(partner, "action_mode", None)
    return {**defaults, **env_kwargs, **partner_action(env_kwargs, partner_side, mode)}


def _control_dt(defaults: dict, env_kwargs: dict) -> float:
    value = env_kwargs.get("control_dt", defaults["control_dt"])
    return env_kwargs.get("physics_dt", 1e-3) if value is None else value


class _StiffnessRandomizedHuman:
    """A named human re-made every episode with ``stiffness ~ U(low, high)`` N/m (both axes)."""

    def __init__(self, name: str, kwargs: dict, stiffness_range) -> None:
        values = as_vector(stiffness_range, "human_stiffness_range", 2)  # finite, strict types
        low, high = float(values[0]), float(values[1])
        if not 0.0 < low <= high:
            raise ValueError(
                f"human_stiffness_range must satisfy 0 < low <= high, got {stiffness_range!r}"
            )
        if "stiffness" in kwargs:  # it would be overwritten by the draws: say so
            raise ValueError(
                f"human_kwargs stiffness={kwargs['stiffness']!r} contradicts "
                f"human_stiffness_range={stiffness_range!r}, which draws the stiffness per "
                "episode: give one of them"
            )
        self.name, self.kwargs, self.range = name, kwargs, (low, high)
        self._rng = np.random.default_rng()
        self.model = make_human(name, **{**kwargs, "stiffness": low})
        self.action_mode = self.model.action_mode

    @property
    def stiffness(self):
        return self.model.stiffness

    def reset(self, *, seed=None) -> None:
        if check_seed(seed, sequence=False) is not None:
            self._rng = np.random.default_rng(seed)
        stiffness = float(self._rng.uniform(*self.range))
        self.model = make_human(self.name, **{**self.kwargs, "stiffness": stiffness})
        # A new model each episode: seed it from this stream, so episodes stay reproducible.
        self.model.reset(seed=int(self._rng.integers(2**31)))

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return self.model.predict(observation, state, episode_start, deterministic)


def _human(human: str, human_kwargs: dict | None, dt: float, stiffness_range=None):
    kwargs = {"dt": dt, **(human_kwargs or {})}
    if stiffness_range is not None:
        return _StiffnessRandomizedHuman(human, kwargs, stiffness_range)
    return make_human(human, **kwargs)


def robot_view(
    *, human: str = "corrective", human_kwargs: dict | None = None,
    human_stiffness_range=None, deterministic_partner: bool = True, **env_kwargs,
) -> SingleAgentView:  # fmt: skip
    """``hri_games/CoAssemblyRobot-v1``: the robot's view, a named human inside (module doc)."""
    _check_keywords(env_kwargs, (*_ROBOT_SIDE, "human_stiffness_range"), "CoAssemblyRobot-v1")
    factory_kwargs = dict(
        human=human, human_kwargs=human_kwargs, human_stiffness_range=human_stiffness_range,
        deterministic_partner=deterministic_partner, **env_kwargs,
    )  # fmt: skip
    partner = _human(human, human_kwargs, _control_dt(ROBOT_DEFAULTS, env_kwargs),
                     human_stiffness_range)  # fmt: skip
    env = CoAssemblyEnv(**_env_kwargs(ROBOT_DEFAULTS, env_kwargs, "human", partner))
    return SingleAgentView(env, "robot", partner, deterministic_partner=deterministic_partner,
                           recreate=(robot_view, factory_kwargs))  # fmt: skip


def human_view(
    *, robot: str = "fixed_impedance", robot_kwargs: dict | None = None,
    deterministic_partner: bool = True, **env_kwargs,
) -> SingleAgentView:  # fmt: skip
    """``hri_games/CoAssemblyHuman-v1``: the human's view, a named robot inside (module doc)."""
    _check_keywords(env_kwargs, _HUMAN_SIDE, "CoAssemblyHuman-v1")
    factory_kwargs = dict(robot=robot, robot_kwargs=robot_kwargs,
                          deterministic_partner=deterministic_partner, **env_kwargs)  # fmt: skip
    dt = _control_dt(HUMAN_DEFAULTS, env_kwargs)
    partner = make_robot(robot, **{"dt": dt, **(robot_kwargs or {})})
    env = CoAssemblyEnv(**_env_kwargs(HUMAN_DEFAULTS, env_kwargs, "robot", partner))
    return SingleAgentView(env, "human", partner, deterministic_partner=deterministic_partner,
                           recreate=(human_view, factory_kwargs))  # fmt: skip


def robot_vector_env(
    num_envs: int, *, human: str = "corrective", human_kwargs: dict | None = None,
    deterministic_partner: bool = True, **env_kwargs,
) -> CoAssemblyVectorEnv:  # fmt: skip
    """Vector entry point of ``hri_games/CoAssemblyRobot-v1`` (point backend, batched human)."""
    if env_kwargs.pop("human_stiffness_range", None) is not None:
        raise ValueError(
            "human_stiffness_range is not supported by the native vector env (one batched human "
            "model); use vectorization_mode='sync'"
        )
    _check_keywords(
        env_kwargs, (*_ROBOT_SIDE, "autoreset_mode"), "the CoAssemblyRobot-v1 vector env"
    )
    partner = _human(human, human_kwargs, _control_dt(ROBOT_DEFAULTS, env_kwargs))
    kwargs = _env_kwargs(ROBOT_DEFAULTS, env_kwargs, "human", partner)
    return CoAssemblyVectorEnv(num_envs, "robot", partner,
                               deterministic_partner=deterministic_partner, **kwargs)  # fmt: skip


def human_vector_env(
    num_envs: int, *, robot: str = "fixed_impedance", robot_kwargs: dict | None = None,
    deterministic_partner: bool = True, **env_kwargs,
) -> CoAssemblyVectorEnv:  # fmt: skip
    """Vector entry point of ``hri_games/CoAssemblyHuman-v1`` (point backend, batched robot)."""
    _check_keywords(
        env_kwargs, (*_HUMAN_SIDE, "autoreset_mode"), "the CoAssemblyHuman-v1 vector env"
    )
    dt = _control_dt(HUMAN_DEFAULTS, env_kwargs)
    partner = make_robot(robot, **{"dt": dt, **(robot_kwargs or {})})
    kwargs = _env_kwargs(HUMAN_DEFAULTS, env_kwargs, "robot", partner)
    return CoAssemblyVectorEnv(num_envs, "human", partner,
                               deterministic_partner=deterministic_partner, **kwargs)  # fmt: skip
