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
from typing import NamedTuple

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
    SAFETY_FORCE,
    SAFETY_OK,
    SAFETY_WORKSPACE,
    STIFFNESS_RANGE,
)
from hri_games.scenarios import Scenario, randomize

__all__ = ["AGENTS", "COST_TERM_KEYS", "TERMS", "Simulation", "StepResult"]

AGENTS = ("robot", "human")
TERMS = ("tracking", "velocity", "robot_effort", "human_effort")
COST_TERM_KEYS = tuple(f"cost_{term}" for term in TERMS)  # info keys of the integrated terms
_HUMAN, _ROBOT = 0, 1  # the agent axis of the integration's arrays
# The codes (ok, workspace, force) the integration writes (an argument: see _command).
_SAFETY_CODES = (SAFETY_OK, SAFETY_WORKSPACE, SAFETY_FORCE)


class StepResult(NamedTuple):
    """What one control step of ``N`` envs produced (immutable); every array has the env axis
    first, and none is written after the step returns.

    Attributes:
        state: ``(N, size)`` float64 global state rows after the step
            (:mod:`hri_games.envs.spaces`).
        reward, cost: per agent ``(N,)``; ``reward = -(cost + penalty)``, the termination
            penalty counted only on a safety stop.
        terms: per agent ``(N, 4)``, the integrated cost terms in :data:`TERMS` order.
        terminated, truncated: ``(N,)`` bool.
        safety: ``(N,)`` int64 codes (:data:`~hri_games.interface.SAFETY`; the workspace first).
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


@njit(cache=True, inline="always")
def _put(out, i, column, field):
    """``out[i, column : column + m] = field[i]``; returns the next column."""
    for a in range(field.shape[1]):
        out[i, column + a] = field[i, a]
    return column + field.shape[1]


@njit(cache=True, error_model="numpy")
def _state_rows(out, x, v, x_d, x_d_dot, f_measured, x_h, x_h_dot, engaged, last_f, last_u, K,
                K_h, point, drift, t, remaining):  # fmt: skip
    """The global state rows ``out`` ``(N, size)``, in the order of :mod:`hri_games.envs.spaces`."""
    for i in range(out.shape[0]):
        column = _put(out, i, 0, x)
        for field in (v, x_d, x_d_dot, f_measured, x_h, x_h_dot):
            column = _put(out, i, column, field)
        out[i, column] = engaged[i]
        column = _put(out, i, column + 1, last_f)
        for field in (last_u, K, K_h, point, drift):
            column = _put(out, i, column, field)
        out[i, column], out[i, column + 1] = t[i], remaining[i]


@njit(cache=True, error_model="numpy")
def _integrate(
    x, v, trace_x, trace_v, u, f, x_h, x_d, weights, general, low, high, force_limit, penalty,
    codes, out,
):  # fmt: skip
    """Costs, mean forces and safety of one control step, per env ``i`` (module docstring).

    ``x, v``: ``(N, m)`` states the step started from; ``trace_*``, ``u``, ``f``: the backend's
    ``(n, N, m)`` trace; ``x_h``, ``x_d``: ``(n + 1, N, m)`` window; ``weights``: ``(2, 4, m, m)``
    (human, robot); ``general``: the robot's tracking term is on ``x - x_d`` (general sum), else
    the robot bears the human's cost (coordination); ``penalty`` ``(2, N)``: charged on a safety
    stop; ``codes``: the safety codes (ok, workspace, force). ``out`` is ``(reward, cost, terms,
    u_mean, f_mean, safety)``: ``(2, N)``, ``(2, N)``, ``(2, N, 4)``, ``(N, m)``, ``(N, m)``,
    ``(N,)``, written in place; agent 0 is the human.

    The samples of each term (``x - x_h``, ``x'``, ``u``, ``f`` and ``x - x_d``) are summed over
    the physics steps in time order, as squares per (env, axis) element and, where a weight
    matrix has off-diagonal entries, as cross products per env; the weights apply once at the
    end.
    """
    n, N, m = u.shape
    E = N * m
    reward, cost, terms, u_mean, f_mean, safety = out
    # Flat (N m) views: time outer, elements inner, a loop the compiler vectorises.
    xs, vs, xh, xd = x.reshape(E), v.reshape(E), x_h.reshape(n + 1, E), x_d.reshape(n + 1, E)
    px, pv, uu, ff = (trace_x.reshape(n, E), trace_v.reshape(n, E), u.reshape(n, E),
                      f.reshape(n, E))  # fmt: skip
    squares, sums = np.zeros((5, E)), np.zeros((2, E))
    lowest, highest, strongest = np.full(E, np.inf), np.full(E, -np.inf), np.zeros(E)
    for j in range(n):
        start_x = xs if j == 0 else px[j - 1]  # the samples the physics step starts from
        start_v = vs if j == 0 else pv[j - 1]
        for e in range(E):
            xj, vj = start_x[e], start_v[e]
            eh, er = xj - xh[j, e], xj - xd[j, e]
            squares[0, e] += eh * eh
            squares[1, e] += vj * vj
            squares[2, e] += uu[j, e] * uu[j, e]
            squares[3, e] += ff[j, e] * ff[j, e]
            squares[4, e] += er * er
            sums[0, e] += uu[j, e]
            sums[1, e] += ff[j, e]
            lowest[e] = min(lowest[e], px[j, e])  # the limits hold at every sample
            highest[e] = max(highest[e], px[j, e])
            strongest[e] = max(strongest[e], abs(ff[j, e]))
    full = _off_diagonal(weights)  # per env: off-diagonal sums of v v', for full weights only
    cross = np.zeros((5, N if full else 0, m, m))
    if full:
        for j in range(n):
            for i in range(N):
                for a in range(m):
                    for b in range(m):
                        if a != b:
                            va = _samples(j, i, a, x, v, trace_x, trace_v, u, f, x_h, x_d)
                            vb = _samples(j, i, b, x, v, trace_x, trace_v, u, f, x_h, x_d)
                            for t in range(5):
                                cross[t, i, a, b] += va[t] * vb[t]
    for i in range(N):
        outside = forced = False
        for a in range(m):
            e = i * m + a
            u_mean[i, a], f_mean[i, a] = sums[0, e] / n, sums[1, e] / n
            outside = outside or lowest[e] < low[i, a] or highest[e] > high[i, a]
            forced = forced or strongest[e] > force_limit[i]
        safety[i] = codes[1] if outside else (codes[2] if forced else codes[0])
        for agent in range(2 if general else 1):  # _HUMAN: e = x - x_h; _ROBOT: e = x - x_d
            total = 0.0
            for t in range(4):
                source = 4 if (agent == _ROBOT and t == 0) else t
                term = 0.0
                for a in range(m):
                    for b in range(m):
                        if a == b:
                            term += weights[agent, t, a, b] * squares[source, i * m + a]
                        elif full:
                            term += weights[agent, t, a, b] * cross[source, i, a, b]
                terms[agent, i, t] = term
                total += term
            cost[agent, i] = total
        if not general:  # coordination: the robot bears the human's cost
            for t in range(4):
                terms[_ROBOT, i, t] = terms[_HUMAN, i, t]
            cost[_ROBOT, i] = cost[_HUMAN, i]
        stopped = safety[i] != codes[0]
        for agent in range(2):  # a safety stop costs the agent its penalty on top
            reward[agent, i] = -(cost[agent, i] + (penalty[agent, i] if stopped else 0.0))


@njit(cache=True, inline="always")
def _off_diagonal(weights) -> bool:
    m = weights.shape[-1]
    for a in range(m):
        for b in range(m):
            if a != b and np.any(weights[:, :, a, b] != 0.0):
                return True
    return False


@njit(cache=True, inline="always")
def _samples(j, i, a, x, v, trace_x, trace_v, u, f, x_h, x_d):
    """The samples of the cost terms (``x - x_h``, ``x'``, ``u``, ``f``, ``x - x_d``) at the
    start of physics step ``j``, env ``i``, axis ``a``."""
    xj = x[i, a] if j == 0 else trace_x[j - 1, i, a]
    vj = v[i, a] if j == 0 else trace_v[j - 1, i, a]
    return (xj - x_h[j, i, a], vj, u[j, i, a], f[j, i, a], xj - x_d[j, i, a])


@njit(cache=True, error_model="numpy")
def _command(actions, scale, offset, log_stiffness, robot_force, human_force, damping_time, x,
             out):  # fmt: skip
    """Joint actions ``(N, width)`` -> the command fields ``out`` ``(6, N, m)`` (the order of
    :class:`PhysicsCommand`), clipped to [-1, 1] then scaled (hri_games/interface.py):
    ``physical = a scale + offset`` per column; columns are ``[robot | human]`` blocks of ``m``:
    the robot's force or (log) stiffness, then the human's force, or arm offset and stiffness;
    the arm's damping is ``damping_time`` times its stiffness. (Constants enter as arguments:
    numba's cache would keep the value of an imported global after it changed.)"""
    N, m = x.shape
    values = np.empty(actions.shape[1] // m)
    for i in range(N):
        for a in range(m):
            for block in range(actions.shape[1] // m):
                column = block * m + a
                value = min(max(actions[i, column], -1.0), 1.0)  # the documented clipping
                values[block] = value * scale[i, column] + offset[i, column]
            robot = math.exp(values[0]) if log_stiffness else values[0]
            out[0, i, a] = robot if robot_force else 0.0
            out[1, i, a] = 0.0 if robot_force else robot
            if human_force:  # no arm: the point is x itself, the spring and damper are off
                out[2, i, a], out[3, i, a] = values[1], x[i, a]
                out[4, i, a] = out[5, i, a] = 0.0
            else:
                out[2, i, a], out[3, i, a] = 0.0, x[i, a] + values[1]
                out[4, i, a], out[5, i, a] = values[2], damping_time * values[2]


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
        # Termination penalty per episode's scenario, (human, robot) rows as in _integrate.
        self._penalty = np.zeros((2, num_envs))
        self.penalty = {"human": self._penalty[0], "robot": self._penalty[1]}
        self.x, self.v = np.zeros(shape), np.zeros(shape)
        self.state_size = state_slices(self.m)["time_remaining"].stop
        self._state = np.zeros((num_envs, self.state_size))  # the current rows (resets included)
        self._result_state: np.ndarray | None = None  # the rows the last StepResult holds
        self._zeros = np.zeros(shape)
        self._general = c.game == "general_sum"
        self._robot_force = c.robot_action == "force"
        self._human_force = c.human_action == "force"
        self._log_stiffness = c.robot_action == "log_stiffness"
        self._command_fields = np.zeros((6, *shape))  # PhysicsCommand's fields, reused
        scale, offset = _action_scales(c)
        self.robot_dim, self.human_dim = self.m, len(scale) - self.m
        # Full (N, width) arrays: a (width,) vector broadcast along N would be slower.
        self._scale = np.tile(scale, (num_envs, 1))
        self._offset = np.tile(offset, (num_envs, 1))
        # (human, robot) x (Q1, Q2, R1, R2), times physics_dt: the sums come out integrated
        costs = (c.human_cost, c.robot_cost)
        self._weights = np.array([[q.Q1, q.Q2, q.R1, q.R2] for q in costs]) * c.physics_dt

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
        zeros = self._zeros[:1]
        row = np.empty((1, self.state_size))
        self._write_state_rows(row, slice(i, i + 1), win, zeros + measured, zeros, zeros,
                               (zeros, zeros, self.x[i : i + 1]))  # fmt: skip
        row = row[0]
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
        N, m = self.N, self.m
        width = self.robot_dim + self.human_dim
        if np.shape(actions) != (N, width):
            raise ValueError(f"actions must have shape {(N, width)}, got {np.shape(actions)}")
        c = self._command_fields
        _command(np.ascontiguousarray(actions, dtype=np.float64), self._scale, self._offset,
                 self._log_stiffness, self._robot_force, self._human_force, HUMAN_DAMPING_TIME,
                 self.x, c)  # fmt: skip
        command = PhysicsCommand(*c)
        win = self.references.window(self.k)
        trace = self.backend.simulate(command, win.x_d[:-1])
        reward, cost, terms = np.empty((2, N)), np.empty((2, N)), np.empty((2, N, 4))
        u_mean, f_mean, safety = np.empty((N, m)), np.empty((N, m)), np.empty(N, np.int64)
        # contiguous (the compiled loop reads flat views; kuka traces are column views)
        x_h, x_d, pos, vel, u, f = (np.ascontiguousarray(a) for a in (
            win.x_h, win.x_d, trace.position, trace.velocity, trace.robot_force,
            trace.human_force))  # fmt: skip
        _integrate(self.x, self.v, pos, vel, u, f, x_h, x_d, self._weights, self._general, self.low,
                   self.high, self.force_limit, self._penalty, _SAFETY_CODES,
                   (reward, cost, terms, u_mean, f_mean, safety))  # fmt: skip
        measured = np.ascontiguousarray(trace.sensed_force[-1])  # one C layout per field
        if self.noise.enabled:
            measured = measured + self.noise.sample(self.rngs, active)
        self.k += self.substeps
        self.steps += 1
        self.x = trace.position[-1].copy()
        self.v = trace.velocity[-1].copy()
        # Without a rendered arm (force mode) the state reports x as the arm's point.
        point = self.x if self._human_force else command.human_point
        state = np.empty((N, self.state_size))
        impedance = (command.robot_stiffness, command.human_stiffness, point)
        last_f, last_u = f[-1], u[-1]
        self._write_state_rows(state, slice(None), win, measured, last_f, last_u, impedance)
        self._state = self._result_state = state
        return StepResult(
            state=state,
            reward={"robot": reward[1], "human": reward[0]},
            cost={"robot": cost[1], "human": cost[0]},
            terms={"robot": terms[1], "human": terms[0]},
            terminated=safety != SAFETY_OK,
            truncated=self.steps >= self.horizon,
            safety=safety,
            u_mean=u_mean,
            f_mean=f_mean,
        )

    def _write_state_rows(self, out, rows, win: Window, measured, last_f, last_u, impedance):
        """The global state rows ``out`` of the envs ``rows`` (a slice) after a step or a
        reset (:mod:`hri_games.envs.spaces` layout): ``last_f``, ``last_u`` the last physics
        samples of the forces, ``impedance`` (robot stiffness, human stiffness, human point)."""
        dt, steps = self.config.control_dt, self.steps[rows]
        remaining = (self.horizon[rows] - steps) * dt
        _state_rows(out, self.x[rows], self.v[rows], win.x_d[-1], win.x_d_dot, measured,
                    win.x_h[-1], win.x_h_dot, win.engaged, last_f, last_u, *impedance,
                    self.noise.drift[rows], steps * dt, remaining)  # fmt: skip
