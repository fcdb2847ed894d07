"""PyBullet KUKA LBR iiwa backend: a torque-controlled arm renders the planar impedance (1).

``kuka_iiwa/model.urdf`` (pybullet_data, its inertias) on a fixed base at the world origin, one
headless :class:`~hri_games.envs.backends.bullet.BulletSim` per backend. The end-effector point is
the centre of mass of ``lbr_iiwa_link_7`` (PyBullet's "link world position"); it moves in the
horizontal plane ``z = plane_height`` (0.55 m) with the tool held pointing down. Plane coordinates
are the world X, Y in m. Options: :class:`~hri_games.envs.backends.kuka_options.KukaOptions`.

Control law, every physics step (joint-torque Cartesian impedance, operational-space form; task
rows ``[x, y | z, rot]``, the first two force-driven, the other four held)::

    tau  = g + c           calculateInverseDynamics(q, q', 0), fresh every step
         + T_F F_xy        T_F = N_c' J_xy': the force acts in the dynamically consistent
                           nullspace of the hold, so it neither lifts nor tilts the tool
         + T_c a_c         T_c = J_c' Lam_c, a_c = w_c^2 [h - z; e_rot] - 2 zeta w_c [z'; omega]
         + P tau_0         P = I - J' Jbar', tau_0 = K_q (q_rest - q) - D_q q' (elbow swivel)
    F_xy = u - (C_d + added_damping) x',   u = robot_force + robot_stiffness (x_d - x)  (base.py)

then clipped to the LBR iiwa 14 torque limits. So the plane sees model (1)'s force law with its
damping ``C_d``, but the arm's own inertia (``Lam_xy``, 3 to 9 kg here, not ``M_d = 3 g``): **this
mismatch is intended** (model (1) is the designer's model, not the plant). With ``C_d = 10 N s/m``
the arm is lightly damped (damping ratio ~0.1 at 300 N/m), unlike model (1) (ratio ~5);
``added_damping`` can add more. Not compensated: the ``(dJ/dt) q'`` term (small at hand speeds).
Multi-rate, as on real arms: ``J``, ``M`` and the maps every ``inertia_refresh_steps`` (10 ms),
the state and ``g + c`` every step.

Near the limits of the arm two guards act, neither part of ``u``: a radial *reach wall*
(spring-damper) keeps the point inside the comfortably reachable annulus ``reach_limits`` (``r``
in [0.36, 0.74] m from the base axis at this height), and a joint-space barrier keeps each joint
``joint_limit_margin`` inside its limits; near a singularity ``Lam`` is capped.

Human force, every physics step: ``f = human_force + human_stiffness (human_point - x) -
human_damping x'`` on link 7 at the point (``applyExternalForce``, WORLD_FRAME).

Sensed force (``StepTrace.sensed_force``): a joint-torque estimate, as the iiwa's torque sensors
give: step ``k``'s dynamics residual ``M (q'_{k+1} - q'_k)/dt + g + c + D_j q'_k - tau_k`` (that
is ``J' w_ext``) mapped to the plane by ``G = Jbar'_xy``. Rounding at rest; in transients 0.2 % of
a force step, 1 % of a human arm's fast pull. No sensor noise here: the env adds it.

Batched contract (:class:`~hri_games.envs.backends.base.Backend`) with ``N = num_envs = 1``: one
arm per PyBullet client; commands and states ``(1, 2)``, ``x_d`` and the trace ``(n, 1, 2)``. The
physics steps go through PyBullet's C API where it is found (option ``c_api``,
:mod:`~hri_games.envs.backends.kuka_steps`), else through pybullet's Python functions: the same
numbers bit for bit.

Limitation: the workspace box x in [0.15, 0.8], y in [-0.5, 0.5] is not all reachable with the
tool pointing down (its corners are 0.94 m out, and r < 0.34 m needs the elbow beyond its limit):
the reach wall stops the point at the annulus, inside the box.

Design notes and measurements (the PyBullet calls per step and why, the compiled law, the C API
path, the sensed force's accuracy, timings): ``docs/kuka_backend.md``.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import fields
from math import hypot
from struct import Struct
from typing import TYPE_CHECKING, Any

import numpy as np

from hri_games._validation import check_positive_scalar
from hri_games.envs.backends import kuka_law, kuka_steps
from hri_games.envs.backends.base import Backend, PhysicsCommand, StepTrace
from hri_games.envs.backends.bullet import BulletSim
from hri_games.envs.backends.kuka_inputs import (
    one_row,
    raise_non_finite,
    unpack_command,
    unpack_packed,
    unpack_x_d,
)
from hri_games.envs.backends.kuka_law import (
    CODE_HUMAN,
    CODE_WALL,
    Z_GC,
    Z_SIZE,
    Z_V,
    Z_X,
)
from hri_games.envs.backends.kuka_options import IIWA14_TORQUE_LIMITS, KukaOptions
from hri_games.envs.entry_points import entry_point
from hri_games.model import ImpedanceModel

if TYPE_CHECKING:
    from hri_games.envs.references import Window

__all__ = ["EE_LINK", "IIWA14_TORQUE_LIMITS", "KukaBackend", "KukaOptions"]

URDF = "kuka_iiwa/model.urdf"
EE_LINK = 6  # lbr_iiwa_link_7
# The simulator's state (x, x', quat, omega, q, q', 1, g + c, tau: slots 4-45) packed into a
# row of Z from the tuples it returns, raw bytes in one C call (native float64)
_PACK_STATE: Any = Struct("=42d").pack_into  # Any: numpy's stubs do not say arrays are buffers
_UNPACK_STATE: Any = Struct("=42d").unpack_from  # and back (Z[k]'s state as the tuples)
_STATE_OFFSET, _ROW_BYTES = 4 * 8, Z_SIZE * 8
_COMMAND_SHAPE, _COMMAND_STRIDES = (6, 1, 2), (16, 16, 8)  # the env's (6, 1, 2), C order
_X_D_ROW, _X_D_STRIDES = (1, 2), (16, 16, 8)  # x_d (n, 1, 2), C order
_T0, _T1, _T2, _T3, _T4 = ((slice(None), slice(None), i) for i in range(5))  # trace fields
_FLOAT = np.dtype(np.float64)
_ANNULUS_CACHE: dict[tuple, tuple[float, float]] = {}


class KukaBackend(Backend):
    """The KUKA LBR iiwa in PyBullet as a planar :class:`Backend` (module docstring).

    Args:
        physics_dt: physics step in s (``setTimeStep``).
        impedance: the designer's model (1); its damping ``C_d`` is rendered in the plane.
        render_gui: open the PyBullet GUI instead of the headless DIRECT server.
        **options: :class:`~hri_games.envs.backends.kuka_options.KukaOptions` fields; unknown
            names raise TypeError.
    """

    m = 2
    num_envs = 1  # the batch size of the batched contract: one arm per PyBullet client

    def __init__(
        self, physics_dt: float, impedance: ImpedanceModel, render_gui: bool = False, **options
    ):
        self.physics_dt = check_positive_scalar(physics_dt, "physics_dt")
        if not isinstance(impedance, ImpedanceModel):
            raise TypeError(f"impedance must be an ImpedanceModel, got {type(impedance).__name__}")
        if impedance.m != self.m:
            raise ValueError(f"impedance must have m = {self.m} axes, got m = {impedance.m}")
        unknown = sorted(set(options) - {f.name for f in fields(KukaOptions)})
        if unknown:
            valid = sorted(f.name for f in fields(KukaOptions))
            raise TypeError(f"unknown KukaBackend options {unknown}; valid: {valid}")
        self.options = opt = KukaOptions(**options)
        self.impedance = impedance
        C = np.asarray(impedance.damping, dtype=float) + opt.added_damping * np.eye(self.m)
        self._C = tuple(map(tuple, C.tolist()))
        self.sim = BulletSim(self.physics_dt, render_gui=render_gui)
        try:
            self._build()
            self.reach_limits = opt.reach_limits or self._reachable_annulus()
            self._r_lo, self._r_hi = self.reach_limits
            sim, pb = self.sim, self.sim.pb  # pb: the module, its functions take the client id
            self._law = np.array(  # kuka_law.control's constants (its _P_* slots)
                (*self._orientation, self._r_lo, self._r_hi, opt.wall_stiffness,
                 opt.wall_damping, opt.joint_limit_stiffness, opt.joint_limit_damping,
                 *opt.torque_limits, *self._soft[0], *self._soft[1]), _FLOAT,
            )  # fmt: skip
            self._loop_constants = (  # simulate()'s locals, unpacked from one tuple
                self._body, self._joints, sim.client_id, pb.setJointMotorControlArray,
                pb.stepSimulation, pb.applyExternalForce, self._torque_mode, self._world_frame,
                pb.getJointStates, pb.getLinkState, pb.calculateInverseDynamics,
                tuple(self._zeros), self._Bt, self._law,
            )  # fmt: skip
            # the C API's table for this arm's connection; None: pybullet's Python functions
            self._api = kuka_steps.connection_table(
                sim.client, sim.client_id, self._body, EE_LINK, self._joints
            ) if opt.c_api else None  # fmt: skip
            self._buffers = kuka_steps.scratch(self._com)
            self.reset(np.array([opt.home_position]), np.zeros((1, self.m)))
        except BaseException:
            self.sim.close()
            raise

    def __getstate__(self) -> dict:
        """A copy (pickle, cloudpickle, deepcopy: what SuperSuit's vector envs make) is a new
        arm in a PyBullet client of its own, in the same joint state: a simulator does not
        pickle, and a copy that kept this one's client id would step the same simulation."""
        self._sync_state()
        options = {f.name: getattr(self.options, f.name) for f in fields(KukaOptions)}
        # the joint state, and the multi-rate law's maps and clock as they stand
        law = (self._countdown, self._Bt.copy(), self._readout, self._limits_armed, self._tau)
        return {"_copy_of": (self.physics_dt, self.impedance, options, self._q, self._qd, law)}

    def __setstate__(self, state: dict) -> None:
        physics_dt, impedance, options, q, qd, law = state["_copy_of"]
        KukaBackend.__init__(self, physics_dt, impedance, **options)  # headless, at home
        self.sim.reset_joints("arm", self._joints, q, qd)
        self._observe()  # the pose, velocities and g + c of that state, from the simulator
        self._countdown, Bt, self._readout, self._limits_armed, self._tau = law
        self._Bt[:] = Bt  # in place: the loop's constants hold this array

    # -- construction ----------------------------------------------------------------------
    def _build(self) -> None:
        opt, sim, pb, client = self.options, self.sim, self.sim.pb, self.sim.client
        if opt.ground_plane:
            sim.load_urdf("plane", "plane.urdf")
        body = sim.load_urdf("arm", URDF, useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE)
        self._body, self._joints = body, list(range(client.getNumJoints(body)))
        if len(self._joints) != 7:  # pragma: no cover - the loop is written for the iiwa's 7
            raise RuntimeError(f"{URDF} has {len(self._joints)} joints, the backend expects 7")
        info = [client.getJointInfo(body, j) for j in self._joints]
        self.joint_lower = np.array([i[8] for i in info])
        self.joint_upper = np.array([i[9] for i in info])
        self._soft = (
            self.joint_lower + opt.joint_limit_margin,
            self.joint_upper - opt.joint_limit_margin,
        )
        # The per-step limit check is armed (at a refresh) when a joint could enter the band
        # before the next refresh at the URDF's 10 rad/s joint speed limit.
        self._arm_band = opt.joint_limit_margin + 10.0 * opt.inertia_refresh_steps * self.physics_dt
        for link in [-1, *self._joints]:  # no hidden damping: the force law is the only damping
            client.changeDynamics(
                body, link, linearDamping=0.0, angularDamping=0.0, jointDamping=opt.joint_damping
            )
        # Never let the arm sleep at rest: a small late force must still move it.
        client.changeDynamics(body, -1, activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING)
        # Torque control: switch the default velocity motors off once.
        client.setJointMotorControlArray(body, self._joints, pb.VELOCITY_CONTROL, forces=[0.0] * 7)
        self._com = list(client.getDynamicsInfo(body, EE_LINK)[3])  # the point, in link 7
        self._zeros = [0.0] * len(self._joints)
        eye = np.eye(len(self._joints))
        self._posture_map = np.vstack(
            (-opt.posture_stiffness * eye, -opt.posture_damping * eye,
             opt.posture_stiffness * np.array(opt.rest_posture)),
        )  # fmt: skip
        self._hold_kp = opt.hold_frequency**2
        self._height, self._orientation = opt.plane_height, opt.orientation
        self._hold_kd = 2.0 * opt.hold_damping_ratio * opt.hold_frequency
        self._Bt = np.zeros((Z_SIZE, 7))  # torque map (rows: the Z_* slots of z)
        self._Z = np.zeros((2, Z_SIZE))  # simulate()'s step vectors, reused between calls
        self._Bt[Z_GC] = np.eye(7)
        # the trace from [z_k, z_{k+1}] (kuka_law.read_trace): the state after the step,
        # the forces at its start, copied by unit entries; the sensing columns per refresh
        x1, v1 = Z_SIZE + Z_X.start, Z_SIZE + Z_V.start  # x, x' of z_{k+1}
        self._readout_template = np.zeros((2 * Z_SIZE, 10))
        self._readout_template[(x1, x1 + 1, v1, v1 + 1, 0, 1, 2, 3), range(8)] = 1.0
        C, kp, kd = self._C, self._hold_kp, self._hold_kd
        self._state_map = kuka_law.state_map(C, kp, kd, self._orientation)
        self._refresh_steps = opt.inertia_refresh_steps
        self._refresh_table = kuka_law.refresh_table(  # the refresh's constants
            self.joint_lower, self.joint_upper, self._arm_band, opt.max_task_inertia,
            self._hold_kp * self._height, self.physics_dt, opt.joint_damping, self._refresh_steps,
            self._state_map, self._posture_map,
        )  # fmt: skip
        # Bound calls: BulletClient.__getattr__ builds a partial per access (~1 us each); the
        # loop of simulate() calls the module's functions with the client id (no partial).
        self._get_joint_states = client.getJointStates
        self._get_link_state = client.getLinkState
        self._jacobian = client.calculateJacobian
        self._inverse_dynamics = client.calculateInverseDynamics
        self._mass_matrix = client.calculateMassMatrix
        self._torque_mode, self._world_frame = pb.TORQUE_CONTROL, pb.WORLD_FRAME
        sim.reset_joints("arm", self._joints, opt.rest_posture)
        self._home_state = sim.save_state()
        self._cache: OrderedDict[tuple[float, float], int] = OrderedDict()
        self._countdown = 0
        self._refresh_call: Any = None  # entry points (entry_point), found at the first call
        self._control_call: Any = None
        self._steps_call: Any = None
        self._trace = np.zeros((0, 1, 5, self.m))  # kuka_step's trace buffer, reused
        self._carried = False  # whether the call under way carried state 0 over
        self._state_row = -1  # the row of Z ahead of the state tuples (_sync_state), or -1

    def _reachable_annulus(self) -> tuple[float, float]:
        """Radii ``(r_min, r_max)`` of the plane's comfortably reachable annulus, tool down.

        Bisection on the radius along +X for an inverse-kinematics solution with every joint
        ``joint_limit_margin + 0.05`` rad inside its limits and the elbow bent by 0.5 rad or
        more (clear of the stretched singularity). The arm is symmetric about its base axis, so
        the annulus holds at every azimuth. Cached per geometry: it costs ~25 IK solves.
        """
        opt = self.options
        key = (opt.plane_height, opt.orientation, opt.rest_posture, opt.joint_limit_margin)
        if key not in _ANNULUS_CACHE:
            clear = opt.joint_limit_margin + 0.05

            def comfortable(r: float) -> bool:
                self.sim.restore_state(self._home_state)
                try:
                    self._solve_ik(np.array([r, 0.0]))
                except ValueError:
                    return False
                q = np.array(self._q)
                margin = np.minimum(q - self.joint_lower, self.joint_upper - q).min()
                return bool(margin >= clear and abs(q[3]) >= 0.5)

            home = float(np.hypot(*opt.home_position))
            if not comfortable(home):
                raise ValueError(f"home_position {opt.home_position} is not comfortably reachable")
            _ANNULUS_CACHE[key] = (_bisect(comfortable, home, 0.0), _bisect(comfortable, home, 1.5))
        return _ANNULUS_CACHE[key]

    # -- readouts: one simulator call each, plain Python values ------------------------------
    def _observe(self) -> None:
        """Read the state once (outside :meth:`simulate`, whose loop reads it inline)."""
        body = self._body
        self._q, self._qd, _, _ = zip(*self._get_joint_states(body, self._joints), strict=True)
        link = self._get_link_state(body, EE_LINK, 1, 1)  # with velocity, forward kinematics
        self._cg = self._inverse_dynamics(body, self._q, self._qd, self._zeros)  # g + c
        self._x, self._quat, self._v, self._w = link[0], link[1], link[6], link[7]
        self._tau = (0.0,) * 7  # the torque of the step before, in the next step vector
        self._state_row = -1  # the tuples are the state
        self._carry = False  # simulate()'s Z[n] is not this state: the next call packs it
        self._countdown -= 1
        if self._countdown <= 0:
            self._refresh()

    def _refresh(self) -> None:
        """Jacobian, mass matrix and the maps built on them (multi-rate, module docstring).

        One compiled call (:func:`~hri_games.envs.backends.kuka_law.refresh_maps`) for the
        common case; where it declines (a
        capped task inertia, near a singularity) the numpy path :meth:`_assemble` does the same.
        """
        self._sync_state()
        body, q = self._body, self._q
        self._countdown = self._refresh_steps
        mass = self._mass_matrix(body, q)  # tuples of floats, passed as they are
        lin, ang = self._jacobian(body, EE_LINK, self._com, q, self._zeros, self._zeros)
        # a new array each time: a running simulate() keeps the old one for its earlier steps
        readout = self._readout_template.copy()
        S = readout[:, kuka_law.SENSED]
        args = (mass, lin, ang, q, S, self._refresh_table, self._Bt)
        if self._refresh_call is None:  # its types are fixed: the simulator's tuples, own arrays
            self._refresh_call = entry_point(kuka_law.refresh_from_tuples, args)
        code = self._refresh_call(*args)
        if not code & 1:  # declined: an inertia cap acts
            self._assemble(np.array(mass, dtype=_FLOAT), np.array(lin + ang, dtype=_FLOAT), S)
        self._readout = readout
        self._limits_armed = bool(code & 2)

    def _assemble(self, M: np.ndarray, J: np.ndarray, S: np.ndarray) -> None:
        """The refresh's numpy path (:func:`~hri_games.envs.backends.kuka_law.numpy_maps`):
        the torque map ``Bt`` and the sensing map ``S`` (92 x 2), in place."""
        opt = self.options
        kuka_law.numpy_maps(M, J, opt.max_task_inertia, self._state_map, self._posture_map,
                            self._hold_kp * self._height, self.physics_dt, opt.joint_damping,
                            self._Bt, S)  # fmt: skip

    def _jacobian_matrix(self) -> np.ndarray:
        """The 6 x 7 geometric Jacobian ``[J_v; J_omega]`` of the point, at the current state."""
        self._sync_state()
        lin, ang = self._jacobian(self._body, EE_LINK, self._com, self._q, self._zeros, self._zeros)
        return np.array(lin + ang, dtype=_FLOAT)

    def position(self) -> np.ndarray:
        """End-effector position in the plane (m), world X, Y: ``(1, 2)``, a copy."""
        self._sync_state()
        return np.array((self._x[:2],))

    def velocity(self) -> np.ndarray:
        """End-effector velocity in the plane (m/s): ``(1, 2)``, a copy."""
        self._sync_state()
        return np.array((self._v[:2],))

    def end_effector_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World position (m, 3) and orientation quaternion (x, y, z, w) of the point, copies."""
        self._sync_state()
        return np.array(self._x), np.array(self._quat)

    def joint_positions(self) -> np.ndarray:
        """Joint angles (rad, 7), a copy."""
        self._sync_state()
        return np.array(self._q)

    # -- Backend API -----------------------------------------------------------------------
    def simulate(self, command: PhysicsCommand, x_d: np.ndarray) -> StepTrace:
        """Run ``len(x_d)`` physics steps under ``command`` (base.py force law).

        ``command`` fields ``(1, 2)``, ``x_d`` ``(n, 1, 2)``; the trace fields are ``(n, 1, 2)``
        (views of :meth:`_run`'s one array).
        """
        packed = np.array(unpack_command(command), _FLOAT).reshape(6, 1, self.m)
        o = self._run(packed, unpack_x_d(x_d))
        return StepTrace(o[_T0], o[_T1], o[_T2], o[_T3], o[_T4])  # (n, 1, 2) views

    def simulate_packed(self, command: np.ndarray, x_d: np.ndarray) -> np.ndarray:
        """:meth:`simulate` on packed arrays (base.py): ``command`` ``(6, 1, 2)``, the trace
        ``(n, 1, 5, 2)``; no named tuple or field views either way.

        The env's own C-ordered float64 arrays go to the loop as they are (their finiteness is
        checked by the first compiled step, before anything moves); anything else is checked
        and converted first, with the errors of :meth:`simulate`."""
        if not (type(command) is np.ndarray and command.strides == _COMMAND_STRIDES
                and command.shape == _COMMAND_SHAPE and command.dtype == _FLOAT):  # fmt: skip
            command = unpack_packed(command)
        if not (type(x_d) is np.ndarray and x_d.strides == _X_D_STRIDES and len(x_d)
                and x_d.shape[1:] == _X_D_ROW and x_d.dtype == _FLOAT):  # fmt: skip
            x_d = unpack_x_d(x_d)
        return self._run(command, x_d)

    def compiled_physics(self, n: int) -> tuple | None:
        """The backend's arguments of :func:`~hri_games.envs.kuka_step.kuka_step` for a call of
        ``n`` physics steps, from ``Z`` to the trace buffer, set up as :meth:`simulate` sets up
        its loop; None without PyBullet's C API. :meth:`end_compiled` must follow the call."""
        if self._api is None or not self.sim.connected:
            return None
        Z, carry = self._prepare(n)
        trace = self._trace
        if len(trace) != n:
            trace = self._trace = np.zeros((n, 1, 5, self.m))
        return (Z, self._countdown, self._Bt, self._law, self._limits_armed, carry, self._api,
                self._buffers, self._readout, self._refresh_table, trace)  # fmt: skip

    def end_compiled(self, command: np.ndarray, window: Window, k: int, countdown: int,
                     why: int, armed: bool) -> np.ndarray | None:  # fmt: skip
        """After :func:`~hri_games.envs.kuka_step.kuka_step` took steps ``0 .. k - 1`` of the
        call's ``n`` on the grid ``window``: the backend's state from them, and the refresh if
        one is due (and not made by the call: ``armed`` is the joint barrier's arming after it).
        If it stopped early, the Python loop takes the rest of the call on
        ``window.desired(n)`` and returns its whole trace (for
        :func:`~hri_games.envs.stages.finish`); else None (the call's trace is done)."""
        self._countdown, self._limits_armed = countdown, armed
        if k:  # the state is Z[k]'s: read into the tuples when something asks (_sync_state)
            self._state_row = k
        n = len(self._trace)
        if k < n or why not in (kuka_steps.REFRESH, kuka_steps.DONE):
            return self._run(command, window.desired(n), start=(k, why))
        self._carry = True
        if countdown <= 0:  # as the loop after its last step
            self._refresh()
        return None

    def _sync_state(self) -> None:
        """The state tuples (``_x`` .. ``_tau``) from the step vector that holds the state,
        where a compiled call left it there: read once, when something asks (the next compiled
        call does not need them: it carries ``Z[n]``)."""
        if self._state_row >= 0:
            (self._x, self._v, self._quat, self._w, self._q, self._qd, self._cg,
             self._tau) = _state_tuples(self._Z, self._state_row)  # fmt: skip
            self._state_row = -1

    def _prepare(self, n: int) -> tuple[np.ndarray, bool]:
        """The step vectors of a call of ``n`` steps, with state 0 in place (packed, or carried
        over from the last call's last row: then True)."""
        Z = self._Z  # the step vectors, state 0 (the last call's last) to n, reused
        # state 0 is the last call's state n, still in Z[n] (the first step copies it) unless
        # a reset or a failed call came in between, or n changed
        carry = self._carry and len(Z) == n + 1
        if not carry:
            self._sync_state()  # (before Z is replaced)
            if len(Z) != n + 1:  # zeros: row n's force slots stay 0 (no step writes them)
                Z = self._Z = np.zeros((n + 1, Z_SIZE))
            _PACK_STATE(Z, _STATE_OFFSET, *self._x, *self._v, *self._quat, *self._w, *self._q,
                        *self._qd, 1.0, *self._cg, *self._tau)  # fmt: skip
        self._carry = False  # until the call completes
        self._carried = carry
        return Z, carry

    def _run(self, command: np.ndarray, x_d: np.ndarray, start=None) -> np.ndarray:
        """The loop of :meth:`simulate` on the command ``(6, 1, 2)`` and ``x_d`` ``(n, 1, 2)``,
        both C-ordered float64; returns the trace ``(n, 1, 5, 2)``.

        Per physics step ``k``: the control law (:func:`~hri_games.envs.backends.kuka_law.control`)
        on the step vector ``Z[k]``, the PyBullet calls, and the simulator's state packed into
        ``Z[k + 1]``. With PyBullet's C API (:attr:`_api`) the steps go by runs in one compiled
        call (:func:`~hri_games.envs.backends.kuka_steps.steps`), and this loop takes the steps
        that it leaves: those near the reach wall, and the refreshes. ``start``: ``(k, why)``
        where :meth:`end_compiled` continues a call. docs/kuka_backend.md has the why of each."""
        if not self.sim.connected:
            raise RuntimeError(
                "simulate() on a closed kuka backend (env.close() was called): make a new env"
            )
        n = len(x_d)
        (body, joints, cid, motors, step, push, mode, frame, joint_states, link_state,
         inverse_dynamics, zeros, Bt, law) = self._loop_constants  # fmt: skip
        self._sync_state()
        pack = _PACK_STATE
        x, quat, v, w = self._x, self._quat, self._v, self._w
        q, qd, cg, tau = self._q, self._qd, self._cg, self._tau
        countdown, armed = self._countdown, self._limits_armed
        k, why = (0, kuka_steps.DONE) if start is None else start  # DONE: nothing pending
        if start is None:
            Z, carry = self._prepare(n)
        else:  # steps 0 .. k - 1 taken by kuka_step, its state k in Z[k]
            Z, carry = self._Z, self._carried
        segments = [(0, self._readout)]  # the readout maps in force from each step on
        walls = []  # (step, u_xy) where the reach wall made F differ from u
        control = self._control_call
        if control is None:  # the types of its arguments are fixed (float64 C-ordered arrays)
            types = (Z, 0, 0.5, command, x_d, Bt, law, armed, carry)
            control = self._control_call = entry_point(kuka_law.control, types)
        api, runs = self._api, self._steps_call
        if api is not None and runs is None:
            run_types = (Z, 0, n, countdown, command, x_d, Bt, law, armed, carry, api,
                         self._buffers)  # fmt: skip
            runs = self._steps_call = entry_point(kuka_steps.steps, run_types)
        try:
            while True:
                if why == kuka_steps.NON_FINITE:  # at the first step: nothing has moved
                    raise_non_finite(command, x_d)
                if why == kuka_steps.FAILED:
                    raise RuntimeError(f"a PyBullet call failed in physics step {k} of {n}")
                if why == kuka_steps.CLOSED:
                    raise RuntimeError(
                        f"the kuka backend's PyBullet connection {cid} was closed from outside "
                        "(pybullet.disconnect): make a new env"
                    )
                if why == kuka_steps.NEAR_WALL:  # step k here; the control law: one compiled call
                    applied, f0, f1, code, u0, u1 = control(
                        Z, k, hypot(x[0], x[1]), command, x_d, Bt, law, armed, carry
                    )
                    if code:  # a human force (the common case), the reach wall, bad input
                        if code < 0:  # the first step found a non-finite input: nothing moved
                            raise_non_finite(command, x_d)
                        if code & CODE_WALL:
                            walls.append((k, u0, u1))
                    if code & CODE_HUMAN:
                        push(body, EE_LINK, (f0, f1, 0.0), x, frame, cid)
                    # positional arguments (no keyword dict); the target and gain lists are
                    # unused in torque mode
                    motors(body, joints, mode, zeros, zeros, applied, zeros, zeros, cid)
                    step(cid)
                    j0, j1, j2, j3, j4, j5, j6 = joint_states(body, joints, cid)
                    q = (j0[0], j1[0], j2[0], j3[0], j4[0], j5[0], j6[0])
                    qd = (j0[1], j1[1], j2[1], j3[1], j4[1], j5[1], j6[1])
                    link = link_state(body, EE_LINK, 1, 1, cid)
                    x, quat, v, w = link[0], link[1], link[6], link[7]
                    cg = inverse_dynamics(body, q, qd, zeros, 0, cid)  # g + c; flags 0
                    tau = applied  # in the next step vector (state k + 1 complete)
                    pack(Z, _STATE_OFFSET + (k + 1) * _ROW_BYTES, *x, *v, *quat, *w, *q, *qd,
                         1.0, *cg, *tau)  # fmt: skip
                    k += 1
                    countdown -= 1
                if countdown <= 0:
                    self._q = q
                    self._refresh()
                    countdown, armed = self._countdown, self._limits_armed
                    if k < n:
                        segments.append((k, self._readout))
                if k == n:
                    break
                if api is None:  # this loop takes every step
                    why = kuka_steps.NEAR_WALL
                else:  # a run of steps in C, until one that this loop takes (or the end)
                    first = k
                    k, countdown, why = runs(Z, k, n, countdown, command, x_d, Bt, law, armed,
                                             carry, api, self._buffers)  # fmt: skip
                    if k > first:  # the state of step k, as the simulator's tuples would be
                        x, v, quat, w, q, qd, cg, tau = _state_tuples(Z, k)
            self._carry = True
        finally:  # the state of the last step taken, even if PyBullet raised mid-way
            self._x, self._quat, self._v, self._w, self._tau = x, quat, v, w, tau
            self._q, self._qd, self._cg, self._countdown = q, qd, cg, countdown
        # Z[n]: the quaternion as reported and the force slots zero; the readout's rows of both
        # are zero (it reads x, x', q', g + c and tau of z_{k+1}), so its numbers are those of
        # the vector with the quaternion's sign chosen
        out = kuka_law.read_trace(Z, segments)
        for k, u0, u1 in walls:  # rare
            out[k, 4], out[k, 5] = u0, u1
        return out.reshape(n, 1, 5, 2)  # the five fields along axis 2

    def reset(self, position: np.ndarray, velocity: np.ndarray, envs=None) -> None:
        """Place the point at ``position`` (m, ``(1, 2)``), tool down, moving at ``velocity``.

        ``envs``: None or a selection of the one env (``[0]``, ``0``, ``[True]``); an empty
        selection does nothing. Inverse kinematics from the saved home state (deterministic),
        or the cached state of an earlier reset to the same position; joint rates are the
        least-norm ones for the planar velocity with the height and orientation at rest.
        """
        if not self.sim.connected:
            raise RuntimeError(
                "reset() on a closed kuka backend (env.close() was called): make a new env"
            )
        if envs is not None:
            try:
                selected = np.arange(self.num_envs)[envs]
            except IndexError:
                raise ValueError(
                    f"envs must select among the kuka backend's {self.num_envs} env, got {envs!r}"
                ) from None
            if np.size(selected) == 0:
                return
        position = one_row(position, "position", self.m)
        velocity = one_row(velocity, "velocity", self.m)
        key = (float(position[0]), float(position[1]))
        state = self._cache.get(key)
        if state is not None:
            self._cache.move_to_end(key)
            self.sim.restore_state(state)
        else:
            self.sim.restore_state(self._home_state)
            self._solve_ik(position)
            self._remember(key)
        self._countdown = 0  # fresh maps at every reset: episodes do not depend on history
        self._observe()
        if np.any(velocity):
            twist = np.concatenate([velocity, np.zeros(4)])
            qd = np.linalg.lstsq(self._jacobian_matrix(), twist, rcond=None)[0]
            self.sim.reset_joints("arm", self._joints, self._q, qd)
            self._countdown = 0
            self._observe()

    def _solve_ik(self, position: np.ndarray) -> None:
        """The point at ``position`` on the plane, tool down, elbow swivel at rest."""
        opt = self.options
        target = (position[0], position[1], opt.plane_height)
        try:
            self.sim.inverse_kinematics(
                "arm",
                EE_LINK,
                target,
                opt.orientation,
                opt.rest_posture,
                opt.ik_tolerance,
            )
        except ValueError as err:
            raise ValueError(
                f"position {position.tolist()} is not reachable at plane height "
                f"{opt.plane_height} m with the tool pointing down: {err}"
            ) from None
        self._observe()

    def _remember(self, key: tuple[float, float]) -> None:
        if self.options.state_cache_size == 0:
            return
        self._cache[key] = self.sim.save_state()
        while len(self._cache) > self.options.state_cache_size:
            self.sim.remove_state(self._cache.popitem(last=False)[1])

    def render(self, width: int, height: int) -> np.ndarray:
        """An ``(height, width, 3)`` uint8 view from the headless TinyRenderer."""
        return self.sim.render(width, height)  # a three-quarter view of the arm and the plane

    def close(self) -> None:
        """Disconnect the PyBullet client; calling it twice is harmless."""
        self.sim.close()


def _bisect(good, inside: float, outside: float, tolerance: float = 5e-4) -> float:
    """The boundary of ``good`` between a ``good(inside)`` and a bad ``outside`` point."""
    while abs(outside - inside) > tolerance:
        middle = 0.5 * (inside + outside)
        inside, outside = (middle, outside) if good(middle) else (inside, middle)
    return inside


def _state_tuples(Z: np.ndarray, k: int) -> tuple[Any, ...]:
    """The state slots of the step vector ``Z[k]`` as the simulator's tuples: ``x, x', quat,
    omega, q, q', g + c, tau`` (the same floats, bit for bit; one C call reads them)."""
    s = _UNPACK_STATE(Z, _STATE_OFFSET + k * _ROW_BYTES)
    return s[0:3], s[3:6], s[6:10], s[10:13], s[13:20], s[20:27], s[28:35], s[35:42]
