"""The CoAssembly env on the kuka backend: physics clients do not leak across create/close."""

import pybullet
import pytest

from hri_games.envs import coassembly_v1

pytestmark = pytest.mark.kuka


def _free_client_id() -> int:
    """The id PyBullet hands to the next connection (the lowest free one)."""
    client = pybullet.connect(pybullet.DIRECT)
    pybullet.disconnect(client)
    return client


def test_create_close_cycles_leak_no_physics_client():
    """30 cycles here (cheap); the perf suite runs the 1000 of DESIGN.md."""
    before = _free_client_id()
    ids = set()
    for _ in range(30):
        env = coassembly_v1.parallel_env(backend="kuka")
        ids.add(env._sim.backend.backend.sim.client_id)
        env.close()
        env.close()  # twice is harmless
    assert _free_client_id() == before
    assert all(not pybullet.getConnectionInfo(i)["isConnected"] for i in ids)
