"""Held-out costs of the shipped checkpoints and the classical robots (the checkpoints README).

Robots: the robot view ``hri_games/CoAssemblyRobot-v1`` for each member of the default human
population (member ``i`` reset once with seed ``7_000_000 + i``, then continued), ``--episodes``
episodes per member, deterministic actions, 10 ms control. The learned human: the human view
(case 2 randomised, the paper's 300 N/m robot) from seed 7,000,000. Cost = minus the return (the
coordination cost, plus the env's termination penalty on a safety stop, counted separately).

    python examples/held_out_checkpoints.py --episodes 20
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

import hri_games
from hri_games.agents import make_human, make_robot
from hri_games.agents.base import play_episode
from hri_games.agents.populations import POPULATIONS

SEED = 7_000_000
DT = 0.01


def episodes(env, policy, count: int, seed: int):
    """(costs, safety stops) of ``count`` episodes, the first reset with ``seed``."""
    costs, stops = [], 0
    obs, _ = env.reset(seed=seed)
    reset = getattr(policy, "reset", None)
    for k in range(count):
        if k:
            obs, _ = env.reset()
        if callable(reset):
            reset(seed=seed + k)
        total, terminated = play_episode(policy, env, obs)
        costs.append(-total)
        stops += terminated
    return np.array(costs), stops


def mean_and_sem(costs) -> str:
    """``mean ± standard error``; the mean alone for one episode (no spread to estimate)."""
    if len(costs) < 2:
        return f"{costs.mean():.3g}"
    return f"{costs.mean():.3g} ± {costs.std(ddof=1) / np.sqrt(len(costs)):.2g}"


def positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def row(name, parts, weights, stops, total):
    means = [c.mean() for c in parts]
    cells = [mean_and_sem(c) for c in parts]
    pooled = float(np.dot(weights, means))
    return f"| `{name}` | " + " | ".join(cells) + f" | {pooled:.3g} | {stops} / {total} |"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--episodes", type=positive_int, default=20,
                        help="episodes per population member and per human (the ± spread, a "
                             "standard error, needs 2 or more)")  # fmt: skip
    args = parser.parse_args(argv)
    members = POPULATIONS["default"]
    weights = [m["weight"] for m in members]
    robots = ["ppo", "sac", "fixed_impedance", "adaptive_optimal", "adaptive_robust",
              "lq_nash", "hand_guiding"]  # fmt: skip
    print("| robot | corrective (case 2) | passive (case 1) | pooled | safety stops |")
    print("| --- | --- | --- | --- | --- |")
    for name in tqdm(robots, desc="robots", leave=False):
        parts, stops = [], 0
        for i, member in enumerate(members):
            robot = make_robot(name, dt=DT)
            env = gym.make(hri_games.ROBOT_VIEW_ID, robot_action=robot.action_mode,
                           **member["env_kwargs"])  # fmt: skip
            costs, s = episodes(env, robot, args.episodes, SEED + i)
            env.close()
            parts.append(costs)
            stops += s
        print(row(name, parts, weights, stops, args.episodes * len(members)))
    print()
    print("| human | cost | safety stops |")
    print("| --- | --- | --- |")
    for name, kwargs in (("ppo_human", {}), ("corrective", {"stiffness": 300.0}),
                         ("corrective", {"stiffness": 800.0}), ("passive", {})):  # fmt: skip
        human = make_human(name, dt=DT, **kwargs)
        env = gym.make(hri_games.HUMAN_VIEW_ID, human_action=human.action_mode,
                       scenario="case2", randomize=True)  # fmt: skip
        costs, stops = episodes(env, human, args.episodes, SEED)
        env.close()
        label = f"{name} {kwargs}" if kwargs else name
        print(f"| `{label}` | {mean_and_sem(costs)} | {stops} / {args.episodes} |")


if __name__ == "__main__":
    main()
