"""Physics backends of the CoAssembly env, chosen by name: ``point`` and ``kuka``.

The env's simulation core works on batches ``(N, m)``. The point backend is natively batched;
an unbatched backend (kuka, ``(m,)`` shapes) is wrapped in :class:`BatchOfOne`, which presents it
as a batch of one. The kuka module needs PyBullet and is imported only when asked for.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from hri_games.envs.backends.base import (
    COMMAND_FIELDS,
    TRACE_FIELDS,
    Backend,
    PhysicsCommand,
    StepTrace,
)
from hri_games.model import ImpedanceModel

__all__ = [
    "BACKENDS",
    "Backend",
    "BatchOfOne",
    "PhysicsCommand",
    "StepTrace",
    "check_backend_options",
    "make_backend",
]

BACKENDS = ("point", "kuka")


class BatchOfOne:
    """An unbatched :class:`Backend` seen as a batch of one: ``(1, m)`` in, ``(n, 1, m)`` out."""

    batched = True
    num_envs = 1

    def __init__(self, backend: Backend) -> None:
        self.backend = backend
        self.m = backend.m
        self.physics_dt = backend.physics_dt

    def reset(self, position, velocity, envs=None) -> None:
        self.backend.reset(np.asarray(position)[0].copy(), np.asarray(velocity)[0].copy())

    def simulate(self, command: PhysicsCommand, x_d: np.ndarray) -> StepTrace:
        row = PhysicsCommand(*(np.asarray(getattr(command, f))[0] for f in COMMAND_FIELDS))
        trace = self.backend.simulate(row, x_d[:, 0, :])
        return StepTrace(*(getattr(trace, f)[:, None, :] for f in TRACE_FIELDS))

    def position(self) -> np.ndarray:
        return self.backend.position()[None]

    def velocity(self) -> np.ndarray:
        return self.backend.velocity()[None]

    def render(self, width: int, height: int) -> np.ndarray:
        return self.backend.render(width, height)

    def close(self) -> None:
        self.backend.close()


def _kuka_module():
    try:
        from hri_games.envs.backends import kuka
    except ImportError as err:  # pybullet is a dependency, but may be missing in a slim env
        raise ImportError(f"backend='kuka' needs PyBullet (pip install pybullet): {err}") from err
    return kuka


def check_backend_options(name: str, options: Mapping[str, Any] | None) -> dict:
    """The env kwarg ``backend_options`` as a validated dict (a copy).

    ``"kuka"``: fields of :class:`~hri_games.envs.backends.kuka.KukaOptions` (checked by building
    one); ``"point"`` has no options, so only an empty mapping (or None) is accepted.
    """
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise ValueError(f"backend_options must be a dict or None, got {options!r}")
    options = dict(options)
    if name == "kuka" and options:
        kuka = _kuka_module()
        valid = sorted(f.name for f in dataclasses.fields(kuka.KukaOptions))
        unknown = sorted(set(options) - set(valid))
        if unknown:
            raise ValueError(f"backend_options: unknown kuka option(s) {unknown}; valid: {valid}")
        try:
            kuka.KukaOptions(**options)
        except (TypeError, ValueError) as err:
            raise ValueError(f"backend_options: {err}") from None
    elif options:
        raise ValueError(
            f"backend_options: the {name!r} backend has no options, got {sorted(options)}"
        )
    return options


def make_backend(
    name: str,
    *,
    physics_dt: float,
    impedance: ImpedanceModel,
    num_envs: int = 1,
    render_gui: bool = False,
    options: Mapping[str, Any] | None = None,
):
    """A batched backend by name: ``(N, m)`` commands, ``(n, N, m)`` traces.

    Args:
        name: ``"point"`` (model (1), exact) or ``"kuka"`` (PyBullet LBR iiwa, one env only).
        physics_dt: physics step in s.
        impedance: the impedance model (1).
        num_envs: batch size ``N`` (the kuka backend supports 1).
        render_gui: open the PyBullet GUI (kuka only).
        options: the backend's options, :func:`check_backend_options` (kuka: ``KukaOptions``).
    """
    options = check_backend_options(name, options)
    if name == "point":
        from hri_games.envs.backends.point import PointBackend

        if render_gui:
            raise ValueError("render_gui: the point backend has no GUI (the env draws it)")
        return PointBackend(physics_dt, impedance, num_envs=num_envs)
    if name == "kuka":
        if num_envs != 1:
            raise ValueError(f"num_envs: the kuka backend steps one env, got {num_envs}")
        kuka = _kuka_module()
        return BatchOfOne(kuka.KukaBackend(physics_dt, impedance, render_gui=render_gui, **options))
    raise ValueError(f"unknown backend {name!r}; valid names: {list(BACKENDS)}")
