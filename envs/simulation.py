"""The CoAssembly simulation: ``N`` episodes stepped together, shared by every env shell.

:class:`Simulation` holds ``N`` independent episodes (the ParallelEnv and the views use
``N = 1``, the native vector env ``N``). One control step, :meth:`Simulation.step`, is one path:

1. :meth:`~Simulation._command`: the joint action in [-1, 1] (clipped) -> the physical command
   (the scales of hri_games/interface.py);
2. the backend's ``simulate``: ``substeps`` physics steps with the command held and ``x_d``
   sampled per physics step (:class:`~hri_games.envs.references.References`);
3. :func:`_integrate`: each agent's cost (5) integrated over the physics steps, the mean forces,
   and the safety limits (workspace box, force limit) at every physics sample;
4. rewards: ``-(cost + termination penalty on a safety stop)``
   (:func:`~hri_games.envs.config.termination_penalties`); the scenario's duration or
   ``max_cycles`` truncates;
5. the global state rows (:mod:`hri_games.envs.spaces`), whose first entries are the agents'
   observations.

It returns a frozen :class:`StepResult`, which the shells turn into dicts and infos.

All arithmetic is elementwise or sequential along time, so env ``i`` of a batch computes the same
numbers, bit for bit, as a batch of one with the same generator (the vector env's tests rely on
it). Costs use the rectangle rule on the samples each physics step starts from (the samples the
zero-order hold holds): ``cost = sum_k c(x_k, x'_k, target_k, u_k, f_k) physics_dt``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from hri_games._validation import check_number
from hri_games.envs.backends import PhysicsCommand, make_backend
from hri_games.envs.config import (
    CoAssemblyConfig,
    check_episode_length,
    resolve_scenario,
    termination_penalties,
)
from hri_games.envs.noise import ForceNoise
from hri_games.envs.references import References, Window
from hri_games.envs.spaces import state_slices
from hri_games.interface import (
    HUMAN_DAMPING_TIME,
    HUMAN_OFFSET_SCALE,
    HUMAN_STIFFNESS_RANGE,
    LOG_STIFFNESS_RANGE,
    MAX_HUMAN_FORCE,
    MAX_ROBOT_FORCE,
    SAFETY,
    SAFETY_FORCE,
    SAFETY_OK,
    SAFETY_WORKSPACE,
    STIFFNESS_RANGE,
)
from hri_games.scenarios import Scenario, randomize

__all__ = [
    "AGENTS",
    "COST_TERM_KEYS",
    "SAFETY",
    "SAFETY_FORCE",
    "SAFETY_OK",
    "SAFETY_WORKSPACE",
    "TERMS",
    "Simulation",
    "StepResult",
]

AGENTS = ("robot", "human")
TERMS = ("tracking", "velocity", "robot_effort", "human_effort")
COST_TERM_KEYS = tuple(f"cost_{term}" for term in TERMS)  # info keys of the integrated terms
_OK, _WORKSPACE, _FORCE = SAFETY_OK, SAFETY_WORKSPACE, SAFETY_FORCE  # compile-time constants


@dataclass(frozen=True)
class StepResult:
    """What one control step of ``N`` envs produced; every array has the env axis first.

    Attributes:
        state: ``(N, size)`` float64 global state rows after the step (spaces.py layout).
        reward, cost: per agent ``(N,)``; ``reward = -(cost + penalty)``, the termination
            penalty counted only on a safety stop.
        terms: per agent ``(N, 4)``, the integrated cost terms in :data:`TERMS` order.
        terminated, truncated: ``(N,)`` bool.
        safety: ``(N,)`` int64 codes (:data:`SAFETY`; the workspace first).
        u_mean, f_mean: ``(N, m)`` robot and human forces averaged over the physics steps.
    """

    state: np.ndarray
    reward: dict[str, np.ndarray]
    cost: dict[str, np.ndarray]
    terms: dict[str, np.ndarray]
    terminated: np.ndarray
    truncated: np.ndarray
    safety: np.ndarray
    u_mean: np.ndarray
    f_mean: np.ndarray


def _weights(cost, physics_dt: float) -> np.ndarray:
    """The weight matrices (Q1, Q2, R1, R2) of a QuadraticCost, ``(4, m, m)``, in :data:`TERMS`
    order, times ``physics_dt`` (so the sums of squares come out integrated)."""
    return np.stack([cost.Q1, cost.Q2, cost.R1, cost.R2]) * physics_dt


@njit(cache=True)
def _integrate(
    x, v, trace_x, trace_v, u, f, x_h, x_d, weights, general, low, high, force_limit, out
):
    """Costs, mean forces and safety of one control step, per env ``i`` (module docstring).

    ``x, v``: ``(N, m)`` states the step started from; ``trace_*``, ``u``, ``f``: the backend's
    ``(n, N, m)`` trace; ``x_h``, ``x_d``: ``(n + 1, N, m)`` window; ``weights``: ``(2, 4, m, m)``
    (human, robot); ``general``: the robot's tracking term is on ``x - x_d`` (general sum), else
    the robot bears the human's cost (coordination). ``out`` is ``(terms, cost, u_mean, f_mean,
    safety)``: ``(2, N, 4)``, ``(2, N)``, ``(N, m)``, ``(N, m)``, ``(N,)``, written in place.

    The samples of each term (``x - x_h``, ``x'``, ``u``, ``f`` and, for the robot, ``x - x_d``)
    are summed as outer products over the physics steps in time order, then weighted once.
    """
    n, N, m = u.shape
    terms, cost, u_mean, f_mean, safety = out
    sums = np.zeros((5, m, m))
    sample = np.empty((5, m))
    for i in range(N):
        sums[:] = 0.0
        outside = forced = False
        for a in range(m):
            u_mean[i, a] = f_mean[i, a] = 0.0
        for j in range(n):
            for a in range(m):
                xj = x[i, a] if j == 0 else trace_x[j - 1, i, a]  # the step's starting sample
                vj = v[i, a] if j == 0 else trace_v[j - 1, i, a]
                sample[0, a] = xj - x_h[j, i, a]
                sample[1, a] = vj
                sample[2, a] = u[j, i, a]
                sample[3, a] = f[j, i, a]
                sample[4, a] = xj - x_d[j, i, a]
                u_mean[i, a] += u[j, i, a]
                f_mean[i, a] += f[j, i, a]
                end = trace_x[j, i, a]  # the limits hold at every sample, the end included
                outside = outside or end < low[i, a] or end > high[i, a]
                forced = forced or abs(f[j, i, a]) > force_limit[i]
            for t in range(5):
                for a in range(m):
                    for b in range(m):
                        sums[t, a, b] += sample[t, a] * sample[t, b]
        for a in range(m):
            u_mean[i, a] /= n
            f_mean[i, a] /= n
        safety[i] = _WORKSPACE if outside else (_FORCE if forced else _OK)
        for agent in range(2 if general else 1):  # human: e = x - x_h; robot: e = x - x_d
            total = 0.0
            for t in range(4):
                source = 4 if (agent == 1 and t == 0) else t
                term = 0.0
                for a in range(m):
                    for b in range(m):
                        term += weights[agent, t, a, b] * sums[source, a, b]
                terms[agent, i, t] = term
                total += term
            cost[agent, i] = total
        if not general:
            for t in range(4):
                terms[1, i, t] = terms[0, i, t]
            cost[1, i] = cost[0, i]


def _action_scales(config: CoAssemblyConfig) -> tuple[np.ndarray, np.ndarray]:
    """Per-column ``(scale, offset)`` of the joint action ``[robot | human]``: physical value
    ``= a scale + offset`` (hri_games/interface.py; a range ``lo + (a + 1)/2 (hi - lo)`` is
    ``scale = (hi - lo)/2``, ``offset = lo + scale``)."""

    def span(bounds):
        lo, hi = bounds
        return 0.5 * (hi - lo), lo + 0.5 * (hi - lo)

    robot = {
        "force": (MAX_ROBOT_FORCE, 0.0),
        "stiffness": span(STIFFNESS_RANGE),
        "log_stiffness": span(np.log(LOG_STIFFNESS_RANGE)),  # exponentiated in _command
    }
    blocks = [robot[config.robot_action]]
    if config.human_action == "force":
        blocks.append((MAX_HUMAN_FORCE, 0.0))
    else:
        blocks += [(HUMAN_OFFSET_SCALE, 0.0), span(HUMAN_STIFFNESS_RANGE)]
    m = config.m
    scale = np.repeat([b[0] for b in blocks], m)
    offset = np.repeat([b[1] for b in blocks], m)
    return scale, offset


class Simulation:
    """``N`` CoAssembly episodes stepped together (module docstring).

    Args:
        config: the validated env configuration.
        num_envs: batch size ``N``.
    """

    def __init__(self, config: CoAssemblyConfig, num_envs: int = 1) -> None:
        c = self.config = config
        self.N, self.m, self.substeps = num_envs, config.m, config.substeps
        gui = c.render_mode == "human" and c.backend == "kuka"
        self.backend = make_backend(
            c.backend,
            physics_dt=c.physics_dt,
            impedance=c.impedance,
            num_envs=num_envs,
            render_gui=gui,
            options=c.backend_options,
        )
        self.noise = ForceNoise(
            num_envs,
            self.m,
            white_std=c.force_noise_std,
            lowpass_std=c.force_noise_lowpass_std,
            bandwidth_hz=c.force_noise_bandwidth_hz,
            control_dt=c.control_dt,
        )
        self.rngs: list[np.random.Generator | None] = [None] * num_envs
        self.scenarios: list[Scenario | None] = [None] * num_envs
        self.references = References(num_envs, self.m, c.physics_dt, c.substeps)
        shape = (num_envs, self.m)
        self.k = np.zeros(num_envs, dtype=np.int64)  # physics index of the current time
        self.steps = np.zeros(num_envs, dtype=np.int64)  # control steps taken
        self.horizon = np.ones(num_envs, dtype=np.int64)  # control steps per episode
        self.low, self.high = np.zeros(shape), np.zeros(shape)
        self.force_limit = np.zeros(num_envs)
        self.penalty = {a: np.zeros(num_envs) for a in AGENTS}  # per episode's scenario
        self.x, self.v = np.zeros(shape), np.zeros(shape)
        self.state_size = state_slices(self.m)["time_remaining"].stop
        self._state = np.zeros((num_envs, self.state_size))  # the current rows (resets included)
        self._result_state: np.ndarray | None = None  # the rows the last StepResult holds
        self._zeros = np.zeros(shape)
        self._general = c.game == "general_sum"
        self._robot_force = c.robot_action == "force"
        self._log_stiffness = c.robot_action == "log_stiffness"
        scale, offset = _action_scales(c)
        self.robot_dim, self.human_dim = self.m, len(scale) - self.m
        # Full (N, width) arrays: a (width,) vector broadcast along N would be slower.
        self._scale = np.tile(scale, (num_envs, 1))
        self._offset = np.tile(offset, (num_envs, 1))
        self._weights = np.stack(
            [_weights(c.human_cost, c.physics_dt), _weights(c.robot_cost, c.physics_dt)]
        )

    @property
    def state(self) -> np.ndarray:
        """``(N, size)`` current global state rows: the last step's, or the first of an episode
        for the envs reset since (read-only by convention)."""
        return self._state

    # -- episodes ----------------------------------------------------------------------------
    def reset_env(self, i: int, seed=None, options: dict | None = None) -> np.ndarray:
        """Start a new episode of env ``i``; ``seed`` (int or SeedSequence) re-seeds its generator.
        Returns its first state row ``(size,)``.

        ``options``: ``scenario`` (name or Scenario), ``randomize`` (bool), ``initial_offset``
        (m, >= 0: the start is ``x_d(0)`` plus a uniform offset in +-initial_offset per axis).
        Other keys are ignored (PettingZoo's API test passes arbitrary options).
        """
        reseeded = seed is not None or self.rngs[i] is None
        if reseeded:
            self.rngs[i] = np.random.default_rng(seed)
        rng = self.rngs[i]
        assert rng is not None  # seeded just above when it was not
        options = {} if options is None else options
        base = self.config.scenario
        if "scenario" in options:
            base = resolve_scenario(options["scenario"])
        random_variant = options.get("randomize", self.config.randomize)
        if not isinstance(random_variant, bool):
            raise ValueError(f"options['randomize'] must be a bool, got {random_variant!r}")
        scenario = randomize(base, rng) if random_variant else base
        offset = options.get("initial_offset", 0.0)
        span = float(np.max(np.subtract(scenario.workspace_high, scenario.workspace_low)))
        number = isinstance(offset, int | float) and not isinstance(offset, bool)
        if number and not (offset >= 0.0 and math.isfinite(offset)):
            raise ValueError(f"options['initial_offset'] must be finite and >= 0 m, got {offset}")
        # at most the workspace's span: a larger offset starts outside it (and may overflow)
        offset = check_number(offset, "options['initial_offset']", low=0.0, high=span, unit="m")
        check_episode_length(scenario.duration, self.config.physics_dt, "options: ")
        self._start_episode(i, scenario, random_variant)
        x0 = scenario.reference(0.0)[0]
        if offset > 0.0:
            x0 = x0 + rng.uniform(-offset, offset, self.m)
        self.x[i], self.v[i] = x0, 0.0
        self.backend.reset(self.x[i : i + 1], self.v[i : i + 1], envs=[i])
        measured = self.noise.reset(i, rng, reseeded)
        win = self.references.window(self.k, rows=[i], end_only=True)
        x, zeros = self.x[i : i + 1], self._zeros[:1]
        row = self._state_rows(
            x, self.v[i : i + 1], win, zeros + measured, forces=(zeros, zeros),
            impedance=(zeros, zeros, x), drift=self.noise.drift[i : i + 1],
            steps=self.steps[i : i + 1], horizon=self.horizon[i : i + 1],
        )[0]  # fmt: skip
        if self._state is self._result_state:
            self._state = self._state.copy()  # the last StepResult keeps its own rows
        self._state[i] = row
        return row

    def _start_episode(self, i: int, scenario: Scenario, random_variant: bool) -> None:
        self.scenarios[i] = scenario
        # The first step with t >= duration truncates, or the max_cycles-th.
        horizon = max(1, math.ceil(scenario.duration / self.config.control_dt - 1e-9))
        if self.config.max_cycles is not None:
            horizon = min(horizon, self.config.max_cycles)
        self.horizon[i] = horizon
        for agent, value in termination_penalties(self.config, scenario).items():
            self.penalty[agent][i] = value
        self.k[i] = self.steps[i] = 0
        self.low[i], self.high[i] = scenario.workspace_low, scenario.workspace_high
        self.force_limit[i] = scenario.force_limit
        # Per-env grids of random variants would not fit in memory: those are evaluated live
        # (a single env evaluates its variant's grid once; it is not kept).
        steps = int(self.horizon[i]) * self.substeps
        grid = self.N == 1 or not random_variant
        self.references.start(i, scenario, steps, grid=grid, cache=not random_variant)

    # -- one control step ----------------------------------------------------------------------
    def step(self, actions: np.ndarray, active=None) -> StepResult:
        """Advance every env one control step. ``actions``: ``(N, robot_dim + human_dim)``
        float64, finite, the robot's action then the human's.

        Rows not ``active`` (vector env: about to be reset) are simulated but draw no noise.
        """
        command = self._command(actions)
        win = self.references.window(self.k)
        trace = self.backend.simulate(command, win.x_d[:-1])
        N, m = self.N, self.m
        terms, cost = np.empty((2, N, 4)), np.empty((2, N))
        u_mean, f_mean, safety = np.empty((N, m)), np.empty((N, m)), np.empty(N, np.int64)
        _integrate(
            self.x,
            self.v,
            trace.position,
            trace.velocity,
            trace.robot_force,
            trace.human_force,
            win.x_h,
            win.x_d,
            self._weights,
            self._general,
            self.low,
            self.high,
            self.force_limit,
            (terms, cost, u_mean, f_mean, safety),
        )
        terminated = safety != SAFETY_OK
        measured = trace.sensed_force[-1]
        if self.noise.enabled:
            measured = measured + self.noise.sample(self.rngs, active)
        self.k += self.substeps
        self.steps += 1
        self.x = trace.position[-1].copy()
        self.v = trace.velocity[-1].copy()
        # Without a rendered arm (force mode) the state reports x as the arm's point.
        point = command.human_point if self.config.human_action == "impedance" else self.x
        state = self._state_rows(
            self.x, self.v, win, measured,
            forces=(trace.human_force[-1], trace.robot_force[-1]),
            impedance=(command.robot_stiffness, command.human_stiffness, point),
            drift=self.noise.drift, steps=self.steps, horizon=self.horizon,
        )  # fmt: skip
        self._state = self._result_state = state
        agent_cost = {"robot": cost[1], "human": cost[0]}
        return StepResult(
            state=state,
            # A safety stop costs the agent its penalty on top (termination never pays).
            reward={
                a: -(agent_cost[a] + np.where(terminated, self.penalty[a], 0.0)) for a in AGENTS
            },
            cost=agent_cost,
            terms={"robot": terms[1], "human": terms[0]},
            terminated=terminated,
            truncated=self.steps >= self.horizon,
            safety=safety,
            u_mean=u_mean,
            f_mean=f_mean,
        )

    def _command(self, actions: np.ndarray) -> PhysicsCommand:
        """Actions -> forces and impedances (scales of hri_games/interface.py), clipped.

        The joint action is clipped and scaled in two operations each (per-column scale and
        offset); its blocks of ``m`` columns are then the robot's force or stiffness, and the
        human's force, or arm offset and stiffness.
        """
        physical = np.minimum(np.maximum(actions, -1.0), 1.0)  # the documented clipping
        physical *= self._scale
        physical += self._offset
        N, m = physical.shape[0], self.m
        blocks = physical.reshape(N, -1, m).transpose(1, 0, 2)
        zeros = self._zeros
        if self._log_stiffness:
            blocks[0] = np.exp(blocks[0])
        robot_force, stiffness = (blocks[0], zeros) if self._robot_force else (zeros, blocks[0])
        if self.config.human_action == "force":
            return PhysicsCommand(robot_force, stiffness, blocks[1], self.x, zeros, zeros)
        human_stiffness = blocks[2]
        point = self.x + blocks[1]
        damping = HUMAN_DAMPING_TIME * human_stiffness
        return PhysicsCommand(robot_force, stiffness, zeros, point, human_stiffness, damping)

    def _state_rows(
        self, x, v, win: Window, f_measured, *, forces, impedance, drift, steps, horizon
    ) -> np.ndarray:
        """The global state (hri_games/envs/spaces.py layout), float64 ``(rows, size)``.

        ``forces``: (human, robot) last physics samples; ``impedance``: (robot stiffness, human
        stiffness, human point) of the step.
        """
        dt = self.config.control_dt
        fields = (
            x, v, win.x_d[-1], win.x_d_dot, f_measured, win.x_h[-1], win.x_h_dot,
            win.engaged[:, None], *forces, *impedance,
            drift, (steps * dt)[:, None], ((horizon - steps) * dt)[:, None],
        )  # fmt: skip
        return np.concatenate(fields, axis=1)
