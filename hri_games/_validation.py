"""Checks at the API edge: shapes, finiteness, symmetry and definiteness.

Every error names the argument and says what was expected and what was found, so that a wrong
call fails where it is made, not deep inside a Riccati solver.
"""

from __future__ import annotations

import numpy as np

from hri_games.errors import NonFiniteError

__all__ = [
    "WrongTypeError",
    "as_matrix",
    "as_numbers",
    "as_vector",
    "check_bool",
    "check_count",
    "check_number",
    "check_positive_definite",
    "check_positive_scalar",
    "check_positive_semidefinite",
    "check_seed",
    "check_square",
    "check_symmetric",
    "per_axis",
]

SYMMETRY_RTOL = 1e-9


class WrongTypeError(TypeError, ValueError):
    """A bool, a string or another non-number where a number is meant. A TypeError, and a
    ValueError too, so that callers that catch either for bad arguments still catch it."""


def as_numbers(value, name: str) -> np.ndarray:
    """``value`` (a number or an array of any shape) as a float array; booleans and strings
    are refused (strict types: ``"300"`` or ``True`` where a number is meant is a mistake)."""
    if isinstance(value, str | bytes | bool | np.bool_):
        raise WrongTypeError(f"{name} must be a number or an array of numbers, got {value!r}")
    raw = value if isinstance(value, np.ndarray) else np.asarray(value)
    if raw.dtype.kind not in "iuf":
        raise WrongTypeError(
            f"{name} must be a number or an array of numbers, got {value!r} (dtype {raw.dtype})"
        )
    return np.asarray(raw, dtype=float)


def check_number(
    value,
    name: str,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    unit: str = "",
) -> float:
    """A finite real number (not a bool, not a string) in ``[low, high]`` (``(low, high]`` if
    ``low_open``), as a float; errors name ``name``, the bounds and the value found."""
    if isinstance(value, bool | np.bool_) or not isinstance(
        value, int | float | np.integer | np.floating
    ):
        raise WrongTypeError(f"{name} must be a number, got {value!r} ({type(value).__name__})")
    try:
        out = float(value)
    except OverflowError:  # an int beyond float's range: as infinite as inf
        out = np.inf
    unit = f" {unit}" if unit else ""
    if not np.isfinite(out):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if low is not None and (out < low or (low_open and out == low)):
        relation = ">" if low_open else ">="
        raise ValueError(f"{name} must be a finite number {relation} {low}{unit}, got {value!r}")
    if high is not None and out > high:
        raise ValueError(f"{name} must be a finite number <= {high}{unit}, got {value!r}")
    return out


def check_bool(value, name: str) -> bool:
    """``value`` if it is a bool (``"no"`` is not False: it is refused)."""
    if not isinstance(value, bool | np.bool_):
        raise WrongTypeError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def check_seed(seed, name: str = "seed", *, sequence: bool = True, none: bool = True):
    """A seed: a non-negative int (not a bool), None if ``none`` (no seed: fresh entropy) and,
    if ``sequence``, a ``SeedSequence``; returned as given (an int as an int)."""
    if (none and seed is None) or (sequence and isinstance(seed, np.random.SeedSequence)):
        return seed
    if isinstance(seed, bool | np.bool_) or not isinstance(seed, int | np.integer):
        kinds = ["an int", *(["a SeedSequence"] if sequence else []), *(["None"] if none else [])]
        kind = kinds[0] if len(kinds) == 1 else f"{', '.join(kinds[:-1])} or {kinds[-1]}"
        raise WrongTypeError(f"{name} must be {kind}, got {seed!r}")
    if seed < 0:
        raise ValueError(f"{name} must be a non-negative integer, got {seed!r}")
    return int(seed)


def as_vector(value, name: str, size: int | None = None) -> np.ndarray:
    """Return ``value`` as a finite 1-D float array, optionally of length ``size``."""
    arr = as_numbers(value, name)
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
    array within ``[low, high]``; strict types (``"300"`` or ``True`` is refused)."""
    arr = as_numbers(value, name)
    arr = as_vector(np.full(m, float(arr)) if arr.ndim == 0 else arr, name, m)
    if np.any(arr < low) or np.any(arr > high):
        raise ValueError(f"{name} must lie in [{low}, {high}] on every axis, got {value!r}")
    return arr.copy()


def as_matrix(value, name: str, shape: tuple[int | None, int | None] | None = None) -> np.ndarray:
    """Return ``value`` as a finite 2-D float array; ``None`` entries of ``shape`` are free."""
    arr = as_numbers(value, name)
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


def check_options(options, name: str = "options") -> dict | None:
    """A reset's ``options``: a dict or None (TypeError naming ``name`` otherwise)."""
    if options is not None and not isinstance(options, dict):
        raise TypeError(f"{name} must be a dict or None, got {options!r}")
    return options


def check_count(value, name: str, *, low: int = 1) -> int:
    """A whole number ``>= low`` (an int, a numpy integer or a whole float: ``4.0`` is 4), as an
    int; bools, strings, None and fractions refused with an error that names ``name``."""
    if isinstance(value, bool | np.bool_):
        whole = False
    elif isinstance(value, int | np.integer):
        whole = True  # (float() of a huge int would overflow)
    else:
        whole = isinstance(value, float | np.floating) and float(value).is_integer()
    if not (whole and value >= low):
        kind = "a positive integer" if low == 1 else f"an integer >= {low}"
        raise ValueError(f"{name} must be {kind}, got {value!r}")
    return int(value)


def check_positive_scalar(value, name: str) -> float:
    """A finite number > 0 (time steps, learning rates, widths); bools and strings refused."""
    if isinstance(value, str | bytes | bool | np.bool_):
        raise ValueError(f"{name} must be a positive number, got {value!r}")
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number, got {value!r}") from None
    except OverflowError:  # an int beyond float's range
        out = np.inf
    if not np.isfinite(out) or out <= 0.0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return out
