"""The performance suite: named cases measured in one run, each checked against its own target.

Run ``python -m hri_games.benchmarks.perf`` (``--quick``: a smoke run of a few seconds, short
timings and smaller batches, figures indicative only; ``--only`` selects cases by substring,
``--list`` lists them; ``--strict`` exits 1 if a target is missed; ``--rounds R``: the whole
selection R times over, see below). Every figure is measured in the same run as its reference,
so machine load cancels out of the ratio as far as it can.

On a shared machine one round's ratio moves with the load of the moment (by up to 40 % on two
busy vCPUs). ``--rounds R`` measures every selected case and its reference R times, interleaved
(round after round, each ratio against the reference of its own round), and reports the medians
of the values and of the ratios, the range of the ratios, and in how many rounds the target was
met; the verdict is the median's.

A case is a :class:`Case`: a callable ``measure(quick) -> float`` in ``unit``, and optionally a
``reference`` (another case's name) and a ``target`` (``"<= 6"``, ``">= 100"``) that applies to
``value / reference`` (or to the value itself without a reference). The cases are the functions
below marked with the :func:`case` decorator, in :data:`CASES`.
Times are the best of a few repeats (the least disturbed by other processes).
"""

from __future__ import annotations

import argparse
import importlib.util
import itertools
import operator
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from hri_games._validation import check_count

__all__ = ["CASES", "Case", "case", "main", "register", "run"]


@dataclass(frozen=True)
class Case:
    """One measured figure (module docstring)."""

    name: str
    measure: Callable[[bool], float]
    unit: str
    reference: str | None = None
    target: str | None = None
    description: str = ""


CASES: dict[str, Case] = {}
_OPS = {"<=": operator.le, ">=": operator.ge, "<": operator.lt, ">": operator.gt}


def register(new: Case) -> Case:
    """Add a case (its reference must be registered first)."""
    if new.reference is not None and new.reference not in CASES:
        raise ValueError(f"case {new.name!r}: unknown reference {new.reference!r}")
    if new.target is not None:
        op, _, value = new.target.partition(" ")
        if op not in _OPS or not value:
            raise ValueError(f"case {new.name!r}: target must read like '<= 6', got {new.target!r}")
        float(value)
    CASES[new.name] = new
    return new


def case(name: str, unit: str, *, reference=None, target=None, description: str = ""):
    """Decorator form of :func:`register` for a ``measure(quick) -> float`` function."""

    def wrap(fn):
        register(Case(name, fn, unit, reference, target, description or (fn.__doc__ or "")))
        return fn

    return wrap


def seconds_per_call(fn: Callable[[], object], quick: bool, budget: float = 0.5) -> float:
    """Best-of-3 mean time of ``fn()`` in s, each repeat running for about ``budget`` s."""
    budget = 0.02 if quick else budget
    fn()
    calls, start = 0, time.perf_counter()
    while time.perf_counter() - start < budget / 5:
        fn()
        calls += 1
    best = np.inf
    for _ in range(1 if quick else 3):
        start = time.perf_counter()
        for _ in range(max(calls * 5, 1)):
            fn()
        best = min(best, (time.perf_counter() - start) / max(calls * 5, 1))
    return best


# -- a minimal two-agent ParallelEnv: the floor of any ParallelEnv -------------------------
def minimal_parallel_env() -> Any:
    """Two agents whose step returns fresh copies of preallocated observations (the point
    env's sizes) and constant reward, termination and info dicts, with no checks: the least
    any ParallelEnv does per step (the reference of the point env's targets)."""
    from gymnasium import spaces
    from pettingzoo import ParallelEnv

    from hri_games.envs.spaces import action_space, observation_space

    class Minimal(ParallelEnv):
        metadata: ClassVar[dict] = {"name": "minimal_v0", "render_modes": []}
        possible_agents: ClassVar[list] = ["robot", "human"]

        def __init__(self) -> None:
            self._obs_space = {a: observation_space(a) for a in self.possible_agents}
            self._act_space: dict[str, spaces.Box] = {
                "robot": action_space("robot", "stiffness"),
                "human": action_space("human", "impedance"),
            }
            self._obs = {a: np.zeros(b.shape, np.float32) for a, b in self._obs_space.items()}
            self._rewards = dict.fromkeys(self.possible_agents, 0.0)
            self._false = dict.fromkeys(self.possible_agents, False)
            self._infos: dict[str, dict] = {a: {} for a in self.possible_agents}
            self.agents: list[str] = []

        def observation_space(self, agent):
            return self._obs_space[agent]

        def action_space(self, agent):
            return self._act_space[agent]

        def reset(self, seed=None, options=None):
            self.agents = list(self.possible_agents)
            return {a: o.copy() for a, o in self._obs.items()}, self._infos

        def step(self, actions):
            observations = {a: o.copy() for a, o in self._obs.items()}
            return observations, self._rewards, self._false, self._false, self._infos

    return Minimal()


def api_floor_parallel_env() -> Any:
    """The minimal env of :func:`minimal_parallel_env` returning what CoAssembly's step
    returns (its spec page): float32 copies of both observations, one copy of a state row whose
    slices are the infos' arrays, the infos' numbers and flags, two info dicts with CoAssembly's
    keys and value types, built from preallocated numbers with no simulation and no checks.
    What the documented outputs alone cost a ParallelEnv in Python, next to what the point env
    adds (its physics, its checks, its compiled call)."""
    from hri_games.envs import coassembly_v1
    from hri_games.envs.simulation import COST_TERM_KEYS

    probe = coassembly_v1.parallel_env()
    observations, infos = probe.reset(seed=0)
    probe.close()
    minimal = minimal_parallel_env()
    template = infos["robot"]
    own = ("cost", *COST_TERM_KEYS, "termination_penalty")  # per agent; the rest is shared
    arrays = [k for k, v in template.items() if isinstance(v, np.ndarray)]
    shared = [k for k in template if k not in arrays and k not in own]
    slices = [(k, slice(2 * j, 2 * j + 2)) for j, k in enumerate(arrays)]
    row = np.arange(2.0 * len(arrays))
    numbers = np.arange(float(len(shared) + 2 * len(own)))
    sizes = {a: o.shape[0] for a, o in observations.items()}
    first, second = len(shared), len(shared) + len(own)  # the agents' numbers in ``numbers``

    class Floor(type(minimal)):  # type: ignore[misc]
        def step(self, actions):
            state, values = row.copy(), numbers.tolist()
            human = state[: sizes["human"]].astype(np.float32)
            observations = {"robot": human[: sizes["robot"]].copy(), "human": human}
            common = {key: state[where] for key, where in slices}
            common.update(zip(shared, values[:first], strict=True))
            robot, human = values[first:second], values[second:]
            infos = {
                "robot": {**common, **dict(zip(own, robot, strict=True))},
                "human": {**common, **dict(zip(own, human, strict=True))},
            }
            return observations, self._rewards, self._false, self._false, infos

    return Floor()


def _parallel_step_time(env, actions_list, quick: bool) -> float:
    env.reset(seed=0)
    state = {"i": 0}

    def step():
        if not env.agents:
            env.reset()
        env.step(actions_list[state["i"] % len(actions_list)])
        state["i"] += 1

    return seconds_per_call(step, quick) * 1e6


def _paper_actions(env, varying: bool):
    """The paper's 300 N/m robot and a human arm at 300 N/m; ``varying``: random stiffnesses
    every step (the discretisation is then recomputed every step, as under an adaptive law)."""
    from hri_games.interface import human_impedance_to_action, stiffness_to_action

    rng = np.random.default_rng(0)
    out = []
    for _ in range(64 if varying else 1):
        k = rng.uniform(100.0, 900.0, 2) if varying else np.array([300.0, 300.0])
        robot = stiffness_to_action(k)
        human = human_impedance_to_action([0.45, -0.2], [0.4, -0.2], k[::-1])
        out.append({"robot": robot, "human": human})
    return out


@case("minimal_parallel_env_step", "us/step")
def _minimal(quick: bool) -> float:
    """A minimal 2-agent ParallelEnv step (the reference of the point env)."""
    env = minimal_parallel_env()
    actions = [{a: env.action_space(a).sample() for a in env.possible_agents}]
    return _parallel_step_time(env, actions, quick)


@case("api_floor_parallel_env_step", "us/step", reference="minimal_parallel_env_step")
def _api_floor(quick: bool) -> float:
    """The minimal env returning CoAssembly's outputs (observations, infos' arrays and keys)
    with no simulation or checks: what the documented API alone costs (no target)."""
    env = api_floor_parallel_env()
    actions = [{a: env.action_space(a).sample() for a in env.possible_agents}]
    return _parallel_step_time(env, actions, quick)


@case("point_env_step", "us/step", reference="minimal_parallel_env_step", target="<= 10")
def _point_step(quick: bool) -> float:
    """CoAssembly ParallelEnv, point backend, 1 kHz physics and control, both stiffnesses
    changing every step (the discretisation is recomputed every step, as under an adaptive
    law)."""
    from hri_games.envs import coassembly_v1

    env = coassembly_v1.parallel_env()
    return _parallel_step_time(env, _paper_actions(env, True), quick)


@case("point_env_step_fixed", "us/step", reference="minimal_parallel_env_step")
def _point_step_fixed(quick: bool) -> float:
    """As point_env_step with fixed impedances (no target: informational)."""
    from hri_games.envs import coassembly_v1

    env = coassembly_v1.parallel_env()
    return _parallel_step_time(env, _paper_actions(env, False), quick)


@case("point_env_reset", "us/reset", reference="point_env_step", target="<= 5")
def _point_reset(quick: bool) -> float:
    """CoAssembly ParallelEnv reset, point backend, its default (fixed) scenario: the ratio is
    in steady steps (the reference grid of an unchanged scenario is cached)."""
    from hri_games.envs import coassembly_v1

    env = coassembly_v1.parallel_env()
    env.reset(seed=0)
    return seconds_per_call(env.reset, quick) * 1e6


# -- vector envs ----------------------------------------------------------------------------
def _vector_rate(vec, quick: bool, varying: bool = False) -> float:
    """Env-steps/s of ``vec`` under one sampled action batch, or (``varying``) eight in turn."""
    vec.reset(seed=0)
    vec.action_space.seed(0)
    batches = [vec.action_space.sample() for _ in range(8 if varying else 1)]
    turn = itertools.cycle(batches)
    return vec.num_envs / seconds_per_call(lambda: vec.step(next(turn)), quick, budget=1.0)


@case("pendulum_sync_vector_x8", "env-steps/s")
def _pendulum(quick: bool) -> float:
    """gymnasium SyncVectorEnv(Pendulum-v1 x 8) (the reference of the native vector env)."""
    import gymnasium as gym

    vec = gym.vector.SyncVectorEnv([lambda: gym.make("Pendulum-v1") for _ in range(8)])
    try:
        return _vector_rate(vec, quick)
    finally:
        vec.close()


def _native_vector(quick: bool, varying: bool = False, **kwargs) -> float:
    import gymnasium as gym

    import hri_games

    vec = gym.make_vec(hri_games.ROBOT_VIEW_ID, num_envs=256 if quick else 4096,
                       vectorization_mode="vector_entry_point", **kwargs)  # fmt: skip
    try:
        return _vector_rate(vec, quick, varying)
    finally:
        vec.close()


@case("native_vector_env_4096", "env-steps/s", reference="pendulum_sync_vector_x8", target=">= 100")
def _native_default(quick: bool) -> float:
    """hri_games/CoAssemblyRobot-v1 native vector env, 4096 envs (256 with --quick), its
    defaults (random scenario variants, control_dt = 10 ms = 10 physics steps, the corrective
    human inside)."""
    return _native_vector(quick)


@case("native_vector_env_4096_varying", "env-steps/s", reference="pendulum_sync_vector_x8")
def _native_varying(quick: bool) -> float:
    """As native_vector_env_4096 with eight sampled action batches in turn: every env's robot
    stiffness changes every step (as in training, where the fixed batch of the target's case
    never recomputes the discretisation); no target."""
    return _native_vector(quick, varying=True)


@case("native_vector_env_4096_case2", "env-steps/s", reference="pendulum_sync_vector_x8",
      target=">= 100")  # fmt: skip
def _native_fixed(quick: bool) -> float:
    """As native_vector_env_4096 on the fixed case-2 scenario (one shared reference grid)."""
    return _native_vector(quick, randomize=False)


@case("native_vector_env_4096_1khz", "env-steps/s", reference="pendulum_sync_vector_x8",
      target=">= 100")  # fmt: skip
def _native_1khz(quick: bool) -> float:
    """As native_vector_env_4096_case2 with control_dt = physics_dt = 1 ms: one physics step
    per env step, like Pendulum's one integration step."""
    return _native_vector(quick, randomize=False, control_dt=1e-3)


# -- kuka -------------------------------------------------------------------------------------
@case("kuka_bare_pybullet_loop", "steps/s")
def _kuka_bare_loop(quick: bool) -> float:
    """The bare PyBullet loop a joint-torque controller of the iiwa needs, nothing else:
    getJointStates + calculateJacobian + calculateMassMatrix + setJointMotorControlArray
    (TORQUE_CONTROL) + stepSimulation at 1 ms, the backend's arm, URDF, client and gravity."""
    from hri_games.envs.backends.kuka import EE_LINK, KukaBackend
    from hri_games.model import ImpedanceModel

    backend = KukaBackend(1e-3, ImpedanceModel.paper())  # the same arm, URDF and client setup
    try:
        sim = backend.sim
        client, body = sim.client, sim.body("arm")
        joints = list(range(client.getNumJoints(body)))
        com = list(client.getDynamicsInfo(body, EE_LINK)[3])
        zeros = [0.0] * len(joints)
        states = client.getJointStates(body, joints)
        q0, qd0 = [s[0] for s in states], [s[1] for s in states]
        # A constant torque: gravity at the start posture (the arm at rest stays there, so
        # the loop steps the same motion as the controller at rest); restored every 1000 steps
        # so that a slow drift off that equilibrium does not change what is timed.
        hold = list(client.calculateInverseDynamics(body, q0, qd0, zeros))
        start = sim.save_state()
        # bound calls, as the backend's own loop (BulletClient builds a partial per access)
        joint_states, jacobian = client.getJointStates, client.calculateJacobian
        mass_matrix, motors = client.calculateMassMatrix, client.setJointMotorControlArray
        step_sim, torque = client.stepSimulation, sim.pb.TORQUE_CONTROL
        count = [0]

        def step():
            q = [s[0] for s in joint_states(body, joints)]
            jacobian(body, EE_LINK, com, q, zeros, zeros)
            mass_matrix(body, q)
            motors(body, joints, torque, forces=hold)
            step_sim()
            count[0] += 1
            if count[0] % 1000 == 0:
                sim.restore_state(start)

        return 1.0 / seconds_per_call(step, quick)
    finally:
        backend.close()


def _kuka_backend_rate(quick: bool, n: int) -> float:
    from hri_games.envs.backends import PhysicsCommand
    from hri_games.envs.backends.kuka import KukaBackend
    from hri_games.model import ImpedanceModel

    backend = KukaBackend(1e-3, ImpedanceModel.paper())
    zero, k = np.zeros((1, 2)), np.full((1, 2), 300.0)
    command = PhysicsCommand(zero, k, zero, zero, zero, zero)
    x_d = np.tile([[[0.5, 0.0]]], (n, 1, 1))
    try:
        return n / seconds_per_call(lambda: backend.simulate(command, x_d), quick)
    finally:
        backend.close()


@case("kuka_backend_step", "steps/s", reference="kuka_bare_pybullet_loop")
def _kuka_backend(quick: bool) -> float:
    """KukaBackend.simulate alone, one physics step per call (the backend's share of
    kuka_env_step; the rest is the env's own work)."""
    return _kuka_backend_rate(quick, 1)


@case("kuka_backend_physics_step_10ms", "steps/s", reference="kuka_bare_pybullet_loop")
def _kuka_backend_coarse(quick: bool) -> float:
    """As kuka_backend_step with 10 physics steps per call (control_dt = 10 ms): physics steps
    per second, the per-call work spread over 10 steps."""
    return _kuka_backend_rate(quick, 10)


def _kuka_env_rate(quick: bool, control_dt: float) -> float:
    from hri_games.envs import coassembly_v1

    env = coassembly_v1.parallel_env(backend="kuka", control_dt=control_dt)
    try:
        per_step = _parallel_step_time(env, _paper_actions(env, False), quick) * 1e-6
        return env.config.substeps / per_step
    finally:
        env.close()


@case("kuka_env_step", "steps/s", reference="kuka_bare_pybullet_loop", target=">= 0.6")
def _kuka_env(quick: bool) -> float:
    """CoAssembly ParallelEnv on the kuka backend at 1 kHz (one physics step per env step),
    fixed impedances."""
    return _kuka_env_rate(quick, 1e-3)


@case("kuka_env_physics_step_10ms", "steps/s", reference="kuka_bare_pybullet_loop",
      target=">= 0.6")  # fmt: skip
def _kuka_env_coarse(quick: bool) -> float:
    """As kuka_env_step at control_dt = 10 ms (the views' default): physics steps per second,
    the env's own work spread over 10 physics steps."""
    return _kuka_env_rate(quick, 1e-2)


def _panda_gym_reach(quick: bool) -> float:
    """A peer PyBullet robot env: panda-gym's PandaReach-v3 (Gymnasium; Franka Panda, joint
    position motors, 20 physics steps of 2 ms per env step), a fixed random action (no target:
    informational). Listed when panda-gym is installed: ``pip install 'hri-games[peers]'``."""
    import gymnasium as gym
    import panda_gym  # noqa: F401 - registers the ids

    from hri_games.envs.backends.bullet import _quiet_c_output

    with _quiet_c_output():  # PyBullet's connect banner
        env = gym.make("PandaReach-v3")
    try:
        env.reset(seed=0)
        action = env.action_space.sample()

        def step():
            if any(env.step(action)[2:4]):
                env.reset()

        return 1.0 / seconds_per_call(step, quick)
    finally:
        env.close()


# An optional peer (the ``peers`` extra): registered only where it installs, so that a base
# install's suite has no case bound to fail.
if importlib.util.find_spec("panda_gym") is not None:
    register(Case("kuka_peer_panda_gym_reach", _panda_gym_reach, "env-steps/s",
                  description=_panda_gym_reach.__doc__ or ""))  # fmt: skip


# -- resources ------------------------------------------------------------------------------
def _rss_mib() -> float:
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    import resource

    return pages * resource.getpagesize() / 2**20


@case("point_memory_growth", "MiB", target="<= 2")
def _memory(quick: bool) -> float:
    """Resident memory growth of the point env over 10^6 steps (2000 with --quick), after a
    warm-up of 10^4 steps; episodes end and restart along the way."""
    from hri_games.envs import coassembly_v1

    env = coassembly_v1.parallel_env(control_dt=1e-3)
    actions = _paper_actions(env, True)
    env.reset(seed=0)

    def run(steps: int) -> None:
        for i in range(steps):
            if not env.agents:
                env.reset()
            env.step(actions[i % len(actions)])

    run(1_000 if quick else 10_000)
    before = _rss_mib()
    run(2_000 if quick else 1_000_000)
    return _rss_mib() - before


@case("kuka_leaked_clients", "clients", target="<= 0")
def _kuka_leaks(quick: bool) -> float:
    """Physics clients left connected after 1000 create/close cycles of the kuka env (3 with
    --quick): PyBullet hands out the lowest free id, so a leak raises the next one."""
    import pybullet

    from hri_games.envs import coassembly_v1

    def free_id() -> int:
        client = pybullet.connect(pybullet.DIRECT)
        pybullet.disconnect(client)
        return client

    before = free_id()
    for _ in range(3 if quick else 1000):
        coassembly_v1.parallel_env(backend="kuka").close()
    return float(free_id() - before)


# -- controllers ------------------------------------------------------------------------------
def _controller_step_time(name: str, dt: float | None, quick: bool) -> float:
    """Seconds per ``predict`` of a registered robot on a case-2-like robot observation (the
    human pushing along X), fed step after step as in a control loop at ``dt`` (None: the
    checkpoint's own control period, for a learned robot)."""
    from hri_games.agents import make_robot

    robot = make_robot(name, dt=dt)
    robot.reset(seed=0)
    obs = np.array([0.502, 0.0, 0.02, 0.0, 0.5, 0.0, 0.05, 0.0, 0.5, 0.1], dtype=np.float32)
    return seconds_per_call(lambda: robot.predict(obs), quick) * 1e6


def _register_controller(name: str, target: str | None, dt: float | None) -> None:
    register(
        Case(
            f"controller_{name}",
            lambda quick: _controller_step_time(name, dt, quick),
            "us/step",
            target=target,
            description=f"make_robot({name!r}).predict per control step (adaptive: <= 20 us)",
        )
    )


# (name, target, dt): the model-based robots in a 1 kHz loop, the PPO checkpoint at the control
# period it was trained at (at another one it warns, and its actions mean something else)
for _name, _target, _dt in [
    ("adaptive_optimal", "<= 20", 1e-3),
    ("adaptive_robust", "<= 20", 1e-3),
    ("fixed_impedance", None, 1e-3),
    ("hand_guiding", None, 1e-3),
    ("lq_nash", None, 1e-3),
    ("ppo", None, None),
]:
    _register_controller(_name, _target, _dt)


# -- training ---------------------------------------------------------------------------------
def _ppo_train_rate(vec_env: str, n_envs: int, quick: bool) -> float:
    """Env steps/s of ``PPO.learn`` over one rollout and one update: the env ``train`` builds
    (``make_training_env``, VecNormalize), the package's PPO defaults, torch on one thread."""
    import copy

    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.vec_env import VecNormalize

    import hri_games
    from hri_games.agents.hyperparams import get_hyperparams
    from hri_games.agents.training import make_training_env

    params = copy.deepcopy(get_hyperparams("ppo"))
    if quick:
        n_envs = min(n_envs, 4)
        params.update(n_steps=8, n_epochs=1, batch_size=8 * n_envs)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    env = make_training_env(hri_games.ROBOT_VIEW_ID, {}, n_envs=n_envs, seed=0, vec_env=vec_env)
    try:
        env = VecNormalize(env, gamma=params["gamma"])
        model = PPO("MlpPolicy", env, seed=0, device="cpu", **params)
        model.set_logger(Logger(folder=None, output_formats=[]))  # no SB3 folder in the temp dir
        steps = params["n_steps"] * n_envs
        start = time.perf_counter()
        model.learn(total_timesteps=steps)
        return model.num_timesteps / (time.perf_counter() - start)
    finally:
        env.close()
        torch.set_num_threads(threads)


def _register_training(vec_env: str, n_envs: int) -> None:
    reference = None if vec_env == "dummy" else f"ppo_train_dummy_{n_envs}"
    what = {"dummy": "SB3 DummyVecEnv of views", "subproc": "SB3 SubprocVecEnv of views "
            "(one worker process per env)", "native": "the native vector env (same-step "
            "autoreset) through the SB3 adapter"}[vec_env]  # fmt: skip
    register(
        Case(
            f"ppo_train_{vec_env}_{n_envs}",
            lambda quick: _ppo_train_rate(vec_env, n_envs, quick),
            "env-steps/s",
            reference=reference,
            description=f"PPO.learn env steps/s, {n_envs} envs (at most 4 with --quick), "
            f"{what}: hri_games/CoAssemblyRobot-v1 defaults, the package's PPO defaults, one "
            "rollout (n_steps = 512 per env) and its update, torch on one thread",
        )
    )


for _n_envs in (8, 64):
    for _vec_env in ("dummy", "subproc", "native"):
        _register_training(_vec_env, _n_envs)


# -- peers ------------------------------------------------------------------------------------
@case("peer_mpe2_simple_spread_step", "us/step", reference="minimal_parallel_env_step")
def _peer_simple_spread(quick: bool) -> float:
    """A peer PettingZoo ParallelEnv: MPE2's simple_spread_v4 (3 agents, continuous actions,
    25-step episodes), next to point_env_step (needs the ``peers`` extra: mpe2)."""
    try:
        from mpe2 import simple_spread_v4
    except ImportError as err:
        raise ImportError("the peer env needs mpe2: pip install 'hri-games[peers]'") from err
    env = simple_spread_v4.parallel_env(N=3, max_cycles=25, continuous_actions=True)
    rng = np.random.default_rng(0)
    actions = [
        {a: rng.uniform(0, 1, 5).astype(np.float32) for a in env.possible_agents} for _ in range(64)
    ]
    try:
        return _parallel_step_time(env, actions, quick)
    finally:
        env.close()


# -- runner -----------------------------------------------------------------------------------
def run(names: list[str], quick: bool, rounds: int = 1, progress: bool = False) -> list[dict]:
    """Measure ``names`` (and their references), in registration order, ``rounds`` times over
    (module docstring); ``progress``: a progress bar on stderr. One row per case: ``value`` and
    ``ratio`` the medians over the rounds, ``ratios`` every round's, ``met`` the rounds whose
    ratio (or value, without a reference) meets the target, ``ok`` the median's verdict."""
    rounds = check_count(rounds, "rounds")
    wanted = set(names)
    for name in names:
        ref = CASES[name].reference
        while ref is not None:
            wanted.add(ref)
            ref = CASES[ref].reference
    selected = [c for name, c in CASES.items() if name in wanted]
    values: dict[str, list[float]] = {c.name: [] for c in selected}
    ratios: dict[str, list[float]] = {c.name: [] for c in selected}
    errors: dict[str, str] = {}
    from tqdm.auto import tqdm

    with tqdm(total=rounds * len(selected), unit="case", desc="perf", disable=not progress,
              file=sys.stderr) as bar:  # fmt: skip
        for _ in range(rounds):
            this_round: dict[str, float] = {}
            for c in selected:
                bar.update()
                if c.name in errors:
                    continue
                try:
                    this_round[c.name] = value = c.measure(quick)
                except Exception as err:  # report, go on: one broken case must not hide others
                    errors[c.name] = f"{type(err).__name__}: {err}"
                    continue
                values[c.name].append(value)
                if c.reference in this_round:
                    ratios[c.name].append(value / this_round[c.reference])
    return [{"name": c.name, "error": errors[c.name]} if c.name in errors
            else _row(c, values[c.name], ratios[c.name]) for c in selected]  # fmt: skip


def _row(c: Case, values: list[float], ratios: list[float]) -> dict:
    """A case's row from its values and ratios over the rounds (medians; the target's verdict
    on the median ratio, or value without a reference; ``met``: the rounds that meet it)."""
    value = float(np.median(values))
    ratio = float(np.median(ratios)) if ratios else None
    ok, met = None, None
    if c.target is not None and (ratios or c.reference is None):
        op, _, bound = c.target.partition(" ")
        judged = ratios if c.reference is not None else values
        ok = bool(_OPS[op](value if ratio is None else ratio, float(bound)))
        met = sum(bool(_OPS[op](x, float(bound))) for x in judged)
    return {"name": c.name, "value": value, "unit": c.unit, "reference": c.reference,
            "ratio": ratio, "ratios": list(ratios), "rounds": len(values), "target": c.target,
            "ok": ok, "met": met}  # fmt: skip


def _format(rows: list[dict]) -> str:
    """The table; with several rounds, medians, the ratios' range and the rounds that met."""
    several = any(r.get("rounds", 1) > 1 for r in rows)
    spread = f" {'range':>13s} {'met':>5s}" if several else ""
    lines = [f"{'case':32s} {'value':>14s} {'unit':12s} {'ratio':>9s}{spread}  {'target':9s} "
             "result", "-" * (90 + len(spread))]  # fmt: skip
    for r in rows:
        if "error" in r:
            lines.append(f"{r['name']:32s} ERROR {r['error']}")
            continue
        ratio = "" if r["ratio"] is None else f"{r['ratio']:.3g}x"
        verdict = {None: "", True: "ok", False: "MISSED"}[r["ok"]]
        ref = f"  (vs {r['reference']})" if r["reference"] else ""
        if several:
            low_high = f"{min(r['ratios']):.3g}-{max(r['ratios']):.3g}x" if r["ratios"] else ""
            met = "" if r["met"] is None else f"{r['met']}/{r['rounds']}"
            ratio += f" {low_high:>13s} {met:>5s}"
        lines.append(f"{r['name']:32s} {r['value']:14.4g} {r['unit']:12s} {ratio:>9s}  "
                     f"{r['target'] or '':9s} {verdict}{ref}")  # fmt: skip
    return "\n".join(lines)


def hardware() -> str:
    """The machine the figures come from: CPU model, cores, Python, numpy and numba versions."""
    import os
    import platform

    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            names = [line.split(":", 1)[1].strip() for line in f if line.startswith("model name")]
        model = names[0] if names else model
    except OSError:
        pass
    import numba

    return (f"{model}, {os.cpu_count()} cores, Python {platform.python_version()}, "
            f"numpy {np.__version__}, numba {numba.__version__}")  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="hri-games perf",
                                     description=__doc__.splitlines()[0])  # fmt: skip
    parser.add_argument("--quick", action="store_true", help="short runs (a smoke test)")
    parser.add_argument("--only", action="append", default=[], help="cases containing this")
    parser.add_argument("--list", action="store_true", help="list the cases and exit")
    parser.add_argument("--strict", action="store_true", help="exit 1 if a target is missed")
    parser.add_argument(
        "--rounds", type=_positive_int, default=1,
        help="measure the selection this many times over, interleaved; report medians, the "
             "ratios' range, the rounds that met (default 1)",
    )  # fmt: skip
    args = parser.parse_args(argv)
    if args.list:
        for c in CASES.values():
            print(f"{c.name:32s} {c.unit:12s} {c.target or '':9s} {c.description.splitlines()[0]}")
        return 0
    names = [n for n in CASES if not args.only or any(s in n for s in args.only)]
    print(f"machine: {hardware()}")
    rows = run(names, args.quick, args.rounds, progress=True)
    print(_format(rows))
    failed = any(r.get("ok") is False or "error" in r for r in rows)
    return 1 if (args.strict and failed) else 0


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an int >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an int >= 1, got {text!r}")
    return value


if __name__ == "__main__":
    sys.exit(main())
