"""The hri-games command line: bench, tables, demo, train, train-ma, soak and perf.

``hri-games bench`` with no arguments runs the ``paper`` suite into ``./results/paper`` and
prints the comparison tables, the paper-reproduction report's location and the figures'.
``hri-games train ...`` parses its flags here and calls :func:`hri_games.agents.training.train`;
``hri-games perf ...`` hands its arguments to :func:`hri_games.benchmarks.perf.main`.

Bad input is a usage error (exit 2) that names the flag: argparse types and choices check what
the parser can; input errors found while setting up a command (an unknown env id, options that do
not go together) print ``hri-games COMMAND: error: ...``. Errors from inside a run keep their
traceback.

The command line sits at the top layer (benchmarks), so the core package imports none of it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shlex
import sys
import textwrap
from pathlib import Path

from hri_games.envs.backends import BACKENDS
from hri_games.seeding import fresh_seed

__all__ = ["main"]

# The robots the demo compares with the fixed 300 N/m one: the paper suite's adaptive robots.
DEMO_ROBOTS = ("adaptive_optimal", "adaptive_robust")


class SetupError(ValueError):
    """Bad input found while setting a command up (after parsing): ``hri-games CMD: error: ...``."""


def _plural(count: int, noun: str) -> str:
    return f"{count} {noun}" if count == 1 else f"{count} {noun}s"


def _int_type(low: int, what: str):
    """An argparse type: an int >= ``low`` (the error says ``what`` is expected)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"expected {what}, got {value}")
        return value

    parse.__name__ = what  # argparse names the type in some messages
    return parse


_positive_int = _int_type(1, "a positive integer")
_non_negative_int = _int_type(0, "a non-negative integer")


def _seed(text: str) -> int:
    """An argparse type: a seed as :func:`hri_games._validation.check_seed` takes it."""
    from hri_games._validation import check_seed

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"seed must be an integer, got {text!r}") from None
    try:
        return check_seed(value, "seed", sequence=False)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _json_object(text: str) -> dict:
    """An argparse type: a JSON object (``{...}``)."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"not valid JSON ({exc}): {text!r}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object {{...}}, got {text!r}")
    return value


def _suites_help() -> str:
    from hri_games.benchmarks.spec import list_suites

    try:
        suites = list_suites()
    except Exception as exc:
        return f"(cannot list the built-in suites: {exc})"
    return "\n".join(
        textwrap.fill(text, width=88, initial_indent=f"  {name:<12} ", subsequent_indent=" " * 15)
        for name, text in suites.items()
    )


def _bench_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "bench",
        help="run a benchmark suite, print tables, write report and figures",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=textwrap.dedent(
            """\
            Run a grid of episodes (scenario x backend x robot x human x kwargs x seed), save
            one record per cell as it finishes, then write tables, a summary CSV, the report and
            figures under one folder (default ./results/<suite>).

            Built-in suites (--suite; default: paper):
            """
        )
        + _suites_help()
        + textwrap.dedent(
            """

            A spec file (--spec FILE.toml) has the same format: see the docstring of
            hri_games.benchmarks.spec. Filters select cells by label; --seeds replaces the
            suite's seed list (explicit seeds: 0,1,2 or 0-4).
            """
        ),
    )
    which = p.add_mutually_exclusive_group()
    which.add_argument("--suite", help="built-in suite name (default: paper)")
    which.add_argument("--spec", metavar="FILE", help="a TOML spec file")
    p.add_argument("--robot", nargs="+", metavar="LABEL", help="only these robots")
    p.add_argument("--human", nargs="+", metavar="LABEL", help="only these humans")
    p.add_argument("--backend", nargs="+", choices=BACKENDS, help="only these backends")
    p.add_argument("--scenario", nargs="+", metavar="LABEL", help="only these scenarios")
    p.add_argument("--seeds", metavar="LIST", help="seeds to run instead of the suite's")
    p.add_argument("--out", metavar="DIR", help="output folder (default ./results/<suite>)")
    p.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="worker processes (default: all cores)",
    )
    p.add_argument(
        "--executor",
        choices=("process", "ray"),
        default="process",
        help="process: a local process pool (default); ray: Ray tasks, on a local Ray started "
        "for the run (needs hri-games[ray]) or on the cluster at --address",
    )
    p.add_argument(
        "--address",
        metavar="auto|HOST:PORT",
        help="a running Ray cluster (started with `ray start --head`); implies --executor ray",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="keep the finished cells of --out whose records check out, run the rest",
    )
    p.add_argument(
        "--rerun-stale",
        action="store_true",
        help="with --resume: also re-run records made by another commit or library versions",
    )
    p.add_argument(
        "--max-cells",
        type=int,
        default=None,
        metavar="N",
        help="refuse specs that expand to more than N cells (default: 50000)",
    )
    p.add_argument("--no-timeseries", action="store_true", help="do not keep per-cell .npz series")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no tables")
    return p


def _reproduce_command(args, suite_name: str, out: Path) -> str:
    """The ``hri-games bench`` command that runs the same cells into ``out``: every option that
    selects or changes cells (the cap too: a spec over the default needs it to load)."""
    argv = ["hri-games", "bench"]
    argv += ["--spec", args.spec] if args.spec else ["--suite", suite_name]
    for flag in ("robot", "human", "backend", "scenario"):
        if getattr(args, flag):
            argv += [f"--{flag}", *getattr(args, flag)]
    if args.seeds:
        argv += ["--seeds", args.seeds]
    if args.max_cells is not None:
        argv += ["--max-cells", str(args.max_cells)]
    if args.no_timeseries:
        argv += ["--no-timeseries"]
    argv += ["--out", str(out)]
    return shlex.join(argv)


def _check_bench_args(parser: argparse.ArgumentParser, args) -> None:
    if args.rerun_stale and not args.resume:
        parser.error("--rerun-stale acts only with --resume (without it every cell runs)")


def _bench(args) -> int:
    from hri_games.benchmarks.executors import make_executor
    from hri_games.benchmarks.outputs import write_outputs
    from hri_games.benchmarks.runner import PRELOAD, run_suite
    from hri_games.benchmarks.spec import MAX_CELLS, SpecError, load_suite, parse_seeds

    if isinstance(args.workers, int) and args.workers < 1:
        raise SpecError(f"--workers must be a positive integer, got {args.workers}")
    max_cells = MAX_CELLS if args.max_cells is None else args.max_cells
    if max_cells < 1:
        raise SpecError(f"--max-cells must be a positive integer, got {max_cells}")
    suite = load_suite(args.spec or args.suite or "paper", max_cells=max_cells)
    if args.seeds:
        suite = suite.with_seeds(parse_seeds(args.seeds))
    suite = suite.filter(
        robots=args.robot, humans=args.human, backends=args.backend, scenarios=args.scenario
    )
    if args.no_timeseries:
        cells = tuple(dataclasses.replace(c, timeseries=False) for c in suite.cells)
        suite = dataclasses.replace(suite, cells=cells)
    if not suite.cells:
        raise SpecError("the filters leave no cells to run")
    out = Path(args.out) if args.out else Path("results") / suite.name
    command = _reproduce_command(args, suite.name, out)
    workers = max(1, min(args.workers, len(suite.cells)))
    kind = "ray" if args.address else args.executor
    executor = make_executor(workers, PRELOAD, kind=kind, address=args.address)
    where = f"Ray at {args.address}" if args.address else f"{workers} {kind} worker(s)"
    print(
        f"hri-games bench: suite {suite.name!r}, {_plural(len(suite.cells), 'cell')}, seeds "
        f"{sorted({c.seed for c in suite.cells})}, {where}; writing to {out}/"
    )
    try:
        result = run_suite(
            suite,
            out,
            executor=executor,
            resume=args.resume,
            rerun_stale=args.rerun_stale,
            progress=not args.quiet,
            command=command,
        )
    except KeyboardInterrupt:
        print(
            f"\ninterrupted: finished cells are saved in {out}/cells; rerun with --resume",
            file=sys.stderr,
        )
        return 130
    markdown, files = write_outputs(
        out, result.records, command=command, report=suite.report, figures=not args.no_figures
    )
    if not args.quiet:
        print(markdown)
    _print_summary(result, {**result.files, **files})
    return 0


def _print_summary(result, files: dict) -> None:
    recs = result.records
    steps = sum(float(r.get("steps", 0)) for r in recs)
    parts = {
        k: sum(float(r.get(k, 0.0)) for r in recs) for k in ("wall_time", "time_env", "time_agents")
    }
    errors = sum(r.get("status") != "ok" for r in recs)
    print(
        f"{_plural(result.ran, 'cell')} run, {result.reused} reused, {errors} with errors, "
        f"in {result.wall_time:.1f} s wall time."
    )
    if steps and result.ran:
        overhead = parts["wall_time"] - parts["time_env"] - parts["time_agents"]
        print(
            f"Per control step: env {1e6 * parts['time_env'] / steps:.1f} us, agents "
            f"{1e6 * parts['time_agents'] / steps:.1f} us, runner and metrics "
            f"{1e6 * overhead / steps:.1f} us (over {int(steps)} steps)."
        )
    print(f"Files in {result.out}/:")
    for name, path in files.items():
        print(f"  {name:<28} {path}")


def _tables(args) -> int:
    import json

    from hri_games.benchmarks.outputs import write_outputs
    from hri_games.benchmarks.store import read_records

    folder = Path(args.folder)
    manifest = json.loads((folder / "manifest.json").read_text(encoding="utf-8"))
    records = read_records(folder)
    report = manifest.get("spec", {}).get("report")
    command = manifest.get("command") or f"hri-games tables {folder}"
    markdown, files = write_outputs(
        folder, records, command=command, report=report, figures=not args.no_figures
    )
    print(markdown)
    for name, path in files.items():
        print(f"  {name:<28} {path}")
    return 0


def _demo(args) -> int:
    import numpy as np

    from hri_games.benchmarks.episode import run_episode
    from hri_games.benchmarks.outcomes import episode_outcome
    from hri_games.benchmarks.spec import load_suite

    seed = args.seed if args.seed is not None else fresh_seed(2**31)
    suite = load_suite("paper").filter(
        scenarios=["case2"], backends=[args.backend], robots=[args.robot, "stiff"]
    )
    print(
        f"demo: case 2 (the human pulls the robot P1 -> P1' along X), backend {args.backend}, "
        f"seed {seed} (rerun: hri-games demo --backend {args.backend} --robot {args.robot} "
        f"--seed {seed})"
    )
    results = {}
    for template in {c.robot: c for c in suite.cells}.values():
        results[template.robot] = run_episode(dataclasses.replace(template, seed=seed))
    ts = results[args.robot].series
    rec = results[args.robot].record
    if ts is None:  # the episode failed with an unexpected exception
        print(f"{args.robot}: {rec['error']}\n{rec['traceback']}", file=sys.stderr)
        return 1
    before = ts.stiffness[np.searchsorted(ts.t, 1.0)]
    print(
        f"{args.robot}: stiffness X/Y (N/m) at t = 1 s {before[0]:.0f}/{before[1]:.0f}, "
        f"min while the human pushes {rec['stiffness_engaged_min_x']:.0f}/"
        f"{rec['stiffness_engaged_min_y']:.0f}, at release {rec['stiffness_release_x']:.0f}/"
        f"{rec['stiffness_release_y']:.0f}, final {rec['stiffness_final_x']:.0f}/"
        f"{rec['stiffness_final_y']:.0f}; status {episode_outcome(rec)}"
    )
    for label, res in results.items():
        r = res.record
        print(
            f"  {label:<18} human effort {r['human_effort']:6.2f} N s, peak force "
            f"{r['human_peak_force']:5.1f} N, felt stiffness {r['felt_stiffness']:6.1f} N/m, "
            f"final error {100 * r['final_error']:.2f} cm, {episode_outcome(r)}"
        )
    return 0


def _penalty(text: str) -> float | str:
    """An argparse type: ``auto`` or a finite number >= 0."""
    from hri_games._validation import check_number

    if text == "auto":
        return text
    try:
        return check_number(float(text), "the penalty", low=0.0)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected 'auto' or a number >= 0, got {text!r}"
        ) from None


def _population(text: str) -> str | list:
    """An argparse type: a population name or a JSON member list, checked as ``train`` does."""
    from hri_games.agents.populations import population_spec

    value = text
    if text.lstrip().startswith("["):
        try:
            value = json.loads(text)
        except json.JSONDecodeError as exc:
            raise argparse.ArgumentTypeError(f"not valid JSON ({exc}): {text!r}") from None
    try:
        population_spec(value)
    except (TypeError, ValueError) as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return value


def _train_arguments(p: argparse.ArgumentParser) -> None:
    from hri_games.agents.hyperparams import ALGORITHMS
    from hri_games.agents.populations import POPULATIONS
    from hri_games.agents.training import VEC_ENVS

    p.add_argument("--algo", choices=sorted(ALGORITHMS), required=True)
    p.add_argument("--env", default="hri_games/CoAssemblyRobot-v1", help="Gymnasium env id")
    p.add_argument("--env-kwargs", type=_json_object, default={}, help="JSON dict of env kwargs")
    p.add_argument("--timesteps", type=_positive_int, default=100_000)
    p.add_argument("--seed", type=_seed, help="default: a fresh seed, recorded in the config")
    p.add_argument("--n-envs", type=_positive_int, default=1)
    p.add_argument("--vec-env", choices=VEC_ENVS, default="dummy",
                   help="SB3 DummyVecEnv, SubprocVecEnv, or 'native': the package's vector env "
                        "(point backend, same-step autoreset; no --population)")  # fmt: skip
    p.add_argument("--eval-freq", type=_non_negative_int, default=0,
                   help="env steps between evaluations (0: none)")  # fmt: skip
    p.add_argument("--eval-episodes", type=_positive_int, default=5)
    p.add_argument(
        "--population",
        type=_population,
        default=None,
        help=f"human population: one of {sorted(POPULATIONS)} or a JSON member list",
    )
    p.add_argument("--termination-penalty", type=_penalty, default=None,
                   help="the env's termination_penalty: 'auto' (its default) or a number "
                        ">= 0 (0 disables it)")  # fmt: skip
    p.add_argument("--action-transform", type=_json_object, default=None,
                   help='JSON, e.g. {"name": "log_stiffness", "low": 10, "high": 3e3}')  # fmt: skip
    p.add_argument("--hyperparams", type=_json_object, default=None, help="JSON overrides")
    p.add_argument("--tensorboard-log", default=None)
    p.add_argument("--out", default=None, help="path prefix for <out>.zip and <out>.json")
    p.add_argument("--torch-threads", type=_positive_int, default=1)
    p.add_argument("--no-progress-bar", action="store_true")
    p.add_argument("--verbose", type=int, default=0)


def _check_train_setup(args) -> None:
    """The input errors ``train`` would find while setting up, as :class:`SetupError`s naming
    the flags (raised before any training, so that errors from training keep their traceback).
    Builds one env of the run, as ``train`` does first."""
    import gymnasium as gym
    import numpy as np

    from hri_games.agents.checkpoint_config import learner_of
    from hri_games.agents.learned import apply_action_transform
    from hri_games.agents.populations import population_spec

    if args.vec_env == "native" and args.population is not None:
        raise SetupError(
            "--population needs --vec-env dummy or subproc: the native vector env holds one "
            "partner model for all its envs"
        )
    try:
        gym.spec(args.env)
    except gym.error.Error as exc:  # NameNotFound, VersionNotFound, ...
        raise SetupError(f"--env {args.env}: {exc}") from None
    env_kwargs = dict(args.env_kwargs)
    if args.termination_penalty is not None:
        env_kwargs["termination_penalty"] = args.termination_penalty
    population = None if args.population is None else population_spec(args.population)
    run = {"env_id": args.env, "env_kwargs": env_kwargs, "population": population}
    where = f"--env {args.env}"
    if args.env_kwargs:
        where += f" --env-kwargs {json.dumps(args.env_kwargs)}"
    try:
        learner = learner_of(run)  # builds the env (with the first member's kwargs)
    except (ValueError, gym.error.Error) as exc:  # WrongTypeError is a ValueError
        raise SetupError(f"{where}: {exc}") from None
    except TypeError as exc:  # an unknown keyword, or an env that is not a CoAssembly view
        if "keyword argument" not in str(exc) and "single-agent view" not in str(exc):
            raise
        raise SetupError(f"{where}: {exc}") from None
    if args.action_transform is not None:
        try:
            apply_action_transform(np.zeros(2), args.action_transform)
        except KeyError as exc:
            raise SetupError(f"--action-transform {args.action_transform}: no key {exc}") from None
        except (TypeError, ValueError) as exc:
            raise SetupError(f"--action-transform {args.action_transform}: {exc}") from None
        if (learner["role"], learner["action_mode"]) != ("robot", "stiffness"):
            raise SetupError(
                f"--action-transform needs the robot's stiffness action mode; {args.env} "
                f"trains the {learner['role']} in {learner['action_mode']!r} mode"
            )


def _train(args) -> int:
    """``hri-games train``: train, print where the checkpoint went (one JSON line)."""
    import torch

    from hri_games.agents.training import train

    _check_train_setup(args)
    torch.set_num_threads(args.torch_threads)
    population = args.population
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
    evaluations = result.config["evaluations"]
    if evaluations is not None:
        returns = evaluations["mean_return"]
        summary["evaluations"] = len(returns)
        summary["last_eval_mean_return"] = returns[-1] if returns else None
        if not returns:  # EvalCallback evaluates every --eval-freq steps, none fit in the run
            print(
                f"hri-games train: no evaluation ran: one runs every --eval-freq "
                f"{args.eval_freq} steps, the run had --timesteps {args.timesteps}",
                file=sys.stderr,
            )
    if result.model_path is not None:
        summary["model"] = str(result.model_path)
        summary["config"] = str(result.config_path)
    print(json.dumps(summary))
    return 0


def _train_ma(args) -> int:
    from hri_games.agents import rllib_training

    try:
        return rllib_training.run(args)
    except ValueError as exc:  # bad names, spaces, checkpoints: the message names them
        print(f"hri-games train-ma: error: {exc}", file=sys.stderr)
        return 2


def _version() -> str:
    """The installed distribution's version (the source tree's when not installed)."""
    from importlib import metadata

    try:
        return metadata.version("hri-games")
    except metadata.PackageNotFoundError:
        from hri_games import __version__

        return __version__


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hri-games", description=__doc__.split("\n")[0])
    parser.add_argument(
        "--version", action="version", version=f"hri-games {_version()}", help="print the version"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    _bench_parser(sub)
    t = sub.add_parser(
        "tables",
        help="rebuild tables, report and figures of a results folder",
        description="Rebuild tables.md, summary.csv, report.md and the figures of a folder "
        "written by hri-games bench, from its records and manifest (no episode is re-run).",
    )
    t.add_argument("folder", help="a folder written by hri-games bench")
    t.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    d = sub.add_parser(
        "demo",
        help="a short case-2 run printing the stiffness drop",
        description="Play the paper's case 2 (the human pulls the robot from P1 towards P1' "
        "along X) once with an adaptive robot and once with fixed 300 N/m impedance, on the "
        "same seed, and print the robot's stiffness, the human's effort, the final error and "
        "each episode's outcome (ok, diverged, error or safety stop, as the benchmark "
        "classifies it).",
    )
    d.add_argument("--backend", choices=BACKENDS, default="point")
    d.add_argument("--robot", choices=DEMO_ROBOTS, default="adaptive_optimal",
                   help="the adaptive robot (default: adaptive_optimal)")  # fmt: skip
    d.add_argument("--seed", type=_seed, help="seed >= 0 (default: fresh entropy, printed)")
    _train_arguments(
        sub.add_parser(
            "train",
            help="train an SB3 baseline on a CoAssembly view (see hri-games train --help)",
            description="Train an SB3 baseline on a CoAssembly view.",
        )
    )
    from hri_games.agents import rllib_training

    rllib_training.add_arguments(
        sub.add_parser(
            "train-ma",
            help="co-train robot and human with RLlib (needs hri-games[rllib]; see --help)",
            description=rllib_training.__doc__.split("\n")[0],
        )
    )
    sub.add_parser(
        "soak",
        help="long random-play runs per backend: NaNs, memory growth, leaked clients (--help)",
        add_help=False,
    )
    sub.add_parser(
        "perf",
        help="the perf suite: speed and memory against same-run references (see --help)",
        add_help=False,
    )
    return parser


def _subparser(parser: argparse.ArgumentParser, name: str) -> argparse.ArgumentParser:
    """The sub-command's parser (its ``error`` prints that command's usage)."""
    (action,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return action.choices[name]


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``hri-games`` console script."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] == "soak":
        from hri_games.benchmarks import soak

        return int(soak.main(argv[1:]) or 0)
    if argv and argv[0] == "perf":
        from hri_games.benchmarks import perf

        return int(perf.main(argv[1:]) or 0)
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command == "bench":
        _check_bench_args(_subparser(parser, "bench"), args)
    from hri_games._ray import RayMissingError
    from hri_games.benchmarks.executors import ExecutorError
    from hri_games.benchmarks.spec import SpecError
    from hri_games.benchmarks.store import OutDirLockedError

    handlers = {
        "bench": _bench,
        "tables": _tables,
        "demo": _demo,
        "train": _train,
        "train-ma": _train_ma,
    }
    if args.command not in handlers:
        parser.print_help()
        return 2
    try:
        return handlers[args.command](args)
    except (
        SpecError, SetupError, FileNotFoundError, OutDirLockedError, ExecutorError, RayMissingError
    ) as exc:  # fmt: skip
        print(f"hri-games {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
