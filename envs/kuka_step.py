"""The kuka backend's control step of one env in one compiled call, as the point backend's.

The backend path of :class:`~hri_games.envs.simulation.Simulation` takes three calls per control
step: :func:`~hri_games.envs.stages.commands`, the backend's ``simulate_packed``, and
:func:`~hri_games.envs.stages.finish`. With PyBullet's C API (the kuka backend's
:meth:`~hri_games.envs.backends.kuka.KukaBackend.compiled_physics`), :func:`kuka_step` runs the
same three in one: the command, the physics steps in C
(:func:`~hri_games.envs.backends.kuka_steps.steps`), the trace read from the step vectors, and
the costs and state rows, then the refresh of ``J``, ``M`` and the maps where the last step
made one due (the backend's ``_refresh``, in C: PyBullet's calls through
:func:`~hri_games.envs.backends.kuka_steps.dynamics`, the compiled maps in place). The same
functions on the same numbers, so the same results bit for bit (tests). Why: it spares a step
the Python between the three calls, and the refresh in C spares the Python refresh (its
measurements: docs/kuka_backend.md).

Where the physics stops early (a step near the reach wall, a refresh due inside the call, a
failed PyBullet call), it returns after the steps it took; the backend's Python loop takes the
rest (:meth:`~hri_games.envs.backends.kuka.KukaBackend.end_compiled`) and the caller finishes as
the three-call path does. A refresh that the call declines (an inertia cap acts, or a PyBullet
call failed) is the backend's, after the call.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from hri_games.envs.backends.kuka_law import SENSED, refresh_arrays, refresh_period
from hri_games.envs.backends.kuka_law import readout as trace_rows
from hri_games.envs.backends.kuka_steps import DONE, REFRESH, dynamics, joint_angles, steps
from hri_games.envs.stages import commands, finish

__all__ = ["kuka_step"]


@njit(cache=True, error_model="numpy")
def kuka_step(actions, constants, episodes, command, window, start, limit, column, noise, drift,
              state, results, Z, countdown, Bt, law, armed, carry, api, buffers, readout, table,
              trace):  # fmt: skip
    """One control step of the one env on a grid window: ``commands`` into ``command``
    ``(6, 1, 2)``, the physics steps on the window's ``x_d`` rows (``Z`` .. ``buffers``: as
    :func:`~hri_games.envs.backends.kuka_steps.steps` takes them), the trace ``(n, 1, 5, 2)``
    (row ``k`` is ``[Z[k], Z[k + 1]] @ readout``, as the backend's ``kuka_law.read_trace``),
    then ``finish`` (the other arguments: as :func:`~hri_games.envs.stages.finish` takes them),
    then the refresh if the call's last step made one due (``J``, ``M`` from
    :func:`~hri_games.envs.backends.kuka_steps.dynamics`, the maps into ``Bt`` and the
    readout's sensing columns, the constants in ``table``: the backend's ``_refresh``).
    Returns ``(k, countdown, why, armed)``: ``steps``' three (``DONE`` after a refresh made
    here; ``REFRESH``: the caller's, where this one declined) and the joint barrier's arming;
    with ``k < n`` nothing after the physics was done."""
    commands(actions, constants, episodes, command)
    n = trace.shape[0]
    first = min(start[0], limit)  # as Window.desired: the rows of the n physics steps
    x_d = window[0][first : first + n]
    k, countdown, why = steps(Z, 0, n, countdown, command, x_d, Bt, law, armed, carry, api,
                              buffers)  # fmt: skip
    if k < n:
        return k, countdown, why, armed
    rows = np.empty((n, 10))
    trace_rows(Z, 0, n, readout, rows)  # as kuka_law.read_trace (one readout: no refresh inside)
    for j in range(n):
        for t in range(5):
            for a in range(2):
                trace[j, 0, t, a] = rows[j, 2 * t + a]
    finish(constants, episodes, command, trace, window, start, limit, column, noise, drift, state,
           results)  # fmt: skip
    if why == REFRESH:  # after the last step, as the backend's loop: for the next call
        M, J = np.empty((7, 7)), np.empty((6, 7))
        if dynamics(api, buffers, M, J):
            code = refresh_arrays(M, J, joint_angles(buffers), readout[:, SENSED], table, Bt)
            if code & 1:  # else an inertia cap acts: the caller's numpy path
                return k, refresh_period(table), DONE, code & 2 != 0
    return k, countdown, why, armed
