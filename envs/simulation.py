"""The CoAssembly simulation: ``N`` episodes stepped together, shared by every env shell.

:class:`Simulation` holds ``N`` independent episodes (the ParallelEnv and the views use
``N = 1``, the native vector env ``N``). One control step, :meth:`Simulation.step`, runs the
stages of :mod:`hri_games.envs.stages` (command, physics, integration, state rows) and returns a
frozen :class:`StepResult`, which the shells turn into dicts and infos. Rewards are
``-(cost + termination penalty on a safety stop)``
(:func:`~hri_games.envs.config.termination_penalties`); the scenario's duration or
``max_cycles`` truncates. Each env's reference samples come from
:class:`~hri_games.envs.references.References`.

All arithmetic is elementwise or sequential along time, so env ``i`` of a batch computes the same
numbers, bit for bit, as a batch of one with the same generator (the vector env's tests rely on
it).
"""

from __future__ import annotations

import math
import operator
from typing import Any, NamedTuple

import numpy as np

from hri_games._validation import check_number
from hri_games.envs import stages
from hri_games.envs.backends import make_backend
from hri_games.envs.backends.point import PointBackend
from hri_games.envs.config import (
    CoAssemblyConfig,
    check_episode_length,
    resolve_scenario,
    termination_penalties,
)
from hri_games.envs.entry_points import entry_point
from hri_games.envs.kuka_step import kuka_step
from hri_games.envs.noise import ForceNoise
from hri_games.envs.references import References
from hri_games.envs.spaces import state_slices
from hri_games.envs.stages import AGENTS, TERMS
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

COST_TERM_KEYS = tuple(f"cost_{term}" for term in TERMS)  # info keys of the integrated terms


class StepResult(tuple):
    """What one control step of ``N`` envs produced (immutable); every array has the env axis
    first, the agent axis (where there is one) in :data:`AGENTS` order (robot, human), and none
    is written after the step returns.

    Attributes:
        state: ``(N, size)`` float64 global state rows after the step
            (:mod:`hri_games.envs.spaces`).
        values: ``(N,)`` records of every other number
            (:func:`~hri_games.envs.stages.result_dtype`), which the properties read;
        flat: the same memory as float64 ``(N * K,)`` (columns:
            :func:`~hri_games.envs.stages.result_columns`);
        reward, cost: ``(N, 2)``; ``reward = -(cost + penalty)``, the termination penalty
            counted only on a safety stop.
        terms: ``(N, 2, 4)``, the integrated cost terms in :data:`TERMS` order.
        terminated, truncated: ``(N,)`` bool.
        safety: ``(N,)`` int64 codes (:data:`~hri_games.interface.SAFETY`; the workspace first).
        u_mean, f_mean: ``(N, m)`` robot and human forces averaged over the physics steps.
    """

    # A tuple underneath, ``StepResult((state, flat, values))`` (tuple's own constructor, one C
    # call: a Python __init__ cost a quarter of the compiled step), immutable by construction.
    __slots__ = ()
    _fields = ("state", "reward", "cost", "terms", "terminated", "truncated", "safety", "u_mean",
               "f_mean")  # fmt: skip

    state = property(operator.itemgetter(0), doc="``(N, size)`` state rows after the step.")
    flat = property(operator.itemgetter(1), doc="The result records as float64 ``(N * K,)``.")
    values = property(operator.itemgetter(2), doc="``(N,)`` result records.")

    @property
    def reward(self) -> np.ndarray:
        return self.values["reward"]

    @property
    def cost(self) -> np.ndarray:
        return self.values["cost"]

    @property
    def terms(self) -> np.ndarray:
        return self.values["terms"]

    @property
    def terminated(self) -> np.ndarray:
        return self.values["terminated"] != 0.0

    @property
    def truncated(self) -> np.ndarray:
        return self.values["truncated"] != 0.0

    @property
    def safety(self) -> np.ndarray:
        return self.values["safety"].astype(np.int64)

    @property
    def u_mean(self) -> np.ndarray:
        return self.values["u_mean"]

    @property
    def f_mean(self) -> np.ndarray:
        return self.values["f_mean"]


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
        "log_stiffness": span(np.log(LOG_STIFFNESS_RANGE)),  # exponentiated: command_axis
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
        compiled_step: run the point backend's physics inside the compiled control step (its
            default wherever it applies: the point backend with a diagonal model); False runs
            every backend through ``simulate`` and its trace (the same numbers, for tests).
    """

    def __init__(
        self, config: CoAssemblyConfig, num_envs: int = 1, *, compiled_step: bool = True
    ) -> None:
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
        scale, offset = _action_scales(c)
        self.robot_dim, self.human_dim = self.m, len(scale) - self.m
        self.constants = _constants(c, scale, offset, self.noise.enabled)
        self.episodes = np.zeros(num_envs, stages.episode_dtype(self.m))
        self._k = self.episodes["k"]  # the one view of k the steps' windows read
        self.episodes["horizon"] = 1
        backend = self.backend
        self._compiled = compiled_step and isinstance(backend, PointBackend) and backend.diagonal
        self.state_size = state_slices(self.m)["time_remaining"].stop
        self._state = np.zeros((num_envs, self.state_size))  # the current rows (resets included)
        # the rows held outside (the last StepResult's, or kept: keep_state), never written again
        self._held_state: np.ndarray | None = None
        self._commands = np.zeros((6, num_envs, self.m))  # PhysicsCommand's fields, reused
        self._fixed: _FixedCalls | None = None  # the kuka branch's entry points
        self._result_dtype = stages.result_dtype(self.m)
        self._point: _WindowCall | None = None  # the compiled step's entry point on a grid
        self._physics_call: _WindowCall | None = None  # kuka_step's, on a grid
        self._result_width = self._result_dtype.itemsize // 8

    def __getstate__(self) -> dict:
        """Pickled without the compiled entry points (not picklable): a copy takes its own
        at its first step of a window."""
        return {**self.__dict__, "_fixed": None, "_point": None, "_physics_call": None}

    def __setstate__(self, state: dict) -> None:
        """A copy's view of ``k`` made again: pickle (and deepcopy) copy a numpy view as an
        array of its own, which the steps' windows would read, frozen, while the episodes'
        ``k`` advances (the grid window that holds the old one is replaced at the next step:
        :meth:`~hri_games.envs.references.References.step_window` keys it by this view)."""
        self.__dict__.update(state)
        self._k = self.episodes["k"]

    @property
    def state(self) -> np.ndarray:
        """``(N, size)`` current global state rows: the last step's, or the first of an episode
        for the envs reset since (read-only by convention)."""
        return self._state

    def keep_state(self) -> np.ndarray:
        """:attr:`state`, for a caller that keeps it (or views of it): a later reset writes
        into a copy, so the rows returned here are never written again."""
        self._held_state = self._state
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
        span = max(
            float(h) - float(lo)
            for h, lo in zip(scenario.workspace_high, scenario.workspace_low, strict=True)
        )
        # at most the workspace's span: a larger offset starts outside it (and may overflow)
        offset = check_number(offset, "options['initial_offset']", low=0.0, high=span, unit="m")
        check_episode_length(scenario.duration, self.config.physics_dt, "options: ")
        self._start_episode(i, scenario, random_variant)
        episode = self.episodes[i]
        win = self.references.window(self.episodes["k"], rows=[i], end_only=True)
        x0 = win.desired(1)[0, 0]  # x_d(0), from the evaluator the steps read
        if offset > 0.0:
            x0 = x0 + rng.uniform(-offset, offset, self.m)
        episode["x"], episode["v"] = x0, 0.0
        self.backend.reset(self.episodes["x"][i : i + 1], self.episodes["v"][i : i + 1], envs=[i])
        measured = self.noise.reset(i, rng, reseeded)
        if self._state is self._held_state:
            self._state = self._state.copy()  # the rows held outside stay as they were
        noise = np.zeros((1, self.m)) + measured
        stages.reset_row(self._state[i : i + 1], self.constants, self.episodes[i : i + 1],
                         win.tables, win.start, win.limit, win.column, noise,
                         self.noise.drift[i : i + 1])  # fmt: skip
        return self._state[i].copy()

    def _start_episode(self, i: int, scenario: Scenario, random_variant: bool) -> None:
        self.scenarios[i] = scenario
        episode = self.episodes[i]
        # The first step with t >= duration truncates, or the max_cycles-th.
        horizon = max(1, math.ceil(scenario.duration / self.config.control_dt - 1e-9))
        if self.config.max_cycles is not None:
            horizon = min(horizon, self.config.max_cycles)
        penalties = termination_penalties(self.config, scenario)
        episode["horizon"] = horizon
        episode["penalty"] = [penalties[agent] for agent in AGENTS]
        episode["k"] = episode["steps"] = 0
        episode["low"], episode["high"] = scenario.workspace_low, scenario.workspace_high
        episode["force_limit"] = scenario.force_limit
        # Per-env grids of random variants would not fit in memory: those are evaluated live
        # (a single env evaluates its variant's grid once; it is not kept).
        steps = horizon * self.substeps
        grid = self.N == 1 or not random_variant
        self.references.start(i, scenario, steps, grid=grid, cache=not random_variant)

    # -- one control step ----------------------------------------------------------------------
    def step(self, actions: np.ndarray, active=None) -> StepResult:
        """Advance every env one control step. ``actions``: ``(N, robot_dim + human_dim)``
        float64, finite, the robot's action then the human's.

        Rows not ``active`` (vector env: about to be reset) are simulated but draw no noise.
        """
        width = self.robot_dim + self.human_dim
        actions = np.ascontiguousarray(actions, dtype=np.float64)
        if actions.shape != (self.N, width):
            raise ValueError(f"actions must have shape {(self.N, width)}, got {actions.shape}")
        return self.advance(actions, active)

    def advance(self, actions: np.ndarray, active=None) -> StepResult:
        """:meth:`step` for actions the caller has checked: C-contiguous float64 of the shape
        ``step`` asks (the env shells' path: the one-env ParallelEnv checks its action dict
        into such a row, and a second check cost its step a few per cent)."""
        N = self.N
        noise = self.noise.sample(self.rngs, active) if self.noise.enabled else self.noise.silent
        state = np.empty((N, self.state_size))
        flat = np.empty(N * self._result_width)  # float64, read as records by the stages
        results = np.frombuffer(flat, self._result_dtype)  # (a third of .view()'s cost)
        if self._compiled:
            self._compiled_step(actions, noise, state, results)
        else:
            self._backend_step(actions, noise, state, results)
        self._state = self._held_state = state
        return StepResult((state, flat, results))

    def _compiled_step(self, actions, noise, state, results) -> None:
        """The point backend's whole step in one compiled call (:func:`~hri_games.envs.stages.
        point_step`); a live window is evaluated inside it, block by block."""
        point = self._point
        if point is not None and point.window is self.references.grid_window:  # as it was
            point.call(actions, *point.fixed, noise, self.noise.drift, state, results)
            return
        win, live = self.references.step_window(self._k)
        if live:  # many envs: the dispatcher's type resolution is nothing next to the step
            stages.point_step(actions, self.constants, self.episodes, self.backend.envs,
                              win.tables, win.start, win.limit, win.column,
                              self.references.path_tables, noise, self.noise.drift, state,
                              results)  # fmt: skip
        else:  # a grid: the same arguments but the action, the noise and the outputs, kept
            # with the entry point of their types until a reset changes the grid
            fixed = (self.constants, self.episodes, self.backend.envs, win.tables, win.start,
                     win.limit, win.column, None)  # fmt: skip
            args = (actions, *fixed, noise, self.noise.drift, state, results)
            point = self._point = _WindowCall(win, fixed, entry_point(stages.point_step, args))
            point.call(*args)

    def _backend_step(self, actions, noise, state, results) -> None:
        """Any other backend (kuka): the commands, the backend's ``simulate_packed``, then the
        costs and state rows (:func:`~hri_games.envs.stages.finish`) from its trace."""
        n = self.substeps
        win, live = self.references.step_window(self._k)  # a grid's: kept between steps
        if live:  # (step_window's live tables are the compiled step's: not filled here)
            win = self.references.window(self._k)
        command, fixed = self._commands, self._fixed
        if live or fixed is None or fixed.window is not win:  # the types resolved per call
            # (a live window is new every step; a grid's lasts until a reset)
            stages.commands(actions, self.constants, self.episodes, command)
            trace = self.backend.simulate_packed(command, win.desired(n))
            tables = win.tables
            stages.finish(self.constants, self.episodes, command, trace, tables, win.start,
                          win.limit, win.column, noise, self.noise.drift, state,
                          results)  # fmt: skip
            if not live:
                self._fixed = _FixedCalls.of(win, tables, actions, self.constants,
                                             self.episodes, command, trace, noise,
                                             self.noise.drift, state, results)  # fmt: skip
            return
        # the entry points of the same argument types (_FixedCalls)
        physics = self.backend.compiled_physics(n) if self.N == 1 else None
        if physics is None:
            fixed.commands(actions, self.constants, self.episodes, command)
            trace = self.backend.simulate_packed(command, win.desired(n))
        else:  # the three calls in one, physics in C (envs/kuka_step.py)
            call = self._physics_call
            if call is None or call.window is not win:
                fixed_args = (self.constants, self.episodes, command, fixed.tables, win.start,
                              win.limit, win.column)  # fmt: skip
                args = (actions, *fixed_args, noise, self.noise.drift, state, results, *physics)
                call = _WindowCall(win, fixed_args, entry_point(kuka_step, args))
                self._physics_call = call
            outcome = call.call(actions, *call.fixed, noise, self.noise.drift, state, results,
                                *physics)  # fmt: skip
            trace = self.backend.end_compiled(command, win, *outcome)
            if trace is None:  # the step is complete
                return
        finish = fixed.finish if fixed.takes(trace) else stages.finish
        finish(self.constants, self.episodes, command, trace, fixed.tables, win.start, win.limit,
               win.column, noise, self.noise.drift, state, results)  # fmt: skip


class _WindowCall(NamedTuple):
    """A one-call control step's entry point (:mod:`hri_games.envs.entry_points`:
    :func:`~hri_games.envs.stages.point_step`, or :func:`~hri_games.envs.kuka_step.kuka_step`)
    for the argument types of one grid ``window``, and the arguments that window fixes (the
    simulation's records and the window's tables and indices); the action, the noise, the drift
    and the fresh outputs (and the kuka backend's state) come per step."""

    window: object
    fixed: tuple
    call: Any


class _FixedCalls(NamedTuple):
    """The compiled entry points (:mod:`hri_games.envs.entry_points`) of
    :func:`~hri_games.envs.stages.commands` and :func:`~hri_games.envs.stages.finish` for the
    argument types of one window's steps: the same constants, episodes, command and drift (the
    simulation's own), the same window (its tables, ``start``, ``column``: ``window`` is the
    key), fresh ``state`` and ``results`` made the same way every step, float64 C-ordered
    actions (checked by :meth:`Simulation.step`, or by the shell before ``advance``) and noise
    of fixed shapes; the backend's trace is checked every step (:meth:`takes`), else the
    dispatcher is called.
    """

    window: object
    tables: tuple
    commands: Any
    finish: Any
    trace_shape: tuple
    trace_strides: tuple

    @classmethod
    def of(cls, window, tables, actions, c, episodes, command, trace, noise, drift, state,
           results) -> _FixedCalls:  # fmt: skip
        """The entry points for these arguments (the dispatchers for a backend whose trace is
        not a C-ordered float64 array: :meth:`takes` is then always False)."""
        if not (type(trace) is np.ndarray and trace.dtype == np.float64
                and trace.flags.c_contiguous):  # fmt: skip
            return cls(window, tables, stages.commands, stages.finish, (), ())
        finish_args = (c, episodes, command, trace, tables, window.start, window.limit,
                       window.column, noise, drift, state, results)  # fmt: skip
        return cls(window, tables, entry_point(stages.commands, (actions, c, episodes, command)),
                   entry_point(stages.finish, finish_args), trace.shape,
                   trace.strides)  # fmt: skip

    def takes(self, trace) -> bool:
        """True if ``trace`` has the type the finish entry point was compiled for."""
        return (type(trace) is np.ndarray and trace.strides == self.trace_strides
                and trace.shape == self.trace_shape and trace.dtype == np.float64)  # fmt: skip


def _constants(c: CoAssemblyConfig, scale, offset, noisy: bool) -> np.ndarray:
    """The :func:`~hri_games.envs.stages.constants_dtype` record of a configuration."""
    out = np.zeros(1, stages.constants_dtype(c.m, len(scale)))  # one record
    out["scale"], out["offset"] = scale, offset
    costs = {"robot": c.robot_cost, "human": c.human_cost}
    # per agent (Q1, Q2, R1, R2), times physics_dt: the sums come out integrated
    weights = np.array([[q.Q1, q.Q2, q.R1, q.R2] for q in (costs[a] for a in AGENTS)])
    out["weights"] = weights * c.physics_dt
    eye = np.eye(c.m, dtype=bool)
    out["full"] = bool(np.any(weights[..., ~eye] != 0.0))
    out["general"] = c.game == "general_sum"
    out["log_stiffness"] = c.robot_action == "log_stiffness"
    out["robot_force"] = c.robot_action == "force"
    out["human_force"] = c.human_action == "force"
    out["noisy"] = noisy
    out["damping_time"] = HUMAN_DAMPING_TIME
    out["physics_dt"], out["control_dt"], out["substeps"] = c.physics_dt, c.control_dt, c.substeps
    out["codes"] = (SAFETY_OK, SAFETY_WORKSPACE, SAFETY_FORCE)
    return out
