"""Human models, checked without the env: closed forms and a plant simulated by exact ZOH.

Independent references: the static force balance of two springs, the interface's documented
action scales, the ZOH eigenvalues of model (1), scipy's DARE on a cost discretised here by
quadrature (not by hri_games.games' Van Loan doubling), and the simulated cost of the loop.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
from scipy.integrate import quad_vec
from scipy.linalg import block_diag, expm, solve_discrete_are
from scipy.optimize import minimize_scalar

from hri_games import games
from hri_games.agents import make_human
from hri_games.agents.humans import CorrectiveHuman, PassiveHuman, sampled_damping_limit
from hri_games.cost import QuadraticCost
from hri_games.interface import (
    HUMAN_DAMPING_TIME,
    HUMAN_OFFSET_SCALE,
    HUMAN_STIFFNESS_RANGE,
    MAX_HUMAN_FORCE,
)
from hri_games.model import ImpedanceModel, zoh_discretize

DT = 1e-3
M_D, C_D = 3e-3, 10.0
MODEL = ImpedanceModel(mass=M_D, damping=C_D, m=2)
PAPER = QuadraticCost.paper()
A, B = MODEL.state_space()  # z' = [x; x'], 2 axes


def obs(x, x_dot=(0, 0), x_d=(0.5, 0), x_d_dot=(0, 0), f=(0, 0), x_h=(0.6, 0), x_h_dot=(0, 0), e=1):
    """One human observation in the documented layout (hri_games.interface)."""
    return np.concatenate([x, x_dot, x_d, x_d_dot, f, x_h, x_h_dot, [e]]).astype(float)


def random_obs(rng, n, engaged=1.0):
    o = (
        rng.uniform(-0.05, 0.05, (n, 15))
        + np.r_[0.5, 0, 0, 0, 0.5, 0, 0, 0, 0, 0, 0.55, 0, 0, 0, 0]
    )
    o[:, -1] = engaged
    return o


def decode_impedance(a):
    """The interface's human impedance scale, inverted here: (offset, stiffness) -> (p - x, K_h)."""
    a = np.asarray(a, dtype=float)
    lo, hi = HUMAN_STIFFNESS_RANGE
    return HUMAN_OFFSET_SCALE * a[..., :2], lo + (a[..., 2:] + 1.0) / 2.0 * (hi - lo)


def spring_plant(stiffness, damping=0.0, dt=DT):
    """ZOH of model (1) with a spring(-damper) rendered inside the step; input = held force."""
    k, d = (tuple(np.broadcast_to(np.asarray(v, float), 2)) for v in (stiffness, damping))
    return _spring_plant(k, d, dt)


@functools.lru_cache(maxsize=64)
def _spring_plant(stiffness, damping, dt):
    K = np.hstack([np.diag(stiffness), np.diag(damping)])
    return zoh_discretize(A - B @ K, B, dt)


def sampled_cost(Ac, Bs, Q, R_inputs, dt):
    """Exact sampled stage weight on w = [s; inputs] by quadrature of expm (not Van Loan)."""
    n, p = Bs.shape
    F = np.zeros((n + p, n + p))
    F[:n] = np.hstack([Ac, Bs])
    W = block_diag(Q, np.zeros((p, p)))
    integral, _ = quad_vec(
        lambda t: expm(F.T * t) @ W @ expm(F * t), 0.0, dt, epsabs=0, epsrel=1e-12
    )
    return 0.5 * (integral + integral.T) + dt * block_diag(np.zeros((n, n)), R_inputs)


def dare_best_response(Ad, Bd, S):
    """Optimal gain on x[k+1] = Ad x + Bd f with stage [x; f]' S [x; f] (scipy DARE)."""
    n = Ad.shape[0]
    q, s, r = S[:n, :n], S[:n, n:], S[n:, n:]
    P = solve_discrete_are(Ad, Bd, q, r, s=s)
    return np.linalg.solve(r + Bd.T @ P @ Bd, Bd.T @ P @ Ad + s.T), P


# --- registry, passive, corrective ---------------------------------------------------------


@pytest.mark.parametrize("name", ["passive", "corrective", "lq_optimal", "noisy_rational"])
def test_registered_models_follow_the_protocol(name):
    human = make_human(name)
    assert human.role == "human" and human.dt == DT and human.m == 2
    action, state = human.predict(obs((0.5, 0.0)))
    assert action.shape == (2 if human.action_mode == "force" else 4,) and state is None
    assert action.dtype == np.float32 and np.all(np.abs(action) <= 1)


@pytest.mark.parametrize("mode", ["force", "impedance"])
def test_passive_applies_nothing(mode):
    a, _ = PassiveHuman(action_mode=mode).predict(random_obs(np.random.default_rng(0), 7))
    if mode == "force":
        np.testing.assert_array_equal(a, 0.0)
    else:
        np.testing.assert_array_equal(decode_impedance(a)[1], 0.0)


@pytest.mark.parametrize("mode", ["force", "impedance"])
def test_corrective_releases_when_not_engaged(mode):
    o = random_obs(np.random.default_rng(1), 5, engaged=0.0)
    a, _ = CorrectiveHuman(action_mode=mode, force_noise_std=3.0, integral_gain=100.0).predict(o)
    np.testing.assert_array_equal(a if mode == "force" else decode_impedance(a)[1], 0.0)
    a_on, _ = CorrectiveHuman(action_mode=mode).predict(random_obs(np.random.default_rng(1), 5))
    assert np.all(np.abs(a_on) > 0)


def simulate_corrective(human, robot_stiffness, x_d, x_h, steps):
    """Closed loop: robot spring rendered in the step; the human arm rendered (impedance mode)
    or held (force mode), as the env does."""
    x, v = np.array(x_d, float), np.zeros(2)
    for _ in range(steps):
        a, _ = human.predict(obs(x, v, x_d=x_d, x_h=x_h))
        if human.action_mode == "impedance":
            offset, K_h = decode_impedance(a)
            Ad, Bd = spring_plant(robot_stiffness + K_h, HUMAN_DAMPING_TIME * K_h)
            force = robot_stiffness * np.asarray(x_d) + K_h * (x + offset)
        else:
            Ad, Bd = spring_plant(robot_stiffness)
            force = robot_stiffness * np.asarray(x_d) + MAX_HUMAN_FORCE * a.astype(float)
        z = Ad @ np.r_[x, v] + Bd @ force
        x, v = z[:2], z[2:]
    return x, v


@pytest.mark.parametrize("mode", ["impedance", "force"])
def test_corrective_reaches_the_two_spring_equilibrium(mode):
    K, K_h, x_d, x_h = 300.0, np.array([300.0, 500.0]), (0.5, 0.0), (0.6, 0.05)
    x, v = simulate_corrective(CorrectiveHuman(stiffness=K_h, action_mode=mode), K, x_d, x_h, 2000)
    expected = (K * np.array(x_d) + K_h * np.array(x_h)) / (K + K_h)
    np.testing.assert_allclose(x, expected, atol=1e-7)
    np.testing.assert_allclose(v, 0.0, atol=1e-6)


def test_integral_action_reaches_the_target_against_the_robot_spring():
    human = CorrectiveHuman(integral_gain=3000.0, integral_limit=50.0)
    x, _ = simulate_corrective(human, 300.0, (0.5, 0.0), (0.55, 0.02), 6000)
    np.testing.assert_allclose(x, (0.55, 0.02), atol=1e-6)
    human.predict(obs(x, x_h=(0.55, 0.02), e=0))  # release: the integral force resets
    a, _ = human.predict(obs(np.array([0.55, 0.02]), x_h=(0.55, 0.02)))
    np.testing.assert_allclose(decode_impedance(a)[0], 0.0, atol=1e-7)


def test_impedance_action_round_trips_through_the_interface_scales():
    rng = np.random.default_rng(2)
    o = random_obs(rng, 6)
    o[:, 12:14] = rng.uniform(-0.2, 0.2, (6, 2))  # a moving intent x_h'
    o[:, 10:12] = o[:, 0:2] + rng.uniform(-0.08, 0.08, (6, 2))  # within the arm's reach
    K_h = np.array([300.0, 500.0])
    offset, stiffness = decode_impedance(CorrectiveHuman(stiffness=K_h).predict(o)[0])
    x, x_dot, x_h, x_h_dot = o[:, 0:2], o[:, 2:4], o[:, 10:12], o[:, 12:14]
    np.testing.assert_allclose(stiffness, np.broadcast_to(K_h, (6, 2)), rtol=1e-6)
    np.testing.assert_allclose(x + offset, x_h + HUMAN_DAMPING_TIME * x_h_dot, atol=1e-7)
    # The env's rendered arm K_h (p - x) - D_h x' equals the force-mode law at the sample.
    rendered = stiffness * offset - HUMAN_DAMPING_TIME * stiffness * x_dot
    f_force = MAX_HUMAN_FORCE * CorrectiveHuman(stiffness=K_h, action_mode="force").predict(o)[0]
    np.testing.assert_allclose(rendered, f_force, atol=1e-4)


# --- the sampled-data limit -------------------------------------------------------------------


def test_sampled_damping_limit_is_where_the_zoh_velocity_pole_crosses_minus_one():
    limit = float(sampled_damping_limit(M_D, C_D, DT))
    a = np.exp(-C_D * DT / M_D)
    assert limit == pytest.approx(C_D * (1 + a) / (1 - a)) and limit == pytest.approx(
        10.74, abs=5e-3
    )
    Ad, Bd = zoh_discretize(np.array([[-C_D / M_D]]), np.array([[1 / M_D]]), DT)
    for D, inside in ((0.999 * limit, True), (1.001 * limit, False)):
        assert (abs(Ad[0, 0] - Bd[0, 0] * D) < 1.0) == inside
    assert Ad[0, 0] - Bd[0, 0] * limit == pytest.approx(-1.0, abs=1e-12)


def test_force_mode_damping_above_the_sampled_limit_diverges_and_is_refused():
    limit = float(sampled_damping_limit(M_D, C_D, DT))
    with pytest.raises(ValueError, match="damping"):
        CorrectiveHuman(action_mode="force", damping=1.05 * limit)
    with pytest.raises(ValueError, match="spectral radius"):  # the spring lowers it to 10.67
        CorrectiveHuman(action_mode="force", damping=0.998 * limit)
    growth = {}
    for factor in (0.95, 1.05):
        human = CorrectiveHuman(action_mode="force", damping=factor * limit, allow_unstable=True)
        x_h = np.array([0.5, 0.0])
        x, v = x_h.copy(), np.array([1e-6, 0.0])
        Ad, Bd = spring_plant(0.0)
        for _ in range(300):
            f = MAX_HUMAN_FORCE * human.predict(obs(x, v, x_h=x_h))[0].astype(float)
            z = Ad @ np.r_[x, v] + Bd @ f
            x, v = z[:2], z[2:]
        growth[factor] = abs(v[0]) / 1e-6
    assert growth[0.95] < 1e-1 and growth[1.05] > 1e2


# --- LQ humans ----------------------------------------------------------------------------


def test_nash_gain_is_the_discrete_nash_and_a_dare_best_response():
    human = make_human("lq_optimal")
    game = games.discretize_lq_game(games.coassembly_game(MODEL, PAPER), DT)
    nash = games.discrete_lq_nash(game)
    np.testing.assert_allclose(human.gain, nash.K2, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(human.robot_gain, nash.K1, rtol=1e-9, atol=1e-12)
    # Independent check: against the robot's gain held over the step, scipy's DARE.
    Ad, Bd = zoh_discretize(A, B, DT)
    S = sampled_cost(
        A, np.hstack([B, B]), block_diag(PAPER.Q1, PAPER.Q2), block_diag(PAPER.R1, PAPER.R2), DT
    )
    E = np.block(
        [[np.eye(4), np.zeros((4, 2))], [-nash.K1, np.zeros((2, 2))], [np.zeros((2, 4)), np.eye(2)]]
    )
    K, P = dare_best_response(Ad - Bd @ nash.K1, Bd, E.T @ S @ E)
    np.testing.assert_allclose(human.gain, K, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(human.value_matrix, P, rtol=1e-6, atol=1e-15)
    np.testing.assert_array_equal(human.theta, [100, 100, 1, 1, 1e-5, 1e-5, 3e-4, 3e-4])


def test_sampled_nash_value_tends_to_the_continuous_one():
    s0 = np.array([0.05, -0.02, 0.1, 0.0])
    ct = games.coassembly_game(MODEL, PAPER).nash()
    fine = make_human("lq_optimal", dt=1e-5)
    assert s0 @ fine.value_matrix @ s0 == pytest.approx(s0 @ ct.P2 @ s0, rel=1e-4)


def test_best_response_gain_and_set_point_match_scipy_and_the_static_optimum():
    human = make_human("lq_optimal", solution="best_response", robot_stiffness=[300.0, 200.0])
    Kr = np.hstack([np.diag([300.0, 200.0]), np.zeros((2, 2))])
    Ad, Bd = spring_plant([300.0, 200.0])
    S = sampled_cost(
        A - B @ Kr, B, block_diag(PAPER.Q1, PAPER.Q2) + Kr.T @ PAPER.R1 @ Kr, PAPER.R2, DT
    )
    K, P = dare_best_response(Ad, Bd, S)
    np.testing.assert_allclose(human.gain, K, rtol=1e-6)
    np.testing.assert_allclose(human.value_matrix, P, rtol=1e-6)
    x_d, x_h = np.array([0.5, 0.0]), np.array([0.6, 0.05])
    x_star, f_star = human.set_point(x_d, x_h)
    for i, k in enumerate((300.0, 200.0)):  # at rest u + f = 0: minimise (5) over x
        cost = lambda x: 100 * (x - x_h[i]) ** 2 + (1e-5 + 3e-4) * (k * (x_d[i] - x)) ** 2  # noqa: E731, B023
        assert x_star[i] == pytest.approx(minimize_scalar(cost).x, abs=1e-7)
        assert f_star[i] == pytest.approx(k * (x_star[i] - x_d[i]), abs=1e-9)
    # In closed loop with the spring the human holds the end-effector at x*.
    x, v = x_d.copy(), np.zeros(2)
    for _ in range(3000):
        f = MAX_HUMAN_FORCE * human.predict(obs(x, v, x_d=x_d, x_h=x_h))[0].astype(float)
        z = Ad @ np.r_[x, v] + Bd @ (np.array([300.0, 200.0]) * x_d + f)
        x, v = z[:2], z[2:]
    np.testing.assert_allclose(x, x_star, atol=1e-5)


def test_sampled_design_is_stable_at_1ms_and_the_continuous_gains_are_not():
    Ad, Bd = zoh_discretize(A, B, DT)
    nash = make_human("lq_optimal")
    rho = lambda M: np.max(np.abs(np.linalg.eigvals(M)))  # noqa: E731
    assert rho(Ad - Bd @ (nash.robot_gain + nash.gain)) < 1.0
    ct = games.coassembly_game(MODEL, PAPER).nash()
    assert rho(Ad - Bd @ (ct.K1 + ct.K2)) > 10.0  # about 30
    assert rho(Ad - Bd @ (nash.robot_gain + ct.K2)) > 1.0  # the CT human alone, about 1.14
    br = make_human("lq_optimal", solution="best_response")
    Kr = np.hstack([300.0 * np.eye(2), np.zeros((2, 2))])
    Ar, Br = spring_plant(300.0)
    assert rho(Ar - Br @ br.gain) < 1.0
    ct_br = games.best_response(A, B, B, Kr, block_diag(PAPER.Q1, PAPER.Q2), PAPER.R2, PAPER.R1)
    assert rho(Ar - Br @ ct_br.K) > 1.0  # about 4.6


@pytest.mark.parametrize("solution", ["nash", "best_response"])
def test_simulated_cost_equals_the_lyapunov_prediction(solution):
    human = make_human("lq_optimal", solution=solution)
    target = np.array([0.5, 0.0])
    s0 = np.array([0.03, -0.02, 0.0, 0.1])
    if solution == "nash":  # the robot plays its Nash gain, held over the step
        Ad, Bd = zoh_discretize(A, B, DT)
        K_r = human.robot_gain
        S = sampled_cost(
            A, np.hstack([B, B]), block_diag(PAPER.Q1, PAPER.Q2), block_diag(PAPER.R1, PAPER.R2), DT
        )
    else:  # the robot's spring is rendered in the step and its effort is in the state cost
        Kr = np.hstack([300.0 * np.eye(2), np.zeros((2, 2))])
        Ad, Bd = spring_plant(300.0)
        K_r = np.zeros((2, 4))
        S = sampled_cost(
            A - B @ Kr,
            np.hstack([B, B]),
            block_diag(PAPER.Q1, PAPER.Q2) + Kr.T @ PAPER.R1 @ Kr,
            block_diag(PAPER.R1, PAPER.R2),
            DT,
        )
    s, total = s0.copy(), 0.0
    for _ in range(4000):
        f = MAX_HUMAN_FORCE * human.predict(obs(target + s[:2], s[2:], x_d=target, x_h=target))[
            0
        ].astype(float)
        u = -K_r @ s
        w = np.r_[s, u, f]
        total += w @ S @ w
        s = Ad @ s + Bd @ (u + f)
    assert np.linalg.norm(s) < 1e-9 * np.linalg.norm(s0)
    assert total == pytest.approx(s0 @ human.value_matrix @ s0, rel=1e-5)


# --- noise, delay, batching ----------------------------------------------------------------


@pytest.mark.parametrize(
    "name, kwargs",
    [
        ("corrective", {"force_noise_std": 2.0, "action_mode": "force"}),
        ("corrective", {"force_noise_std": 2.0}),
        ("lq_optimal", {"force_noise_std": 2.0}),
        ("noisy_rational", {}),
    ],
)
def test_noise_is_seeded(name, kwargs):
    o = random_obs(np.random.default_rng(3), 1)[0]

    def run(seed):
        human = make_human(name, **kwargs)
        human.reset(seed=seed)
        return np.array([human.predict(o)[0] for _ in range(150)])

    np.testing.assert_array_equal(run(7), run(7))
    assert not np.array_equal(run(7), run(8))
    assert not np.array_equal(run(None), run(None))  # fresh entropy, no fixed default seed


def test_force_noise_has_the_declared_std_in_newtons():
    o = random_obs(np.random.default_rng(4), 4000)
    quiet = CorrectiveHuman(action_mode="force").predict(o)[0]
    noisy = CorrectiveHuman(action_mode="force", force_noise_std=2.0)
    noisy.reset(seed=0)
    noise = MAX_HUMAN_FORCE * (noisy.predict(o)[0].astype(float) - quiet)
    assert np.std(noise) == pytest.approx(2.0, rel=0.05) and abs(np.mean(noise)) < 0.1


def test_delay_shifts_the_action_sequence_by_exactly_the_delay():
    rng = np.random.default_rng(5)
    seq = random_obs(rng, 60)
    d = 7

    def run(delay, seed, std):
        human = make_human("noisy_rational", reaction_delay=delay * DT, force_noise_std=std)
        human.reset(seed=seed)
        return np.array([human.predict(o)[0] for o in seq]), human

    for std in (0.0, 1.5):
        undelayed, _ = run(0, 11, std)
        delayed, human = run(d, 11, std)
        np.testing.assert_array_equal(delayed[:d], 0.0)
        np.testing.assert_array_equal(delayed[d:], undelayed[:-d])
    human.reset(seed=11)  # reset clears the FIFO
    np.testing.assert_array_equal(human.predict(seq[0])[0], 0.0)
    lq = make_human("lq_optimal")
    np.testing.assert_array_equal(run(0, None, 0.0)[0], [lq.predict(o)[0] for o in seq])


@pytest.mark.parametrize(
    "name, kwargs, stateful",
    [
        ("passive", {"action_mode": "impedance"}, False),
        ("corrective", {}, False),
        ("corrective", {"action_mode": "force", "integral_gain": 500.0}, True),
        ("lq_optimal", {"solution": "best_response"}, False),
        ("noisy_rational", {"force_noise_std": 0.0, "reaction_delay": 0.003}, True),
    ],
)
def test_batched_predict_equals_row_by_row(name, kwargs, stateful):
    rows = [random_obs(np.random.default_rng(10 + k), 5) for k in range(3)]  # 3 envs, 5 steps
    batched = make_human(name, **kwargs)
    singles = [make_human(name, **kwargs) for _ in range(3)]
    for t in range(5):
        batch = np.stack([rows[k][t] for k in range(3)])
        expected = np.stack([singles[k].predict(rows[k][t])[0] for k in range(3)])
        np.testing.assert_array_equal(batched.predict(batch)[0], expected)
    pair = np.stack([rows[0][0]] * 2)
    if stateful:  # per-row memory: the batch size is fixed until the next reset
        with pytest.raises(ValueError, match="batch of 2"):
            batched.predict(pair)
        batched.reset()
    assert batched.predict(pair)[0].shape[0] == 2


@pytest.mark.parametrize("name", ["passive", "corrective", "lq_optimal", "noisy_rational"])
def test_models_work_for_other_numbers_of_axes(name):
    human = make_human(name, m=3)
    action, _ = human.predict(np.zeros((4, 22)))
    assert action.shape == (4, 3 if human.action_mode == "force" else 6)


def test_episode_start_clears_only_the_rows_that_restart():
    human = make_human("noisy_rational", force_noise_std=0.0, reaction_delay=0.002)
    o = random_obs(np.random.default_rng(6), 2)
    for _ in range(3):
        human.predict(o)
    a, _ = human.predict(o, episode_start=np.array([True, False]))
    np.testing.assert_array_equal(a[0], 0.0)
    assert np.all(a[1] != 0.0)


# --- bad input ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros(14), r"\(15,\)"),
        (np.zeros((3, 10)), r"\(N, 15\)"),
        (np.full(15, np.nan), "non-finite"),
        ((np.zeros(15), {}), "tuple"),
        (obs((0.5, 0), e=2.0), "engaged"),
    ],
)
def test_bad_observations_raise(bad, match):
    with pytest.raises(ValueError, match=match):
        make_human("corrective").predict(bad)


@pytest.mark.parametrize(
    "name, kwargs, error, match",
    [
        ("corrective", {"stiffness": -1.0}, ValueError, "stiffness"),
        ("corrective", {"stiffness": [300.0]}, ValueError, "stiffness"),
        ("corrective", {"stiffness": 2000.0}, ValueError, "stiffness"),
        ("corrective", {"damping": 3.0}, ValueError, "damping"),
        ("corrective", {"action_mode": "torque"}, ValueError, "action_mode"),
        ("corrective", {"force_noise_std": -0.1}, ValueError, "force_noise_std"),
        ("corrective", {"dt": 0.0}, ValueError, "dt"),
        ("corrective", {"m": 0}, ValueError, "m must"),
        ("corrective", {"stifness": 300.0}, TypeError, "stifness"),
        ("passive", {"action_mode": "stiffness"}, ValueError, "action_mode"),
        ("lq_optimal", {"solution": "stackelberg"}, ValueError, "solution"),
        ("lq_optimal", {"cost": {"Q1": 1}}, TypeError, "cost"),
        ("lq_optimal", {"cost": QuadraticCost(1.0, 1.0, 1.0, 1.0, m=3)}, ValueError, "m = 2"),
        (
            "lq_optimal",
            {"solution": "best_response", "robot_cost": PAPER},
            ValueError,
            "robot_cost",
        ),
        (
            "lq_optimal",
            {"solution": "best_response", "robot_stiffness": -5},
            ValueError,
            "robot_stiffness",
        ),
        ("lq_optimal", {"action_mode": "impedance"}, TypeError, "action_mode"),
        ("noisy_rational", {"reaction_delay": 0.0105}, ValueError, "reaction_delay"),
        ("noisy_rational", {"reaction_delay": -0.1}, ValueError, "reaction_delay"),
    ],
)
def test_bad_parameters_raise(name, kwargs, error, match):
    with pytest.raises(error, match=match):
        make_human(name, **kwargs)


def test_bad_seed_raises():
    with pytest.raises(TypeError, match="seed"):
        make_human("noisy_rational").reset(seed=1.5)


def _corrective_by_the_formulas(human, obs):
    """The corrective law as numpy formulas on the row-major fields (the compiled law's
    predecessor, kept as the reference); draws the noise and steps the integral as it does."""
    from hri_games.interface import HUMAN_DAMPING_TIME, human_impedance_to_action

    get = human.layout.get
    x, x_h, x_h_dot = get(obs, "x"), get(obs, "x_h"), get(obs, "x_h_dot")
    engaged = get(obs, "engaged") * human.engaged_axes
    error = x_h - x
    extra = human._extra_force(error, engaged)
    if human.action_mode == "force":
        f = human.stiffness * error + human.damping * (x_h_dot - get(obs, "x_dot")) + extra
        return human._force_action(engaged * f)
    point = x_h + HUMAN_DAMPING_TIME * x_h_dot + extra / human.stiffness
    point = np.where(engaged > 0.0, point, x)
    return human_impedance_to_action(point, x, engaged * human.stiffness)


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"engaged_axes": (True, False), "stiffness": (250.0, 900.0)},
        {"action_mode": "force", "integral_gain": 500.0, "force_noise_std": 2.0},
        {"action_mode": "force", "damping": 3.0, "stiffness": 200.0},
        {"force_noise_std": (1.0, 0.5), "integral_gain": 80.0, "m": 3},
    ],
)
def test_corrective_act_equals_the_numpy_formulas_bit_for_bit(kwargs):
    """The compiled corrective law equals the numpy formulas element for element, dtype
    included, over steps (noise stream and integral memory) of a large random batch with
    engagement on, off and fractional."""
    kwargs = dict(kwargs)
    m = kwargs.pop("m", 2)
    if m == 3:
        kwargs["force_noise_std"] = (*kwargs["force_noise_std"], 0.0)
    compiled = make_human("corrective", m=m, **kwargs)
    formulas = make_human("corrective", m=m, **kwargs)
    compiled.reset(seed=5)
    formulas.reset(seed=5)
    rng = np.random.default_rng(12)
    for _ in range(3):
        obs = rng.normal(0.0, 0.2, (257, 7 * m + 1))
        obs[:, -1] = rng.choice([0.0, 1.0, 0.25], 257)
        got, want = compiled._act(obs), _corrective_by_the_formulas(formulas, obs)
        assert got.dtype == want.dtype
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(np.signbit(got), np.signbit(want))


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"action_mode": "force", "force_noise_std": 2.0},
        {"action_mode": "force", "integral_gain": 500.0},
        {"engaged_axes": (True, False), "stiffness": (250.0, 900.0)},
    ],
)
def test_a_float32_batch_gives_the_actions_of_its_float64_copy(kwargs):
    """A float32 batch (what a vector env passes) is read in place, as float64: the actions
    equal those of the same values converted by numpy first, bit for bit, over steps (noise
    stream, integral memory); bad float32 batches raise as float64 ones do."""
    fast, reference = make_human("corrective", **kwargs), make_human("corrective", **kwargs)
    fast.reset(seed=3)
    reference.reset(seed=3)
    rng = np.random.default_rng(4)
    for _ in range(3):
        batch = rng.normal(0.0, 0.2, (130, 15)).astype(np.float32)
        batch[:, -1] = rng.choice([0.0, 1.0, 0.25], 130)
        got, _ = fast.predict(batch)
        want, _ = reference.predict(batch.astype(np.float64))
        assert got.dtype == want.dtype == np.float32
        np.testing.assert_array_equal(got.view(np.uint32), want.view(np.uint32))
    bad = batch.copy()
    bad[7, 3] = np.inf
    with pytest.raises(ValueError, match="non-finite"):
        fast.predict(bad)
    bad[7, 3], bad[9, -1] = 0.0, 2.0
    with pytest.raises(ValueError, match=r"engaged must lie in \[0, 1\]"):
        fast.predict(bad)
