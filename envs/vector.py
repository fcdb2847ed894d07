"""Native vector env of the point backend: N single-agent views stepped as one batch.

:class:`CoAssemblyVectorEnv` is a ``gymnasium.vector.VectorEnv`` equal, sub-env for sub-env, to
``num_envs`` :class:`~hri_games.envs.views.SingleAgentView` s of the same configuration (tested
exactly): one :class:`~hri_games.envs.simulation.Simulation` of ``N`` envs, and the partner policy
called once per step on the ``(N, n)`` batch of the partner's observations (it must accept
batches; SB3's ``episode_start`` tells it which rows start a new episode).

Autoreset (``autoreset_mode``, recorded per instance in ``metadata["autoreset_mode"]``), as
Gymnasium's ``SyncVectorEnv`` (tested exactly against it):

- ``AutoresetMode.NEXT_STEP`` (the default, Gymnasium 1.x's): the step that ends a sub-env's
  episode returns its last observation with ``terminated`` / ``truncated``; the next step ignores
  that sub-env's action, resets it and returns its first observation with reward 0.
- ``AutoresetMode.SAME_STEP`` (what stable-baselines3 expects): the step that ends a sub-env's
  episode resets it at once and returns its first observation and reset info; the last
  observation is in ``infos["final_obs"]`` (an object array, ``None`` for the other sub-envs) and
  the last info in ``infos["final_info"]`` (batched like ``infos``), with their masks
  ``infos["_final_obs"]`` / ``infos["_final_info"]`` (and ``final_info["_<key>"]``).

Like ``SyncVectorEnv``, ``autoreset_mode`` takes the enum or its value (``"NextStep"``,
``"SameStep"``); ``AutoresetMode.DISABLED`` is not supported (no partial resets).

Seeding follows Gymnasium's vector envs: ``reset(seed=s)`` (an int) seeds sub-env ``i`` like a
single view reset with ``seed=s + i``, so it reproduces ``SyncVectorEnv`` of views reset with the
same seed; ``reset(seed=[s_0, ..., s_N-1])`` seeds sub-env ``i`` like a view reset with
``seed=s_i``; a ``SeedSequence`` spawns one child per sub-env. ``seed=None`` continues every
sub-env's generator. The batched partner gets one integer seed per seeded reset (its noise is not
per sub-env: with a stochastic partner, the sub-envs equal single views only in distribution).

The observations and infos of a step are written in one compiled pass; the info arrays are views
of one field-major block. They are the caller's: a later step writes into the memory of an
earlier step's arrays only once nothing holds any of them (tested), which spares the page faults
of fresh memory every step.
"""

from __future__ import annotations

import sys

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numba import njit

from hri_games._validation import check_seed
from hri_games.envs.config import config_from_kwargs
from hri_games.envs.simulation import AGENTS, COST_TERM_KEYS, Simulation, StepResult
from hri_games.envs.spaces import action_space, observation_space, state_slices
from hri_games.envs.stages import result_columns
from hri_games.envs.views import split_seed
from hri_games.errors import NonFiniteError

__all__ = ["CoAssemblyVectorEnv"]

_INFO_FIELDS = ("x", "x_dot", "x_d", "x_d_dot", "x_h", "f_measured", "robot_stiffness",
                "human_stiffness")  # fmt: skip


_AUTORESET_MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)


def _autoreset_mode(value) -> AutoresetMode:
    """``value`` as ``SyncVectorEnv`` reads it (the enum or its value), NEXT_STEP or SAME_STEP."""
    try:
        mode = value if isinstance(value, AutoresetMode) else AutoresetMode(value)
    except (ValueError, TypeError):
        mode = None
    if mode not in _AUTORESET_MODES:
        valid = ", ".join(f"AutoresetMode.{m.name} ({m.value!r})" for m in _AUTORESET_MODES)
        raise ValueError(f"autoreset_mode must be one of {valid}, got {value!r}")
    return mode


class CoAssemblyVectorEnv(VectorEnv):
    """``num_envs`` CoAssembly views of ``agent`` with ``partner_policy`` inside (module doc).

    Args:
        num_envs: number of sub-envs ``N``.
        agent: the learner, ``"robot"`` or ``"human"``.
        partner_policy: batched SB3-style policy for the other agent.
        deterministic_partner: passed to the partner's ``predict``.
        autoreset_mode: ``AutoresetMode.NEXT_STEP`` (default) or ``SAME_STEP`` (module doc).
        **env_kwargs: the CoAssembly keyword arguments (``backend`` must be ``"point"``).
    """

    # Gymnasium declares metadata an instance attribute (of type dict), hence no ClassVar
    metadata: dict = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}  # noqa: RUF012

    def __init__(
        self, num_envs: int, agent: str, partner_policy, *, deterministic_partner: bool = True,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP, **env_kwargs,
    ) -> None:  # fmt: skip
        if isinstance(num_envs, bool) or int(num_envs) != num_envs or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if agent not in ("robot", "human"):
            raise ValueError(f"agent must be 'robot' or 'human', got {agent!r}")
        autoreset_mode = _autoreset_mode(autoreset_mode)
        if not callable(getattr(partner_policy, "predict", None)):
            raise TypeError(f"partner_policy needs a predict method, got {partner_policy!r}")
        if getattr(partner_policy, "batched", True) is False:
            raise ValueError(
                f"partner_policy {type(partner_policy).__name__} keeps per-episode state for one "
                "env only (batched = False); use gymnasium's SyncVectorEnv of single views"
            )
        config = config_from_kwargs(env_kwargs)
        if config.backend != "point":
            raise ValueError(
                f"backend: the native vector env runs 'point' only, got {config.backend!r}"
            )
        if config.render_mode is not None:
            raise ValueError("render_mode: the native vector env does not render; use a view")
        self.config, self.num_envs = config, int(num_envs)
        self.autoreset_mode = autoreset_mode
        self.metadata = {**type(self).metadata, "autoreset_mode": autoreset_mode}
        self.agent, self.partner = agent, ("human" if agent == "robot" else "robot")
        self._column = AGENTS.index(agent)  # the learner's column of the step's per-agent arrays
        self.partner_policy = partner_policy
        self.deterministic_partner = bool(deterministic_partner)
        mode = {"robot": config.robot_action, "human": config.human_action}
        self.single_observation_space = observation_space(agent, config.m)
        self.single_action_space = action_space(agent, mode[agent], config.m)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._partner_action_shape = action_space(self.partner, mode[self.partner]).shape
        self._obs_size = self.single_observation_space.shape[0]
        self._partner_obs_size = observation_space(self.partner, config.m).shape[0]
        self._sim = Simulation(config, self.num_envs)
        self._info_rows = _info_rows(config.m)
        self._info_size = self._info_rows[COST_TERM_KEYS[-1]].stop
        j, columns = self._column, result_columns(config.m)
        self._value_columns = (columns["reward"].start + j, columns["cost"].start + j,
                               columns["terms"].start + 4 * j, columns["u_mean"].start,
                               columns["f_mean"].start, columns["safety"].start)  # fmt: skip
        # a reset's values: read, then replaced by zeros (reads of every row keep the kernel's
        # loops branch-free)
        self._no_values = np.zeros((self.num_envs, columns["truncated"].stop))
        N = self.num_envs
        self._blocks = _Blocks(((N, self._obs_size), np.float32),
                               ((self._info_size, N), np.float64), ((N,), np.int64))  # fmt: skip
        self._needs_reset = np.zeros(self.num_envs, dtype=bool)
        self._episode_start = np.ones(self.num_envs, dtype=bool)
        self._partner_state = None
        self._started = False

    def reset(self, *, seed=None, options=None):
        """Reset every sub-env (seeding: module docstring); ``options`` apply to all."""
        seeds, partner_seed = self._seeds(seed)
        self._started = False  # until every sub-env is reset: a failed reset refuses to step
        for i, sub_seed in enumerate(seeds):
            self._sim.reset_env(i, sub_seed, options)
        reset_partner = getattr(self.partner_policy, "reset", None)
        if callable(reset_partner):
            reset_partner(seed=partner_seed)
        self._needs_reset[:] = False
        self._episode_start[:] = True
        self._partner_state = None
        self._started = True
        return self._outputs(None, np.zeros(self.num_envs, dtype=bool))

    def _seeds(self, seed):
        N = self.num_envs
        if seed is None:
            return [None] * N, None
        if isinstance(seed, np.random.SeedSequence):
            root = seed
            children = root.spawn(N)
        else:
            if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
                seed = [int(seed) + i for i in range(N)]  # Gymnasium's convention
            if not isinstance(seed, (list, tuple, np.ndarray)):
                raise TypeError(
                    f"seed must be an int, a list of {N} ints, a SeedSequence or None, got {seed!r}"
                )
            if len(seed) != N:
                raise ValueError(f"seed: a list needs {N} seeds (one per sub-env), got {len(seed)}")
            seed = [check_seed(s, f"seed[{i}]", sequence=False) for i, s in enumerate(seed)]
            children = [np.random.SeedSequence(int(s)) for s in seed]
            root = np.random.SeedSequence([int(s) for s in seed])
        _, partner_seed = split_seed(root.spawn(1)[0])
        return [split_seed(child)[0] for child in children], partner_seed

    def step(self, actions):
        """One control step of every sub-env (autoreset: module docstring)."""
        if not self._started:
            raise RuntimeError(
                "step() called before reset(), or after a reset or autoreset of a sub-env "
                "failed (no valid episode): call reset()"
            )
        learner = self._check(actions, self.agent, self.single_action_space.shape)
        partner_obs = np.ascontiguousarray(self._sim.state[:, : self._partner_obs_size], np.float32)
        partner_action, self._partner_state = self.partner_policy.predict(
            partner_obs, state=self._partner_state, episode_start=self._episode_start,
            deterministic=self.deterministic_partner,
        )  # fmt: skip
        partner = self._check(partner_action, self.partner, self._partner_action_shape)
        joint = (learner, partner) if self.agent == "robot" else (partner, learner)
        resetting = self._needs_reset
        result = self._sim.step(np.concatenate(joint, axis=1), active=~resetting)
        try:
            for i in np.flatnonzero(resetting):
                self._sim.reset_env(i)
        except BaseException:
            self._started = False  # that sub-env holds no valid episode
            raise
        # The step of a sub-env being reset (next-step mode) is discarded: reward 0, not done,
        # zero step infos.
        rewards = np.where(resetting, 0.0, result.reward[:, self._column])
        terminations = result.terminated & ~resetting
        truncations = result.truncated & ~resetting
        observations, infos = self._outputs(result, ~resetting)
        ended = terminations | truncations
        if self.autoreset_mode is AutoresetMode.SAME_STEP:
            self._episode_start = ended
            if ended.any():
                observations, infos = self._reset_ended(ended, observations, infos, result)
        else:
            self._episode_start = resetting.copy()
            self._needs_reset = ended
        return observations, rewards, terminations, truncations, infos

    def _reset_ended(self, ended: np.ndarray, observations: np.ndarray, infos: dict, result):
        """Same-step autoreset: reset the ``ended`` sub-envs now; their last observation and
        info go to ``final_obs`` / ``final_info`` (``SyncVectorEnv``'s keys, masks and layout)."""
        rows = np.flatnonzero(ended)
        final_obs = np.full(self.num_envs, None, dtype=object)
        for i in rows.tolist():
            final_obs[i] = observations[i]
        final_info = {}
        for key, value in infos.items():
            if not key.startswith("_"):
                final_info[key] = np.zeros_like(value)
                final_info[key][rows] = value[rows]
                final_info["_" + key] = ended.copy()
        try:
            for i in rows.tolist():
                self._sim.reset_env(i)
        except BaseException:
            self._started = False  # that sub-env holds no valid episode
            raise
        observations, infos = self._outputs(result, ~ended)  # the reset: nothing integrated yet
        infos.update(final_obs=final_obs, _final_obs=ended.copy(), final_info=final_info,
                     _final_info=ended.copy())  # fmt: skip
        return observations, infos

    def close_extras(self, **kwargs) -> None:
        # Gymnasium < 1.3 calls close() from __del__ even when __init__ raised before _sim.
        sim = getattr(self, "_sim", None)
        if sim is not None:
            sim.backend.close()

    def _check(self, actions, agent: str, shape) -> np.ndarray:
        a = np.asarray(actions, dtype=np.float64)
        want = (self.num_envs, *shape)
        if a.shape != want:
            raise ValueError(f"actions of agent {agent!r} must have shape {want}, got {a.shape}")
        if not np.isfinite(a).all():
            bad = np.flatnonzero(~np.isfinite(a).all(axis=1))
            raise NonFiniteError(
                f"actions of agent {agent!r} must be finite; sub-env(s) {bad[:10]}"
            )
        return a

    def _outputs(self, result: StepResult | None, kept: np.ndarray) -> tuple[np.ndarray, dict]:
        """The observations and the single view's info keys as batched arrays, with Gymnasium's
        ``_key`` masks; the step quantities are zero for the sub-envs not ``kept`` (those that
        were (re)set; ``result`` None: all). One compiled pass (:func:`_write_outputs`) fills
        one fresh field-major block, whose rows the info arrays view."""
        N, rows = self.num_envs, self._info_rows
        values = self._no_values if result is None else result.flat.reshape(N, -1)
        observations, fields, safety = self._blocks.take()
        _write_outputs(self._sim.state, values, kept, self._value_columns, self.config.m,
                       observations, fields, safety)  # fmt: skip
        infos = {name: fields[rows[name]].T for name in _INFO_FIELDS}
        infos.update(t=fields[rows["t"].start], engaged=fields[rows["engaged"].start])
        infos.update(u=fields[rows["u"]].T, f=fields[rows["f"]].T, cost=fields[rows["cost"].start],
                     safety=safety,
                     termination_penalty=fields[rows["termination_penalty"].start])  # fmt: skip
        infos.update((key, fields[rows[key].start]) for key in COST_TERM_KEYS)
        masks = np.ones((len(infos), N), dtype=bool)  # one block, a row per key
        for key, mask in zip(list(infos), masks, strict=True):
            infos["_" + key] = mask
        return observations, infos


class _Blocks:
    """The arrays that a step returns, as new ones, without new memory each step: a set of
    arrays is reused once nothing outside holds any of them (nor a view of them: a view holds
    its base), else a new set is made. (Fresh arrays of this size come from the system page by
    page: measured 300 page faults a step at 4096 sub-envs, about a fifth of the step.)"""

    _SETS = 3  # sets kept: a caller that keeps one step's arrays does not make every step new

    def __init__(self, *layouts) -> None:
        self._layouts = layouts
        self._sets: list[tuple[tuple[np.ndarray, ...], list[int]]] = []

    def take(self) -> tuple[np.ndarray, ...]:
        for arrays, alone in self._sets:
            if _references(arrays) == alone:
                return arrays
        arrays = tuple(np.empty(shape, dtype) for shape, dtype in self._layouts)
        # the counts of a set that nothing outside holds, taken as take() will take them
        self._sets = [(arrays, _references(arrays)), *self._sets[: self._SETS - 1]]
        return arrays


def _references(arrays: tuple[np.ndarray, ...]) -> list[int]:
    return [sys.getrefcount(a) for a in arrays]


def _info_rows(m: int) -> dict[str, slice]:
    """The rows of :meth:`CoAssemblyVectorEnv._outputs`'s field-major block: the global state's
    fields (:func:`~hri_games.envs.spaces.state_slices`), then ``u``, ``f`` ``(m,)``, ``cost``,
    ``termination_penalty`` and the :data:`COST_TERM_KEYS`."""
    rows = state_slices(m)
    start = rows["time_remaining"].stop
    for name, width in (("u", m), ("f", m), ("cost", 1), ("termination_penalty", 1),
                        *((key, 1) for key in COST_TERM_KEYS)):  # fmt: skip
        rows[name] = slice(start, start + width)
        start += width
    return rows


@njit(cache=True)
def _write_outputs(state, values, kept, columns, m, observations, fields, safety):
    """One pass over the sub-envs: ``observations`` (the first columns of ``state``, as
    float32), ``fields`` (:func:`_info_rows`: ``state`` transposed, then the step quantities of
    the learner) and ``safety``, from the state rows and the step's values ``(N, K)``
    (:func:`~hri_games.envs.stages.result_columns`). ``columns``: the start columns of the
    learner's reward, cost, terms, then of ``u_mean``, ``f_mean`` ``(m,)``, ``safety``. A
    sub-env not ``kept`` gets zero step quantities (as ``np.where(kept, value, 0)``).

    By blocks of 64 sub-envs, field after field: the rows of ``fields`` are ``N`` floats apart
    (a power of two for the usual ``N``, all in one cache set), so writing a sub-env's fields
    one after the other would evict its own lines."""
    N, S = state.shape
    reward, cost, terms, u, f, code = columns
    for i0 in range(0, N, 64):
        i1 = min(i0 + 64, N)
        for i in range(i0, i1):
            for c in range(observations.shape[1]):
                observations[i, c] = state[i, c]
        for c in range(S):
            for i in range(i0, i1):
                fields[c, i] = state[i, c]
        for a in range(m):
            for i in range(i0, i1):
                fields[S + a, i] = _kept(kept[i], values[i, u + a])
            for i in range(i0, i1):
                fields[S + m + a, i] = _kept(kept[i], values[i, f + a])
        for i in range(i0, i1):
            fields[S + 2 * m, i] = _kept(kept[i], values[i, cost])
        for i in range(i0, i1):
            fields[S + 2 * m + 1, i] = _kept(kept[i], -values[i, reward] - values[i, cost])
        for t in range(4):
            for i in range(i0, i1):
                fields[S + 2 * m + 2 + t, i] = _kept(kept[i], values[i, terms + t])
        for i in range(i0, i1):
            safety[i] = np.int64(_kept(kept[i], values[i, code]))


@njit(cache=True, inline="always")
def _kept(kept, value):
    """``np.where(kept, value, 0.0)`` for one value."""
    return value if kept else 0.0
