"""Finite-horizon best response in the time-varying sampled game, against independent answers.

- the backward Riccati recursion against a direct solve of the quadratic program over the
  stacked open-loop inputs (short random time-varying games);
- a long horizon of a time-invariant linear pair against the infinite-horizon
  :func:`hri_games.games.discrete_exploitability` (one DARE);
- in the env, with a partner whose stiffness changes every step: the recursion's cost of the
  played laws against the episode's own cost, and the best response's cost against the cost of
  that best response played in the env;
- the causal (certainty-equivalent receding) response: its O(N) pass against N re-solved
  backward recursions, against the oracle where nothing exogenous moves (and the DARE), below
  the oracle everywhere, and on the LQ-Nash pair where the intent moves.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hri_games import games
from hri_games.agents import make_human, make_robot
from hri_games.agents.exploitability import _play_records, finite_horizon_exploitability
from hri_games.agents.finite_horizon import (
    FiniteHorizonGame,
    best_response,
    bracket,
    causal_response,
    played_cost,
    recorded_cost,
    simulated_cost,
)
from hri_games.agents.played_laws import episode_game
from hri_games.cost import QuadraticCost
from hri_games.interface import (
    MAX_HUMAN_FORCE,
    MAX_ROBOT_FORCE,
    ObservationLayout,
    stiffness_to_action,
)
from hri_games.model import ImpedanceModel
from hri_games.scenarios import Intervention, Scenario

N_STATE, M = 4, 2


def random_game(rng, N) -> FiniteHorizonGame:
    n, m = N_STATE, M
    Phi = np.eye(n) + 0.3 * rng.standard_normal((N, n, n))
    G1, G2 = rng.standard_normal((N, n, m)), rng.standard_normal((N, n, m))
    X = rng.standard_normal((N, n + 2 * m, n + 2 * m))
    S = X @ np.transpose(X, (0, 2, 1)) + 0.1 * np.eye(n + 2 * m)  # PD: every input block too
    return FiniteHorizonGame(Phi, G1, G2, S, rng.standard_normal((N, n)),
                             rng.standard_normal((N, m, n)), rng.standard_normal((N, m, n)),
                             rng.standard_normal((N, m)), rng.standard_normal((N, m)),
                             rng.standard_normal(n))  # fmt: skip


def simulate(game, me, inputs):
    """Total cost with the deviator ``me`` (1 or 2) playing the open-loop ``inputs`` (or its
    law if None) and the partner its law: the stacked problem, step by step."""
    e, total = game.e0.copy(), 0.0
    for k in range(game.sizes[0]):
        a1 = -game.L1[k] @ e + game.ff1[k]
        a2 = -game.L2[k] @ e + game.ff2[k]
        if inputs is not None:
            a1, a2 = (inputs[k], a2) if me == 1 else (a1, inputs[k])
        w = np.r_[e, a1, a2]
        total += w @ game.S[k] @ w
        e = game.Phi[k] @ e + game.G1[k] @ a1 + game.G2[k] @ a2 + game.d[k]
    return total


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_recursion_is_the_stacked_quadratic_programs_minimum(seed):
    rng = np.random.default_rng(seed)
    N = 5
    game = random_game(rng, N)
    assert played_cost(game) == pytest.approx(simulate(game, 1, None), rel=1e-10)
    for agent, me in (("robot", 1), ("human", 2)):
        # The cost is quadratic in the stacked inputs: J(a) = J0 + 2 g'a + a'H a, read off by
        # simulation at 0 and at unit inputs (exact: every map is affine), minimised by solve.
        J0 = simulate(game, me, np.zeros((N, M)))
        basis = np.eye(N * M)
        Jb = np.array([simulate(game, me, b.reshape(N, M)) for b in basis])
        Jpair = np.array([[simulate(game, me, (bi + bj).reshape(N, M)) for bj in basis]
                          for bi in basis])  # fmt: skip
        H = 0.5 * (Jpair - Jb[:, None] - Jb[None, :] + J0)
        g = 0.5 * (Jb - J0 - np.diag(H))
        a_star = np.linalg.solve(H, -g)
        minimum = J0 + g @ a_star
        cost, gains = best_response(game, agent)
        assert cost == pytest.approx(minimum, rel=1e-8, abs=1e-10)
        assert cost <= played_cost(game) + 1e-9
        # the recursion's law, played in closed loop, achieves that cost
        e, inputs = game.e0.copy(), []
        for k in range(N):
            a = -gains[k] @ np.r_[e, 1.0]
            inputs.append(a)
            a1 = a if me == 1 else -game.L1[k] @ e + game.ff1[k]
            a2 = a if me == 2 else -game.L2[k] @ e + game.ff2[k]
            e = game.Phi[k] @ e + game.G1[k] @ a1 + game.G2[k] @ a2 + game.d[k]
        assert simulate(game, me, np.array(inputs)) == pytest.approx(minimum, rel=1e-8)


DT = 0.01
GAME = games.discretize_lq_game(
    games.coassembly_game(ImpedanceModel(mass=3e-3, damping=10.0, m=2), QuadraticCost.paper()), DT
)


def test_long_horizon_approaches_the_infinite_horizon_exploitability():
    K1 = np.hstack([300.0 * np.eye(2), np.zeros((2, 2))])
    K2 = make_human("lq_optimal", dt=DT).gain
    np.testing.assert_array_equal(GAME.S1, GAME.S2)  # coordination: one cost
    e0 = np.array([0.08, -0.05, 0.0, 0.0])
    N = 300  # 3 s: the loop settles in ~0.1 s
    tile = lambda a: np.repeat(np.asarray(a)[None], N, axis=0)  # noqa: E731
    zeros = np.zeros((N, 2))
    game = FiniteHorizonGame(tile(GAME.A), tile(GAME.B1), tile(GAME.B2), tile(GAME.S1),
                             np.zeros((N, 4)), tile(K1), tile(K2), zeros, zeros, e0)  # fmt: skip
    exact = games.discrete_exploitability(GAME, K1, K2, e0)
    assert min(exact) > 1e-3
    for agent, value in zip(("robot", "human"), exact, strict=True):
        gain = played_cost(game) - best_response(game, agent)[0]
        assert gain == pytest.approx(value, rel=1e-10)  # measured 5e-14 (1 s: 4e-9)
        # nothing exogenous: the causal response is the oracle, so the stationary value too
        causal = played_cost(game) - causal_response(game, agent)[0]
        assert causal == pytest.approx(value, rel=1e-10)


HOLD = Scenario(
    name="hold",
    via_points=((0.5, 0.0),),
    move_durations=(),
    rest_durations=(0.6,),
    duration=0.6,
    intervention=Intervention(target=(0.5, 0.0), start=0.0, move_time=0.3, release=0.6),
)
KHZ = {"scenario": HOLD, "control_dt": 1e-3}
OPTIONS = {"initial_offset": 0.05}


class ScheduledSpring:
    """A robot whose spring follows a schedule in the step count (a time-varying law with
    memory, ``batched = False``): ``K_k = 300 + 150 sin(2 pi k / 200)`` N/m."""

    batched = False

    def __init__(self, action_mode: str) -> None:
        self.action_mode, self.k = action_mode, 0

    def reset(self, *, seed=None) -> None:
        self.k = 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        K = 300.0 + 150.0 * math.sin(2 * math.pi * self.k / 200)
        self.k += 1
        if self.action_mode == "stiffness":
            return stiffness_to_action(np.full(2, K)), state
        get = ObservationLayout(2).get
        u = K * (get(observation, "x_d") - get(observation, "x"))
        return (u / MAX_ROBOT_FORCE).astype(np.float32), state


class Replay:
    """Plays a best response ``a_k = -gains[k] [e_k; 1]`` (force actions; the human's
    observation has ``x_h``, the robot's does not: there ``x_h = x_d``, the hold scenario)."""

    def __init__(self, gains, role: str) -> None:
        self.gains, self.role, self.k, self.action_mode = gains, role, 0, "force"

    def reset(self, *, seed=None) -> None:
        self.k = 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        get = ObservationLayout(2).get
        target = get(observation, "x_h" if self.role == "human" else "x_d")
        z = np.r_[get(observation, "x") - target, get(observation, "x_dot"), 1.0]
        a = -self.gains[self.k] @ z
        self.k += 1
        scale = MAX_HUMAN_FORCE if self.role == "human" else MAX_ROBOT_FORCE
        return (a / scale).astype(np.float32), state


# The human does not deviate against the force-mode schedule: a force-mode partner with memory is
# frozen as its recorded forces (played_laws, "recorded_force"), while the schedule's force
# reacts to x within the step; that approximation is not the env's answer.
@pytest.mark.parametrize(("mode", "deviators"), [("stiffness", ["human"]),
                                                   ("force", ["robot"])])  # fmt: skip
def test_time_varying_partner_best_response_played_in_the_env(mode, deviators):
    robot, human = ScheduledSpring(mode), make_human("lq_optimal", dt=1e-3)
    (cost, diverged, reset, steps), = _play_records(
        robot, human, env_kwargs=KHZ, episodes=[3], reset_options=OPTIONS
    )  # fmt: skip
    assert not diverged
    game, source = episode_game(robot, human, reset, steps, dt=1e-3, substeps=1)
    expected = "recorded_impedance" if mode == "stiffness" else "recorded_force"
    assert source == {"robot": expected, "human": "finite_difference"}
    # one physics step per control step: the sampled game is the env's, its cost the episode's
    assert played_cost(game) == pytest.approx(cost["robot"], rel=1e-9)
    # the intent is constant: what the plant model leaves unexplained is float32 rounding
    assert np.max(np.abs(game.d)) < 1e-5 * np.max(
        np.abs(np.diff([s["x_dot"] for s in steps], axis=0))
    )
    for agent in deviators:
        br_cost, gains = best_response(game, agent)
        assert br_cost < cost[agent] - 1e-3  # the schedule is far from a best response
        pair = (
            (Replay(gains, "robot"), human) if agent == "robot" else (robot, Replay(gains, "human"))
        )
        (played_br, diverged, _, _), = _play_records(
            *pair, env_kwargs=KHZ, episodes=[3], reset_options=OPTIONS
        )  # fmt: skip
        assert not diverged
        # the partner is frozen exactly (a schedule; a memoryless LQ law): the env agrees with
        # the recursion up to the finite differences and the actions' float32 rounding
        assert played_br[agent] == pytest.approx(br_cost, rel=1e-8)  # measured 4e-11
    out = finite_horizon_exploitability(robot, human, env_kwargs=KHZ, episodes=[3, 4],
                                        reset_options=OPTIONS)  # fmt: skip
    for agent in ("robot", "human"):
        est = out[agent]
        assert est.status == "ok" and len(est.samples) == 2 and est.low <= est.gain <= est.high
        assert est.details["cost_check"] == pytest.approx([1.0, 1.0], rel=1e-9)
    assert out["human"].samples[0] == pytest.approx(cost["human"] - best_response(game, "human")[0])
    causal = out["human"].details["causal_gain"]
    assert causal[0] == pytest.approx(cost["human"] - causal_response(game, "human")[0])
    assert all(c <= s + 1e-12 for c, s in zip(causal, out["human"].samples, strict=True))


def test_adaptive_and_learned_policies_get_a_number():
    """The pairs the stationary local estimate cannot fit (``unstable_fit``)."""
    env = {"scenario": "case2", "control_dt": 1e-3}
    for name in ("adaptive_optimal", "ppo"):
        robot, human = make_robot(name, dt=1e-3), make_human("lq_optimal", dt=1e-3)
        if name == "ppo":
            pytest.importorskip("stable_baselines3")
        out = finite_horizon_exploitability(robot, human, env_kwargs=env, episodes=[0])
        source = "recorded_impedance" if name == "adaptive_optimal" else "finite_difference"
        assert out["robot"].details["gain_source"] == {
            "robot": source,
            "human": "finite_difference",
        }
        for est in out.values():
            assert est.status == "ok" and 0.0 < est.gain < est.cost
            assert est.details["cost_check"] == pytest.approx([1.0], rel=1e-9)


def test_bad_input_is_refused():
    game = random_game(np.random.default_rng(0), 3)
    with pytest.raises(ValueError, match="agent must be one of"):
        best_response(game, "both")
    with pytest.raises(ValueError, match="agent must be one of"):
        causal_response(game, "both")
    with pytest.raises(ValueError, match=r"gains must have shape \(N, m, n \+ 1\) = \(3, 2, 5\)"):
        simulated_cost(game, "robot", np.zeros((3, 2, 4)))
    with pytest.raises(ValueError, match="e must have N \\+ 1 = 4 rows"):
        e, a = np.zeros((3, 4)), np.zeros((3, 2))  # N = 3 steps need N + 1 = 4 states
        FiniteHorizonGame.from_played(game.Phi, game.G1, game.G2, game.S, e, a, a, game.L1, game.L2)
    with pytest.raises(ValueError, match=r"env_kwargs\['game'\] must be 'coordination'"):
        general = {**KHZ, "game": "general_sum"}
        finite_horizon_exploitability(make_robot("stiff"), make_human("passive"),
                                      env_kwargs=general, episodes=[0])  # fmt: skip
    with pytest.raises(TypeError, match="robot cannot be frozen"):
        finite_horizon_exploitability(object(), make_human("passive"), env_kwargs=KHZ, episodes=[0])


def test_recorded_cost_and_an_expansive_played_loop():
    """The recorded cost is the played cost on a stable game; where the played laws' loop is
    expansive over a long horizon the recursion's played cost is lost, the recorded one and the
    best response's recursion are not."""
    from hri_games.agents.finite_horizon import exploitability

    rng = np.random.default_rng(5)
    game = random_game(rng, 4)
    e, a1, a2 = [game.e0], [], []
    for k in range(4):  # the laws played forward: the record
        a1.append(-game.L1[k] @ e[-1] + game.ff1[k])
        a2.append(-game.L2[k] @ e[-1] + game.ff2[k])
        e.append(game.Phi[k] @ e[-1] + game.G1[k] @ a1[-1] + game.G2[k] @ a2[-1] + game.d[k])
    built = FiniteHorizonGame.from_played(game.Phi, game.G1, game.G2, game.S, np.array(e),
                                          np.array(a1), np.array(a2), game.L1, game.L2)  # fmt: skip
    assert recorded_cost(built) == pytest.approx(played_cost(game), rel=1e-10)
    np.testing.assert_allclose(built.d, game.d, rtol=1e-9, atol=1e-12)
    # a scalar-like expansive loop: e' = 1.05 e + a1 + a2 over 2000 steps, both laws 0 (the
    # record stays bounded by its own inputs: a1 = -1.05 e cancels the growth)
    N = 2000
    Phi = np.repeat((1.05 * np.eye(4))[None], N, axis=0)
    G = np.repeat(np.eye(4, 2)[None], N, axis=0)
    S = np.repeat(np.eye(8)[None], N, axis=0)
    e = np.zeros((N + 1, 4))
    e[0, :2] = 1.0
    a1 = np.zeros((N, 2))
    a1[0] = -1.05 * e[0, :2]
    zeros = np.zeros((N, 2, 4))
    built = FiniteHorizonGame.from_played(Phi, G, G, S, e, a1, np.zeros((N, 2)), zeros, zeros)
    assert recorded_cost(built) == pytest.approx(2.0 + 2 * 1.05**2)
    assert abs(played_cost(built) - recorded_cost(built)) > 1.0  # the recursion's cancellation
    for status, gain in exploitability(built).values():
        assert status == "ok" and 0.0 <= gain <= recorded_cost(built)


def receding_by_brute_force(game, agent):
    """The CE deviator of finite_horizon's docstring the slow way, O(N^2): at every step k, the
    whole backward recursion (best_response) on the remaining steps with the forecast exogenous
    terms (the present d_k, then 0; the partner's ff_k held), the plan's first action played in
    the true game. Returns the open-loop inputs it played."""
    N, n, _ = game.sizes
    e, inputs = game.e0.copy(), []
    for k in range(N):
        d = np.zeros((N - k, n))
        d[0] = game.d[k]
        ff1, ff2 = game.ff1[k:], game.ff2[k:]
        if agent == "robot":  # the partner's feed-forward held at its present value
            ff2 = np.repeat(game.ff2[k][None], N - k, axis=0)
        else:
            ff1 = np.repeat(game.ff1[k][None], N - k, axis=0)
        tail = FiniteHorizonGame(game.Phi[k:], game.G1[k:], game.G2[k:], game.S[k:], d,
                                 game.L1[k:], game.L2[k:], ff1, ff2, e)  # fmt: skip
        a = -best_response(tail, agent)[1][0] @ np.r_[e, 1.0]
        inputs.append(a)
        a1 = a if agent == "robot" else -game.L1[k] @ e + game.ff1[k]
        a2 = a if agent == "human" else -game.L2[k] @ e + game.ff2[k]
        e = game.Phi[k] @ e + game.G1[k] @ a1 + game.G2[k] @ a2 + game.d[k]
    return np.array(inputs)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_causal_response_is_the_receding_plan_re_solved_at_every_step(seed):
    game = random_game(np.random.default_rng(seed), 7)
    for agent, me in (("robot", 1), ("human", 2)):
        inputs = receding_by_brute_force(game, agent)
        reference = simulate(game, me, inputs)  # the test's own forward evaluation
        cost, gains = causal_response(game, agent)
        assert cost == pytest.approx(reference, rel=1e-10)  # measured 4e-16
        # its law, played in closed loop, is the brute force's inputs
        e, played = game.e0.copy(), []
        for k in range(7):
            played.append(-gains[k] @ np.r_[e, 1.0])
            a1 = played[-1] if me == 1 else -game.L1[k] @ e + game.ff1[k]
            a2 = played[-1] if me == 2 else -game.L2[k] @ e + game.ff2[k]
            e = game.Phi[k] @ e + game.G1[k] @ a1 + game.G2[k] @ a2 + game.d[k]
        np.testing.assert_allclose(played, inputs, rtol=1e-10, atol=1e-10 * np.abs(inputs).max())
        assert simulated_cost(game, agent, gains) == cost


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_causal_response_is_the_oracle_when_nothing_exogenous_moves(seed):
    from dataclasses import replace

    rng = np.random.default_rng(seed)
    game = random_game(rng, 8)
    # d = 0 and the partner's feed-forward constant: the forecast is the truth (the deviator's
    # own ff, which it replaces, may move)
    still = replace(game, d=np.zeros_like(game.d), ff1=np.repeat(game.ff1[:1], 8, axis=0),
                    ff2=np.repeat(game.ff2[:1], 8, axis=0))  # fmt: skip
    for agent in ("robot", "human"):
        oracle, oracle_gains = best_response(still, agent)
        causal, causal_gains = causal_response(still, agent)
        assert causal == pytest.approx(oracle, rel=1e-10)
        np.testing.assert_allclose(causal_gains, oracle_gains, rtol=1e-8, atol=1e-10)
        # with the intent moving, the oracle does better (random d: strictly)
        assert best_response(game, agent)[0] < causal_response(game, agent)[0]


@pytest.mark.parametrize("seed", range(8))
def test_causal_gain_never_exceeds_the_oracle_gain(seed):
    rng = np.random.default_rng(100 + seed)
    game = random_game(rng, int(rng.integers(2, 12)))
    own = played_cost(game)
    for agent in ("robot", "human"):
        oracle, causal = best_response(game, agent)[0], causal_response(game, agent)[0]
        assert causal >= oracle - 1e-9 * own  # the oracle minimises over every response
    e, a1, a2 = [game.e0], [], []
    for k in range(game.sizes[0]):  # the laws played forward: a record for bracket
        a1.append(-game.L1[k] @ e[-1] + game.ff1[k])
        a2.append(-game.L2[k] @ e[-1] + game.ff2[k])
        e.append(game.Phi[k] @ e[-1] + game.G1[k] @ a1[-1] + game.G2[k] @ a2[-1] + game.d[k])
    built = FiniteHorizonGame.from_played(game.Phi, game.G1, game.G2, game.S, np.array(e),
                                          np.array(a1), np.array(a2), game.L1, game.L2)  # fmt: skip
    for agent, b in bracket(built).items():
        assert b.status == "ok"
        assert 0.0 <= b.causal <= b.oracle
        assert b.causal == max(0.0, b.causal_raw)
        assert b.causal_raw == pytest.approx(own - causal_response(built, agent)[0], rel=1e-9)


ONE_MOVE = Scenario(  # case 1's first move, shortened: x_h = x_d moves, nothing else
    name="one_move",
    via_points=((0.40, -0.20), (0.50, 0.0)),
    move_durations=(1.5,),
    rest_durations=(0.2, 0.3),
    duration=2.0,
)


@pytest.mark.parametrize(("scenario", "dt"), [(ONE_MOVE, 1e-3), ("case2", 1e-2)])
def test_lq_nash_pair_bracket_where_the_intent_moves(scenario, dt):
    """The LQ-Nash robot and the LQ human are a Nash pair of the stationary game (constant
    common target). Where only the intent's motion is exogenous (``x_h = x_d`` moving), the
    oracle's gain is its anticipation and the causal gain is small. In case 2 the human's
    intent leaves the robot's ``x_d``: the robot's law ``-K [x - x_d; x']`` then holds a
    feed-forward ``K_p (x_d - x_h)`` against the (common, the human's) cost, a causal loss:
    the causal gain is near the oracle's, and the explicit causal deviation "the played
    feedback without that feed-forward" gains nearly as much."""
    robot, human = make_robot("lq_nash", dt=dt), make_human("lq_optimal", dt=dt)
    env = {"scenario": scenario, "control_dt": dt}
    ((_, diverged, reset, steps),) = _play_records(robot, human, env_kwargs=env, episodes=[0],
                                                  reset_options=None)  # fmt: skip
    assert not diverged
    game, _ = episode_game(robot, human, reset, steps, dt=dt, substeps=1)
    own = recorded_cost(game)
    out = bracket(game)
    if scenario is ONE_MOVE:
        assert np.max(np.abs(game.ff1)) < 1e-4  # x_d = x_h: no feed-forward to speak of
        for b in out.values():
            assert b.status == "ok" and b.oracle > 0.3 * own  # measured 0.52 of the cost
            # The residual: the present step's intent motion, which the CE deviator feeds
            # forward and the stationary laws (designed for a constant target) do not, plus
            # the horizon's end; measured 0.07 of the oracle gain at 1 kHz (0.23 at 10 ms,
            # where one step carries 10 times more of the move).
            assert 0.0 <= b.causal < 0.1 * b.oracle
        # the CE law played in the env (a time-varying affine law on [x - x_d; x'; 1], x_d = x_h
        # here) against the LQ human (linear: the sampled game is the env's) costs what the
        # forward evaluation in the game says
        cost, gains = causal_response(game, "robot")
        ((played, diverged, _, _),) = _play_records(Replay(gains, "robot"), human, env_kwargs=env,
                                                    episodes=[0], reset_options=None)  # fmt: skip
        assert not diverged
        assert played["robot"] == pytest.approx(cost, rel=1e-8)  # measured 3e-9 (float32 actions)
    else:
        N, _, m = game.sizes
        no_feedforward = np.concatenate([game.L1, np.zeros((N, m, 1))], axis=2)
        dropped = own - simulated_cost(game, "robot", no_feedforward)
        assert dropped > 0.9 * out["robot"].oracle  # measured 3.24 s of 3.36
        assert out["robot"].causal >= 0.95 * dropped  # measured 3.26 s
        for b in out.values():
            assert b.status == "ok" and 0.9 * b.oracle <= b.causal <= b.oracle  # measured 0.97
