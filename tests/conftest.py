"""Session-wide guard: tests write only under pytest's folders, library default folders included.

For the whole session the system temp folder (``tempfile.gettempdir()`` and ``$TMPDIR`` for
subprocesses) is a pytest-managed folder, so nothing a library puts there by default lands in
the real one; at the end the session fails if anything left an ``SB3-<date>`` log folder there
(SB3's ``configure`` creates one per ``learn`` call without a logger of its own). Matplotlib's
config and font cache (by default under ``$HOME``) go to a folder of pytest's as well, set before
collection: test modules import pyplot when they are collected.
"""

from __future__ import annotations

import os
import tempfile

import pytest


@pytest.hookimpl(trylast=True)  # after pytest's tmp_path plugin has made its factory
def pytest_configure(config):
    os.environ["MPLCONFIGDIR"] = str(config._tmp_path_factory.mktemp("matplotlib"))


@pytest.fixture(autouse=True, scope="session")
def _system_temp_folder(tmp_path_factory):
    folder = tmp_path_factory.mktemp("system-temp")
    saved_env, saved_dir = os.environ.get("TMPDIR"), tempfile.tempdir
    os.environ["TMPDIR"] = tempfile.tempdir = str(folder)
    yield folder
    tempfile.tempdir = saved_dir
    if saved_env is None:
        os.environ.pop("TMPDIR", None)
    else:
        os.environ["TMPDIR"] = saved_env
    leaked = sorted(p.name for p in folder.glob("SB3-*"))
    assert not leaked, f"tests left SB3 log folders in the system temp folder: {leaked}"
