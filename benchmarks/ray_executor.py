"""The Ray executor: the runner's cells as Ray tasks, on a local Ray or on an existing cluster.

``RayExecutor(workers)`` starts a private local Ray when it is first used (loopback only, no
dashboard, a small object store, ``num_cpus = workers``) and shuts it down when the run ends;
``RayExecutor(address="auto" | "HOST:PORT")`` connects to a running cluster (``ray start
--head``) and leaves it running. Either way it is an :class:`~hri_games.benchmarks.executors.
Executor`: the runner saves each record atomically the moment it arrives, so the records,
provenance and ``--resume`` semantics are the process executor's.

Fault tolerance: a task whose worker dies (killed, out of memory, a lost node) is retried by Ray
(``max_retries``) on another worker; an exception raised by the cell itself is not retried (it is
the cell's result: the runner records it or stops, as with the process executor). Nothing is
lost (a retried cell still returns its record) and nothing finished is repeated (the runner
writes each record once, when its task returns; ``--resume`` skips finished cells).

Every node must have the same ``hri-games`` installed (its workers import the package).
"""

from __future__ import annotations

import socket
from collections.abc import Callable, Iterator, Sequence
from typing import Any, TypeVar

from hri_games import _ray
from hri_games._validation import check_count
from hri_games.benchmarks.executors import ExecutorError

__all__ = ["RayExecutor", "check_address", "import_ray"]

T = TypeVar("T")
R = TypeVar("R")

INSTALL_HINT = "pip install 'hri-games[ray]'"


def import_ray():
    """``import ray``, or an :class:`ExecutorError` naming the extra to install."""
    try:
        return _ray.import_ray("ray")
    except _ray.RayMissingError as exc:
        raise ExecutorError(f"the Ray executor: {exc}") from exc


def check_address(address: str, timeout: float = 3.0) -> None:
    """Fail within ``timeout`` seconds if nothing listens at ``HOST:PORT`` (``"auto"`` passes).

    ``ray.init(address=...)`` retries an unreachable GCS for a long time; a plain TCP connect
    answers at once (refused) or after ``timeout`` (filtered).
    """
    if address == "auto":
        return
    host, sep, port = address.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ExecutorError(f"address must be 'auto' or HOST:PORT, got {address!r}")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as exc:
        raise ExecutorError(
            f"no Ray cluster answers at {address} (TCP connect within {timeout:g} s: {exc}); "
            f"start one with `ray start --head --port {port}` or check the address"
        ) from exc


def _apply(fn: Callable[[Any], Any], item: Any) -> Any:
    """Worker side: the remote function's body."""
    return fn(item)


class RayExecutor:
    """Cells as Ray tasks (module doc).

    Args:
        workers: CPUs of the local Ray this starts (ignored with ``address``: the cluster's CPUs
            decide, one task per CPU).
        address: ``"auto"`` or ``"HOST:PORT"`` of a running cluster; ``None`` starts a local Ray.
        preload: accepted for the protocol of ``make_executor``; Ray workers import the modules
            with their first task and keep them for the next.
        temp_dir: the local Ray's session folder (sockets, logs); Ray's default when ``None``.
            Unix socket paths must stay under ~107 characters, so keep it short.
        max_retries: how often a task whose worker died is retried.
        connect_timeout: seconds :func:`check_address` waits for a cluster to answer.
    """

    def __init__(
        self,
        workers: int = 1,
        *,
        address: str | None = None,
        preload: Sequence[str] = (),
        temp_dir: str | None = None,
        max_retries: int = 3,
        connect_timeout: float = 3.0,
    ) -> None:
        workers = check_count(workers, "workers")
        max_retries = check_count(max_retries, "max_retries", low=0)
        self.ray = import_ray()
        if address is not None:
            check_address(address, connect_timeout)
        self.workers, self.address, self.temp_dir = workers, address, temp_dir
        self.preload, self.max_retries = tuple(preload), max_retries

    def _connect(self) -> bool:
        """Start or join Ray; True when this call started it (and so must shut it down)."""
        if self.ray.is_initialized():
            return False
        try:
            if self.address is not None:
                _ray.init_cluster(self.address)
            else:
                _ray.init_local(self.workers, self.temp_dir)
        except ConnectionError as exc:
            raise ExecutorError(f"cannot connect to Ray at {self.address!r}: {exc}") from exc
        return True

    def _in_flight(self) -> int:
        cpus = self.ray.cluster_resources().get("CPU", self.workers)
        return max(1, 2 * int(cpus))

    def map_unordered(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[R]:
        ray = self.ray
        started = self._connect()
        task = ray.remote(num_cpus=1, max_retries=self.max_retries, retry_exceptions=False)(_apply)
        pending = iter(items)
        running: list = []
        try:
            limit = self._in_flight()
            fn_ref = ray.put(fn)
            for item in pending:
                running.append(task.remote(fn_ref, item))
                if len(running) >= limit:
                    break
            while running:
                done, running = ray.wait(running, num_returns=1)
                try:
                    result = ray.get(done[0])
                except ray.exceptions.RayTaskError as exc:
                    raise exc.as_instanceof_cause() from None
                yield result
                nxt = next(pending, None)
                if nxt is not None:
                    running.append(task.remote(fn_ref, nxt))
        finally:
            for ref in running:
                ray.cancel(ref, force=True)
            if started:
                ray.shutdown()
