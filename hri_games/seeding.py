"""Seeds drawn where the caller gave none (no fixed default seeds; the caller records the seed),
and how a seeded generator is handed to SciPy's bootstrap."""

from __future__ import annotations

import functools
import inspect

import numpy as np

__all__ = ["bootstrap_rng_kwargs", "fresh_seed"]


def fresh_seed(bound: int) -> int:
    """A seed in ``[0, bound)`` from fresh OS entropy (``numpy.random.SeedSequence``)."""
    entropy = np.random.SeedSequence().entropy
    assert isinstance(entropy, int)  # a SeedSequence made without entropy draws an int
    return entropy % bound


@functools.cache
def _bootstrap_rng_keyword() -> str:
    from scipy import stats  # here, not at import: the core does not need scipy.stats otherwise

    return "rng" if "rng" in inspect.signature(stats.bootstrap).parameters else "random_state"


def bootstrap_rng_kwargs(rng: np.random.Generator) -> dict[str, np.random.Generator]:
    """``scipy.stats.bootstrap``'s keyword argument for the generator ``rng``: ``{"rng": rng}``
    on the SciPy versions that name it so (they deprecate ``random_state``), else
    ``{"random_state": rng}`` (the same draws either way)."""
    return {_bootstrap_rng_keyword(): rng}
