"""numba's on-disk cache of the package's compiled functions, stamped with all of its source.

numba keys a cached function by its own source file (a hash of that file, or its time stamp in
older releases) and its own bytecode. A compiled function that calls compiled functions of other
modules (the one-call steps call the stages, the control law, the C API loop) has their machine
code compiled into its own, so an edit of a callee's module alone, or an upgrade that changes
only the callee's file, leaves the caller's cache valid: the caller runs the callee's old code
(with the C API loop, old function addresses: a crash). numba does not track these dependencies.

:func:`install` stamps every cached function of the package with one hash of all the package's
Python sources instead (numba's cache locators with :meth:`get_source_stamp` replaced, for files
in the package's folders only): any change to any of them recompiles all of them once, at their
first use. Functions of other packages keep numba's own locators. It runs when ``hri_games`` is
imported, before any of its modules defines a compiled function.

The locator classes are numba's extension point for where and how a function is cached
(``CacheImpl._locator_classes``, ``_CacheImpl`` before numba 0.62); a numba without them fails
at import, with the fix in the message.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from pathlib import Path

__all__ = ["install", "source_stamp"]

# (folder, stamp): the folders whose functions are stamped, most recently installed first
_STAMPED: list[tuple[Path, str]] = []


def source_stamp(folders: Iterable[Path]) -> str:
    """A SHA-256 of every ``.py`` file under ``folders`` (their paths relative to their folder
    and their bytes, in a fixed order)."""
    digest = hashlib.sha256()
    for folder in folders:
        for path in sorted(Path(folder).rglob("*.py")):
            if "__pycache__" in path.parts:
                continue
            digest.update(path.relative_to(folder).as_posix().encode() + b"\0")
            digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()


def _stamp_of(py_file: str) -> str | None:
    path = Path(py_file).resolve()
    for folder, stamp in _STAMPED:
        if path.is_relative_to(folder):
            return stamp
    return None


class _PackageStamped:
    """Mixin over one of numba's source-file locators: only functions in the stamped folders,
    whose source stamp is their folders' :func:`source_stamp`."""

    @classmethod
    def from_function(cls, py_func, py_file):
        if _stamp_of(py_file) is None:
            return None  # numba's own locators take it
        return super().from_function(py_func, py_file)

    def get_source_stamp(self):
        return _stamp_of(self._py_file)


def install(folders: Iterable[Path]) -> str:
    """Stamp the cached functions defined in files under ``folders`` with their
    :func:`source_stamp` (module docstring); returns it. Idempotent; the functions defined
    before the call keep the stamps they have."""
    from numba.core import caching

    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)
    mixin = getattr(caching, "_SourceFileBackedLocatorMixin", None)
    if impl is None or mixin is None or not hasattr(impl, "_locator_classes"):
        raise ImportError(
            "this numba release has no cache locator classes (numba.core.caching.CacheImpl."
            "_locator_classes): install a numba the package supports (pyproject.toml)"
        )
    resolved = [Path(f).resolve() for f in folders]
    stamp = source_stamp(resolved)
    _STAMPED[:] = [(folder, stamp) for folder in resolved] + [
        entry for entry in _STAMPED if entry[0] not in resolved
    ]
    classes = impl._locator_classes
    if not any(issubclass(c, _PackageStamped) for c in classes):
        ours = [type(f"PackageStamped{c.__name__.lstrip('_')}", (_PackageStamped, c), {})
                for c in classes if issubclass(c, mixin)]  # fmt: skip
        classes[:0] = ours  # tried first, in numba's order; they decline other files
    return stamp
