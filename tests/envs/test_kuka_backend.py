"""The PyBullet KUKA backend against closed forms and the reference model (1).

Independent references: model (1) integrated exactly (``zoh_discretize``) for the tracking test,
the static deflection ``f / K`` for the human force, the force actually applied by the backend
(``StepTrace.human_force``, computed from the command, not from the sensing) for the sensing
test, and ``pybullet.isConnected`` for the client life cycle.
"""

from __future__ import annotations

import math
import sys

import numpy as np
import pybullet
import pytest

from hri_games.envs.backends.base import TRACE_FIELDS, PhysicsCommand, StepTrace
from hri_games.envs.backends.bullet import quaternion_error, task_maps
from hri_games.envs.backends.bullet_capi import c_api
from hri_games.envs.backends.kuka import KukaBackend
from hri_games.errors import NonFiniteError
from hri_games.model import ImpedanceModel, zoh_discretize
from hri_games.trajectory import MinimumJerkTrajectory

pytestmark = pytest.mark.kuka

DT = 1e-3
P0, P1 = np.array([0.40, -0.20]), np.array([0.50, 0.0])
ZERO = np.zeros(2)


def command(robot_force=ZERO, stiffness=ZERO, human_force=ZERO, point=ZERO, k_h=ZERO, d_h=ZERO):
    """A command of the batched contract: every field ``(1, 2)``."""
    return PhysicsCommand(
        *(
            np.asarray(a, dtype=float).reshape(1, 2)
            for a in (robot_force, stiffness, human_force, point, k_h, d_h)
        )
    )


def hold(point, n: int) -> np.ndarray:
    """``x_d`` at ``point`` for ``n`` physics steps, ``(n, 1, 2)``."""
    return np.tile(np.asarray(point, dtype=float), (n, 1, 1))


def run(backend, cmd, x_d) -> StepTrace:
    """``backend.simulate`` on an ``(n, 2)`` path; the trace of the one env, ``(n, 2)`` fields."""
    trace = backend.simulate(cmd, np.asarray(x_d, dtype=float)[:, None, :])
    for field in TRACE_FIELDS:
        assert getattr(trace, field).shape == (len(x_d), 1, 2), field
    return StepTrace(*(getattr(trace, field)[:, 0] for field in TRACE_FIELDS))


@pytest.fixture
def backend():
    b = KukaBackend(DT, ImpedanceModel.paper())
    yield b
    b.close()


def hold_errors(backend: KukaBackend) -> tuple[float, float]:
    """Height error (m) and tool tilt (rad) of the current state."""
    x, quat = backend.end_effector_pose()
    tilt = np.linalg.norm(quaternion_error(backend.options.orientation, quat))
    return abs(x[2] - backend.options.plane_height), float(tilt)


def test_urdf_loads_and_steps_one_second_without_nan(backend):
    backend.reset([P0], [ZERO])
    cmd = command(stiffness=[300.0, 300.0], point=[0.6, 0.1], k_h=[500.0, 500.0], d_h=[10.0, 10.0])
    for _ in range(10):  # 1 s in 100 ms control steps
        trace = run(backend, cmd, np.tile(P1, (100, 1)))
        for field in ("position", "velocity", "robot_force", "human_force", "sensed_force"):
            arr = getattr(trace, field)
            assert arr.shape == (100, 2) and arr.dtype == np.float64
            assert np.all(np.isfinite(arr)), field
        q = backend.joint_positions()
        assert np.all(q > backend.joint_lower) and np.all(q < backend.joint_upper)
        # base.py's force law, from the state each physics step starts from
        x, v = trace.position[:-1], trace.velocity[:-1]
        np.testing.assert_allclose(trace.robot_force[1:], 300.0 * (P1 - x), rtol=1e-12)
        f = 500.0 * (np.array([0.6, 0.1]) - x) - 10.0 * v
        np.testing.assert_allclose(trace.human_force[1:], f, rtol=1e-12, atol=1e-12)
    height, tilt = hold_errors(backend)
    assert height < 1e-3 and tilt < 1e-2


def test_holds_position_height_and_orientation_at_rest_under_gravity(backend):
    backend.reset([P0], [ZERO])
    trace = run(backend, command(), np.tile(P0, (1000, 1)))
    assert np.max(np.abs(trace.position - P0)) < 1e-6
    assert np.max(np.abs(trace.velocity)) < 1e-6
    height, tilt = hold_errors(backend)
    assert height < 1e-6 and tilt < 1e-6


def test_tracks_like_model_1_at_rest_points_with_the_arms_own_transient(backend):
    """300 N/m towards a minimum-jerk x_d P1 -> P0 (2 s), then 3.5 s at rest.

    Reference: the closed loop of model (1), ``M_d x'' + C_d x' = K (x_d - x)``, discretised
    exactly with x_d held per physics step, as the backend samples it. Measured: 8 mm largest
    transient difference (the arm's ~3-9 kg against M_d = 3 g, lightly damped by C_d), 0.15 mm
    at the end; tolerances 15 mm and 1 mm.
    """
    n, K = 6000, 300.0
    path = MinimumJerkTrajectory(np.array([P1, P0]), np.array([0.5, 2.5]))
    x_d = path(np.arange(n) * DT)[0]
    backend.reset([P1], [ZERO])
    trace = run(backend, command(stiffness=[K, K]), x_d)

    model = ImpedanceModel.paper()
    m, c = model.M[0, 0], model.C[0, 0]
    Ad, Bd = zoh_discretize(np.array([[0.0, 1.0], [-K / m, -c / m]]), np.array([0.0, K / m]), DT)
    state = np.stack([P1, ZERO])  # rows x, x'; columns the two axes
    reference = np.empty((n, 2))
    for k in range(n):
        state = Ad @ state + Bd @ x_d[k][None, :]
        reference[k] = state[0]
    error = np.linalg.norm(trace.position - reference, axis=1)
    assert error[-1] < 1e-3
    assert error.max() < 15e-3
    assert error.max() > 1e-3  # the inertia mismatch is visible, as intended


def test_constant_human_force_gives_static_deflection_and_is_sensed():
    """f / K at rest (closed form), and the sensed force equals the applied one.

    Extra planar damping only settles the lightly damped arm sooner: the static deflection does
    not depend on damping.
    """
    b = KukaBackend(DT, ImpedanceModel.paper(), added_damping=60.0)
    try:
        f, K = np.array([10.0, -5.0]), np.array([300.0, 300.0])
        b.reset([P1], [ZERO])
        trace = run(b, command(stiffness=K, human_force=f), np.tile(P1, (3000, 1)))
        np.testing.assert_allclose(trace.position[-1], P1 + f / K, rtol=0, atol=1e-4)
        np.testing.assert_allclose(trace.human_force, np.tile(f, (3000, 1)), rtol=0, atol=0)
        np.testing.assert_allclose(trace.sensed_force[-500:], np.tile(f, (500, 1)), atol=1e-3)
    finally:
        b.close()


@pytest.mark.parametrize(("refresh", "tolerance"), [(1, 1e-8), (10, 0.03)])
def test_sensed_force_follows_the_applied_force_in_transients(refresh, tolerance):
    """A human arm spring-damper pulling the point (up to 50 N): joint-torque sensing.

    Every physics step (refresh 1) the estimate is exact to rounding; at the default 10-step
    refresh of M and Jbar' the error stays within 3 % of the force (measured 1 %).
    """
    b = KukaBackend(DT, ImpedanceModel.paper(), inertia_refresh_steps=refresh)
    try:
        b.reset([P1], [ZERO])
        cmd = command(stiffness=[300.0, 300.0], point=[0.6, 0.1], k_h=[500.0, 500.0], d_h=[10, 10])
        trace = run(b, cmd, np.tile(P1, (1000, 1)))
        scale = np.abs(trace.human_force).max()
        assert scale > 40.0
        assert np.abs(trace.sensed_force - trace.human_force).max() < tolerance * scale
    finally:
        b.close()


def test_multi_rate_refresh_barely_changes_the_motion():
    """Refreshing J, M and the maps every 10 steps instead of every step: measured 0.06 mm."""
    x_d = MinimumJerkTrajectory(np.array([P1, P0]), np.array([0.0, 1.5]))(np.arange(2000) * DT)[0]
    paths = []
    for refresh in (1, 10):
        b = KukaBackend(DT, ImpedanceModel.paper(), inertia_refresh_steps=refresh)
        try:
            b.reset([P1], [ZERO])
            paths.append(run(b, command(stiffness=[300.0, 300.0]), x_d).position)
        finally:
            b.close()
    assert np.abs(paths[0] - paths[1]).max() < 1e-4


def test_reset_places_the_point_with_the_requested_velocity(backend):
    v = np.array([0.1, -0.05])
    backend.reset([P0], [v])
    assert backend.num_envs == 1
    assert backend.position().shape == backend.velocity().shape == (1, 2)
    np.testing.assert_allclose(backend.position(), [P0], atol=1e-9)
    np.testing.assert_allclose(backend.velocity(), [v], atol=1e-9)
    height, tilt = hold_errors(backend)
    assert height < 1e-9 and tilt < 1e-9
    linear, _ = backend.sim.link_velocity("arm", 6)  # the wrapper's typed getters agree
    np.testing.assert_allclose(backend.sim.link_position("arm", 6)[:2], P0, atol=1e-9)
    np.testing.assert_allclose(linear, [*v, 0.0], atol=1e-9)
    out = backend.position()
    out[0, 0] = 99.0  # a copy, not a view of the state
    assert backend.position()[0, 0] == pytest.approx(P0[0])
    for envs in ([0], 0, [True], np.array([0])):  # the selections of the one env
        backend.reset([P1], [ZERO], envs=envs)
        np.testing.assert_allclose(backend.position(), [P1], atol=1e-9)
    backend.reset([P0], [ZERO], envs=[])  # an empty selection leaves the env alone
    np.testing.assert_allclose(backend.position(), [P1], atol=1e-9)


def test_same_inputs_give_identical_traces_and_resets_do_not_depend_on_history():
    cmd = command(stiffness=[300.0, 300.0], human_force=[5.0, 2.0])
    x_d = np.tile(P0, (300, 1))
    a, b = KukaBackend(DT, ImpedanceModel.paper()), KukaBackend(DT, ImpedanceModel.paper())
    try:
        a.reset([P1], [ZERO])
        first = run(a, cmd, x_d)
        run(b, command(robot_force=[20.0, 0.0]), np.tile(P1, (123, 1)))  # some history
        b.reset([P1], [ZERO])
        second = run(b, cmd, x_d)
        a.reset([P1], [ZERO])  # from the cached state this time
        third = run(a, cmd, x_d)
        for field in ("position", "velocity", "sensed_force"):
            np.testing.assert_array_equal(getattr(first, field), getattr(second, field))
            np.testing.assert_array_equal(getattr(first, field), getattr(third, field))
    finally:
        a.close()
        b.close()


def test_a_trace_does_not_depend_on_how_the_steps_are_split_into_calls():
    """One call of 35 steps against 35 calls of one step and calls of 7 (refreshes of J, M and
    the sensing map fall inside, at the end and at the start of calls): identical traces, the
    sensed force to rounding (its products run over blocks of other sizes)."""
    cmd = command(stiffness=[300.0, 300.0], point=[0.6, 0.1], k_h=[500.0, 500.0], d_h=[10, 10])
    x_d = np.tile(P0, (35, 1))
    traces = []
    for chunk in (35, 1, 7):
        b = KukaBackend(DT, ImpedanceModel.paper(), ground_plane=False)
        try:
            b.reset([P1], [ZERO])
            parts = [run(b, cmd, x_d[i : i + chunk]) for i in range(0, 35, chunk)]
            traces.append([np.concatenate([getattr(p, f) for p in parts]) for f in TRACE_FIELDS])
        finally:
            b.close()
    for other in traces[1:]:
        for field, a, b in zip(TRACE_FIELDS, traces[0], other, strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 if field == "sensed_force" else 0)


def test_reach_wall_stops_the_point_inside_the_annulus_with_the_hold_intact(backend):
    r_min, r_max = backend.reach_limits
    assert 0.30 < r_min < 0.40 < 0.72 < r_max < 0.78  # the scenarios' points lie inside
    pushes = (  # a constant push outwards, a spring towards a point too close to the base
        (command(robot_force=[100.0, 0.0]), P1, r_max),
        (command(stiffness=[300.0, 300.0]), np.array([0.2, 0.0]), r_min),
    )
    for cmd, x_d, limit in pushes:
        backend.reset([P1], [ZERO])
        trace = run(backend, cmd, np.tile(x_d, (1500, 1)))
        radius = np.hypot(*trace.position.T)
        assert np.all(np.abs(radius - limit)[-100:] < 0.01)
        q = backend.joint_positions()
        assert np.all(q > backend.joint_lower) and np.all(q < backend.joint_upper)
        height, tilt = hold_errors(backend)
        assert height < 1e-3 and tilt < 1e-2


def test_render_returns_an_rgb_image_headless(backend):
    image = backend.render(64, 48)
    assert image.shape == (48, 64, 3) and image.dtype == np.uint8
    assert image.std() > 0.0  # not a blank frame


def test_close_twice_is_harmless_and_cycles_leak_no_client():
    ids = []
    for _ in range(50):
        b = KukaBackend(DT, ImpedanceModel.paper(), ground_plane=False)
        ids.append(b.sim.client_id)
        assert pybullet.isConnected(physicsClientId=ids[-1])
        b.close()
        b.close()
    with pytest.raises(ValueError, match="reachable"):  # a failed construction closes too
        KukaBackend(DT, ImpedanceModel.paper(), home_position=(1.5, 0.0))
    assert not any(pybullet.isConnected(physicsClientId=i) for i in range(max(ids) + 2))


def test_bad_arguments_name_the_argument(backend):
    with pytest.raises(TypeError, match="plane_hieght"):
        KukaBackend(DT, ImpedanceModel.paper(), plane_hieght=0.5)
    with pytest.raises(TypeError, match="impedance"):
        KukaBackend(DT, "paper")
    with pytest.raises(ValueError, match="physics_dt"):
        KukaBackend(0.0, ImpedanceModel.paper())
    with pytest.raises(ValueError, match="hold_frequency"):
        KukaBackend(DT, ImpedanceModel.paper(), hold_frequency=-1.0)
    bad_commands = (  # each field must be (1, 2): unbatched (m,) and N > 1 are refused
        (command()._replace(human_point=np.zeros(2)), r"command.human_point .*\(1, 2\).*\(2,\)"),
        (command()._replace(robot_force=np.zeros((2, 2))), r"command.robot_force .*\(2, 2\)"),
    )
    for cmd, message in bad_commands:
        with pytest.raises(ValueError, match=message):
            backend.simulate(cmd, hold(P1, 1))
    with pytest.raises(NonFiniteError, match="robot_stiffness"):
        backend.simulate(command(stiffness=[np.nan, 0.0]), hold(P1, 1))
    for x_d in (np.zeros((3, 2)), np.zeros((3, 2, 2)), np.zeros((3, 1, 3)), np.zeros((0, 1, 2))):
        with pytest.raises(ValueError, match=r"x_d must have shape \(n, 1, 2\)"):
            backend.simulate(command(), x_d)
    bad = hold(P1, 3)
    bad[1, 0, 1] = np.inf
    before = backend.position()
    with pytest.raises(ValueError, match="x_d must be finite"):
        backend.simulate(command(), bad)
    np.testing.assert_array_equal(backend.position(), before)  # refused before any step
    for args, message in (
        ((np.zeros(3), [ZERO]), r"position must have shape \(1, 2\)"),
        (([P1], ZERO), r"velocity must have shape \(1, 2\)"),
        (([[np.nan, 0.0]], [ZERO]), "position"),
    ):
        with pytest.raises(ValueError, match=message):
            backend.reset(*args)
    with pytest.raises(ValueError, match="envs must select"):
        backend.reset([P1], [ZERO], envs=[1])
    with pytest.raises(ValueError, match="not reachable"):
        backend.reset([[1.5, 0.0]], [ZERO])


def test_commands_of_other_real_types_act_as_their_float_values():
    """int arrays, float32 arrays and nested lists: the same trace as float64 arrays."""
    traces = []
    as_ints = (np.array([[20, 0]]), np.array([[300, 300]]))
    as_f32 = tuple(a.astype(np.float32) for a in as_ints)
    as_lists = tuple(a.tolist() for a in as_ints)
    for robot_force, stiffness in (tuple(a.astype(float) for a in as_ints), as_ints, as_f32,
                                   as_lists):  # fmt: skip
        b = KukaBackend(DT, ImpedanceModel.paper(), ground_plane=False)
        try:
            b.reset([P1], [ZERO])
            cmd = command()._replace(robot_force=robot_force, robot_stiffness=stiffness)
            traces.append(b.simulate(cmd, hold(P0, 20)).position)
        finally:
            b.close()
    for other in traces[1:]:
        np.testing.assert_array_equal(other, traces[0])


def test_calls_after_close_name_the_cause():
    b = KukaBackend(DT, ImpedanceModel.paper(), ground_plane=False)
    b.close()
    with pytest.raises(RuntimeError, match=r"reset\(\) on a closed kuka backend"):
        b.reset([P1], [ZERO])
    with pytest.raises(RuntimeError, match=r"simulate\(\) on a closed kuka backend"):
        b.simulate(command(), hold(P1, 1))


def test_task_maps_match_their_definitions_with_explicit_inverses():
    """The maps of the refresh against their textbook forms (``numpy.linalg.inv``)."""
    rng = np.random.default_rng(3)
    root = rng.normal(size=(7, 7))
    M = root @ root.T + 7.0 * np.eye(7)  # a mass matrix: symmetric positive definite
    J = rng.normal(size=(6, 7))
    maps = task_maps(M, J, 2, max_inertia=1e9)  # no eigenvalue near the cap
    A = np.linalg.solve(M, J.T)
    Lam = np.linalg.inv(J @ A)
    Jc, Ac = J[2:], A[:, 2:]
    Lam_c = np.linalg.inv(Jc @ Ac)
    eye = np.eye(7)
    np.testing.assert_allclose(maps["T_F"], (eye - Jc.T @ Lam_c @ Ac.T) @ J[:2].T, atol=1e-12)
    np.testing.assert_allclose(maps["T_c"], Jc.T @ Lam_c, atol=1e-12)
    np.testing.assert_allclose(maps["P"], eye - J.T @ Lam @ A.T, atol=1e-12)
    np.testing.assert_allclose(maps["G"], (Lam @ A.T)[:2], atol=1e-12)


def test_applied_torques_are_the_control_law_term_by_term():
    """The torques a step applied (read back from the simulator's dynamics) against the law of
    the module docstring evaluated term by term from the simulator's state: the folded torque
    map (damping, hold gains and rotation error inside one product) is the same law."""
    b = KukaBackend(DT, ImpedanceModel.paper(), inertia_refresh_steps=1, added_damping=4.0)
    try:
        b.reset([P1], [[0.1, -0.05]])
        kick = command(robot_force=[30.0, -20.0], stiffness=[300.0, 200.0])
        run(b, kick, np.tile(P0, (40, 1)))  # moving, the tool slightly off its hold
        opt, client, body = b.options, b.sim.client, b._body
        joints = list(range(7))
        states = client.getJointStates(body, joints)
        q, qd = [s[0] for s in states], [s[1] for s in states]
        link = client.getLinkState(body, 6, 1, 1)
        x, quat, v, w = (np.array(link[i]) for i in (0, 1, 6, 7))
        e = np.array(quaternion_error(opt.orientation, quat))
        assert 1e-6 < np.linalg.norm(e) < 0.05 and np.linalg.norm(v) > 0.01  # a real test case
        M = np.array(client.calculateMassMatrix(body, q))
        lin, ang = client.calculateJacobian(body, 6, b._com, q, [0.0] * 7, [0.0] * 7)
        maps = task_maps(M, np.array(lin + ang), 2, opt.max_task_inertia)
        cg = np.array(client.calculateInverseDynamics(body, q, qd, [0.0] * 7))
        C = ImpedanceModel.paper().damping + opt.added_damping * np.eye(2)
        u = np.array([30.0, -20.0]) + np.array([300.0, 200.0]) * (P0 - x[:2])
        F = u - C @ v[:2]
        kp, kd = opt.hold_frequency**2, 2.0 * opt.hold_damping_ratio * opt.hold_frequency
        a_c = kp * np.array([opt.plane_height - x[2], *e]) - kd * np.array([v[2], *w])
        q, qd = np.array(q), np.array(qd)
        tau0 = opt.posture_stiffness * (np.array(opt.rest_posture) - q) - opt.posture_damping * qd
        expected = cg + maps["T_F"] @ F + maps["T_c"] @ a_c + maps["P"] @ tau0
        expected = np.clip(expected, -np.array(opt.torque_limits), opt.torque_limits)
        run(b, kick, P0[None])
        # the torque the step applied, from the simulator's own dynamics over that step (no
        # external force, no joint damping): M (q'_{k+1} - q'_k) / dt + g + c
        qd_next = np.array([s[1] for s in client.getJointStates(body, joints)])
        applied = M @ (qd_next - qd) / DT + cg
        np.testing.assert_allclose(applied, expected, rtol=0, atol=1e-6)
    finally:
        b.close()


def test_compiled_refresh_gives_the_numpy_maps_and_declines_where_the_cap_acts():
    """The refresh's compiled maps (``refresh_maps``) against the numpy path built on
    :func:`task_maps` (``_assemble``), at moving states; where a task inertia would be capped
    the compiled call writes nothing and declines, and the numpy path (which caps) is taken."""
    from hri_games.envs.backends.kuka_law import refresh_maps

    b = KukaBackend(DT, ImpedanceModel.paper(), added_damping=4.0, joint_damping=0.3)
    try:
        b.reset([P1], [[0.1, -0.05]])
        opt = b.options
        for _ in range(3):
            run(b, command(robot_force=[30.0, -20.0], stiffness=[300.0, 200.0]), hold(P0, 25)[:, 0])
            M = np.array(b._mass_matrix(b._body, b._q))
            J = b._jacobian_matrix()
            args = (b._state_map, b._posture_map, b._hold_kp * b._height, DT, opt.joint_damping)
            b._assemble(M, J, S_numpy := np.zeros((92, 2)))
            Bt_numpy = b._Bt.copy()
            b._Bt[:] = np.nan  # every row the compiled call writes is compared
            b._Bt[32:39] = np.eye(7)  # the g + c rows: constant, written once at construction
            b._Bt[2:4] = b._Bt[39:46] = 0.0  # the human force and torque slots do not act
            S = np.zeros((92, 2))
            assert refresh_maps(M, J, opt.max_task_inertia, *args, b._Bt, S)
            np.testing.assert_allclose(b._Bt, Bt_numpy, rtol=1e-12, atol=1e-9)
            np.testing.assert_allclose(S, S_numpy, rtol=1e-12, atol=1e-9)
            capped = np.full((92, 2), 7.0)
            assert not refresh_maps(M, J, 1.0, *args, b._Bt, capped)  # Lam ~3-9 kg > 1 kg
            np.testing.assert_array_equal(capped, 7.0)
    finally:
        b.close()
    capped_backend = KukaBackend(DT, ImpedanceModel.paper(), max_task_inertia=1.0)
    try:  # the numpy path every refresh: the point still holds its height and orientation
        capped_backend.reset([P1], [ZERO])
        trace = run(capped_backend, command(stiffness=[300.0, 300.0]), np.tile(P0, (300, 1)))
        assert np.all(np.isfinite(trace.sensed_force))
        height, tilt = hold_errors(capped_backend)
        assert height < 1e-3 and tilt < 1e-2
    finally:
        capped_backend.close()


# Traces of the implementation before the step vector and the compiled refresh (commit
# 7b61c2f): steps 9, 99 and the last of 300 (in calls of 10 and of 7 steps). The present one
# differs by rounding only (measured up to 1.5e-11 N and 3e-14 m over ten scenarios: pulls,
# minimum-jerk paths in calls of 1, 7 and 10 steps, walls, clipping, the joint barrier);
# tolerances 1e-9 m, 1e-9 m/s and 1e-7 N.
_REFERENCE = {
    "pull": {
        "position": [[0.5014506519963937, 0.0013958073290845805],
                     [0.5229095528444591, 0.05046072913939556],
                     [0.5999395981060762, 0.0782882844217887]],
        "velocity": [[0.16618578542416565, 0.20013716005456625],
                     [0.34679692863324896, 0.7097551911932498],
                     [0.21165441880745697, -0.36982827016326375]],
        "robot_force": [[-0.3853278907130053, -0.3587077105676689],
                        [-6.768658276836714, -14.92541499874961],
                        [-29.918339890557455, -23.597402608107615]],
        "human_force": [[47.671993775793766, 47.49414981359584],
                        [35.27063278633052, 18.0147725246552],
                        [-2.0184787635023382, 14.361100132277333]],
        "sensed_force": [[47.76941746524216, 47.50238920793208],
                         [35.40555637522357, 17.54043892505956],
                         [-2.1672045096395323, 14.387713616760948]],
    },
    "wall": {
        "position": [[0.5006323293066921, -2.7883254791558163e-05],
                     [0.5553617341164488, -0.0020366290128558248],
                     [0.7638327892427648, -0.009776570308940134]],
        "velocity": [[0.11475585393899917, -0.005030357912253976],
                     [1.0560344494071512, -0.03479498044191467],
                     [0.08119761756021147, -0.03486711658973456]],
        "robot_force": [[100.0, 0.0], [100.0, 0.0], [100.0, 0.0]],
        "human_force": [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]],
        "sensed_force": [[0.03466713958755463, -0.012011209881464424],
                         [1.0810092819774582, 0.015445479019319919],
                         [-0.7277610714595539, -0.058824792734554876]],
    },
}  # fmt: skip


@pytest.mark.parametrize("scenario", ["pull", "wall"])
def test_traces_equal_those_of_the_previous_implementation(scenario):
    """A human arm's pull (calls of 10 steps) and a push into the reach wall (calls of 7, the
    wall's force law and the refreshes inside calls) against the stored traces above."""
    cmd, chunk = {
        "pull": (command(stiffness=[300.0, 300.0], point=[0.6, 0.1], k_h=[500.0, 500.0],
                         d_h=[10.0, 10.0]), 10),
        "wall": (command(robot_force=[100.0, 0.0]), 7),
    }[scenario]  # fmt: skip
    b = KukaBackend(DT, ImpedanceModel.paper(), ground_plane=False)
    try:
        b.reset([P1], [ZERO])
        parts = [run(b, cmd, np.tile(P1, (chunk, 1))) for _ in range(300 // chunk)]
        last = 300 // chunk * chunk - 1
        for field, expected in _REFERENCE[scenario].items():
            got = np.concatenate([getattr(p, field) for p in parts])[[9, 99, last]]
            atol = 1e-7 if field.endswith("force") else 1e-9
            np.testing.assert_allclose(got, expected, rtol=0, atol=atol, err_msg=field)
    finally:
        b.close()


def _twins_pulled_into_the_wall(c_api=(True, True)):
    """Two backends at P1 (``c_api``: their options) and the command of a human arm's pull into
    the reach wall."""
    cmd = command(robot_force=[60.0, 0.0], stiffness=[300.0, 300.0], point=[0.9, 0.1],
                  k_h=[400.0, 400.0], d_h=[10.0, 10.0])  # fmt: skip
    twins = [KukaBackend(DT, ImpedanceModel.paper(), ground_plane=False, c_api=c)
             for c in c_api]  # fmt: skip
    for b in twins:
        b.reset([P1], [ZERO])
    return cmd, twins


def test_packed_calls_give_the_named_tuple_traces_bit_for_bit():
    """``simulate_packed`` (the env's call: the command's fields stacked, the trace's fields
    along axis 2) against ``simulate`` on twin backends: a human arm's pull into the reach wall,
    in calls of 1, 7 and 10 steps; bad packed commands name the argument."""
    cmd, twins = _twins_pulled_into_the_wall()
    try:
        for n in (1, 7, 10) * 20:
            x_d = hold(P1, n)
            named = np.stack(twins[0].simulate(cmd, x_d), axis=2)
            packed = twins[1].simulate_packed(np.stack(cmd), x_d)
            assert packed.shape == (n, 1, len(TRACE_FIELDS), 2)
            np.testing.assert_array_equal(packed, named)
        assert twins[1].position()[0, 0] > 0.73  # the pull reached the wall (r_max 0.74 m)
        b = twins[1]
        with pytest.raises(ValueError, match=r"command must have shape \(6, 1, 2\)"):
            b.simulate_packed(np.zeros((5, 1, 2)), hold(P1, 1))
        with pytest.raises(ValueError, match=r"command.robot_force must have shape \(1, 2\)"):
            b.simulate_packed(np.zeros((6, 2, 2)), hold(P1, 1))
        bad = np.stack(cmd)
        bad[4, 0, 1] = np.nan
        before = b.position(), b.joint_positions()
        with pytest.raises(NonFiniteError, match="human_stiffness"):
            b.simulate_packed(bad, hold(P1, 1))
        x_d = hold(P1, 3)
        x_d[2, 0, 1] = np.inf  # a non-finite sample of a later step: raised before the first
        with pytest.raises(ValueError, match="x_d must be finite"):
            b.simulate_packed(np.stack(cmd), x_d)
        after = b.position(), b.joint_positions()
        np.testing.assert_array_equal(after[0], before[0])  # nothing moved
        np.testing.assert_array_equal(after[1], before[1])
        # and the next call is the twin's (the failed calls left no trace in the state)
        np.testing.assert_array_equal(
            b.simulate_packed(np.stack(cmd), hold(P1, 4)),
            np.stack(twins[0].simulate(cmd, hold(P1, 4)), axis=2),
        )
    finally:
        for b in twins:
            b.close()


def _python_control(b, x, quat, v, w, q, qd, cg, tau, c, xd, human, armed):
    """The earlier implementation's per-step law, as it was written in Python and numpy (the
    reference of ``control``): the step vector, ``u``, the wall, the human force, the product,
    the joint barrier, the clip."""
    opt, (ax, ay, az, aw) = b.options, b.options.orientation
    b0, b1, b2, b3 = quat
    if ax * b0 + ay * b1 + az * b2 + aw * b3 < 0.0:
        b0, b1, b2, b3 = -b0, -b1, -b2, -b3
    z = np.array((0.0, 0.0, 0.0, 0.0, *x, *v, b0, b1, b2, b3, *w, *q, *qd, 1.0, *cg, *tau))
    rf0, rf1, K0, K1, hf0, hf1, hp0, hp1, Kh0, Kh1, Dh0, Dh1 = c
    x0, x1 = x[0], x[1]
    u0, u1 = rf0 + K0 * (xd[0] - x0), rf1 + K1 * (xd[1] - x1)
    r = math.hypot(x0, x1)
    wall = not b._r_lo <= r <= b._r_hi
    z[0], z[1] = u0, u1
    if wall:
        e0, e1 = x0 / r, x1 / r
        depth = (b._r_lo - r) if r < b._r_lo else (b._r_hi - r)
        push = opt.wall_stiffness * depth - opt.wall_damping * (v[0] * e0 + v[1] * e1)
        z[0], z[1] = u0 + push * e0, u1 + push * e1
    f0 = f1 = 0.0
    if human:
        f0 = hf0 + Kh0 * (hp0 - x0) - Dh0 * v[0]
        f1 = hf1 + Kh1 * (hp1 - x1) - Dh1 * v[1]
        z[2], z[3] = f0, f1
    torque = z.dot(b._Bt)
    lo, hi = b._soft
    if armed and (np.any(np.array(q) < lo) or np.any(np.array(q) > hi)):
        depth = np.minimum(np.array(q) - lo, 0.0) + np.maximum(np.array(q) - hi, 0.0)
        torque += (-opt.joint_limit_stiffness * depth
                   - opt.joint_limit_damping * (depth != 0.0) * np.array(qd))  # fmt: skip
    limits = np.array(opt.torque_limits)
    return tuple(np.minimum(np.maximum(torque, -limits), limits).tolist()), f0, f1, wall, z


def test_compiled_control_step_is_the_earlier_python_law_bit_for_bit():
    """``control`` (one compiled call a physics step) against the earlier Python and numpy
    law at random states: in and out of the reach annulus, joints inside and in the barrier's
    band, torques inside and beyond the limits, with and without a human arm: the same
    numbers exactly, the step vector included."""
    from hri_games.envs.backends.kuka_law import control

    b = KukaBackend(DT, ImpedanceModel.paper(), ground_plane=False, joint_limit_margin=0.3)
    try:
        rng = np.random.default_rng(7)
        generic = rng.normal(0.0, 30.0, b._Bt.shape)  # a generic map: every slot acts
        seen, barrier = set(), 0
        for i in range(400):
            b._Bt[:] = generic * 10.0 ** rng.uniform(-4.0, 0.0)  # torques in and beyond limits
            x = (*rng.uniform(-0.8, 0.8, 2), 0.55)
            quat = tuple(rng.normal(size=4) / 2.0)
            v, w = tuple(rng.normal(0, 0.5, 3)), tuple(rng.normal(0, 0.5, 3))
            q = tuple(rng.uniform(b.joint_lower, b.joint_upper))
            qd, cg, tau = (tuple(rng.normal(0, s, 7)) for s in (1.0, 20.0, 30.0))
            c = rng.normal(0, 50, 12) * rng.integers(0, 2, 12)
            xd, human, armed = rng.uniform(0.2, 0.8, 2), bool(i % 2), bool(i % 3)
            # the human slots (force, arm stiffness and damping) zero without a human, and one
            # or more of them nonzero with one (the arm's point alone is no human)
            c[[4, 5, 8, 9, 10, 11]] *= human
            c[(4, 5, 8, 9, 10, 11)[i % 6]] += human * rng.uniform(1.0, 50.0)
            c = tuple(c.tolist())
            ref_tau, ref_f0, ref_f1, ref_wall, ref_z = _python_control(
                b, x, quat, v, w, q, qd, cg, tau, c, xd, human, armed
            )
            Z = np.full((2, 46), np.nan)
            Z[1, 4:] = (*x, *v, *quat, *w, *q, *qd, 1.0, *cg, *tau)  # as the loop packs it
            got = control(Z, 1, math.hypot(x[0], x[1]), np.reshape(c, (6, 1, 2)),
                           np.array([[[0.0, 0.0]], [xd]]), b._Bt, b._law, armed, False)  # fmt: skip
            code = int(ref_wall) + 2 * int(human)
            assert got[:4] == (ref_tau, ref_f0, ref_f1, code)
            np.testing.assert_array_equal(Z[1], ref_z)
            assert np.isnan(Z[0]).all()  # only row k is written
            seen.add((ref_wall, max(map(abs, ref_tau)) >= min(b.options.torque_limits)))
            outside = np.any(np.array(q) < b._soft[0]) or np.any(np.array(q) > b._soft[1])
            barrier += armed and outside
        assert len(seen) == 4 and barrier > 20  # every case met
    finally:
        b.close()


def test_a_call_continues_from_the_last_calls_state_bit_for_bit():
    """Calls of the same length take state 0 from the last call's step vectors (a copy);
    against twin calls that pack it afresh from the simulator's tuples (as after a reset):
    the same traces exactly, through a human arm's pull into the reach wall."""
    cmd, twins = _twins_pulled_into_the_wall()
    try:
        reach = 0.0
        for n in (1,) * 150 + (10,) * 30:
            traces = []
            for b, fresh in zip(twins, (False, True), strict=True):
                if fresh:
                    b._carry = False  # what a reset leaves: state 0 packed from the tuples
                traces.append(b.simulate_packed(np.stack(cmd), hold(P1, n)))
            np.testing.assert_array_equal(traces[0], traces[1])
            reach = max(reach, traces[0][:, 0, 0, 0].max())
        assert reach > 0.73  # the pull reached the wall (r_max 0.74 m)
    finally:
        for b in twins:
            b.close()


def _linux_build():
    if not sys.platform.startswith("linux"):
        pytest.skip("the C API loop finds pybullet's client table in Linux builds only")


def test_the_c_api_loop_gives_the_python_calls_traces_bit_for_bit():
    """The steps through PyBullet's C API (``kuka_steps``) against the same steps through
    pybullet's Python functions (``c_api=False``) on twin backends: a human arm's pull into the
    reach wall (the steps near the wall are the Python loop's in both), in calls of 1, 7 and 10
    steps (refreshes inside calls and at their ends), then a reset and more steps: the traces
    and the simulator's state, bit for bit."""
    _linux_build()
    cmd, twins = _twins_pulled_into_the_wall(c_api=(True, False))
    try:
        assert twins[0]._api is not None and twins[1]._api is None
        reach = 0.0
        for n in (1, 7, 10) * 25 + (10,) * 30:
            traces = [b.simulate_packed(np.stack(cmd), hold(P1, n)) for b in twins]
            np.testing.assert_array_equal(traces[0], traces[1])
            assert np.array_equal(np.signbit(traces[0]), np.signbit(traces[1]))
            reach = max(reach, float(np.hypot(*traces[0][-1, 0, 0])))
        assert reach > 0.739  # the pull reached the wall (r_max 0.74 m): its steps were taken
        for b in twins:
            b.reset([P0], [[0.1, 0.0]])
        calm = command(stiffness=[300.0, 300.0], human_force=[5.0, -3.0])
        for n in (10, 1, 3):
            traces = [b.simulate_packed(np.stack(calm), hold(P1, n)) for b in twins]
            np.testing.assert_array_equal(traces[0], traces[1])
        for read in ("position", "velocity", "joint_positions"):
            np.testing.assert_array_equal(getattr(twins[0], read)(), getattr(twins[1], read)())
        np.testing.assert_array_equal(twins[0].end_effector_pose()[1],
                                      twins[1].end_effector_pose()[1])  # fmt: skip
    finally:
        for b in twins:
            b.close()


def test_c_api_handles_are_checked_and_a_failed_call_names_the_step(backend):
    """The handle is the connection's (it sees the arm's 7 joints); a wrong body, a closed or
    unknown connection raise; a PyBullet call failing inside the loop raises RuntimeError with
    the step (here: the loop's table pointed at a body that does not exist)."""
    _linux_build()
    api = c_api()
    assert api is not None  # pybullet's wheels keep the symbol table the lookup reads
    client = backend.sim.client_id
    assert api.handle(client, backend._body, 7) == backend._api[0]
    with pytest.raises(RuntimeError, match="no usable C API handle"):
        api.handle(client, backend._body, 8)
    with pytest.raises(ValueError, match="client_id must be a pybullet connection"):
        api.handle(-1, backend._body, 7)
    other = KukaBackend(DT, ImpedanceModel.paper(), ground_plane=False)
    closed = other.sim.client_id
    other.close()
    with pytest.raises(RuntimeError, match="no usable C API handle"):
        api.handle(closed, 0, 7)
    backend._api[1] = 99  # no such body: the state request fails after the step
    with pytest.raises(RuntimeError, match="a PyBullet call failed in physics step 0 of 2"):
        backend.simulate(command(stiffness=[300.0, 300.0]), hold(P1, 2))


def test_a_connection_closed_from_outside_raises_instead_of_using_its_freed_handle():
    """``pybullet.disconnect`` of the backend's client (the env's is often id 0, pybullet's
    default): the next call raises, also when a new connection took the id, and never reads the
    freed handle (which crashed the process before the slot check)."""
    _linux_build()
    for reuse in (False, True):
        b = KukaBackend(DT, ImpedanceModel.paper(), ground_plane=False)
        client, other = b.sim.client_id, None
        try:
            run(b, command(stiffness=[300.0, 300.0]), np.tile(P1, (3, 1)))
            pybullet.disconnect(physicsClientId=client)
            if reuse:
                other = pybullet.connect(pybullet.DIRECT)
                assert other == client
            with pytest.raises(RuntimeError, match=f"connection {client} was closed from outside"):
                run(b, command(stiffness=[300.0, 300.0]), np.tile(P1, (3, 1)))
        finally:
            if other is not None:
                pybullet.disconnect(physicsClientId=other)
            # closed on pybullet's side already: neither the backend nor its BulletClient (when
            # collected) may close the id again, which a later connection may hold by then
            b.sim._connected = False
            b.sim._client._client = -1


def test_the_client_table_lookup_declines_files_it_does_not_know(tmp_path):
    """Not an ELF file, or an ELF without pybullet's client table: no symbols (the backend then
    keeps pybullet's Python functions), never a guess."""
    from hri_games.envs.backends.bullet_capi import _symbols

    _linux_build()

    junk = tmp_path / "junk.so"
    junk.write_bytes(b"\x7fELF not really")
    assert _symbols(str(junk), {"sPhysicsClients1": 2}) is None
    assert _symbols(sys.executable, {"sPhysicsClients1": 2, "b3CanSubmitCommand": 11}) is None
    found = _symbols(pybullet.__file__, {"sPhysicsClients1": 2})
    assert found is not None and found["sPhysicsClients1"][1] == 8 * 1024  # 1024 handles


def test_a_handle_that_fails_its_check_leaves_the_python_loop_with_a_warning(monkeypatch):
    """Where the client table's entry does not pass its check, the backend warns and steps
    through pybullet's Python functions (the same numbers: the twin tests above)."""
    from hri_games.envs.backends import bullet_capi

    def refuse(self, client_id, body, num_joints):
        raise RuntimeError(f"pybullet connection {client_id} has no usable C API handle")

    monkeypatch.setattr(bullet_capi.CApi, "handle", refuse)
    with pytest.warns(RuntimeWarning, match="calls pybullet's Python functions instead"):
        b = KukaBackend(DT, ImpedanceModel.paper(), ground_plane=False)
    try:
        assert b._api is None
        trace = run(b, command(stiffness=[300.0, 300.0]), np.tile(P1, (5, 1)))
        assert np.isfinite(trace.position).all()
    finally:
        b.close()
