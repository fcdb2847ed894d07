"""One episode's time series, as the runner records it from the env's ``infos`` (spec page).

Every array is time-major: sample ``k`` describes control step ``k`` (``t[k]`` is the time at
its end). Forces (``f``, ``f_measured``, ``u``) are the means over the step's physics substeps,
so ``sum(f[k] * dt)`` is the exact impulse of the step; positions and velocities are sampled at
the end of the step; ``x0`` is the position at reset.

=====================  ======  ======  ================================================
field                  shape   unit    meaning
=====================  ======  ======  ================================================
``t``                  (T,)    s       time at the end of each control step
``x0``                 (m,)    m       end-effector position at reset
``x``, ``x_dot``       (T, m)  m, m/s  end-effector position and velocity
``x_d``                (T, m)  m       robot's prescribed path
``x_h``                (T, m)  m       human's intent (``x_d`` outside an intervention)
``engaged``            (T,)    1       1 while the human's hand holds the end-effector
``f``, ``f_measured``  (T, m)  N       true and measured human force
``u``                  (T, m)  N       robot force applied
``stiffness``          (T, m)  N/m     robot stiffness (see below)
``cost_robot``         (T,)    s       robot's cost integrated over each step
``cost_human``         (T,)    s       human's cost integrated over each step
=====================  ======  ======  ================================================

``stiffness`` is the stiffness the env rendered in stiffness action mode; for force-mode robots
it is the robot's own ``stiffness`` attribute (the adaptive law's ``K`` of eq. (42)) read after
each ``predict``, and NaN for robots that have none.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["SERIES_FIELDS", "TimeSeries"]

SERIES_FIELDS = (
    "t",
    "x",
    "x_dot",
    "x_d",
    "x_h",
    "engaged",
    "f",
    "f_measured",
    "u",
    "stiffness",
    "cost_robot",
    "cost_human",
)


@dataclass(frozen=True)
class TimeSeries:
    """Time series of one episode (see the module docstring for fields and units)."""

    dt: float
    x0: np.ndarray
    t: np.ndarray
    x: np.ndarray
    x_dot: np.ndarray
    x_d: np.ndarray
    x_h: np.ndarray
    engaged: np.ndarray
    f: np.ndarray
    f_measured: np.ndarray
    u: np.ndarray
    stiffness: np.ndarray
    cost_robot: np.ndarray
    cost_human: np.ndarray

    def __post_init__(self) -> None:
        T = np.shape(self.t)[0] if np.ndim(self.t) == 1 else -1
        if T < 0:
            raise ValueError(f"t must be 1-D, got shape {np.shape(self.t)}")
        m = np.shape(self.x0)[0]
        for name in SERIES_FIELDS:
            arr = np.asarray(getattr(self, name), dtype=float)
            want = (T,) if name in ("t", "engaged", "cost_robot", "cost_human") else (T, m)
            if arr.shape != want:
                raise ValueError(
                    f"time series field {name!r} must have shape {want}, got {arr.shape}"
                )
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "x0", np.asarray(self.x0, dtype=float))

    @property
    def m(self) -> int:
        """Number of axes."""
        return self.x0.shape[0]

    def __len__(self) -> int:
        return self.t.shape[0]

    def to_dict(self) -> dict[str, np.ndarray]:
        """The fields as arrays (``dt`` as a 0-d array)."""
        return {f.name: np.asarray(getattr(self, f.name)) for f in fields(self)}

    def save(self, path: str | Path) -> None:
        """Write a compressed ``.npz`` (not atomic; :mod:`hri_games.benchmarks.store` is)."""
        arrays: dict[str, Any] = self.to_dict()
        np.savez_compressed(path, **arrays)

    @classmethod
    def load(cls, path: str | Path) -> TimeSeries:
        """Read a file written by :meth:`save`."""
        with np.load(path) as data:
            values = {f.name: data[f.name] for f in fields(cls)}
        values["dt"] = float(values["dt"])
        return cls(**values)

    @classmethod
    def from_steps(
        cls, dt: float, x0, infos: list[dict], stiffness: list, costs_human: list | None = None
    ) -> TimeSeries:
        """Stack per-step ``infos`` dicts of the robot (the spec page's keys) into a series.

        ``stiffness`` holds one ``(m,)`` entry per step; ``costs_human`` the human's per-step
        ``cost`` (the robot's comes from ``infos``).
        """
        m = np.shape(x0)[0]
        if not infos:
            empty, none = np.zeros((0, m)), np.zeros(0)
            e = empty
            return cls(dt, x0, none, e, e, e, e, none, e, e, e, e, none, none)

        def stack(key):
            return np.array([info[key] for info in infos], dtype=float)

        return cls(
            dt=float(dt),
            x0=np.asarray(x0, dtype=float),
            t=stack("t").reshape(-1),
            x=stack("x"),
            x_dot=stack("x_dot"),
            x_d=stack("x_d"),
            x_h=stack("x_h"),
            engaged=stack("engaged").reshape(-1),
            f=stack("f"),
            f_measured=stack("f_measured"),
            u=stack("u"),
            stiffness=np.array(stiffness, dtype=float).reshape(len(infos), m),
            cost_robot=stack("cost").reshape(-1),
            cost_human=np.asarray(
                costs_human if costs_human is not None else np.full(len(infos), np.nan),
                dtype=float,
            ).reshape(-1),
        )
