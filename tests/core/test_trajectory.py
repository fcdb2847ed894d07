"""Minimum-jerk via-point trajectories against their closed form and finite differences."""

import numpy as np
import pytest

from hri_games.trajectory import MinimumJerkTrajectory, minimum_jerk


def test_profile_boundary_conditions():
    s, ds, dds = minimum_jerk(np.array([0.0, 0.5, 1.0]))
    np.testing.assert_allclose(s, [0.0, 0.5, 1.0])
    np.testing.assert_allclose(ds[[0, 2]], 0.0)
    np.testing.assert_allclose(dds, [0.0, 0.0, 0.0], atol=1e-12)
    assert ds[1] == pytest.approx(1.875)  # peak speed 15/8 of the mean


def test_via_points_rests_and_derivatives():
    traj = MinimumJerkTrajectory.from_segments(
        [[0.0, 0.0], [1.0, -1.0], [1.0, 2.0]], move_durations=[2.0, 3.0], rest_durations=[1, 1, 0]
    )
    np.testing.assert_allclose(traj.times, [0.0, 1.0, 3.0, 4.0, 7.0])
    pos, vel, _ = traj(np.array([0.5, 1.0, 3.0, 3.5, 7.0, 9.0]))
    np.testing.assert_allclose(pos[0], [0, 0])
    np.testing.assert_allclose(pos[2], [1, -1])
    np.testing.assert_allclose(pos[3], [1, -1])  # resting at P1
    np.testing.assert_allclose(pos[4:], [[1, 2], [1, 2]])
    np.testing.assert_allclose(vel[[0, 1, 2, 3, 4, 5]], 0.0, atol=1e-12)
    # midway through the 2 s move: half-way, at 15/8 of the mean speed
    p, v, _ = traj(2.0)
    np.testing.assert_allclose(p, [0.5, -0.5])
    np.testing.assert_allclose(v, 1.875 * np.array([1.0, -1.0]) / 2.0)
    # derivatives match central differences
    t = np.linspace(0.0, 7.5, 301)
    h = 1e-6
    _, vv, aa = traj(t)
    np.testing.assert_allclose((traj(t + h)[0] - traj(t - h)[0]) / (2 * h), vv, atol=1e-6)
    np.testing.assert_allclose((traj(t + h)[1] - traj(t - h)[1]) / (2 * h), aa, atol=1e-4)


def test_single_point_is_a_rest():
    p, v, a = MinimumJerkTrajectory([[0.3, 0.4]], [0.0])(np.array([0.0, 5.0]))
    np.testing.assert_allclose(p, [[0.3, 0.4]] * 2)
    assert not v.any() and not a.any()


@pytest.mark.parametrize(
    ("points", "times", "message"),
    [
        ([[0, 0], [1, 1]], [0.0, 0.0], "strictly increasing"),
        ([[0, 0], [1, 1]], [1.0, 0.5], "strictly increasing"),
        ([[0, 0], [1, 1]], [0.0], "same length"),
        ([[0, np.nan], [1, 1]], [0.0, 1.0], "points must be finite"),
    ],
)
def test_bad_input_raises(points, times, message):
    with pytest.raises(ValueError, match=message):
        MinimumJerkTrajectory(points, times)


def test_nan_time_raises():
    traj = MinimumJerkTrajectory([[0, 0], [1, 1]], [0.0, 1.0])
    with pytest.raises(ValueError, match="t must be finite"):
        traj(np.nan)


def _textbook(traj: MinimumJerkTrajectory, t: float):
    """x_d(t) and x_d'(t) written out from the module docstring's formula, one time at a time."""
    times, points = traj.times, traj.points
    if t <= times[0]:
        return points[0], np.zeros(traj.m)
    if t >= times[-1]:
        return points[-1], np.zeros(traj.m)
    j = int(np.flatnonzero(times <= t)[-1])
    T = times[j + 1] - times[j]
    tau = (t - times[j]) / T
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    ds = 30 * tau**2 - 60 * tau**3 + 30 * tau**4
    delta = points[j + 1] - points[j]
    return points[j] + delta * s, delta * ds / T


def _random_paths(rng, count):
    paths = []
    for _ in range(count):
        k = int(rng.integers(1, 6))  # 1 (a constant path) to 5 via points: rows are padded
        points = rng.uniform(-1, 1, (k, 2))
        paths.append(MinimumJerkTrajectory(points, np.cumsum(rng.uniform(0.2, 2.0, k))))
    return paths


def test_batched_evaluator_equals_each_path_alone_and_the_formula():
    """PathBatch over N paths of different lengths at (T, N) times: each column equals the
    scalar trajectory call bit for bit, and the textbook formula to rounding."""
    from hri_games.trajectory import PathBatch

    rng = np.random.default_rng(4)
    paths = _random_paths(rng, 6)
    batch = PathBatch(len(paths), 2)
    for i, path in enumerate(paths):
        batch.set(i, path)
    t = rng.uniform(-0.5, 8.0, (40, len(paths)))
    t[:, 0] = np.sort(t[:, 0])  # a window that crosses knots
    pos, vel, acc = batch(t, acceleration=True)
    _, vel_last, none = batch(t, velocity="last")
    assert none is None
    np.testing.assert_array_equal(vel_last[0], vel[-1])
    for i, path in enumerate(paths):
        p, v, a = path(t[:, i])
        np.testing.assert_array_equal(pos[:, i], p)
        np.testing.assert_array_equal(vel[:, i], v)
        np.testing.assert_array_equal(acc[:, i], a)
        for row, time in enumerate(t[:, i]):
            want_p, want_v = _textbook(path, time)
            np.testing.assert_allclose(pos[row, i], want_p, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(vel[row, i], want_v, rtol=1e-9, atol=1e-9)


def test_scenario_batch_equals_scenario_intent_for_random_variants():
    from hri_games.scenarios import SCENARIOS, ScenarioBatch, randomize

    rng = np.random.default_rng(5)
    scenarios = [randomize(SCENARIOS[name], rng) for name in ("case1", "case2") * 3]
    batch = ScenarioBatch(len(scenarios), 2)
    for i, scenario in enumerate(scenarios):
        batch.set(i, scenario)
    t = np.linspace(0.0, 13.0, 300)[:, None].repeat(len(scenarios), axis=1)
    x_d, v_d, x_h, v_h, engaged = batch.evaluate(t)
    for i, scenario in enumerate(scenarios):
        np.testing.assert_array_equal(x_d[:, i], scenario.reference(t[:, i])[0])
        np.testing.assert_array_equal(v_d[:, i], scenario.reference(t[:, i])[1])
        want_x, want_v = scenario.intent(t[:, i])
        np.testing.assert_array_equal(x_h[:, i], want_x)
        np.testing.assert_array_equal(v_h[:, i], want_v)
        np.testing.assert_array_equal(engaged[:, i], scenario.engaged(t[:, i]))


def _random_batch(rng, count):
    from hri_games.scenarios import SCENARIOS, ScenarioBatch, randomize

    scenarios = [randomize(SCENARIOS[name], rng) for name in ("case1", "case2") * (count // 2)]
    batch = ScenarioBatch(len(scenarios), 2)
    for i, scenario in enumerate(scenarios):
        batch.set(i, scenario)
    return scenarios, batch


@pytest.mark.parametrize("n", [0, 1, 10, 37])
def test_scenario_window_equals_evaluate_bit_for_bit(n):
    """The one-pass window equals evaluate() at (k + arange(n + 1)) dt, velocity="last", for
    random variants at random and at shared indices: knots crossed inside the window (every
    k is tried), the intervention's start and release, before and after the episode."""
    rng = np.random.default_rng(6)
    _, batch = _random_batch(rng, 64)
    dt = 1e-3
    ks = [rng.integers(-50, 14000, 64)] + [np.full(64, k) for k in range(-40, 14000, n + 1)]
    for k in ks:
        x_d, x_h, v_d, v_h, engaged = batch.window(k, n, dt)
        t = (k + np.arange(n + 1)[:, None]) * dt
        want = batch.evaluate(t, velocity="last")
        np.testing.assert_array_equal(x_d, want[0])
        np.testing.assert_array_equal(v_d, want[1][-1])
        np.testing.assert_array_equal(x_h, want[2])
        np.testing.assert_array_equal(v_h, want[3][-1])
        np.testing.assert_array_equal(engaged, want[4][-1])


def test_scenario_window_of_rows_equals_the_scalar_paths():
    """A window of some rows (repeated, out of order) equals each scenario's own scalar
    reference and intent, bit for bit; ``out`` buffers are filled in place."""
    rng = np.random.default_rng(7)
    scenarios, batch = _random_batch(rng, 10)
    rows = np.array([3, 3, 0, 9, 4, 7, 1])
    k = rng.integers(0, 12000, len(rows))
    n, dt = 10, 1e-3
    out = (np.empty((n + 1, 7, 2)), np.empty((n + 1, 7, 2)), np.empty((7, 2)),
           np.empty((7, 2)), np.empty(7))  # fmt: skip
    got = batch.window(k, n, dt, rows, out)
    assert all(a is b for a, b in zip(got, out, strict=True))
    x_d, x_h, v_d, v_h, engaged = got
    for j, (row, kj) in enumerate(zip(rows, k, strict=True)):
        t = (kj + np.arange(n + 1)) * dt
        scenario = scenarios[row]
        ref_x, ref_v, _ = scenario.reference(t)
        want_x, want_v = scenario.intent(t)
        np.testing.assert_array_equal(x_d[:, j], ref_x)
        np.testing.assert_array_equal(v_d[j], ref_v[-1])
        np.testing.assert_array_equal(x_h[:, j], want_x)
        np.testing.assert_array_equal(v_h[j], want_v[-1])
        assert engaged[j] == scenario.engaged(t[-1])


def test_scenario_window_refuses_bad_arguments():
    _, batch = _random_batch(np.random.default_rng(8), 4)
    with pytest.raises(ValueError, match="rows must be indices"):
        batch.window(np.zeros(1, np.int64), 2, 1e-3, rows=[4])
    with pytest.raises(ValueError, match=r"k must have shape \(4,\)"):
        batch.window(np.zeros(3, np.int64), 2, 1e-3)
    with pytest.raises(ValueError, match="out must be"):
        batch.window(np.zeros(4, np.int64), 2, 1e-3, out=(np.empty((2, 4, 2)),) * 5)
