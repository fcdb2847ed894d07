"""The point backend against closed forms and an independent matrix-exponential solver."""

import numpy as np
import pytest

from hri_games.envs.backends import PhysicsCommand, StepTrace, make_backend
from hri_games.envs.backends.base import COMMAND_FIELDS, TRACE_FIELDS
from hri_games.envs.backends.point import PointBackend, diagonal_zoh
from hri_games.model import ImpedanceModel, zoh_discretize

M, C = 3e-3, 10.0  # the paper's M_d (kg) and C_d (N s/m) per axis


def command(m=2, *, robot_force=0.0, robot_stiffness=0.0, human_force=0.0, human_point=0.0,
            human_stiffness=0.0, human_damping=0.0, batch=()):  # fmt: skip
    def full(v):
        return np.broadcast_to(np.asarray(v, dtype=float), (*batch, m)).copy()

    values = (
        robot_force,
        robot_stiffness,
        human_force,
        human_point,
        human_stiffness,
        human_damping,
    )
    return PhysicsCommand(*(full(v) for v in values))


class Single:
    """A PointBackend of one env seen with ``(m,)`` shapes, as the closed forms are written."""

    def __init__(self, *args, **kwargs) -> None:
        self.backend = PointBackend(*args, **kwargs, num_envs=1)

    def reset(self, x, v) -> None:
        self.backend.reset(np.asarray(x)[None], np.asarray(v)[None])

    def simulate(self, cmd: PhysicsCommand, x_d):
        batched = PhysicsCommand(*(np.asarray(getattr(cmd, f))[None] for f in COMMAND_FIELDS))
        trace = self.backend.simulate(batched, np.asarray(x_d, dtype=float)[:, None])
        return StepTrace(*(getattr(trace, f)[:, 0].copy() for f in TRACE_FIELDS))


def closed_loop(mass, damping, stiffness, human_damping):
    """(A, B) of M x'' + (C + D_h) x' + (K + K_h) x = r, built here with matrices."""
    m = mass.shape[0]
    Minv = np.linalg.inv(mass)
    A = np.zeros((2 * m, 2 * m))
    A[:m, m:] = np.eye(m)
    A[m:, :m] = -Minv @ np.diag(stiffness)
    A[m:, m:] = -Minv @ (damping + np.diag(human_damping))
    return A, np.vstack([np.zeros((m, m)), Minv])


GRID = [
    (mass, c, k, h)
    for mass in (3e-3, 1.0)
    for c in (10.0, 16.0, 0.5)
    for k in (0.0, 1e-9, 1.0, 300.0, 3000.0, c * c / (4 * mass), 1.001 * c * c / (4 * mass),
              5 * c * c / (4 * mass))
    for h in (1e-5, 1e-4, 1e-3, 1e-2)
]  # fmt: skip


@pytest.mark.parametrize("mass, c, k, h", GRID)
def test_closed_form_zoh_equals_the_matrix_exponential(mass, c, k, h):
    A = np.array([[0.0, 1.0], [-k / mass, -c / mass]])
    Ad, Bd = zoh_discretize(A, np.array([[0.0], [1.0 / mass]]), h)
    a11, a12, a21, a22, b1, b2 = diagonal_zoh(mass, c, k, h)
    np.testing.assert_allclose(
        [[a11, a12], [a21, a22]], Ad, rtol=1e-9, atol=1e-12 * np.abs(Ad).max()
    )
    np.testing.assert_allclose([b1, b2], Bd[:, 0], rtol=1e-9, atol=1e-12 * np.abs(Bd).max())


def test_mass_damper_matches_the_analytic_solution():
    """Force F held, no springs: x(t) = x0 + F t/C + (M/C)(v0 - F/C)(1 - exp(-C t/M))."""
    backend = Single(1e-3)
    x0, v0, F = np.array([0.4, -0.2]), np.array([0.05, -0.1]), np.array([3.0, -7.0])
    backend.reset(x0, v0)
    trace = backend.simulate(command(robot_force=F / 2, human_force=F / 2), np.zeros((250, 2)))
    t = 1e-3 * np.arange(1, 251)[:, None]
    v_inf = F / C
    x = x0 + v_inf * t + (M / C) * (v0 - v_inf) * (1.0 - np.exp(-C * t / M))
    v = v_inf + (v0 - v_inf) * np.exp(-C * t / M)
    np.testing.assert_allclose(trace.position, x, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(trace.velocity, v, rtol=1e-11, atol=1e-14)


def test_force_mode_equals_impedance_model_step():
    model = ImpedanceModel.paper()
    backend = Single(1e-3, model)
    rng = np.random.default_rng(3)
    x, v = np.array([0.5, 0.1]), np.zeros(2)
    backend.reset(x, v)
    for _ in range(50):
        u, f = rng.normal(0, 20, 2), rng.normal(0, 20, 2)
        trace = backend.simulate(command(robot_force=u, human_force=f), np.zeros((1, 2)))
        x, v = model.step(x, v, u, f, 1e-3)
        np.testing.assert_allclose(trace.position[-1], x, rtol=1e-13)
        np.testing.assert_allclose(trace.velocity[-1], v, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("coupled", [False, True])
def test_springs_rendered_inside_the_step_equal_the_closed_loop_zoh(coupled):
    """Robot spring to x_d and human spring-damper to p, x_d held per physics step."""
    mass = np.array([[3e-3, 1e-3], [1e-3, 4e-3]]) if coupled else 3e-3 * np.eye(2)
    damping = np.array([[10.0, 2.0], [2.0, 12.0]]) if coupled else 10.0 * np.eye(2)
    model = ImpedanceModel(mass=mass, damping=damping)
    K, Kh, Dh = np.array([300.0, 800.0]), np.array([500.0, 0.0]), np.array([10.0, 0.0])
    u0, f0, p = np.array([1.0, -2.0]), np.array([0.5, 0.0]), np.array([0.6, 0.05])
    backend = Single(1e-3, model)
    z = np.array([0.45, -0.1, 0.0, 0.2])
    backend.reset(z[:2], z[2:])
    x_d = np.column_stack([np.linspace(0.4, 0.5, 20), np.linspace(-0.2, 0.0, 20)])
    cmd = command(robot_force=u0, robot_stiffness=K, human_force=f0, human_point=p,
                  human_stiffness=Kh, human_damping=Dh)  # fmt: skip
    trace = backend.simulate(cmd, x_d)
    A, B = closed_loop(mass, damping, K + Kh, Dh)
    Ad, Bd = zoh_discretize(A, B, 1e-3)
    for j in range(20):
        x, v = z[:2], z[2:]
        # atol: u0 and K (x_d - x) nearly cancel on X, so a relative tolerance alone is
        # below the rounding of the two terms (about 1e-13 N).
        np.testing.assert_allclose(
            trace.robot_force[j], u0 + K * (x_d[j] - x), rtol=1e-12, atol=1e-11
        )
        np.testing.assert_allclose(trace.human_force[j], f0 + Kh * (p - x) - Dh * v, rtol=1e-12)
        z = Ad @ z + Bd @ (u0 + f0 + K * x_d[j] + Kh * p)
        np.testing.assert_allclose(trace.position[j], z[:2], rtol=1e-11)
        np.testing.assert_allclose(trace.velocity[j], z[2:], rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(trace.sensed_force, trace.human_force)


def test_a_batch_equals_each_env_alone_exactly():
    rng = np.random.default_rng(0)
    N = 7
    batch = PointBackend(1e-3, num_envs=N)
    singles = [Single(1e-3) for _ in range(N)]
    x0, v0 = rng.uniform(0.3, 0.6, (N, 2)), rng.normal(0, 0.1, (N, 2))
    batch.reset(x0, v0)
    for i, s in enumerate(singles):
        s.reset(x0[i], v0[i])
    for step in range(30):
        fields = {
            "robot_force": rng.normal(0, 5, (N, 2)),
            "robot_stiffness": rng.uniform(0, 3000, (N, 2)) if step % 3 else np.full((N, 2), 300.0),
            "human_force": rng.normal(0, 5, (N, 2)),
            "human_point": rng.uniform(0.3, 0.6, (N, 2)),
            "human_stiffness": rng.uniform(0, 1500, (N, 2)) * (rng.random((N, 1)) < 0.5),
        }
        fields["human_damping"] = 0.02 * fields["human_stiffness"]
        x_d = rng.uniform(0.3, 0.6, (5, N, 2))
        trace = batch.simulate(PhysicsCommand(**fields), x_d)
        for i, s in enumerate(singles):
            one = s.simulate(PhysicsCommand(**{k: v[i] for k, v in fields.items()}), x_d[:, i])
            for name in ("position", "velocity", "robot_force", "human_force"):
                np.testing.assert_array_equal(getattr(trace, name)[:, i], getattr(one, name))


def test_cached_discretisation_follows_partial_changes():
    """Rows whose stiffness changes get new coefficients; the others keep theirs (exactly as a
    fresh backend would compute them)."""
    N = 4
    backend = PointBackend(1e-3, num_envs=N)
    backend.reset(np.full((N, 2), 0.5), np.zeros((N, 2)))
    K = np.full((N, 2), 300.0)
    backend.simulate(command(robot_stiffness=K, batch=(N,)), np.full((1, N, 2), 0.4))
    K[1, 0] = 2500.0
    start = backend.position(), backend.velocity()
    trace = backend.simulate(command(robot_stiffness=K, batch=(N,)), np.full((1, N, 2), 0.4))
    fresh = PointBackend(1e-3, num_envs=N)
    fresh.reset(*start)
    expect = fresh.simulate(command(robot_stiffness=K, batch=(N,)), np.full((1, N, 2), 0.4))
    np.testing.assert_array_equal(trace.position, expect.position)


def test_make_backend_by_name():
    backend = make_backend("point", physics_dt=1e-3, impedance=ImpedanceModel.paper(), num_envs=3)
    assert isinstance(backend, PointBackend) and backend.num_envs == 3
    with pytest.raises(ValueError, match="unknown backend 'mujoco'"):
        make_backend("mujoco", physics_dt=1e-3, impedance=ImpedanceModel.paper())
    with pytest.raises(ValueError, match="num_envs"):
        make_backend("kuka", physics_dt=1e-3, impedance=ImpedanceModel.paper(), num_envs=2)
