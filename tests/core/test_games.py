"""LQ-game oracles against scipy, closed forms, simulation and the Nash property."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad_vec, solve_ivp
from scipy.linalg import block_diag, expm, solve_continuous_are, solve_discrete_are

from hri_games.cost import QuadraticCost
from hri_games.games import (
    DiscreteLQGame,
    LQGame,
    NashNotFoundError,
    NoStabilisingSolutionError,
    best_response,
    coassembly_game,
    discrete_exploitability,
    discrete_lq_nash,
    discrete_policy_cost,
    discrete_team_optimum,
    discretize_lq_game,
    exploitability,
    lq_nash,
    policy_cost,
    policy_value_matrices,
    reference_tracking_game,
    spectral_abscissa,
    spectral_radius,
    team_optimum,
)
from hri_games.model import ImpedanceModel

SEEDS = range(6)


def random_game(seed: int, n: int = 4, m1: int = 2, m2: int = 1, common: bool = False) -> LQGame:
    """A random (generically stabilisable, possibly open-loop unstable) game."""
    rng = np.random.default_rng(seed)

    def psd(k, floor):
        L = rng.normal(size=(k, k))
        return L @ L.T / k + floor * np.eye(k)

    A = rng.normal(size=(n, n))
    B1, B2 = rng.normal(size=(n, m1)), rng.normal(size=(n, m2))
    Q1, R11, R22 = psd(n, 0.1), psd(m1, 0.5), psd(m2, 0.5)
    if common:
        return LQGame(A, B1, B2, Q1, Q1, R11, R22, R11, R22)
    return LQGame(A, B1, B2, Q1, psd(n, 0.1), R11, 0.3 * psd(m2, 0.0), 0.3 * psd(m1, 0.0), R22)


def coupled_riccati_residuals(g: LQGame, P1, P2):
    """Engwerda's form with S_i = B_i R_ii^-1 B_i' (independent of the solver's K-form)."""
    inv = np.linalg.inv
    S1, S2 = g.B1 @ inv(g.R11) @ g.B1.T, g.B2 @ inv(g.R22) @ g.B2.T
    S12 = g.B2 @ inv(g.R22) @ g.R12 @ inv(g.R22) @ g.B2.T
    S21 = g.B1 @ inv(g.R11) @ g.R21 @ inv(g.R11) @ g.B1.T
    F1 = g.A.T @ P1 + P1 @ g.A + g.Q1 - P1 @ S1 @ P1 - P1 @ S2 @ P2 - P2 @ S2 @ P1 + P2 @ S12 @ P2
    F2 = g.A.T @ P2 + P2 @ g.A + g.Q2 - P2 @ S2 @ P2 - P2 @ S1 @ P1 - P1 @ S1 @ P2 + P1 @ S21 @ P1
    return np.linalg.norm(F1), np.linalg.norm(F2)


def paper_games():
    model, human = ImpedanceModel.paper(), QuadraticCost.paper()
    # A robot that tracks harder and minds the human's force less than the human does.
    robot = QuadraticCost(
        Q1=200 * np.eye(2), Q2=np.eye(2), R1=1e-5 * np.eye(2), R2=1e-4 * np.eye(2)
    )
    return {
        "coordination": coassembly_game(model, human),
        "general_sum": coassembly_game(model, human, robot),
    }


# --- team optimum ------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", SEEDS)
def test_team_optimum_matches_scipy_care(seed):
    g = random_game(seed, common=True)
    sol = team_optimum(g)
    B, R = np.hstack([g.B1, g.B2]), block_diag(g.R11, g.R22)
    P = solve_continuous_are(g.A, B, g.Q1, R)
    K = np.linalg.solve(R, B.T @ P)
    np.testing.assert_allclose(sol.P, P, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.vstack([sol.K1, sol.K2]), K, rtol=1e-9, atol=1e-11)
    assert spectral_abscissa(g.A - B @ K) < 0


def test_team_optimum_scalar_closed_form():
    a, b1, b2, q, r1, r2 = 1.5, 2.0, 0.5, 3.0, 0.7, 0.2
    s = b1**2 / r1 + b2**2 / r2
    p = (a + np.sqrt(a**2 + q * s)) / s  # positive root of 2 a p - s p^2 + q = 0
    sol = team_optimum(LQGame(a, b1, b2, q, q, r1, r2, r1, r2))
    assert sol.P[0, 0] == pytest.approx(p, rel=1e-12)
    assert sol.K1[0, 0] == pytest.approx(b1 * p / r1, rel=1e-12)
    assert sol.K2[0, 0] == pytest.approx(b2 * p / r2, rel=1e-12)


# --- Nash equilibrium --------------------------------------------------------------------------


@pytest.mark.parametrize("seed", SEEDS)
def test_lq_nash_solves_coupled_riccati_equations(seed):
    g = random_game(seed)
    sol = lq_nash(g)
    assert max(coupled_riccati_residuals(g, sol.P1, sol.P2)) < 1e-9
    assert max(sol.residual_norms) < 1e-9
    np.testing.assert_allclose(sol.K1, np.linalg.solve(g.R11, g.B1.T @ sol.P1), rtol=1e-12)
    assert spectral_abscissa(g.A - g.B1 @ sol.K1 - g.B2 @ sol.K2) < 0


@pytest.mark.parametrize("name", ["coordination", "general_sum"])
def test_lq_nash_paper_coassembly_game(name):
    g = paper_games()[name]
    sol = g.nash()
    assert max(coupled_riccati_residuals(g, sol.P1, sol.P2)) < 1e-9
    assert max(sol.relative_residuals) < 1e-12
    assert spectral_abscissa(g.closed_loop(sol.K1, sol.K2)) < 0
    # Per-axis decoupling of the paper's diagonal model: x and y gains do not mix.
    for K in (sol.K1, sol.K2):
        assert np.max(np.abs(K[0, [1, 3]])) <= 1e-9 * np.max(np.abs(K))


@pytest.mark.parametrize("seed", SEEDS)
def test_nash_best_response_is_the_equilibrium_gain(seed):
    g = random_game(seed)
    sol = g.nash()
    br1 = best_response(g, 1, sol.K2)
    br2 = g.best_response(2, sol.K1)
    np.testing.assert_allclose(br1.K, sol.K1, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(br2.K, sol.K2, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(br1.P, sol.P1, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("seed", SEEDS)
def test_no_unilateral_perturbation_lowers_a_cost(seed):
    g = random_game(seed)
    sol = g.nash()
    rng = np.random.default_rng(100 + seed)
    for _ in range(20):
        x0 = rng.normal(size=g.n)
        base = g.policy_cost(sol.K1, sol.K2, x0)
        for scale in (1e-3, 1e-1):
            d1 = scale * rng.normal(size=sol.K1.shape)
            d2 = scale * rng.normal(size=sol.K2.shape)
            assert g.policy_cost(sol.K1 + d1, sol.K2, x0)[0] >= base[0] * (1 - 1e-10)
            assert g.policy_cost(sol.K1, sol.K2 + d2, x0)[1] >= base[1] * (1 - 1e-10)


@pytest.mark.parametrize("seed", SEEDS)
def test_coordination_nash_equals_team_optimum(seed):
    g = random_game(seed, common=True)
    sol, team = g.nash(), g.team_optimum()
    assert sol.start != "team_optimum_of_summed_costs"  # reached from best responses
    for P in (sol.P1, sol.P2):
        np.testing.assert_allclose(P, team.P, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(sol.K1, team.K1, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(sol.K2, team.K2, rtol=1e-8, atol=1e-10)


def test_paper_coordination_nash_equals_team_optimum():
    g = paper_games()["coordination"]
    sol, team = g.nash(), g.team_optimum()
    np.testing.assert_allclose(sol.P1, team.P, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(sol.K1, team.K1, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(sol.K2, team.K2, rtol=1e-9, atol=1e-9)


def test_nash_not_found_when_no_player_reaches_an_unstable_mode():
    A = np.diag([1.0, -1.0])
    B = np.array([[0.0], [1.0]])
    g = LQGame(A, B, B, np.eye(2), np.eye(2), 1.0, 0.0, 0.0, 1.0)
    with pytest.raises(NashNotFoundError, match="not stabilisable"):
        g.nash()
    with pytest.raises(NoStabilisingSolutionError, match="not stabilisable"):
        g.best_response(1, np.zeros((1, 2)))
    ok = random_game(0)
    with pytest.raises(NashNotFoundError, match="initial_gains do not stabilise"):
        ok.nash(initial_gains=(np.zeros((2, 4)), np.zeros((1, 4))))


# --- policy cost and exploitability ------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_policy_cost_equals_simulated_integral(seed):
    g = random_game(seed)
    sol = g.nash()
    rng = np.random.default_rng(seed)
    K1 = sol.K1 + 0.05 * rng.normal(size=sol.K1.shape)  # any stabilising pair, not only Nash
    K2 = sol.K2
    Acl = g.closed_loop(K1, K2)
    margin = -spectral_abscissa(Acl)
    assert margin > 0
    x0 = rng.normal(size=g.n)
    W1 = g.Q1 + K1.T @ g.R11 @ K1 + K2.T @ g.R12 @ K2
    W2 = g.Q2 + K1.T @ g.R21 @ K1 + K2.T @ g.R22 @ K2

    def rhs(t, y):
        x = y[: g.n]
        return np.concatenate([Acl @ x, [x @ W1 @ x, x @ W2 @ x]])

    sim = solve_ivp(
        rhs, (0, 40 / margin), np.concatenate([x0, [0, 0]]), method="DOP853", rtol=1e-11, atol=1e-13
    )
    J = policy_cost(g, K1, K2, x0)
    np.testing.assert_allclose(J, sim.y[g.n :, -1], rtol=1e-7)


def test_policy_cost_is_infinite_for_unstable_loop():
    g = random_game(0)
    assert spectral_abscissa(g.A) > 0  # this seed is open-loop unstable
    K1, K2 = np.zeros((2, 4)), np.zeros((1, 4))
    assert g.policy_cost(K1, K2, np.ones(4)) == (np.inf, np.inf)
    assert g.exploitability(K1, K2, np.ones(4)) == (np.inf, np.inf)
    with pytest.raises(ValueError, match="not Hurwitz"):
        policy_value_matrices(g, K1, K2)


@pytest.mark.parametrize("seed", SEEDS)
def test_exploitability_zero_at_nash_positive_elsewhere(seed):
    g = random_game(seed)
    sol = g.nash()
    x0 = np.random.default_rng(seed).normal(size=g.n)
    costs = g.policy_cost(sol.K1, sol.K2, x0)
    e = exploitability(g, sol.K1, sol.K2, x0)
    assert e[0] <= 1e-9 * costs[0] and e[1] <= 1e-9 * costs[1]
    # The team optimum of the summed costs is not a Nash pair of this general-sum game.
    Q = g.Q1 + g.Q2
    team = team_optimum(LQGame(g.A, g.B1, g.B2, Q, Q, g.R11, g.R22, g.R11, g.R22))
    e_team = exploitability(g, team.K1, team.K2, x0)
    assert min(e_team) > 1e-6 * max(costs)
    # Player 1 detuned: only player 1 can gain by deviating back.
    e_detuned = g.exploitability(1.3 * sol.K1, sol.K2, x0)
    c_detuned = g.policy_cost(1.3 * sol.K1, sol.K2, x0)
    best = g.best_response(1, sol.K2)
    assert e_detuned[0] == pytest.approx(c_detuned[0] - x0 @ best.P @ x0, rel=1e-9)
    assert e_detuned[0] > 1e-6 * costs[0]


# --- discrete time -----------------------------------------------------------------------------


@pytest.mark.parametrize("dt", [1e-3, 2e-2, 1e-1])
def test_exact_discretisation_against_quadrature_and_model_zoh(dt):
    g = paper_games()["general_sum"]
    d = g.discretize(dt)
    Ad, Bd = ImpedanceModel.paper().discretize(dt)
    np.testing.assert_allclose(d.A, Ad, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(d.B1, Bd, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(d.B2, Bd, rtol=1e-12, atol=1e-14)
    n, N = g.n, g.n + 4
    F = np.zeros((N, N))
    F[:n] = np.hstack([g.A, g.B1, g.B2])
    for Q, Ra, Rb, S in ((g.Q1, g.R11, g.R12, d.S1), (g.Q2, g.R21, g.R22, d.S2)):
        Qa = block_diag(Q, np.zeros((4, 4)))
        integral, _ = quad_vec(
            lambda t, Qa=Qa: expm(F * t).T @ Qa @ expm(F * t), 0, dt, epsrel=1e-13, epsabs=0
        )
        expected = integral + dt * block_diag(np.zeros((n, n)), Ra, Rb)
        scale = np.sqrt(np.outer(np.diag(expected), np.diag(expected)))
        assert np.max(np.abs(S - expected) / scale) < 1e-10


def test_discrete_policy_cost_equals_summed_stage_costs():
    g = random_game(1)
    d = g.discretize(0.05)
    sol = d.nash()
    x = x0 = np.random.default_rng(7).normal(size=g.n)
    total = np.zeros(2)
    for _ in range(4000):
        w = np.concatenate([x, -sol.K1 @ x, -sol.K2 @ x])
        total += [w @ d.S1 @ w, w @ d.S2 @ w]
        x = d.closed_loop(sol.K1, sol.K2) @ x
    assert np.linalg.norm(x) < 1e-12 * np.linalg.norm(x0)
    np.testing.assert_allclose(discrete_policy_cost(d, sol.K1, sol.K2, x0), total, rtol=1e-9)


@pytest.mark.parametrize("seed", SEEDS)
def test_discrete_team_optimum_matches_scipy_dare(seed):
    d = random_game(seed, common=True).discretize(0.05)
    sol = discrete_team_optimum(d)
    n = d.n
    B, S = np.hstack([d.B1, d.B2]), d.S1
    P = solve_discrete_are(d.A, B, S[:n, :n], S[n:, n:], s=S[:n, n:])
    K = np.linalg.solve(S[n:, n:] + B.T @ P @ B, B.T @ P @ d.A + S[n:, :n])
    np.testing.assert_allclose(sol.P, P, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.vstack([sol.K1, sol.K2]), K, rtol=1e-9, atol=1e-11)
    # Without cross terms the weights are the textbook DARE's.
    plain = DiscreteLQGame.from_weights(
        d.A, d.B1, d.B2, np.eye(n), np.eye(n), 1.0 * np.eye(2), 2.0, 1.0 * np.eye(2), 2.0
    )
    P0 = solve_discrete_are(d.A, B, np.eye(n), block_diag(np.eye(2), 2.0))
    np.testing.assert_allclose(plain.team_optimum().P, P0, rtol=1e-10)


@pytest.mark.parametrize("seed", SEEDS)
def test_discrete_nash_is_a_nash_pair(seed):
    d = random_game(seed).discretize(0.05)
    sol = discrete_lq_nash(d)
    np.testing.assert_allclose(d.best_response(1, sol.K2).K, sol.K1, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(d.best_response(2, sol.K1).P, sol.P2, rtol=1e-7, atol=1e-9)
    assert spectral_radius(d.closed_loop(sol.K1, sol.K2)) < 1
    x0 = np.random.default_rng(seed).normal(size=d.n)
    cost = d.policy_cost(sol.K1, sol.K2, x0)
    e = discrete_exploitability(d, sol.K1, sol.K2, x0)
    assert max(e[0] / cost[0], e[1] / cost[1]) < 1e-9
    assert d.exploitability(sol.K1, 1.3 * sol.K2, x0)[1] > 1e-6 * cost[1]


def test_discrete_coordination_nash_equals_discrete_team_optimum():
    d = paper_games()["coordination"].discretize(1e-3)
    sol, team = d.nash(), d.team_optimum()
    np.testing.assert_allclose(sol.P1, team.P, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(sol.K1, team.K1, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(sol.K2, team.K2, rtol=1e-8, atol=1e-9)


def test_discrete_solution_approaches_continuous_as_dt_shrinks():
    g = random_game(3)
    sol = g.nash()
    errors = []
    for dt in (1e-2, 1e-3, 1e-4):
        sd = discretize_lq_game(g, dt).nash()
        errors.append(
            max(
                np.abs(sd.P1 - sol.P1).max() / np.abs(sol.P1).max(),
                np.abs(sd.K2 - sol.K2).max() / np.abs(sol.K2).max(),
            )
        )
    assert errors[0] > 5 * errors[1] > 25 * errors[2]  # first order in dt
    assert errors[2] < 2e-3


def test_continuous_gain_destabilises_sampled_paper_plant_discrete_gain_does_not():
    """docs/paper_notes.md, "Sampled-data caution", at the 1 kHz loop of the paper's model (2)."""
    dt = 1e-3
    Ad, Bd = ImpedanceModel.paper().discretize(dt)  # u + f held over each sample
    for name, g in paper_games().items():
        continuous = g.nash()
        rho_c = spectral_radius(Ad - Bd @ (continuous.K1 + continuous.K2))
        sampled = g.discretize(dt).nash()
        rho_d = spectral_radius(Ad - Bd @ (sampled.K1 + sampled.K2))
        assert rho_c > 2.0, name  # measured: 30.2 (coordination), 30.0 (general sum)
        assert rho_d < 1.0, name


def test_rectangle_discretisation_is_the_first_order_approximation():
    g = random_game(2)
    exact, rect = g.discretize(1e-3), g.discretize(1e-3, method="rectangle")
    np.testing.assert_allclose(rect.A, exact.A)
    for S_rect, S_exact in ((rect.S1, exact.S1), (rect.S2, exact.S2)):
        error = np.linalg.norm(S_rect - S_exact) / np.linalg.norm(S_exact)
        assert 1e-8 < error < 1e-2


# --- the paper's coordinates -------------------------------------------------------------------


def test_eq3_coordinates_with_constant_target_are_not_stabilisable():
    model, cost = ImpedanceModel.paper(), QuadraticCost.paper()
    A, B1, B2 = model.augmented()  # x_d' = 0
    with pytest.raises(NoStabilisingSolutionError, match="not stabilisable"):
        Q = cost.augmented_Q()
        team_optimum(LQGame(A, B1, B2, Q, Q, cost.R1, cost.R2, cost.R1, cost.R2))
    with pytest.raises(ValueError, match="reference_dynamics must be Hurwitz"):
        reference_tracking_game(model, cost, np.zeros((2, 2)))


def test_reference_tracking_game_with_stable_generator():
    model, cost = ImpedanceModel.paper(), QuadraticCost.paper()
    g = reference_tracking_game(model, cost, -0.5 * np.eye(2))
    sol = g.nash()
    assert max(coupled_riccati_residuals(g, sol.P1, sol.P2)) < 1e-9
    assert spectral_abscissa(g.closed_loop(sol.K1, sol.K2)) < 0
    # Feedback on e = x - x_d enters as +K_e on x and -K_e on x_d (the cost depends on x - x_d),
    # plus a feedforward from the moving target; the x-block is close to the constant-target one.
    err = coassembly_game(model, cost).nash()
    np.testing.assert_allclose(sol.K1[:, :4], err.K1, rtol=1e-2, atol=1e-9 * np.abs(err.K1).max())


def test_coassembly_game_players_and_weights():
    model, human = ImpedanceModel.paper(), QuadraticCost.paper()
    robot = QuadraticCost(Q1=1.0, Q2=2.0, R1=3.0, R2=4.0, m=2)
    g = coassembly_game(model, human, robot)
    _, B = model.state_space()
    np.testing.assert_array_equal(g.B1, B)
    np.testing.assert_array_equal(g.B2, B)
    np.testing.assert_array_equal(g.Q1, np.diag([1.0, 1, 2, 2]))
    np.testing.assert_array_equal(g.Q2, block_diag(human.Q1, human.Q2))
    np.testing.assert_array_equal(g.R11, 3 * np.eye(2))
    np.testing.assert_array_equal(g.R12, 4 * np.eye(2))
    np.testing.assert_array_equal(g.R21, human.R1)
    np.testing.assert_array_equal(g.R22, human.R2)
    assert coassembly_game(model, human).is_common_cost
    assert not g.is_common_cost
    with pytest.raises(ValueError, match="team_optimum"):
        g.team_optimum()


# --- bad input ---------------------------------------------------------------------------------


def _good():
    return dict(
        A=np.eye(2),
        B1=np.ones((2, 1)),
        B2=np.ones((2, 1)),
        Q1=np.eye(2),
        Q2=np.eye(2),
        R11=1.0,
        R12=0.0,
        R21=0.0,
        R22=1.0,
    )


@pytest.mark.parametrize(
    ("name", "value", "message"),
    [
        ("A", np.ones((2, 3)), "A must be square"),
        ("A", np.array([[np.nan, 0], [0, 1]]), "A must be finite"),
        ("B1", np.ones((3, 1)), "B1 must have shape"),
        ("B2", np.ones(2), "B2 must be a 2-D array"),
        ("Q1", np.array([[1.0, 1.0], [0.0, 1.0]]), "Q1 must be symmetric"),
        ("Q2", -np.eye(2), "Q2 must be positive semidefinite"),
        ("R11", 0.0, "R11 must be positive definite"),
        ("R22", np.eye(2), "R22 must have shape"),
        ("R12", -1.0, "R12 must be positive semidefinite"),
        ("R21", np.inf, "R21 must be finite"),
    ],
)
def test_bad_game_data_name_the_argument(name, value, message):
    kwargs = _good() | {name: value}
    with pytest.raises(ValueError, match=message):
        LQGame(**kwargs)
    with pytest.raises(ValueError, match=message), pytest.warns(DeprecationWarning):
        lq_nash(**kwargs)  # the deprecated keyword form validates the same way


def test_the_nine_matrix_signatures_are_deprecated_and_agree_with_the_game_form():
    g = random_game(1)
    sol = lq_nash(g)
    x0 = np.ones(g.n)
    matrices = (g.A, g.B1, g.B2, g.Q1, g.Q2, g.R11, g.R12, g.R21, g.R22)
    with pytest.warns(DeprecationWarning, match=r"policy_cost\(A, B1, .*is deprecated"):
        old = policy_cost(*matrices, sol.K1, sol.K2, x0)
    assert old == policy_cost(g, sol.K1, sol.K2, x0)
    with pytest.warns(DeprecationWarning, match="exploitability"):
        assert exploitability(*matrices, sol.K1, sol.K2, x0) == exploitability(
            g, sol.K1, sol.K2, x0
        )
    with pytest.warns(DeprecationWarning, match="policy_value_matrices"):
        P1, _ = policy_value_matrices(*matrices, sol.K1, sol.K2)
    np.testing.assert_array_equal(P1, policy_value_matrices(g, sol.K1, sol.K2)[0])
    with pytest.warns(DeprecationWarning, match="lq_nash"):
        np.testing.assert_array_equal(lq_nash(*matrices).K1, sol.K1)
    with pytest.raises(TypeError, match="game must be an LQGame, got list"):
        policy_cost([1.0], sol.K1, sol.K2, x0)


def test_the_matrix_forms_of_team_optimum_and_best_response_are_deprecated_and_agree():
    g = random_game(2)
    sol = g.nash()
    # best_response(A, B_self, B_other, K_other, Q_self, R_self_self, R_self_other): each
    # player's matrices in that order, positionally or by keyword
    for player, old_args in (
        (1, (g.A, g.B1, g.B2, sol.K2, g.Q1, g.R11, g.R12)),
        (2, (g.A, g.B2, g.B1, sol.K1, g.Q2, g.R22, g.R21)),
    ):
        new = best_response(g, player, sol.K2 if player == 1 else sol.K1)
        with pytest.warns(DeprecationWarning, match=r"best_response\(A, B_self, .*is deprecated"):
            old = best_response(*old_args)
        np.testing.assert_array_equal(old.K, new.K)
        np.testing.assert_array_equal(old.P, new.P)
    names = ("A", "B_self", "B_other", "K_other", "Q_self", "R_self_self", "R_self_other")
    old_args = (g.A, g.B1, g.B2, sol.K2, g.Q1, g.R11, g.R12)
    with pytest.warns(DeprecationWarning):
        by_name = best_response(g.A, **dict(zip(names[1:], old_args[1:], strict=True)))
    np.testing.assert_array_equal(by_name.K, best_response(g, player=1, K_other=sol.K2).K)
    # team_optimum(A, B1, B2, Q, R1, R2): the common cost x'Qx + u1'R1u1 + u2'R2u2
    c = random_game(3, common=True)
    with pytest.warns(DeprecationWarning, match=r"team_optimum\(A, B1, B2, Q, R1, R2\)"):
        old_team = team_optimum(c.A, c.B1, c.B2, c.Q1, c.R11, c.R22)
    with pytest.warns(DeprecationWarning):
        named = team_optimum(A=c.A, B1=c.B1, B2=c.B2, Q=c.Q1, R1=c.R11, R2=c.R22)
    for other in (old_team, named):
        np.testing.assert_array_equal(other.P, team_optimum(c).P)
        np.testing.assert_array_equal(other.K1, c.team_optimum().K1)
    with pytest.raises(TypeError, match="game must be an LQGame, got list"):
        best_response([1.0], 1, sol.K2)
    with pytest.raises(TypeError, match="game must be an LQGame, got DiscreteLQGame"):
        team_optimum(c.discretize(0.1))


def test_bad_gains_states_and_options_name_the_argument():
    g = random_game(0)
    sol = g.nash()
    with pytest.raises(ValueError, match="K1 must have shape"):
        g.policy_cost(sol.K1.T, sol.K2, np.ones(4))
    with pytest.raises(ValueError, match="x0 must have shape"):
        g.policy_cost(sol.K1, sol.K2, np.ones(3))
    with pytest.raises(ValueError, match="K_other must have shape"):
        best_response(g, 1, sol.K1)
    with pytest.raises(ValueError, match="player must be 1 or 2"):
        best_response(g, 0, sol.K2)
    with pytest.raises(TypeError, match=r"best_response\(game, player, K_other\) takes"):
        best_response(g, sol.K2)
    with pytest.raises(TypeError, match=r"team_optimum\(game\) takes only the game"):
        team_optimum(g, g.Q1)
    with pytest.raises(ValueError, match="team_optimum\\(\\) needs a common cost"):
        team_optimum(g)  # a general-sum game
    with (
        pytest.raises(ValueError, match="R_self_self must be positive definite"),
        pytest.warns(DeprecationWarning),
    ):
        best_response(g.A, g.B1, g.B2, sol.K2, g.Q1, -g.R11, g.R12)
    with pytest.raises(ValueError, match="player must be 1 or 2"):
        g.best_response(3, sol.K2)
    with pytest.raises(ValueError, match="dt must be a finite number > 0"):
        g.discretize(-1.0)
    with pytest.raises(ValueError, match="method must be"):
        g.discretize(0.1, method="euler")
    with pytest.raises(ValueError, match="tolerance"):
        g.nash(tolerance=0.0)
    with pytest.raises(TypeError, match="DiscreteLQGame"):
        discrete_lq_nash(g)
    d = g.discretize(0.1)
    S1 = np.array(d.S1)
    S1[4:6, :] = S1[:, 4:6] = 0.0  # player 1 no longer pays for its own input: still PSD
    with pytest.raises(ValueError, match=r"S1\[u1, u1\]"):
        DiscreteLQGame(d.A, d.B1, d.B2, S1, d.S2)
    with pytest.raises(ValueError, match="S2 must have shape"):
        DiscreteLQGame(d.A, d.B1, d.B2, d.S1, np.eye(3))
    with pytest.raises(ValueError, match=r"human_cost\.m must equal"):
        coassembly_game(ImpedanceModel.paper(), QuadraticCost(1.0, 1.0, 1.0, 1.0, m=3))
