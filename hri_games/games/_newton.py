"""Newton's method on the coupled Riccati equations (continuous and discrete time)."""

from __future__ import annotations

import numpy as np

from hri_games.games._solutions import _COMPLEX_STEP, NashNotFoundError, NashSolution

# --- Newton's method on the coupled Riccati equations -----------------------------------------


class _SymmetricPair:
    """Packs two symmetric ``n x n`` matrices into their upper triangles and back."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.iu = np.triu_indices(n)

    def pack(self, P1, P2) -> np.ndarray:
        return np.concatenate([P1[self.iu], P2[self.iu]])

    def unpack(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k = self.iu[0].size
        out = []
        for part in (v[:k], v[k:]):
            M = np.zeros((self.n, self.n), dtype=v.dtype)
            M[self.iu] = part
            out.append(M + M.T - np.diag(np.diag(M)))
        return out[0], out[1]


def _residual(game, pair: _SymmetricPair, v: np.ndarray):
    """Packed residual vector and the relative residual of each equation."""
    terms1, terms2 = game._residual_terms(*pair.unpack(v))
    F1, F2 = sum(terms1), sum(terms2)
    if np.iscomplexobj(v):
        return pair.pack(F1, F2), None
    rel = tuple(
        float(np.linalg.norm(F) / max(sum(np.linalg.norm(t) for t in terms), 1e-300))
        for F, terms in ((F1, terms1), (F2, terms2))
    )
    return pair.pack(F1, F2), rel


def _jacobian(game, pair: _SymmetricPair, v: np.ndarray) -> np.ndarray:
    """Exact Jacobian of the packed residual by complex-step differentiation."""
    J = np.empty((v.size, v.size))
    for k in range(v.size):
        vc = v.astype(complex)
        vc[k] += 1j * _COMPLEX_STEP
        J[:, k] = _residual(game, pair, vc)[0].imag / _COMPLEX_STEP
    return J


def _stable_at(game, pair, v) -> bool:
    return game._is_stable(game.closed_loop(*game._gains_from_values(*pair.unpack(v))))


def _newton_nash(game, gains, start: str, tolerance, max_iterations) -> NashSolution:
    K1, K2 = gains
    pair = _SymmetricPair(game.n)
    v = pair.pack(*game.policy_value_matrices(K1, K2))
    F, rel = _residual(game, pair, v)
    iterations = 0
    while max(rel) > tolerance:
        if iterations == max_iterations:
            raise NashNotFoundError(
                f"Newton's method did not converge in {max_iterations} iterations: relative "
                f"residuals {rel[0]:.3g}, {rel[1]:.3g} > tolerance {tolerance:.3g}"
            )
        J = _jacobian(game, pair, v)
        step = np.linalg.lstsq(J, -F, rcond=None)[0]
        v, F, rel = _line_search(game, pair, v, F, step, iterations)
        iterations += 1
    if not _stable_at(game, pair, v):
        raise NashNotFoundError(
            "the coupled Riccati equations converged to a solution whose closed loop is not "
            "stable; try other initial_gains"
        )
    P1, P2 = pair.unpack(v)
    K1, K2 = game._gains_from_values(P1, P2)
    terms = game._residual_terms(P1, P2)
    norms = tuple(float(np.linalg.norm(sum(t))) for t in terms)
    return NashSolution(P1, P2, K1, K2, (norms[0], norms[1]), rel, iterations, start)


def _line_search(game, pair, v, F, step, iteration):
    """Backtracking on ``||F||`` (Armijo); a stabilising iterate must stay stabilising."""
    norm0 = np.linalg.norm(F)
    keep_stable = _stable_at(game, pair, v)
    t = 1.0
    for _ in range(60):
        trial = v + t * step
        F_trial, rel = _residual(game, pair, trial)
        if np.linalg.norm(F_trial) <= (1.0 - 1e-4 * t) * norm0 and (
            not keep_stable or _stable_at(game, pair, trial)
        ):
            return trial, F_trial, rel
        t *= 0.5
    raise NashNotFoundError(
        f"Newton's line search failed at iteration {iteration} (residual norm {norm0:.3g}): the "
        "coupled Riccati equations may have no stabilising solution near this start"
    )
