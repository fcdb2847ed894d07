"""FixedImpedance and HandGuiding in closed loop with the exact plant, against closed forms.

The plant is model (1) with the paper's ``M_d = 3e-3 kg``, ``C_d = 10 N s/m``, integrated exactly
with :func:`hri_games.model.zoh_discretize`. Stiffness-mode actions are rendered inside the step
(the spring is part of the continuous dynamics), as the env's backends do; force-mode actions are
held over the step (zero-order hold).
"""

from __future__ import annotations

import numpy as np
import pytest

from hri_games.agents import make_robot
from hri_games.agents.impedance import FixedImpedance, HandGuiding
from hri_games.envs import coassembly_v1
from hri_games.interface import MAX_HUMAN_FORCE, MAX_ROBOT_FORCE, STIFFNESS_RANGE
from hri_games.model import ImpedanceModel, zoh_discretize
from hri_games.scenarios import Scenario

MODEL = ImpedanceModel.paper()
M, C = 3e-3, 10.0  # kg, N s/m per axis (the paper's model)


def _decode_stiffness(action) -> np.ndarray:
    lo, hi = STIFFNESS_RANGE
    return lo + (np.clip(action, -1.0, 1.0) + 1.0) / 2.0 * (hi - lo)


def _step_matrices(stiffness, dt):
    """Exact step of ``M x'' + C x' + K x = K x_d + w`` for the input ``[x_d; w]``."""
    A, B = MODEL.state_space()
    m = MODEL.m
    Minv = np.linalg.inv(MODEL.M)
    A = A.copy()
    A[m:, :m] = -Minv * stiffness
    Bw = np.zeros((2 * m, 2 * m))
    Bw[m:, :m] = Minv * stiffness
    Bw[m:, m:] = Minv
    del B
    return zoh_discretize(A, Bw, dt)


def simulate(agent, *, x_d, force, duration, dt, x0=(0.0, 0.0)):
    """Closed loop of a robot agent; ``force(t)`` (N, or a constant) is the external force.

    Returns time-major ``x`` (T+1, m), ``v`` (T+1, m), robot force ``u`` (T, m) and the agent's
    ``stiffness`` after each step (T, m).
    """
    m = MODEL.m
    x, v = np.array(x0, dtype=float), np.zeros(m)
    x_d = np.asarray(x_d, dtype=float)
    zero_stiffness = _step_matrices(np.zeros(m), dt)
    cache: dict[bytes, tuple] = {}
    xs, vs, us, ks = [x], [v], [], []
    for k in range(round(duration / dt)):
        f = np.asarray(force(k * dt) if callable(force) else force, dtype=float)
        obs = np.concatenate([x, v, x_d, np.zeros(m), f])
        action = np.asarray(agent.predict(obs)[0], dtype=float)
        if agent.action_mode == "stiffness":
            K = _decode_stiffness(action)
            if K.tobytes() not in cache:
                cache[K.tobytes()] = _step_matrices(K, dt)
            Ad, Bd = cache[K.tobytes()]
            z = Ad @ np.r_[x, v] + Bd @ np.r_[x_d, f]
            u = K * (x_d - x)  # at the start of the step (informative only)
        else:
            Ad, Bd = zero_stiffness
            u = MAX_ROBOT_FORCE * np.clip(action, -1.0, 1.0)
            z = Ad @ np.r_[x, v] + Bd @ np.r_[np.zeros(m), u + f]
        x, v = z[:m], z[m:]
        xs.append(x)
        vs.append(v)
        us.append(u)
        ks.append(np.asarray(agent.stiffness, dtype=float))
    return np.array(xs), np.array(vs), np.array(us), np.array(ks)


def analytic_step(t, stiffness, damping, target):
    """Closed form of ``M x'' + D x' + K (x - x_d) = 0``, ``x(0) = x'(0) = 0`` (overdamped)."""
    root = np.sqrt(damping**2 - 4.0 * M * stiffness)
    r1, r2 = (-damping + root) / (2 * M), (-damping - root) / (2 * M)
    a1, a2 = -target * r2 / (r2 - r1), target * r1 / (r2 - r1)
    return target + a1 * np.exp(r1 * t) + a2 * np.exp(r2 * t)


# --- FixedImpedance ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("action_mode", "damping"), [("stiffness", 0.0), ("force", 0.0), ("force", 5.0)]
)
def test_equilibrium_deflection_is_force_over_stiffness(action_mode, damping):
    stiffness = np.array([300.0, 150.0])
    f = np.array([3.0, -2.0])
    x_d = np.array([0.4, 0.1])
    agent = FixedImpedance(stiffness=stiffness, damping=damping, action_mode=action_mode)
    # Slowest pole K/(C_d + D) >= 10 rad/s: 3 s leaves e^-30 of the transient.
    x, v, _, _ = simulate(agent, x_d=x_d, force=f, duration=3.0, dt=1e-3, x0=x_d)
    np.testing.assert_allclose(x[-1] - x_d, f / stiffness, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(v[-1], 0.0, atol=1e-7)  # float32 actions: u to ~1e-5 N


def test_force_mode_saturates_at_max_robot_force():
    # 150 N against a 300 N/m spring needs 150 N of the robot: it saturates at 100 N, and the
    # end-effector drifts at the terminal velocity (f - MAX_ROBOT_FORCE) / C_d of model (1).
    agent = FixedImpedance(stiffness=300.0, action_mode="force")
    f = np.array([150.0, 0.0])
    _, v, u, _ = simulate(agent, x_d=[0.0, 0.0], force=f, duration=0.3, dt=1e-3)
    np.testing.assert_allclose(u[-1], [-MAX_ROBOT_FORCE, 0.0], atol=1e-4)
    np.testing.assert_allclose(v[-1], [(150.0 - MAX_ROBOT_FORCE) / C, 0.0], rtol=1e-6, atol=1e-9)


def test_stiffness_mode_step_response_matches_second_order_solution():
    stiffness = np.array([300.0, 50.0])
    target = np.array([0.1, -0.05])
    agent = FixedImpedance(stiffness=stiffness)
    x, _, _, _ = simulate(agent, x_d=target, force=[0.0, 0.0], duration=0.5, dt=1e-3)
    t = np.arange(x.shape[0])[:, None] * 1e-3
    # Exact up to the float32 action (K rounded to ~1e-7 relative).
    np.testing.assert_allclose(x, analytic_step(t, stiffness, C, target), atol=1e-7)


@pytest.mark.parametrize("damping", [0.0, 5.0])
def test_force_mode_step_response_converges_to_second_order_solution(damping):
    # The spring fed back at the sample rate only: first-order accurate in dt (sampled data).
    stiffness = np.array([300.0, 50.0])
    target = np.array([0.1, -0.05])
    errors = []
    for dt in (1e-3, 1e-4):
        agent = FixedImpedance(stiffness=stiffness, damping=damping, action_mode="force", dt=dt)
        x, _, _, _ = simulate(agent, x_d=target, force=[0.0, 0.0], duration=0.5, dt=dt)
        t = np.arange(x.shape[0])[:, None] * dt
        errors.append(np.max(np.abs(x - analytic_step(t, stiffness, C + damping, target))))
    assert errors[0] < 0.01 * np.max(np.abs(target))
    assert 5.0 < errors[0] / errors[1] < 20.0


def test_presets_match_their_documented_stiffness():
    assert np.array_equal(make_robot("stiff").stiffness, [300.0, 300.0])  # the paper's comparison
    assert np.array_equal(make_robot("compliant").stiffness, [50.0, 50.0])
    assert make_robot("stiff", action_mode="force").action_mode == "force"
    with pytest.raises(TypeError, match="stiffness"):
        make_robot("stiff", stiffness=10.0)


def test_fixed_impedance_rejects_bad_parameters():
    with pytest.raises(ValueError, match="damping"):
        FixedImpedance(damping=5.0, action_mode="stiffness")
    with pytest.raises(ValueError, match="stiffness"):
        FixedImpedance(stiffness=5000.0)  # outside STIFFNESS_RANGE
    with pytest.raises(ValueError, match="stiffness"):
        FixedImpedance(stiffness=-1.0, action_mode="force")
    with pytest.raises(ValueError, match="stiffness"):
        FixedImpedance(stiffness=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="action_mode"):
        FixedImpedance(action_mode="impedance")
    with pytest.raises(ValueError, match="dt"):
        FixedImpedance(dt=0.0)
    assert FixedImpedance(stiffness=5000.0, action_mode="force").stiffness[0] == 5000.0


def test_fixed_impedance_batched_predict_equals_rows():
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(5, 10)).astype(np.float32)
    agent = FixedImpedance(stiffness=[200.0, 80.0], damping=3.0, action_mode="force")
    batch, _ = agent.predict(obs)
    rows = np.stack([agent.predict(o)[0] for o in obs])
    assert batch.shape == (5, 2) and batch.dtype == np.float32
    np.testing.assert_array_equal(batch, rows)


# --- HandGuiding ------------------------------------------------------------------------------


def _drive(agent, forces):
    """Feed per-step X forces (N) with Y at 0; return the stiffness after each step (T, 2)."""
    out = []
    for fx in forces:
        obs = np.zeros(10)
        obs[8] = fx
        agent.predict(obs)
        out.append(agent.stiffness)
    return np.array(out)


def _hand_guiding(**kwargs):
    params = {
        "stiffness": 300.0,
        "compliant_stiffness": 50.0,
        "engage_force": 5.0,
        "release_force": 2.0,
        "dwell_time": 0.05,
        "recovery_rate": 1000.0,
        "dt": 0.01,
    }
    return HandGuiding(**(params | kwargs))


def test_hand_guiding_drops_holds_and_recovers():
    agent = _hand_guiding()
    dt, rate = 0.01, 1000.0
    forces = np.r_[np.zeros(5), [4.9, 5.0], np.full(10, 3.0), np.full(40, 0.5)]
    K = _drive(agent, forces)
    kx, ky = K[:, 0], K[:, 1]
    assert np.all(kx[:6] == 300.0)  # below the high threshold: no change
    assert kx[6] == 50.0  # drops on the sample the force reaches 5 N
    assert np.all(kx[7:17] == 50.0)  # 3 N is above the low threshold: hysteresis holds it
    # Quiet from sample 17; dwell 0.05 s: released on the 5th quiet sample, then the rise.
    assert np.all(kx[17:21] == 50.0)
    recovery = kx[21:]
    expected = np.minimum(50.0 + rate * dt * np.arange(1, recovery.size + 1), 300.0)
    np.testing.assert_allclose(recovery, expected, rtol=0, atol=1e-9)
    assert kx[-1] == 300.0
    assert np.all(np.diff(recovery) <= rate * dt + 1e-9)  # the rate limit
    assert np.all((K >= 50.0) & (K <= 300.0))
    assert np.all(ky == 300.0)  # per axis: no force on Y, no change on Y


def test_hand_guiding_hysteresis_from_rest_and_repush():
    agent = _hand_guiding()
    # Between the thresholds from rest: never engages.
    assert np.all(_drive(agent, np.full(20, 4.0))[:, 0] == 300.0)
    # A push during the recovery drops the stiffness again at once.
    K = _drive(agent, np.r_[np.full(3, -8.0), np.zeros(8), [-6.0]])[:, 0]
    assert K[0] == 50.0 and K[-2] > 50.0 and K[-1] == 50.0


def test_hand_guiding_reset_and_episode_start():
    agent = _hand_guiding()
    _drive(agent, [10.0])
    assert agent.stiffness[0] == 50.0
    agent.reset(seed=None)
    assert np.array_equal(agent.stiffness, [300.0, 300.0])
    _drive(agent, [10.0])
    obs = np.zeros(10)
    agent.predict(obs, episode_start=np.array([True]))  # SB3's evaluate_policy flags new episodes
    assert np.array_equal(agent.stiffness, [300.0, 300.0])


def test_hand_guiding_closed_loop_deflection():
    # A 10 N push: compliant deflection f / K_c = 0.1 m, three times the fixed 300 N/m one (the
    # paper's point: less force for the same displacement). Then release: back to x_d.
    agent = HandGuiding(compliant_stiffness=100.0, dt=1e-3, dwell_time=0.1, recovery_rate=2000.0)

    def push(t):
        return np.array([10.0, 0.0]) if t < 2.0 else np.zeros(2)

    # Compliant pole K_c / C_d = 10 rad/s: 2 s leaves e^-20 of the transient; after the release
    # (0.1 s dwell, 0.1 s rise) the 300 N/m pole (30 rad/s) has 0.8 s.
    x, _, _, K = simulate(agent, x_d=[0.5, 0.0], force=push, duration=3.0, dt=1e-3, x0=[0.5, 0.0])
    np.testing.assert_allclose(x[2000, 0] - 0.5, 10.0 / 100.0, rtol=1e-6)  # settled compliant
    assert K[1999, 0] == 100.0 and K[-1, 0] == 300.0
    assert abs(x[-1, 0] - 0.5) < 1e-6 and abs(x[-1, 1]) < 1e-12


def test_hand_guiding_rejects_bad_parameters_and_batches():
    with pytest.raises(ValueError, match="release_force"):
        HandGuiding(engage_force=2.0, release_force=3.0)
    with pytest.raises(ValueError, match="compliant_stiffness"):
        HandGuiding(stiffness=100.0, compliant_stiffness=200.0)
    with pytest.raises(ValueError, match="recovery_rate"):
        HandGuiding(recovery_rate=0.0)
    with pytest.raises(ValueError, match="dwell_time"):
        HandGuiding(dwell_time=-1.0)
    with pytest.raises(ValueError, match="damping"):
        HandGuiding(damping=1.0)
    with pytest.raises(ValueError, match="one env at a time"):
        HandGuiding().predict(np.zeros((2, 10)))


# --- through the CoAssembly env ---------------------------------------------------------------


@pytest.mark.parametrize("action_mode", ["stiffness", "force"])
def test_env_equilibrium_deflection_is_force_over_stiffness(action_mode):
    # The same closed form through the ParallelEnv (point backend, 100 Hz control): a constant
    # target and a constant human force.
    point = (0.4, 0.1)
    rest = Scenario("rest", via_points=(point,), move_durations=(), rest_durations=(3.0,),
                    duration=3.0)  # fmt: skip
    agent = FixedImpedance(stiffness=[300.0, 150.0], action_mode=action_mode, dt=0.01)
    env = coassembly_v1.parallel_env(
        scenario=rest, robot_action=action_mode, human_action="force", control_dt=0.01
    )
    f = np.array([3.0, -2.0])
    obs, _ = env.reset(seed=0)
    while env.agents:
        actions = {"robot": agent.predict(obs["robot"])[0], "human": f / MAX_HUMAN_FORCE}
        obs, _, terminations, _, infos = env.step(actions)
    env.close()
    assert not terminations["robot"]
    info = infos["robot"]
    np.testing.assert_allclose(info["x"] - info["x_d"], f / agent.stiffness, rtol=1e-5)
    expected = agent.stiffness if action_mode == "stiffness" else 0.0
    np.testing.assert_allclose(info["robot_stiffness"], expected, rtol=1e-6)
