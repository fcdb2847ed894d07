"""The kuka backend's physics steps in one compiled call, through PyBullet's C API.

:func:`steps` is the loop of :meth:`KukaBackend._run <hri_games.envs.backends.kuka.KukaBackend>`
with its PyBullet calls made in C (:mod:`~hri_games.envs.backends.bullet_capi`): per physics step
the control law (:func:`~hri_games.envs.backends.kuka_law.control`), the human's force
(``applyExternalForce``), the torques (``setJointMotorControlArray``, TORQUE_CONTROL),
``stepSimulation``, then the state of the next step vector: the joint states, the point's link
state with its velocity and forward kinematics, and ``g + c`` (``calculateInverseDynamics``).
The C functions are those pybullet's wrappers call, with the same arguments in the same order,
but for one state request where the Python loop makes two (``getJointStates``, then
``getLinkState``: the joint states do not depend on the link state's flags), and the joint
states read from the state's arrays at the joints' indices, where ``b3GetJointState`` reads
them, without its copy of the joint's info; the numbers are the Python loop's bit for bit
(tests).

It stops and leaves the rest to the caller's Python loop where that loop does something else:

- before a step whose point is within a relative 1e-9 of the reach wall's radii (or beyond):
  the control law takes ``r = hypot(x, y)`` from Python's ``math.hypot`` (libm's differs in the
  last bit for ~1 % of arguments), which only the wall uses (``r`` inside the annulus decides
  nothing else), so steps clear of the wall are the same with either;
- after the step whose countdown reaches the refresh (``J``, ``M`` and the maps). The env's
  one-call step (:mod:`hri_games.envs.kuka_step`) makes a refresh due after its last step in C
  too: :func:`dynamics` gets ``M`` and ``J`` through the C calls of ``calculateMassMatrix`` and
  ``calculateJacobian``, and the backend's compiled maps take them (where an inertia cap acts,
  the backend's numpy path instead);
- at a non-finite input (the caller raises the error that names it), a failed PyBullet call (the
  simulator has then taken the step, the step vectors not: the backend's state stays the step
  before, as with the Python calls), or a connection closed from outside (``pybullet.disconnect``:
  its handle is checked before each run, not used).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from numba import njit

from hri_games.envs.backends.bullet_capi import (
    ACTUAL_STATE_COMPLETED,
    CONTROL_MODE_TORQUE,
    EF_WORLD_FRAME,
    INVERSE_DYNAMICS_COMPLETED,
    JACOBIAN_COMPLETED,
    MASS_MATRIX_COMPLETED,
    c_api,
    call_int,
    call_pointer,
    call_void,
    load_float64,
    load_int32,
    load_int64,
)
from hri_games.envs.backends.kuka_law import CODE_HUMAN, control

__all__ = ["API_FUNCTIONS", "CLOSED", "DONE", "FAILED", "NEAR_WALL", "NON_FINITE", "REFRESH",
           "api_table", "connection_table", "dynamics", "joint_angles", "scratch",
           "steps"]  # fmt: skip

# Why steps() returned (its third value).
DONE, REFRESH, NEAR_WALL, NON_FINITE, FAILED, CLOSED = 0, 1, 2, 3, 4, 5

# The table of steps()' int64 ``api`` argument: the handle and the address of its slot in
# pybullet's client table, the body and link, the u (velocity) and q (position) indices of
# joints 0-6, then the C functions' addresses in this order.
API_FUNCTIONS = (
    "b3SubmitClientCommandAndWaitStatus", "b3GetStatusType", "b3CanSubmitCommand",
    "b3ApplyExternalForceCommandInit", "b3ApplyExternalForce", "b3JointControlCommandInit2",
    "b3JointControlSetDesiredForceTorque", "b3InitStepSimulationCommand",
    "b3RequestActualStateCommandInit", "b3RequestActualStateCommandComputeLinkVelocity",
    "b3RequestActualStateCommandComputeForwardKinematics", "b3GetStatusActualState",
    "b3GetLinkState",
    "b3CalculateInverseDynamicsCommandInit2", "b3CalculateInverseDynamicsSetFlags",
    "b3GetStatusInverseDynamicsJointForces", "b3CalculateMassMatrixCommandInit",
    "b3CalculateMassMatrixSetFlags", "b3GetStatusMassMatrix", "b3CalculateJacobianCommandInit",
    "b3GetStatusJacobian",
)  # fmt: skip
_HANDLE, _BODY, _LINK, _DOFS, _Q_AT, _SLOT = 0, 1, 2, 3, 10, 17  # dofs and q indices: 7 each
(_SUBMIT, _STATUS_TYPE, _CAN_SUBMIT, _FORCE_INIT, _FORCE, _MOTORS_INIT, _TORQUE, _STEP_INIT,
 _STATE_INIT, _LINK_VELOCITY, _KINEMATICS, _ACTUAL_STATE, _LINK_STATE, _DYNAMICS_INIT,
 _DYNAMICS_FLAGS, _DYNAMICS_FORCES, _MASS_INIT, _MASS_FLAGS, _MASS_MATRIX, _JACOBIAN_INIT,
 _JACOBIAN) = range(18, 18 + len(API_FUNCTIONS))  # fmt: skip

# The float64 scratch: the C structs written by the API and the arrays it reads.
_STATE_ARRAYS = 0  # the addresses of the state's q and q' arrays (b3GetStatusActualState)
_LINK_STATE_AT = 8  # b3LinkState: 33 doubles (room for 40)
_LINK_X, _LINK_QUAT, _LINK_V, _LINK_W = 0, 3, 21, 24  # its COM position, orientation, velocities
# q, q', zero accelerations, g + c (the iiwa's 7 revolute joints: 7 dofs, so inverse dynamics
# writes 7 doubles), the human force and its point
_Q, _QD, _ZEROS, _GC, _HUMAN_FORCE, _HUMAN_AT = 48, 55, 62, 69, 76, 79  # 7, 7, 7, 7, 3, 3
# the refresh's: the mass matrix (7 x 7), the Jacobian's halves (3 x 7 each), the Jacobian's
# point in the link frame (3), and an int that the API writes through a pointer
_MASS, _LINEAR, _ANGULAR, _POINT, _COUNT = 82, 131, 152, 173, 176  # 49, 21, 21, 3, 1
_SCRATCH = 177
_WALL_MARGIN = 1e-9  # relative; math.hypot and libm's hypot differ by at most an ulp
_P_WALL = 4  # kuka_law's slot of the wall radii in ``law``


def api_table(handle: int, slot: int, body: int, link: int, dofs, q_indices,
              addresses) -> np.ndarray:  # fmt: skip
    """The ``api`` argument of :func:`steps`: the joints' ``dofs`` (u indices) and
    ``q_indices`` (``getJointInfo``'s), ``addresses`` in :data:`API_FUNCTIONS` order."""
    table = np.zeros(18 + len(API_FUNCTIONS), np.int64)
    table[_HANDLE], table[_SLOT], table[_BODY], table[_LINK] = handle, slot, body, link
    table[_DOFS : _DOFS + 7], table[_Q_AT : _Q_AT + 7] = dofs, q_indices
    table[18:] = addresses
    return table


def connection_table(client, client_id: int, body: int, link: int, joints) -> np.ndarray | None:
    """The ``api`` argument of :func:`steps` for the arm ``body`` (its ``link``'s point, its
    ``joints``) on the pybullet connection ``client_id`` (``client``: its ``BulletClient``), or
    None where PyBullet's C API is not found or its handle fails its check (with a warning): the
    caller then steps through pybullet's Python functions."""
    api = c_api()
    if api is None:
        return None
    try:
        handle = api.handle(client_id, body, len(joints))
    except RuntimeError as err:  # a client table that is not what it seems: stay in Python
        # stacklevel 3: the warning names the line that built the backend
        warnings.warn(f"{err}; the kuka backend calls pybullet's Python functions instead",
                      RuntimeWarning, stacklevel=3)  # fmt: skip
        return None
    info = [client.getJointInfo(body, j) for j in joints]
    dofs, q_indices = [i[4] for i in info], [i[3] for i in info]  # the u and q indices
    addresses = [api.address(name) for name in API_FUNCTIONS]
    return api_table(handle, api.slot(client_id), body, link, dofs, q_indices, addresses)


def scratch(point) -> np.ndarray:
    """The ``buffers`` argument of :func:`steps` and :func:`dynamics` (its zero accelerations
    stay zero), with the Jacobian's ``point`` (3, in the link frame)."""
    buffers = np.zeros(_SCRATCH)
    buffers[_POINT : _POINT + 3] = point
    return buffers


@njit(cache=True, error_model="numpy")
def steps(Z, k, n, countdown, command, x_d, Bt, law, armed, carry, api, buffers):
    """Physics steps ``k, k + 1, ...`` of ``n`` (module docstring): ``Z``, ``command``, ``x_d``,
    ``Bt``, ``law``, ``armed``, ``carry`` as :func:`~hri_games.envs.backends.kuka_law.control`
    takes them; ``countdown``: steps to the next refresh. Returns ``(k, countdown, why)``:
    the next step to take, the countdown then, and :data:`DONE`, :data:`REFRESH`,
    :data:`NEAR_WALL`, :data:`NON_FINITE` or :data:`CLOSED` (step ``k`` not taken; a refresh
    overdue at the start, after one that failed: :data:`REFRESH` first) or :data:`FAILED` (a
    PyBullet call failed in step ``k``, after its ``stepSimulation``)."""
    h, body, link = api[_HANDLE], np.int32(api[_BODY]), np.int32(api[_LINK])
    if load_int64(api[_SLOT]) != h:  # closed from outside: the handle would be freed memory
        return k, countdown, CLOSED
    if countdown <= 0:  # overdue (the last refresh failed): the caller's, before any step
        return k, countdown, REFRESH
    memory = buffers.ctypes.data  # the scratch's address; the C API's structs and arrays in it
    arrays, link_state = memory + 8 * _STATE_ARRAYS, memory + 8 * _LINK_STATE_AT
    q, qd, zeros = memory + 8 * _Q, memory + 8 * _QD, memory + 8 * _ZEROS
    gc, force, point = memory + 8 * _GC, memory + 8 * _HUMAN_FORCE, memory + 8 * _HUMAN_AT
    lo, hi = law[_P_WALL] * (1.0 + _WALL_MARGIN), law[_P_WALL + 1] * (1.0 - _WALL_MARGIN)
    submit, seven, one = api[_SUBMIT], np.int32(7), np.int32(1)
    while k < n:
        z = Z[k]
        # state 0 of a carried call is still in the last row (control() copies it)
        x = Z[Z.shape[0] - 1] if k == 0 and carry else z
        r = math.hypot(x[4], x[5])
        if not lo < r < hi:  # near the wall or beyond: the caller's step (r as Python's)
            return k, countdown, NEAR_WALL
        applied, f0, f1, code, _, _ = control(Z, k, r, command, x_d, Bt, law, armed, carry)
        if code < 0:
            return k, countdown, NON_FINITE
        if code & CODE_HUMAN:  # applyExternalForce(body, link, (f0, f1, 0), x, WORLD_FRAME)
            buffers[_HUMAN_FORCE], buffers[_HUMAN_FORCE + 1] = f0, f1
            buffers[_HUMAN_FORCE + 2] = 0.0
            buffers[_HUMAN_AT], buffers[_HUMAN_AT + 1], buffers[_HUMAN_AT + 2] = z[4], z[5], z[6]
            cmd = call_pointer(api[_FORCE_INIT], (h,))
            call_void(api[_FORCE], (cmd, body, link, force, point, np.int32(EF_WORLD_FRAME)))
            call_pointer(submit, (h, cmd))
        # setJointMotorControlArray(body, joints, TORQUE_CONTROL, forces=applied)
        cmd = call_pointer(api[_MOTORS_INIT], (h, body, np.int32(CONTROL_MODE_TORQUE)))
        for j in range(7):
            call_int(api[_TORQUE], (cmd, np.int32(api[_DOFS + j]), applied[j]))
        call_pointer(submit, (h, cmd))
        if call_int(api[_CAN_SUBMIT], (h,)):  # stepSimulation, as its wrapper
            call_pointer(submit, (h, call_pointer(api[_STEP_INIT], (h,))))
        # getJointStates(body, range(7)) and getLinkState(body, link, computeLinkVelocity=1,
        # computeForwardKinematics=1) from one state request: the joint states do not depend on
        # the flags (the Python loop's two requests give the same numbers, tests). The joint
        # states as b3GetJointState reads them, entry q index of the state's q array, u index
        # of its q' array, without its copy of the joint's info per joint (~1 us a step)
        cmd = call_pointer(api[_STATE_INIT], (h, body))
        call_int(api[_LINK_VELOCITY], (cmd, one))
        call_int(api[_KINEMATICS], (cmd, one))
        status = call_pointer(submit, (h, cmd))
        if call_int(api[_STATUS_TYPE], (status,)) != ACTUAL_STATE_COMPLETED:
            return k, countdown, FAILED
        if not call_int(api[_ACTUAL_STATE], (status, 0, 0, 0, 0, arrays, arrays + 8, 0)):
            return k, countdown, FAILED
        q_array, qd_array = load_int64(arrays), load_int64(arrays + 8)
        for j in range(7):
            buffers[_Q + j] = load_float64(q_array + 8 * api[_Q_AT + j])
            buffers[_QD + j] = load_float64(qd_array + 8 * api[_DOFS + j])
        if not call_int(api[_LINK_STATE], (h, status, link, link_state)):
            return k, countdown, FAILED
        # calculateInverseDynamics(body, q, q', 0, flags=0): g + c
        cmd = call_pointer(api[_DYNAMICS_INIT], (h, body, q, seven, qd, zeros, seven))
        call_void(api[_DYNAMICS_FLAGS], (cmd, np.int32(0)))
        status = call_pointer(submit, (h, cmd))
        if call_int(api[_STATUS_TYPE], (status,)) != INVERSE_DYNAMICS_COMPLETED:
            return k, countdown, FAILED
        call_int(api[_DYNAMICS_FORCES], (status, 0, 0, gc))
        # the next step vector's state: x, x', quat, omega, q, q', 1, g + c, tau (slots 4-45)
        nz, s = Z[k + 1], _LINK_STATE_AT
        for i in range(3):
            nz[4 + i], nz[7 + i] = buffers[s + _LINK_X + i], buffers[s + _LINK_V + i]
            nz[14 + i] = buffers[s + _LINK_W + i]
        for i in range(4):
            nz[10 + i] = buffers[s + _LINK_QUAT + i]
        for j in range(7):
            nz[17 + j], nz[24 + j] = buffers[_Q + j], buffers[_QD + j]
            nz[32 + j], nz[39 + j] = buffers[_GC + j], applied[j]
        nz[31] = 1.0
        k += 1
        countdown -= 1
        if countdown <= 0:
            return k, countdown, REFRESH
    return k, countdown, DONE


@njit(cache=True, error_model="numpy")
def dynamics(api, buffers, M, J) -> bool:
    """The mass matrix ``M`` (7 x 7) and the point's Jacobian ``J`` (6 x 7, ``[J_v; J_omega]``) at
    the joint angles of the last step (the scratch's ``q``): ``calculateMassMatrix(body, q)`` and
    ``calculateJacobian(body, link, point, q, 0, 0)``, the C calls of pybullet's wrappers in
    their order, read as they read them (row ``r``, column ``c`` at ``r * 7 + c``). False, with
    ``M`` and ``J`` undefined, where a call failed or the connection was closed (the caller's
    Python calls then raise their errors)."""
    h, body, link = api[_HANDLE], np.int32(api[_BODY]), np.int32(api[_LINK])
    if load_int64(api[_SLOT]) != h:
        return False
    memory = buffers.ctypes.data
    q, zeros, count = memory + 8 * _Q, memory + 8 * _ZEROS, memory + 8 * _COUNT
    submit, status_type = api[_SUBMIT], api[_STATUS_TYPE]
    cmd = call_pointer(api[_MASS_INIT], (h, body, q, np.int32(7)))
    call_void(api[_MASS_FLAGS], (cmd, np.int32(0)))
    status = call_pointer(submit, (h, cmd))
    if call_int(status_type, (status,)) != MASS_MATRIX_COMPLETED:
        return False
    buffers[_COUNT] = 0.0
    call_int(api[_MASS_MATRIX], (h, status, count, 0))  # the dof count first, as the wrapper
    if load_int32(count) != 7:
        return False
    call_int(api[_MASS_MATRIX], (h, status, 0, memory + 8 * _MASS))
    cmd = call_pointer(api[_JACOBIAN_INIT], (h, body, link, memory + 8 * _POINT, q, zeros, zeros))
    status = call_pointer(submit, (h, cmd))
    if call_int(status_type, (status,)) != JACOBIAN_COMPLETED:
        return False
    buffers[_COUNT] = 0.0
    call_int(api[_JACOBIAN], (status, count, 0, 0))
    if load_int32(count) != 7:
        return False
    call_int(api[_JACOBIAN], (status, 0, memory + 8 * _LINEAR, memory + 8 * _ANGULAR))
    for i in range(7):
        for j in range(7):
            M[i, j] = buffers[_MASS + 7 * i + j]
    for i in range(3):
        for j in range(7):
            J[i, j] = buffers[_LINEAR + 7 * i + j]
            J[3 + i, j] = buffers[_ANGULAR + 7 * i + j]
    return True


@njit(cache=True)
def joint_angles(buffers):
    """The last step's joint angles in the scratch (a view)."""
    return buffers[_Q : _Q + 7]
