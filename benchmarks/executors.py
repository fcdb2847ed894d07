"""Executors: how the runner's cells are spread over processes or machines.

The runner only needs :class:`Executor`: ``map_unordered(fn, items)`` applies a picklable
top-level ``fn`` to every item and yields the results as they finish, in any order. Each
result carries its cell's id, so order does not matter, and the runner saves every result as
soon as it arrives: an executor that stops half-way loses only the cells in flight. A
distributed executor implements the same one method: :mod:`hri_games.benchmarks.ray_executor`
runs the cells as Ray tasks (``make_executor(..., kind="ray")``).
"""

from __future__ import annotations

import importlib
import multiprocessing
import multiprocessing.connection
import os
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Protocol, TypeVar, runtime_checkable

from hri_games._ray import THREAD_VARS  # (the module imports Ray only when asked to)
from hri_games._validation import check_count

__all__ = ["EXECUTORS", "Executor", "ExecutorError", "ProcessExecutor", "SerialExecutor",
           "make_executor"]  # fmt: skip

EXECUTORS = ("process", "ray")

T = TypeVar("T")
R = TypeVar("R")


class ExecutorError(RuntimeError):
    """An executor cannot start: a missing optional dependency, a cluster that does not answer."""


@runtime_checkable
class Executor(Protocol):
    """Anything that can apply ``fn`` to ``items`` and yield results as they complete."""

    def map_unordered(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[R]: ...


class SerialExecutor:
    """In this process, one item after the other (debuggable; what the tests use)."""

    workers = 1

    def map_unordered(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[R]:
        for item in items:
            yield fn(item)


class ProcessExecutor:
    """A :class:`concurrent.futures.ProcessPoolExecutor` of ``workers`` processes.

    Workers start with ``spawn``: no state of this process (threads of torch or PyBullet) leaks
    into them, and they import the package from this process's ``sys.path``. ``preload``
    modules are imported by each worker when it starts (it then serves many cells). At most
    ``2 * workers`` items are in flight, so stopping the iteration (Ctrl-C) cancels the rest
    quickly.

    Workers get one BLAS/OpenMP thread each unless the caller's environment says otherwise
    (``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS``, ``MKL_NUM_THREADS`` are set if unset): the
    episodes' small matrices gain nothing from threads, and ``workers`` processes each running
    one thread per core oversubscribe the machine (measured: about 1.5x slower per step).

    A worker ends when its parent does, however the parent died (kill -9 included): each worker
    watches its parent's process sentinel from a daemon thread (:func:`watch_parent`). With the
    workers gone, multiprocessing's resource tracker ends too (its pipe closes).
    """

    def __init__(self, workers: int, preload: Sequence[str] = ()) -> None:
        self.workers = check_count(workers, "workers")
        for var in THREAD_VARS:  # read by the workers' numpy / torch when they start
            os.environ.setdefault(var, "1")
        self.context = multiprocessing.get_context("spawn")
        self.preload = tuple(preload)

    def map_unordered(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[R]:
        pending = iter(items)
        pool = ProcessPoolExecutor(
            max_workers=self.workers,
            mp_context=self.context,
            initializer=_import_all,
            initargs=(self.preload,),
        )
        running: set[Future] = set()
        try:
            for item in pending:
                running.add(pool.submit(fn, item))
                if len(running) >= 2 * self.workers:
                    break
            while running:
                done, running = wait(running, return_when=FIRST_COMPLETED)
                for future in done:
                    yield future.result()
                    nxt = next(pending, None)
                    if nxt is not None:
                        running.add(pool.submit(fn, nxt))
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


def make_executor(
    workers: int,
    preload: Sequence[str] = (),
    *,
    kind: str = "process",
    address: str | None = None,
    temp_dir: str | None = None,
) -> Executor:
    """``kind="process"``: serial for ``workers == 1``, else a process pool; ``kind="ray"``: a
    :class:`~hri_games.benchmarks.ray_executor.RayExecutor` (local, or the cluster at
    ``address``)."""
    if kind not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}, got {kind!r}")
    if kind == "ray":
        from hri_games.benchmarks.ray_executor import RayExecutor

        return RayExecutor(workers, address=address, preload=preload, temp_dir=temp_dir)
    if address is not None:
        raise ValueError(f"address {address!r} needs the ray executor (kind='ray')")
    return SerialExecutor() if workers == 1 else ProcessExecutor(workers, preload)


def watch_parent() -> threading.Thread | None:
    """In a child process: a daemon thread that ends this process (``os._exit``) as soon as the
    parent process dies. None in a process without a multiprocessing parent."""
    parent = multiprocessing.parent_process()
    if parent is None:
        return None
    sentinel = parent.sentinel

    def _watch() -> None:
        multiprocessing.connection.wait([sentinel])  # readable once the parent is gone
        os._exit(1)

    thread = threading.Thread(target=_watch, name="parent-death-watch", daemon=True)
    thread.start()
    return thread


def _import_all(modules: Sequence[str]) -> None:
    """Worker initializer: watch the parent (see :func:`watch_parent`), then import the
    ``preload`` modules once per worker."""
    watch_parent()
    for name in modules:
        importlib.import_module(name)
