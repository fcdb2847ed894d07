"""The robot's Cartesian impedance model, eqs (1)-(3) of Li et al. (IROS 2015).

Per Cartesian axis the end-effector obeys ``M_d x'' + C_d x' = u + f`` (1), with the robot input
``u`` and the human's interaction force ``f``. In state-space form (2) with ``z' = [x; x']``::

    A' = [[0, I], [0, -M_d^-1 C_d]],   B'_1 = B'_2 = [[0], [M_d^-1]]

and, augmented with the desired trajectory ``x_d`` (3), ``z = [x; x'; x_d]``.

The experiment's parameters (``M_d = 3e-3 I``, ``C_d = 10 I``) put a pole at
``C_d/M_d = 3333 rad/s`` (0.3 ms), stiff for a 1 kHz loop: a forward-Euler step at 1 ms is unstable
(``|1 - dt C_d/M_d| = 2.3 > 1``). :meth:`ImpedanceModel.discretize` therefore uses the exact
zero-order-hold discretisation (matrix exponential, Van Loan's block form), which is exact for
piecewise-constant inputs whatever the stiffness.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm

from hri_games._validation import (
    as_vector,
    check_count,
    check_positive_definite,
    check_positive_scalar,
)

__all__ = ["ImpedanceModel", "zoh_discretize"]


def _as_square(value, name: str, m: int | None) -> np.ndarray:
    """Accept a scalar (times I), a diagonal vector, or a full matrix."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        if m is None:
            raise ValueError(f"{name}: a scalar needs the dimension m to be known")
        arr = arr * np.eye(m)
    elif arr.ndim == 1:
        arr = np.diag(as_vector(arr, name))
    return arr


def zoh_discretize(A, B, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation ``x[k+1] = Ad x[k] + Bd u[k]``.

    Van Loan: ``expm([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]]``. Exact for any stiffness, unlike
    ``A^-1 (Ad - I) B``, which also fails for singular ``A`` (the position integrator of (2)).
    """
    dt = check_positive_scalar(dt, "dt")
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    if B.ndim == 1:
        B = B[:, None]
    n, p = A.shape[0], B.shape[1]
    if A.shape != (n, n) or B.shape[0] != n:
        raise ValueError(f"A must be (n, n) and B (n, p); got A {A.shape}, B {B.shape}")
    block = np.zeros((n + p, n + p))
    block[:n, :n] = A
    block[:n, n:] = B
    E = expm(block * dt)
    return E[:n, :n], E[:n, n:]


@dataclass(frozen=True)
class ImpedanceModel:
    """Desired impedance ``M_d x'' + C_d x' = u + f`` (1) in ``m`` Cartesian axes.

    Args:
        mass: ``M_d`` in kg: a scalar (times ``I_m``), a diagonal vector or an SPD matrix.
        damping: ``C_d`` in N s/m, same forms; must be SPD.
        m: number of axes; inferred from a vector or matrix argument, needed for two scalars.
    """

    mass: np.ndarray
    damping: np.ndarray
    m: int = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        m = None if self.m is None else check_count(self.m, "m")
        for arg in (self.mass, self.damping):
            if m is None and np.ndim(arg) > 0:
                m = np.shape(arg)[0]
        M = check_positive_definite(_as_square(self.mass, "mass", m), "mass", m)
        C = check_positive_definite(_as_square(self.damping, "damping", M.shape[0]), "damping")
        if C.shape != M.shape:
            raise ValueError(f"damping must have shape {M.shape} like mass, got {C.shape}")
        M.setflags(write=False)
        C.setflags(write=False)
        object.__setattr__(self, "mass", M)
        object.__setattr__(self, "damping", C)
        object.__setattr__(self, "m", M.shape[0])

    @classmethod
    def paper(cls, m: int = 2) -> ImpedanceModel:
        """Section IV-A: ``M_d = 3e-3 I`` kg, ``C_d = 10 I`` N s/m (``m`` axes, the paper's 2)."""
        m = check_count(m, "m")
        return cls(mass=3e-3 * np.eye(m), damping=10.0 * np.eye(m))

    @property
    def M(self) -> np.ndarray:
        """``M_d`` (kg)."""
        return self.mass

    @property
    def C(self) -> np.ndarray:
        """``C_d`` (N s/m)."""
        return self.damping

    @property
    def is_diagonal(self) -> bool:
        """True when every axis is decoupled (diagonal ``M_d`` and ``C_d``)."""
        off = ~np.eye(self.m, dtype=bool)
        return not (np.any(self.mass[off]) or np.any(self.damping[off]))

    def state_space(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A', B')`` of eq (2) for ``z' = [x; x']``; ``B'_1 = B'_2 = B'``."""
        m = self.m
        Minv = np.linalg.inv(self.mass)
        A = np.zeros((2 * m, 2 * m))
        A[:m, m:] = np.eye(m)
        A[m:, m:] = -Minv @ self.damping
        B = np.zeros((2 * m, m))
        B[m:, :] = Minv
        return A, B

    def augmented(self, F=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(A, B1, B2)`` of eq (3) for ``z = [x; x'; x_d]`` with ``x_d' = F x_d``.

        The paper writes ``x_d' = F(x_d)`` with ``F in R^{m x m}`` (docs/paper_notes.md, item 8);
        here ``F`` is the linear generator matrix, zero (a constant target) by default.
        """
        m = self.m
        F = np.zeros((m, m)) if F is None else np.asarray(F, dtype=float)
        if F.shape != (m, m):
            raise ValueError(f"F must have shape ({m}, {m}), got {F.shape}")
        Ap, Bp = self.state_space()
        A = np.zeros((3 * m, 3 * m))
        A[: 2 * m, : 2 * m] = Ap
        A[2 * m :, 2 * m :] = F
        B = np.vstack([Bp, np.zeros((m, m))])
        return A, B, B.copy()

    def acceleration(self, velocity, u, f) -> np.ndarray:
        """``x'' = M_d^-1 (u + f - C_d x')`` from (1); broadcasts over leading axes."""
        rhs = np.asarray(u) + np.asarray(f) - np.asarray(velocity) @ self.damping.T
        return np.linalg.solve(self.mass, rhs.T).T

    def discretize(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact ZOH ``(Ad, Bd)`` of (2): ``z'[k+1] = Ad z'[k] + Bd (u + f)[k]``."""
        A, B = self.state_space()
        return zoh_discretize(A, B, dt)

    def step(self, position, velocity, u, f, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Advance ``(x, x')`` by ``dt`` with ``u + f`` held constant (exact)."""
        Ad, Bd = self.discretize(dt)
        z = Ad @ np.concatenate([position, velocity]) + Bd @ (np.asarray(u) + np.asarray(f))
        return z[: self.m], z[self.m :]
