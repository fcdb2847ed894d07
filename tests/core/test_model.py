"""ImpedanceModel (1)-(3) and its exact discretisation, against closed forms."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from hri_games.model import ImpedanceModel, zoh_discretize


def mass_damper_closed_form(x0, v0, F, M, C, t):
    """M x'' + C x' = F (constant F), one axis: x(t) and x'(t) in closed form."""
    a = C / M
    v_inf = F / C
    v = v_inf + (v0 - v_inf) * np.exp(-a * t)
    x = x0 + v_inf * t + (v0 - v_inf) * (1.0 - np.exp(-a * t)) / a
    return x, v


def test_exact_step_matches_mass_damper_closed_form_at_paper_stiffness():
    model = ImpedanceModel.paper()
    dt = 1e-3  # 3.3 time constants of the fast pole per step: Euler would diverge here
    x, v = np.array([0.1, -0.2]), np.array([0.5, 0.0])
    F = np.array([2.0, -1.0])  # u + f, held
    for k in range(1, 51):
        x, v = model.step(x, v, F, np.zeros(2), dt)
        xa, va = mass_damper_closed_form(
            np.array([0.1, -0.2]), np.array([0.5, 0.0]), F, 3e-3, 10.0, k * dt
        )
        np.testing.assert_allclose(x, xa, rtol=0, atol=1e-13)
        np.testing.assert_allclose(v, va, rtol=0, atol=1e-12)


def test_forward_euler_would_be_unstable_at_1khz():
    """Why the exact step matters: |1 - dt C_d / M_d| > 1 at the paper's parameters."""
    assert abs(1.0 - 1e-3 * 10.0 / 3e-3) > 1.0


def test_full_matrices_agree_with_ode_solver():
    M = np.array([[2e-3, 5e-4], [5e-4, 3e-3]])
    C = np.array([[8.0, 1.0], [1.0, 12.0]])
    model = ImpedanceModel(mass=M, damping=C)
    assert not model.is_diagonal
    A, B = model.state_space()
    w = np.array([1.5, -0.5])
    z0 = np.array([0.0, 0.1, 0.2, -0.3])
    sol = solve_ivp(lambda t, z: A @ z + B @ w, (0, 2e-3), z0, rtol=1e-12, atol=1e-14)
    Ad, Bd = model.discretize(2e-3)
    np.testing.assert_allclose(Ad @ z0 + Bd @ w, sol.y[:, -1], rtol=1e-8, atol=1e-11)


def test_state_space_and_augmented_forms():
    model = ImpedanceModel(mass=[1.0, 2.0], damping=[3.0, 4.0])
    A, B = model.state_space()
    np.testing.assert_array_equal(A[:2, 2:], np.eye(2))
    np.testing.assert_allclose(np.diag(A[2:, 2:]), [-3.0, -2.0])
    np.testing.assert_allclose(B[2:], np.diag([1.0, 0.5]))
    Aa, B1, B2 = model.augmented()
    assert Aa.shape == (6, 6) and B1.shape == (6, 2)
    np.testing.assert_array_equal(B1, B2)
    np.testing.assert_array_equal(Aa[4:], 0.0)  # constant x_d: F = 0
    np.testing.assert_allclose(model.acceleration([1.0, 1.0], [3.0, 4.0], [0.0, 0.0]), [0.0, 0.0])


def test_zoh_handles_singular_A():
    """Pure integrator: x[k+1] = x + dt u exactly."""
    Ad, Bd = zoh_discretize(np.zeros((1, 1)), np.ones((1, 1)), 0.5)
    np.testing.assert_allclose(Ad, [[1.0]])
    np.testing.assert_allclose(Bd, [[0.5]])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"mass": -1.0, "damping": 1.0, "m": 2}, "mass must be positive definite"),
        ({"mass": np.eye(2), "damping": np.eye(3)}, "damping must have shape"),
        ({"mass": [[1.0, 2.0], [0.0, 1.0]], "damping": np.eye(2)}, "mass must be symmetric"),
        ({"mass": [1.0, np.nan], "damping": [1.0, 1.0]}, "mass must be finite"),
        ({"mass": 1.0, "damping": 1.0}, "needs the dimension m"),
        ({"mass": 1.0, "damping": 1.0, "m": 0}, "m must be a positive integer, got 0"),
        ({"mass": 1.0, "damping": 1.0, "m": 1.5}, "m must be a positive integer, got 1.5"),
    ],
)
def test_bad_parameters_raise(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ImpedanceModel(**kwargs)


@pytest.mark.parametrize("m", [0, -2, 2.5, "2", True])
def test_paper_model_refuses_a_bad_axis_count(m):
    """m = 0 failed in a reduction ("zero-size array to reduction operation minimum")."""
    with pytest.raises(ValueError, match=r"m must be a positive integer, got"):
        ImpedanceModel.paper(m)


def test_paper_model_of_three_axes():
    model = ImpedanceModel.paper(3.0)  # a whole float is a count
    assert model.m == 3
    np.testing.assert_array_equal(model.mass, 3e-3 * np.eye(3))


@pytest.mark.parametrize("dt", [0.0, -1e-3, np.nan])
def test_bad_dt_raises(dt):
    with pytest.raises(ValueError, match="dt"):
        ImpedanceModel.paper().discretize(dt)
