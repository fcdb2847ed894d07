"""Fixtures: an env that fails mid-episode, to test how the runner records a failed cell."""

from __future__ import annotations

import pytest


class _Exploding:
    """Delegates to the real CoAssembly ParallelEnv, raises once simulated time passes 0.5 s."""

    def __init__(self, **kwargs):
        from hri_games.envs import coassembly_v1

        self.env = coassembly_v1.parallel_env(**kwargs)

    def __getattr__(self, name):
        return getattr(self.env, name)

    def step(self, actions):
        out = self.env.step(actions)
        if out[4]["robot"]["t"] > 0.5:
            raise ValueError("simulated: human got a non-finite observation")
        return out


@pytest.fixture
def exploding_env():
    """An env factory for the runner (in-process executors only)."""
    return _Exploding
