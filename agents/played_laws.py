"""Each agent's time-varying local law along a played episode, and the finite-horizon game.

From the env's step records (``infos["robot"]``: states, forces, rendered impedances) this
builds the :class:`~hri_games.agents.finite_horizon.FiniteHorizonGame` of the episode:

- **rendered parts**, from the records, per control step: a stiffness-mode robot's spring
  ``K_r,k = [diag K_k, 0]`` (``robot_stiffness``) and an impedance-mode human's arm
  ``K_a,k = [diag K_h, diag D_h]``, ``D_h = HUMAN_DAMPING_TIME K_h`` (``human_stiffness``;
  ``K_h = 0`` while released). Both are 0 for force actions. They enter the plant, so an
  adaptive robot's changing stiffness and a corrective arm's engagement are part of the game.
- **held laws** ``a_i = -L_i,k e + ff_i,k`` (the held force, or the correction on top of the
  rendered part; ``e = [x - x_h; x']``):

  * a *memoryless* policy (SB3 policies, the package's agents with ``batched = True``): ``L`` by
    central finite differences of the force its deterministic ``predict`` commands at the
    step's observation, perturbing ``x`` by ``FD_STEPS[0]`` m and ``x'`` by ``FD_STEPS[1]`` m/s
    (``x_h``, ``x_d`` and the measured force held: the partner's reaction through the measured
    force is not part of ``L``), minus the rendered part's ``-K`` (source
    ``"finite_difference"``);
  * a policy *with memory* (``batched = False``: the adaptive robots, hand guiding; a reaction
    delay, ``delay_steps > 0``: the noisy-rational human; integral action, ``integral_gain``):
    ``L = 0``. Its memory is not a function of the current observation, and calling its
    ``predict`` again would advance it, so its input is frozen as played: through a rendered
    impedance, the impedance as recorded (source ``"recorded_impedance"``); with force actions,
    the recorded force as an open-loop input (``"recorded_force"``: the frozen partner then does
    not react to a deviation within the episode, an approximation for a delayed hand, whose
    reaction comes ``delay_steps`` later).

The held inputs: ``a1 = u_k + K_r,k e_k``, ``a2 = f_k + K_a,k e_k`` from the recorded forces,
exact for a control step of one physics step (what the population suite plays) and for held
forces; with a rendered part over several physics steps the recorded force is the step's mean
and ``a`` an approximation (the check against the episode's cost shows by how much).
"""

from __future__ import annotations

import numpy as np

from hri_games.agents.finite_horizon import FiniteHorizonGame, sampled_steps
from hri_games.cost import QuadraticCost
from hri_games.interface import (
    HUMAN_DAMPING_TIME,
    HUMAN_FIELDS,
    HUMAN_OFFSET_SCALE,
    HUMAN_STIFFNESS_RANGE,
    LOG_STIFFNESS_RANGE,
    MAX_HUMAN_FORCE,
    MAX_ROBOT_FORCE,
    ROBOT_FIELDS,
    STIFFNESS_RANGE,
    ObservationLayout,
)
from hri_games.model import ImpedanceModel

__all__ = ["FD_STEPS", "episode_game", "has_memory", "observations"]

FD_STEPS = (1e-4, 1e-3)  # m, m/s: small against the episodes' errors, far above float32 noise


def has_memory(policy) -> bool:
    """Whether ``policy``'s action depends on more than the current observation (module
    docstring: ``batched = False``, a reaction delay, integral action)."""
    return (
        not getattr(policy, "batched", True)
        or getattr(policy, "delay_steps", 0) > 0
        or bool(np.any(getattr(policy, "integral_gain", 0.0)))
    )


def _state_rows(reset_info: dict, infos: list[dict]) -> list[dict]:
    """The state each step starts from (the reset's, then each step's end)."""
    return [reset_info, *infos[:-1]]


def observations(role: str, reset_info: dict, infos: list[dict], dt: float) -> np.ndarray:
    """``(N, n)`` float64 observations of ``role`` at each step's start, rebuilt from the
    records (the measured force as recorded; ``x_h'`` as recorded by
    :func:`~hri_games.agents.exploitability.play_pair`, else the forward difference of ``x_h``
    over the step)."""
    rows = _state_rows(reset_info, infos)
    x_h = np.array([s["x_h"] for s in [reset_info, *infos]], float)
    fields = ROBOT_FIELDS if role == "robot" else HUMAN_FIELDS
    columns = []
    for name in fields:
        if name == "x_h_dot" and not all("x_h_dot" in s for s in rows):
            columns.append(np.diff(x_h, axis=0) / dt)
        else:
            columns.append(np.array([np.atleast_1d(s[name]) for s in rows], float))
    return np.hstack(columns)


def _force(role: str, mode: str, obs: np.ndarray, action: np.ndarray, m: int) -> np.ndarray:
    """The force the env applies at the step's start for ``action`` (interface scales)."""
    get = ObservationLayout(m).get
    a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
    x = get(obs, "x")
    if mode == "force":
        return a * (MAX_ROBOT_FORCE if role == "robot" else MAX_HUMAN_FORCE)
    if mode == "stiffness":
        lo, hi = STIFFNESS_RANGE
        return (lo + (a + 1.0) / 2.0 * (hi - lo)) * (get(obs, "x_d") - x)
    if mode == "log_stiffness":
        lo, hi = LOG_STIFFNESS_RANGE
        return lo * (hi / lo) ** ((a + 1.0) / 2.0) * (get(obs, "x_d") - x)
    if mode == "impedance":
        lo, hi = HUMAN_STIFFNESS_RANGE
        K = lo + (a[:, m:] + 1.0) / 2.0 * (hi - lo)
        return K * HUMAN_OFFSET_SCALE * a[:, :m] - HUMAN_DAMPING_TIME * K * get(obs, "x_dot")
    raise ValueError(f"unknown action mode {mode!r} for the {role}")


def _fd_gain(policy, role: str, mode: str, obs: np.ndarray, m: int) -> np.ndarray:
    """``-d force / d e`` ``(N, m, 2m)`` by central differences (module docstring)."""
    layout = ObservationLayout(m)
    N, n = len(obs), 2 * m
    batch = np.repeat(obs[:, None, :], 2 * n, axis=1)  # (N, 2n, obs): +h, -h per component
    steps = np.zeros(n)
    for j in range(n):
        name, axis = ("x", j) if j < m else ("x_dot", j - m)
        column = layout.slices[name].start + axis
        steps[j] = FD_STEPS[0] if j < m else FD_STEPS[1]
        batch[:, 2 * j, column] += steps[j]
        batch[:, 2 * j + 1, column] -= steps[j]
    flat = batch.reshape(N * 2 * n, -1)
    action, _ = policy.predict(flat, state=None, episode_start=None, deterministic=True)
    force = _force(role, mode, flat, np.asarray(action).reshape(len(flat), -1), m)
    force = force.reshape(N, n, 2, m)
    derivative = (force[:, :, 0] - force[:, :, 1]) / (2.0 * steps[None, :, None])  # (N, n, m)
    return -np.transpose(derivative, (0, 2, 1))


def _law(policy, role, mode, obs, rendered, m) -> tuple[np.ndarray, str]:
    if not has_memory(policy):
        return _fd_gain(policy, role, mode, obs, m) - rendered, "finite_difference"
    return np.zeros_like(rendered), "recorded_force" if mode == "force" else "recorded_impedance"


def episode_game(
    robot, human, reset_info: dict, infos: list[dict], *, dt: float, substeps: int,
    cost: QuadraticCost | None = None, model: ImpedanceModel | None = None,
) -> tuple[FiniteHorizonGame, dict[str, str]]:  # fmt: skip
    """The episode's finite-horizon game (module docstring) and each agent's gain source.
    ``cost``: the human's weights (default the paper's); ``model``: the designer's (2)."""
    m = len(reset_info["x"])
    cost = QuadraticCost.paper() if cost is None else cost
    model = ImpedanceModel.paper(m) if model is None else model
    rows = _state_rows(reset_info, infos)
    e = np.array([np.r_[np.subtract(s["x"], s["x_h"]), s["x_dot"]] for s in [*rows, infos[-1]]])
    zeros = np.zeros((len(infos), m, m))
    K_r = np.concatenate([np.stack([np.diag(s["robot_stiffness"]) for s in infos]), zeros], 2)
    K_h = np.stack([np.diag(s["human_stiffness"]) for s in infos])
    K_a = np.concatenate([K_h, HUMAN_DAMPING_TIME * K_h], axis=2)
    Phi, G1, G2, S = sampled_steps(model, cost, dt, K_r, K_a, rectangle=substeps == 1)
    step = lambda M, v: np.einsum("kij,kj->ki", M, v)  # noqa: E731
    a1 = np.array([s["u"] for s in infos], float) + step(K_r, e[:-1])
    a2 = np.array([s["f"] for s in infos], float) + step(K_a, e[:-1])
    laws, source = {}, {}
    for role, policy, rendered in (("robot", robot, K_r), ("human", human, K_a)):
        obs = observations(role, reset_info, infos, dt)
        laws[role], source[role] = _law(policy, role, policy.action_mode, obs, rendered, m)
    game = FiniteHorizonGame.from_played(Phi, G1, G2, S, e, a1, a2, laws["robot"], laws["human"])
    return game, source
