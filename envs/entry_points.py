"""Compiled numba functions called through their entry points, for arguments of fixed types.

A numba function resolves the types of its arguments on every call (per argument, more for a
record array, and most for a tuple of arrays). For the one-env step, whose compiled stages take
a dozen arguments, that was the largest single cost of the call: through its entry point the
call keeps only the unboxing (`docs/performance.md` has the figures).

The entry point is what the dispatcher itself calls once it has the types
(``Dispatcher.compile(types)``). It unboxes its arguments as those types say, unchecked, so a
caller keeps one only where the types cannot change: its own arrays, fresh ones made the same
way every call, inputs it has checked, and it takes a new one whenever something that fixes the
types changes (a reference window, a backend's trace). Entry points do not pickle: an object
holding one drops it from its pickled state and takes it again.
"""

from __future__ import annotations

from typing import Any

import numba

__all__ = ["entry_point"]


def entry_point(function, args: tuple) -> Any:
    """The compiled entry point of the numba ``function`` for the types of ``args`` (compiled,
    or loaded from numba's cache, if need be). The data model of an array does not depend on
    its writeable or aligned flags: arrays that differ only in those may be passed."""
    return function.compile(tuple(numba.typeof(a) for a in args))
