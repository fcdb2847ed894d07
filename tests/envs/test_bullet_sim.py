"""The PyBullet wrapper as a user sees it: no C-level chatter, one GUI per process said plainly.

PyBullet prints from C (its build-time banner on stderr at import, ``argv[0]=`` on stdout at
each connect), so the checks read the file descriptors (``capfd``, a fresh subprocess), not
``sys.stdout``. The one-GUI rule is tested headless with a stand-in ``BulletClient`` that
records the connection modes asked for and connects ``DIRECT`` instead of opening a window.
"""

from __future__ import annotations

import os
import subprocess
import sys
import types

import pybullet
import pytest
from pybullet_utils import bullet_client

from hri_games.envs.backends import bullet
from hri_games.envs.backends.bullet import BulletSim, gui_owner

pytestmark = pytest.mark.kuka


def test_import_and_connect_print_nothing_in_a_fresh_process(tmp_path):
    code = (
        "import os\n"
        "os.write(1, b'before|'); os.write(2, b'before|')\n"
        "from hri_games.envs.backends.bullet import BulletSim\n"
        "sims = [BulletSim(1e-3) for _ in range(2)]\n"
        "for sim in sims: sim.close()\n"
        "os.write(1, b'after'); os.write(2, b'after')\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, cwd=tmp_path, timeout=120, check=True
    )
    assert (out.stdout, out.stderr) == (b"before|after", b"before|after")


def test_connect_in_process_prints_nothing_and_keeps_the_callers_output(capfd):
    # A bare BulletClient writes "argv[0]=" at connect: the reference the wrapper holds back.
    bullet_client.BulletClient(connection_mode=pybullet.DIRECT).disconnect()
    bullet._flush_c_stdio()  # C's stdout is block-buffered into capfd's file
    assert "argv[0]" in "".join(capfd.readouterr())
    print("mine, before", flush=True)
    sim = BulletSim(1e-3)
    sim.close()
    print("mine, after", flush=True)
    out, err = capfd.readouterr()
    assert (out, err) == ("mine, before\nmine, after\n", "")


def test_a_failed_connect_shows_what_pybullet_said(monkeypatch, capfd):
    def failing_client(connection_mode):
        os.write(2, b"cannot connect to X server\n")
        raise pybullet.error("cannot connect")

    fake = types.SimpleNamespace(BulletClient=failing_client)
    monkeypatch.setattr(bullet, "_import_pybullet", lambda: (pybullet, _data(), fake))
    with pytest.raises(pybullet.error, match="cannot connect"):
        BulletSim(1e-3)
    assert "cannot connect to X server" in capfd.readouterr().err
    assert gui_owner() is None


def _data():
    import pybullet_data

    return pybullet_data


@pytest.fixture
def fake_gui(monkeypatch):
    """BulletClient that records modes and connects DIRECT when asked for the GUI."""
    modes: list[int] = []

    def client(connection_mode):
        modes.append(connection_mode)
        return bullet_client.BulletClient(connection_mode=pybullet.DIRECT)

    fake = types.SimpleNamespace(BulletClient=client)
    monkeypatch.setattr(bullet, "_import_pybullet", lambda: (pybullet, _data(), fake))
    return modes


def test_a_second_gui_is_refused_before_connecting_and_allowed_after_close(fake_gui):
    first = BulletSim(1e-3, render_gui=True)
    try:
        assert gui_owner() is first
        headless = BulletSim(1e-3)  # DIRECT clients are not limited
        headless.close()
        with pytest.raises(RuntimeError, match=r"only one GUI.*close that env.*rgb_array"):
            BulletSim(1e-3, render_gui=True)
        assert fake_gui == [pybullet.GUI, pybullet.DIRECT]  # the refused one never connected
    finally:
        first.close()
    assert gui_owner() is None
    again = BulletSim(1e-3, render_gui=True)
    assert gui_owner() is again
    again.close()
    assert fake_gui == [pybullet.GUI, pybullet.DIRECT, pybullet.GUI]


def test_a_dropped_gui_simulator_frees_the_gui(fake_gui):
    sim = BulletSim(1e-3, render_gui=True)
    del sim  # __del__ closes it
    assert gui_owner() is None
    BulletSim(1e-3, render_gui=True).close()


def test_a_second_human_mode_kuka_env_names_the_cause_and_the_fix(fake_gui, monkeypatch):
    from hri_games.envs import coassembly_v1

    monkeypatch.setenv("DISPLAY", ":0")  # past the display check; the GUI itself is faked
    monkeypatch.setattr("sys.platform", "linux")
    first = coassembly_v1.parallel_env(backend="kuka", render_mode="human", control_dt=0.01)
    try:
        with pytest.raises(RuntimeError, match=r"render_mode='human'.*only one GUI.*rgb_array"):
            coassembly_v1.parallel_env(backend="kuka", render_mode="human", control_dt=0.01)
        coassembly_v1.parallel_env(backend="kuka", render_mode="rgb_array").close()
    finally:
        first.close()
    coassembly_v1.parallel_env(backend="kuka", render_mode="human", control_dt=0.01).close()
    assert fake_gui.count(pybullet.GUI) == 2
