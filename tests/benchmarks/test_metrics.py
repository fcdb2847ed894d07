"""Episode metrics against closed forms on synthetic trajectories."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hri_games.agents import make_human, make_robot
from hri_games.benchmarks.agent_metrics import agent_metrics, estimation_error
from hri_games.benchmarks.metrics import episode_metrics, is_diverged
from hri_games.benchmarks.series import TimeSeries
from hri_games.cost import QuadraticCost

DT = 1e-3


def make_series(T: float = 2.0, **fields) -> TimeSeries:
    """A still, quiet episode of ``T`` s at ``DT``; ``fields`` override arrays (callables of t)."""
    n = round(T / DT)
    t = DT * np.arange(1, n + 1)
    zeros = np.zeros((n, 2))
    base = {
        "t": t,
        "x": zeros + 0.5,
        "x_dot": zeros,
        "x_d": zeros + 0.5,
        "x_h": zeros + 0.5,
        "engaged": np.zeros(n),
        "f": zeros,
        "f_measured": zeros,
        "u": zeros,
        "stiffness": zeros + 300.0,
        "cost_robot": np.zeros(n),
        "cost_human": np.zeros(n),
    }
    for key, value in fields.items():
        base[key] = value(t) if callable(value) else value
    x0 = fields.get("x0", base["x"][0])
    base.pop("x0", None)
    return TimeSeries(dt=DT, x0=x0, **base)


def test_constant_force_gives_force_times_duration():
    T = 2.0
    ts = make_series(T, f=lambda t: np.tile([3.0, -4.0], (t.size, 1)))
    m = episode_metrics(ts)
    assert m["human_effort_x"] == pytest.approx(3.0 * T, rel=1e-12)
    assert m["human_effort_y"] == pytest.approx(4.0 * T, rel=1e-12)
    assert m["human_effort"] == pytest.approx(5.0 * T, rel=1e-12)  # |(3, -4)| = 5 N
    assert m["human_peak_force"] == pytest.approx(5.0)
    assert m["duration"] == pytest.approx(T) and m["steps"] == round(T / DT)


def test_ramp_force_integrates_to_half_a_t_squared():
    # f = a t; the recorded sample of a step is its mean over the step, a (t_k - dt/2).
    a, T = 7.0, 1.5
    ts = make_series(T, u=lambda t: np.stack([a * (t - DT / 2), np.zeros_like(t)], axis=1))
    m = episode_metrics(ts)
    assert m["robot_effort_x"] == pytest.approx(a * T**2 / 2, rel=1e-12)
    assert m["robot_effort"] == pytest.approx(a * T**2 / 2, rel=1e-12)
    assert m["human_effort"] == 0.0


def test_work_of_a_constant_force_along_a_uniform_motion():
    v, F, T = np.array([0.05, -0.02]), np.array([2.0, 1.0]), 1.0
    x0 = np.array([0.4, 0.1])
    ts = make_series(
        T,
        x0=x0,
        x=lambda t: x0 + np.outer(t, v),
        x_dot=lambda t: np.tile(v, (t.size, 1)),
        f=lambda t: np.tile(F, (t.size, 1)),
    )
    assert episode_metrics(ts)["human_work"] == pytest.approx(F @ v * T, rel=1e-9)


def _pull_episode(target_x=0.6, speed=0.05, T=4.0, start=1.0, release=3.0):
    """x moves along X from 0.5 at ``speed`` from ``start`` until it stops at the target."""

    def x(t):
        pos = np.clip(0.5 + speed * (t - start), 0.5, target_x)
        return np.stack([pos, np.zeros_like(t)], axis=1)

    def engaged(t):
        return ((t > start) & (t <= release)).astype(float)

    def x_h(t):
        on = engaged(t)[:, None]
        return on * np.array([target_x, 0.0]) + (1 - on) * np.array([0.5, 0.0])

    return make_series(
        T, x=x, x_d=lambda t: np.tile([0.5, 0.0], (t.size, 1)), x_h=x_h, engaged=engaged
    )


def test_intent_closest_approach_and_time_to_two_centimetres():
    # The hand reaches 0.59 m (stops 1 cm short of 0.6 m): closest 1 cm, and it first gets
    # within 2 cm at 0.58 m, i.e. (0.58 - 0.5) / 0.05 = 1.6 s after the intervention starts.
    ts = _pull_episode(target_x=0.59, speed=0.05)
    ts = TimeSeries(
        **{
            **ts.to_dict(),
            "dt": DT,
            "x_h": np.where(ts.engaged[:, None] > 0, np.array([0.6, 0.0]), ts.x_h),
        }
    )
    m = episode_metrics(ts)
    assert m["intent_closest"] == pytest.approx(0.01, abs=1e-9)
    assert m["intent_time"] == pytest.approx(1.6, abs=1.5 * DT)


def test_intent_is_nan_without_an_intervention_and_when_never_reached():
    assert math.isnan(episode_metrics(make_series())["intent_time"])
    assert math.isnan(episode_metrics(make_series())["intent_closest"])
    far = _pull_episode(target_x=0.6, speed=0.01, T=3.0)  # reaches 0.52 m only
    far = TimeSeries(**{**far.to_dict(), "dt": DT})
    m = episode_metrics(far)
    assert math.isnan(m["intent_time"])
    assert m["intent_closest"] == pytest.approx(0.6 - 0.52, abs=1e-3)


def test_tracking_rms_ignores_the_intervention_and_final_error():
    c = np.array([0.003, -0.004])  # a constant 5 mm offset outside the intervention

    def x(t):
        out = np.tile(0.5 + c, (t.size, 1))
        out[(t > 1.0) & (t <= 2.0)] += 0.2  # far off while engaged: not counted
        return out

    ts = make_series(3.0, x=x, engaged=lambda t: ((t > 1.0) & (t <= 2.0)).astype(float))
    m = episode_metrics(ts)
    assert m["tracking_rms"] == pytest.approx(0.005, rel=1e-9)
    assert m["final_error"] == pytest.approx(0.005, rel=1e-9)


def test_settling_time_of_an_exponential_return():
    # After release at t_r the error decays as e0 exp(-(t - t_r)/tau): it leaves the 2 cm band
    # for good at tau ln(e0 / 0.02).
    t_r, e0, tau = 1.0, 0.1, 0.3

    def x(t):
        err = np.where(t <= t_r, e0, e0 * np.exp(-(t - t_r) / tau))
        return np.stack([0.5 + err, np.zeros_like(t)], axis=1)

    ts = make_series(
        4.0,
        x=x,
        x_d=lambda t: np.tile([0.5, 0.0], (t.size, 1)),
        engaged=lambda t: (t <= t_r).astype(float),
    )
    expected = tau * math.log(e0 / 0.02)
    assert episode_metrics(ts)["settling_time"] == pytest.approx(expected, abs=1.5 * DT)


def test_settling_is_zero_inside_the_band_and_nan_if_never():
    still = make_series(2.0, engaged=lambda t: (t <= 0.5).astype(float))
    assert episode_metrics(still)["settling_time"] == 0.0
    off = make_series(
        2.0,
        engaged=lambda t: (t <= 0.5).astype(float),
        x=lambda t: np.tile([0.6, 0.0], (t.size, 1)),
    )
    assert math.isnan(episode_metrics(off)["settling_time"])


def test_stiffness_statistics_of_a_linear_ramp():
    T = 2.0
    ts = make_series(
        T,
        stiffness=lambda t: np.stack([300 - 100 * t, np.full_like(t, 250.0)], axis=1),
        engaged=lambda t: ((t > 0.5) & (t <= 1.0)).astype(float),
    )
    m = episode_metrics(ts)
    assert m["stiffness_min_x"] == pytest.approx(300 - 100 * T)
    assert m["stiffness_final_x"] == pytest.approx(300 - 100 * T)
    # Samples at t_k = k dt, k = 1..n: their mean is the ramp at (T + dt)/2.
    assert m["stiffness_mean_x"] == pytest.approx(300 - 100 * (T + DT) / 2, rel=1e-12)
    assert m["stiffness_engaged_min_x"] == pytest.approx(300 - 100 * 1.0)
    assert m["stiffness_release_x"] == pytest.approx(300 - 100 * 1.0)
    assert m["stiffness_min_y"] == m["stiffness_mean_y"] == 250.0


def test_felt_stiffness_of_a_spring():
    K = 180.0

    def x(t):
        return np.stack([0.5 + 0.1 * np.sin(t), np.zeros_like(t)], axis=1)

    ts = make_series(
        2.0,
        x=x,
        x_d=lambda t: np.tile([0.5, 0.0], (t.size, 1)),
        f=lambda t: K * (x(t) - [0.5, 0.0]),
        engaged=lambda t: (t > 0.2).astype(float),
    )
    assert episode_metrics(ts)["felt_stiffness"] == pytest.approx(K, rel=1e-12)


def test_coordination_cost_of_a_constant_offset():
    # Cost (5) with the paper's Q1 = 100: 100 e'e per second, no velocity, no forces.
    e, T = np.array([0.01, 0.02]), 2.0
    ts = make_series(
        T, x=lambda t: np.tile(0.5 + e, (t.size, 1)), cost_robot=lambda t: np.full(t.size, 0.5 * DT)
    )
    m = episode_metrics(ts)
    assert m["coordination_cost"] == pytest.approx(100 * (e @ e) * T, rel=1e-12)
    assert m["cost_robot"] == pytest.approx(0.5 * T, rel=1e-12)
    heavy = QuadraticCost(Q1=[1.0, 4.0], Q2=1.0, R1=1.0, R2=1.0)
    m = episode_metrics(ts, human_cost=heavy)
    assert m["coordination_cost"] == pytest.approx((e**2 @ [1.0, 4.0]) * T, rel=1e-12)


def test_divergence_flags():
    assert not is_diverged(make_series())
    assert not is_diverged(make_series(stiffness=lambda t: np.full((t.size, 2), np.nan)))
    nan_x = make_series(x=lambda t: np.where(t[:, None] > 1.0, np.nan, 0.5) + np.zeros((1, 2)))
    assert is_diverged(nan_x)
    assert is_diverged(make_series(stiffness=lambda t: np.full((t.size, 2), 4000.0)))
    assert is_diverged(make_series(stiffness=lambda t: np.full((t.size, 2), -1.0)))


def test_estimation_error_of_a_ten_percent_bias():
    theta = QuadraticCost.paper().to_theta()
    norm, worst = estimation_error(1.1 * theta, theta)
    assert norm == pytest.approx(0.1) and worst == pytest.approx(0.1)
    with pytest.raises(ValueError, match="shape"):
        estimation_error(theta[:4], theta)


def test_exploitability_is_zero_at_the_nash_pair_and_positive_off_it():
    # Theory: no player gains by deviating from a Nash equilibrium; a fixed 300 N/m spring is
    # not the robot's equilibrium policy, so its best response does better.
    human = make_human("lq_optimal", dt=DT)
    nash = agent_metrics(make_robot("lq_nash", dt=DT), human, DT, 2)
    assert abs(nash["exploitability_robot"]) < 1e-9
    assert abs(nash["exploitability_human"]) < 1e-9
    spring = agent_metrics(make_robot("stiff", dt=DT), human, DT, 2)
    assert spring["exploitability_robot"] > 1e-3
    assert math.isnan(
        agent_metrics(make_robot("hand_guiding", dt=DT), human, DT, 2)["exploitability_robot"]
    )
    assert math.isnan(spring["cost_estimation_error"])  # no estimate, no truth


def test_series_round_trip(tmp_path):
    ts = _pull_episode()
    ts.save(tmp_path / "s.npz")
    back = TimeSeries.load(tmp_path / "s.npz")
    for key, value in ts.to_dict().items():
        np.testing.assert_array_equal(getattr(back, key), value)


def test_estimation_error_against_a_corrective_arms_equivalent_weights():
    # A fresh adaptive robot holds the paper's initial weights; the arm's truth is the closed
    # form of inverse LQR against the 300 N/m spring: Q1 = 80.1, Q2 = 0.04626 (R1, R2 fixed at
    # 1e-5, 3e-4), so the worst relative error is Q2's, (1 - q2) / q2.
    q2 = 3e-4 * (6.0**2 + 2 * 10.0 * 6.0 - 2 * 3e-3 * 300.0)
    robot, arm = make_robot("adaptive_robust", dt=DT), make_human("corrective", dt=DT)
    out = agent_metrics(robot, arm, DT, 2)
    assert out["cost_estimation_max_rel_error"] == pytest.approx((1 - q2) / q2, rel=1e-6)
    with_integral = make_human("corrective", dt=DT, integral_gain=100.0)
    assert math.isnan(agent_metrics(robot, with_integral, DT, 2)["cost_estimation_error"])
