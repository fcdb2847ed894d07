"""Train the learned baselines: stable-baselines3 PPO, SAC or TD3 on a CoAssembly single-agent view.

Python API (the shipped PPO robot; its exact command is in ``agents/checkpoints/README.md``)::

    from hri_games.agents.training import train
    result = train("ppo", "hri_games/CoAssemblyRobot-v1", {}, total_timesteps=400_000, seed=0,
                   n_envs=4, population="default",
                   action_transform={"name": "log_stiffness", "low": 10.0, "high": 3000.0},
                   out="agents/checkpoints/ppo_robot")

Command line: ``hri-games train --help`` (:func:`main`).

Every run writes ``<out>.zip`` (the SB3 model) and ``<out>.json``
(:mod:`hri_games.agents.checkpoint_config`); :mod:`hri_games.agents.learned` loads the pair.
Partners and training wrappers: :mod:`hri_games.agents.populations`; the native vector env as an
SB3 ``VecEnv``: :mod:`hri_games.agents.sb3_vec_env`.

What the learner sees, beyond the paper's task (each a documented choice, saved in the config):

- Observations normalised by SB3's ``VecNormalize`` (positions in m, forces in N differ by
  orders of magnitude), rewards too (``-cost dt`` is about 1e-3 per step), for training only.
- ``population``: the partner drawn per episode (:class:`HumanPopulationEnv`): by default
  corrective humans (case 2, randomised target, timing and arm stiffness) and passive ones.
- ``termination_penalty``: the env's own keyword (its spec page, Rewards), passed through;
  ``None`` keeps the env's default (``"auto"``: a safety stop never pays).
- ``action_transform``: e.g. a log-stiffness scale for the robot (``learned.
  apply_action_transform``); the loaded agent applies it too and emits the env's actions.

Determinism: the same arguments and seed give identical parameters on one machine (SB3 seeds
torch, numpy and the envs; env ``i`` of ``n_envs`` starts from ``seed + i``, the evaluation env
from ``seed + EVAL_SEED_OFFSET``); the CLI runs torch on one thread (``--torch-threads``).
SB3 itself seeds and draws from numpy's global generator (replay sampling, TD3's action noise);
the code here uses only the generators it is given.
"""

from __future__ import annotations

import copy
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

from hri_games._validation import check_count
from hri_games.agents.checkpoint_config import (
    checkpoint_config,
    learner_of,
    save_checkpoint,
    train_command,
)
from hri_games.agents.hyperparams import get_hyperparams, sb3_algorithm
from hri_games.agents.populations import HumanPopulationEnv, population_spec, wrap_for_training
from hri_games.seeding import fresh_seed

__all__ = [
    "EVAL_SEED_OFFSET",
    "VEC_ENVS",
    "TrainResult",
    "make_training_env",
    "train",
]

VEC_ENVS = ("dummy", "subproc", "native")
EVAL_SEED_OFFSET = 1_000_000  # evaluation envs never share a seed stream with training envs


@dataclass
class TrainResult:
    """What ``train`` returns: the model, its config (as saved), the observation normaliser (a
    ``VecNormalize`` whose envs are closed) and the files written."""

    model: Any
    config: dict
    vec_normalize: Any
    model_path: Path | None
    config_path: Path | None


def make_training_env(
    env_id: str,
    env_kwargs: dict | None,
    *,
    n_envs: int,
    seed: int,
    vec_env: str = "dummy",
    population: str | list | None = None,
    termination_penalty: float | str | None = None,
    action_transform: dict | None = None,
):
    """The SB3 ``VecEnv`` of a run (Monitor-wrapped, not normalised); env ``i`` seeded ``seed + i``.

    ``population`` draws the partner per episode (:class:`HumanPopulationEnv`); it needs
    ``vec_env`` "dummy" or "subproc" (the native vector env holds one partner for all its envs).
    ``termination_penalty``: the env keyword (None: the env's default); ``action_transform``:
    :func:`wrap_for_training`.
    """
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    from hri_games.agents.sb3_vec_env import SB3VectorEnv  # imports SB3 (and torch)

    if vec_env not in VEC_ENVS:
        raise ValueError(f"vec_env must be one of {VEC_ENVS}, got {vec_env!r}")
    n_envs = check_count(n_envs, "n_envs")
    env_kwargs = dict(env_kwargs or {})
    if termination_penalty is not None:
        env_kwargs["termination_penalty"] = termination_penalty
    if vec_env == "native":
        if population is not None:
            raise ValueError(
                "population needs vec_env='dummy' or 'subproc': the native vector env holds "
                "one partner model for all its envs"
            )
        venv = gym.make_vec(env_id, num_envs=n_envs, vectorization_mode="vector_entry_point",
                            autoreset_mode=AutoresetMode.SAME_STEP, **env_kwargs)  # fmt: skip
        adapter = SB3VectorEnv(venv, action_transform)
        adapter.seed(seed)
        return VecMonitor(adapter)
    factory: str | type[HumanPopulationEnv] = env_id
    kwargs: dict[str, Any] = env_kwargs
    if population is not None:
        factory = HumanPopulationEnv
        kwargs = {"env_id": env_id, "env_kwargs": env_kwargs, "population": population}
    return make_vec_env(
        factory, n_envs=n_envs, seed=seed, env_kwargs=kwargs,
        vec_env_cls=SubprocVecEnv if vec_env == "subproc" else DummyVecEnv,
        wrapper_class=wrap_for_training,
        wrapper_kwargs={"action_transform": action_transform},
    )  # fmt: skip


def _hyperparams(algo: str, overrides: dict | None, n_actions: int) -> tuple[dict, dict]:
    """(saved config, SB3 constructor kwargs): TD3's ``action_noise_std`` becomes an object."""
    config = get_hyperparams(algo)
    for key, value in (overrides or {}).items():
        if key == "policy_kwargs":
            config["policy_kwargs"] = {**config.get("policy_kwargs", {}), **value}
        else:
            config[key] = value
    # A deep copy: SB3 writes into policy_kwargs (e.g. use_sde), the saved config must not change.
    kwargs = copy.deepcopy({k: v for k, v in config.items() if k != "action_noise_std"})
    if "action_noise_std" in config:
        from stable_baselines3.common.noise import NormalActionNoise

        sigma = float(config["action_noise_std"]) * np.ones(n_actions)
        kwargs["action_noise"] = NormalActionNoise(np.zeros(n_actions), sigma)
    return config, kwargs


def progress_callback():
    """A tqdm progress bar over the run's timesteps, on stderr (stdout stays machine-readable;
    SB3's own bar needs ``rich`` and writes to stdout)."""
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm.auto import tqdm

    class _Tqdm(BaseCallback):
        def _on_training_start(self) -> None:
            total = self.locals["total_timesteps"] - self.model.num_timesteps
            self.bar = tqdm(total=total, unit="step", desc="train")

        def _on_step(self) -> bool:
            self.bar.update(self.training_env.num_envs)
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    return _Tqdm()


def _callbacks(eval_env, eval_freq: int, n_envs: int, n_eval_episodes: int, progress_bar: bool):
    """EvalCallback (its results recorded in ``history``) and the progress bar."""
    from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

    history: dict[str, list] = {"timesteps": [], "mean_return": []}

    class _Record(BaseCallback):  # called by EvalCallback after each evaluation
        def _on_step(self) -> bool:
            evaluation = self.parent
            assert isinstance(evaluation, EvalCallback)  # the callback_after_eval of one
            history["timesteps"].append(int(evaluation.num_timesteps))
            history["mean_return"].append(float(evaluation.last_mean_reward))
            return True

    callbacks = []
    if eval_freq > 0:
        callbacks.append(
            EvalCallback(
                eval_env,
                callback_after_eval=_Record(),
                n_eval_episodes=n_eval_episodes,
                eval_freq=max(eval_freq // n_envs, 1),  # SB3 counts calls, one per vector step
                deterministic=True,
                verbose=0,
            )
        )
    if progress_bar:
        callbacks.append(progress_callback())
    return callbacks, history


def _console_logger(verbose: int):
    """An SB3 logger that writes no files (stdout at ``verbose >= 1``, else nothing).

    Without a logger of its own, ``learn`` calls SB3's ``configure``, which creates an empty
    folder ``SB3-<date>`` in the system temp folder on every call, even when it logs nothing.
    """
    from stable_baselines3.common.logger import HumanOutputFormat, Logger

    return Logger(folder=None, output_formats=[HumanOutputFormat(sys.stdout)] if verbose else [])


def _check_tensorboard(tensorboard_log) -> None:
    if tensorboard_log is None:
        return
    try:
        import tensorboard  # noqa: F401
    except ImportError as err:
        raise ImportError(
            "tensorboard_log needs TensorBoard: pip install 'hri-games[tensorboard]'"
        ) from err


def train(
    algo: str,
    env_id: str,
    env_kwargs: dict | None = None,
    total_timesteps: int = 100_000,
    seed: int | None = None,
    n_envs: int = 1,
    vec_env: str = "dummy",
    eval_freq: int = 0,
    tensorboard_log: str | None = None,
    out: str | Path | None = None,
    *,
    population: str | list | None = None,
    termination_penalty: float | str | None = None,
    action_transform: dict | None = None,
    hyperparams: dict | None = None,
    n_eval_episodes: int = 5,
    progress_bar: bool = False,
    verbose: int = 0,
) -> TrainResult:
    """Train ``algo`` ("ppo" | "sac" | "td3") on ``gym.make(env_id, **env_kwargs)``.

    Args:
        algo: SB3 algorithm; defaults from ``hri_games.agents.hyperparams``.
        env_id: a registered Gymnasium id, e.g. ``hri_games/CoAssemblyRobot-v1``.
        env_kwargs: the view's keyword arguments (``robot_action``, ``human``, ...).
        total_timesteps: env steps summed over the ``n_envs`` envs.
        seed: seeds SB3 (torch, numpy), env ``i`` with ``seed + i``, the evaluation env with
            ``seed + EVAL_SEED_OFFSET``. None draws a fresh one (recorded in the config).
        n_envs: parallel envs; ``vec_env`` "dummy" | "subproc" (SB3 ``make_vec_env``) or
            "native" (the package's vector env via ``gymnasium.make_vec`` with
            ``autoreset_mode=SAME_STEP``, through :class:`~hri_games.agents.sb3_vec_env.
            SB3VectorEnv`: point backend, a batched partner, no ``population``).
        eval_freq: env steps between ``EvalCallback`` evaluations (0: none); evaluation runs
            on the env's reward (unnormalised), deterministic actions.
        tensorboard_log: a directory for TensorBoard logs (needs the ``tensorboard`` extra).
        out: path prefix: writes ``<out>.zip`` and ``<out>.json`` (None writes nothing).
        population: partners drawn per episode, a name in ``POPULATIONS`` or a member list
            (:class:`HumanPopulationEnv`); member kwargs override ``env_kwargs``.
        termination_penalty: the env's ``termination_penalty`` keyword (None: its default,
            ``"auto"``); evaluation uses the same env, so it sees the same rewards.
        action_transform: the policy's action parametrisation, e.g. ``{"name":
            "log_stiffness", "low": 10.0, "high": 3000.0}`` (``learned.apply_action_transform``);
            saved with the checkpoint, applied by the loaded agent too.
        hyperparams: overrides of the per-algorithm defaults (``policy_kwargs`` merged).
        n_eval_episodes: episodes per evaluation.
        progress_bar: a progress bar over ``total_timesteps``.
    """
    from stable_baselines3.common.vec_env import VecNormalize

    algorithm = sb3_algorithm(algo)
    _check_tensorboard(tensorboard_log)
    if (
        isinstance(total_timesteps, bool)
        or not isinstance(total_timesteps, int)
        or (total_timesteps < 1)
    ):
        raise ValueError(f"total_timesteps must be a positive int, got {total_timesteps!r}")
    if seed is None:  # no fixed default seed: draw one and record it with the checkpoint
        seed = fresh_seed(2**31 - 1 - EVAL_SEED_OFFSET)
    run: dict[str, Any] = {
        "algo": algo, "env_id": env_id, "env_kwargs": dict(env_kwargs or {}),
        "total_timesteps": total_timesteps, "seed": seed, "n_envs": n_envs, "vec_env": vec_env,
        "eval_freq": eval_freq, "n_eval_episodes": n_eval_episodes,
        "population": None if population is None else population_spec(population),
        "termination_penalty": termination_penalty, "action_transform": action_transform,
    }  # fmt: skip
    learner = learner_of(run)
    if action_transform is not None and (learner["role"], learner["action_mode"]) != (
        "robot", "stiffness",
    ):  # fmt: skip
        raise ValueError(
            f"action_transform {action_transform.get('name')!r}: log_stiffness needs the robot's "
            f"stiffness action mode, the learner is the {learner['role']} in "
            f"{learner['action_mode']!r} mode"
        )
    env = make_training_env(
        env_id, run["env_kwargs"], n_envs=n_envs, seed=seed, vec_env=vec_env,
        population=population, termination_penalty=termination_penalty,
        action_transform=action_transform,
    )  # fmt: skip
    config, kwargs = _hyperparams(algo, hyperparams, int(np.prod(env.action_space.shape)))
    env = VecNormalize(env, norm_obs=True, norm_reward=True, gamma=config.get("gamma", 0.99))
    eval_env = None
    if eval_freq > 0:
        eval_env = make_training_env(
            env_id, run["env_kwargs"], n_envs=1, seed=seed + EVAL_SEED_OFFSET,
            population=population, termination_penalty=termination_penalty,
            action_transform=action_transform,
        )  # fmt: skip
        eval_env = VecNormalize(eval_env, training=False, norm_obs=True, norm_reward=False)
    model = algorithm(
        "MlpPolicy", env, seed=seed, device="cpu", verbose=verbose,
        tensorboard_log=tensorboard_log, **kwargs,
    )  # fmt: skip
    if tensorboard_log is None:  # else SB3 logs there
        model.set_logger(_console_logger(verbose))
    callbacks, history = _callbacks(eval_env, eval_freq, n_envs, n_eval_episodes, progress_bar)
    start = time.perf_counter()
    model.learn(total_timesteps=total_timesteps, callback=callbacks or None)
    wall_time = time.perf_counter() - start
    saved = checkpoint_config(
        run, learner, config, env, wall_time, history if eval_freq > 0 else None
    )
    saved["command"] = train_command(run, population, hyperparams, out)
    for e in (env, eval_env):
        if e is not None:
            e.close()
    model_path = config_path = None
    if out is not None:
        model_path, config_path = save_checkpoint(model, saved, Path(out))
    return TrainResult(model, saved, env, model_path, config_path)
