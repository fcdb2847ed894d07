"""The adaptive optimal controller (Li et al., IROS 2015, III-B and IV) against the paper.

Three kinds of checks:

- one step of the law against an independent numpy transcription of eqs (19)-(22), (31) in
  matrix form (gradient matrices, ``numpy.linalg.pinv``, the augmented ``Q`` of (7));
- closed loop with model (1) stepped exactly (a per-axis closed-form ZOH, itself checked against
  :func:`hri_games.model.zoh_discretize`), the stiffness rendered inside the physics step as the
  point backend does and the human a spring-damper on its minimum-jerk intent (case 2): the
  claims of Figs. 2 and 3, the fragility of docs/paper_notes.md and the robust variant's map;
- the same case-2 claims through the env (point backend, ``make_human("corrective")``) and a
  kuka smoke run.

Open-loop replay is not used: the literal law's fast loop needs the plant's damping
(docs/paper_notes.md).
"""

from __future__ import annotations

import dataclasses
import math
from functools import cache

import numpy as np
import pytest

from hri_games.agents import make_human, make_robot
from hri_games.agents.adaptive import AdaptiveOptimalController
from hri_games.agents.adaptive_law import (
    AdaptiveConfig,
    fast_loop_jacobian,
    literal_fast_eigenvalue,
)
from hri_games.cost import QuadraticCost, reduced_regressor
from hri_games.envs import SAFETY_OK, coassembly_v1
from hri_games.interface import (
    HUMAN_DAMPING_TIME,
    HUMAN_OFFSET_SCALE,
    STIFFNESS_RANGE,
    stiffness_to_action,
)
from hri_games.model import zoh_discretize
from hri_games.scenarios import CASE2, Intervention, get_scenario
from hri_games.trajectory import minimum_jerk

DT, MASS, DAMPING = 1e-3, 3e-3, 10.0
P1, P2 = np.array([0.5, 0.0]), np.array([0.4, 0.2])
THETA0 = np.array([100.0, 100.0, 1.0, 1.0, 1e-5, 1e-5, 3e-4, 3e-4])
RELEASE = CASE2.intervention.release


# -- an independent transcription of the paper, matrix form -------------------------------------
def paper_step(obs, W, theta, *, form="second", coupling="summed", k=10.0, eta=100.0):
    """One Euler step of (21), (31) with (19), (20)/(42), (22); returns (W, theta, u, f_hat)."""
    alpha, beta, m = 1e-3, 1e-5, 2
    x, v, xd, vd, f = np.split(np.asarray(obs, dtype=float), 5)
    z = np.concatenate([x, v, xd])
    mu = np.concatenate([xd, v + k * (xd - x), xd])  # Section IV-A centres
    S = np.exp(-(z - mu) @ (z - mu) / eta**2) * np.ones(len(W))
    grad_S = (
        -2.0 / eta**2 * S[:, None] * (z - mu)[None, :]
    )  # frozen centres (docs/paper_notes.md, item 2)
    Minv = np.eye(m) / MASS
    B = np.vstack([np.zeros((m, m)), Minv, np.zeros((m, m))])  # B1 = B2 of (3)
    cost = QuadraticCost.from_theta(theta)
    u = 0.5 * np.linalg.solve(cost.R1, B.T @ grad_S.T @ W)  # (20), the sign of (42)
    f_hat = 0.5 * np.linalg.solve(cost.R2, B.T @ grad_S.T @ W)  # (22), same convention
    z_dot = np.concatenate([v, Minv @ (u + f - DAMPING * v), vd])
    sigma = grad_S @ z_dot
    c_hat = z @ cost.augmented_Q() @ z + u @ cost.R1 @ u + f @ cost.R2 @ f  # (19), (7)
    W_dot = -alpha * sigma * (W @ sigma + c_hat)  # (21)
    vec = np.linalg.pinv(B) @ z_dot if form == "second" else np.linalg.pinv(grad_S @ B) @ sigma
    terms = (cost.R2 @ (f_hat - f)) * vec
    scalar = np.full(4 * m, terms.sum()) if coupling == "summed" else np.tile(terms, 4)
    Y = reduced_regressor(x - xd, v, u, f)
    theta_dot = -beta * theta - 2.0 * alpha * Y * scalar  # (31)
    return W + DT * W_dot, theta + DT * theta_dot, u, f_hat


OBS = [0.507, -0.195, 0.03, -0.02, 0.5, -0.2, 0.02, 0.01, 3.0, -1.2]


@pytest.mark.parametrize(
    ("options", "form", "coupling"),
    [
        ({}, "second", "summed"),
        ({"theta_update": "grad_pinv"}, "first", "summed"),
        ({"coupling": "per_axis"}, "second", "per_axis"),
        ({"theta_update": "grad_pinv", "coupling": "per_axis"}, "first", "per_axis"),
    ],
)
def test_one_step_equals_the_paper_in_matrix_form(options, form, coupling):
    robot = AdaptiveOptimalController(**options)
    W0 = robot.critic_weights
    robot.predict(np.array(OBS))
    W, theta, u, f_hat = paper_step(OBS, W0, THETA0, form=form, coupling=coupling)
    np.testing.assert_allclose(robot.commanded_force, u, rtol=1e-12)
    np.testing.assert_allclose(robot._law.force_hat, f_hat, rtol=1e-12)
    np.testing.assert_allclose(robot.critic_weights, W, rtol=1e-12)
    np.testing.assert_allclose(robot.estimated_theta, theta, rtol=1e-12, atol=1e-22)


def test_first_form_at_zero_error_uses_the_zero_pseudo_inverse():
    obs = [0.5, -0.2, 0.03, -0.02, 0.5, -0.2, 0.0, 0.0, 2.0, 1.0]
    robot = AdaptiveOptimalController(theta_update="grad_pinv")
    robot.predict(np.array(obs))
    _, theta, _, _ = paper_step(obs, np.full(10, 9e-4), THETA0, form="first")
    np.testing.assert_allclose(robot.estimated_theta, theta, rtol=1e-12)


def test_initial_stiffness_is_300_per_axis_closed_form():
    K = 10.0 / 100.0**2 * (10 * 9e-4) / (1e-5 * MASS)  # k/eta^2 S'W / (R1 M_d), S = 1 at e = 0
    assert pytest.approx(300.0, rel=1e-12) == K
    robot = make_robot("adaptive_optimal")
    np.testing.assert_allclose(robot.stiffness, [K, K], rtol=1e-12)  # before the first step too
    action, _ = robot.predict(np.array([0.4, -0.2, 0, 0, 0.4, -0.2, 0, 0, 0, 0], np.float32))
    np.testing.assert_allclose(robot.stiffness, [K, K], rtol=1e-12)
    np.testing.assert_array_equal(action, stiffness_to_action([K, K]))
    force = make_robot("adaptive_optimal", action_mode="force")
    e = np.array([0.01, -0.02])  # u = K s(e) (x_d - x), s = exp(-(1 + k^2)|e|^2 / eta^2)
    action, _ = force.predict(np.concatenate([e, [0, 0], [0, 0], [0, 0], [0, 0]]))
    expected = -K * math.exp(-101.0 * (e @ e) / 1e4) * e
    np.testing.assert_allclose(force.commanded_force, expected, rtol=1e-12)
    np.testing.assert_allclose(action, expected / 100.0, rtol=1e-6)


def test_registry_variants_and_options():
    robust = make_robot("adaptive_robust", coupling="per_axis")
    assert robust.variant == "robust" and robust.config.driver == "force_error"
    assert robust.config.coupling == "per_axis" and robust.config.projection == "box"
    literal = make_robot("adaptive_optimal")
    assert literal.config == AdaptiveConfig() and literal.role == "robot"
    with pytest.raises(TypeError, match=r"unknown option.*colupling"):
        make_robot("adaptive_optimal", colupling="per_axis")
    for bad in ({"coupling": "both"}, {"box_ratio": 1.0}, {"alpha": -1.0}, {"nodes": 0}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            make_robot("adaptive_optimal", **bad)
    with pytest.raises(ValueError, match="action_mode"):
        make_robot("adaptive_optimal", action_mode="impedance")


def test_bad_observations_raise_naming_the_expected_shape():
    robot = make_robot("adaptive_optimal")
    with pytest.raises(ValueError, match=r"\(10,\) or \(N, 10\), got \(9,\)"):
        robot.predict(np.zeros(9))
    with pytest.raises(ValueError, match="one env at a time"):
        robot.predict(np.zeros((2, 10)))
    with pytest.raises(ValueError, match="non-finite"):
        robot.predict(np.full(10, np.nan))
    with pytest.raises(ValueError, match="tuple"):
        robot.predict((np.zeros(10), {}))
    action, _ = robot.predict(np.zeros((1, 10)))  # a batch of one is fine
    assert action.shape == (1, 2) and action.dtype == np.float32


# -- the fast loop: closed form of docs/paper_notes.md versus the linearised code
# --------------------------
@pytest.mark.parametrize("force", [5.0, 10.0, 20.0])
@pytest.mark.parametrize("human_damping", [0.0, 6.0])
def test_fast_eigenvalue_of_the_code_matches_the_closed_form(force, human_damping):
    J, point = fast_loop_jacobian(
        AdaptiveConfig(), error=force / 300.0, human_force=force, human_damping=human_damping
    )
    fast = max(np.linalg.eigvals(J), key=abs).real
    closed = literal_fast_eigenvalue(
        u=point["u"], f_tilde=point["f_tilde"], R1=1e-5, R2=3e-4, human_damping=human_damping
    )
    assert fast == pytest.approx(closed, rel=1e-2)
    assert (closed > 0) == (
        force == 20.0
    )  # positive from about 15 N (docs/paper_notes.md: "a dozen newtons")


def test_robust_variant_has_no_positive_eigenvalue():
    grid = [(e, f, d, r) for e in (-0.2, -0.02, 0.0, 0.05) for f in (-140.0, -10.0, 20.0, 140.0)
            for d in (0.0, 30.0) for r in (1e-6, 1e-5, 1e-4)]  # fmt: skip
    for e, f, d, r in grid:
        J, _ = fast_loop_jacobian(
            AdaptiveConfig.robust(), error=e, human_force=f, human_damping=d, R1=r
        )
        lam = np.linalg.eigvals(J)
        assert lam.real.max() <= 1e-6, (e, f, d, r, lam)
        fast = -(DAMPING + d) / MASS  # the plant's own pole, no longer shifted by the law
        assert np.abs(lam - fast).min() < 1e-2 * abs(fast), (e, f, d, r, lam)


# -- closed loop: exact plant, env timing ---------------------------------------------------------
def axis_zoh(stiffness: float, damping: float):
    """Exact ZOH of ``M x'' + damping x' + stiffness x = r`` (overdamped), as floats:
    ``(a11, a12, a21, a22), (b1, b2)`` from the two real poles (spectral form of expm)."""
    a0, a1 = stiffness / MASS, damping / MASS
    lam2 = -(0.5 * a1 + math.sqrt(0.25 * a1 * a1 - a0))
    lam1 = a0 / lam2  # the slow pole without cancellation
    gap = lam1 - lam2
    e1, e2 = math.exp(lam1 * DT), math.exp(lam2 * DT)
    g1 = math.expm1(lam1 * DT) / lam1 if lam1 != 0.0 else DT
    g2 = math.expm1(lam2 * DT) / lam2
    Ad = ((e2 * lam1 - e1 * lam2) / gap, (e1 - e2) / gap, -a0 * (e1 - e2) / gap,
          (e1 * lam1 - e2 * lam2) / gap)  # fmt: skip
    return Ad, ((g1 - g2) / (gap * MASS), (g1 * lam1 - g2 * lam2) / (gap * MASS))


@pytest.mark.parametrize("stiffness", [0.0, 300.0, 4500.0])
@pytest.mark.parametrize("damping", [10.0, 40.0])
def test_closed_loop_plant_is_the_exact_discretisation(stiffness, damping):
    A = np.array([[0.0, 1.0], [-stiffness / MASS, -damping / MASS]])
    Ad, Bd = zoh_discretize(A, np.array([[0.0], [1.0 / MASS]]), DT)
    ad, bd = axis_zoh(stiffness, damping)
    ad = np.reshape(ad, (2, 2))
    np.testing.assert_allclose(ad, Ad, rtol=1e-12, atol=1e-14 * np.abs(Ad).max())
    np.testing.assert_allclose(bd, Bd[:, 0], rtol=1e-12, atol=1e-14 * np.abs(Bd).max())


class FixedSpring:
    """The paper's comparison: impedance control at a fixed 300 N/m."""

    action_mode, stiffness = "stiffness", np.array([300.0, 300.0])

    def reset(self):
        pass

    def predict(self, observation):
        return stiffness_to_action(self.stiffness), None


def scenario(offset=0.1, move_time=2.5):
    iv = CASE2.intervention
    return CASE2.with_changes(
        intervention=Intervention((P1[0] + offset, 0.0), iv.start, move_time, iv.release)
    )


def simulate(robot, sc, *, human_stiffness=300.0, noise_std=(0.0, 0.0), push=None, seed=0):
    """Closed loop at 1 kHz with the env's conventions (point backend, corrective human).

    The robot sees ``[x, x', x_d, x_d', f + noise]`` with ``f`` sensed at the start of the last
    physics step; its stiffness acts inside the step on ``x_d`` held over it. The human is the
    spring-damper ``K_h (p - x) - D_h x'`` on ``p = x_h + D_h/K_h x_h'`` while engaged, or, with
    ``push`` (N), a force-mode hand pushing along X with a smooth pulse (no arm damping).
    Stops like the env when the workspace is left. Returns time-major arrays.
    """
    t = np.arange(round(sc.duration / DT) + 1) * DT
    x_d, v_d, _ = sc.reference(t)
    x_h, v_h = sc.intent(t)
    point = (x_h + HUMAN_DAMPING_TIME * v_h).tolist()  # where the arm's spring pulls
    k_h = (human_stiffness * sc.engaged(t) * (push is None)).tolist()
    if push is not None:
        iv = sc.intervention
        up, down = minimum_jerk((t - iv.start) / 0.5)[0], minimum_jerk((iv.release - t) / 0.5)[0]
        push = (push * np.minimum(up, down)).tolist()
    noise = (np.random.default_rng(seed).standard_normal((len(t), 2)) * noise_std).tolist()
    xd, vd = x_d.tolist(), v_d.tolist()
    x, v, f = list(xd[0]), [0.0, 0.0], [0.0, 0.0]
    low, high = sc.workspace_low, sc.workspace_high
    lo, hi = STIFFNESS_RANGE
    rows = []
    robot.reset()
    for k in range(len(t) - 1):
        obs = x + v + xd[k] + vd[k] + [f[0] + noise[k][0], f[1] + noise[k][1]]
        action = robot.predict(np.array(obs, dtype=np.float32))[0].tolist()
        kh, dh = k_h[k], HUMAN_DAMPING_TIME * k_h[k]
        f = [0.0, 0.0]
        x0 = tuple(x)
        for j in range(2):
            K = lo + (min(max(action[j], -1.0), 1.0) + 1.0) * 0.5 * (hi - lo)
            p = x[j] + min(max(point[k][j] - x[j], -HUMAN_OFFSET_SCALE), HUMAN_OFFSET_SCALE)
            pushed = 0.0 if push is None or j else push[k]
            f[j] = kh * (p - x[j]) - dh * v[j] + pushed  # sensed at the step's start
            (a11, a12, a21, a22), (b1, b2) = axis_zoh(K + kh, DAMPING + dh)
            r = K * xd[k][j] + kh * p + pushed
            x[j], v[j] = a11 * x[j] + a12 * v[j] + b1 * r, a21 * x[j] + a22 * v[j] + b2 * r
        rows.append((x0, f, robot.stiffness))
        if any(not lo_ <= xj <= hi_ for xj, lo_, hi_ in zip(x, low, high, strict=True)):
            break
    out = {
        key: np.array(col)
        for key, col in zip(("x", "f", "stiffness"), zip(*rows, strict=True), strict=True)
    }
    out["t"], out["x_d"], out["x_end"] = t[: len(rows)], x_d[: len(rows)], np.array(x)
    return out


@cache
def run(robot_name, offset=0.1, move_time=2.5, human_stiffness=300.0, noise=(0.0, 0.0), push=None):
    """Cached closed-loop runs (the tests share them): ``robot_name`` or "fixed"."""
    robot = FixedSpring() if robot_name == "fixed" else make_robot(robot_name)
    sc = get_scenario("case1") if offset is None else scenario(offset, move_time)
    out = simulate(robot, sc, human_stiffness=human_stiffness, noise_std=noise, push=push)
    out["diverged"] = getattr(robot, "diverged", False)
    return out


def window(out, start, end=np.inf):
    return (out["t"] >= start) & (out["t"] < end)


@pytest.mark.parametrize("name", ["adaptive_optimal", "adaptive_robust"])
def test_case1_stiffness_stays_near_300_and_the_robot_tracks(name):
    out = run(name, offset=None)
    np.testing.assert_allclose(out["stiffness"], 300.0, rtol=0.01)  # Fig. 2(b), (d)
    assert np.abs(out["x"] - out["x_d"]).max() < 5e-3  # tracking lag C_d v / K <= 3.5 mm
    assert np.abs(out["x"][window(out, 5.5, 6.0)] - P1).max() < 5e-4  # rests at P1
    assert np.abs(out["x_end"] - P2).max() < 5e-4


def check_case2_claims(out, fixed, *, y_band):
    """Fig. 3: X softens below 100 N/m, Y stays near 300, no rise after release, P2 reached,
    and the human needs less force than against the fixed 300 N/m spring."""
    K, push, after = out["stiffness"], window(out, 2.0, RELEASE), window(out, RELEASE)
    assert K[push, 0].min() < 100.0
    assert np.all(np.abs(K[:, 1] - 300.0) <= y_band * 300.0)
    assert K[after, 0].max() <= 1.01 * K[after, 0][0]
    assert np.abs(out["x"] - out["x_d"])[window(out, 11.5)].max() < 2e-3  # resumed tracking
    assert np.abs(out["x_end"] - P2).max() < 1e-3
    assert np.abs(out["f"][:, 0]).max() < 0.8 * np.abs(fixed["f"][:, 0]).max()
    assert np.abs(out["f"]).sum() < 0.8 * np.abs(fixed["f"]).sum()


def test_case2_literal_under_the_papers_conditions():
    # corrective human (300 N/m), small force noise on Y only, as in Fig. 3(e)
    check_case2_claims(run("adaptive_optimal", noise=(0.0, 0.3)), run("fixed"), y_band=0.1)


def test_case2_robust_variant_keeps_the_claims_without_noise():
    # its human also leads along Y while moving (the intent path is diagonal): Y softens more
    check_case2_claims(run("adaptive_robust"), run("fixed"), y_band=0.25)


def test_literal_fragility_is_reproduced():
    # Without noise the X drop stops short of Fig. 3's 100 N/m (a sampled-data drift remains) ...
    assert 100.0 < run("adaptive_optimal")["stiffness"][:, 0].min() < 150.0
    # ... a stiff human without noise drives R1_hat through zero: stiffness leaves [0, 3000] ...
    stiff = run("adaptive_optimal", human_stiffness=1500.0)
    assert stiff["stiffness"].min() < 0.0 and np.abs(stiff["x_end"] - P2).max() > 0.05
    # ... strong noise collapses it (case 1: no human at all) and P2 is missed ...
    noisy = run("adaptive_optimal", offset=None, noise=(3.0, 3.0))
    assert noisy["stiffness"].min() < 10.0 and np.abs(noisy["x_end"] - P2).max() > 0.05
    # ... and a pure-force hand (D_h = 0) makes the fast eigenvalue of docs/paper_notes.md positive
    # between 12 and 16 N (u = -F against f_tilde = f_hat - F = -F (1 + 10/300) at 300 N/m): it
    # diverges.
    for force, stable in ((12.0, True), (16.0, False)):
        lam = literal_fast_eigenvalue(u=-force, f_tilde=-force * (1 + 10 / 300), R1=1e-5, R2=3e-4)
        assert (lam < 0.0) == stable
        assert (run("adaptive_optimal", push=force)["stiffness"].min() > 100.0) == stable


def test_robust_variant_stays_bounded_where_the_literal_law_fails():
    for kwargs in ({"human_stiffness": 1500.0}, {"offset": None, "noise": (3.0, 3.0)}):
        out = run("adaptive_robust", **kwargs)
        assert out["stiffness"].min() > 25.0 and out["stiffness"].max() < 350.0
        assert np.abs(out["x_end"] - P2).max() < 1e-3
    for force in (16.0, 140.0):  # leaves the workspace under the push, stays bounded till then
        K = run("adaptive_robust", push=force)["stiffness"]
        assert K.min() > 25.0 and K.max() < 350.0


@pytest.mark.parametrize("noise", [0.0, 3.0])
@pytest.mark.parametrize("human_stiffness", [100.0, 1500.0])
@pytest.mark.parametrize(("offset", "move_time"), [(0.1, 2.5), (0.25, 0.5)])
def test_robust_variant_map(noise, human_stiffness, offset, move_time):
    out = run("adaptive_robust", offset, move_time, human_stiffness, (noise, noise))
    fixed = run("fixed", offset, move_time, human_stiffness)
    K = out["stiffness"]
    assert not out["diverged"] and K.min() > 25.0 and K.max() < 310.0
    assert K[window(out, 2.0, RELEASE), 0].min() < 0.5 * 300.0  # softens when the human leads
    assert np.abs(out["x_end"] - P2).max() < 1e-3  # and resumes tracking after release
    assert np.abs(out["f"]).max() < np.abs(fixed["f"]).max()


def test_exact_determinism_reset_and_history():
    sc = scenario().with_changes(duration=3.0)
    first = simulate(make_robot("adaptive_optimal"), sc, noise_std=(0.3, 0.3), seed=7)
    robot = make_robot("adaptive_optimal", record_history=True)
    second = simulate(robot, sc, noise_std=(0.3, 0.3), seed=7)
    np.testing.assert_array_equal(first["stiffness"], second["stiffness"])
    history = robot.history
    np.testing.assert_array_equal(history["stiffness"], second["stiffness"])
    assert history["theta"].shape == (3000, 8) and history["t"][-1] == pytest.approx(3.0)
    robot.reset()
    assert robot.history["t"].shape == (0,)
    np.testing.assert_array_equal(robot.critic_weights, np.full(10, 9e-4))
    np.testing.assert_array_equal(robot.estimated_theta, THETA0)
    third = simulate(robot, sc, noise_std=(0.3, 0.3), seed=7)  # simulate() resets it again
    np.testing.assert_array_equal(third["stiffness"], first["stiffness"])


def test_episode_start_resets_and_estimated_cost():
    robot = make_robot("adaptive_optimal")
    robot.predict(np.array(OBS))
    assert not np.array_equal(robot.estimated_theta, THETA0)
    cost = robot.estimated_cost
    np.testing.assert_allclose(np.diag(cost.R1), robot.estimated_theta[4:6])
    robot.predict(np.array(OBS), episode_start=np.array([True]))
    _, theta, _, _ = paper_step(OBS, np.full(10, 9e-4), THETA0)
    np.testing.assert_allclose(robot.estimated_theta, theta, rtol=1e-12)


# -- through the env ------------------------------------------------------------------------------
def run_env(robot, *, backend="point", noise=0.0, duration=None, seed=3):
    env = coassembly_v1.parallel_env(backend=backend, scenario="case2", force_noise_std=noise)
    human = make_human("corrective", stiffness=300.0)
    obs, _ = env.reset(seed=seed)
    robot.reset()
    rows = []
    while env.agents and (duration is None or len(rows) * DT < duration):
        actions = {"robot": robot.predict(obs["robot"])[0], "human": human.predict(obs["human"])[0]}
        obs, _, _, _, infos = env.step(actions)
        info = infos["robot"]
        rows.append((info["t"], info["x"], info["x_d"], info["f"], robot.stiffness, info["safety"]))
    env.close()
    keys = ("t", "x", "x_d", "f", "stiffness", "safety")
    out = {key: np.array(col) for key, col in zip(keys, zip(*rows, strict=True), strict=True)}
    out["x_end"] = out["x"][-1]
    return out


@pytest.mark.slow
def test_case2_through_the_point_env():
    fixed = run_env(make_robot("fixed_impedance", stiffness=300.0))
    for name, y_band in (("adaptive_optimal", 0.2), ("adaptive_robust", 0.25)):
        out = run_env(make_robot(name), noise=0.3)  # the env's noise is on both axes
        assert set(out["safety"]) == {SAFETY_OK} and out["t"][-1] == pytest.approx(12.0)
        check_case2_claims(out, fixed, y_band=y_band)


@pytest.mark.kuka
def test_kuka_smoke_at_1khz():
    for name in ("adaptive_optimal", "adaptive_robust"):
        out = run_env(make_robot(name), backend="kuka", duration=0.5)
        assert len(out["t"]) == 500 and np.all(np.isfinite(out["stiffness"]))
        assert np.all(np.isfinite(out["x"])) and set(out["safety"]) == {SAFETY_OK}
    assert out["stiffness"].min() > 250.0 and out["stiffness"].max() <= 300.0 * 1.001


@pytest.mark.parametrize(
    ("old", "new", "value"),
    [
        ("parametrisation", "parametrization", "log"),
        ("critic_normalisation", "critic_normalization", "vamvoudakis"),
    ],
)
def test_british_option_names_are_deprecated_aliases(old, new, value):
    with pytest.warns(DeprecationWarning, match=f"'{old}' is deprecated: use '{new}'"):
        robot = make_robot("adaptive_optimal", **{old: value})
    assert getattr(robot.config, new) == value
    with pytest.warns(DeprecationWarning, match=f"'{old}' is deprecated"):
        assert getattr(robot.config, old) == value
    with pytest.warns(DeprecationWarning):
        assert getattr(AdaptiveConfig.robust(**{old: value}), new) == value
    # the constructor takes the old keyword too, warns at the caller's line, refuses both
    with pytest.warns(DeprecationWarning, match=f"'{old}' is deprecated: use '{new}'") as caught:
        config = AdaptiveConfig(**{old: value})
    assert caught[0].filename == __file__
    assert config == AdaptiveConfig(**{new: value}) and getattr(config, new) == value
    assert dataclasses.replace(AdaptiveConfig(), **{new: value}) == config
    with pytest.raises(TypeError, match=f"'{old}' and '{new}' name the same option"):
        AdaptiveConfig(**{old: value, new: value})
    with pytest.raises(TypeError, match="unexpected keyword argument 'parametrizashun'"):
        AdaptiveConfig(parametrizashun=value)
