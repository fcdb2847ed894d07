"""Fault 9: one definition of ``diverged``, used by the adaptive controller and the benchmark."""

from __future__ import annotations

import numpy as np

from hri_games.agents.adaptive import AdaptiveOptimalController, divergence
from hri_games.benchmarks.metrics import is_diverged
from hri_games.benchmarks.series import TimeSeries
from hri_games.interface import STIFFNESS_RANGE

_OBS = np.array([0.502, 0.0, 0.02, 0.0, 0.5, 0.0, 0.05, 0.0, 0.5, 0.1], dtype=np.float32)


def test_the_definition_covers_range_and_definiteness_not_only_finiteness():
    lo, hi = STIFFNESS_RANGE
    theta = [100.0, 100.0, 1.0, 1.0, 1e-5, 1e-5, 3e-4, 3e-4]  # Section IV-A's estimates
    assert divergence([[300.0, 300.0], [hi, lo]], theta) == ""
    assert "outside" in divergence([[-371.0, 300.0], [95_500.0, 300.0]])  # kuka case 2
    assert "R1 lost definiteness" in divergence([300.0, 300.0], [*theta[:4], -1e-6, *theta[5:]])
    assert "non-finite" in divergence([np.nan, 300.0])
    assert divergence(np.full((5, 2), np.nan)) == ""  # a robot without a stiffness


def test_the_controller_flags_a_negative_r1_estimate_that_stays_finite():
    robot = AdaptiveOptimalController(dt=1e-3)
    robot.predict(_OBS)
    assert not robot.diverged
    robot._law.theta[4] = -1e-5  # the kuka case-2 run's R1 estimate, finite and negative
    robot.predict(_OBS)
    assert robot.diverged and "stiffness" in robot.divergence_reason
    robot.reset()
    assert not robot.diverged


def test_the_benchmark_flag_is_the_same_definition():
    n = 4
    series = TimeSeries.from_steps(
        0.01,
        np.zeros(2),
        [
            {k: np.zeros(2) for k in ("x", "x_dot", "x_d", "x_h", "u", "f", "f_measured")}
            | {"t": 0.01 * (i + 1), "engaged": 0.0, "cost": 0.0}
            for i in range(n)
        ],
        [np.array([300.0, 300.0])] * (n - 1) + [np.array([STIFFNESS_RANGE[1] + 1.0, 300.0])],
        [0.0] * n,
    )
    assert is_diverged(series) == bool(divergence(series.stiffness)) is True
