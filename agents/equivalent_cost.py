"""Inverse LQR: the cost (5) for which a linear human's feedback law is its best response.

A linear human ``f = -K_h e`` (``e = [x - x_h; x' - x_h']``, its intent ``x_h`` as the target;
for :class:`~hri_games.agents.humans.CorrectiveHuman`, ``K_h = [diag(K_h), diag(D_h)]`` on the
engaged axes, zero on the compliant ones) playing against a robot with the known linear policy
``u = -K_1 e`` faces a one-player LQ problem: the robot's policy is folded into the dynamics
(2) and the human's cost (5) ``e'blkdiag(Q1, Q2) e + u'R1 u + f'R2 f`` becomes, with
``u = -K_1 e``, ``e'(blkdiag(Q1, Q2) + K_1'R1 K_1) e + f'R2 f`` (the robot's force is a state
cost for the human). :func:`equivalent_cost` finds diagonal ``Q1, Q2 >= 0`` for given
``R1, R2 > 0`` such that ``K_h`` is the optimal gain of that problem.

Method (exact, linear). For a stabilising gain ``K`` the value matrix ``P`` of the cost is the
solution of a Lyapunov equation and is linear in the weights; ``K`` is optimal iff it is greedy
for its own ``P`` (policy iteration's fixed point; with a PSD stage cost the stabilising Riccati
solution is unique, so a stabilising fixed point is the optimum)::

    continuous:  (A_h - B K)'P + P (A_h - B K) + Q + K'R2 K = 0,   G = R2 K - B'P = 0
    sampled:     P = (A_h - B_h K)'P (A_h - B_h K) + [I; -K]'S [I; -K],
                 G = (S_ff + B_h'P B_h) K - (S_fe + B_h'P A_h) = 0

with ``S`` the exactly sampled stage cost (Van Loan, as :func:`hri_games.games.discretize_lq_game`
computes it). ``G`` is half the policy gradient of the cost at ``K`` for a unit state covariance,
and it is affine in ``theta = [diag Q1, diag Q2]``: ``m x 2m`` equations in ``2m`` unknowns
(per decoupled axis: 2 equations, 2 unknowns, a closed form in continuous time below). They are
solved by bounded least squares (:func:`scipy.optimize.lsq_linear`, ``theta >= 0``). The scale
of a cost is not identifiable (``c`` and ``2c`` give the same gain), nor is the split between
``R1`` and the state weights: ``R1`` and ``R2`` are therefore inputs (default the paper's
``1e-5`` and ``3e-4``, the adaptive controller's initial estimates).

Feasibility: an exact solution exists iff the least-squares solution has zero residual with
``theta >= 0``. When it does not (for instance an axis the human leaves compliant, ``K_h = 0``,
against a robot spring that it pays for through ``R1 > 0``: it would rather help), the result is
the nearest in the gain: ``theta >= 0`` minimising the sum of squares of ``K*(theta) - K_h``,
each entry divided by the norm of its block of ``K_h`` (stiffness or damping; ``K*``: the
optimal gain of the derived cost, a forward Riccati solve; :func:`scipy.optimize.least_squares`
on ``ln theta`` from the bounded least-squares solution, ``ln theta`` within 30 of its start),
flagged ``exact=False``, with the gain it does produce and the relative error.

Measured (``python -m hri_games.agents.equivalent_cost``): the paper's arm (300 N/m, 6 N s/m)
against the 300 N/m robot is exactly inverse-optimal in continuous time (closed form below), but
not as a force held over 1 ms or 10 ms: there the unconstrained solution has ``Q1, Q2 < 0`` (even
with ``R1 = 0`` and a free cross term ``e x'``); a held 6 N s/m is more velocity feedback than any
(5) cost asks for at those rates (the sampled-damping limit is 10.7 N s/m at 1 ms). The
nearest then lies at the cheap-control limit (``Q / R2`` without bound: the weights returned are
where the search stopped, ~1e9, and mean only "as cheap as possible"): its optimal gain at
``K ~ 300 N/m`` has ``D ~ 2.1 N s/m`` at 1 ms and ``0.2-0.25 N s/m`` at 10 ms, the most velocity
feedback a held LQ-optimal force uses there. Use ``dt=None`` for the impedance-mode arm, which
the env renders continuously: there the weights are exact.

Closed form, continuous time, one decoupled axis (``M``, ``C``: mass and damping of (1); robot
``u = -k1 p - d1 v``, human ``f = -K p - D v``): matching the entries of the Riccati equation
gives ``P12 = M R2 K``, ``P22 = M R2 D`` and::

    Q1 = R2 (K^2 + 2 k1 K) - R1 k1^2,     Q2 = R2 (D^2 + 2 (C + d1) D - 2 M K) - R1 d1^2

(``P11`` absorbs the cross term), feasible iff both are >= 0. The paper's arm (``K = 300``,
``D = 6``, ``M = 3 g``, ``C = 10``) against the 300 N/m robot spring with the paper's
``R1 = 1e-5``, ``R2 = 3e-4``: ``Q1 = 80.1``, ``Q2 = 0.0463`` (the tests check the formula against
the general method).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import block_diag, solve_continuous_lyapunov, solve_discrete_lyapunov
from scipy.optimize import least_squares, lsq_linear

from hri_games._validation import as_matrix, check_positive_scalar, per_axis
from hri_games.cost import QuadraticCost
from hri_games.games import spectral_abscissa, spectral_radius
from hri_games.games.continuous import _van_loan_doubling
from hri_games.model import ImpedanceModel

__all__ = ["EquivalentCost", "corrective_gain", "equivalent_cost", "sampled_human_problem"]

HOLDS = ("continuous", "zoh")
EXACT_GAIN_RTOL = 1e-6


@dataclass(frozen=True)
class EquivalentCost:
    """``cost``: the derived weights (5); ``exact``: ``K_h`` is exactly optimal for them;
    ``gain``: the optimal gain the derived cost gives (forward Riccati solve); ``gain_error``:
    the largest ``|gain - K_h|`` entry, each divided by the norm of its block of ``K_h``
    (stiffness ``[:, :m]`` or damping ``[:, m:]``); ``residual``: ``||G||_F`` of the module
    docstring at the returned weights."""

    cost: QuadraticCost
    exact: bool
    gain: np.ndarray
    gain_error: float
    residual: float


def corrective_gain(human) -> np.ndarray:
    """``K_h`` ``(m, 2m)`` of a corrective human, ``f = -K_h [x - x_h; x' - x_h']`` (engaged).

    Compliant axes (``engaged_axes`` False) have zero rows. Refuses a human with integral action
    (not a static linear law)."""
    for attr in ("stiffness", "damping", "engaged_axes", "integral_gain"):
        if not hasattr(human, attr):
            raise TypeError(f"human must be a CorrectiveHuman, got {type(human).__name__}")
    if np.any(human.integral_gain):
        raise ValueError(
            f"human: integral_gain {human.integral_gain} makes the law dynamic, not f = -K_h e; "
            "equivalent weights exist for the static spring-damper only"
        )
    on = np.asarray(human.engaged_axes, dtype=float)
    return np.hstack([np.diag(on * human.stiffness), np.diag(on * human.damping)])


def sampled_human_problem(model, robot_gain, cost, dt, hold="continuous"):
    """The human's sampled one-player problem ``(A_h, B_h, S)`` for ``cost`` (5).

    ``hold="continuous"``: the robot's spring acts inside the step (stiffness actions, rendered
    by the env): folded into (2) before sampling, its force cost ``K_1'R1 K_1`` integrated with
    the state's. ``hold="zoh"``: the robot's force is held over the step (force actions): the
    sampled game of :func:`hri_games.games.discretize_lq_game` with ``u = -K_1 e`` substituted.
    ``S`` weighs ``[e; f]`` (``f`` held). Linear in the weights of ``cost``."""
    A, B = model.state_space()
    n, m = B.shape
    K1 = as_matrix(robot_gain, "robot_gain", (m, n))
    Q = block_diag(cost.Q1, cost.Q2)
    if hold == "continuous":
        F = np.zeros((n + m, n + m))
        F[:n] = np.hstack([A - B @ K1, B])
        Phi, (W,) = _van_loan_doubling(
            F, [block_diag(Q + K1.T @ cost.R1 @ K1, np.zeros((m, m)))], dt
        )
        S = W + dt * block_diag(np.zeros((n, n)), cost.R2)
        return Phi[:n, :n], Phi[:n, n:], 0.5 * (S + S.T)
    if hold != "zoh":
        raise ValueError(f"hold must be one of {HOLDS}, got {hold!r}")
    F = np.zeros((n + 2 * m, n + 2 * m))
    F[:n] = np.hstack([A, B, B])
    Phi, (W,) = _van_loan_doubling(F, [block_diag(Q, np.zeros((2 * m, 2 * m)))], dt)
    S = W + dt * block_diag(np.zeros((n, n)), cost.R1, cost.R2)
    E = np.block(
        [[np.eye(n), np.zeros((n, m))], [-K1, np.zeros((m, m))], [np.zeros((m, n)), np.eye(m)]]
    )
    Ad, Bd = Phi[:n, :n], Phi[:n, n : n + m]
    S = E.T @ S @ E
    return Ad - Bd @ K1, Bd, 0.5 * (S + S.T)


def _continuous_problem(model, robot_gain, cost):
    """``(A_h, B, Q_h, R2)``: (2) with ``u = -K_1 e`` folded in, state weight with ``K_1'R1K_1``."""
    A, B = model.state_space()
    K1 = as_matrix(robot_gain, "robot_gain", (B.shape[1], B.shape[0]))
    Qh = block_diag(cost.Q1, cost.Q2) + K1.T @ cost.R1 @ K1
    return A - B @ K1, B, Qh, cost.R2


def _stationarity(K, dt, model, robot_gain, cost, hold) -> np.ndarray:
    """``G`` of the module docstring for ``cost`` (any PSD weights: linear in them)."""
    if dt is None:
        Ah, B, Qh, R2 = _continuous_problem(model, robot_gain, cost)
        Acl = Ah - B @ K
        P = solve_continuous_lyapunov(Acl.T, -(Qh + K.T @ R2 @ K))
        return R2 @ K - B.T @ P
    Ah, Bh, S = sampled_human_problem(model, robot_gain, cost, dt, hold)
    n = Ah.shape[0]
    Acl = Ah - Bh @ K
    L = np.vstack([np.eye(n), -K])
    P = solve_discrete_lyapunov(Acl.T, L.T @ S @ L)
    return (S[n:, n:] + Bh.T @ P @ Bh) @ K - (S[n:, :n] + Bh.T @ P @ Ah)


def _optimal_gain(dt, model, robot_gain, cost, hold) -> np.ndarray:
    """The human's optimal gain for ``cost`` (forward Riccati solve, scipy)."""
    from scipy.linalg import solve_continuous_are, solve_discrete_are

    if dt is None:
        Ah, B, Qh, R2 = _continuous_problem(model, robot_gain, cost)
        P = solve_continuous_are(Ah, B, Qh, R2)
        return np.linalg.solve(R2, B.T @ P)
    Ah, Bh, S = sampled_human_problem(model, robot_gain, cost, dt, hold)
    n = Ah.shape[0]
    Sxx, Sff, Sxf = S[:n, :n], S[n:, n:], S[:n, n:]
    P = solve_discrete_are(Ah, Bh, Sxx, Sff, s=Sxf)
    return np.linalg.solve(Sff + Bh.T @ P @ Bh, Sxf.T + Bh.T @ P @ Ah)


def _block_scale(K_h: np.ndarray) -> np.ndarray:
    """Per column of ``K_h``: the norm of its stiffness or damping block (N/m vs N s/m)."""
    m = K_h.shape[0]
    norms = [max(float(np.linalg.norm(K_h[:, b])), 1e-300) for b in (slice(0, m), slice(m, None))]
    return np.repeat(norms, m)


def _gain_error(gain: np.ndarray, K_h: np.ndarray) -> float:
    """Largest entry of ``|gain - K_h|``, each divided by its block's norm in ``K_h``."""
    return float(np.max(np.abs(gain - K_h) / _block_scale(K_h)))


class _Weights:
    """A :class:`QuadraticCost`-like bag without definiteness checks (basis costs)."""

    def __init__(self, Q1, Q2, R1, R2) -> None:
        self.Q1, self.Q2, self.R1, self.R2 = Q1, Q2, R1, R2


def equivalent_cost(
    human,
    robot_gain,
    dt: float | None,
    *,
    model: ImpedanceModel | None = None,
    R1=1e-5,
    R2=3e-4,
    hold: str = "continuous",
) -> EquivalentCost:
    """Diagonal ``Q1, Q2 >= 0`` making the linear human's gain optimal (module docstring).

    Args:
        human: a :class:`~hri_games.agents.humans.CorrectiveHuman` (its
            :func:`corrective_gain`) or a gain ``K_h`` ``(m, 2m)``, ``f = -K_h e``.
        robot_gain: ``K_1`` ``(m, 2m)``, the robot's ``u = -K_1 e`` (a spring ``K (x_d - x)``:
            ``[diag K, 0]``).
        dt: control period in s of the sampled problem (the human's force held over it), or
            ``None`` for the continuous-time problem (an arm rendered continuously, the setting
            of the adaptive controller's estimate (31)).
        model: the impedance model (1) (default the paper's ``M_d = 3 g``, ``C_d = 10 N s/m``).
        R1, R2: the human's weights on the robot's and its own force (1/N^2), scalar or per
            axis, > 0: fixed, since they are not identifiable from the gain (module docstring).
        hold: how the robot's force acts within a step when ``dt`` is given: ``"continuous"``
            (a rendered spring, default) or ``"zoh"`` (a held force).
    """
    K_h = human if isinstance(human, np.ndarray) else corrective_gain(human)
    m = K_h.shape[0]
    model = ImpedanceModel.paper(m) if model is None else model
    if not isinstance(model, ImpedanceModel) or model.m != m:
        raise ValueError(f"model must be an ImpedanceModel with m = {m}, got {model!r}")
    K_h = as_matrix(K_h, "human", (m, 2 * m))
    K1 = as_matrix(robot_gain, "robot_gain", (m, 2 * m))
    if dt is not None:
        dt = check_positive_scalar(dt, "dt")
    if hold not in HOLDS:
        raise ValueError(f"hold must be one of {HOLDS}, got {hold!r}")
    r1 = np.diag(per_axis(R1, "R1", m))
    r2 = np.diag(per_axis(R2, "R2", m))
    if np.any(np.diag(r1) <= 0) or np.any(np.diag(r2) <= 0):
        raise ValueError(f"R1 and R2 must be > 0 on every axis, got {R1!r} and {R2!r}")
    if dt is None:
        A, B = model.state_space()
        margin = spectral_abscissa(A - B @ K1 - B @ K_h)
        stable = margin < 0.0
    else:
        Ah, Bh, _ = sampled_human_problem(model, K1, QuadraticCost.paper(m), dt, hold)
        margin = spectral_radius(Ah - Bh @ K_h)
        stable = margin < 1.0
    if not stable:
        raise ValueError(
            f"human: the gain {K_h.tolist()} against robot_gain is not stabilising (dt = {dt}, "
            f"{'spectral radius' if dt else 'spectral abscissa'} {margin:.6g}): no cost has it "
            "as its optimum"
        )
    zero = np.zeros((m, m))

    def G(q1, q2, rr1, rr2):
        return _stationarity(K_h, dt, model, K1, _Weights(q1, q2, rr1, rr2), hold).ravel()

    g0 = G(zero, zero, r1, r2)
    columns = []
    for block in (0, 1):
        for i in range(m):
            E = np.zeros((m, m))
            E[i, i] = 1.0
            columns.append(G(E, zero, zero, zero) if block == 0 else G(zero, E, zero, zero))
    Amat = np.column_stack(columns)
    scale = np.linalg.norm(Amat, axis=0)
    scale[scale == 0] = 1.0
    sol = lsq_linear(Amat / scale, -g0, bounds=(0.0, np.inf), method="bvls", tol=1e-14)
    theta = sol.x / scale

    def result(theta) -> EquivalentCost:
        cost = QuadraticCost(Q1=theta[:m], Q2=theta[m:], R1=np.diag(r1), R2=np.diag(r2))
        residual = float(np.linalg.norm(g0 + Amat @ theta))
        gain = _optimal_gain(dt, model, K1, cost, hold)
        gain_error = _gain_error(gain, K_h)
        return EquivalentCost(cost, gain_error <= EXACT_GAIN_RTOL, gain, gain_error, residual)

    out = result(theta)
    if out.exact:
        return out
    # No exact solution: the nearest in the gain, min ||K*(theta) - K_h||_F over theta >= 0
    # (theta = exp(s), started from the bounded least-squares solution); kept if it is nearer.
    floor = 1e-9 * np.where(scale > 0, 1.0 / scale, 1.0) * np.linalg.norm(g0)
    start = np.log(np.maximum(theta, floor))

    def gain_residual(s):
        cost = QuadraticCost(Q1=np.exp(s[:m]), Q2=np.exp(s[m:]), R1=np.diag(r1), R2=np.diag(r2))
        try:
            return ((_optimal_gain(dt, model, K1, cost, hold) - K_h) / _block_scale(K_h)).ravel()
        except (np.linalg.LinAlgError, ValueError):
            return np.full(K_h.size, 1e3)

    fit = least_squares(gain_residual, start, bounds=(start.min() - 30.0, start.max() + 30.0),
                        method="trf", max_nfev=400)  # fmt: skip
    nearer = result(np.exp(fit.x))
    return nearer if nearer.gain_error < out.gain_error else out


def main() -> None:  # pragma: no cover - the measurement of the module docstring
    """Derived weights of the shipped corrective humans against the 300 N/m robot spring."""
    from hri_games.agents.humans import CorrectiveHuman, corrective_x

    K1 = np.hstack([300.0 * np.eye(2), np.zeros((2, 2))])
    print("| human | dt | robot hold | exact | Q1 | Q2 | R1 | R2 | optimal gain [K, D] | error |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, human in (("corrective", CorrectiveHuman()), ("corrective_x", corrective_x())):
        for dt, hold in ((None, "continuous"), (1e-3, "continuous"), (1e-2, "continuous"),
                         (1e-3, "zoh"), (1e-2, "zoh")):  # fmt: skip
            r = equivalent_cost(human, K1, dt, hold=hold)
            c = r.cost
            k = [f"[{r.gain[i, i]:.4g}, {r.gain[i, 2 + i]:.4g}]" for i in range(2)]
            cells = [name, "continuous" if dt is None else f"{dt * 1e3:g} ms", hold, str(r.exact),
                     *(", ".join(f"{v:.4g}" for v in np.diag(w)) for w in (c.Q1, c.Q2, c.R1, c.R2)),
                     "; ".join(k), f"{r.gain_error:.3g}"]  # fmt: skip
            print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":  # pragma: no cover
    main()
