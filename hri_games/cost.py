"""The human's quadratic cost, eqs (4)-(7) and (26)-(30), and Remark 1's reduced parameters.

``c = e' Q1 e + x'' Q2 x' + u' R1 u + f' R2 f`` with ``e = x - x_d`` (5); on the augmented state
``z = [x; x'; x_d]`` this is ``z' Q z + u' R1 u + f' R2 f`` with ``Q`` of (7). The cost is linear
in its weights, ``c = theta' Y`` (30), with the quadratic regressor ``Y`` of (29) and
``theta = [vec(Q); vec(R1); vec(R2)]`` (28). Remark 1 keeps only the diagonals of Q1, Q2, R1, R2:
``theta_r = [diag Q1; diag Q2; diag R1; diag R2]`` (4m weights) with the regressor
``Y_r = [e^2; x'^2; u^2; f^2]`` (elementwise squares).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hri_games._validation import (
    as_vector,
    check_count,
    check_positive_definite,
    check_positive_semidefinite,
)

__all__ = ["QuadraticCost", "full_regressor", "reduced_regressor"]


def _as_weight(value, name: str, m: int | None) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        if m is None:
            raise ValueError(f"{name}: a scalar weight needs the dimension m")
        return arr * np.eye(m)
    if arr.ndim == 1:
        return np.diag(as_vector(arr, name))
    return arr


def full_regressor(z, u, f) -> np.ndarray:
    """``Y = [z (x) z; u (x) u; f (x) f]`` of eq (29), so that ``z'Qz + u'R1u + f'R2f = theta'Y``.

    ``vec`` is column-major in (27)-(28); for the symmetric Q, R1, R2 of this cost the row-major
    Kronecker products used here give the same inner product.
    """
    z, u, f = (np.asarray(a, dtype=float) for a in (z, u, f))
    return np.concatenate([np.kron(z, z), np.kron(u, u), np.kron(f, f)])


def reduced_regressor(error, velocity, u, f) -> np.ndarray:
    """Remark 1's diagonal regressor ``[e^2, x'^2, u^2, f^2]``, last axis ``4m``; broadcasts."""
    return np.concatenate([np.square(a) for a in (error, velocity, u, f)], axis=-1)


@dataclass(frozen=True)
class QuadraticCost:
    """Instantaneous cost (5). Weights: scalars (times I), diagonal vectors or matrices.

    Args:
        Q1: tracking weight on ``e = x - x_d``, in 1/m^2 (PSD).
        Q2: velocity weight on ``x'``, in s^2/m^2 (PSD).
        R1: robot input weight on ``u``, in 1/N^2 (PD).
        R2: human input weight on ``f``, in 1/N^2 (PD).
        m: number of axes, needed only when every weight is a scalar.
    """

    Q1: np.ndarray
    Q2: np.ndarray
    R1: np.ndarray
    R2: np.ndarray
    m: int = None  # type: ignore[assignment]  # inferred in __post_init__ when None

    def __post_init__(self) -> None:
        m = None if self.m is None else check_count(self.m, "m")
        for w in (self.Q1, self.Q2, self.R1, self.R2):
            if m is None and np.ndim(w) > 0:
                m = np.shape(w)[0]
        checks = {
            "Q1": check_positive_semidefinite,
            "Q2": check_positive_semidefinite,
            "R1": check_positive_definite,
            "R2": check_positive_definite,
        }
        for name, check in checks.items():
            arr = check(_as_weight(getattr(self, name), name, m), name, m)
            m = arr.shape[0]
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "m", m)

    @classmethod
    def paper(cls, m: int = 2) -> QuadraticCost:
        """Section IV-A initial estimates: Q1 = 100 I, Q2 = I, R1 = 1e-5 I, R2 = 3e-4 I (``m`` axes,
        the paper's 2)."""
        eye = np.eye(check_count(m, "m"))
        return cls(Q1=100.0 * eye, Q2=eye, R1=1e-5 * eye, R2=3e-4 * eye)

    @classmethod
    def from_theta(cls, theta) -> QuadraticCost:
        """Inverse of :meth:`to_theta`: ``theta = [diag Q1, diag Q2, diag R1, diag R2]``."""
        theta = as_vector(theta, "theta")
        if theta.size % 4:
            raise ValueError(f"theta must have length 4m, got {theta.size}")
        q1, q2, r1, r2 = np.split(theta, 4)
        return cls(Q1=q1, Q2=q2, R1=r1, R2=r2)

    @property
    def is_diagonal(self) -> bool:
        """True when every weight is diagonal (Remark 1 then loses nothing)."""
        return all(
            np.count_nonzero(w - np.diag(np.diag(w))) == 0
            for w in (self.Q1, self.Q2, self.R1, self.R2)
        )

    def to_theta(self) -> np.ndarray:
        """Remark 1's reduced weights ``[diag Q1, diag Q2, diag R1, diag R2]`` (4m,)."""
        if not self.is_diagonal:
            raise ValueError("to_theta needs diagonal weights (Remark 1); use full_theta()")
        return np.concatenate([np.diag(w) for w in (self.Q1, self.Q2, self.R1, self.R2)])

    def augmented_Q(self) -> np.ndarray:
        """The ``3m x 3m`` state weight ``Q`` of eq (7) on ``z = [x; x'; x_d]``."""
        m, Q1 = self.m, self.Q1
        Q = np.zeros((3 * m, 3 * m))
        Q[:m, :m] = Q1
        Q[:m, 2 * m :] = -Q1
        Q[2 * m :, :m] = -Q1
        Q[2 * m :, 2 * m :] = Q1
        Q[m : 2 * m, m : 2 * m] = self.Q2
        return Q

    def full_theta(self) -> np.ndarray:
        """``theta = [vec(Q); vec(R1); vec(R2)]`` of eq (28), length ``9m^2 + 2m^2``."""
        return np.concatenate([self.augmented_Q().ravel(), self.R1.ravel(), self.R2.ravel()])

    def terms(self, position, velocity, target, u, f) -> dict[str, np.ndarray]:
        """The four terms of (5); inputs ``(m,)`` or time-major ``(T, m)``."""
        e = np.asarray(position, dtype=float) - np.asarray(target, dtype=float)

        def quad(v, W):
            v = np.asarray(v, dtype=float)
            return np.einsum("...i,ij,...j->...", v, W, v)

        return {
            "tracking": quad(e, self.Q1),
            "velocity": quad(velocity, self.Q2),
            "robot_effort": quad(u, self.R1),
            "human_effort": quad(f, self.R2),
        }

    def __call__(self, position, velocity, target, u, f) -> np.ndarray:
        """Instantaneous cost ``c`` of (5); scalar or ``(T,)``."""
        tracking, velocity_, robot, human = self.terms(position, velocity, target, u, f).values()
        return tracking + velocity_ + robot + human
