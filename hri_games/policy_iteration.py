"""Synchronous online policy iteration for two-player nonzero-sum input-affine games.

After Vamvoudakis & Lewis, "Multi-player non-zero-sum games: online adaptive learning solution of
coupled Hamilton-Jacobi equations", Automatica 47(8), 2011, and eqs (13)-(17) of Li et al. (IROS
2015). The game (8)-(10)::

    x' = f(x) + g1(x) u1 + g2(x) u2,   c_i = q_i(x) + u1' R_i1 u1 + u2' R_i2 u2.

Each player's critic is ``V_i = W_i' phi(x)`` (15) on a user-supplied basis ``phi`` (shared by
both players) with Jacobian ``grad phi`` (``(N, n)``). Controls (17):
``u_i = -1/2 R_ii^-1 g_i(x)' grad phi(x)' W_i``. Critic update (16)::

    W_i' = -alpha_i * sigma_i * (sigma_i' W_i + c_i),    sigma_i = grad phi (f + g1 u1 + g2 u2)

``normalisation="vamvoudakis_lewis"`` (default) uses Vamvoudakis-Lewis's normalised gradient,
``sigma / (1 + sigma' sigma)^2`` in place of the leading ``sigma``; ``"literal"`` is (16) as
printed. ``sigma_i' W_i + c_i`` is the Hamilton-Jacobi (Bellman) residual of player ``i``.

Deviation from Vamvoudakis-Lewis (documented): they run a separate actor network with its own
tuning law; here, as in the paper's controls (17)/(20), the actor *is* the critic. Probing
noise (a seeded, decaying sum of sinusoids) is added to the applied controls for persistent
excitation. By default (``sigma_source="policy"``) ``sigma`` and ``c`` are computed from the
noise-free policy controls at the visited state, so the update drives the exact HJ residual of the
current weights to zero along the path and the noise only moves the state around;
``"applied"`` uses the applied, noisy controls (the paper's reading for (21), where ``sigma``
contains the measured human force), which biases the fixed point: the partner's noise enters the
residual linearly. Measured on a 2-state linear game (learning rates 30, 60 s), the weights end
0.2 away from the Riccati solution at noise amplitude 0.1 and diverge at 0.3; with
``"policy"`` they match it to 1e-8 in 30 s.

Integration: fixed-step classical Runge-Kutta (RK4) of ``[x; W1; W2]`` with step ``config.dt``;
the probing noise is a smooth function of time, so RK4 keeps its order.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from hri_games._validation import (
    as_matrix,
    as_vector,
    check_positive_definite,
    check_positive_scalar,
    check_positive_semidefinite,
)

__all__ = [
    "InputAffineGame",
    "PolicyIterationConfig",
    "PolicyIterationResult",
    "QuadraticBasis",
    "hamilton_jacobi_residuals",
    "synchronous_policy_iteration",
    "vamvoudakis_lewis_example",
]

_DIVERGENCE_BOUND = 1e10  # |x| or |W| beyond this is reported as divergence
_NORMALISATIONS = ("vamvoudakis_lewis", "literal")
_SIGMA_SOURCES = ("policy", "applied")


@dataclass(frozen=True)
class InputAffineGame:
    """Two-player game ``x' = f(x) + g1(x) u1 + g2(x) u2`` with costs (10).

    Args:
        drift: ``f(x) -> (n,)``. g1, g2: ``x -> (n, m1)``, ``x -> (n, m2)``.
        state_cost1, state_cost2: ``q_i(x) -> float`` (>= 0), e.g. ``x' Q_i x``.
        R11, R12, R21, R22: input weights as in :class:`hri_games.games.LQGame`
            (``R_ij``: player ``i``'s weight on ``u_j``; ``R_ii`` PD, ``R_ij`` PSD).
    """

    drift: Callable[[np.ndarray], np.ndarray]
    g1: Callable[[np.ndarray], np.ndarray]
    g2: Callable[[np.ndarray], np.ndarray]
    state_cost1: Callable[[np.ndarray], float]
    state_cost2: Callable[[np.ndarray], float]
    R11: np.ndarray | float
    R12: np.ndarray | float
    R21: np.ndarray | float
    R22: np.ndarray | float

    def __post_init__(self) -> None:
        for name in ("drift", "g1", "g2", "state_cost1", "state_cost2"):
            if not callable(getattr(self, name)):
                raise TypeError(f"{name} must be callable, got {type(getattr(self, name))}")
        R11 = check_positive_definite(self.R11, "R11")
        R22 = check_positive_definite(self.R22, "R22")
        values = {
            "R11": R11,
            "R22": R22,
            "R12": check_positive_semidefinite(self.R12, "R12", R22.shape[0]),
            "R21": check_positive_semidefinite(self.R21, "R21", R11.shape[0]),
        }
        for name, value in values.items():
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    @classmethod
    def from_lq(cls, game) -> InputAffineGame:
        """The linear game of an :class:`hri_games.games.LQGame` (``q_i = x' Q_i x``)."""
        A, B1, B2, Q1, Q2 = game.A, game.B1, game.B2, game.Q1, game.Q2
        return cls(
            drift=lambda x: A @ x,
            g1=lambda x: B1,
            g2=lambda x: B2,
            state_cost1=lambda x: float(x @ Q1 @ x),
            state_cost2=lambda x: float(x @ Q2 @ x),
            R11=game.R11,
            R12=game.R12,
            R21=game.R21,
            R22=game.R22,
        )

    def controls(self, x, grad_V1, grad_V2) -> tuple[np.ndarray, np.ndarray]:
        """Eq (14)/(17): ``u_i = -1/2 R_ii^-1 g_i(x)' grad V_i``."""
        u1 = -0.5 * np.linalg.solve(self.R11, self.g1(x).T @ grad_V1)
        u2 = -0.5 * np.linalg.solve(self.R22, self.g2(x).T @ grad_V2)
        return u1, u2

    def costs(self, x, u1, u2) -> tuple[float, float]:
        """Instantaneous costs ``c_1, c_2`` of (10)."""
        c1 = self.state_cost1(x) + u1 @ self.R11 @ u1 + u2 @ self.R12 @ u2
        c2 = self.state_cost2(x) + u1 @ self.R21 @ u1 + u2 @ self.R22 @ u2
        return float(c1), float(c2)

    def velocity(self, x, u1, u2) -> np.ndarray:
        """``x' = f(x) + g1(x) u1 + g2(x) u2`` (8)."""
        return self.drift(x) + self.g1(x) @ u1 + self.g2(x) @ u2


def hamilton_jacobi_residuals(game: InputAffineGame, x, grad_V1, grad_V2) -> tuple[float, float]:
    """Coupled HJ residuals ``grad V_i' x' + c_i`` at ``x`` with the controls (14) of ``V``.

    Zero for both players at every ``x`` iff ``(V1, V2)`` solve the coupled HJ equations, i.e.
    define a feedback Nash equilibrium (given stability).
    """
    x = as_vector(x, "x")
    gV1, gV2 = as_vector(grad_V1, "grad_V1", x.size), as_vector(grad_V2, "grad_V2", x.size)
    u1, u2 = game.controls(x, gV1, gV2)
    xdot = game.velocity(x, u1, u2)
    c1, c2 = game.costs(x, u1, u2)
    return float(gV1 @ xdot + c1), float(gV2 @ xdot + c2)


@dataclass(frozen=True)
class QuadraticBasis:
    """The quadratic monomials ``x_i x_j`` (``i <= j``) of ``n`` states: ``V = x' P x``.

    ``weights(P)`` and ``matrix(W)`` convert between ``W`` and the symmetric ``P``
    (``W = [P_ii; 2 P_ij]`` in the order of ``numpy.triu_indices``).
    """

    n: int
    _i: np.ndarray = field(init=False, repr=False, compare=False)
    _j: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.n, int | np.integer) or self.n < 1:
            raise ValueError(f"n must be a positive integer, got {self.n!r}")
        i, j = np.triu_indices(self.n)  # cached: the basis is evaluated at every RK4 stage
        object.__setattr__(self, "_i", i)
        object.__setattr__(self, "_j", j)

    @property
    def size(self) -> int:
        """Number of basis functions ``n (n + 1) / 2``."""
        return self.n * (self.n + 1) // 2

    def __call__(self, x) -> np.ndarray:
        return x[self._i] * x[self._j]

    def jacobian(self, x) -> np.ndarray:
        """``(N, n)``: ``d(x_i x_j)/dx_k``."""
        J = np.zeros((self.size, self.n))
        rows = np.arange(self.size)
        J[rows, self._i] = x[self._j]
        J[rows, self._j] += x[self._i]  # a separate statement, so x_i^2 gets 2 x_i
        return J

    def weights(self, P) -> np.ndarray:
        """``W`` with ``W' phi(x) = x' P x`` for symmetric ``P``."""
        P = as_matrix(P, "P", (self.n, self.n))
        i, j = np.triu_indices(self.n)
        return np.where(i == j, 1.0, 2.0) * P[i, j]

    def matrix(self, W) -> np.ndarray:
        """Inverse of :meth:`weights`."""
        W = as_vector(W, "W", self.size)
        i, j = np.triu_indices(self.n)
        P = np.zeros((self.n, self.n))
        P[i, j] = np.where(i == j, W, 0.5 * W)
        return P + P.T - np.diag(np.diag(P))


@dataclass(frozen=True)
class PolicyIterationConfig:
    """Learner settings (units: seconds; rates in 1/s).

    Args:
        learning_rates: ``(alpha_1, alpha_2)`` of (16), > 0.
        duration: simulated time (s). dt: RK4 step (s). record_every: steps between records.
        normalisation: ``"vamvoudakis_lewis"`` (``sigma/(1 + sigma'sigma)^2``) or ``"literal"``.
        sigma_source: ``"policy"`` (noise-free controls in ``sigma`` and ``c``) or ``"applied"``.
        probing_amplitude: amplitude of the probing noise on each input component (its units).
        probing_decay_time: e-folding time of the noise envelope (s); ``inf`` for none.
        probing_sinusoids: number of sinusoids per input component.
        probing_max_frequency: frequencies are drawn uniformly in ``(0.1, max)`` rad/s.
    """

    learning_rates: tuple[float, float] = (10.0, 10.0)
    duration: float = 50.0
    dt: float = 1e-2
    record_every: int = 10
    normalisation: str = "vamvoudakis_lewis"
    sigma_source: str = "policy"
    probing_amplitude: float = 1.0
    probing_decay_time: float = math.inf
    probing_sinusoids: int = 8
    probing_max_frequency: float = 10.0

    def __post_init__(self) -> None:
        rates = tuple(check_positive_scalar(a, "learning_rates") for a in self.learning_rates)
        if len(rates) != 2:
            raise ValueError(f"learning_rates must have 2 entries, got {len(rates)}")
        object.__setattr__(self, "learning_rates", rates)
        for name in ("duration", "dt", "probing_max_frequency"):
            check_positive_scalar(getattr(self, name), name)
        if not float(self.probing_decay_time) > 0.0:  # inf allowed: no decay
            raise ValueError(f"probing_decay_time must be > 0, got {self.probing_decay_time!r}")
        if not (math.isfinite(self.probing_amplitude) and self.probing_amplitude >= 0.0):
            raise ValueError(f"probing_amplitude must be >= 0, got {self.probing_amplitude}")
        for name in ("record_every", "probing_sinusoids"):
            value = getattr(self, name)
            if not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if self.normalisation not in _NORMALISATIONS:
            raise ValueError(
                f"normalisation must be one of {_NORMALISATIONS}, got {self.normalisation!r}"
            )
        if self.sigma_source not in _SIGMA_SOURCES:
            raise ValueError(
                f"sigma_source must be one of {_SIGMA_SOURCES}, got {self.sigma_source!r}"
            )


@dataclass(frozen=True)
class PolicyIterationResult:
    """Time-major records, one row every ``record_every`` steps (the first row is ``t = 0``).

    ``weights1``/``weights2``: ``(T, N)`` critic weights; ``residuals``: ``(T, 2)`` HJ residuals
    ``sigma_i' W_i + c_i`` with the noise-free policy controls; ``states``: ``(T, n)``.
    """

    final_weights: tuple[np.ndarray, np.ndarray]
    times: np.ndarray
    states: np.ndarray
    weights1: np.ndarray
    weights2: np.ndarray
    residuals: np.ndarray


def _probing_noise(config: PolicyIterationConfig, sizes, rng: np.random.Generator):
    """``t -> (d1, d2)``: decaying sums of sinusoids with random frequencies and phases."""
    K = config.probing_sinusoids
    draws = [
        (rng.uniform(0.1, config.probing_max_frequency, (m, K)), rng.uniform(0, 2 * np.pi, (m, K)))
        for m in sizes
    ]
    scale = config.probing_amplitude * math.sqrt(2.0 / K)  # unit RMS per component

    def noise(t: float):
        envelope = scale * math.exp(-t / config.probing_decay_time)
        return tuple(envelope * np.sin(w * t + p).sum(axis=1) for w, p in draws)

    return noise


def synchronous_policy_iteration(
    game: InputAffineGame,
    basis: Callable[[np.ndarray], np.ndarray],
    basis_jacobian: Callable[[np.ndarray], np.ndarray],
    x0,
    initial_weights,
    config: PolicyIterationConfig | None = None,
    *,
    rng: np.random.Generator | int | None = None,
) -> PolicyIterationResult:
    """Run the critic updates (16) with the controls (17) along one simulated trajectory.

    Args:
        game: the input-affine game (8)-(10).
        basis: ``phi(x) -> (N,)``; basis_jacobian: ``grad phi(x) -> (N, n)``.
        x0: initial state ``(n,)``.
        initial_weights: ``(W1, W2)``, each ``(N,)``; their controls should stabilise ``x0``.
        config: :class:`PolicyIterationConfig` (defaults if ``None``).
        rng: a ``numpy.random.Generator`` or a seed for the probing noise (``None``: fresh).

    Raises:
        FloatingPointError: the state or the weights left ``|.| < 1e10`` (the learner diverged).
    """
    config = PolicyIterationConfig() if config is None else config
    if not isinstance(game, InputAffineGame):
        raise TypeError(f"game must be an InputAffineGame, got {type(game).__name__}")
    x0 = as_vector(x0, "x0")
    n = x0.size
    W1, W2 = (as_vector(W, f"initial_weights[{i}]") for i, W in enumerate(initial_weights))
    N = W1.size
    if W2.size != N or np.shape(basis(x0)) != (N,) or np.shape(basis_jacobian(x0)) != (N, n):
        raise ValueError(
            f"basis must give ({N},) and basis_jacobian ({N}, {n}) like the weights; got "
            f"{np.shape(basis(x0))}, {np.shape(basis_jacobian(x0))}, weights {W1.size}, {W2.size}"
        )
    rhs = _make_rhs(game, basis_jacobian, config, n, N, rng)
    return _integrate(rhs, np.concatenate([x0, W1, W2]), config, n, N)


def _make_rhs(game, basis_jacobian, config, n, N, rng):
    generator = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    noise = _probing_noise(config, (game.R11.shape[0], game.R22.shape[0]), generator)
    a1, a2 = config.learning_rates
    normalised = config.normalisation == "vamvoudakis_lewis"
    from_policy = config.sigma_source == "policy"

    R11_inv, R22_inv = np.linalg.inv(game.R11), np.linalg.inv(game.R22)

    def rhs(t: float, y: np.ndarray, with_noise: bool = True):
        x, W1, W2 = y[:n], y[n : n + N], y[n + N :]
        J = basis_jacobian(x)
        f, G1, G2 = game.drift(x), game.g1(x), game.g2(x)
        u1 = -0.5 * R11_inv @ (G1.T @ (J.T @ W1))  # controls (17)
        u2 = -0.5 * R22_inv @ (G2.T @ (J.T @ W2))
        d1, d2 = noise(t) if with_noise else (0.0 * u1, 0.0 * u2)
        xdot = f + G1 @ (u1 + d1) + G2 @ (u2 + d2)
        if from_policy:
            sigma, c = J @ (f + G1 @ u1 + G2 @ u2), game.costs(x, u1, u2)
        else:
            sigma, c = J @ xdot, game.costs(x, u1 + d1, u2 + d2)
        e1, e2 = sigma @ W1 + c[0], sigma @ W2 + c[1]
        gain = sigma / (1.0 + sigma @ sigma) ** 2 if normalised else sigma
        return np.concatenate([xdot, -a1 * gain * e1, -a2 * gain * e2]), (e1, e2)

    return rhs


def _integrate(rhs, y, config: PolicyIterationConfig, n: int, N: int) -> PolicyIterationResult:
    """Fixed-step RK4, recording every ``config.record_every`` steps."""
    h = config.dt
    steps = max(1, round(config.duration / h))
    times, rows, residuals = [], [], []

    def record(t, y):
        _, (e1, e2) = rhs(t, y, with_noise=False)
        times.append(t)
        rows.append(y.copy())
        residuals.append((e1, e2))

    record(0.0, y)
    for k in range(steps):
        t = k * h
        try:
            with np.errstate(over="raise", invalid="raise"):
                k1 = rhs(t, y)[0]
                k2 = rhs(t + h / 2, y + h / 2 * k1)[0]
                k3 = rhs(t + h / 2, y + h / 2 * k2)[0]
                k4 = rhs(t + h, y + h * k3)[0]
                y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        except FloatingPointError:
            y = np.full_like(y, np.nan)
        if not np.max(np.abs(y)) < _DIVERGENCE_BOUND:  # also catches NaN
            raise FloatingPointError(
                f"policy iteration diverged at t = {(k + 1) * h:.4g} s: |state| or |weights| "
                f"exceeded {_DIVERGENCE_BOUND:g} (lower the learning rates or use the "
                "'vamvoudakis_lewis' normalisation)"
            )
        if (k + 1) % config.record_every == 0 or k + 1 == steps:
            record((k + 1) * h, y)
    Y = np.asarray(rows)
    return PolicyIterationResult(
        final_weights=(Y[-1, n : n + N].copy(), Y[-1, n + N :].copy()),
        times=np.asarray(times),
        states=Y[:, :n],
        weights1=Y[:, n : n + N],
        weights2=Y[:, n + N :],
        residuals=np.asarray(residuals),
    )


def vamvoudakis_lewis_example() -> tuple[InputAffineGame, Callable, Callable]:
    """The two-player nonlinear simulation example of Vamvoudakis & Lewis (2011).

    ``f = [x2 - 2 x1; -x1/2 - x2 + (cos(2 x1) + 2)^2 x2/4 + (sin(4 x1^2) + 2)^2 x2/4]``,
    ``g1 = [0; cos(2 x1) + 2]``, ``g2 = [0; sin(4 x1^2) + 2]``, ``Q1 = 2 Q2 = 2 I``,
    ``R11 = R12 = 2 R21 = 2 R22 = 2``. The drift is built so that
    ``V1 = x1^2/2 + x2^2`` and ``V2 = x1^2/4 + x2^2/2`` solve the coupled HJ equations, with
    ``u1 = -(cos(2 x1) + 2) x2 / 2`` and ``u2 = -(sin(4 x1^2) + 2) x2 / 2``.

    Returns ``(game, V1, V2)``: the game and the two optimal value functions ``x -> float``.
    """

    def drift(x):
        c, s = math.cos(2 * x[0]) + 2, math.sin(4 * x[0] ** 2) + 2
        return np.array([x[1] - 2 * x[0], -0.5 * x[0] - x[1] + 0.25 * x[1] * (c**2 + s**2)])

    game = InputAffineGame(
        drift=drift,
        g1=lambda x: np.array([[0.0], [math.cos(2 * x[0]) + 2]]),
        g2=lambda x: np.array([[0.0], [math.sin(4 * x[0] ** 2) + 2]]),
        state_cost1=lambda x: float(2 * (x @ x)),
        state_cost2=lambda x: float(x @ x),
        R11=2.0,
        R12=2.0,
        R21=1.0,
        R22=1.0,
    )
    return game, lambda x: 0.5 * x[0] ** 2 + x[1] ** 2, lambda x: 0.25 * x[0] ** 2 + 0.5 * x[1] ** 2
