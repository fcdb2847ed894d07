"""Seeds drawn where the caller gave none (no fixed default seeds; the caller records the seed)."""

from __future__ import annotations

import numpy as np

__all__ = ["fresh_seed"]


def fresh_seed(bound: int) -> int:
    """A seed in ``[0, bound)`` from fresh OS entropy (``numpy.random.SeedSequence``)."""
    entropy = np.random.SeedSequence().entropy
    assert isinstance(entropy, int)  # a SeedSequence made without entropy draws an int
    return entropy % bound
