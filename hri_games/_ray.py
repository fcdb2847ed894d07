"""Ray, imported and started the same way by the benchmark's executor and the co-trainer.

:func:`import_ray` turns a missing Ray into an error naming the extra to install;
:func:`init_local` starts a private local Ray (loopback, no dashboard, a small object store);
:func:`init_cluster` joins a running one. Both start it from the folder holding the installed
package (see :func:`_from_package_folder`).
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

__all__ = [
    "OBJECT_STORE_BYTES",
    "THREAD_VARS",
    "RayMissingError",
    "import_ray",
    "init_cluster",
    "init_local",
]

OBJECT_STORE_BYTES = 100 * 1024**2  # records and policies are small; Ray's minimum is 75 MiB
# The thread-count variables set to 1 in workers the caller's environment leaves them unset in
# (Ray's here, the process pool's in hri_games.benchmarks.executors).
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


class RayMissingError(ImportError):
    """Ray (an optional dependency) is not installed."""


def import_ray(extra: str = "ray"):
    """``import ray``, or :class:`RayMissingError` naming ``pip install 'hri-games[<extra>]'``."""
    try:
        import ray
    except ImportError as exc:
        raise RayMissingError(
            f"this needs Ray, which is not installed ({exc}); install the extra: "
            f"pip install 'hri-games[{extra}]'"
        ) from exc
    return ray


@contextlib.contextmanager
def _from_package_folder():
    """``ray.init`` puts the current folder on the workers' ``sys.path`` ahead of site-packages:
    from a checkout's root they would import the source folder ``hri_games/`` (which lacks the
    mapped ``benchmarks/``, ``agents/``) instead of the installed package. So init from the
    folder that holds the installed package (already on their path), then come back."""
    import hri_games

    here = os.getcwd()
    os.chdir(Path(hri_games.__file__).resolve().parents[1])
    try:
        yield
    finally:
        os.chdir(here)


def _runtime_env() -> dict:
    # One BLAS/OpenMP thread per worker unless the caller's environment says otherwise.
    return {"env_vars": {var: os.environ.get(var, "1") for var in THREAD_VARS}}


def init_local(num_cpus: int, temp_dir: str | None = None, extra: str = "ray"):
    """Start a private local Ray of ``num_cpus`` CPUs on loopback; returns the ``ray`` module."""
    ray = import_ray(extra)
    with _from_package_folder():
        ray.init(
            num_cpus=num_cpus,
            include_dashboard=False,
            object_store_memory=OBJECT_STORE_BYTES,
            _node_ip_address="127.0.0.1",
            _temp_dir=temp_dir,
            runtime_env=_runtime_env(),
            log_to_driver=False,
            configure_logging=False,
        )
    return ray


def init_cluster(address: str, extra: str = "ray"):
    """Join the running Ray cluster at ``address``; returns the ``ray`` module."""
    ray = import_ray(extra)
    with _from_package_folder():
        ray.init(address=address, runtime_env=_runtime_env(), log_to_driver=False)
    return ray
