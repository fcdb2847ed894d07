"""``hri-games soak``: long random-play runs per backend, counting what must never happen.

Each backend plays uniformly random actions in [-1, 1] (both agents, from one seeded generator)
for many control steps, resetting whenever an episode ends, and reports

- ``nan``: steps whose observations or rewards were not finite (must be 0);
- ``rss_growth_mib``: resident memory after the run minus after a warm-up (should stay near 0);
- ``clients_leaked`` (kuka): PyBullet physics clients still connected after the env is closed
  (PyBullet hands out the lowest free id, so a leak shows as a higher next id);
- steps, episodes and the rate.

point: the native vector env (``hri_games/CoAssemblyRobot-v1``'s, 256 sub-envs, the corrective
human inside; random scenario variants), 10^6 env-steps by default. kuka: the ParallelEnv,
10^5 steps by default (about 1,200 steps/s on one core: 10^6 takes some 15 minutes; pass
``--kuka-steps 1000000`` for the full count). The seed defaults to fresh entropy and is printed.
"""

from __future__ import annotations

import argparse
import resource
import sys
import time

import numpy as np
from tqdm.auto import tqdm

from hri_games.seeding import fresh_seed

__all__ = ["main", "soak_kuka", "soak_point"]


def _rss_mib() -> float:
    """Resident set size of this process in MiB (Linux /proc; peak RSS elsewhere)."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * resource.getpagesize() / 2**20
    except OSError:  # pragma: no cover - not Linux
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _finite(*arrays) -> bool:
    return all(np.all(np.isfinite(np.asarray(a, dtype=float))) for a in arrays)


def _random_play(steps: int, warmup: int, step, desc: str, progress: bool):
    """Call ``step()`` (which plays one step and returns ``(finite, episodes_ended)``) ``steps``
    times; returns the non-finite steps, the episodes ended, the RSS (MiB) after the first
    ``warmup`` calls and the seconds the calls after them took."""
    nan = episodes = 0
    rss0 = _rss_mib()
    start = time.perf_counter()
    for k in tqdm(range(steps), desc=desc, unit="step", disable=not progress):
        if k == warmup:
            rss0, start = _rss_mib(), time.perf_counter()
        finite, ended = step()
        nan += int(not finite)
        episodes += ended
    return nan, episodes, rss0, time.perf_counter() - start


def soak_point(steps: int, seed: int, num_envs: int = 256, progress: bool = True) -> dict:
    """``steps`` env-steps of the native vector env under random robot actions."""
    from hri_games.agents.partnered import robot_vector_env

    env = robot_vector_env(num_envs)
    rng = np.random.default_rng(seed)
    shape = env.action_space.shape
    env.reset(seed=seed)

    def step() -> tuple[bool, int]:
        obs, rewards, terms, truncs, _ = env.step(rng.uniform(-1.0, 1.0, shape))
        return _finite(obs, rewards), int(np.sum(terms | truncs))

    vector_steps = max(1, -(-steps // num_envs))
    warmup = min(100, vector_steps // 10)
    nan, episodes, rss0, elapsed = _random_play(vector_steps, warmup, step, "soak point", progress)
    env.close()
    played = vector_steps * num_envs
    return {
        "backend": "point (native vector env)",
        "steps": played,
        "episodes": episodes,
        "nan": nan,
        "rss_growth_mib": _rss_mib() - rss0,
        "steps_per_s": (vector_steps - warmup) * num_envs / max(elapsed, 1e-9),
    }


def _free_client_id() -> int:
    import pybullet

    client = pybullet.connect(pybullet.DIRECT)
    pybullet.disconnect(client)
    return client


def soak_kuka(steps: int, seed: int, progress: bool = True) -> dict:
    """``steps`` control steps of the kuka ParallelEnv under random actions of both agents."""
    from hri_games.envs import coassembly_v1

    before = _free_client_id()
    env = coassembly_v1.parallel_env(backend="kuka")
    rng = np.random.default_rng(seed)
    spaces = {a: env.action_space(a).shape for a in env.possible_agents}
    env.reset(seed=seed)

    def step() -> tuple[bool, int]:
        ended = 0
        if not env.agents:
            env.reset()
            ended = 1
        actions = {a: rng.uniform(-1.0, 1.0, shape) for a, shape in spaces.items()}
        obs, rewards, _, _, _ = env.step(actions)
        return _finite(*obs.values(), list(rewards.values())), ended

    warmup = min(1000, steps // 10)
    nan, episodes, rss0, elapsed = _random_play(steps, warmup, step, "soak kuka", progress)
    rss = _rss_mib() - rss0
    env.close()
    return {
        "backend": "kuka (ParallelEnv)",
        "steps": steps,
        "episodes": episodes,
        "nan": nan,
        "rss_growth_mib": rss,
        "clients_leaked": _free_client_id() - before,
        "steps_per_s": (steps - warmup) / max(elapsed, 1e-9),
    }


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hri-games soak", description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=10**6, help="point env-steps (default 10^6)")
    p.add_argument(
        "--kuka-steps", type=int, default=10**5, help="kuka control steps (default 10^5)"
    )
    p.add_argument("--backend", nargs="+", choices=("point", "kuka"), default=["point", "kuka"])
    p.add_argument("--seed", type=int, help="seed (default: fresh entropy, printed)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the soaks; exit status 1 if a NaN or a leaked client was seen."""
    args = _parser().parse_args(argv)
    for name in ("steps", "kuka_steps"):
        if getattr(args, name) < 1:
            print(f"hri-games soak: --{name.replace('_', '-')} must be >= 1", file=sys.stderr)
            return 2
    seed = args.seed if args.seed is not None else fresh_seed(2**31)
    print(f"hri-games soak: seed {seed} (rerun: hri-games soak --seed {seed})")
    results = []
    if "point" in args.backend:
        results.append(soak_point(args.steps, seed, progress=not args.quiet))
    if "kuka" in args.backend:
        results.append(soak_kuka(args.kuka_steps, seed, progress=not args.quiet))
    bad = False
    for r in results:
        clients = (
            f", {r['clients_leaked']} PyBullet clients leaked" if "clients_leaked" in r else ""
        )
        print(
            f"{r['backend']}: {r['steps']} steps, {r['episodes']} episodes ended, {r['nan']} "
            f"steps with non-finite values, RSS growth {r['rss_growth_mib']:.2f} MiB{clients}, "
            f"{r['steps_per_s']:.3g} steps/s"
        )
        bad |= r["nan"] > 0 or r.get("clients_leaked", 0) > 0
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
