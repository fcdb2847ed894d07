"""Co-training robot and human with RLlib (its current API stack): ``hri-games train-ma``.

Python API::

    from hri_games.agents.rllib_training import train_ma
    result = train_ma("ppo", learners=("robot",), population="train", iterations=20, seed=0,
                      out="runs/robot_vs_train")

Each learner is its own RLlib policy (RLModule) with its own spaces, ``policy_mapping_fn`` the
identity on agent ids, trained through :class:`~hri_games.agents.cotraining_env.CoTrainingEnv`
wrapped in RLlib's ``ParallelPettingZooEnv``. Modes (``learners`` and the other agent):

- co-training / self-play of both: ``learners=("robot", "human")``;
- a frozen partner: ``learners=("robot",), partner={"name": "corrective", "kwargs": {...}}``
  (any registered agent, including a frozen co-trained policy ``{"name": "cotrained",
  "kwargs": {"path": ...}}``);
- robot against a population: ``population="train"`` (zoo split or labels,
  :mod:`hri_games.agents.zoo`), a member drawn per episode.

Algorithms: ``ppo`` and ``sac`` (both run RLlib's multi-agent stack with one RLModule per
policy). Seeded: ``seed`` goes to RLlib (``debugging(seed=...)``: torch, the env runners and
their envs' first reset); ``seed=None`` draws one from fresh entropy and records it.

Every run writes under ``out``: ``rllib/`` (RLlib's checkpoint, to resume training),
``<role>.pt`` + ``<role>.json`` per learner (the exported policy, :mod:`hri_games.agents.
cotrained`), ``run.json`` (the config, learning curve, evaluations, provenance, the command).
"""

from __future__ import annotations

import argparse
import copy
import json
import shlex
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hri_games._validation import check_count
from hri_games.agents.cotrained import CoTrainedAgent, describe_space
from hri_games.agents.cotraining_env import (
    AGENTS,
    DEFAULT_ACTION_TRANSFORM,
    CoTrainingEnv,
    observation_scale,
)
from hri_games.agents.zoo import zoo_members
from hri_games.seeding import fresh_seed

__all__ = ["ALGORITHMS", "TrainMAResult", "add_arguments", "evaluate", "run", "train_ma"]

ALGORITHMS = ("ppo", "sac")
ENV_NAME = "hri_games_cotraining"
EVAL_SEED_OFFSET = 1_000_000  # evaluation episodes never share a seed with training's

# Small and fast on 2 cores: one env runner in the driver, ~3 episodes of 10 ms control/iteration.
DEFAULT_HYPERPARAMS: dict[str, dict[str, Any]] = {
    "ppo": {
        "train_batch_size_per_learner": 4000,
        "minibatch_size": 500,
        "num_epochs": 8,
        "lr": 3e-4,
        "gamma": 0.99,
        "lambda_": 0.95,
        "vf_clip_param": 100.0,
        "entropy_coeff": 0.0,
    },
    "sac": {
        "train_batch_size_per_learner": 256,
        "gamma": 0.99,
        "actor_lr": 3e-4,
        "critic_lr": 3e-4,
        "alpha_lr": 3e-4,
        "num_steps_sampled_before_learning_starts": 1000,
        # The multi-agent buffer: the default single-agent one fails on multi-agent episodes.
        "replay_buffer_config": {
            "type": "MultiAgentEpisodeReplayBuffer",
            "capacity": 100_000,
        },
    },
}


@dataclass
class TrainMAResult:
    """What a run produced: the run config (as saved), the exported agents, the paths."""

    config: dict[str, Any]
    agents: dict[str, CoTrainedAgent]
    out: Path | None
    files: dict[str, Path] = field(default_factory=dict)


def _policy_for(agent_id, *args, **kwargs):
    """RLlib's policy_mapping_fn: each agent is its own policy."""
    return agent_id


def _env_creator(env_config: dict):
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    return ParallelPettingZooEnv(CoTrainingEnv(**env_config))


def _algo_config(algo: str):
    if algo not in ALGORITHMS:
        raise ValueError(f"algo must be one of {ALGORITHMS}, got {algo!r}")
    if algo == "ppo":
        from ray.rllib.algorithms.ppo import PPOConfig

        return PPOConfig()
    from ray.rllib.algorithms.sac import SACConfig

    return SACConfig()


def _partner_spec(learners, partner, population):
    """The env's partner / population arguments from names (validated here, in the driver)."""
    if isinstance(partner, str):
        partner = {"name": partner, "kwargs": {}}
    if isinstance(population, (str, list, tuple)):
        population = zoo_members(population)
    if partner is not None and population is not None:
        raise ValueError("give a partner or a population, not both")
    if len(learners) == 1 and partner is None and population is None:
        raise ValueError(f"only {learners[0]!r} learns: give a partner or a population")
    if population is not None and learners != ("robot",):
        raise ValueError(f"a population is of humans: learners must be ('robot',), got {learners}")
    return partner, population


def build_config(algo, env_config: dict, learners, seed: int, hyperparams: dict, hidden):
    """The RLlib AlgorithmConfig of a run (new API stack: RLModules, Learners, EnvRunners)."""
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.tune.registry import register_env

    register_env(ENV_NAME, _env_creator)
    return (
        _algo_config(algo)
        .environment(ENV_NAME, env_config=env_config, disable_env_checking=True)
        .framework("torch")
        .env_runners(num_env_runners=0, num_envs_per_env_runner=1)
        .multi_agent(
            policies=set(learners), policy_mapping_fn=_policy_for, policies_to_train=list(learners)
        )
        .rl_module(
            rl_module_spec=MultiRLModuleSpec(rl_module_specs={p: RLModuleSpec() for p in learners}),
            model_config=DefaultModelConfig(fcnet_hiddens=list(hidden)),
        )
        .training(**hyperparams)
        .debugging(seed=seed, log_level="ERROR")
    )


class _Actor:
    """Builds the exported TorchScript: scaled observation -> action distribution inputs."""

    @staticmethod
    def trace(module, size: int):
        import torch

        class Actor(torch.nn.Module):
            def __init__(self, inner) -> None:
                super().__init__()
                self.inner = inner

            def forward(self, obs):
                return self.inner.forward_inference({"obs": obs})["action_dist_inputs"]

        actor = Actor(copy.deepcopy(module)).double().eval()
        with torch.no_grad(), warnings.catch_warnings():  # see cotrained._read
            warnings.simplefilter("ignore", DeprecationWarning)
            return torch.jit.trace(actor, torch.zeros(2, size, dtype=torch.float64))


def export_policy(algo_obj, role: str, run: dict, env: CoTrainingEnv, out: Path | None):
    """The trained ``role`` policy as a :class:`CoTrainedAgent` (and its files under ``out``)."""
    import torch

    module = algo_obj.get_module(role)
    size = env.observation_space(role).shape[0]
    actor = _Actor.trace(module, size)
    action_mode = getattr(env.config, f"{role}_action")
    config = {
        "algo": run["algo"],
        "role": role,
        "action_mode": action_mode,
        "control_dt": float(env.config.control_dt),
        "distribution": module.get_inference_action_dist_cls().__name__,
        "spaces": {
            "observation": describe_space(env.game.observation_space(role)),
            "action": describe_space(env.game.action_space(role)),
        },
        "observation_scale": observation_scale(role, env.config.m).tolist(),
        "action_transform": env.action_transform if role == "robot" else None,
        "run": run,
    }
    files = {}
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        files[f"{role}.pt"] = out / f"{role}.pt"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            torch.jit.save(actor, str(files[f"{role}.pt"]))
        files[f"{role}.json"] = out / f"{role}.json"
        files[f"{role}.json"].write_text(json.dumps(config, indent=2, sort_keys=True) + "\n")
    return CoTrainedAgent(actor, config), files


def play(robot, human, env_kwargs: dict, seed: int) -> dict[str, float]:
    """One deterministic episode of two project agents; both costs (integrated), steps, end."""
    from hri_games.agents.cotraining_env import make_game

    kwargs = {
        **env_kwargs,
        "robot_action": robot.action_mode,
        "human_action": human.action_mode,
        "termination_penalty": 0.0,
    }  # the paper's cost; terminations are counted apart
    env = make_game(**kwargs)
    try:
        seeds = np.random.SeedSequence(seed).generate_state(3)
        obs, _ = env.reset(seed=int(seeds[0]))
        for agent, s in ((robot, seeds[1]), (human, seeds[2])):
            if hasattr(agent, "reset"):
                agent.reset(seed=int(s))
        costs, steps, terminated = {"robot": 0.0, "human": 0.0}, 0, False
        while env.agents:
            a_r, _ = robot.predict(obs["robot"], deterministic=True)
            a_h, _ = human.predict(obs["human"], deterministic=True)
            obs, rewards, terms, _, _ = env.step({"robot": a_r, "human": a_h})
            for a in AGENTS:
                costs[a] -= rewards[a]
            steps += 1
            terminated = terminated or terms["robot"]
        return {
            "robot_cost": costs["robot"],
            "human_cost": costs["human"],
            "steps": steps,
            "terminated": bool(terminated),
        }
    finally:
        env.close()


def evaluate(robot, humans: list[dict], env_kwargs: dict, episodes: int, seed: int) -> dict:
    """Mean costs of ``robot`` with each human member over ``episodes`` seeded episodes."""
    from hri_games.agents.registry import make_human

    episodes = check_count(episodes, "episodes")  # no mean of no episodes
    dt = env_kwargs.get("control_dt", 1e-3)
    out = {}
    for member in humans:
        human = make_human(member["name"], dt=dt, **member.get("kwargs", {}))
        seeds = [seed + EVAL_SEED_OFFSET + k for k in range(episodes)]
        runs = [play(robot, human, env_kwargs, s) for s in seeds]
        out[member.get("label", member["name"])] = {
            "robot_cost": float(np.mean([r["robot_cost"] for r in runs])),
            "human_cost": float(np.mean([r["human_cost"] for r in runs])),
            "terminated": int(sum(r["terminated"] for r in runs)),
            "episodes": episodes,
        }
    return out


def _curve_point(it: int, result: dict, learners) -> dict:
    runners = result.get("env_runners", {})
    point = {
        "iteration": it,
        "env_steps": int(runners.get("num_env_steps_sampled_lifetime", 0)),
        "episode_return_mean": runners.get("episode_return_mean"),
        "episode_len_mean": runners.get("episode_len_mean"),
    }
    per_agent = runners.get("agent_episode_returns_mean", {})
    for a in learners:
        if a in per_agent:
            point[f"return_{a}"] = float(per_agent[a])
    return {k: (float(v) if isinstance(v, (np.floating, float)) else v) for k, v in point.items()}


def train_ma(
    algo: str = "ppo",
    *,
    learners=AGENTS,
    partner: str | dict | None = None,
    population: str | list | None = None,
    env_kwargs: dict | None = None,
    iterations: int = 10,
    seed: int | None = None,
    out: str | Path | None = None,
    hyperparams: dict | None = None,
    hidden=(64, 64),
    termination_penalty: float | str = "auto",
    reward_scale: float = 1.0,
    action_transform: dict | None = DEFAULT_ACTION_TRANSFORM,
    eval_population: str | list | None = "test",
    eval_episodes: int = 3,
    progress: bool = True,
    temp_dir: str | None = None,
    command: str = "",
) -> TrainMAResult:
    """Train ``learners`` with RLlib ``algo`` for ``iterations``; see the module docstring."""
    import torch
    from tqdm.auto import tqdm

    from hri_games import _ray

    # One torch thread: the networks are tiny, and threads on shared cores only contend
    # (measured: a SAC update 10x slower with the default threads on a loaded 2-core machine).
    torch.set_num_threads(1)
    learners = tuple(learners)
    iterations = check_count(iterations, "iterations")
    eval_episodes = check_count(eval_episodes, "eval_episodes")  # before, not after, training
    if algo not in ALGORITHMS:
        raise ValueError(f"algo must be one of {ALGORITHMS}, got {algo!r}")
    partner, population = _partner_spec(learners, partner, population)
    seed = fresh_seed(2**31) if seed is None else int(seed)  # recorded in the run
    env_kwargs = {
        "control_dt": 0.01,
        "scenario": "case2",
        "randomize": True,
        "termination_penalty": termination_penalty,
        **(env_kwargs or {}),
    }
    hp: dict[str, Any] = {**DEFAULT_HYPERPARAMS[algo], **(hyperparams or {})}
    env_config = {
        "learners": learners,
        "partner": partner,
        "population": population,
        "env_kwargs": env_kwargs,
        "action_transform": action_transform,
        "reward_scale": reward_scale,
    }
    probe = CoTrainingEnv(**env_config)  # fails here, in the driver, on bad input
    eval_humans = None
    if "robot" in learners and eval_population is not None:
        eval_humans = zoo_members(eval_population)
    run = {
        "algo": algo,
        "seed": seed,
        "iterations": iterations,
        "hyperparams": hp,
        "hidden": list(hidden),
        "env_config": json.loads(json.dumps(env_config)),
        "eval_population": eval_humans,
        "command": command,
    }
    started = False
    ray = _ray.import_ray("rllib")
    if not ray.is_initialized():
        _ray.init_local(1, temp_dir, extra="rllib")
        started = True
    out_path = Path(out) if out is not None else None
    try:
        algo_obj = build_config(algo, env_config, learners, seed, hp, hidden).build_algo()
        curve = []
        start = time.perf_counter()
        bar = tqdm(
            range(1, iterations + 1), desc=f"train-ma {algo}", unit="it", disable=not progress
        )
        for it in bar:
            point = _curve_point(it, algo_obj.train(), learners)
            curve.append(point)
            if point["episode_return_mean"] is not None:
                bar.set_postfix(ret=f"{point['episode_return_mean']:.2f}")
        wall = time.perf_counter() - start
        files: dict[str, Path] = {}
        if out_path is not None:
            files["rllib"] = Path(algo_obj.save_to_path(str((out_path / "rllib").resolve())))
        # The env runner's inference copies lag the learner by one update (off-policy SAC): sync.
        algo_obj.env_runner_group.sync_weights(
            from_worker_or_learner_group=algo_obj.learner_group, inference_only=True
        )
        agents = {}
        for role in learners:
            agents[role], role_files = export_policy(algo_obj, role, run, probe, out_path)
            files.update(role_files)
        algo_obj.stop()
    finally:
        probe.close()
        if started:
            ray.shutdown()
    from hri_games.provenance import provenance

    evaluations = {}
    if eval_humans is not None:
        evaluations = {
            "humans": evaluate(agents["robot"], eval_humans, env_kwargs, eval_episodes, seed)
        }
    saved = {
        **run,
        "learning_curve": curve,
        "evaluations": evaluations,
        "wall_time_s": wall,
        "provenance": provenance(),
    }
    if out_path is not None:
        files["run.json"] = out_path / "run.json"
        files["run.json"].write_text(json.dumps(saved, indent=2, sort_keys=True) + "\n")
    return TrainMAResult(saved, agents, out_path, files)


# -- command line ----------------------------------------------------------------------------
def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The ``hri-games train-ma`` options."""
    p.add_argument("--algo", choices=ALGORITHMS, default="ppo", help="RLlib algorithm")
    p.add_argument(
        "--train",
        nargs="+",
        choices=AGENTS,
        default=list(AGENTS),
        metavar="AGENT",
        help="the learners: robot human (co-training, default), robot, or human",
    )
    which = p.add_mutually_exclusive_group()
    which.add_argument(
        "--partner",
        metavar="NAME",
        help="the frozen other agent (any registered name, e.g. corrective)",
    )
    which.add_argument(
        "--population",
        metavar="SPLIT|LABELS",
        help="humans drawn per episode: train, test, all or comma-separated zoo labels",
    )
    p.add_argument(
        "--partner-kwargs",
        default="{}",
        metavar="JSON",
        help="keyword arguments of --partner (only with it), e.g. '{\"stiffness\": 500}'",
    )
    p.add_argument("--game", choices=("coordination", "general_sum"), default="coordination")
    p.add_argument("--backend", choices=("point", "kuka"), default="point")
    p.add_argument("--scenario", default="case2", help="case1 or case2 (randomised per episode)")
    p.add_argument("--control-dt", type=float, default=0.01, help="control period (s)")
    p.add_argument("--iterations", type=int, default=10, help="RLlib training iterations")
    p.add_argument("--seed", type=int, help="seed (default: fresh entropy, recorded)")
    p.add_argument(
        "--termination-penalty",
        default="auto",
        help="the env's penalty of a safety stop: auto (its default) or a number",
    )
    p.add_argument(
        "--action-transform",
        metavar="JSON",
        default=json.dumps(DEFAULT_ACTION_TRANSFORM, sort_keys=True),
        help="the robot's action parametrisation (null: the env's linear scale)",
    )
    p.add_argument(
        "--hyperparams",
        default="{}",
        metavar="JSON",
        help='RLlib training() overrides, e.g. {"lr": 1e-4}',
    )
    p.add_argument(
        "--eval-population",
        default="test",
        help="held-out humans the robot is evaluated with (none: no evaluation)",
    )
    p.add_argument("--eval-episodes", type=int, default=3)
    p.add_argument("--out", metavar="DIR", help="output folder (default ./runs/train-ma-<seed>)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def _penalty(value: str) -> float | str:
    try:
        return value if value == "auto" else float(value)
    except ValueError:
        raise ValueError(f"--termination-penalty: 'auto' or a number, got {value!r}") from None


def _population_arg(value: str | None):
    if value == "none":
        return None
    if value is None or value in ("train", "test", "all"):
        return value
    return [v for v in value.split(",") if v]


def _json_object(text: str, flag: str, *, null: bool = False) -> dict | None:
    """The JSON object ``text`` of option ``flag`` (``null`` too if allowed), or a ValueError
    naming the flag."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{flag} must be a JSON object: {exc} in {text!r}") from None
    if not isinstance(value, dict) and not (null and value is None):
        kind = "a JSON object or null" if null else "a JSON object"
        raise ValueError(f"{flag} must be {kind}, got {text!r}")
    return value


def run(args: argparse.Namespace) -> int:
    """``hri-games train-ma``: train, print where the files are and the evaluation."""
    partner_kwargs = _json_object(args.partner_kwargs, "--partner-kwargs")
    hyperparams = _json_object(args.hyperparams, "--hyperparams")
    action_transform = _json_object(args.action_transform, "--action-transform", null=True)
    if args.partner is None and partner_kwargs:  # it would be dropped: refuse it
        raise ValueError(
            f"--partner-kwargs {args.partner_kwargs!r} needs --partner (the kwargs are its)"
        )
    check_count(args.eval_episodes, "--eval-episodes")  # before the training, not after it
    partner = None if args.partner is None else {"name": args.partner, "kwargs": partner_kwargs}
    seed = fresh_seed(2**31) if args.seed is None else args.seed
    out = Path(args.out) if args.out else Path("runs") / f"train-ma-{seed}"
    argv = ["hri-games", "train-ma", "--algo", args.algo, "--train", *args.train]
    if args.partner:
        argv += ["--partner", args.partner, "--partner-kwargs", args.partner_kwargs]
    if args.population:
        argv += ["--population", args.population]
    argv += [
        "--game",
        args.game,
        "--backend",
        args.backend,
        "--scenario",
        args.scenario,
        "--control-dt",
        str(args.control_dt),
        "--iterations",
        str(args.iterations),
        "--seed",
        str(seed),
        "--termination-penalty",
        str(args.termination_penalty),
        "--hyperparams",
        args.hyperparams,
        "--action-transform",
        args.action_transform,
        "--eval-population",
        args.eval_population,
        "--eval-episodes",
        str(args.eval_episodes),
        "--out",
        str(out),
    ]
    result = train_ma(
        args.algo,
        learners=tuple(args.train),
        partner=partner,
        population=_population_arg(args.population),
        env_kwargs={
            "game": args.game,
            "backend": args.backend,
            "scenario": args.scenario,
            "control_dt": args.control_dt,
        },
        iterations=args.iterations,
        seed=seed,
        out=out,
        termination_penalty=_penalty(args.termination_penalty),
        hyperparams=hyperparams,
        action_transform=action_transform,
        eval_population=_population_arg(args.eval_population),
        eval_episodes=args.eval_episodes,
        progress=not args.quiet,
        command=shlex.join(argv),
    )
    curve = result.config["learning_curve"]
    print(
        f"train-ma: {len(curve)} iterations, {curve[-1]['env_steps']} env steps in "
        f"{result.config['wall_time_s']:.0f} s; last episode return "
        f"{curve[-1]['episode_return_mean']}"
    )
    for label, ev in result.config["evaluations"].get("humans", {}).items():
        print(
            f"  eval with {label:<22} robot cost {ev['robot_cost']:.3f}, "
            f"terminated {ev['terminated']}/{ev['episodes']}"
        )
    for name, path in result.files.items():
        print(f"  {name:<10} {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry (``python -m hri_games.agents.rllib_training``)."""
    parser = add_arguments(
        argparse.ArgumentParser(prog="hri-games train-ma", description=__doc__.split("\n")[0])
    )
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
