"""Finite-horizon best response in the time-varying linear game sampled along a played episode.

Along one episode of ``N`` control steps the pair plays, to first order around what it played,
the time-varying affine game (``e = [x - x_h; x']`` the error state of (2), ``k`` the step)::

    e_{k+1} = Phi_k e_k + G1_k a1_k + G2_k a2_k + d_k,      stage cost  w_k' S_k w_k,
    w_k = [e_k; a1_k; a2_k],      a_i = -L_i,k e + ff_i,k   (each agent's local law)

``a_i`` is agent ``i``'s *held* input of the step: its force, or for a law the env renders inside
the step (a stiffness-mode spring, an impedance-mode arm) the correction held on top of it, the
rendered part ``-K_k e`` being folded into ``Phi_k`` (as in
:func:`hri_games.agents.local_best_response.rendered_arm_game`). ``d_k`` is what the played
states leave unexplained, the exogenous part: the intent's step ``-(x_h,k+1 - x_h,k)``.
``ff_i,k = a_i,k + L_i,k e_k`` makes each law reproduce the played input on the played state, so
the recursion with both laws frozen returns the episode's own cost (the check).

The deviator ``i``'s best response to the partner's frozen law is the finite-horizon LQ problem
on the augmented state ``z = [e; 1]`` (affine terms as a constant state), solved by the backward
Riccati recursion (dynamic programming, e.g. Bertsekas, *Dynamic Programming and Optimal
Control*, Vol. I, Sec. 4.1)::

    V_N = 0,   H_k = [M_k N_k]' S_k [M_k N_k] + [A_k B_k]' V_{k+1} [A_k B_k],
    V_k = H_zz - H_za H_aa^{-1} H_az,   a_k* = -H_aa^{-1} H_az z_k               (R)

(``A_k, B_k``: ``z``'s dynamics with the partner folded in; ``M_k, N_k``: ``w_k`` from ``z``
and ``a``). The played law's cost is the same recursion without the minimisation,
``V_k = T_k' S_k T_k + Abar_k' V_{k+1} Abar_k``. Exploitability of ``i``:
``z_0' (V_0^played - V_0^BR) z_0 >= 0``.

That best response sees the whole future of the exogenous terms (``d_k``: the intent's steps;
the partner's ``ff_k``, which moves with the intent: a spring's ``K (x_d - x_h)``): where the
intent moves it is an oracle, an UPPER bound on what a causal deviation gains.

**Causal response** (:func:`causal_response`): the certainty-equivalent receding deviator. At
step ``k`` it knows the present (``e_k``, the partner's ``ff_k`` and the present step's
``d_k``) and the game's matrices (plant, rendered impedances, the partner's gains: the frozen
law's structure), and plans as if the intent stays where it is now: ``d_s = 0`` and the
partner's ``ff_s = ff_k`` for ``s > k``. It plays the plan's first action and re-plans. Why
this forecast: the intents are minimum-jerk moves between rests, at rest at every via point; a
causal deviator knows neither the next point nor the move's remaining time, and "it stays" is
wrong by at most the rest of the current move, where holding the present velocity
(``d_s = d_k``) would carry a move of a few cm/s over the whole remaining horizon (in case 2
tenths of a metre, against moves of 0.1-0.2 m) and is wrong at every rest. It is also the
forecast the stationary LQ laws are designed under (a constant target). The plan is (R) on
``y = [e; f; 1]`` (``f`` the held feed-forward, a constant state)::

    e_{s+1} = (Phi_s - G_o,s L_o,s) e + G_o,s f + G_s a + [s = k] d_k,    a_o = -L_o,s e + f   (C)

Only the last column of step ``k``'s dynamics depends on ``k``: the plan's value from step
``s > k`` on, ``V^C_s``, is the same for every ``k < s`` (the quadratic part does not depend on
the exogenous terms, the linear part is linear in them: ``y`` carries both). One backward pass
of ``V^C`` gives every step's action, ``a_k = -Gamma_k [e_k; ff_o,k; 1]`` (``H_k`` of (R) with
``d_k`` in step ``k``'s column): O(N), not N recursions. Its cost is then evaluated forward in
the true game (true ``d``, true ``ff``). The CE law is one causal deviation and so is the played
law: ``max(0, recorded - CE)`` is a LOWER bound on the causal exploitability, the oracle gain
the upper one (:func:`bracket`).

What "causal" assumes: the state is ``e = x - x_h``, so the deviator knows the intent's
present position (the human does; the robot's observation has no ``x_h``: for the robot the
bound is the gain of a robot told the present intent), and the matrices are known to the plan,
so a partner whose gains themselves move with the intent (an adaptive stiffness, rendered as
recorded) lends it that part of the future. Where only the intent's motion is exogenous
(``x_h = x_d`` moving) the LQ-Nash pair's causal gain is small, what the present step's
motion and the horizon's end give (7 % of the oracle's, one move at 1 kHz: the tests); in case
2 it is not: the LQ-Nash robot holds ``-K_p (x - x_d)`` while the intent has left ``x_d``, a
feed-forward ``K_p (x_d - x_h)`` against the common cost, and a causal deviator drops it
(nearly all of the oracle's gain there).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import block_diag, expm

from hri_games.cost import QuadraticCost
from hri_games.games.continuous import _van_loan_doubling
from hri_games.model import ImpedanceModel

__all__ = ["Bracket", "FiniteHorizonGame", "best_response", "bracket", "causal_response",
           "exploitability", "played_cost", "recorded_cost", "sampled_steps",
           "simulated_cost"]  # fmt: skip

AGENTS = ("robot", "human")


@dataclass(frozen=True)
class FiniteHorizonGame:
    """The game of the module docstring over ``N`` steps (``n`` states, ``m`` inputs each):
    ``Phi (N, n, n)``, ``G1``, ``G2 (N, n, m)``, ``S (N, n + 2m, n + 2m)``, ``d (N, n)``,
    the laws ``L1``, ``L2 (N, m, n)`` and ``ff1``, ``ff2 (N, m)``, and ``e0 (n,)``."""

    Phi: np.ndarray
    G1: np.ndarray
    G2: np.ndarray
    S: np.ndarray
    d: np.ndarray
    L1: np.ndarray
    L2: np.ndarray
    ff1: np.ndarray
    ff2: np.ndarray
    e0: np.ndarray
    played: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # recorded (e, a1, a2)

    @classmethod
    def from_played(cls, Phi, G1, G2, S, e, a1, a2, L1, L2) -> FiniteHorizonGame:
        """The game whose laws reproduce the played ``e (N + 1, n)``, ``a1``, ``a2 (N, m)``:
        ``d_k`` the dynamics' residual, ``ff_i,k = a_i,k + L_i,k e_k``."""
        e, a1, a2 = (np.asarray(v, dtype=float) for v in (e, a1, a2))
        N = len(a1)
        if e.shape[0] != N + 1 or len(a2) != N or len(Phi) != N:
            raise ValueError(
                f"e must have N + 1 = {N + 1} rows and every per-step array N, got e {e.shape}, "
                f"a1 {a1.shape}, a2 {a2.shape}, Phi {np.shape(Phi)}"
            )
        step = lambda M, v: np.einsum("kij,kj->ki", M, v)  # noqa: E731
        d = e[1:] - step(Phi, e[:-1]) - step(G1, a1) - step(G2, a2)
        ff1, ff2 = a1 + step(L1, e[:-1]), a2 + step(L2, e[:-1])
        L1, L2 = np.asarray(L1, float), np.asarray(L2, float)
        return cls(Phi, G1, G2, S, d, L1, L2, ff1, ff2, e[0], (e, a1, a2))

    @property
    def sizes(self) -> tuple[int, int, int]:
        """``(N, n, m)``."""
        N, n, m = self.G1.shape
        return N, n, m


def _law_matrices(L, ff) -> np.ndarray:
    """``[-L_k, ff_k]`` ``(N, m, n + 1)``: the inputs ``a = -L e + ff`` as maps of ``z``."""
    return np.concatenate([-L, ff[:, :, None]], axis=2)


def _augmented(game: FiniteHorizonGame, G, T) -> np.ndarray:
    """``z``'s dynamics ``[[Phi + G T_e, G T_1 + d], [0, 1]]`` ``(N, n + 1, n + 1)`` with the
    inputs ``G a = G T z`` folded in (``T = 0``: none)."""
    N, n, _ = game.sizes
    A = np.zeros((N, n + 1, n + 1))
    A[:, :n, :n], A[:, :n, n], A[:, n, n] = game.Phi, game.d, 1.0
    A[:, :n] += G @ T
    return A


def _backward(stage, A, B=None) -> tuple[np.ndarray, np.ndarray]:
    """``(V_0, gains)`` of (R) (``B`` None: no input, the played laws' evaluation); ``stage``
    ``(N, p, p)`` on ``[z; a]``, ``A`` ``(N, n + 1, n + 1)``, ``B`` ``(N, n + 1, m)``."""
    N, q = len(A), A.shape[1]
    AB = A if B is None else np.concatenate([A, B], axis=2)
    V = np.zeros((q, q))
    gains = np.zeros((N, stage.shape[1] - q, q))
    # An expansive played loop makes V overflow (recorded_cost's docstring); the callers test the
    # result for finiteness and report a status, so the overflow is not a warning here.
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(N - 1, -1, -1):
            H = stage[k] + AB[k].T @ V @ AB[k]
            if B is None:
                V = H
            else:  # H_aa is positive definite (R > 0): minimise over a
                gains[k] = np.linalg.solve(H[q:, q:], H[q:, :q])
                V = H[:q, :q] - H[:q, q:] @ gains[k]
            V = 0.5 * (V + V.T)
    return V, gains


def _z0(game: FiniteHorizonGame) -> np.ndarray:
    return np.r_[game.e0, 1.0]


def recorded_cost(game: FiniteHorizonGame) -> float:
    """``sum_k w_k' S_k w_k`` on the recorded ``(e, a1, a2)`` of :meth:`~FiniteHorizonGame.
    from_played`: the played laws' cost without propagating anything. The recursion
    (:func:`played_cost`) gives the same in exact arithmetic, but where the played laws'
    linearised loop is expansive (a learned policy's finite-difference gains over thousands of
    steps) its ``V_k`` grows without bound and ``z_0' V_0 z_0`` is lost to cancellation; the
    best response's recursion stays bounded (the deviator's input stabilises it)."""
    if game.played is None:
        raise ValueError("recorded_cost needs a game built by FiniteHorizonGame.from_played")
    e, a1, a2 = game.played
    w = np.concatenate([e[:-1], a1, a2], axis=1)
    return float(np.einsum("ki,kij,kj->", w, game.S, w))


def played_cost(game: FiniteHorizonGame) -> float:
    """The cost of the played laws by the recursion of the module docstring: ``z_0' V_0 z_0``."""
    N, n, _ = game.sizes
    T = np.concatenate([_law_matrices(game.L1, game.ff1), _law_matrices(game.L2, game.ff2)], 1)
    W = np.concatenate([np.tile(np.eye(n, n + 1), (N, 1, 1)), T], axis=1)  # w = W z
    stage = np.transpose(W, (0, 2, 1)) @ game.S @ W
    V, _ = _backward(stage, _augmented(game, np.concatenate([game.G1, game.G2], 2), T))
    return float(_z0(game) @ V @ _z0(game))


def _roles(game: FiniteHorizonGame, agent: str):
    """``(mine, other, G_me, G_other, L_other, ff_other)``: the deviator's and the partner's
    slots in ``w``, their input matrices and the partner's law."""
    if agent not in AGENTS:
        raise ValueError(f"agent must be one of {AGENTS}, got {agent!r}")
    _, n, m = game.sizes
    robot, human = slice(n, n + m), slice(n + m, n + 2 * m)
    if agent == "robot":
        return robot, human, game.G1, game.G2, game.L2, game.ff2
    return human, robot, game.G2, game.G1, game.L1, game.ff1


def best_response(game: FiniteHorizonGame, agent: str) -> tuple[float, np.ndarray]:
    """``(cost, gains)``: the deviator ``agent``'s best-response cost by (R) against the
    partner's frozen law, and its law ``a_k = -gains[k] z_k`` (``(N, m, n + 1)``, on
    ``z = [e; 1]``: feedback and feedforward)."""
    N, n, m = game.sizes
    mine, other, G_me, G_other, L_other, ff_other = _roles(game, agent)
    T = _law_matrices(L_other, ff_other)
    # w = [e; a1; a2] = MN [z; a]: e = [I 0] z, the deviator's input a, the partner's T z
    MN = np.zeros((N, n + 2 * m, n + 1 + m))
    MN[:, :n, :n] = np.eye(n)
    MN[:, mine, n + 1 :] = np.eye(m)
    MN[:, other, : n + 1] = T
    stage = np.transpose(MN, (0, 2, 1)) @ game.S @ MN
    B = np.concatenate([G_me, np.zeros((N, 1, m))], axis=1)
    V, gains = _backward(stage, _augmented(game, G_other, T), B)
    return float(_z0(game) @ V @ _z0(game)), gains


def causal_response(game: FiniteHorizonGame, agent: str) -> tuple[float, np.ndarray]:
    """``(cost, gains)``: the certainty-equivalent receding deviator of the module docstring
    (plan (C)), its cost evaluated forward in the true game (:func:`simulated_cost`) and the law
    it played, ``a_k = -gains[k] z_k`` (``(N, m, n + 1)`` on ``z = [e; 1]``, as
    :func:`best_response`'s: the feed-forward column has the true ``ff_o,k`` and ``d_k`` in)."""
    N, n, m = game.sizes
    mine, other, G_me, G_other, L_other, ff_other = _roles(game, agent)
    q = n + m + 1  # y = [e; f; 1]
    AB = np.zeros((N, q, q + m))  # y_{s+1} = [A B] [y; a] of (C) without the present d_k
    AB[:, :n, :n] = game.Phi - G_other @ L_other
    AB[:, :n, n : n + m] = G_other
    AB[:, n:q, n:q] = np.eye(m + 1)
    AB[:, :n, q:] = G_me
    # w = [e; a1; a2] = MN [y; a]: e, the deviator's a, the partner's -L_o e + f
    MN = np.zeros((N, n + 2 * m, q + m))
    MN[:, :n, :n] = np.eye(n)
    MN[:, mine, q:] = np.eye(m)
    MN[:, other, :n] = -L_other
    MN[:, other, n : n + m] = np.eye(m)
    stage = np.transpose(MN, (0, 2, 1)) @ game.S @ MN
    V = np.zeros((q, q))  # V^C_N
    Gamma = np.zeros((N, m, q))
    with np.errstate(over="ignore", invalid="ignore"):  # as _backward
        for k in range(N - 1, -1, -1):
            H = stage[k] + AB[k].T @ V @ AB[k]
            # Step k's own plan has the present intent step: [A B] + [d_k; 0] c' (c: y's
            # constant), which changes only H_ay, by B' V [d_k; 0] in the constant's column.
            rhs = np.concatenate((H[q:, :q], AB[k, :, q:].T @ (V[:, :n] @ game.d[k, :, None])), 1)
            solved = np.linalg.solve(H[q:, q:], rhs)
            plan = solved[:, :q]
            Gamma[k] = plan
            Gamma[k, :, -1] += solved[:, q]
            V = H[:q, :q] - H[:q, q:] @ plan  # V^C_k: from a plan started before k (d_k: 0)
            V = 0.5 * (V + V.T)
    # a_k = -Gamma_k [e_k; ff_o,k; 1]: on z = [e; 1] the held ff_o,k joins the constant
    feedforward = np.einsum("kij,kj->ki", Gamma[:, :, n : n + m], ff_other) + Gamma[:, :, -1]
    gains = np.concatenate([Gamma[:, :, :n], feedforward[:, :, None]], axis=2)
    return simulated_cost(game, agent, gains), gains


def simulated_cost(game: FiniteHorizonGame, agent: str, gains: np.ndarray) -> float:
    """The true game's cost, forward, of the deviator ``agent`` playing ``a_k = -gains[k] z_k``
    (``(N, m, n + 1)``) against the partner's frozen law (inf where the loop overflows)."""
    N, n, m = game.sizes
    mine, other, G_me, G_other, L_other, ff_other = _roles(game, agent)
    gains = np.asarray(gains, dtype=float)
    if gains.shape != (N, m, n + 1):
        raise ValueError(f"gains must have shape (N, m, n + 1) = {(N, m, n + 1)}, got "
                         f"{gains.shape}")  # fmt: skip
    # The closed loop is affine, e_{k+1} = F_k e_k + c_k and w_k = W_k e_k + w0_k: batched, so
    # that the loop over the steps has one product and one sum per step.
    W = np.zeros((N, n + 2 * m, n))
    W[:, :n] = np.eye(n)
    W[:, mine], W[:, other] = -gains[:, :, :n], -L_other
    w0 = np.zeros((N, n + 2 * m))
    w0[:, mine], w0[:, other] = -gains[:, :, n], ff_other
    F = game.Phi - G_me @ gains[:, :, :n] - G_other @ L_other
    c = (
        game.d
        - np.einsum("kij,kj->ki", G_me, gains[:, :, n])
        + np.einsum("kij,kj->ki", G_other, ff_other)
    )
    e = np.empty((N, n))
    e[0] = game.e0
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(N - 1):
            e[k + 1] = F[k] @ e[k] + c[k]
        w = np.einsum("kij,kj->ki", W, e) + w0
        total = np.einsum("ki,kij,kj->", w, game.S, w)
    return float(total) if np.isfinite(total) else float("inf")


def sampled_steps(
    model: ImpedanceModel, cost: QuadraticCost, dt: float, K_r, K_a, *, rectangle: bool
) -> tuple[np.ndarray, ...]:
    """``(Phi, G1, G2, S)`` per step for rendered gains ``K_r``, ``K_a`` ``(N, m, n)`` (robot
    spring, human arm; zeros for held forces), the plant model (2) sampled exactly at ``dt``.

    ``rectangle=True`` (a control step of one physics step): the stage cost is the env's own,
    the rectangle rule at the step's start, ``dt [e; u; f]' W [e; u; f]`` with
    ``u = -K_r e + a1``, ``f = -K_a e + a2`` (Rewards of :mod:`hri_games.envs.coassembly_v1`);
    ``Phi`` and ``G`` by one batched ``expm`` of ``[[A - B K_r - B K_a, B, B], [0, 0, 0]] dt``.
    Otherwise the stage cost is the exact integral (Van Loan with doubling, as
    :func:`~hri_games.agents.local_best_response.rendered_arm_game`), once per distinct gain
    pair; the env's rectangle rule on its physics samples then differs by O(physics_dt)."""
    A, B = model.state_space()
    n, m = B.shape
    K_r, K_a = np.asarray(K_r, dtype=float), np.asarray(K_a, dtype=float)
    N = len(K_r)
    W = block_diag(cost.Q1, cost.Q2, cost.R1, cost.R2)
    L = np.tile(np.eye(n + 2 * m), (N, 1, 1))
    L[:, n : n + m, :n] = -K_r
    L[:, n + m :, :n] = -K_a
    F = np.zeros((N, n + 2 * m, n + 2 * m))
    F[:, :n, :n] = A - B @ K_r - B @ K_a
    F[:, :n, n : n + m] = B
    F[:, :n, n + m :] = B
    Ad, S = np.empty_like(F), np.empty_like(F)
    cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
    for k in range(N):  # once per distinct gain pair (scipy's batched expm is slower)
        key = K_r[k].tobytes() + K_a[k].tobytes()
        if key not in cache:
            if rectangle:
                cache[key] = (expm(F[k] * dt), dt * L[k].T @ W @ L[k])
            else:
                Phi_k, (S_k,) = _van_loan_doubling(F[k], [L[k].T @ W @ L[k]], dt)
                cache[key] = (Phi_k, 0.5 * (S_k + S_k.T))
        Ad[k], S[k] = cache[key]
    return Ad[:, :n, :n], Ad[:, :n, n : n + m], Ad[:, :n, n + m :], S


@dataclass(frozen=True)
class Bracket:
    """One deviator's bracket of the causal exploitability (module docstring): ``status``
    (as :func:`exploitability`'s), the ``oracle`` gain (upper bound), the ``causal`` gain
    ``max(0, causal_raw)`` (lower bound) and ``causal_raw``, recorded minus CE cost (negative
    where the CE forecast does worse than the played law; ``-inf`` where its loop overflowed)."""

    status: str
    oracle: float
    causal: float
    causal_raw: float


def bracket(game: FiniteHorizonGame, rtol: float = 1e-6) -> dict[str, Bracket]:
    """Per agent the :class:`Bracket`: :func:`exploitability`'s oracle gain and status, and the
    :func:`causal_response`'s gain. ``"ill_conditioned"`` (every number NaN) also where the CE
    cost is below the oracle's by more than ``rtol`` of the recorded cost (impossible in exact
    arithmetic: the oracle is the minimum over every response)."""
    own = recorded_cost(game)
    out = {}
    for agent in AGENTS:
        best = best_response(game, agent)[0]
        causal = causal_response(game, agent)[0]
        sane = np.isfinite(best) and -rtol * own <= best <= own * (1.0 + rtol)
        if sane and causal >= best - rtol * own:
            raw = own - causal
            out[agent] = Bracket("ok", max(0.0, own - best), max(0.0, raw), raw)
        else:
            nan = float("nan")
            out[agent] = Bracket("ill_conditioned", nan, nan, nan)
    return out


def exploitability(game: FiniteHorizonGame, rtol: float = 1e-6) -> dict[str, tuple[str, float]]:
    """Per agent ``(status, gain)``: the recorded cost minus the best response's, ``"ok"``, or
    ``"ill_conditioned"`` (NaN) where the recursion's best-response cost is not finite, is
    negative or exceeds the recorded cost by more than ``rtol`` (impossible in exact
    arithmetic: the played law is one of the responses)."""
    own = recorded_cost(game)
    out = {}
    for agent in AGENTS:
        best = best_response(game, agent)[0]
        sane = np.isfinite(best) and -rtol * own <= best <= own * (1.0 + rtol)
        out[agent] = ("ok", max(0.0, own - best)) if sane else ("ill_conditioned", float("nan"))
    return out
