"""Fixtures: an env that fails mid-episode, to test how the runner records a failed cell."""

from __future__ import annotations

import pytest

from hri_games.errors import NonFiniteError


class _Exploding:
    """Delegates to the real CoAssembly ParallelEnv, raises once simulated time passes 0.5 s."""

    error = NonFiniteError("simulated: human got a non-finite observation")

    def __init__(self, **kwargs):
        from hri_games.envs import coassembly_v1

        self.env = coassembly_v1.parallel_env(**kwargs)

    def __getattr__(self, name):
        return getattr(self.env, name)

    def step(self, actions):
        out = self.env.step(actions)
        if out[4]["robot"]["t"] > 0.5:
            raise self.error
        return out


class _Buggy(_Exploding):
    """The same, failing with an error that is not a divergence (a bug)."""

    error = KeyError("simulated bug")


@pytest.fixture
def exploding_env():
    """An env factory for the runner (in-process executors only)."""
    return _Exploding


@pytest.fixture
def buggy_env():
    """An env factory whose episode fails with an unexpected exception."""
    return _Buggy
