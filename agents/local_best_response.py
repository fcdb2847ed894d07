"""Local LQ best response around a played trajectory: the linear game a policy pair plays there.

For any pair of policies (classical, stateful, learned), the forces each agent applied along the
played episodes are fitted by least squares as an affine law of the error state of
:func:`hri_games.games.coassembly_game`, ``e = [x - x_h; x']`` (``x_h``: the human's intent, the
target of the coordination cost (5); equal to ``x_d`` outside an intervention)::

    u_k ~ -K1 e_k + G1 r_k + c1,   f_k ~ -K2 e_k + G2 r_k + c2

(``k``: control steps, forces averaged over the step), with the exogenous offset
``r = x_d - x_h`` between the robot's path and the human's intent as a regressor of its own: a
robot spring ``K (x_d - x) = -K e + K r`` is then fitted as the feedback gain ``K`` it is, not
confounded with the human's pull (without it, the fit of case 2 mistakes the two agents' balance
``u + f ~ 0`` for gains). ``(K1, K2)`` is the pair's local linearisation; the feedforward parts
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

from hri_games import games
from hri_games.cost import QuadraticCost
from hri_games.model import ImpedanceModel

__all__ = ["LocalFit", "fit_local_pair", "local_exploitability"]

AT = ("start", "visited")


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
    the robot's and human's forces averaged over the step (N), and the offset ``x_d - x_h``
    at the step's start, each ``(steps, .)``."""
    states = [reset_info, *infos[:-1]]
    e = np.array([np.r_[np.subtract(s["x"], s["x_h"]), s["x_dot"]] for s in states], float)
    u = np.array([s["u"] for s in infos], float)
    f = np.array([s["f"] for s in infos], float)
    r = np.array([np.subtract(s["x_d"], s["x_h"]) for s in states], float)
    return e, u, f, r


def _fit(e: np.ndarray, r: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float]:
    """Least squares ``y ~ -K e + G r + c`` (numpy lstsq, minimum norm where ``r`` is
    constant): ``K`` and ``R^2`` (1 if ``y`` is constant and exactly fitted)."""
    X = np.hstack([e, r, np.ones((len(e), 1))])
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    resid = y - X @ coef
    total = float(np.sum((y - y.mean(axis=0)) ** 2))
    r2 = 1.0 - float(np.sum(resid**2)) / total if total > 0 else 1.0
    return -coef[: e.shape[1]].T, r2


def fit_local_pair(episodes: list[tuple[np.ndarray, ...]]) -> LocalFit:
    """The fit of the module docstring over ``episodes`` of :func:`episode_arrays`."""
    if not episodes:
        raise ValueError("fit_local_pair needs at least one episode, got none")
    e = np.vstack([ep[0] for ep in episodes])
    u = np.vstack([ep[1] for ep in episodes])
    f = np.vstack([ep[2] for ep in episodes])
    r = np.vstack([ep[3] for ep in episodes])
    K1, r2_robot = _fit(e, r, u)
    K2, r2_human = _fit(e, r, f)
    starts = np.array([ep[0][0] for ep in episodes])
    return LocalFit(
        K1=K1,
        K2=K2,
        r2={"robot": r2_robot, "human": r2_human},
        sigma_start=starts.T @ starts / len(starts),
        sigma_visited=e.T @ e / len(e),
    )


def local_exploitability(
    fit: LocalFit,
    *,
    dt: float,
    cost: QuadraticCost | None = None,
    model: ImpedanceModel | None = None,
    at: str = "start",
) -> dict[str, tuple[str, float, float]]:
    """Per agent ``(status, gain, cost)``: the deviator's LQ cost gain over ``Sigma`` of ``at``
    and its cost under the fitted pair (module docstring); NaN numbers unless status ``"ok"``.

    ``cost``: the human's weights (coordination: both agents' cost; default the paper's);
    ``model``: the designer's impedance model (default ``M_d = 3e-3``, ``C_d = 10``)."""
    if at not in AT:
        raise ValueError(f"at must be one of {AT}, got {at!r}")
    m = fit.K1.shape[0]
    cost = QuadraticCost.paper() if cost is None else cost
    model = ImpedanceModel.paper(m) if model is None else model
    game = games.discretize_lq_game(games.coassembly_game(model, cost), dt)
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
