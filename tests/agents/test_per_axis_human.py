"""Per-axis engagement of the corrective human: the paper's case-2 human pulls along X only.

References: the static force balance of two springs on the engaged axis, and the robot's spring
alone (a free end-effector) on the compliant one; the full two-axis human on the engaged axis.
"""

from __future__ import annotations

import numpy as np
import pytest

from hri_games.agents import make_human
from hri_games.agents.humans import CorrectiveHuman
from hri_games.interface import MAX_HUMAN_FORCE, human_impedance_to_action
from hri_games.model import ImpedanceModel, zoh_discretize

MODEL = ImpedanceModel(mass=3e-3, damping=10.0, m=2)


def obs(x, x_dot=(0, 0), x_d=(0.5, 0), x_h=(0.6, 0.05), x_h_dot=(0, 0), e=1.0):
    return np.concatenate([x, x_dot, x_d, (0, 0), (0, 0), x_h, x_h_dot, [e]]).astype(float)


def decode_impedance(action):
    """Offset (m) and stiffness (N/m) of an impedance action, inverted through the interface."""
    probe_offset = human_impedance_to_action(np.full(2, 0.1), np.zeros(2), 0.0)[:2]
    probe_k = human_impedance_to_action(np.zeros(2), np.zeros(2), 1000.0)[2:]
    a = np.asarray(action, float)
    return a[:2] * 0.1 / probe_offset, (a[2:] + 1.0) * 1000.0 / (probe_k + 1.0)


@pytest.mark.parametrize("mode", ["force", "impedance"])
def test_compliant_axis_applies_nothing_and_engaged_axis_is_the_full_human(mode):
    rng = np.random.default_rng(0)
    per_axis = make_human("corrective_x", action_mode=mode)
    full = CorrectiveHuman(action_mode=mode)
    for _ in range(20):
        o = obs(rng.uniform(0.3, 0.7, 2), rng.uniform(-0.5, 0.5, 2), x_h_dot=rng.uniform(-1, 1, 2))
        a, _ = per_axis.predict(o)
        b, _ = full.predict(o)
        if mode == "force":
            assert a[1] == 0.0 and a[0] == b[0]
        else:
            (off_a, k_a), (off_b, k_b) = decode_impedance(a), decode_impedance(b)
            np.testing.assert_allclose([k_a[1], off_a[1]], 0.0, atol=1e-9)
            np.testing.assert_allclose([k_a[0], off_a[0]], [k_b[0], off_b[0]], rtol=1e-6)


def test_closed_loop_moves_x_to_the_spring_balance_and_leaves_y_on_the_robot_spring():
    """Force mode against a 300 N/m robot spring, plant (1) exact ZOH: X settles where the two
    springs balance, Y where the robot's spring alone puts it (x_d), despite x_h_y != x_d_y."""
    K, K_h = 300.0, 300.0
    x_d, x_h = np.array([0.5, 0.0]), np.array([0.6, 0.05])
    human = make_human("corrective_x", action_mode="force", stiffness=K_h)
    A, B = MODEL.state_space()
    A = A - B @ np.hstack([K * np.eye(2), np.zeros((2, 2))])
    Ad, Bd = zoh_discretize(A, B, 1e-3)
    z = np.r_[x_d, 0.0, 0.0]
    for _ in range(3000):
        a, _ = human.predict(obs(z[:2], z[2:], x_d=x_d, x_h=x_h))
        z = Ad @ z + Bd @ (K * x_d + MAX_HUMAN_FORCE * a.astype(float))
    np.testing.assert_allclose(z[0], (K * x_d[0] + K_h * x_h[0]) / (K + K_h), atol=1e-7)
    np.testing.assert_allclose(z[1], x_d[1], atol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"engaged_axes": [False, False]}, "at least one axis"),
        ({"engaged_axes": [1, 0]}, "2 booleans"),
        ({"engaged_axes": [True]}, "2 booleans"),
        ({"engaged_axes": [True, False], "force_noise_std": [0.0, 0.5]}, "compliant axis"),
    ],
)
def test_bad_engaged_axes_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        CorrectiveHuman(**kwargs)
