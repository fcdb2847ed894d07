"""A thin PyBullet simulator wrapper, and the operational-space helpers an arm controller uses.

:class:`BulletSim` follows the physics-composition pattern of panda-gym and dm_control:
exactly one :class:`pybullet_utils.bullet_client.BulletClient` per instance (never the global
``pybullet`` module state), the timestep, a name -> body registry, typed getters returning copies,
state snapshots for fast resets, and a headless render. Bodies and controllers (``kuka.py``)
compose it; a controller's hot loop may bind :attr:`BulletSim.client` methods once to avoid the
per-call overhead of ``BulletClient.__getattr__``.

:func:`task_maps`, :func:`capped_inverse` and :func:`quaternion_error` are arm-agnostic numpy
(operational-space control, Khatib 1987); they live here to keep ``kuka.py`` small.

PyBullet is imported lazily, so importing :mod:`hri_games.envs.backends` does not require it.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
import tempfile
import weakref
from typing import Any

import numpy as np
from scipy.linalg import lapack

from hri_games._validation import check_positive_scalar

__all__ = ["BulletSim", "capped_inverse", "gui_owner", "quaternion_error", "task_maps"]


@contextlib.contextmanager
def _quiet_c_output():
    """Hold back what is written to file descriptors 1 and 2 (C-level prints included).

    PyBullet prints its build-time banner on import (stderr) and ``argv[0]=`` on every connect
    (stdout) with C's stdio, which bypasses ``sys.stdout``/``sys.stderr``: both would cut
    through a progress bar. The output goes to an anonymous temporary file, dropped on success
    and copied to stderr if the block raises (a failed GUI connect says why there). Python's
    and C's buffers are flushed at both ends, so nothing printed outside the block is lost or
    held back.
    """
    _flush_python_streams()
    try:
        saved = [os.dup(1), os.dup(2)]
    except OSError:  # a process without the standard descriptors: nothing to hold back
        yield
        return
    try:
        with tempfile.TemporaryFile() as capture:
            try:
                for fd in (1, 2):
                    os.dup2(capture.fileno(), fd)
                yield
            except BaseException:
                _restore(saved)
                capture.seek(0)
                held = capture.read().decode(errors="replace")
                if held.strip():
                    sys.stderr.write(held)
                raise
            _restore(saved)
    finally:
        for fd in saved:
            os.close(fd)


def _flush_python_streams() -> None:
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(AttributeError, OSError, ValueError):
            stream.flush()


def _restore(saved: list[int]) -> None:
    """Flush C's buffers into the capture, then put the original descriptors back."""
    _flush_c_stdio()
    _flush_python_streams()
    for fd, original in zip((1, 2), saved, strict=True):
        os.dup2(original, fd)


def _flush_c_stdio() -> None:
    """``fflush(NULL)``: C's stdout is block-buffered when it is not a terminal."""
    with contextlib.suppress(Exception):
        ctypes.CDLL(None).fflush(None)


def _import_pybullet():
    try:
        with _quiet_c_output():
            import pybullet
            import pybullet_data
            from pybullet_utils import bullet_client
    except ImportError as err:  # pragma: no cover - pybullet is a declared dependency
        raise ImportError(
            "the kuka backend needs PyBullet: pip install pybullet (a dependency of hri-games)"
        ) from err
    return pybullet, pybullet_data, bullet_client


# PyBullet allows one GUI connection per process ("Only one local in-process GUI/GUI_SERVER
# connection allowed"): the simulator holding it, checked before connecting.
_gui_owner: weakref.ref | None = None


def gui_owner() -> BulletSim | None:
    """The open simulator holding this process's PyBullet GUI, or None."""
    sim = _gui_owner() if _gui_owner is not None else None
    return sim if sim is not None and sim.connected else None


def _claim_gui(sim: BulletSim) -> None:
    global _gui_owner
    if gui_owner() is not None:
        raise RuntimeError(
            "render_mode='human': PyBullet allows only one GUI window per process, and another "
            "kuka env with render_mode='human' still holds it; close that env first "
            "(env.close()) or create this one with render_mode='rgb_array' (or None)"
        )
    _gui_owner = weakref.ref(sim)


def _release_gui(sim: BulletSim) -> None:
    global _gui_owner
    if _gui_owner is not None and _gui_owner() is sim:
        _gui_owner = None


class BulletSim:
    """One PyBullet physics client with a fixed timestep.

    Args:
        physics_dt: simulator timestep in s (``setTimeStep``).
        render_gui: open the OpenGL GUI instead of the headless ``DIRECT`` server.
        gravity: world Z gravity in m/s^2.
    """

    def __init__(self, physics_dt: float, render_gui: bool = False, gravity: float = -9.81):
        self.physics_dt = check_positive_scalar(physics_dt, "physics_dt")
        pb, pybullet_data, bullet_client = _import_pybullet()
        self.pb = pb  # the module, for its constants only (never its global client)
        mode = pb.GUI if render_gui else pb.DIRECT
        self._connected = False
        if render_gui:
            _claim_gui(self)  # before connecting: PyBullet's own refusal names no cause
        try:
            with _quiet_c_output():
                self._client = bullet_client.BulletClient(connection_mode=mode)
        except BaseException:
            _release_gui(self)
            raise
        self._connected = True
        self._client.setAdditionalSearchPath(pybullet_data.getDataPath())
        self._client.setTimeStep(self.physics_dt)
        self.gravity = float(gravity)
        self._client.setGravity(0.0, 0.0, self.gravity)
        self._bodies: dict[str, int] = {}
        self._states: set[int] = set()

    # -- lifecycle -------------------------------------------------------------------------
    @property
    def client(self):
        """The underlying ``BulletClient`` (for hot loops); raises once closed."""
        if not self._connected:
            raise RuntimeError("the PyBullet client of this simulator is closed")
        return self._client

    @property
    def connected(self) -> bool:
        """True until :meth:`close`."""
        return self._connected

    @property
    def client_id(self) -> int:
        """The physics client id (``-1`` once closed)."""
        return self._client._client if self._connected else -1

    def close(self) -> None:
        """Disconnect the client; a second call does nothing."""
        if self._connected:
            self._connected = False
            self._states.clear()
            _release_gui(self)
            self._client.disconnect()

    def __del__(self):  # pragma: no cover - best effort when the owner forgot close()
        with contextlib.suppress(Exception):
            self.close()

    # -- bodies ----------------------------------------------------------------------------
    def load_urdf(self, name: str, filename: str, **kwargs: Any) -> int:
        """Load a URDF (path relative to ``pybullet_data`` or absolute) and register ``name``."""
        if name in self._bodies:
            raise ValueError(f"a body named {name!r} is already loaded")
        body = self.client.loadURDF(filename, **kwargs)
        self._bodies[name] = body
        return body

    def body(self, name: str) -> int:
        """The body id registered as ``name``."""
        try:
            return self._bodies[name]
        except KeyError:
            raise KeyError(f"no body named {name!r}; loaded: {sorted(self._bodies)}") from None

    @property
    def bodies(self) -> dict[str, int]:
        """A copy of the name -> body id registry."""
        return dict(self._bodies)

    # -- typed getters (copies) ------------------------------------------------------------
    def joint_positions(self, name: str, joints) -> np.ndarray:
        """Joint positions (rad) of ``joints`` of body ``name``."""
        states = self.client.getJointStates(self.body(name), list(joints))
        return np.array([s[0] for s in states], dtype=float)

    def joint_velocities(self, name: str, joints) -> np.ndarray:
        """Joint velocities (rad/s) of ``joints`` of body ``name``."""
        states = self.client.getJointStates(self.body(name), list(joints))
        return np.array([s[1] for s in states], dtype=float)

    def link_position(self, name: str, link: int) -> np.ndarray:
        """World position (m) of the centre of mass of ``link``."""
        state = self.client.getLinkState(self.body(name), link, computeForwardKinematics=1)
        return np.array(state[0], dtype=float)

    def link_orientation(self, name: str, link: int) -> np.ndarray:
        """World orientation quaternion ``(x, y, z, w)`` of ``link``'s inertial frame."""
        state = self.client.getLinkState(self.body(name), link, computeForwardKinematics=1)
        return np.array(state[1], dtype=float)

    def link_velocity(self, name: str, link: int) -> tuple[np.ndarray, np.ndarray]:
        """World linear (m/s, of the centre of mass) and angular (rad/s) velocity of ``link``."""
        state = self.client.getLinkState(
            self.body(name), link, computeLinkVelocity=1, computeForwardKinematics=1
        )
        return np.array(state[6], dtype=float), np.array(state[7], dtype=float)

    def reset_joints(self, name: str, joints, positions, velocities=None) -> None:
        """Teleport ``joints`` to ``positions`` (rad) with ``velocities`` (rad/s, default 0)."""
        body, client = self.body(name), self.client
        velocities = np.zeros(len(positions)) if velocities is None else velocities
        for j, q, qd in zip(joints, positions, velocities, strict=True):
            client.resetJointState(body, int(j), float(q), float(qd))

    def inverse_kinematics(
        self, name: str, link: int, position, orientation, rest_posture, tolerance: float
    ) -> np.ndarray:
        """Place the centre of mass of ``link`` at ``position`` with ``orientation`` (x, y, z, w).

        PyBullet's IK seeded with ``rest_posture``, refined by Newton steps on the 6-D pose error
        with a nullspace step towards ``rest_posture`` (so the solution is the one closest to it,
        where a posture spring has no nullspace component). All joints are movable ones, kept
        inside their limits. Leaves the body there at rest; raises ValueError if the residual
        does not fall below ``tolerance`` (m and rad). The centre of mass, because PyBullet
        reports it in double precision (link frame origins come in single precision).
        """
        client, body = self.client, self.body(name)
        joints = list(range(client.getNumJoints(body)))
        lo, hi = (np.array([client.getJointInfo(body, j)[i] for j in joints]) for i in (8, 9))
        com = list(client.getDynamicsInfo(body, link)[3])  # Jacobian point, link frame
        target, rest, zeros = (
            np.asarray(position, float),
            np.asarray(rest_posture),
            [0.0] * len(joints),
        )
        q = client.calculateInverseKinematics(
            body, link, target.tolist(), list(orientation),
            lowerLimits=lo.tolist(), upperLimits=hi.tolist(), jointRanges=(hi - lo).tolist(),
            restPoses=rest.tolist(), maxNumIterations=200, residualThreshold=1e-10,
        )  # fmt: skip
        for _ in range(50):
            self.reset_joints(name, joints, q)
            state = client.getLinkState(body, link, computeForwardKinematics=1)
            err = np.concatenate([target - state[0], quaternion_error(orientation, state[1])])
            lin, ang = client.calculateJacobian(body, link, com, list(q), zeros, zeros)
            J = np.array(lin + ang)
            J_pinv = np.linalg.pinv(J)
            swivel = (np.eye(len(joints)) - J_pinv @ J) @ (rest - q)
            if max(np.max(np.abs(err)), np.max(np.abs(swivel))) < tolerance:
                return np.asarray(q, dtype=float)
            q = np.clip(np.asarray(q) + J_pinv @ err + swivel, lo, hi)
        raise ValueError(f"no pose within {tolerance:g} (residual {np.max(np.abs(err)):.3g})")

    # -- snapshots -------------------------------------------------------------------------
    def save_state(self) -> int:
        """Snapshot the whole world in memory (``saveState``); returns its id."""
        state = self.client.saveState()
        self._states.add(state)
        return state

    def restore_state(self, state: int) -> None:
        """Restore a snapshot taken by :meth:`save_state` of this simulator."""
        if state not in self._states:
            raise ValueError(f"state {state} was not saved by this simulator (or was removed)")
        self.client.restoreState(stateId=state)

    def remove_state(self, state: int) -> None:
        """Free a snapshot."""
        if state in self._states:
            self._states.discard(state)
            self.client.removeState(state)

    # -- stepping and rendering ------------------------------------------------------------
    def set_gravity(self, gravity: float) -> None:
        """World Z gravity in m/s^2 (``setGravity``)."""
        self.gravity = float(gravity)
        self.client.setGravity(0.0, 0.0, self.gravity)

    def step(self) -> None:
        """One physics step of :attr:`physics_dt`."""
        self.client.stepSimulation()

    def render(
        self,
        width: int,
        height: int,
        target=(0.35, 0.0, 0.3),
        distance: float = 1.5,
        yaw: float = 25.0,
        pitch: float = -30.0,
        fov_deg: float = 50.0,
    ) -> np.ndarray:
        """An ``(height, width, 3)`` uint8 RGB image from the headless TinyRenderer."""
        for value, label in ((width, "width"), (height, "height")):
            if int(value) != value or value < 1:
                raise ValueError(f"{label} must be a positive integer, got {value!r}")
        width, height = int(width), int(height)
        client = self.client
        view = client.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=list(target),
            distance=distance,
            yaw=yaw,
            pitch=pitch,
            roll=0.0,
            upAxisIndex=2,
        )
        proj = client.computeProjectionMatrixFOV(
            fov=fov_deg, aspect=width / height, nearVal=0.05, farVal=10.0
        )
        _, _, rgba, _, _ = client.getCameraImage(
            width, height, view, proj, renderer=self.pb.ER_TINY_RENDERER
        )
        rgba = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)
        return np.ascontiguousarray(rgba[:, :, :3])


# -- operational-space helpers (numpy only) --------------------------------------------------
def quaternion_error(target, current) -> tuple[float, float, float]:
    """Rotation vector (small-angle form) of ``target * current^-1``, world frame, (x, y, z, w).

    Plain floats: this runs every physics step, where numpy's per-call cost dominates.
    """
    ax, ay, az, aw = target
    bx, by, bz, bw = -current[0], -current[1], -current[2], current[3]
    w = aw * bw - ax * bx - ay * by - az * bz
    s = 2.0 if w >= 0.0 else -2.0  # the short way round
    return (
        s * (aw * bx + ax * bw + ay * bz - az * by),
        s * (aw * by - ax * bz + ay * bw + az * bx),
        s * (aw * bz + ax * by - ay * bx + az * bw),
    )


_EYE: dict[int, np.ndarray] = {}  # identity matrices by size, never written to


def _eye(n: int) -> np.ndarray:
    eye = _EYE.get(n)
    if eye is None:
        eye = _EYE[n] = np.eye(n)
        eye.flags.writeable = False
    return eye


def capped_inverse(L_inv: np.ndarray, max_inertia: float) -> np.ndarray:
    """``L_inv^-1`` of a symmetric ``J M^-1 J'`` with its eigenvalues capped at ``max_inertia``.

    A damped inverse: near a singularity ``J M^-1 J'`` loses rank and the operational-space
    inertia diverges; the cap keeps the maps built on it bounded and is inactive elsewhere. Raw
    LAPACK because ``numpy.linalg`` costs several microseconds a call on these small systems.
    """
    inverse, info = lapack.dposv(L_inv, _eye(L_inv.shape[0]))[1:]
    # the trace bounds the largest eigenvalue: below the cap, no eigenvalue is capped
    if info == 0 and inverse.trace() <= max_inertia:  # the common case
        return inverse
    w, V, info = lapack.dsyevd(L_inv)
    if info != 0:  # pragma: no cover - symmetric eigenproblems of this size converge
        w, V = np.linalg.eigh(L_inv)
    return (V / np.maximum(w, 1.0 / max_inertia)) @ V.T


def task_maps(M: np.ndarray, J: np.ndarray, free: int, max_inertia: float) -> dict:
    """Torque maps of a task whose first ``free`` rows are force-driven and the rest held.

    With ``A = M^-1 J'``, ``Lam = (J A)^-1`` and, for the held rows ``c``, ``Lam_c = (J_c A_c)^-1``:

    - ``T_F = N_c' J_f'``: a force on the free rows, applied in the dynamically consistent
      nullspace ``N_c' = I - J_c' Lam_c A_c'`` of the held rows (no held-row acceleration);
    - ``T_c = J_c' Lam_c``: acceleration of the held rows -> torque;
    - ``P = I - J' Lam A'``: nullspace projector of the whole task (posture torques);
    - ``G``: the free rows of ``Jbar' = Lam A'`` (joint torque -> task wrench, for sensing).

    Computed as ``T_F = J_f' - T_c (J_c A_f)`` (``A_c' J_f' = J_c M^-1 J_f'``, a block of
    ``J A``): the fewest small products, since this runs at every refresh of the controller.
    """
    A, info = lapack.dposv(M, J.T)[1:]
    if info != 0:  # pragma: no cover - a URDF's mass matrix is positive definite
        A = np.linalg.solve(M, J.T)
    L_inv = J @ A
    JbarT = capped_inverse(L_inv, max_inertia) @ A.T
    T_c = J[free:].T @ capped_inverse(L_inv[free:, free:], max_inertia)
    return {
        "T_F": J[:free].T - T_c @ L_inv[free:, :free],
        "T_c": T_c,
        "P": _eye(M.shape[0]) - J.T @ JbarT,
        "G": JbarT[:free],
    }
