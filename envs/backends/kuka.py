"""PyBullet KUKA LBR iiwa backend: a torque-controlled arm renders the planar impedance (1).

``kuka_iiwa/model.urdf`` (pybullet_data, its inertias) on a fixed base at the world origin, one
headless :class:`~hri_games.envs.backends.bullet.BulletSim` per backend. The end-effector point is
the centre of mass of ``lbr_iiwa_link_7`` (PyBullet's "link world position"); it moves in the
horizontal plane ``z = plane_height`` (0.55 m) with the tool held pointing down. Plane coordinates
are the world X, Y in m.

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
``added_damping`` can add more. Multi-rate, as on real arms: ``J``, ``M`` and the maps are refreshed
every ``inertia_refresh_steps`` (10 ms), the state and ``g + c`` every step (the refresh changes a
minimum-jerk path by 0.06 mm, see the tests). Not compensated: the ``(dJ/dt) q'`` term (small at
hand speeds). Near the limits of the arm two guards act, neither part of ``u``: a radial *reach
wall* (spring-damper) keeps the point inside the comfortably reachable annulus ``reach_limits``
(``r`` in [0.36, 0.74] m from the base axis at this height), and a joint-space barrier keeps each
joint ``joint_limit_margin`` inside its limits; near a singularity ``Lam`` is capped.

PyBullet calls per physics step: ``setJointMotorControlArray`` (torques), ``applyExternalForce``
(with a human force), ``stepSimulation``, ``getJointStates`` (``q``, ``q'``), ``getLinkState``
with ``computeLinkVelocity=1, computeForwardKinematics=1`` (the point's true pose and velocity,
from the simulator's forward kinematics: never integrated from ``J q'``) and
``calculateInverseDynamics`` (``g + c``); ``calculateJacobian`` and ``calculateMassMatrix`` only
at a refresh (the per-step calls with positional arguments: no keyword dict, ~0.5 us of
the motors' call).
The loop calls the ``pybullet`` functions with the client id (no
``BulletClient`` partial: ~0.3 us a step). Both ``getLinkState`` flags are needed: without
forward kinematics, after ``stepSimulation`` the call returns the link pose of the previous
forward kinematics (measured: exactly the last step's, 0.4 mm off at 0.4 m/s, the linear
velocity 4e-4 m/s off), a step of delay for ~0.3 us. The per-step ``g + c`` is
kept on measurement: held from one refresh to the next instead, it would save one call (~1.3 us,
6 % of a step) but raise the sensing error in a human arm's pull from 1.0 % to 2.7 % of the
force and the refresh's effect on a minimum-jerk path from 0.06 to 0.63 mm (in that pull, at up
to 0.7 m/s, ``g + c`` moves by up to 0.42 N m between refreshes). The human force stays a force
on the link, not folded into the joint torques as ``J_xy' f`` (which would save ~0.4 us a step
with a human force). Measured in a human arm's 50 N pull (1 s): folded with the ``J`` of every
step, the motion is the same to 3e-15 m (the same generalized force); with the refresh's ``J``
(10 steps) it is 0.31 mm off, five times the refresh's own effect. And the joint-torque sensing
would no longer see the force through the dynamics but as a term of the commanded torque.

Through PyBullet's C API (option ``c_api``, on where it is found: Linux builds of pybullet, see
:mod:`~hri_games.envs.backends.bullet_capi`), the physics steps go by runs in one compiled call
(:func:`kuka_steps.steps <hri_games.envs.backends.kuka_steps.steps>`): the C functions that the
Python calls below wrap, with the same arguments in the same order (one state request for the
joint and link states), so the same numbers bit for bit (tests); in the env, the whole control
step is one compiled call (:mod:`hri_games.envs.kuka_step`). Measured in one process, a physics
step in calls of 10 from ~20 to ~13 us (``hri-games perf --only kuka_backend``). The Python loop
takes the steps near the reach wall (the law's ``r`` is Python's ``math.hypot``) and the
refreshes, but for those that fall after the last step of the env's one-call step (all of them
in the env's default set-ups: a refresh every 10 physics steps, calls of 1 or 10), which that
call makes in C too; without the C API, every step.

Per physics step, one compiled call (:func:`kuka_law.control
<hri_games.envs.backends.kuka_law.control>`) between the PyBullet calls: it completes
the step vector ``z`` (46 floats: the force slots, ``x``, ``x'``, the quaternion with its sign
chosen, ``omega``, ``q``, ``q'``, 1, ``g + c`` and the last step's ``tau``), whose state slots
the loop packs from the simulator's tuples into a row of the ``(n + 1, 46)`` buffer as raw
float64 bytes (``struct``, one C call: numba's dispatch of the eight tuples cost ~2 us a step,
and it takes arrays and scalars only, through its entry point); every term of the law is
linear in it once the quaternion's sign is chosen, so one ``(46,) @ (46, 7)`` product gives
``tau`` (the refresh folds the damping, the hold gains and the rotation error into the map), then
the guards and the clip.
It replaced ~25 Python statements and seven numpy calls a step with the same operations in the
same order (and the same BLAS product), so the traces are the same bit for bit (tests); measured
in one process, 22.4 -> 20.8 us a physics step in calls of 10. Per call, the stacked vectors
times one ``(92, 10)`` readout map give the whole trace, the sensed force included (``_read``).
A refresh is one compiled (numba) call on the simulator's tuples for the task maps and the
torque and sensing maps (the numpy path of :func:`task_maps` where an inertia cap acts): ~3.5 us
of its ~13 us, the rest the two PyBullet calls. Compiled once per install (~6 s, then cached).
The traces equal those of the earlier pure-numpy implementation to rounding (1.5e-11 N, 3e-14 m;
tests).

Batched contract (:class:`~hri_games.envs.backends.base.Backend`) with ``N = num_envs = 1``: one
arm per PyBullet client; commands and states ``(1, 2)``, ``x_d`` and the trace ``(n, 1, 2)``.

Human force, every physics step: ``f = human_force + human_stiffness (human_point - x) -
human_damping x'`` on link 7 at the point (``applyExternalForce``, WORLD_FRAME).

Sensed force (``StepTrace.sensed_force``): a joint-torque estimate, as the iiwa's torque sensors
give. For step ``k``, ``G (M (q'_{k+1} - q'_k)/dt + g + c + D_j q'_k - tau_k)``: the dynamics
residual of the step is ``J' w_ext``, mapped to the plane with the dynamically consistent inverse
``G = Jbar'_xy``. With the simulator's own model the error is rounding (1e-12 N) at rest or with
``inertia_refresh_steps=1``; at the default refresh it is 0.2 % of a force step and 1 % of a
human arm's fast pull in transients (tests). Forces of the simulator's joint limits would count as
external (the barrier keeps the joints off them). No sensor noise here: the env adds it.

Options (``**options``, fields of :class:`KukaOptions`):

=====================  ==========  ==============================================================
name                   default     meaning
=====================  ==========  ==============================================================
plane_height           0.55        height ``h`` of the point above the base (m)
home_position          (0.5, 0)    planar point before the first reset (m)
rest_posture           see code    nullspace posture ``q_rest`` (rad); also the IK seed
orientation            (0,1,0,0)   held tool orientation, quaternion (x, y, z, w): pointing down
hold_frequency         150         ``w_c`` of the height and orientation hold (rad/s)
hold_damping_ratio     1.0         ``zeta`` of the hold
posture_stiffness      10          ``K_q`` (N m/rad)
posture_damping        2           ``D_q`` (N m s/rad)
added_damping          0           planar damping added to ``C_d`` (N s/m)
torque_limits          iiwa 14     320, 320, 176, 176, 110, 40, 40 N m (datasheet), clipped
joint_damping          0           viscous joint friction ``D_j`` (N m s/rad); URDF's 0.5 is off
max_task_inertia       100         cap on the eigenvalues of ``Lam`` (kg, kg m^2)
joint_limit_margin     0.1         width of the joint barrier band (rad)
joint_limit_stiffness  1000        barrier stiffness (N m/rad)
joint_limit_damping    50          barrier damping (N m s/rad)
reach_limits           None        ``(r_min, r_max)`` of the reach wall (m); None: computed
wall_stiffness         2e4         reach wall stiffness (N/m)
wall_damping           600         reach wall damping (N s/m)
inertia_refresh_steps  10          physics steps between refreshes of ``J``, ``M``, maps
ik_tolerance           1e-9        reset accuracy in position (m) and orientation (rad)
state_cache_size       32          reset states kept (``saveState``), least recently used out
ground_plane           True        load ``plane.urdf`` (visual only: nothing touches it)
c_api                  True        step through PyBullet's C API where found (same numbers)
=====================  ==========  ==============================================================

Plane height 0.55 m: the scenario points P0, P1, P2, P1' (0.45 to 0.60 m from the base axis, 0.38
to 0.72 m in randomised variants) keep every joint 0.2 rad or more inside its limits, with the
translational Jacobian's smallest singular value 0.19 m/rad or more. Limitation: the workspace
box x in [0.15, 0.8], y in [-0.5, 0.5] is not all reachable with the tool pointing down (its
corners are 0.94 m out, and r < 0.34 m needs the elbow beyond its limit): the reach wall stops
the point at the annulus, inside the box.
"""

from __future__ import annotations

import warnings
from collections import OrderedDict
from dataclasses import dataclass, fields
from math import hypot, isfinite
from struct import Struct
from typing import TYPE_CHECKING, Any

import numpy as np

from hri_games._validation import as_numbers, as_vector, check_positive_scalar
from hri_games.envs.backends import kuka_law, kuka_steps
from hri_games.envs.backends.base import COMMAND_FIELDS, Backend, PhysicsCommand, StepTrace
from hri_games.envs.backends.bullet import BulletSim, task_maps
from hri_games.envs.backends.bullet_capi import c_api
from hri_games.envs.backends.kuka_law import (
    CODE_HUMAN,
    CODE_WALL,
    Z_GC,
    Z_ONE,
    Z_QD,
    Z_SIZE,
    Z_TAU,
    Z_U,
    Z_V,
    Z_X,
)
from hri_games.envs.entry_points import entry_point
from hri_games.errors import NonFiniteError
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
_BT_STATE, _BT_POSTURE = slice(4, 17), slice(17, 32)  # x, x', quat, omega; q, q', 1
_T0, _T1, _T2, _T3, _T4 = ((slice(None), slice(None), i) for i in range(5))  # trace fields
_FLOAT = np.dtype(np.float64)
IIWA14_TORQUE_LIMITS = (320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0)  # N m, LBR iiwa 14 R820
POINTING_DOWN = (0.0, 1.0, 0.0, 0.0)  # pi about world Y: the tool axis along -Z
REST_POSTURE = (0.0, 0.28, 0.0, -1.576, 0.0, 1.285, 0.0)  # IK at (0.5, 0, 0.55), elbow up
_NONNEGATIVE = ("posture_stiffness", "posture_damping", "added_damping", "joint_damping",
                "joint_limit_margin", "joint_limit_stiffness", "joint_limit_damping",
                "wall_stiffness", "wall_damping")  # fmt: skip
_POSITIVE = ("plane_height", "hold_frequency", "hold_damping_ratio", "max_task_inertia",
             "ik_tolerance")  # fmt: skip
_SWITCHES = ("ground_plane", "c_api")
_ANNULUS_CACHE: dict[tuple, tuple[float, float]] = {}


@dataclass(frozen=True)
class KukaOptions:
    """Options of :class:`KukaBackend`, validated; see the module docstring's table."""

    plane_height: float = 0.55
    home_position: tuple[float, float] = (0.5, 0.0)
    rest_posture: tuple[float, ...] = REST_POSTURE
    orientation: tuple[float, float, float, float] = POINTING_DOWN
    hold_frequency: float = 150.0
    hold_damping_ratio: float = 1.0
    posture_stiffness: float = 10.0
    posture_damping: float = 2.0
    added_damping: float = 0.0
    torque_limits: tuple[float, ...] = IIWA14_TORQUE_LIMITS
    joint_damping: float = 0.0
    max_task_inertia: float = 100.0
    joint_limit_margin: float = 0.1
    joint_limit_stiffness: float = 1000.0
    joint_limit_damping: float = 50.0
    reach_limits: tuple[float, float] | None = None
    wall_stiffness: float = 20000.0
    wall_damping: float = 600.0
    inertia_refresh_steps: int = 10
    ik_tolerance: float = 1e-9
    state_cache_size: int = 32
    ground_plane: bool = True
    c_api: bool = True

    def __post_init__(self) -> None:
        vec = {
            name: as_vector(getattr(self, name), name, size)
            for name, size in (("home_position", 2), ("rest_posture", 7), ("torque_limits", 7))
        }
        vec["orientation"] = quat = as_vector(self.orientation, "orientation", 4)
        if not abs(np.linalg.norm(quat) - 1.0) < 1e-6:
            raise ValueError(f"orientation must be a unit quaternion (x, y, z, w), got {quat}")
        if np.any(vec["torque_limits"] <= 0.0):
            raise ValueError(f"torque_limits must be > 0, got {vec['torque_limits']}")
        for name in _POSITIVE:
            check_positive_scalar(getattr(self, name), name)
        for name in _NONNEGATIVE:
            if not float(getattr(self, name)) >= 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        for name in _SWITCHES:
            if not isinstance(getattr(self, name), bool | np.bool_):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")
        for name, low in (("state_cache_size", 0), ("inertia_refresh_steps", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
        if self.reach_limits is not None:
            vec["reach_limits"] = lo_hi = as_vector(self.reach_limits, "reach_limits", 2)
            if not 0.0 <= lo_hi[0] < lo_hi[1]:
                raise ValueError(f"reach_limits must satisfy 0 <= r_min < r_max, got {lo_hi}")
        for name, arr in vec.items():
            object.__setattr__(self, name, tuple(float(a) for a in arr))
        for name in ("state_cache_size", "inertia_refresh_steps"):  # 10.0 is 10: a count
            object.__setattr__(self, name, int(getattr(self, name)))


class KukaBackend(Backend):
    """The KUKA LBR iiwa in PyBullet as a planar :class:`Backend` (module docstring).

    Args:
        physics_dt: physics step in s (``setTimeStep``).
        impedance: the designer's model (1); its damping ``C_d`` is rendered in the plane.
        render_gui: open the PyBullet GUI instead of the headless DIRECT server.
        **options: :class:`KukaOptions` fields; unknown names raise TypeError.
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
            pb = self.sim.pb  # the module's functions with this client's id passed in
            self._law = np.array(  # kuka_law.control's constants (its _P_* slots)
                (*self._orientation, self._r_lo, self._r_hi, opt.wall_stiffness,
                 opt.wall_damping, opt.joint_limit_stiffness, opt.joint_limit_damping,
                 *opt.torque_limits, *self._soft[0], *self._soft[1]), _FLOAT,
            )  # fmt: skip
            self._loop_constants = (  # simulate()'s locals, unpacked from one tuple
                self._body, self._joints, self.sim.client_id, pb.setJointMotorControlArray,
                pb.stepSimulation, pb.applyExternalForce, self._torque_mode, self._world_frame,
                pb.getJointStates, pb.getLinkState, pb.calculateInverseDynamics,
                tuple(self._zeros), self._Bt, self._law,
            )  # fmt: skip
            self._api = self._api_table() if opt.c_api else None
            self._buffers = kuka_steps.scratch(self._com)
            self.reset(np.array([opt.home_position]), np.zeros((1, self.m)))
        except BaseException:
            self.sim.close()
            raise

    def __getstate__(self) -> dict:
        # the compiled entry points do not pickle: a copy finds them again at its first call
        # (and the C API's handle is this process's)
        return {**self.__dict__, "_control_call": None, "_refresh_call": None, "_steps_call": None,
                "_api": None}  # fmt: skip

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
        # the trace from [z_k, z_{k+1}] (see _read): the state after the step,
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
        self._motors = client.setJointMotorControlArray
        self._external_force = client.applyExternalForce
        self._step = client.stepSimulation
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

    def _api_table(self) -> np.ndarray | None:
        """:func:`kuka_steps.steps <hri_games.envs.backends.kuka_steps.steps>`' table of this
        arm's connection, or None where PyBullet's C API is not found (the loop then calls
        pybullet's Python functions)."""
        api = c_api()
        if api is None:
            return None
        client, body, client_id = self.sim.client, self._body, self.sim.client_id
        try:
            handle = api.handle(client_id, body, len(self._joints))
        except RuntimeError as err:  # a client table that is not what it seems: stay in Python
            warnings.warn(f"{err}; the kuka backend calls pybullet's Python functions instead",
                          RuntimeWarning, stacklevel=3)  # fmt: skip
            return None
        info = [client.getJointInfo(body, j) for j in self._joints]
        dofs, q_indices = [i[4] for i in info], [i[3] for i in info]  # the u and q indices
        addresses = [api.address(name) for name in kuka_steps.API_FUNCTIONS]
        return kuka_steps.api_table(handle, api.slot(client_id), body, EE_LINK, dofs, q_indices,
                                    addresses)  # fmt: skip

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
        """The torque map ``Bt`` (in place) and the sensing map ``S`` from :func:`task_maps`.

        ``S`` (92 x 2) acts on the step vectors before and after a step, side by side: the
        residual ``G (M (q'_{k+1} - q'_k)/dt + g + c + D_j q'_k - tau_k)`` of step ``k``.
        """
        opt, Bt = self.options, self._Bt
        maps = task_maps(M, J, 2, opt.max_task_inertia)
        P, GT = maps["P"], maps["G"].T
        T = np.concatenate((maps["T_F"].T, maps["T_c"].T))  # [T_F'; T_c'], 6 x 7
        Bt[Z_U] = T[:2]
        np.matmul(self._state_map, T, out=Bt[_BT_STATE])
        # the posture rows [-K_q P'; -D_q P'; (P K_q q_rest)'] = W' P', W' constant (15 x 7)
        np.matmul(self._posture_map, P.T, out=Bt[_BT_POSTURE])
        Bt[Z_ONE] += (self._hold_kp * self._height) * T[2]  # the height set-point
        MGT = M @ GT  # M symmetric: (G M)' = M G'
        MGT /= self.physics_dt
        before, after = S[:Z_SIZE], S[Z_SIZE:]
        before[Z_QD], before[Z_GC] = GT * opt.joint_damping - MGT, GT
        after[Z_QD], after[Z_TAU] = MGT, -GT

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

        ``command`` fields ``(1, 2)``, ``x_d`` ``(n, 1, 2)``; the trace fields are ``(n, 1, 2)``.
        The control law of the module docstring, written out in one loop over plain floats:
        at this size a numpy call costs more than the arithmetic it does, so numpy serves only
        the step vector ``z`` and its one product with the torque map; the trace and the
        sensing are read from the stacked step vectors once per call.
        """
        packed = np.array(_unpack(command), _FLOAT).reshape(6, 1, self.m)
        o = self._run(packed, _unpack_x_d(x_d))
        return StepTrace(o[_T0], o[_T1], o[_T2], o[_T3], o[_T4])  # (n, 1, 2) views

    def simulate_packed(self, command: np.ndarray, x_d: np.ndarray) -> np.ndarray:
        """:meth:`simulate` on packed arrays (base.py): ``command`` ``(6, 1, 2)``, the trace
        ``(n, 1, 5, 2)``; no named tuple or field views either way (~2 us of a 1 kHz step).

        The env's own C-ordered float64 arrays go to the loop as they are (their finiteness is
        checked by the first compiled step, before anything moves); anything else is checked
        and converted first, with the errors of :meth:`simulate`."""
        if not (type(command) is np.ndarray and command.strides == _COMMAND_STRIDES
                and command.shape == _COMMAND_SHAPE and command.dtype == _FLOAT):  # fmt: skip
            command = _unpack_packed(command)
        if not (type(x_d) is np.ndarray and x_d.strides == _X_D_STRIDES and len(x_d)
                and x_d.shape[1:] == _X_D_ROW and x_d.dtype == _FLOAT):  # fmt: skip
            x_d = _unpack_x_d(x_d)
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
        where a compiled call left it there: read once, when something asks (it cost a 1 kHz
        env step ~1.5 us, which the next compiled call does not need: it carries ``Z[n]``)."""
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

        Per physics step ``k``: one compiled call
        (:func:`~hri_games.envs.backends.kuka_law.control`, array and scalar arguments
        only: numba's dispatch of the eight state tuples cost ~2 us a step) on the step vector
        ``Z[k]``, which the simulator's tuples were packed into as raw bytes (``struct``, one C
        call) after the step before. With PyBullet's C API (:attr:`_api`) the steps go by runs
        in one compiled call (:func:`~hri_games.envs.backends.kuka_steps.steps`, the same calls
        in C), and this loop takes the steps that it leaves: those near the reach wall, and the
        refreshes. ``start``: ``(k, why)`` where :meth:`end_compiled` continues a call."""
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
                    _raise_non_finite(command, x_d)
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
                            _raise_non_finite(command, x_d)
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
        out = _read(Z, segments)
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
        position = _row(position, "position", self.m)
        velocity = _row(velocity, "velocity", self.m)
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


def _read(Z: np.ndarray, segments: list[tuple[int, np.ndarray]]) -> np.ndarray:
    """The trace ``(n, 10)`` from the ``n + 1`` stacked step vectors ``Z`` (C order): row ``k``
    is ``[Z[k], Z[k + 1]] @ R`` with the readout ``R`` (92 x 10) in force at step ``k``
    (:func:`kuka_law.readout <hri_games.envs.backends.kuka_law.readout>`, which the one-call
    env step uses too).

    Columns: position and velocity after the step, robot force (``F``: the caller puts ``u``
    back at the wall) and human force at its start (unit entries of ``R``: exact copies), then
    the sensed force, step ``k``'s residual ``G (M (q'_{k+1} - q'_k)/dt + g + c + D_j q'_k -
    tau_k)``.
    """
    n = Z.shape[0] - 1
    out = np.empty((n, 10))
    bounds = [k for k, _ in segments[1:]] + [n]
    for (start, R), stop in zip(segments, bounds, strict=True):
        kuka_law.readout(Z, start, stop, R, out)
    return out


def _unpack(command: PhysicsCommand, m: int = 2) -> tuple[float, ...]:
    """The command's six ``(1, m)`` fields as 12 plain floats, field after field, checked."""
    c = command
    try:  # fast path, ~1 us: real arrays of shape (1, 2); the loop below has the last word
        ((a0, a1),), ((b0, b1),), ((c0, c1),), ((d0, d1),), ((e0, e1),), ((f0, f1),) = (
            c.robot_force.tolist(), c.robot_stiffness.tolist(), c.human_force.tolist(),
            c.human_point.tolist(), c.human_stiffness.tolist(), c.human_damping.tolist(),
        )  # fmt: skip
        values = (a0, a1, b0, b1, c0, c1, d0, d1, e0, e1, f0, f1)
        # sum() refuses complex and str; ints and bools are the floats asarray would give
        if m == 2 and isfinite(sum(values)):
            return values
    except (AttributeError, TypeError, ValueError):  # not arrays, another shape, not real
        pass
    for name in COMMAND_FIELDS:
        value = np.asarray(getattr(command, name), dtype=float)
        if value.shape != (1, m):
            raise ValueError(
                f"command.{name} must have shape (1, {m}) (a batch of the kuka backend's one "
                f"env), got {value.shape}"
            )
        if not np.all(np.isfinite(value)):
            raise NonFiniteError(f"command.{name} must be finite, got {value}")
    rows = np.array([getattr(command, name)[0] for name in COMMAND_FIELDS], dtype=float)
    return tuple(rows.ravel().tolist())


def _unpack_packed(command: np.ndarray, m: int = 2) -> np.ndarray:
    """The packed command ``(6, 1, m)`` (the fields of :class:`PhysicsCommand` in order) as a
    C-ordered float64 array, checked as :func:`_unpack` checks the named tuple."""
    command = np.asarray(command)
    if command.ndim != 3 or command.shape[0] != len(COMMAND_FIELDS):
        raise ValueError(
            f"command must have shape (6, 1, {m}) (the PhysicsCommand fields of the kuka "
            f"backend's one env), got {command.shape}"
        )
    return np.array(_unpack(PhysicsCommand(*command), m), _FLOAT).reshape(6, 1, m)


def _unpack_x_d(x_d: np.ndarray, m: int = 2) -> np.ndarray:
    """``x_d`` ``(n, 1, m)``, finite, as a C-ordered float64 ``(n, 1, m)``."""
    x_d = np.asarray(x_d, dtype=float)
    if x_d.ndim != 3 or x_d.shape[1:] != (1, m) or x_d.shape[0] == 0:
        raise ValueError(f"x_d must have shape (n, 1, {m}) with n >= 1, got {x_d.shape}")
    if not np.isfinite(x_d).all():
        # a ValueError, not NonFiniteError: x_d is the env's reference, never an agent's output
        raise ValueError(f"x_d must be finite, got {x_d.reshape(-1, m).tolist()}")
    return np.ascontiguousarray(x_d)


def _raise_non_finite(command: np.ndarray, x_d: np.ndarray) -> None:
    """The error of the first non-finite input (the command's, then ``x_d``'s)."""
    _unpack_packed(command)
    _unpack_x_d(x_d)
    raise AssertionError("unreachable: control found a non-finite input")  # pragma: no cover


def _row(value, name: str, m: int = 2) -> np.ndarray:
    """A ``(1, m)`` argument of the batched contract as its one finite ``(m,)`` row."""
    array = as_numbers(value, name)
    if array.shape != (1, m):
        raise ValueError(
            f"{name} must have shape (1, {m}) (a batch of the kuka backend's one env), "
            f"got {array.shape}"
        )
    return as_vector(array[0], name, m)
