"""Physics backends of the CoAssembly env, chosen by name: ``point`` and ``kuka``.

Every backend speaks the batched contract of :class:`Backend`: ``(N, m)`` commands and states,
``(n, N, m)`` traces. The point backend steps ``N`` envs at once; the kuka backend is one arm in one
PyBullet client, ``N = 1``. The kuka module needs PyBullet and is imported only when asked for.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from hri_games.envs.backends.base import Backend, PhysicsCommand, StepTrace
from hri_games.model import ImpedanceModel

__all__ = [
    "BACKENDS",
    "Backend",
    "PhysicsCommand",
    "StepTrace",
    "check_backend_options",
    "make_backend",
]

BACKENDS = ("point", "kuka")


def _kuka_module():
    try:
        from hri_games.envs.backends import kuka
    except ImportError as err:  # pybullet is a dependency, but may be missing in a slim env
        raise ImportError(f"backend='kuka' needs PyBullet (pip install pybullet): {err}") from err
    return kuka


def check_backend_options(name: str, options: Mapping[str, Any] | None) -> dict:
    """The env kwarg ``backend_options`` as a validated dict (a copy).

    ``"kuka"``: fields of :class:`~hri_games.envs.backends.kuka_options.KukaOptions` (checked by
    building one); ``"point"`` has no options, so only an empty mapping (or None) is accepted.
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
        return kuka.KukaBackend(physics_dt, impedance, render_gui=render_gui, **options)
    raise ValueError(f"unknown backend {name!r}; valid names: {list(BACKENDS)}")
