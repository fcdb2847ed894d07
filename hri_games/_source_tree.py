"""Importing from a checkout: ``hri_games.envs`` etc. resolve to the top-level folders.

pyproject.toml maps the folders ``envs/``, ``agents/`` and ``benchmarks/`` of the checkout onto
``hri_games.envs``, ``hri_games.agents`` and ``hri_games.benchmarks`` when the package is
installed. From the checkout's root Python imports the source folder ``hri_games/`` itself, which
holds only the core; :func:`install` then adds a finder that applies the same mapping (read from
pyproject.toml, its one home), so ``python -c "import hri_games.envs"`` works there too. For an
installed copy (no pyproject.toml beside the package) it does nothing.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import sys
from pathlib import Path

__all__ = ["folders", "install"]

PACKAGE = "hri_games"


def _package_dirs(root: Path) -> dict[str, Path]:
    """``{"hri_games.envs": <root>/envs, ...}`` from ``[tool.setuptools.package-dir]``."""
    try:
        import tomllib
    except ModuleNotFoundError:  # pragma: no cover - Python 3.10: the tomli backport
        import tomli as tomllib  # type: ignore[no-redef]

    with open(root / "pyproject.toml", "rb") as fh:
        mapping = tomllib.load(fh).get("tool", {}).get("setuptools", {}).get("package-dir", {})
    return {
        name: root / folder
        for name, folder in mapping.items()
        if name.startswith(PACKAGE + ".") and (root / folder / "__init__.py").is_file()
    }


class _SourceTreeFinder(importlib.abc.MetaPathFinder):
    """Finds the mapped subpackages (``hri_games.envs``) in their checkout folders."""

    def __init__(self, folders: dict[str, Path]) -> None:
        self.folders = folders

    def find_spec(self, fullname, path=None, target=None):
        folder = self.folders.get(fullname)
        if folder is None:
            return None
        return importlib.util.spec_from_file_location(
            fullname, folder / "__init__.py", submodule_search_locations=[str(folder)]
        )


def folders(package_file: str) -> list[Path]:
    """The folders of the package's sources: ``hri_games/`` (installed: all of it), and in a
    checkout the mapped top-level folders too."""
    here = Path(package_file).resolve().parent
    root = here.parent
    if not (root / "pyproject.toml").is_file():
        return [here]
    return [here, *_package_dirs(root).values()]


def install(package_file: str) -> bool:
    """Add the finder if ``package_file`` (``hri_games/__init__.py``) lies in a checkout.

    Returns whether it did; idempotent.
    """
    root = Path(package_file).resolve().parent.parent
    if not (root / "pyproject.toml").is_file():
        return False  # an installed copy: setuptools already placed the subpackages
    if any(isinstance(f, _SourceTreeFinder) for f in sys.meta_path):
        return True
    folders = _package_dirs(root)
    if not folders:
        return False
    sys.meta_path.insert(0, _SourceTreeFinder(folders))
    return True
