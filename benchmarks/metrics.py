"""Per-episode metrics computed from a :class:`~hri_games.benchmarks.series.TimeSeries`.

Integrals use the rectangle rule on control-step samples: forces are means over the step's
physics substeps (so ``sum f dt`` is the exact impulse), positions are sampled at the step's end.
Norms over axes are Euclidean. Axis names are ``x``, ``y`` (``z``, then ``a3``, ...).

==============================  ====  =============================================================
metric                          unit  definition
==============================  ====  =============================================================
``human_effort_<axis>``         N s   ``int |f_i| dt``
``human_effort``                N s   ``int ||f|| dt``
``human_peak_force``            N     ``max ||f||``
``human_work``                  J     ``int f . x' dt`` = ``sum f_k . (x_k - x_{k-1})``
``felt_stiffness``              N/m   ``int ||f|| dt / int ||x - x_d|| dt`` while engaged: the
                                      stiffness the human feels when moving the robot off path
``intent_closest``              m     closest approach to the human's target (from the
                                      intervention's start on)
``intent_time``                 s     time from the intervention's start until ``||x - target||``
                                      first gets within ``tolerance`` (2 cm); NaN if never
``tracking_rms``                m     RMS of ``||x - x_d||`` over samples not engaged
``settling_time``               s     time after release of the last sample with
                                      ``||x - x_d|| > tolerance``; 0 if none; NaN if the episode
                                      ends outside the band or has no release
``final_error``                 m     ``||x - x_d||`` at the last sample
``robot_effort_<axis>``         N s   ``int |u_i| dt``
``robot_effort``                N s   ``int ||u|| dt``
``stiffness_min_<axis>``        N/m   min robot stiffness over the episode (likewise ``_mean``,
                                      time-weighted, and ``_final``)
``stiffness_engaged_min_<a>``   N/m   min robot stiffness while engaged (NaN without)
``stiffness_release_<axis>``    N/m   robot stiffness at release (NaN without)
``cost_robot``, ``cost_human``  s     each agent's own cost (infos ``cost``) summed
``coordination_cost``           s     ``int c dt`` of the human's cost (5) on ``e = x - x_h``
                                      (the coordination interpretation), paper weights unless given
``diverged``                    1     non-finite state or forces, or stiffness outside
                                      ``STIFFNESS_RANGE`` (N/m) or non-finite (the runner also
                                      checks the robot's own ``stiffness``, which the env clips
                                      in stiffness mode)
``duration``, ``steps``         s, 1  simulated time, control steps
==============================  ====  =============================================================

The intervention is read off the series, not the scenario (randomised scenarios differ per
seed): it starts at the first engaged step, releases at the end of the last one, and its target
is the human's intent ``x_h`` at the last engaged sample (the intent path of
:mod:`hri_games.scenarios` reaches the target before the release and holds it).
"""

from __future__ import annotations

import warnings

import numpy as np

from hri_games.agents.adaptive import divergence
from hri_games.benchmarks.series import TimeSeries
from hri_games.cost import QuadraticCost

__all__ = ["DEFAULT_TOLERANCE", "axis_names", "episode_metrics"]

DEFAULT_TOLERANCE = 0.02  # m, "within 2 cm" for the intent and the settling band


def axis_names(m: int) -> list[str]:
    """``["x", "y", "z", "a3", ...]`` for ``m`` axes."""
    return [("x", "y", "z")[i] if i < 3 else f"a{i}" for i in range(m)]


def _quiet(fn, arr, **kwargs) -> float:
    """``fn(arr)`` as a float, NaN for empty or all-NaN input without a RuntimeWarning."""
    arr = np.asarray(arr, dtype=float)
    if arr.size == 0 or np.all(np.isnan(arr)):
        return float("nan")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return float(fn(arr, **kwargs))


def _window(ts: TimeSeries) -> tuple[int, int] | None:
    """Indices of the first and last engaged samples, or None without an intervention."""
    on = np.flatnonzero(ts.engaged > 0.5)
    return (int(on[0]), int(on[-1])) if on.size else None


def effort_metrics(ts: TimeSeries) -> dict[str, float]:
    """Human and robot effort, peak force and the human's work."""
    out: dict[str, float] = {}
    for who, F in (("human", ts.f), ("robot", ts.u)):
        for name, col in zip(axis_names(ts.m), F.T, strict=True):
            out[f"{who}_effort_{name}"] = float(np.sum(np.abs(col)) * ts.dt)
        out[f"{who}_effort"] = float(np.sum(np.linalg.norm(F, axis=1)) * ts.dt)
    out["human_peak_force"] = _quiet(np.max, np.linalg.norm(ts.f, axis=1))
    dx = np.diff(np.vstack([ts.x0[None], ts.x]), axis=0)
    out["human_work"] = float(np.sum(ts.f * dx))
    return out


def intent_metrics(ts: TimeSeries, tolerance: float = DEFAULT_TOLERANCE) -> dict[str, float]:
    """Closest approach to the human's target and the time to get within ``tolerance``."""
    nan = float("nan")
    out = {"intent_closest": nan, "intent_time": nan, "felt_stiffness": nan}
    window = _window(ts)
    if window is None:
        return out
    first, last = window
    target = ts.x_h[last]
    start = ts.t[first] - ts.dt
    dist = np.linalg.norm(ts.x[first:] - target, axis=1)
    out["intent_closest"] = _quiet(np.min, dist)
    inside = np.flatnonzero(dist <= tolerance)
    if inside.size:
        out["intent_time"] = float(ts.t[first + inside[0]] - start)
    on = ts.engaged > 0.5
    offset = float(np.sum(np.linalg.norm(ts.x[on] - ts.x_d[on], axis=1)))
    if offset > 0:
        out["felt_stiffness"] = float(np.sum(np.linalg.norm(ts.f[on], axis=1)) / offset)
    return out


def tracking_metrics(ts: TimeSeries, tolerance: float = DEFAULT_TOLERANCE) -> dict[str, float]:
    """RMS tracking error outside interventions, settling time after release, final error."""
    nan = float("nan")
    err = np.linalg.norm(ts.x - ts.x_d, axis=1)
    off = ts.engaged <= 0.5
    out = {
        "tracking_rms": float(np.sqrt(np.mean(err[off] ** 2))) if off.any() else nan,
        "settling_time": nan,
        "final_error": float(err[-1]) if len(ts) else nan,
    }
    window = _window(ts)
    if window is None or window[1] + 1 >= len(ts):
        return out
    release = window[1]
    after = err[release + 1 :]
    outside = np.flatnonzero(after > tolerance)
    if outside.size == 0:
        out["settling_time"] = 0.0
    elif outside[-1] < after.size - 1:
        out["settling_time"] = float(ts.t[release + 1 + outside[-1]] - ts.t[release])
    return out


def stiffness_metrics(ts: TimeSeries) -> dict[str, float]:
    """Robot stiffness: min, mean, final per axis; min while engaged, value at release."""
    out: dict[str, float] = {}
    window = _window(ts)
    for i, name in enumerate(axis_names(ts.m)):
        k = ts.stiffness[:, i]
        out[f"stiffness_min_{name}"] = _quiet(np.nanmin, k)
        out[f"stiffness_mean_{name}"] = _quiet(np.nanmean, k)
        out[f"stiffness_final_{name}"] = float(k[-1]) if len(ts) else float("nan")
        engaged = k[window[0] : window[1] + 1] if window else k[:0]
        out[f"stiffness_engaged_min_{name}"] = _quiet(np.nanmin, engaged)
        out[f"stiffness_release_{name}"] = float(k[window[1]]) if window else float("nan")
    return out


def cost_metrics(ts: TimeSeries, human_cost: QuadraticCost | None = None) -> dict[str, float]:
    """Each agent's summed cost and the coordination cost (5) on ``x - x_h``."""
    cost = human_cost if human_cost is not None else QuadraticCost.paper()
    if cost.m != ts.m:
        raise ValueError(f"human_cost has m = {cost.m}, the time series m = {ts.m}")
    c = cost(ts.x, ts.x_dot, ts.x_h, ts.u, ts.f) if len(ts) else np.zeros(0)
    return {
        "cost_robot": float(np.sum(ts.cost_robot)),
        "cost_human": float(np.sum(ts.cost_human)),
        "coordination_cost": float(np.sum(c) * ts.dt),
    }


def is_diverged(ts: TimeSeries) -> bool:
    """Non-finite state or forces, or a robot stiffness that :func:`divergence` flags (outside
    ``STIFFNESS_RANGE`` or non-finite; a robot without a stiffness has an all-NaN column)."""
    state = np.concatenate([a.ravel() for a in (ts.x, ts.x_dot, ts.u, ts.f)])
    if not np.all(np.isfinite(state)):
        return True
    return bool(divergence(ts.stiffness))  # the one definition (hri_games.agents.adaptive)


def episode_metrics(
    ts: TimeSeries,
    *,
    tolerance: float = DEFAULT_TOLERANCE,
    human_cost: QuadraticCost | None = None,
) -> dict[str, float]:
    """Every metric of the module docstring, as a flat ``{name: float}``."""
    out = {"duration": float(len(ts) * ts.dt), "steps": float(len(ts))}
    for part in (
        effort_metrics(ts),
        intent_metrics(ts, tolerance),
        tracking_metrics(ts, tolerance),
        stiffness_metrics(ts),
        cost_metrics(ts, human_cost),
    ):
        out.update(part)
    out["diverged"] = float(is_diverged(ts))
    return out
