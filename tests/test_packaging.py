"""The wheel a user installs holds every subpackage and asset, and the tests run on it."""

import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

import hri_games

ROOT = Path(__file__).resolve().parents[1]
SOURCE_DIRS = {"hri_games": "hri_games", "envs": "hri_games/envs", "agents": "hri_games/agents",
               "benchmarks": "hri_games/benchmarks"}  # fmt: skip
ASSET_SUFFIXES = {".typed", ".toml", ".zip", ".json"}


def _tracked_files() -> list[str]:
    out = subprocess.run(
        ["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout
    return out.split()


def _expected_members(files: list[str]) -> set[str]:
    """Where each tracked module or asset of the four source folders lands in the wheel."""
    expected = set()
    for path in files:
        top, _, rest = path.partition("/")
        if top in SOURCE_DIRS and (path.endswith(".py") or Path(path).suffix in ASSET_SUFFIXES):
            expected.add(f"{SOURCE_DIRS[top]}/{rest}")
    return expected


@pytest.mark.slow
def test_wheel_contains_every_subpackage_and_asset(tmp_path):
    if not (ROOT / ".git").exists():
        pytest.fail("the packaging test needs the git checkout to know the tracked files")
    files = _tracked_files()
    clean = tmp_path / "src"
    for path in files:  # a clean tree: only what git tracks
        dest = clean / path
        dest.parent.mkdir(parents=True, exist_ok=True)
        dest.write_bytes((ROOT / path).read_bytes())
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         "-w", str(tmp_path / "dist"), str(clean)],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    # setuptools >= 77 warns about a TOML-table license (pyproject: an SPDX string instead)
    assert "project.license" not in build.stdout + build.stderr, build.stderr
    (wheel,) = (tmp_path / "dist").glob("hri_games-*.whl")
    members = set(zipfile.ZipFile(wheel).namelist())
    missing = sorted(_expected_members(files) - members)
    assert not missing, f"missing from the wheel: {missing}"
    assert not any(name.startswith(("tests/", "envs/", "agents/")) for name in members)
    (metadata_file,) = [n for n in members if n.endswith(".dist-info/METADATA")]
    assert "License-Expression: MIT" in zipfile.ZipFile(wheel).read(metadata_file).decode()


def test_tests_run_against_the_installed_package():
    """`make test` installs the package as a user would; the tests must import that copy."""
    if os.environ.get("HRI_GAMES_TEST_INSTALLED") != "1":
        pytest.skip("set by `make test`: only then is a non-editable install expected")
    site = Path(sysconfig.get_paths()["purelib"]).resolve()
    assert Path(hri_games.__file__).resolve().is_relative_to(site), hri_games.__file__
