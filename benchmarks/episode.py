"""Run one benchmark cell: build the agents and the env, play one episode, compute its record.

The loop is SB3's evaluation loop for two agents, with nothing but bookkeeping around
``predict`` and ``env.step``: the robot's ``infos`` dict (already copies, per the env's spec page)
is kept by reference and stacked once at the end. It measures the time spent in the agents and in
the env, so the runner's own overhead is ``wall_time - time_agents - time_env``.

Failures: errors while building the env or the agents propagate (a bad spec must stop the run;
the runner's preflight catches them before any cell runs). Inside the episode, a
:class:`~hri_games.errors.NonFiniteError` (raised by envs and agents on a NaN or infinite
action, observation or command: a diverging law feeding NaN back) ends the episode with
``status = "error"``, its message and ``diverged = 1``; the metrics are computed on the steps
played, and are all NaN when none was (an error at the first step): never a zero that would
read as a perfect score. Any other exception is a bug, not a result: the record holds
``status = "error"``, the message and the ``traceback``, and no metrics. ``diverged`` is also set
by :func:`hri_games.agents.adaptive.divergence` on the robot's own stiffness and by the robot's
own ``diverged`` flag (the adaptive controller). ``outcome`` sums it up
(:func:`hri_games.benchmarks.outcomes.episode_outcome`: ``"diverged"``, ``"error"``,
``"safety stop"`` or ``"ok"``); the tables count the failed ones and leave them out of every
mean.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from hri_games.agents.adaptive import divergence
from hri_games.agents.registry import make_human, make_robot
from hri_games.benchmarks.agent_metrics import agent_metrics
from hri_games.benchmarks.game_metrics import game_metrics
from hri_games.benchmarks.metrics import episode_metrics
from hri_games.benchmarks.outcomes import episode_outcome
from hri_games.benchmarks.series import TimeSeries
from hri_games.benchmarks.spec import Cell
from hri_games.errors import NonFiniteError
from hri_games.interface import SAFETY, ObservationLayout

__all__ = ["EpisodeResult", "build_agents", "default_env_factory", "run_episode"]


@dataclass
class EpisodeResult:
    """What one cell produced: its flat record (metrics and bookkeeping) and time series."""

    record: dict[str, Any]
    series: TimeSeries | None  # None for an episode that failed with an unexpected exception


def default_env_factory(**kwargs):
    """``hri_games.envs.coassembly_v1.parallel_env(**kwargs)``, imported when first used."""
    from hri_games.envs import coassembly_v1

    return coassembly_v1.parallel_env(**kwargs)


def _action_mode(agent, role: str, name: str) -> str:
    mode = getattr(agent, "action_mode", None)
    if not isinstance(mode, str):
        raise TypeError(
            f"{role} {name!r} ({type(agent).__name__}) has no action_mode: the runner needs it "
            "to create the env (learned SB3 models get it from their loader)"
        )
    return mode


def build_agents(cell: Cell) -> tuple[Any, Any]:
    """The cell's robot and human, with ``dt = control_dt`` and the cell's kwargs."""
    robot = make_robot(cell.robot_name, dt=cell.control_dt, **cell.robot_kwargs)
    human = make_human(cell.human_name, dt=cell.control_dt, **cell.human_kwargs)
    return robot, human


def _initial_position(obs, infos, layout: ObservationLayout) -> np.ndarray:
    info = infos.get("robot", {}) if isinstance(infos, dict) else {}
    if "x" in info:
        return np.array(info["x"], dtype=float)
    return layout.get(obs["robot"], "x").astype(float)


def _play(env, robot, human, seeds: dict[str, int], m: int) -> dict[str, Any]:
    """One episode; returns the per-step data, timings and how it ended."""
    layout = ObservationLayout(m)
    obs, infos = env.reset(seed=seeds["env"])
    for agent, key in ((robot, "robot"), (human, "human")):
        if hasattr(agent, "reset"):
            agent.reset(seed=seeds[key])
    x0 = _initial_position(obs, infos, layout)
    read_k = robot.action_mode != "stiffness"
    has_k = hasattr(robot, "stiffness")
    no_k = np.full(m, np.nan)
    steps, human_costs, stiffness, internal = [], [], [], []
    r_state = h_state = None
    clock = time.perf_counter
    t_agents = t_env = 0.0
    end = {
        "terminated": False,
        "truncated": False,
        "status": "ok",
        "error": "",
        "non_finite": False,
    }
    try:
        while True:
            t0 = clock()
            a_r, r_state = robot.predict(obs["robot"], state=r_state, deterministic=True)
            a_h, h_state = human.predict(obs["human"], state=h_state, deterministic=True)
            t1 = clock()
            obs, _, terms, truncs, infos = env.step({"robot": a_r, "human": a_h})
            t2 = clock()
            t_agents += t1 - t0
            t_env += t2 - t1
            info = infos["robot"]
            steps.append(info)
            human_costs.append(infos["human"]["cost"])
            k = robot.stiffness if has_k else no_k
            internal.append(k)
            stiffness.append(k if read_k else info["robot_stiffness"])
            if terms["robot"] or truncs["robot"]:
                end["terminated"], end["truncated"] = bool(terms["robot"]), bool(truncs["robot"])
                break
    except NonFiniteError as exc:
        end["status"], end["error"] = "error", f"{type(exc).__name__}: {exc}"
        end["non_finite"] = True
    end["safety"] = SAFETY[int(steps[-1]["safety"])] if steps else ""  # the code's name
    return {
        "x0": x0,
        "steps": steps,
        "human_costs": human_costs,
        "stiffness": stiffness,
        "internal_stiffness": internal,
        "time_agents": t_agents,
        "time_env": t_env,
        **end,
    }


def _divergence(played: dict, robot) -> str:
    """Why the episode counts as diverged ("" if not): the one definition on the robot's own
    stiffness (the env clips what it renders), its own flag, or a non-finite error."""
    if played["non_finite"]:
        return played["error"]
    if getattr(robot, "diverged", False) is True:
        return str(getattr(robot, "divergence_reason", "") or "the robot reports diverged")
    return divergence(played["internal_stiffness"]) if played["internal_stiffness"] else ""


def run_episode(cell: Cell, env_factory: Callable[..., Any] | None = None) -> EpisodeResult:
    """Play ``cell`` (sub-seeds from ``SeedSequence(cell.seed).spawn(3)``) and score it."""
    start = time.perf_counter()
    seeds = cell.sub_seeds()
    robot, human = build_agents(cell)
    m = int(getattr(getattr(robot, "layout", None), "m", None) or getattr(robot, "m", 2) or 2)
    env = (env_factory or default_env_factory)(
        backend=cell.backend,
        scenario=cell.build_scenario(),
        robot_action=_action_mode(robot, "robot", cell.robot),
        human_action=_action_mode(human, "human", cell.human),
        control_dt=cell.control_dt,
        **cell.env_kwargs,
    )
    try:
        played = _play(env, robot, human, seeds, m)
    except Exception as exc:  # a bug: recorded with its traceback, not scored
        record = {
            "status": "error",
            "error": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(),
            **{f"{who}_seed": s for who, s in seeds.items()},
            "wall_time": time.perf_counter() - start,
            "outcome": "error",  # episode_outcome's word for it
        }
        return EpisodeResult(record=record, series=None)
    finally:
        env.close()
    series = TimeSeries.from_steps(
        cell.control_dt, played["x0"], played["steps"], played["stiffness"], played["human_costs"]
    )
    metrics = episode_metrics(series)
    metrics.update(agent_metrics(robot, human, cell.control_dt, m))
    if not played["steps"]:  # nothing was played: no metric has a value (never a 0)
        metrics = {k: (0.0 if k == "steps" else float("nan")) for k in metrics}
    metrics.update(game_metrics(cell, robot, human, played, build_agents))
    why = _divergence(played, robot)
    if why:
        metrics["diverged"] = 1.0
    record = {
        **{k: played[k] for k in ("status", "error", "safety")},
        "divergence": why,
        "terminated": float(played["terminated"]),
        "truncated": float(played["truncated"]),
        **metrics,
        **{f"{who}_seed": s for who, s in seeds.items()},
        "time_agents": played["time_agents"],
        "time_env": played["time_env"],
        "wall_time": time.perf_counter() - start,
    }
    record["outcome"] = episode_outcome(record)
    return EpisodeResult(record=record, series=series)
