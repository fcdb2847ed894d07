"""The package's compiled functions are cached under one stamp of all its sources
(hri_games/_numba_cache.py): numba alone keys a cached function by its own file, so a caller
kept its old copy of a changed callee from another module."""

import os
import subprocess
import sys

import pytest

from hri_games import _numba_cache

CALLEE = "from numba import njit\n\n\n@njit(cache=True)\ndef value():\n    return 1\n"
CALLER = (
    "from numba import njit\n\nfrom pkg.callee import value\n\n\n"
    "@njit(cache=True)\ndef call():\n    return value()\n"
)


def _call(root, stamped: bool) -> str:
    """``pkg.caller.call()`` in a fresh process, its cache in the package's ``__pycache__``."""
    code = (
        f"import sys; sys.path.insert(0, {str(root)!r})\n"
        "from pathlib import Path\n"
        "from hri_games import _numba_cache\n"
        + (f"_numba_cache.install([Path({str(root / 'pkg')!r})])\n" if stamped else "")
        + "from pkg.caller import call\nprint(call())\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}  # under tmp_path
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                          cwd=root, timeout=300, check=False)  # fmt: skip  # (the install's)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


@pytest.mark.parametrize(("stamped", "after"), [(False, "1"), (True, "2")])
def test_a_changed_callee_recompiles_its_cached_caller_when_stamped(tmp_path, stamped, after):
    """Unstamped, numba's cache keeps the caller's compiled copy of the old callee (the control:
    this set-up shows the problem); stamped with the folder's sources, the caller recompiles."""
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "callee.py").write_text(CALLEE)
    (pkg / "caller.py").write_text(CALLER)
    assert _call(tmp_path, stamped) == "1"
    assert any(pkg.joinpath("__pycache__").glob("caller.call-*.nbi"))  # cached in the tree
    (pkg / "callee.py").write_text(CALLEE.replace("return 1", "return 2"))
    assert _call(tmp_path, stamped) == after


def test_source_stamp_follows_every_source_file_and_nothing_else(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "sub" / "b.py").write_text("y = 2\n")
    first = _numba_cache.source_stamp([tmp_path])
    (tmp_path / "__pycache__").mkdir()
    (tmp_path / "__pycache__" / "c.py").write_text("z = 3\n")
    (tmp_path / "notes.txt").write_text("not a source\n")
    assert _numba_cache.source_stamp([tmp_path]) == first
    (tmp_path / "sub" / "b.py").write_text("y = 3\n")
    assert _numba_cache.source_stamp([tmp_path]) != first


def test_the_package_functions_carry_the_package_stamp():
    """The one-call steps (callers of other modules' compiled functions) are stamped; files
    outside the package are not (numba's own locators take them: the control case above)."""
    from hri_games.envs import stages
    from hri_games.envs.kuka_step import kuka_step

    stamps = {stamp for _, stamp in _numba_cache._STAMPED}
    for function in (kuka_step, stages.point_step):
        locator = function._cache._impl.locator
        assert isinstance(locator, _numba_cache._PackageStamped)
        assert locator.get_source_stamp() in stamps
    assert _numba_cache._stamp_of(__file__) is None  # this test file is no part of it
