"""The CoAssembly dynamics for a batch of ``N`` envs: what the ParallelEnv and the vector env share.

:class:`Simulation` holds ``N`` independent episodes (the ParallelEnv uses ``N = 1``, the native
vector env ``N``) and steps them together: one control step is

1. ``_command``: actions in [-1, 1] (clipped) -> physical command (hri_games/interface.py scales);
2. the backend's ``simulate``: ``substeps`` physics steps with the command held and ``x_d``
   sampled per physics step (:class:`~hri_games.envs.reference.References`);
3. ``_reward``: each agent's cost (5) integrated over the physics substeps;
4. ``_safety``: workspace and force limits -> terminated, the agents' rewards then carry the
   termination penalty (:func:`~hri_games.envs.config.termination_penalties`); the scenario's
   duration or ``max_cycles`` -> truncated;
5. ``_state_rows``: the global state vector (:mod:`hri_games.envs.spaces`), whose first entries
   are the agents' observations.

All arithmetic is elementwise or sequential along time, so env ``i`` of a batch computes the same
numbers, bit for bit, as a batch of one with the same generator (the vector env's tests rely on
it). Costs use the rectangle rule on the samples each physics step starts from (the samples the
zero-order hold holds): ``cost = sum_k c(x_k, x'_k, target_k, u_k, f_k) physics_dt``.
"""

from __future__ import annotations

import math

import numpy as np

from hri_games._validation import check_number
from hri_games.envs.backends import PhysicsCommand, make_backend
from hri_games.envs.config import (
    CoAssemblyConfig,
    check_episode_length,
    resolve_scenario,
    termination_penalties,
)
from hri_games.envs.noise import ForceNoise
from hri_games.envs.reference import References, Window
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
    "COST_TERM_KEYS",
    "SAFETY",
    "SAFETY_FORCE",
    "SAFETY_OK",
    "SAFETY_WORKSPACE",
    "TERMS",
    "Simulation",
]

TERMS = ("tracking", "velocity", "robot_effort", "human_effort")
COST_TERM_KEYS = tuple(f"cost_{term}" for term in TERMS)  # info keys of the integrated terms
# From this batch size on, (N, m) work is laid out so that the env axis is innermost: numpy
# runs an inner loop of length m (= 2) several times slower than one of length N.
_LARGE = 64


def _weights(cost, full: bool) -> np.ndarray:
    """The weights (Q1, Q2, R1, R2) of a QuadraticCost in the order of :data:`TERMS`: diagonals
    ``(4, 1, m)`` or, if ``full``, matrices ``(4, m, m)``."""
    ws = np.stack([cost.Q1, cost.Q2, cost.R1, cost.R2])
    return ws if full else np.stack([np.diag(w) for w in ws])[:, None, :]


def _square_into(value: np.ndarray, out: np.ndarray, first: bool, tmp: np.ndarray) -> None:
    """``out = v**2`` (first substep) or ``out += v**2`` in place (``tmp``: scratch like
    ``value``); outer products ``v v'`` if ``out`` is ``(N, m, m)`` (full cost weights)."""
    if out.ndim == value.ndim + 1:
        value = value[..., :, None] * value[..., None, :]
        if first:
            out[...] = value
        else:
            out += value
    elif first:
        np.multiply(value, value, out=out)
    else:
        np.multiply(value, value, out=tmp)
        out += tmp


def _running_sum(samples: np.ndarray, out: np.ndarray) -> None:
    """``out = samples[0] + samples[1] + ...`` added in time order, in place (np.add.accumulate
    gives the same sums but is slow along a leading axis)."""
    out[...] = samples[0]
    for j in range(1, len(samples)):
        out += samples[j]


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
        self.N, self.m, self.n = num_envs, config.m, config.substeps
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
        self.x, self.v = np.zeros(shape), np.zeros(shape)
        self.state_size = state_slices(self.m)["time_remaining"].stop
        self.state = np.zeros((num_envs, self.state_size))  # rebuilt every step
        self._zeros = np.zeros(shape)
        self._robot_force = c.robot_action == "force"
        self._log_stiffness = c.robot_action == "log_stiffness"
        scale, offset = _action_scales(c)
        self.robot_dim, self.human_dim = self.m, len(scale) - self.m
        # Full (N, width) arrays: a (width,) vector broadcast along N would be slower.
        self._scale = np.tile(scale, (num_envs, 1))
        self._offset = np.tile(offset, (num_envs, 1))
        # Full weights need the outer products of the samples, diagonal ones only the squares.
        full = not (c.human_cost.is_diagonal and c.robot_cost.is_diagonal)
        # physics_dt folded into the weights: the terms come out integrated.
        self.human_weights = _weights(c.human_cost, full) * c.physics_dt
        self.robot_weights = _weights(c.robot_cost, full) * c.physics_dt
        # Sums over the substeps of the squares (or outer products) of e_h, x', u, f, e_r.
        self._acc = np.zeros((5, *shape, *((self.m,) if full else ())))
        self._sums = np.zeros((2, *shape))  # sums of u and f over the substeps
        self._tmp = np.zeros((2, *shape))
        # Diagonal weights: every substep's samples at once (_diagonal_sums).
        self._prev = np.zeros((2, self.n, *shape))  # x and x' at each substep's start
        self._square = np.zeros((self.n, *shape))
        # Outputs of the last step (or of the reset) per env, for the infos.
        self.u_mean, self.f_mean = np.zeros(shape), np.zeros(shape)
        self.cost = {a: np.zeros(num_envs) for a in ("robot", "human")}
        self.penalty = {a: np.zeros(num_envs) for a in self.cost}  # per episode's scenario
        self.reward = {a: np.zeros(num_envs) for a in self.cost}  # -(cost + penalty if stopped)
        self.terms = {a: np.zeros((len(TERMS), num_envs)) for a in self.cost}  # TERMS order
        self.terminated = np.zeros(num_envs, dtype=bool)
        self.truncated = np.zeros(num_envs, dtype=bool)
        self.outside = np.zeros(num_envs, dtype=bool)  # workspace left during the last step
        self.forced = np.zeros(num_envs, dtype=bool)  # force limit exceeded during the last step

    # -- episodes ----------------------------------------------------------------------------
    def reset_env(self, i: int, seed=None, options: dict | None = None) -> None:
        """Start a new episode of env ``i``; ``seed`` (int or SeedSequence) re-seeds its generator.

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
        self._start_episode(i, scenario, reuse_grid=not random_variant)
        x0 = scenario.reference(0.0)[0]
        if offset > 0.0:
            x0 = x0 + rng.uniform(-offset, offset, self.m)
        self.x[i], self.v[i] = x0, 0.0
        self.backend.reset(self.x[i : i + 1], self.v[i : i + 1], envs=[i])
        measured = self.noise.reset(i, rng, reseeded)
        self._reset_outputs(i, measured)

    def _start_episode(self, i: int, scenario: Scenario, reuse_grid: bool) -> None:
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
        # Per-env grids of random variants would not fit in memory: those are evaluated live.
        steps = int(self.horizon[i]) * self.n
        self.references.start(i, scenario, steps, grid=self.N == 1 or reuse_grid)

    def _reset_outputs(self, i: int, measured) -> None:
        for table in (self.u_mean, self.f_mean):
            table[i] = 0.0
        for agent in self.cost:
            self.cost[agent][i] = self.reward[agent][i] = 0.0
            self.terms[agent][:, i] = 0.0
        self.terminated[i] = self.truncated[i] = self.outside[i] = self.forced[i] = False
        win = self.references.window(self.k, rows=[i], end_only=True)
        x, zeros = self.x[i : i + 1], self._zeros[:1]
        row = self._state_rows(
            x, self.v[i : i + 1], win, zeros + measured, forces=(zeros, zeros),
            impedance=(zeros, zeros, x), drift=self.noise.drift[i : i + 1],
            steps=self.steps[i : i + 1], horizon=self.horizon[i : i + 1],
        )  # fmt: skip
        self.state[i] = row[0]

    # -- one control step ----------------------------------------------------------------------
    def step(self, actions: np.ndarray, active=None) -> None:
        """Advance every env one control step. ``actions``: ``(N, robot_dim + human_dim)``
        float64, finite, the robot's action then the human's.

        Rows not ``active`` (vector env: about to be reset) are simulated but draw no noise.
        """
        command = self._command(actions)
        win = self.references.window(self.k)
        trace = self.backend.simulate(command, win.x_d[:-1])
        self._reward(trace, win)
        self._safety(trace)
        for agent, cost in self.cost.items():
            # A safety stop costs the agent its penalty on top (termination never pays).
            self.reward[agent] = -(cost + np.where(self.terminated, self.penalty[agent], 0.0))
        measured = trace.sensed_force[-1]
        if self.noise.enabled:
            measured = measured + self.noise.sample(self.rngs, active)
        self.k += self.n
        self.steps += 1
        self.truncated = self.steps >= self.horizon
        self.x = trace.position[-1].copy()
        self.v = trace.velocity[-1].copy()
        # Without a rendered arm (force mode) the state reports x as the arm's point.
        point = command.human_point if self.config.human_action == "impedance" else self.x
        self.state = self._state_rows(
            self.x, self.v, win, measured,
            forces=(trace.human_force[-1], trace.robot_force[-1]),
            impedance=(command.robot_stiffness, command.human_stiffness, point),
            drift=self.noise.drift, steps=self.steps, horizon=self.horizon,
        )  # fmt: skip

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
        if N >= _LARGE:  # contiguous blocks: ops on strided column views are slower
            blocks = blocks.copy()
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

    def _reward(self, trace, win: Window) -> None:
        """Each agent's cost (5) integrated over the substeps (rectangle rule, module docstring).

        Coordination: both agents bear the human's cost on ``x - x_h``; general sum: the robot's
        cost is on ``x - x_d`` with the robot's weights. The squared samples are summed over
        the substeps in time order (so the sums do not depend on the batch size); the weights
        are applied once at the end.
        """
        general = self.config.game == "general_sum"
        if self._acc.ndim == 3 and (self.n == 1 or self.N < _LARGE):
            self._diagonal_sums(trace, win, general)
        else:  # large batches: (N, m) operations that stay in cache beat fewer, larger ones
            self._stepwise_sums(trace, win, general)
        self.terms["human"], self.cost["human"] = self._terms(self._acc[:4], self.human_weights)
        if not general:
            self.terms["robot"], self.cost["robot"] = self.terms["human"], self.cost["human"]
            return
        robot = self._acc[[4, 1, 2, 3]]
        self.terms["robot"], self.cost["robot"] = self._terms(robot, self.robot_weights)

    def _diagonal_sums(self, trace, win: Window, general: bool) -> None:
        """Sums over the substeps of the squares of e_h, x', u, f (and e_r), and the means of
        u and f: the squares of all substeps at once, then running sums in time order (so the
        sums do not depend on the batch size)."""
        n, acc = self.n, self._acc
        if n == 1:  # one substep: the squares straight into the sums
            tmp = self._tmp[0]
            np.subtract(self.x, win.x_h[0], out=tmp)
            np.multiply(tmp, tmp, out=acc[0])
            np.multiply(self.v, self.v, out=acc[1])
            u, f = trace.robot_force[0], trace.human_force[0]
            np.multiply(u, u, out=acc[2])
            np.multiply(f, f, out=acc[3])
            if general:
                np.subtract(self.x, win.x_d[0], out=tmp)
                np.multiply(tmp, tmp, out=acc[4])
            self.u_mean, self.f_mean = u.copy(), f.copy()
            return
        x_prev, v_prev = self._prev  # the samples each physics step starts from
        x_prev[0], v_prev[0] = self.x, self.v
        x_prev[1:], v_prev[1:] = trace.position[:-1], trace.velocity[:-1]
        square = self._square
        samples = [(x_prev, win.x_h[:n]), v_prev, trace.robot_force, trace.human_force]
        if general:
            samples.append((x_prev, win.x_d[:n]))
        for i, sample in enumerate(samples):
            if isinstance(sample, tuple):
                np.subtract(sample[0], sample[1], out=square)
                np.multiply(square, square, out=square)
            else:
                np.multiply(sample, sample, out=square)
            _running_sum(square, acc[i])
        sums = self._sums
        _running_sum(trace.robot_force, sums[0])
        _running_sum(trace.human_force, sums[1])
        self.u_mean, self.f_mean = sums[0] / n, sums[1] / n

    def _stepwise_sums(self, trace, win: Window, general: bool) -> None:
        """As :meth:`_diagonal_sums` substep by substep (same sums), for large batches and for
        full weights (outer products)."""
        acc, sums, tmp, square = self._acc, self._sums, self._tmp[0], self._tmp[1]
        x0, v0 = self.x, self.v
        for j in range(self.n):
            u, f = trace.robot_force[j], trace.human_force[j]
            first = j == 0  # assign instead of accumulate: no zeroing pass
            np.subtract(x0, win.x_h[j], out=tmp)
            _square_into(tmp, acc[0], first, square)
            _square_into(v0, acc[1], first, square)
            _square_into(u, acc[2], first, square)
            _square_into(f, acc[3], first, square)
            if general:
                np.subtract(x0, win.x_d[j], out=tmp)
                _square_into(tmp, acc[4], first, square)
            if first:
                if self.n > 1:
                    sums[0], sums[1] = u, f
            else:
                sums[0] += u
                sums[1] += f
            x0, v0 = trace.position[j], trace.velocity[j]
        if self.n == 1:
            self.u_mean, self.f_mean = trace.robot_force[0].copy(), trace.human_force[0].copy()
        else:
            means = sums / self.n
            self.u_mean, self.f_mean = means[0], means[1]

    def _terms(self, squares: np.ndarray, weights: np.ndarray):
        """``(4, N)`` integrated terms (TERMS order) from the sums of squares ``(4, N, m)`` or of
        outer products ``(4, N, m, m)``, and their sum over the terms (in order)."""
        if squares.ndim == 3 and self.N < _LARGE:  # (4, N, m) squares, (4, 1, m) weights * dt
            terms = np.add.reduce(squares * weights, axis=-1)  # m < 8 terms: summed in order
        elif squares.ndim == 3:
            # Axis by axis: a (4, 1) weight column broadcasts along N (fast), where a (4, 1, m)
            # block would put a length-m loop innermost (several times slower for large N).
            terms = squares[..., 0] * weights[..., 0]
            for a in range(1, self.m):
                terms = terms + squares[..., a] * weights[..., a]
        else:  # (4, N, m, m) outer products, (4, m, m) weights times dt
            terms = np.einsum("tnab,tab->tn", squares, weights)
        return terms, np.add.reduce(terms, axis=0)

    def _safety(self, trace) -> None:
        """Workspace box and force limit, at every physics sample -> terminated."""
        pos, f = trace.position, trace.human_force
        if self.n == 1:
            lowest = highest = pos[0]
            strongest = np.abs(f[0])
        else:  # (N, m) extremes over the substeps; min/max are exact in any order
            lowest, highest = np.minimum.reduce(pos, axis=0), np.maximum.reduce(pos, axis=0)
            strongest = np.maximum.reduce(np.abs(f), axis=0)
        low, high = lowest < self.low, highest > self.high
        if self.N < _LARGE:
            any_ = np.logical_or.reduce  # the ufunc: a fraction of ndarray.any's call overhead
            self.outside = any_(low | high, axis=1)
            self.forced = any_(strongest > self.force_limit[:, None], axis=1)
        else:  # column by column (a length-m innermost loop is slow for large N)
            self.outside = low[:, 0] | high[:, 0]
            self.forced = strongest[:, 0] > self.force_limit
            for a in range(1, self.m):
                self.outside = self.outside | low[:, a] | high[:, a]
                self.forced = self.forced | (strongest[:, a] > self.force_limit)
        self.terminated = self.outside | self.forced

    def safety_codes(self) -> np.ndarray:
        """``(N,)`` int64 codes of the last step (:data:`SAFETY`; workspace first)."""
        return np.where(self.outside, SAFETY_WORKSPACE, np.where(self.forced, SAFETY_FORCE, 0))

    def _state_rows(
        self, x, v, win, f_measured, *, forces, impedance, drift, steps, horizon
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
        if len(x) < _LARGE:
            return np.concatenate(fields, axis=1)
        # Large batches: fill a field-major (size, rows) buffer and return its transpose; writing
        # (rows, 2) blocks into a (rows, size) array would run a length-2 inner loop per field.
        out = np.empty((self.state_size, len(x)))
        start = 0
        for field in fields:
            width = field.shape[1]
            out[start : start + width] = field.T
            start += width
        return out.T
