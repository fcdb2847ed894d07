"""Train the learned baselines: stable-baselines3 PPO, SAC or TD3 on a CoAssembly single-agent view.

Python API (the shipped PPO robot; its exact command is in ``agents/checkpoints/README.md``)::

    from hri_games.agents.training import train
    result = train("ppo", "hri_games/CoAssemblyRobot-v1", {}, total_timesteps=400_000, seed=0,
                   n_envs=4, population="default",
                   action_transform={"name": "log_stiffness", "low": 10.0, "high": 3000.0},
                   out="agents/checkpoints/ppo_robot")

Command line: ``hri-games train --help`` (:func:`main`).

Every run writes ``<out>.zip`` (the SB3 model) and ``<out>.json``: algorithm, hyperparameters,
env id and kwargs, partner population, seed, reward shaping and action parametrisation,
observation-normalisation statistics, evaluations, wall time, library versions, git commit and
the equivalent command line; :mod:`hri_games.agents.learned` loads the pair.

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

import argparse
import copy
import json
import shlex
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from hri_games.agents.hyperparams import ALGORITHMS, get_hyperparams
from hri_games.agents.learned import apply_action_transform

__all__ = [
    "EVAL_SEED_OFFSET",
    "POPULATIONS",
    "VEC_ENVS",
    "HumanPopulationEnv",
    "PolicyAction",
    "TrainResult",
    "as_sb3_vec_env",
    "main",
    "make_training_env",
    "population_spec",
    "provenance",
    "train",
    "wrap_for_training",
]

VEC_ENVS = ("dummy", "subproc", "native")
EVAL_SEED_OFFSET = 1_000_000  # evaluation envs never share a seed stream with training envs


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


def as_sb3_vec_env(venv, action_transform: dict | None = None):
    """An SB3 ``VecEnv`` over a ``gymnasium.vector.VectorEnv`` with same-step autoreset (SB3's
    convention: the step that ends an episode returns the reset observation, the last one in
    ``info["terminal_observation"]``); ``seed(s)`` then seeds sub-env ``i`` with ``s + i``.
    ``action_transform`` as :func:`wrap_for_training`."""
    return _vector_env_adapter()(venv, action_transform)


def _vector_env_adapter():
    from gymnasium.vector import AutoresetMode
    from stable_baselines3.common.vec_env import VecEnv

    class _Adapter(VecEnv):
        def __init__(self, venv, action_transform) -> None:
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

    return _Adapter


@dataclass
class TrainResult:
    """What ``train`` returns: the model, its config (as saved), the observation normaliser (a
    ``VecNormalize`` whose envs are closed) and the files written."""

    model: Any
    config: dict
    vec_normalize: Any
    model_path: Path | None
    config_path: Path | None


def _algorithm(algo: str):
    import stable_baselines3 as sb3

    if algo not in ALGORITHMS:
        raise ValueError(f"algo must be one of {sorted(ALGORITHMS)}, got {algo!r}")
    return {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}[algo]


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

    if vec_env not in VEC_ENVS:
        raise ValueError(f"vec_env must be one of {VEC_ENVS}, got {vec_env!r}")
    if isinstance(n_envs, bool) or not isinstance(n_envs, int) or n_envs < 1:
        raise ValueError(f"n_envs must be a positive int, got {n_envs!r}")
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
                            **env_kwargs)  # fmt: skip
        adapter = as_sb3_vec_env(venv, action_transform)
        adapter.seed(seed)
        return VecMonitor(adapter)
    factory, kwargs = env_id, env_kwargs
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
    """SB3's rich progress bar if ``rich`` is installed, else a plain tqdm bar."""
    from stable_baselines3.common.callbacks import BaseCallback, ProgressBarCallback

    try:
        import rich  # noqa: F401

        return ProgressBarCallback()
    except ImportError:
        pass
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
            history["timesteps"].append(int(self.parent.num_timesteps))
            history["mean_return"].append(float(self.parent.last_mean_reward))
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
            "native" (the package's vector env via ``gymnasium.make_vec``).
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

    algorithm = _algorithm(algo)
    _check_tensorboard(tensorboard_log)
    if (
        isinstance(total_timesteps, bool)
        or not isinstance(total_timesteps, int)
        or (total_timesteps < 1)
    ):
        raise ValueError(f"total_timesteps must be a positive int, got {total_timesteps!r}")
    if seed is None:  # no fixed default seed: draw one and record it with the checkpoint
        seed = int(np.random.SeedSequence().entropy % (2**31 - 1 - EVAL_SEED_OFFSET))
    run = {
        "algo": algo, "env_id": env_id, "env_kwargs": dict(env_kwargs or {}),
        "total_timesteps": total_timesteps, "seed": seed, "n_envs": n_envs, "vec_env": vec_env,
        "eval_freq": eval_freq, "n_eval_episodes": n_eval_episodes,
        "population": None if population is None else population_spec(population),
        "termination_penalty": termination_penalty, "action_transform": action_transform,
    }  # fmt: skip
    learner = _learner(run)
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
    callbacks, history = _callbacks(eval_env, eval_freq, n_envs, n_eval_episodes, progress_bar)
    start = time.perf_counter()
    model.learn(total_timesteps=total_timesteps, callback=callbacks or None)
    wall_time = time.perf_counter() - start
    saved = _config(run, learner, config, env, wall_time, history if eval_freq > 0 else None)
    saved["command"] = _command(run, population, hyperparams, out)
    for e in (env, eval_env):
        if e is not None:
            e.close()
    model_path = config_path = None
    if out is not None:
        model_path, config_path = _save(model, saved, Path(out))
    return TrainResult(model, saved, env, model_path, config_path)


def provenance() -> dict:
    """Library versions and the git commit of the source tree (None for an installed copy or
    outside a checkout)."""
    import platform
    import subprocess
    from importlib import metadata

    versions = {"python": platform.python_version()}
    for dist in ("hri-games", "numpy", "scipy", "gymnasium", "stable-baselines3", "torch"):
        try:
            versions[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            versions[dist] = None
    root = Path(__file__).resolve().parents[1]  # the source tree, if this is one
    commit, dirty = None, None
    if not (root / "pyproject.toml").is_file():  # an installed copy: no commit to report
        return {"versions": versions, "git_commit": commit, "git_dirty": dirty}
    try:
        git = ["git", "-C", str(root)]
        commit = subprocess.run(
            [*git, "rev-parse", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
        status = subprocess.run(
            [*git, "status", "--porcelain"], capture_output=True, text=True, check=True
        ).stdout
        dirty = bool(status.strip())
    except (OSError, subprocess.CalledProcessError):
        pass
    return {"versions": versions, "git_commit": commit, "git_dirty": dirty}


def _learner(run: dict) -> dict:
    """Role, action mode and control period of the learner, read from one env of the run."""
    kwargs = run["env_kwargs"]
    if run["population"]:
        kwargs = {**kwargs, **run["population"][0]["env_kwargs"]}
    env = gym.make(run["env_id"], disable_env_checker=True, **kwargs)
    try:
        view = env.unwrapped  # a SingleAgentView: .agent and the ParallelEnv's .config
        config = view.env.config
        return {
            "role": view.agent,
            "action_mode": getattr(config, f"{view.agent}_action"),
            "control_dt": float(config.control_dt),
        }
    finally:
        env.close()


def _config(
    run: dict, learner: dict, hyperparams: dict, env, wall_time: float, evaluations
) -> dict:
    """The JSON saved next to the model: everything needed to rebuild, run and audit it."""
    rms = env.obs_rms
    return {
        **run,
        **learner,
        "hyperparams": hyperparams,
        "observation_normalization": {
            "mean": rms.mean.tolist(),
            "var": rms.var.tolist(),
            "epsilon": float(env.epsilon),
            "clip": float(env.clip_obs),
        },
        "evaluations": evaluations,
        "wall_time_s": wall_time,
        "provenance": provenance(),
    }


def _save(model, config: dict, out: Path) -> tuple[Path, Path]:
    out.parent.mkdir(parents=True, exist_ok=True)
    model_path = out.with_suffix(".zip")
    config_path = out.with_suffix(".json")
    model.save(model_path)
    config_path.write_text(json.dumps(config, indent=2, sort_keys=True) + "\n")
    return model_path, config_path


def _command(run: dict, population, hyperparams, out) -> str:
    """The ``hri-games train`` command line equivalent to this call."""
    args = ["hri-games", "train", "--algo", run["algo"], "--env", run["env_id"]]
    if run["env_kwargs"]:
        args += ["--env-kwargs", json.dumps(run["env_kwargs"], sort_keys=True)]
    args += ["--timesteps", str(run["total_timesteps"]), "--seed", str(run["seed"])]
    args += ["--n-envs", str(run["n_envs"]), "--vec-env", run["vec_env"]]
    args += ["--eval-freq", str(run["eval_freq"]), "--eval-episodes", str(run["n_eval_episodes"])]
    if population is not None:
        args += ["--population", population if isinstance(population, str) else
                 json.dumps(population)]  # fmt: skip
    if run["termination_penalty"] is not None:
        args += ["--termination-penalty", str(run["termination_penalty"])]
    if run["action_transform"]:
        args += ["--action-transform", json.dumps(run["action_transform"], sort_keys=True)]
    if hyperparams:
        args += ["--hyperparams", json.dumps(hyperparams, sort_keys=True)]
    if out is not None:
        args += ["--out", str(out)]
    return shlex.join(args)


def _penalty(text: str) -> float | str:
    return text if text == "auto" else float(text)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="hri-games train", description="Train an SB3 baseline on a CoAssembly view."
    )
    p.add_argument("--algo", choices=sorted(ALGORITHMS), required=True)
    p.add_argument("--env", default="hri_games/CoAssemblyRobot-v1", help="Gymnasium env id")
    p.add_argument("--env-kwargs", type=json.loads, default={}, help="JSON dict of env kwargs")
    p.add_argument("--timesteps", type=int, default=100_000)
    p.add_argument("--seed", type=int, help="default: a fresh seed, recorded in the config")
    p.add_argument("--n-envs", type=int, default=1)
    p.add_argument("--vec-env", choices=VEC_ENVS, default="dummy")
    p.add_argument("--eval-freq", type=int, default=0, help="env steps between evaluations")
    p.add_argument("--eval-episodes", type=int, default=5)
    p.add_argument(
        "--population",
        default=None,
        help=f"human population: one of {sorted(POPULATIONS)} or a JSON member list",
    )
    p.add_argument("--termination-penalty", type=_penalty, default=None,
                   help="the env's termination_penalty: 'auto' (its default) or a number "
                        ">= 0 (0 disables it)")  # fmt: skip
    p.add_argument("--action-transform", type=json.loads, default=None,
                   help='JSON, e.g. {"name": "log_stiffness", "low": 10, "high": 3e3}')  # fmt: skip
    p.add_argument("--hyperparams", type=json.loads, default=None, help="JSON overrides")
    p.add_argument("--tensorboard-log", default=None)
    p.add_argument("--out", default=None, help="path prefix for <out>.zip and <out>.json")
    p.add_argument("--torch-threads", type=int, default=1)
    p.add_argument("--no-progress-bar", action="store_true")
    p.add_argument("--verbose", type=int, default=0)
    return p


def main(argv: list[str] | None = None) -> int:
    """``hri-games train``: parse ``argv``, train, print where the checkpoint went."""
    import torch

    args = _parser().parse_args(argv)
    torch.set_num_threads(args.torch_threads)
    population = args.population
    if population is not None and population.lstrip().startswith("["):
        population = json.loads(population)
    result = train(
        args.algo, args.env, args.env_kwargs, args.timesteps, args.seed, args.n_envs,
        args.vec_env, args.eval_freq, args.tensorboard_log, args.out,
        population=population, termination_penalty=args.termination_penalty,
        action_transform=args.action_transform,
        hyperparams=args.hyperparams,
        n_eval_episodes=args.eval_episodes, progress_bar=not args.no_progress_bar,
        verbose=args.verbose,
    )  # fmt: skip
    summary = {"wall_time_s": round(result.config["wall_time_s"], 1)}
    if result.config["evaluations"]:
        summary["last_eval_mean_return"] = result.config["evaluations"]["mean_return"][-1]
    if result.model_path is not None:
        summary["model"] = str(result.model_path)
        summary["config"] = str(result.config_path)
    print(json.dumps(summary))
    return 0
