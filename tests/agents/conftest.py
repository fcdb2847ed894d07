"""Shared fixtures of the agent tests."""

import pytest


@pytest.fixture
def one_torch_thread():
    """Torch on one thread for the test (small networks are slower threaded on 2 cores), then
    the caller's setting back."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
