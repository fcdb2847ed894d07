"""Game metrics of any policy pair, per cell: local LQ and (opt-in) trained exploitability.

===================================  ====  ====================================================
metric                               unit  definition
===================================  ====  ====================================================
``exploitability_local_robot``       s     the robot's cost gain from its local LQ best
                                           response around the played episode
                                           (:mod:`hri_games.agents.local_best_response`,
                                           ``at="visited"``: over the errors the episode
                                           visited); cheap, always computed
``exploitability_local_human``       s     the same for the human
``exploitability_local_status``            ``ok``, ``diverged`` (the episode terminated or
                                           failed), ``unstable_fit``, ``no_best_response``
``exploitability_tv_robot``          s     the robot's cost gain from its finite-horizon best
                                           response in the time-varying linear game along the
                                           played episode (:func:`hri_games.agents.
                                           exploitability.finite_horizon_exploitability`):
                                           every pair, adaptive and learned included; cheap,
                                           always computed. The best response knows the
                                           episode's intent path in advance: the ORACLE gain,
                                           an upper bound on what a causal deviation gains
``exploitability_tv_human``          s     the same for the human
``exploitability_causal_robot``      s     the robot's cost gain from the certainty-equivalent
                                           receding deviator in the same game (:func:`hri_games.
                                           agents.finite_horizon.causal_response`: it knows the
                                           present, plans as if the intent stays where it is),
                                           ``max(0, raw)``: a LOWER bound on the causal
                                           exploitability; with the oracle, a bracket
``exploitability_causal_human``      s     the same for the human
``exploitability_causal_raw_robot``  s     the CE gain before ``max(0, .)`` (negative where its
                                           forecast does worse than the played law)
``exploitability_causal_raw_human``  s     the same for the human
``exploitability_tv_status``               ``ok``, ``diverged``, ``too_short``, ``general_sum``,
                                           ``ill_conditioned`` (a best-response recursion
                                           failed its check); the status of both bounds
``exploitability_tv_source``               each agent's law (:mod:`hri_games.agents.
                                           played_laws`): ``robot=...;human=...``
``exploitability_tv_cost_check``     1     the recursion's cost of the played laws over the
                                           episode's own cost (1 where the sampled game is the
                                           env's, one physics step per control step; far from 1
                                           where the played laws' linearised loop is expansive:
                                           the gain uses the recorded cost, exact, instead)
``exploitability_trained_robot``     s     the robot's cost gain from a best response trained
                                           against the frozen human
                                           (:func:`hri_games.agents.exploitability.
                                           trained_exploitability`), one training per cell with
                                           the cell's seed; only in suites with an
                                           ``exploitability`` table (costly)
``exploitability_trained_human``     s     the same for the human
``exploitability_trained_status``          as the local status
``fast_loop_eigenvalue``             1/s   adaptive robots: the largest real part of the
                                           linearised fast loop of update law (31) on X
                                           (:func:`hri_games.agents.adaptive_law.
                                           fast_loop_jacobian`, the designer's ``M_d = 3 g``),
                                           at the step of the largest human force on X: the
                                           loop's stability margin (> 0: unstable; the literal
                                           law always has a 0 eigenvalue, so its margin is ~0)
``fast_loop_fast_eigenvalue``        1/s   the real part of that Jacobian's largest-magnitude
                                           eigenvalue: the fast eigenvalue (closed form:
                                           ``literal_fast_eigenvalue``), near
                                           ``-(C_d + D_h)/M_d`` while the loop is fast-stable
===================================  ====  ====================================================

The fast-loop operating point: the X error ``x - x_d`` and the measured human force at that
step, the human's damping ``D_h`` (its ``damping``, else 0) and ``R1_hat = 1e-5 * 300 / K_x``
from the robot's X stiffness there (eq. (42) with the critic weights at their initial sum, an
approximation once they moved). Positive: the literal law's fast loop is unstable there (the
known fragility of the literal law, ``docs/paper_notes.md``); the plant, not the designer model,
decides whether it shows: on kuka the arm's 3-9 kg replace the 3 g the eigenvalue assumes.

The tables aggregate them over seeds with bootstrap intervals like every metric; NaN (no
number: a diverged episode, or the trained metric not requested) is left out and counted in no
mean. The local metric fits per-axis gains and uses an agent's exact gain where its held law is
known (:func:`~hri_games.agents.exploitability.known_gain`: force-mode corrective humans, fixed
impedance, LQ agents; an impedance-mode corrective arm or a stiffness-mode fixed spring as
part of the plant,
:func:`~hri_games.agents.local_best_response.rendered_arm_game`). It uses the human's
``true_cost`` if it has one, else the paper's weights, and the designer's model ``M_d = 3 g`` on
every backend (an approximation on kuka).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from hri_games.agents.adaptive import divergence
from hri_games.agents.adaptive_law import AdaptiveConfig, fast_loop_jacobian
from hri_games.agents.exploitability import (
    BestResponseBudget,
    known_gain,
    rendered_arm,
    rendered_spring,
    trained_exploitability,
)
from hri_games.agents.finite_horizon import bracket as fh_bracket
from hri_games.agents.finite_horizon import played_cost
from hri_games.agents.local_best_response import (
    episode_arrays,
    fit_local_pair,
    local_exploitability,
)
from hri_games.agents.played_laws import episode_game

__all__ = ["fast_loop_at_peak", "game_metrics"]

AGENTS = ("robot", "human")


def _local(steps: list[dict], robot, human, dt: float, diverged: bool) -> dict[str, Any]:
    nan = math.nan
    if diverged or len(steps) < 3:
        status = "diverged" if diverged else "too_short"
        return {"exploitability_local_status": status,
                **{f"exploitability_local_{a}": nan for a in AGENTS}}  # fmt: skip
    # The first step's starting state is the reset's: start the fit at the second step.
    fit = fit_local_pair([episode_arrays(steps[0], steps[1:])])
    # Known held laws enter with their exact gains (one episode does not identify feedback
    # from feedforward in a quasi-static pull: hri_games.agents.exploitability.known_gain).
    K1, K2, arm = known_gain(robot), known_gain(human), rendered_arm(human)
    spring = rendered_spring(robot)
    K2 = np.zeros_like(arm) if arm is not None else K2  # a rendered arm: the plant's, no correction
    K1 = np.zeros_like(spring) if spring is not None else K1
    fit = replace(fit, K1=fit.K1 if K1 is None else K1, K2=fit.K2 if K2 is None else K2)
    out = local_exploitability(fit, dt=dt, cost=getattr(human, "true_cost", None), at="visited",
                               arm_gain=arm, robot_spring=spring)  # fmt: skip
    statuses = {status for status, _, _ in out.values()}
    return {
        "exploitability_local_status": "ok" if statuses == {"ok"} else "/".join(sorted(statuses)),
        **{f"exploitability_local_{a}": out[a][1] for a in AGENTS},
    }


def _finite_horizon(steps, robot, human, cell, diverged: bool) -> dict[str, Any]:
    keys = [f"exploitability_{kind}_{a}" for kind in ("tv", "causal", "causal_raw") for a in AGENTS]
    keys.append("exploitability_tv_cost_check")
    status = "diverged" if diverged else "too_short" if len(steps) < 3 else "ok"
    if status == "ok" and cell.env_kwargs.get("game", "coordination") != "coordination":
        status = "general_sum"  # the sampled game bears the human's cost for both agents
    out: dict[str, Any] = {**dict.fromkeys(keys, math.nan), "exploitability_tv_source": ""}
    if status == "ok":
        physics_dt = float(cell.env_kwargs.get("physics_dt", 1e-3))
        # The runner does not keep the reset's state: the horizon starts at the first step's end.
        game, source = episode_game(robot, human, steps[0], steps[1:], dt=cell.control_dt,
                                    substeps=round(cell.control_dt / physics_dt),
                                    cost=getattr(human, "true_cost", None))  # fmt: skip
        episode = sum(float(s["cost"]) for s in steps[1:])
        out["exploitability_tv_cost_check"] = played_cost(game) / episode if episode else math.nan
        out["exploitability_tv_source"] = ";".join(f"{a}={source[a]}" for a in AGENTS)
        estimates = fh_bracket(game)
        statuses = {b.status for b in estimates.values()}
        status = "ok" if statuses == {"ok"} else "/".join(sorted(statuses - {"ok"}))
        for agent, b in estimates.items():
            out[f"exploitability_tv_{agent}"] = b.oracle
            out[f"exploitability_causal_{agent}"] = b.causal
            out[f"exploitability_causal_raw_{agent}"] = b.causal_raw
    return {"exploitability_tv_status": status, **out}


def _trained(cell, build_agents) -> dict[str, Any]:
    spec = cell.exploitability
    budget = BestResponseBudget(spec["timesteps"], (cell.seed,), spec["algo"],
                                dict(spec.get("hyperparams", {})))  # fmt: skip
    robot, human = build_agents(cell)
    env_kwargs = {"backend": cell.backend, "scenario": cell.build_scenario(),
                  "control_dt": cell.control_dt, **cell.env_kwargs}  # fmt: skip
    out = trained_exploitability(robot, human, budget=budget, env_kwargs=env_kwargs,
                                 episodes=[cell.seed], agents=spec["agents"])  # fmt: skip
    statuses = {e.status for e in out.values()}
    record: dict[str, Any] = {"exploitability_trained_status": "/".join(sorted(statuses))}
    for agent in AGENTS:
        record[f"exploitability_trained_{agent}"] = out[agent].gain if agent in out else math.nan
    return record


def fast_loop_at_peak(robot, human, played: dict) -> tuple[float, float, dict]:
    """``(margin, fast eigenvalue, operating point)`` of the module docstring; NaNs (and an
    empty point) for a robot without the adaptive law, or where the X stiffness at the peak is
    not finite and positive (a diverged law)."""
    nan: tuple[float, float, dict] = (math.nan, math.nan, {})
    config, steps = getattr(robot, "config", None), played["steps"]
    if not isinstance(config, AdaptiveConfig) or not steps:
        return nan
    forces = np.array([abs(s["f_measured"][0]) for s in steps])
    k = int(np.argmax(forces))
    stiffness = float(np.asarray(played["internal_stiffness"][k])[0])
    if not forces[k] > 0 or not math.isfinite(stiffness) or stiffness <= 0:
        return nan
    damping = np.asarray(getattr(human, "damping", 0.0), dtype=float).reshape(-1)[0]
    J, point = fast_loop_jacobian(
        config,
        error=float(steps[k]["x"][0] - steps[k]["x_d"][0]),
        human_force=float(steps[k]["f_measured"][0]),
        human_damping=float(damping),
        R1=1e-5 * 300.0 / stiffness,
    )
    eig = np.linalg.eigvals(J)
    point = {**point, "human_damping": float(damping)}
    return float(np.max(eig.real)), float(eig[np.argmax(np.abs(eig))].real), point


def game_metrics(cell, robot, human, played: dict, build_agents) -> dict[str, Any]:
    """The metrics of the module docstring for one cell's played episode."""
    # Diverged as the runner's flag defines it (hri_games.agents.adaptive.divergence): an episode
    # that ended, failed, or whose robot's own law diverged has no exploitability.
    internal = played.get("internal_stiffness")
    diverged = (
        played["status"] != "ok"
        or bool(played["terminated"])
        or getattr(robot, "diverged", False) is True
        or bool(internal and divergence(internal))
    )
    record = _local(played["steps"], robot, human, cell.control_dt, diverged)
    record.update(_finite_horizon(played["steps"], robot, human, cell, diverged))
    margin, fast, _ = fast_loop_at_peak(robot, human, played)
    record["fast_loop_eigenvalue"], record["fast_loop_fast_eigenvalue"] = margin, fast
    if cell.exploitability is not None:
        record.update(_trained(cell, build_agents))
    return record
