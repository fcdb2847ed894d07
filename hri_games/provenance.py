"""Where a result came from: library versions and the git commit of the source it was built from.

One encoding of "not known": the string :data:`UNKNOWN` (a record's ``git_commit`` or a package's
version), never None, so benchmark records and checkpoint configs read the same way.

The commit is looked up in the source tree of the package: the checkout itself (editable install
or import from the checkout), or, for an installed copy, the local folder pip built it from (its
PEP 610 ``direct_url.json``); a wheel from an index has no source tree, so its commit is
:data:`UNKNOWN`. ``+dirty`` marks a tree with uncommitted changes to tracked files.
"""

from __future__ import annotations

import json
import platform
import subprocess
from functools import cache
from importlib import metadata
from pathlib import Path
from urllib.parse import unquote, urlparse

__all__ = ["PACKAGES", "UNKNOWN", "git_commit", "package_versions", "provenance", "source_tree"]

UNKNOWN = "unknown"
DISTRIBUTION = "hri-games"
# The packages results depend on (their versions go with every record and checkpoint).
PACKAGES = (
    DISTRIBUTION,
    "numpy",
    "scipy",
    "gymnasium",
    "pettingzoo",
    "pybullet",
    "stable-baselines3",
    "torch",
)


def source_tree() -> Path | None:
    """The folder holding ``pyproject.toml`` the package comes from, or None if not known."""
    root = Path(__file__).resolve().parents[1]
    if (root / "pyproject.toml").is_file():  # imported from the checkout (or editable)
        return root
    try:
        direct_url = metadata.distribution(DISTRIBUTION).read_text("direct_url.json")
    except metadata.PackageNotFoundError:
        return None
    if not direct_url:
        return None
    url = urlparse(json.loads(direct_url).get("url", ""))
    if url.scheme != "file":
        return None
    folder = Path(unquote(url.path))
    return folder if (folder / "pyproject.toml").is_file() else None


def _git(root: Path, *args: str) -> str:
    return subprocess.run(
        ["git", "-C", str(root), *args], capture_output=True, text=True, timeout=10, check=True
    ).stdout.strip()


@cache
def git_commit() -> str:
    """HEAD of :func:`source_tree` (``+dirty`` if tracked files changed), else :data:`UNKNOWN`."""
    root = source_tree()
    if root is None:
        return UNKNOWN
    try:
        head = _git(root, "rev-parse", "HEAD")
        dirty = _git(root, "status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return UNKNOWN
    if not head:
        return UNKNOWN
    return f"{head}+dirty" if dirty else head


@cache
def package_versions() -> dict[str, str]:
    """Python and the installed version of each of :data:`PACKAGES` (:data:`UNKNOWN` if absent)."""
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = UNKNOWN
    return out


def provenance() -> dict:
    """``{"git_commit": ..., "versions": {...}}`` (fresh dicts, safe to modify)."""
    return {"git_commit": git_commit(), "versions": dict(package_versions())}
