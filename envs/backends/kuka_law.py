"""The kuka backend's control law, compiled: the task-space maps of the joint-torque impedance
controller, refreshed every few physics steps, and one physics step of the law.

:class:`~hri_games.envs.backends.kuka.KukaBackend` (whose module docstring states the law) packs
what the simulator reports into the step vector ``z`` (:data:`Z_SIZE` entries, one row per
physics step); every term of the law is linear in ``z``, so :func:`refresh_maps` folds the
damping, the hold gains and the orientation error into one torque map ``Bt`` (``tau = z @ Bt``)
and :func:`control` does one product per physics step, then the reach wall, the human's force,
the joint barrier and the torque limits. Where a task inertia is capped, :func:`numpy_maps`
builds the maps instead; :func:`read_trace` reads a call's trace from its step vectors.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from hri_games.envs.backends.bullet import task_maps

__all__ = ["CODE_HUMAN", "CODE_WALL", "SENSED", "Z_SIZE", "control", "numpy_maps", "read_trace",
           "readout", "refresh_arrays", "refresh_from_tuples", "refresh_period", "refresh_table",
           "state_map"]  # fmt: skip

# The step vector ``z`` (46 entries), one row of the call's buffer per physics step: written at
# the start of step k from what the simulator reported after the step before (state k), with the
# force slots of step k (``u_xy``, or ``F_xy`` at the reach wall; the human force). Every term
# of the control law is linear in it (module docstring), so the refresh folds the damping, the
# hold gains and the orientation error into the torque map ``Bt`` (``tau = z @ Bt``, rows zero
# where a slot does not act) and a physics step does one product instead of scalar arithmetic.
# The slots of the trace (position, velocity, forces) and of the sensing residual are read back
# from the stacked vectors at the end of a call.
Z_U, Z_F, Z_X, Z_V = slice(0, 2), slice(2, 4), slice(4, 7), slice(7, 10)  # u_xy, f_xy, x, x'
Z_QUAT, Z_W, Z_Q, Z_QD = slice(10, 14), slice(14, 17), slice(17, 24), slice(24, 31)
Z_ONE, Z_GC, Z_TAU = 31, slice(32, 39), slice(39, 46)  # 1, g + c; tau of the step before
Z_SIZE = 46
_BT_STATE, _BT_POSTURE = slice(4, 17), slice(17, 32)  # Bt's rows of x, x', quat, omega; q, q', 1
SENSED = slice(8, 10)  # the sensed force's columns of the trace readout (the refresh writes them)
CODE_WALL, CODE_HUMAN = 1, 2  # the bits of control()'s code: the reach wall acted, a human force


def state_map(C, kp: float, kd: float, target) -> np.ndarray:
    """``H`` (13 x 6) with ``[x, x', quat, omega] @ H @ [T_F'; T_c'] = T_F (-C x'_xy) + T_c a_c``.

    ``a_c = [-kp z - kd z'; kp e - kd omega]`` (the set-point ``kp h`` is a constant row), where
    the rotation error ``e = E quat`` of :func:`~hri_games.envs.backends.bullet.quaternion_error`
    is linear in the current quaternion once its sign is chosen on the target's side.
    """
    ax, ay, az, aw = target
    E = 2.0 * np.array(  # e = E [bx, by, bz, bw] (quaternion_error, its sign s = 2)
        [[-aw, az, -ay, ax], [-az, -aw, ax, ay], [ay, -ax, -aw, az]]
    )
    H = np.zeros((13, 6))  # rows: x (3), x' (3), quat (4), omega (3); columns: F_xy, a_c
    H[2, 2] = -kp  # height
    H[3:5, 0:2] = -np.asarray(C).T  # planar damping: F = u - C x'_xy
    H[5, 2] = -kd
    H[6:10, 3:6] = kp * E.T  # orientation
    H[10:13, 3:6] = -kd * np.eye(3)
    return H


@njit(cache=True, error_model="numpy")
def _cholesky(A: np.ndarray) -> tuple[np.ndarray, bool]:
    """Lower Cholesky factor of a symmetric ``A``; False if ``A`` is not positive definite."""
    n = A.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return L, False
        d = np.sqrt(d)
        L[j, j] = d
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / d
    return L, True


@njit(cache=True, error_model="numpy")
def _cho_solve(L: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``X`` with ``L L' X = B`` (``L`` lower triangular)."""
    n, m = B.shape
    X = B.copy()
    for c in range(m):
        for i in range(n):  # L y = b
            s = X[i, c]
            for k in range(i):
                s -= L[i, k] * X[k, c]
            X[i, c] = s / L[i, i]
        for i in range(n - 1, -1, -1):  # L' x = y
            s = X[i, c]
            for k in range(i + 1, n):
                s -= L[k, i] * X[k, c]
            X[i, c] = s / L[i, i]
    return X


@njit(cache=True, error_model="numpy")
def _uncapped_inverse(L_inv: np.ndarray, max_inertia: float) -> tuple[np.ndarray, bool]:
    """``L_inv^-1``, and False where :func:`capped_inverse` would cap it (or not SPD)."""
    n = L_inv.shape[0]
    L, ok = _cholesky(L_inv)
    if not ok:
        return L, False
    eye = np.zeros((n, n))
    for i in range(n):
        eye[i, i] = 1.0
    inverse = _cho_solve(L, eye)
    trace = 0.0
    for i in range(n):
        trace += inverse[i, i]
    return inverse, trace <= max_inertia


@njit(cache=True, error_model="numpy")
def _transpose(A: np.ndarray) -> np.ndarray:
    """``A'`` in C order."""
    n, m = A.shape
    B = np.empty((m, n))
    for i in range(n):
        for j in range(m):
            B[j, i] = A[i, j]
    return B


@njit(cache=True, error_model="numpy")
def _mm(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A @ B`` in loops: at these sizes a BLAS call costs more than the arithmetic."""
    n, m = A.shape
    p = B.shape[1]
    C = np.zeros((n, p))
    for i in range(n):
        for k in range(m):
            a = A[i, k]
            if a == 0.0:  # the state and posture maps are sparse
                continue
            for j in range(p):
                C[i, j] += a * B[k, j]
    return C


# The refresh's constants, one float64 vector (refresh_table): the joint limits, the arming
# band, the inertia cap, the height set-point's gain, dt, the joint damping, the refresh period
# in steps, then the state map (13 x 6) and the posture map (15 x 7), flat, C order.
_R_LOW, _R_HIGH = 0, 7
_R_BAND, _R_CAP, _R_HEIGHT, _R_DT, _R_DAMPING, _R_STEPS, _R_STATE = range(14, 21)
_R_POSTURE = _R_STATE + 13 * 6
_R_SIZE = _R_POSTURE + 15 * 7


def refresh_table(lower, upper, band: float, max_inertia: float, height_gain: float, dt: float,
                  joint_damping: float, refresh_steps: int, state_map: np.ndarray,
                  posture_map: np.ndarray) -> np.ndarray:  # fmt: skip
    """The ``table`` argument of :func:`refresh_arrays` (layout: the ``_R_*`` slots)."""
    table = np.empty(_R_SIZE)
    table[_R_LOW : _R_LOW + 7], table[_R_HIGH : _R_HIGH + 7] = lower, upper
    table[_R_BAND:_R_STATE] = band, max_inertia, height_gain, dt, joint_damping, refresh_steps
    table[_R_STATE:_R_POSTURE] = np.ravel(state_map)
    table[_R_POSTURE:_R_SIZE] = np.ravel(posture_map)
    return table


@njit(cache=True, error_model="numpy")
def refresh_from_tuples(mass, lin, ang, q, S, table, Bt) -> int:
    """:func:`refresh_arrays` on the simulator's tuples (``calculateMassMatrix``, the two halves
    of ``calculateJacobian``; no numpy conversion in Python)."""
    n = len(q)
    M = np.empty((n, n))
    J = np.empty((6, n))
    for i in range(n):
        for j in range(n):
            M[i, j] = mass[i][j]
    for i in range(3):
        for j in range(n):
            J[i, j] = lin[i][j]
            J[i + 3, j] = ang[i][j]
    return refresh_arrays(M, J, q, S, table, Bt)


@njit(cache=True, error_model="numpy")
def refresh_arrays(M, J, q, S, table, Bt) -> int:
    """:func:`refresh_maps` on the mass matrix ``M`` and Jacobian ``J`` at the joint angles
    ``q``, the constants from ``table`` (:func:`refresh_table`), and the arming of the joint
    barrier's per-step check: a joint closer than the band to a limit. Returns ``1`` if the maps
    were written, ``+ 2`` if armed."""
    band = table[_R_BAND]
    armed = False
    for i in range(len(q)):
        if q[i] - table[_R_LOW + i] < band or table[_R_HIGH + i] - q[i] < band:
            armed = True
    state_map = table[_R_STATE:_R_POSTURE].reshape((13, 6))
    posture_map = table[_R_POSTURE:_R_SIZE].reshape((15, 7))
    ok = refresh_maps(M, J, table[_R_CAP], state_map, posture_map, table[_R_HEIGHT],
                      table[_R_DT], table[_R_DAMPING], Bt, S)  # fmt: skip
    return int(ok) + 2 * int(armed)


@njit(cache=True)
def refresh_period(table) -> int:
    """The refresh period in physics steps, from :func:`refresh_table`'s ``table``."""
    return int(table[_R_STEPS])


@njit(cache=True, error_model="numpy")
def refresh_maps(M, J, max_inertia, state_map, posture_map, height_gain, dt, joint_damping, Bt,
                  S) -> bool:  # fmt: skip
    """:func:`numpy_maps` compiled: :func:`task_maps` (two force-driven rows) and
    the torque and sensing maps built on them, written into ``Bt`` and ``S``.

    Returns False, writing nothing, where a task inertia would be capped (the caller then
    takes the numpy path): the same maps to rounding (tests); measured 4 us against 25 us.
    """
    # explicit loops, C-order operands: quick to compile (array expressions and sliced
    # assignments are not), one specialisation of each helper
    n = M.shape[0]
    LM, ok = _cholesky(M)
    if not ok:
        return False
    A = _cho_solve(LM, _transpose(J))  # M^-1 J', n x 6
    L_inv = _mm(J, A)
    Lam, ok = _uncapped_inverse(L_inv, max_inertia)
    if not ok:
        return False
    L_cc = np.empty((4, 4))
    for i in range(4):
        for j in range(4):
            L_cc[i, j] = L_inv[2 + i, 2 + j]
    Lam_c, ok = _uncapped_inverse(L_cc, max_inertia)
    if not ok:
        return False
    JbarT = _mm(Lam, _transpose(A))  # 6 x n
    Jc_T = np.empty((n, 4))
    for i in range(n):
        for c in range(4):
            Jc_T[i, c] = J[2 + c, i]
    T_c = _mm(Jc_T, Lam_c)  # n x 4
    T = np.empty((6, n))  # [T_F'; T_c'], T_F = J_f' - T_c (J_c A_f)
    for i in range(n):
        for r in range(2):
            s = 0.0
            for c in range(4):
                s += T_c[i, c] * L_inv[2 + c, r]
            T[r, i] = J[r, i] - s
        for c in range(4):
            T[2 + c, i] = T_c[i, c]
    JJ = _mm(_transpose(J), JbarT)  # P = I - J' Jbar'
    PT = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            PT[i, j] = (1.0 if i == j else 0.0) - JJ[j, i]
    ST = _mm(state_map, T)
    PP = _mm(posture_map, PT)
    for j in range(n):
        Bt[0, j] = T[0, j]
        Bt[1, j] = T[1, j]
        for i in range(13):
            Bt[4 + i, j] = ST[i, j]
        for i in range(15):
            Bt[17 + i, j] = PP[i, j]
        Bt[31, j] += height_gain * T[2, j]
    GT = np.empty((n, 2))
    for i in range(n):
        for r in range(2):
            GT[i, r] = JbarT[r, i]
    MGT = _mm(M, GT)
    for i in range(n):  # rows 0-45 of S: the step vector before the step; 46-91: after
        for r in range(2):
            mgt, g = MGT[i, r] / dt, GT[i, r]
            S[24 + i, r] = g * joint_damping - mgt
            S[32 + i, r] = g
            S[70 + i, r] = mgt
            S[85 + i, r] = -g
    return True


def numpy_maps(M, J, max_inertia, state_map, posture_map, height_gain, dt, joint_damping, Bt,
               S) -> None:  # fmt: skip
    """:func:`refresh_maps` in numpy, for where it declines (a task inertia capped): the maps of
    :func:`~hri_games.envs.backends.bullet.task_maps` folded into the torque map ``Bt`` and the
    sensing map ``S`` (92 x 2), in place.

    ``S`` acts on the step vectors before and after a step, side by side: the residual
    ``G (M (q'_{k+1} - q'_k)/dt + g + c + D_j q'_k - tau_k)`` of step ``k``.
    """
    maps = task_maps(M, J, 2, max_inertia)
    P, GT = maps["P"], maps["G"].T
    T = np.concatenate((maps["T_F"].T, maps["T_c"].T))  # [T_F'; T_c'], 6 x 7
    Bt[Z_U] = T[:2]
    np.matmul(state_map, T, out=Bt[_BT_STATE])
    # the posture rows [-K_q P'; -D_q P'; (P K_q q_rest)'] = W' P', W' constant (15 x 7)
    np.matmul(posture_map, P.T, out=Bt[_BT_POSTURE])
    Bt[Z_ONE] += height_gain * T[2]  # the height set-point
    MGT = M @ GT  # M symmetric: (G M)' = M G'
    MGT /= dt
    before, after = S[:Z_SIZE], S[Z_SIZE:]
    before[Z_QD], before[Z_GC] = GT * joint_damping - MGT, GT
    after[Z_QD], after[Z_TAU] = MGT, -GT


# Slots of control's constant vector ``law``: the target quaternion, the reach wall (radii,
# stiffness, damping), the joint barrier (stiffness, damping), the torque limits, the soft limits.
_P_QUAT, _P_WALL, _P_BARRIER, _P_TAU, _P_LOW, _P_HIGH = 0, 4, 8, 10, 17, 24


@njit(cache=True, error_model="numpy")
def _finite(c, x_d) -> bool:
    """True if every entry of the command and of ``x_d`` is finite."""
    total = 0.0  # inf - inf or nan * 0 is nan: one test at the end
    for value in c.ravel():
        total += value * 0.0
    for value in x_d.ravel():
        total += value * 0.0
    return total == 0.0


@njit(cache=True, error_model="numpy")
def control(Z, k, r, c, x_d, Bt, law, armed, carry):
    """Physics step ``k``'s control law (module docstring): completes its step vector ``Z[k]``
    and returns the clipped torques, the human force, a code and, for the trace, ``u``:
    ``((tau_0 .. tau_6), f0, f1, code, u0, u1)``; ``code``: ``_WALL`` if the reach wall acted,
    ``+ _HUMAN`` with a human force or arm, ``-1`` (at ``k = 0``, nothing written) if the
    command or ``x_d`` is not finite.

    ``Z[k]`` holds state ``k`` in slots 4-45 as the simulator reported it (the caller packs
    it; ``carry``: at ``k = 0`` it is copied from the last row, the last call's state ``n``,
    a copy of the same bytes instead of a second pack, ~0.6 us); here the quaternion goes
    to the target's side (``q`` and ``-q`` are one orientation: the error the short way round,
    quaternion_error's sign) and the force slots are written.
    ``r = hypot(x0, x1)`` comes from the caller (Python's ``math.hypot``, which the earlier
    implementation used: libm's differs in the last bit for ~1 % of arguments); ``c``: the
    command ``(6, 1, 2)`` (PhysicsCommand's fields); ``x_d`` ``(n, 1, 2)``. The same operations
    in the same order as the earlier Python loop, and the product ``z @ Bt`` through the same
    BLAS gemv as numpy's: the same numbers, bit for bit (tests).
    """
    if k == 0:
        if not _finite(c, x_d):
            return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), 0.0, 0.0, -1, 0.0, 0.0
        if carry:  # state 0 is the last row's (the last call's state n, as packed)
            last = Z.shape[0] - 1
            for i in range(4, Z_SIZE):
                Z[0, i] = Z[last, i]
    z = Z[k]
    b0, b1, b2, b3 = z[10], z[11], z[12], z[13]
    if law[0] * b0 + law[1] * b1 + law[2] * b2 + law[3] * b3 < 0.0:
        z[10], z[11], z[12], z[13] = -b0, -b1, -b2, -b3
    z[2] = z[3] = 0.0
    x0, x1, v0, v1 = z[4], z[5], z[7], z[8]
    u0 = c[0, 0, 0] + c[1, 0, 0] * (x_d[k, 0, 0] - x0)
    u1 = c[0, 0, 1] + c[1, 0, 1] * (x_d[k, 0, 1] - x1)
    lo, hi = law[_P_WALL], law[_P_WALL + 1]
    wall = not (lo <= r <= hi)
    if wall:  # the reach wall: a radial spring-damper outside reach_limits
        e0, e1 = x0 / r, x1 / r
        depth = (lo - r) if r < lo else (hi - r)  # signed, inwards
        push = law[_P_WALL + 2] * depth - law[_P_WALL + 3] * (v0 * e0 + v1 * e1)
        z[0], z[1] = u0 + push * e0, u1 + push * e1
    else:
        z[0], z[1] = u0, u1
    # a human force or arm (a point alone: no), as any() of the command's floats
    human = (c[2, 0, 0] != 0.0 or c[2, 0, 1] != 0.0 or c[4, 0, 0] != 0.0 or c[4, 0, 1] != 0.0
             or c[5, 0, 0] != 0.0 or c[5, 0, 1] != 0.0)  # fmt: skip
    f0 = f1 = 0.0
    if human:
        f0 = c[2, 0, 0] + c[4, 0, 0] * (c[3, 0, 0] - x0) - c[5, 0, 0] * v0
        f1 = c[2, 0, 1] + c[4, 0, 1] * (c[3, 0, 1] - x1) - c[5, 0, 1] * v1
        z[2], z[3] = f0, f1
    t = np.dot(z, Bt)
    if armed:  # the joint barrier, if a joint is in its band: a spring-damper out of the band,
        # not projected (near a limit the joint wins over the task)
        inside = True
        for i in range(7):
            if z[17 + i] < law[_P_LOW + i] or z[17 + i] > law[_P_HIGH + i]:
                inside = False
        if not inside:
            stiffness, damping = law[_P_BARRIER], law[_P_BARRIER + 1]
            for i in range(7):
                qi = z[17 + i]
                depth = min(qi - law[_P_LOW + i], 0.0) + max(qi - law[_P_HIGH + i], 0.0)
                t[i] += -stiffness * depth - damping * (1.0 if depth != 0.0 else 0.0) * z[24 + i]
    for i in range(7):  # clipped to the torque limits
        limit = law[_P_TAU + i]
        value = t[i]
        if limit < value:
            t[i] = limit
        elif value < -limit:
            t[i] = -limit
    code = (CODE_WALL if wall else 0) + (CODE_HUMAN if human else 0)
    return (t[0], t[1], t[2], t[3], t[4], t[5], t[6]), f0, f1, code, u0, u1


@njit(cache=True, error_model="numpy")
def readout(Z, start, stop, R, out):
    """Rows ``start .. stop - 1`` of a call's trace into ``out`` ``(n, 10)``: row ``k`` is
    ``[Z[k], Z[k + 1]] @ R`` (``Z`` ``(n + 1, Z_SIZE)``, the readout ``R`` ``(2 Z_SIZE, 10)``).
    One BLAS call: a vector product for one row, a matrix product for more (their roundings may
    differ; every path of the backend reads its trace here)."""
    if stop - start == 1:
        out[start] = np.dot(Z[start : start + 2].reshape(2 * Z_SIZE), R)
        return
    pairs = np.empty((stop - start, 2 * Z_SIZE))
    for j in range(start, stop):
        pairs[j - start, :Z_SIZE] = Z[j]
        pairs[j - start, Z_SIZE:] = Z[j + 1]
    out[start:stop] = np.dot(pairs, R)


def read_trace(Z: np.ndarray, segments: list[tuple[int, np.ndarray]]) -> np.ndarray:
    """A call's trace ``(n, 10)`` from its ``n + 1`` stacked step vectors ``Z``, by
    :func:`readout` per segment: ``segments`` lists ``(first step, R)``, the readout ``R``
    (``2 Z_SIZE`` x 10) in force from that step on (a refresh inside the call starts another).

    Columns: position and velocity after the step, robot force (``F``: the caller puts ``u``
    back at the wall) and human force at its start (unit entries of ``R``: exact copies), then
    the sensed force, step ``k``'s residual ``G (M (q'_{k+1} - q'_k)/dt + g + c + D_j q'_k -
    tau_k)``.
    """
    n = Z.shape[0] - 1
    out = np.empty((n, 10))
    bounds = [k for k, _ in segments[1:]] + [n]
    for (start, R), stop in zip(segments, bounds, strict=True):
        readout(Z, start, stop, R, out)
    return out
