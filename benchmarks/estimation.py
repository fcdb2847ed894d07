"""Estimation accuracy: the adaptive controller's estimate of the human's cost (31) against truth.

For humans whose cost weights are known (:class:`~hri_games.agents.human_lq.LQOptimalHuman`
exposes ``theta``: Remark 1's ``[diag Q1, diag Q2, diag R1, diag R2]``), every control step of an
episode gives the robot's estimate ``theta_hat(t)`` (``AdaptiveOptimalController.history``, with
``record_history=True``) and its error per weight, ``theta_hat_i(t) / theta_i``. The weights span
seven decades, so each is scored by its own ratio (1 = exact), and overall by
``max_i |ln(theta_hat_i / theta_i)|`` (the worst factor, in log units).

:func:`estimation_runs` plays every scenario x backend x law x human; :func:`estimation_table`
gives the ratios of the X-axis weights at chosen times, :func:`plot_estimation` one figure per
scenario. ``python -m hri_games.benchmarks.estimation --seed S --out DIR`` writes both (about a
minute of CPU on the point backend, a few on kuka).

Three humans by default: ``lq_optimal`` with the paper's weights, which are also the controller's
initial estimates (does the estimate stay at the truth?), one whose weights differ from the
initial guess (Q1 x 3, R2 / 3: does it move towards them?), and the corrective arm (300 N/m,
6 N s/m, rendered continuously) with its equivalent weights as the truth:
:func:`~hri_games.agents.equivalent_cost.equivalent_cost` against the robot's initial 300 N/m
spring in continuous time (the arm and the robot's stiffness are both rendered inside the physics
step, and (31) is a continuous-time estimate), exact there: ``Q1 = 80.1``, ``Q2 = 0.0463`` with
``R1 = 1e-5``, ``R2 = 3e-4`` fixed at the initial estimates (a cost's scale and its ``R1`` / state
split are not identifiable from a gain, so for this human only ``Q1`` and ``Q2`` are informative).
Measured (case 2, seed 0, 1 ms): neither law moves ``Q1_hat`` or ``Q2_hat`` from the initial
guess under this human (ratios 1.25 and 21.6 throughout, on both backends); only ``R1_hat`` and
``R2_hat`` move (stabilised law: ``R1`` x 4 by the end; literal law on kuka: ``R1_hat < 0``).
The per-axis ``corrective_x`` is left out: its compliant Y axis has zero equivalent weights (no
finite ratio), and no exact ones since the robot's force costs it ``R1 > 0`` there.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hri_games.agents import make_human, make_robot
from hri_games.agents.equivalent_cost import equivalent_cost
from hri_games.benchmarks.outcomes import episode_outcome
from hri_games.cost import QuadraticCost
from hri_games.envs.coassembly import CoAssemblyEnv

__all__ = [
    "EstimationRun",
    "estimation_runs",
    "estimation_table",
    "plot_estimation",
    "true_theta",
]

LAWS = {"adaptive_optimal": "literal", "adaptive_robust": "stabilised"}
# name -> (registered human, its kwargs)
HUMANS: dict[str, tuple[str, dict[str, object]]] = {
    "lq_paper": ("lq_optimal", {}),
    # Remark 1's theta = [diag Q1, diag Q2, diag R1, diag R2]: Q1 x 3 and R2 / 3 of the paper's.
    "lq_shifted": (
        "lq_optimal",
        {"cost": QuadraticCost.from_theta([300, 300, 1, 1, 1e-5, 1e-5, 1e-4, 1e-4])},
    ),
    "corrective_300": ("corrective", {"stiffness": 300.0}),
}
# The robot spring the corrective human's equivalent weights are derived against: the adaptive
# controllers' initial 300 N/m per axis (u = K (x_d - x), no damping).
DESIGN_ROBOT_GAIN = np.hstack([300.0 * np.eye(2), np.zeros((2, 2))])
WEIGHTS = ("Q1_x", "Q1_y", "Q2_x", "Q2_y", "R1_x", "R1_y", "R2_x", "R2_y")
TIMES = (0.0, 2.0, 4.5, 7.0, 12.0)  # s: start, engagement, P1' reached, release, end (case 2)


@dataclass(frozen=True)
class EstimationRun:
    """One episode: ``t`` (s), ``ratio`` ``theta_hat(t) / theta`` ``(steps, 4m)``, labels, and
    how it ended (:func:`~hri_games.benchmarks.outcomes.episode_outcome`: only "ok" is a
    result)."""

    scenario: str
    backend: str
    robot: str
    human: str
    t: np.ndarray
    ratio: np.ndarray
    outcome: str

    @property
    def worst_log_error(self) -> np.ndarray:
        """``max_i |ln(theta_hat_i / theta_i)|`` per step (NaN where an estimate is <= 0)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            out = np.abs(np.log(self.ratio)).max(axis=1)
        out[np.any(self.ratio <= 0, axis=1)] = np.nan
        return out


def _run(scenario, backend, robot_name, human_name, seed, control_dt) -> EstimationRun:
    robot = make_robot(robot_name, dt=control_dt, record_history=True)
    registered, kwargs = HUMANS[human_name]
    human = make_human(registered, dt=control_dt, **kwargs)
    env = CoAssemblyEnv(backend=backend, scenario=scenario, control_dt=control_dt,
                        robot_action=robot.action_mode, human_action=human.action_mode)  # fmt: skip
    obs, _ = env.reset(seed=seed)
    robot.reset(seed=seed)
    human.reset(seed=seed)
    terminated = False
    while env.agents:
        actions = {"robot": robot.predict(obs["robot"])[0], "human": human.predict(obs["human"])[0]}
        obs, _, terms, _, _ = env.step(actions)
        terminated = terminated or any(terms.values())
    env.close()
    hist = robot.history
    label = scenario if isinstance(scenario, str) else scenario.name
    outcome = episode_outcome({"diverged": robot.diverged, "terminated": terminated})
    return EstimationRun(label, backend, robot_name, human_name, hist["t"],
                         hist["theta"] / true_theta(human), outcome)  # fmt: skip


def true_theta(human) -> np.ndarray:
    """Remark 1's ``theta`` of a human with known weights: its own (LQ humans) or, for a
    corrective arm, the equivalent weights of the module docstring."""
    if hasattr(human, "theta"):
        return np.asarray(human.theta, dtype=float)
    out = equivalent_cost(human, DESIGN_ROBOT_GAIN, None)
    if not out.exact:
        raise ValueError(
            f"human: {type(human).__name__} has no exact equivalent weights against the design "
            f"robot (gain error {out.gain_error:.3g}); no truth to score an estimate against"
        )
    return out.cost.to_theta()


def estimation_runs(
    scenarios=("case1", "case2"), backends=("point", "kuka"), robots=tuple(LAWS),
    humans=tuple(HUMANS), *, seed: int, control_dt: float = 1e-3, progress: bool = True,
) -> list[EstimationRun]:  # fmt: skip
    """Every combination, one episode each, the env and both agents reset with ``seed`` (no
    default: a table is quoted with the seed that made it)."""
    from tqdm.auto import tqdm

    combos = [(s, b, r, h) for s in scenarios for b in backends for r in robots for h in humans]
    return [_run(s, b, r, h, seed, control_dt) for s, b, r, h in tqdm(combos, disable=not progress)]


def estimation_table(runs: list[EstimationRun], times=TIMES) -> str:
    """Markdown: per run, ``theta_hat / theta`` of the X-axis weights at ``times`` and the worst
    factor over all weights at the end; a failed run (diverged, safety stop) is one row marked
    with its outcome, no estimates: they are not results."""
    head = ["scenario", "backend", "law", "human", "t (s)", "Q1_x", "Q2_x", "R1_x", "R2_x",
            "worst factor (all 8)"]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for run in runs:
        if run.outcome != "ok":
            labels = [run.scenario, run.backend, LAWS.get(run.robot, run.robot), run.human]
            lines.append("| " + " | ".join([*labels, *["–"] * 5, f"✗ {run.outcome}"]) + " |")
            continue
        for t in times:
            if t > run.t[-1] + 1e-9:
                continue
            k = int(np.clip(np.searchsorted(run.t, t), 0, len(run.t) - 1))
            r = run.ratio[k]
            worst = float(np.exp(run.worst_log_error[k]))
            cells = [run.scenario, run.backend, LAWS.get(run.robot, run.robot), run.human,
                     f"{run.t[k]:.2f}", *(f"{r[i]:.3g}" for i in (0, 2, 4, 6)),
                     f"{worst:.3g}"]  # fmt: skip
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_estimation(runs: list[EstimationRun], scenario: str, path: Path) -> Path:
    """One figure per scenario: ``theta_hat_i / theta_i`` (X-axis weights) over time, a panel
    per backend x law, a line style per human; log scale, 1 = exact."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hri_games.benchmarks.plots import save_figure

    mine = [r for r in runs if r.scenario == scenario]
    panels = sorted({(r.backend, r.robot) for r in mine})
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.4), squeeze=False)
    styles = dict(zip(HUMANS, ("-", "--", "-."), strict=False))
    for ax, (backend, robot) in zip(axes[0], panels, strict=True):
        for run in (r for r in mine if (r.backend, r.robot) == (backend, robot)):
            for i, color in zip((0, 2, 4, 6), ("C0", "C1", "C2", "C3"), strict=True):
                with np.errstate(invalid="ignore"):
                    y = np.where(run.ratio[:, i] > 0, run.ratio[:, i], np.nan)
                failed = "" if run.outcome == "ok" else f", ✗ {run.outcome}"  # not a result
                ax.plot(run.t, y, styles.get(run.human, ":"), color=color,
                        label=f"{WEIGHTS[i]} ({run.human}{failed})")  # fmt: skip
        ax.set_yscale("log")
        ax.axhline(1.0, color="k", lw=0.5)
        ax.set_title(f"{scenario}, {backend}, {LAWS.get(robot, robot)}")
        ax.set_xlabel("t (s)")
    axes[0][0].set_ylabel("estimate / truth")
    axes[0][-1].legend(fontsize=6, loc="best")
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", required=True, help="folder for estimation.md and figures")
    parser.add_argument("--backend", nargs="+", default=["point", "kuka"])
    parser.add_argument("--seed", type=int, required=True, help="env and agents' seed")
    args = parser.parse_args(argv)
    runs = estimation_runs(backends=tuple(args.backend), seed=args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "estimation.md").write_text(estimation_table(runs))
    for scenario in sorted({r.scenario for r in runs}):
        plot_estimation(runs, scenario, out / f"estimation_{scenario}.png")
    print((out / "estimation.md").read_text())
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
