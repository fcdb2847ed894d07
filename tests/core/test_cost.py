"""QuadraticCost (5)-(7), the regressor (29)-(30) and Remark 1's reduced weights."""

import numpy as np
import pytest

from hri_games.cost import QuadraticCost, full_regressor, reduced_regressor


@pytest.fixture
def sample():
    rng = np.random.default_rng(12345)
    return {k: rng.normal(size=2) for k in ("x", "v", "xd", "u", "f")}


def test_instantaneous_cost_by_hand(sample):
    c = QuadraticCost(Q1=[100.0, 50.0], Q2=[1.0, 2.0], R1=[1e-5, 2e-5], R2=[3e-4, 1e-4])
    s = sample
    e = s["x"] - s["xd"]
    expected = (
        100 * e[0] ** 2 + 50 * e[1] ** 2 + s["v"][0] ** 2 + 2 * s["v"][1] ** 2
        + 1e-5 * s["u"][0] ** 2 + 2e-5 * s["u"][1] ** 2
        + 3e-4 * s["f"][0] ** 2 + 1e-4 * s["f"][1] ** 2
    )  # fmt: skip
    assert c(s["x"], s["v"], s["xd"], s["u"], s["f"]) == pytest.approx(expected, rel=1e-12)


def test_augmented_Q_reproduces_eq5(sample):
    """Eq (6)-(7): z'Qz + u'R1u + f'R2f equals (5) for z = [x; x'; x_d]."""
    rng = np.random.default_rng(7)
    A = rng.normal(size=(2, 2))
    c = QuadraticCost(Q1=A @ A.T, Q2=np.eye(2) * 0.5, R1=1e-5 * np.eye(2), R2=3e-4 * np.eye(2))
    s = sample
    z = np.concatenate([s["x"], s["v"], s["xd"]])
    via_Q = z @ c.augmented_Q() @ z + s["u"] @ c.R1 @ s["u"] + s["f"] @ c.R2 @ s["f"]
    assert via_Q == pytest.approx(c(s["x"], s["v"], s["xd"], s["u"], s["f"]), rel=1e-12)


def test_cost_is_linear_in_theta(sample):
    """Eq (30): c = theta' Y with the full regressor (29), and Remark 1's reduced form."""
    c = QuadraticCost.paper()
    s = sample
    z = np.concatenate([s["x"], s["v"], s["xd"]])
    value = c(s["x"], s["v"], s["xd"], s["u"], s["f"])
    assert c.full_theta() @ full_regressor(z, s["u"], s["f"]) == pytest.approx(value, rel=1e-12)
    Yr = reduced_regressor(s["x"] - s["xd"], s["v"], s["u"], s["f"])
    assert c.to_theta() @ Yr == pytest.approx(value, rel=1e-12)


def test_theta_round_trip():
    c = QuadraticCost.paper()
    theta = c.to_theta()
    np.testing.assert_allclose(theta, [100, 100, 1, 1, 1e-5, 1e-5, 3e-4, 3e-4])
    back = QuadraticCost.from_theta(theta)
    for name in ("Q1", "Q2", "R1", "R2"):
        np.testing.assert_array_equal(getattr(back, name), getattr(c, name))


def test_time_major_batches():
    c = QuadraticCost.paper()
    T = 5
    x = np.ones((T, 2))
    out = c(x, np.zeros((T, 2)), np.zeros((T, 2)), np.zeros((T, 2)), np.zeros((T, 2)))
    np.testing.assert_allclose(out, np.full(T, 200.0))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"Q1": -1.0, "Q2": 1.0, "R1": 1.0, "R2": 1.0, "m": 2}, "Q1 must be positive semidefinite"),
        ({"Q1": 1.0, "Q2": 1.0, "R1": 0.0, "R2": 1.0, "m": 2}, "R1 must be positive definite"),
        ({"Q1": np.eye(2), "Q2": np.eye(3), "R1": 1.0, "R2": 1.0}, r"Q2 must have shape \(2, 2\)"),
        ({"Q1": [[1, 2], [0, 1]], "Q2": 1.0, "R1": 1.0, "R2": 1.0}, "Q1 must be symmetric"),
        ({"Q1": 1.0, "Q2": 1.0, "R1": 1.0, "R2": 1.0, "m": 0}, "m must be a positive integer"),
    ],
)
def test_bad_weights_raise(kwargs, message):
    with pytest.raises(ValueError, match=message):
        QuadraticCost(**kwargs)


@pytest.mark.parametrize("m", [0, -1, 2.5, "2", None])
def test_paper_cost_refuses_a_bad_axis_count(m):
    """m = 0 failed in a reduction ("zero-size array to reduction operation minimum")."""
    with pytest.raises(ValueError, match=r"m must be a positive integer, got"):
        QuadraticCost.paper(m)


def test_non_diagonal_has_no_reduced_theta():
    c = QuadraticCost(Q1=[[2.0, 1.0], [1.0, 2.0]], Q2=1.0, R1=1.0, R2=1.0)
    with pytest.raises(ValueError, match="diagonal"):
        c.to_theta()
