"""Checks at the API edge: shapes, finiteness, symmetry and definiteness.

Every error names the argument and says what was expected and what was found, so that a wrong
call fails where it is made, not deep inside a Riccati solver.
"""

from __future__ import annotations

import numpy as np

from hri_games.errors import NonFiniteError

__all__ = [
    "as_matrix",
    "as_vector",
    "check_positive_definite",
    "check_positive_scalar",
    "check_positive_semidefinite",
    "check_square",
    "check_symmetric",
]

SYMMETRY_RTOL = 1e-9


def as_vector(value, name: str, size: int | None = None) -> np.ndarray:
    """Return ``value`` as a finite 1-D float array, optionally of length ``size``."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a 1-D array, got shape {arr.shape}")
    if size is not None and arr.shape[0] != size:
        raise ValueError(f"{name} must have shape ({size},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise NonFiniteError(f"{name} must be finite, got {arr}")
    return arr


def per_axis(value, name: str, m: int, *, low: float = 0.0, high: float = np.inf) -> np.ndarray:
    """A per-axis parameter: a scalar (every axis) or ``(m,)``, as a fresh finite ``(m,)`` float
    array within ``[low, high]``."""
    arr = np.asarray(value, dtype=float)
    arr = as_vector(np.full(m, float(arr)) if arr.ndim == 0 else arr, name, m)
    if np.any(arr < low) or np.any(arr > high):
        raise ValueError(f"{name} must lie in [{low}, {high}] on every axis, got {value!r}")
    return arr.copy()


def as_matrix(value, name: str, shape: tuple[int | None, int | None] | None = None) -> np.ndarray:
    """Return ``value`` as a finite 2-D float array; ``None`` entries of ``shape`` are free."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    if arr.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array, got shape {arr.shape}")
    if shape is not None:
        for axis, (want, got) in enumerate(zip(shape, arr.shape, strict=True)):
            if want is not None and want != got:
                expected = tuple("*" if s is None else s for s in shape)
                raise ValueError(
                    f"{name} must have shape {expected}, got {arr.shape} (axis {axis})"
                )
    if not np.all(np.isfinite(arr)):
        raise NonFiniteError(f"{name} must be finite (no NaN or inf)")
    return arr


def check_square(value, name: str, size: int | None = None) -> np.ndarray:
    """A finite square matrix, optionally ``size`` x ``size``."""
    arr = as_matrix(value, name)
    if arr.shape[0] != arr.shape[1]:
        raise ValueError(f"{name} must be square, got shape {arr.shape}")
    if size is not None and arr.shape[0] != size:
        raise ValueError(f"{name} must have shape ({size}, {size}), got {arr.shape}")
    return arr


def check_symmetric(value, name: str, size: int | None = None) -> np.ndarray:
    """A finite symmetric matrix (relative tolerance ``SYMMETRY_RTOL``)."""
    arr = check_square(value, name, size)
    asym = np.max(np.abs(arr - arr.T), initial=0.0)
    scale = max(1.0, np.max(np.abs(arr), initial=0.0))
    if asym > SYMMETRY_RTOL * scale:
        raise ValueError(f"{name} must be symmetric, max |{name} - {name}'| = {asym:.3g}")
    return 0.5 * (arr + arr.T)


def check_positive_semidefinite(value, name: str, size: int | None = None) -> np.ndarray:
    """A symmetric matrix with no eigenvalue below ``-1e-12 * scale``."""
    arr = check_symmetric(value, name, size)
    lo = np.linalg.eigvalsh(arr).min() if arr.size else 0.0
    if lo < -1e-12 * max(1.0, np.max(np.abs(arr), initial=0.0)):
        raise ValueError(f"{name} must be positive semidefinite, smallest eigenvalue {lo:.3g}")
    return arr


def check_positive_definite(value, name: str, size: int | None = None) -> np.ndarray:
    """A symmetric matrix whose smallest eigenvalue is positive."""
    arr = check_symmetric(value, name, size)
    lo = np.linalg.eigvalsh(arr).min()
    if not lo > 0.0:
        raise ValueError(f"{name} must be positive definite, smallest eigenvalue {lo:.3g}")
    return arr


def check_positive_scalar(value, name: str) -> float:
    """A finite number > 0 (time steps, learning rates, widths)."""
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number, got {value!r}") from None
    if not np.isfinite(out) or out <= 0.0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return out
