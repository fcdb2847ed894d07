"""Train the robot of hri_games/CoAssemblyRobot-v1 with stable-baselines3's PPO, nothing else.

The recipe of the README: the registered robot view (a corrective human inside, a random case-2
variant per episode), SB3's ``make_vec_env`` and ``VecNormalize`` (positions in m, forces in N and
rewards of about 1e-3 per step need scaling), PPO with four SB3 arguments (``PPO_KWARGS``) and its
defaults otherwise. It evaluates the policy and the
paper's fixed 300 N/m impedance on held-out seeds, prints both, and plots the learning curve.

    python examples/sb3_ppo_robot.py --timesteps 100000 --out results/recipe
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecNormalize

ENV_ID = "hri_games:hri_games/CoAssemblyRobot-v1"
# The one env keyword: stiffness on a log scale (10-3000 N/m), so that PPO's Gaussian explores
# stiffness ratios; on the linear 0-3000 N/m scale PPO's defaults learn nothing in 100k steps.
ENV_KWARGS = {"robot_action": "log_stiffness"}
# SB3 arguments: a short discount (the task's horizon is seconds at 10 ms control), updates of
# 4 x 512 steps (nearly two 12-s episodes, a whole intervention), and an initial Gaussian of
# sigma 0.37 instead of 1, whose samples mostly land on the clipping bounds.
PPO_KWARGS = {"gamma": 0.95, "n_steps": 512, "batch_size": 256,
              "policy_kwargs": {"log_std_init": -1.0}}  # fmt: skip
HELD_OUT = 10_000  # evaluation seeds start here; training uses seed + i, i < n_envs


def held_out_returns(policy, episodes: int, env_kwargs: dict, normalizer=None) -> np.ndarray:
    """Episode returns on held-out seeds, through ``normalizer``'s frozen statistics if given."""
    env = make_vec_env(ENV_ID, n_envs=1, seed=HELD_OUT, env_kwargs=env_kwargs)
    if normalizer is not None:
        env = VecNormalize(env, training=False, norm_reward=False)
        env.obs_rms = normalizer.obs_rms
    returns, _ = evaluate_policy(policy, env, n_eval_episodes=episodes, return_episode_rewards=True)
    env.close()
    return np.asarray(returns)


class Fixed300:
    """The paper's fixed 300 N/m impedance in the view's stiffness action."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        from hri_games.interface import stiffness_to_action

        action = stiffness_to_action([300.0, 300.0])
        return np.tile(action, (len(observation), 1)), state


def int_at_least(low: int):
    """An argparse type: an int >= ``low``."""

    def parse(text: str) -> int:
        value = int(text)
        if value < low:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {value}")
        return value

    parse.__name__ = "integer"  # argparse's "invalid integer value: 'x'"
    return parse


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--timesteps", type=int_at_least(1), default=100_000,
                        help="PPO's training steps, summed over its 4 envs")  # fmt: skip
    parser.add_argument("--seed", type=int_at_least(0), default=0, help="training seed")
    parser.add_argument("--episodes", type=int_at_least(2), default=20,
                        help="held-out episodes (2 or more: a standard error)")  # fmt: skip
    parser.add_argument("--evaluations", type=int_at_least(1), default=10,
                        help="points of the learning curve")  # fmt: skip
    parser.add_argument("--eval-episodes", type=int_at_least(1), default=4,
                        help="episodes per point")  # fmt: skip
    parser.add_argument("--out", type=Path, default=Path("results/recipe"),
                        help="output folder")  # fmt: skip
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)  # small MLPs: threads only contend on 2 cores

    venv = VecNormalize(
        make_vec_env(ENV_ID, n_envs=4, seed=args.seed, env_kwargs=ENV_KWARGS), gamma=0.95
    )
    eval_env = VecNormalize(
        make_vec_env(ENV_ID, n_envs=1, seed=args.seed + 1000, env_kwargs=ENV_KWARGS),
        training=False, norm_reward=False,
    )  # fmt: skip
    eval_env.obs_rms = venv.obs_rms  # the same statistics object: follows training
    every = max(args.timesteps // (4 * args.evaluations), 1)  # calls of the 4-env VecEnv
    callback = EvalCallback(eval_env, eval_freq=every, n_eval_episodes=args.eval_episodes,
                            log_path=str(args.out), verbose=0)  # fmt: skip
    model = PPO("MlpPolicy", venv, **PPO_KWARGS, seed=args.seed, device="cpu")
    model.set_logger(configure(str(args.out / "logs"), ["csv"]))  # not SB3's temp folder
    model.learn(args.timesteps, callback=callback, progress_bar=True)

    learned = held_out_returns(model, args.episodes, ENV_KWARGS, venv)
    fixed = held_out_returns(Fixed300(), args.episodes, {"robot_action": "stiffness"})
    summary = {
        "timesteps": args.timesteps,
        "learned_mean_return": float(learned.mean()),
        "learned_sem": float(learned.std(ddof=1) / np.sqrt(len(learned))),
        "fixed_300_mean_return": float(fixed.mean()),
        "fixed_300_sem": float(fixed.std(ddof=1) / np.sqrt(len(fixed))),
        "held_out_episodes": args.episodes,
    }
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary))
    plot_learning_curve(args.out / "evaluations.npz", summary, args.out / "learning_curve.png")


def plot_learning_curve(npz: Path, summary: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = np.load(npz)
    steps, returns = data["timesteps"], data["results"]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(steps, returns.mean(axis=1), label=f"PPO (evaluation, {returns.shape[1]} episodes)")
    ax.fill_between(steps, returns.min(axis=1), returns.max(axis=1), alpha=0.2)
    ax.axhline(summary["fixed_300_mean_return"], color="k", ls="--",
               label="fixed 300 N/m (held-out mean)")  # fmt: skip
    ax.set_xlabel("environment steps")
    ax.set_ylabel("episode return (minus the coordination cost)")
    ax.set_title("PPO on hri_games/CoAssemblyRobot-v1 (corrective human)")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    gym.logger.min_level = 40  # quiet
    main()
