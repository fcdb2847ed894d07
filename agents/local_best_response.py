"""Local LQ best response around a played trajectory: the linear game a policy pair plays there.

For any pair of policies (classical, stateful, learned), the forces each agent applied along the
played episodes are fitted by least squares as an affine law of the error state of
:func:`hri_games.games.coassembly_game`, ``e = [x - x_h; x']`` (``x_h``: the human's intent, the
target of the coordination cost (5); equal to ``x_d`` outside an intervention)::

    u_k ~ -K1 e_k + G1 r_k + c1,   f_k ~ -K2 e_k + G2 r_k + c2,   r = [x_d - x_h; x_h'; x_d']

(``k``: control steps, forces averaged over the step), with the exogenous offset
``x_d - x_h`` between the robot's path and the human's intent as a regressor of its own: a
robot spring ``K (x_d - x) = -K e + K r`` is then fitted as the feedback gain ``K`` it is, not
confounded with the human's pull (without it, the fit of case 2 mistakes the two agents' balance
``u + f ~ 0`` for gains). The intent's and the path's velocities are exogenous too: the
corrective arm's damping acts on ``x_h' - x'`` (``D x_h'`` is a feedforward, ``-D x'`` the
feedback on ``e``'s velocity block); without them the moving intent's pull is attributed to
the state. ``x_h'`` is the human's observation (recorded by
:func:`hri_games.agents.exploitability.play_pair`); step records without it use the forward
difference of ``x_h`` over the step (an approximation).

``coupling="per_axis"`` (default) fits each axis's force on that axis's regressors only
(diagonal gain blocks): the designer's game is decoupled per axis (diagonal ``M_d``, ``C_d`` and
cost weights) and cross-axis gains are identified only when the episodes move the axes
independently. One straight intervention (case 2: the intent runs along a line, so ``e_x`` and
``e_y`` stay proportional) does not: the full fit (``coupling="full"``) then returns gains of
hundreds of N/m from one axis's error to the other's force with ``R^2 ~ 1`` (a collinear
regressor split arbitrarily), and the fitted loop is not stable (``unstable_fit``, one cause
of the corrective pairs' failure). For a pair whose laws do couple the axes use ``"full"`` with
episodes that excite each axis. Within an axis, a quasi-static pull keeps ``e`` proportional to
``x_d - x_h`` too, and a corrective human's law switches with engagement; there the fit alone
cannot identify the gains, so :func:`hri_games.agents.exploitability.local_lq_exploitability`
uses the exact gains of agents whose laws are known, and folds laws the env renders inside the
step (an impedance-mode arm, a stiffness-mode spring) into the plant (:func:`rendered_arm_game`).

``(K1, K2)`` is the pair's local linearisation; the feedforward parts
are exogenous and do not change when one agent deviates. On the exact sampled game at the
control period (:func:`hri_games.games.discretize_lq_game`, the designer's model ``M_d = 3 g``,
``C_d = 10 N s/m`` and the human's weights) the deviator's exploitability is its cost under
``(K1, K2)`` minus its cost when best-responding to the partner's frozen ``K`` (one DARE,
:func:`hri_games.games.discrete_best_response`), over a distribution of starting errors
``Sigma = E[e0 e0']``: ``tr((P_i - P_i^BR) Sigma)``, ``Sigma`` being

- ``at="start"``: the episodes' initial errors (the exact exploitability of a linear pair whose
  episodes start away from a constant target, which the tests check), or
- ``at="visited"``: the second moment of every error the episodes visited (how much a restart
  from the states the pair actually reaches could gain; for case 2, whose episodes start on the
  path, the only informative choice).

For a linear pair on the point backend (force actions) the fit is exact and so is the estimate.
For a nonlinear or time-varying pair it is an approximation, reported with the fit's ``R^2`` per
agent so a user sees how linear the pair played. A fitted pair whose closed loop is not Schur
stable has no finite LQ cost: status ``"unstable_fit"``, no number.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import block_diag

from hri_games import games
from hri_games.cost import QuadraticCost
from hri_games.games.continuous import _van_loan_doubling
from hri_games.model import ImpedanceModel

__all__ = ["LocalFit", "fit_local_pair", "local_exploitability", "rendered_arm_game"]

AT = ("start", "visited")
COUPLINGS = ("per_axis", "full")


@dataclass(frozen=True)
class LocalFit:
    """The affine fit of one episode set: gains ``K1`` (robot), ``K2`` (human), ``(m, 2m)``;
    ``r2``: coefficient of determination per agent (1 = the agent played linearly);
    ``sigma_start`` / ``sigma_visited``: ``E[e e']`` over the initial / all visited errors."""

    K1: np.ndarray
    K2: np.ndarray
    r2: dict[str, float]
    sigma_start: np.ndarray
    sigma_visited: np.ndarray


def episode_arrays(reset_info: dict, infos: list[dict]) -> tuple[np.ndarray, ...]:
    """``(e, u, f, r)`` of one episode from the env's infos: the error at each step's start,
    the robot's and human's forces averaged over the step (N), and the exogenous
    ``r = [x_d - x_h; x_h'; x_d']`` at the step's start (module docstring), each
    ``(steps, .)``."""
    states = [reset_info, *infos[:-1]]
    e = np.array([np.r_[np.subtract(s["x"], s["x_h"]), s["x_dot"]] for s in states], float)
    u = np.array([s["u"] for s in infos], float)
    f = np.array([s["f"] for s in infos], float)
    offset = np.array([np.subtract(s["x_d"], s["x_h"]) for s in states], float)
    x_h = np.array([s["x_h"] for s in [reset_info, *infos]], float)
    if all("x_h_dot" in s for s in states):
        intent_velocity = np.array([s["x_h_dot"] for s in states], float)
    else:  # forward difference over each step (zero where the step's times are not recorded)
        t = np.array([s.get("t", np.nan) for s in [reset_info, *infos]], float)
        step = np.diff(t)[:, None]
        with np.errstate(invalid="ignore", divide="ignore"):
            intent_velocity = np.where(step > 0, np.diff(x_h, axis=0) / step, 0.0)
    path_velocity = np.array([s.get("x_d_dot", np.zeros_like(s["x"])) for s in states], float)
    return e, u, f, np.hstack([offset, intent_velocity, path_velocity])


def _lstsq(X: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    return coef, y - X @ coef


def _fit(e: np.ndarray, r: np.ndarray, y: np.ndarray, coupling: str) -> tuple[np.ndarray, float]:
    """Least squares ``y ~ -K e + G r + c`` (numpy lstsq, minimum norm where a regressor is
    constant): ``K`` and ``R^2`` (1 if ``y`` is constant and exactly fitted). ``e = [p; v]``
    and ``r`` (``k`` blocks of ``m`` columns) are per axis for ``coupling="per_axis"``."""
    ones = np.ones((len(e), 1))
    if coupling == "full":
        coef, resid = _lstsq(np.hstack([e, r, ones]), y)
        K = -coef[: e.shape[1]].T
    else:
        m = y.shape[1]
        K, resid = np.zeros((m, 2 * m)), np.zeros_like(y)
        for i in range(m):
            X = np.column_stack([e[:, i], e[:, m + i], r[:, i::m], ones])
            coef, resid[:, i] = _lstsq(X, y[:, i])
            K[i, i], K[i, m + i] = -coef[0], -coef[1]
    total = float(np.sum((y - y.mean(axis=0)) ** 2))
    r2 = 1.0 - float(np.sum(resid**2)) / total if total > 0 else 1.0
    return K, r2


def fit_local_pair(episodes: list[tuple[np.ndarray, ...]], coupling: str = "per_axis") -> LocalFit:
    """The fit of the module docstring over ``episodes`` of :func:`episode_arrays`;
    ``coupling``: ``"per_axis"`` (default) or ``"full"`` (module docstring)."""
    if not episodes:
        raise ValueError("fit_local_pair needs at least one episode, got none")
    if coupling not in COUPLINGS:
        raise ValueError(f"coupling must be one of {COUPLINGS}, got {coupling!r}")
    e = np.vstack([ep[0] for ep in episodes])
    u = np.vstack([ep[1] for ep in episodes])
    f = np.vstack([ep[2] for ep in episodes])
    r = np.vstack([ep[3] for ep in episodes])
    K1, r2_robot = _fit(e, r, u, coupling)
    K2, r2_human = _fit(e, r, f, coupling)
    starts = np.array([ep[0][0] for ep in episodes])
    return LocalFit(
        K1=K1,
        K2=K2,
        r2={"robot": r2_robot, "human": r2_human},
        sigma_start=starts.T @ starts / len(starts),
        sigma_visited=e.T @ e / len(e),
    )


def rendered_arm_game(
    model: ImpedanceModel, cost: QuadraticCost, arm_gain, dt: float, robot_spring=None
):
    """The sampled game of a human whose arm ``f = -K_a e + f_c`` the env renders inside each
    step (impedance actions), ``f_c`` the held correction it plays on top (a shift of the arm's
    virtual point by ``f_c / K``), the robot's force ``u`` held. ``robot_spring``: a robot
    spring ``u = -K_r e + u_c`` the env renders too (stiffness actions), folded in the same way
    (``arm_gain`` may then be None: a held human force), its held correction ``u_c`` player 1's
    input; a stiffness-mode robot cannot play such a correction, so its best response is a bound
    for the force-mode robot with the same spring.

    Exact: the arm is folded into (2) before sampling, ``e' = (A - B K_a) e + B u + B f_c``, and
    each player's cost (5) (coordination: the human's ``cost`` for both) is integrated over the
    step by Van Loan on ``w = [e; u; f_c]`` with ``[e; u; f] = L w``,
    ``L = [[I, 0, 0], [0, I, 0], [-K_a, 0, I]]``, so the arm's own force, its state-input cross
    term included, is paid exactly. Player 2's input is the correction: its gain ``0`` is the arm
    as played, and a best response is the best held correction, the deviations its impedance
    action allows at a fixed stiffness."""
    A, B = model.state_space()
    n, m = B.shape
    gains = {}
    for name, value in (("arm_gain", arm_gain), ("robot_spring", robot_spring)):
        gains[name] = np.zeros((m, n)) if value is None else np.asarray(value, dtype=float)
        if gains[name].shape != (m, n):
            raise ValueError(f"{name} must be ({m}, {n}), got shape {gains[name].shape}")
    K_a, K_r = gains["arm_gain"], gains["robot_spring"]
    F = np.zeros((n + 2 * m, n + 2 * m))
    F[:n] = np.hstack([A - B @ K_a - B @ K_r, B, B])
    L = np.eye(n + 2 * m)
    L[n : n + m, :n] = -K_r
    L[n + m :, :n] = -K_a
    W = L.T @ block_diag(cost.Q1, cost.Q2, cost.R1, cost.R2) @ L
    Phi, (S,) = _van_loan_doubling(F, [W], dt)
    S = 0.5 * (S + S.T)
    return games.DiscreteLQGame(Phi[:n, :n], Phi[:n, n : n + m], Phi[:n, n + m :], S, S, dt)


def local_exploitability(
    fit: LocalFit,
    *,
    dt: float,
    cost: QuadraticCost | None = None,
    model: ImpedanceModel | None = None,
    at: str = "start",
    arm_gain=None,
    robot_spring=None,
) -> dict[str, tuple[str, float, float]]:
    """Per agent ``(status, gain, cost)``: the deviator's LQ cost gain over ``Sigma`` of ``at``
    and its cost under the fitted pair (module docstring); NaN numbers unless status ``"ok"``.

    ``cost``: the human's weights (coordination: both agents' cost; default the paper's);
    ``model``: the designer's impedance model (default ``M_d = 3e-3``, ``C_d = 10``);
    ``arm_gain``: a rendered human arm's known gain ``K_a`` (:func:`rendered_arm_game`; ``fit.K2``
    is then the correction's gain, 0 for the arm as played), else None (held forces);
    ``robot_spring``: the same for a rendered robot spring (``fit.K1`` its correction's gain)."""
    if at not in AT:
        raise ValueError(f"at must be one of {AT}, got {at!r}")
    m = fit.K1.shape[0]
    cost = QuadraticCost.paper() if cost is None else cost
    model = ImpedanceModel.paper(m) if model is None else model
    if arm_gain is None and robot_spring is None:
        game = games.discretize_lq_game(games.coassembly_game(model, cost), dt)
    else:
        game = rendered_arm_game(model, cost, arm_gain, dt, robot_spring=robot_spring)
    sigma = fit.sigma_start if at == "start" else fit.sigma_visited
    nan = math.nan
    if games.spectral_radius(game.closed_loop(fit.K1, fit.K2)) >= 1.0:
        return {a: ("unstable_fit", nan, nan) for a in ("robot", "human")}
    P = dict(zip(("robot", "human"), game.policy_value_matrices(fit.K1, fit.K2), strict=True))
    out = {}
    for player, agent, K_other in ((1, "robot", fit.K2), (2, "human", fit.K1)):
        played = float(np.trace(P[agent] @ sigma))
        try:
            best = float(np.trace(game.best_response(player, K_other).P @ sigma))
        except ValueError:  # no stabilising best response: the partner cannot be countered
            out[agent] = ("no_best_response", nan, played)
            continue
        out[agent] = ("ok", max(0.0, played - best), played)
    return out
