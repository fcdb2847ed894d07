"""The kuka backend's options: :class:`KukaOptions`, the ``**options`` of
:class:`~hri_games.envs.backends.kuka.KukaBackend` (and the env's ``backend_options``), validated.

No PyBullet here: the options are plain numbers, checked when they are built.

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
translational Jacobian's smallest singular value 0.19 m/rad or more.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hri_games._validation import as_vector, check_positive_scalar

__all__ = ["IIWA14_TORQUE_LIMITS", "POINTING_DOWN", "REST_POSTURE", "KukaOptions"]

IIWA14_TORQUE_LIMITS = (320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0)  # N m, LBR iiwa 14 R820
POINTING_DOWN = (0.0, 1.0, 0.0, 0.0)  # pi about world Y: the tool axis along -Z
REST_POSTURE = (0.0, 0.28, 0.0, -1.576, 0.0, 1.285, 0.0)  # IK at (0.5, 0, 0.55), elbow up
_NONNEGATIVE = ("posture_stiffness", "posture_damping", "added_damping", "joint_damping",
                "joint_limit_margin", "joint_limit_stiffness", "joint_limit_damping",
                "wall_stiffness", "wall_damping")  # fmt: skip
_POSITIVE = ("plane_height", "hold_frequency", "hold_damping_ratio", "max_task_inertia",
             "ik_tolerance")  # fmt: skip
_SWITCHES = ("ground_plane", "c_api")


@dataclass(frozen=True)
class KukaOptions:
    """Options of :class:`~hri_games.envs.backends.kuka.KukaBackend`, validated; see the module
    docstring's table."""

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
