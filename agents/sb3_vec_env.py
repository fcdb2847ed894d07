"""The package's native vector env as a stable-baselines3 ``VecEnv`` (``vec_env="native"``)."""

from __future__ import annotations

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import VecEnv

from hri_games.agents.learned import apply_action_transform

__all__ = ["SB3VectorEnv", "as_sb3_vec_env"]


class SB3VectorEnv(VecEnv):
    """An SB3 ``VecEnv`` over a ``gymnasium.vector.VectorEnv`` with same-step autoreset (SB3's
    convention: the step that ends an episode returns the reset observation, the last one in
    ``info["terminal_observation"]``); ``seed(s)`` then seeds sub-env ``i`` with ``s + i``.
    ``action_transform`` as :func:`hri_games.agents.populations.wrap_for_training`."""

    def __init__(self, venv, action_transform: dict | None = None) -> None:
        mode = venv.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        if mode != AutoresetMode.SAME_STEP:
            raise ValueError(
                f"vec_env='native' needs a vector env with same-step autoreset (SB3 stores "
                f"the reset observation with the final step), got {mode!r}: next-step "
                "autoreset would feed SB3 one bogus transition per episode; use "
                "vec_env='dummy' or 'subproc'"
            )
        self.venv = venv
        self.transform = action_transform
        self.render_mode = None
        super().__init__(venv.num_envs, venv.single_observation_space,
                         venv.single_action_space)  # fmt: skip

    def reset(self):
        seed = None if self._seeds[0] is None else [int(s) for s in self._seeds]
        obs, _ = self.venv.reset(seed=seed)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions) -> None:
        self._actions = apply_action_transform(actions, self.transform)

    def step_wait(self):
        obs, reward, terminated, truncated, info = self.venv.step(self._actions)
        dones = np.asarray(terminated) | np.asarray(truncated)
        infos = [{"TimeLimit.truncated": bool(tr and not te)}
                 for te, tr in zip(terminated, truncated, strict=True)]  # fmt: skip
        for i in np.flatnonzero(dones):
            infos[i]["terminal_observation"] = info["final_obs"][i]
        return obs, np.asarray(reward, dtype=np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name, indices=None):
        return [getattr(self, attr_name, None)] * len(self._get_indices(indices))

    def set_attr(self, attr_name, value, indices=None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name, *args, indices=None, **kwargs):
        raise NotImplementedError(f"env_method({method_name!r}) on a native vector env")

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * len(self._get_indices(indices))


def as_sb3_vec_env(venv, action_transform: dict | None = None) -> SB3VectorEnv:
    """:class:`SB3VectorEnv` over ``venv`` (kept for the old name)."""
    return SB3VectorEnv(venv, action_transform)
