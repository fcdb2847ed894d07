"""What a training run saves: the checkpoint's JSON config, the files, the equivalent command.

``<out>.zip`` is the SB3 model, ``<out>.json`` the config (:func:`checkpoint_config`):
algorithm, hyperparameters, env id and kwargs, partner population, seed, reward shaping and
action parametrization, observation-normalization statistics, evaluations, wall time,
provenance (:mod:`hri_games.provenance`) and the ``hri-games train`` command line.
:mod:`hri_games.agents.learned` loads the pair.
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import gymnasium as gym

from hri_games.envs.views import SingleAgentView
from hri_games.provenance import provenance

__all__ = ["checkpoint_config", "learner_of", "save_checkpoint", "train_command"]


def learner_of(run: dict) -> dict:
    """Role, action mode and control period of the learner, read from one env of the run."""
    kwargs = run["env_kwargs"]
    if run["population"]:
        kwargs = {**kwargs, **run["population"][0]["env_kwargs"]}
    env = gym.make(run["env_id"], disable_env_checker=True, **kwargs)
    try:
        view = env.unwrapped  # a SingleAgentView: .agent and the ParallelEnv's .config
        if not isinstance(view, SingleAgentView):
            raise TypeError(f"{run['env_id']} is not a CoAssembly single-agent view: {view!r}")
        config = view.env.config
        return {
            "role": view.agent,
            "action_mode": getattr(config, f"{view.agent}_action"),
            "control_dt": float(config.control_dt),
        }
    finally:
        env.close()


def checkpoint_config(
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


def save_checkpoint(model, config: dict, out: Path) -> tuple[Path, Path]:
    out.parent.mkdir(parents=True, exist_ok=True)
    model_path = out.with_suffix(".zip")
    config_path = out.with_suffix(".json")
    model.save(model_path)
    config_path.write_text(json.dumps(config, indent=2, sort_keys=True) + "\n")
    return model_path, config_path


def train_command(run: dict, population, hyperparams, out) -> str:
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
