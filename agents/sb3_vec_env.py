"""A Gymnasium vector env with same-step autoreset as a stable-baselines3 ``VecEnv``.

:class:`SB3VectorEnv` is what ``vec_env="native"`` trains on: the package's native vector env
(:class:`~hri_games.envs.vector.CoAssemblyVectorEnv`, ``autoreset_mode=AutoresetMode.SAME_STEP``)
seen through SB3's ``VecEnv`` contract, transition for transition what SB3's ``DummyVecEnv`` of
the single views gives (tested): ``reset()`` returns the observations (the reset infos go to
``reset_infos``); ``step_wait()`` returns ``(obs, rewards, dones, infos)``, ``infos`` a list of
one dict per sub-env, the env's info keys plus ``"TimeLimit.truncated"``; the step that ends an
episode returns the reset observation, the final one in ``infos[i]["terminal_observation"]`` and
the final info in ``infos[i]`` (its reset info in ``reset_infos[i]``), as ``DummyVecEnv`` does.

It also wraps Gymnasium's own ``SyncVectorEnv`` / ``AsyncVectorEnv`` in same-step mode. Seeding as
SB3's vec envs: ``seed(s)`` seeds sub-env ``i`` with ``s + i`` at the next ``reset()``;
``seed(None)`` draws ``s`` from fresh OS entropy (not numpy's global generator).

``get_attr`` / ``set_attr`` / ``env_method`` / ``env_is_wrapped`` reach the sub-envs of a vector
env that has them (``SyncVectorEnv``'s ``envs``). The native vector env has no sub-env objects:
its sub-envs share one configuration, so ``get_attr`` reads the vector env's attribute for every
index, ``set_attr`` sets it on the vector env (for all indices only), and ``env_method`` raises
``NotImplementedError`` (call the method on :attr:`SB3VectorEnv.venv`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.env_util import is_wrapped
from stable_baselines3.common.vec_env import VecEnv

from hri_games.agents.learned import apply_action_transform
from hri_games.seeding import fresh_seed

__all__ = ["SB3VectorEnv"]

_FINAL_KEYS = ("final_obs", "final_info")


def split_infos(batched: dict, num_envs: int) -> list[dict]:
    """Gymnasium's batched infos (``key`` arrays with ``_key`` masks) as one dict per sub-env,
    the types a single env gives: 1-D numeric arrays as Python numbers, other arrays as rows."""
    keys, columns, partial = [], [], []
    for key, value in batched.items():
        if key.startswith("_") or key in _FINAL_KEYS:
            continue
        if isinstance(value, dict):
            column = split_infos(value, num_envs)
        elif isinstance(value, np.ndarray) and value.ndim == 1 and value.dtype != object:
            column = value.tolist()
        else:
            column = list(value)
        mask = batched.get("_" + key)
        if mask is None or mask.all():
            keys.append(key)
            columns.append(column)
        else:
            partial.append((key, column, np.flatnonzero(mask)))
    infos = [dict(zip(keys, row, strict=True)) for row in zip(*columns, strict=True)]
    if not columns:
        infos = [{} for _ in range(num_envs)]
    for key, column, rows in partial:
        for i in rows:
            infos[i][key] = column[i]
    return infos


class SB3VectorEnv(VecEnv):
    """SB3 ``VecEnv`` over a same-step-autoreset ``gymnasium.vector.VectorEnv`` (module doc).

    Args:
        venv: the vector env; its ``metadata["autoreset_mode"]`` must be ``SAME_STEP``.
        action_transform: the policy's action parametrisation, applied in ``step_async``, as
            :func:`hri_games.agents.populations.wrap_for_training` does for single views.
    """

    def __init__(self, venv, action_transform: dict | None = None) -> None:
        mode = venv.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        if mode != AutoresetMode.SAME_STEP:
            raise ValueError(
                f"vec_env='native' needs a vector env with same-step autoreset (SB3 stores "
                f"the reset observation with the final step), got {mode!r}: next-step "
                "autoreset would feed SB3 one bogus transition per episode; make it with "
                "autoreset_mode=AutoresetMode.SAME_STEP, or use vec_env='dummy' or 'subproc'"
            )
        self.venv = venv
        self.transform = action_transform
        self._envs = getattr(venv, "envs", None)  # SyncVectorEnv's sub-envs; None: native
        self.render_mode = getattr(venv, "render_mode", None)
        super().__init__(venv.num_envs, venv.single_observation_space,
                         venv.single_action_space)  # fmt: skip
        self._actions: np.ndarray | None = None

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seeds ``seed + i`` at the next ``reset()``; ``None``: ``seed`` from fresh entropy."""
        if seed is None:
            seed = fresh_seed(2**31 - self.num_envs)
        return super().seed(int(seed))

    def reset(self):
        seed = None if self._seeds[0] is None else [int(s) for s in self._seeds]  # seed(): all
        options = [o or {} for o in self._options]
        if any(o != options[0] for o in options):
            raise ValueError(
                "set_options: the vector env resets every sub-env with the same options; got "
                "different options per sub-env"
            )
        obs, info = self.venv.reset(seed=seed, options=options[0] or None)
        self.reset_infos = split_infos(info, self.num_envs)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions) -> None:
        self._actions = apply_action_transform(actions, self.transform)

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async(actions)")
        actions, self._actions = self._actions, None
        obs, reward, terminated, truncated, info = self.venv.step(actions)
        terminated, truncated = np.asarray(terminated), np.asarray(truncated)
        dones = terminated | truncated
        infos = split_infos(info, self.num_envs)
        ended = np.flatnonzero(dones)
        if len(ended):
            final = split_infos(info["final_info"], self.num_envs)
            for i in ended:
                self.reset_infos[i] = infos[i]
                infos[i] = final[i]
                infos[i]["terminal_observation"] = info["final_obs"][i]
        for item, te, tr in zip(infos, terminated.tolist(), truncated.tolist(), strict=True):
            item["TimeLimit.truncated"] = tr and not te
        return obs, np.asarray(reward, dtype=np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def _native(self, what: str, indices) -> list[int]:
        idx = list(self._get_indices(indices))
        if self._envs is None and what == "set_attr" and sorted(idx) != list(range(self.num_envs)):
            raise ValueError(
                f"indices: the native vector env's sub-envs share one {what}; set it for all "
                f"(indices=None), got {indices!r}"
            )
        return idx

    def get_attr(self, attr_name: str, indices=None) -> list:
        idx = self._native("get_attr", indices)
        if self._envs is None:
            if attr_name == "render_mode":
                return [self.render_mode] * len(idx)
            return [getattr(self.venv, attr_name)] * len(idx)
        return [self._envs[i].get_wrapper_attr(attr_name) for i in idx]

    def set_attr(self, attr_name: str, value, indices=None) -> None:
        idx = self._native("set_attr", indices)
        if self._envs is None:
            setattr(self.venv, attr_name, value)
            return
        for i in idx:
            setattr(self._envs[i], attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list:
        idx = self._native("env_method", indices)
        if self._envs is None:
            raise NotImplementedError(
                f"env_method({method_name!r}): the native vector env has no sub-env objects; "
                "call the method on SB3VectorEnv.venv (the vector env)"
            )
        return [
            self._envs[i].get_wrapper_attr(method_name)(*method_args, **method_kwargs) for i in idx
        ]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        idx = self._native("env_is_wrapped", indices)
        if self._envs is None:
            return [False] * len(idx)
        return [is_wrapped(self._envs[i], wrapper_class) for i in idx]

    def get_images(self) -> list:
        if self._envs is None:
            return [None] * self.num_envs
        return [env.render() for env in self._envs]
