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
``seed=s_i``; a ``SeedSequence`` spawns one child per sub-env (from a copy: the same
``SeedSequence`` seeds the same episodes every time). ``seed=None`` continues every
sub-env's generator. The batched partner gets one integer seed per seeded reset (its noise is not
per sub-env: with a stochastic partner, the sub-envs equal single views only in distribution).

The observations and infos of a step are written in one compiled pass
(:mod:`hri_games.envs.vector_outputs`). They are the caller's: a later step writes into the
memory of an earlier step's arrays only once nothing holds any of them (tested).
"""

from __future__ import annotations

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from hri_games._validation import check_bool, check_count, check_options, check_seed
from hri_games.envs import stages
from hri_games.envs.config import config_from_kwargs
from hri_games.envs.simulation import AGENTS, Simulation, StepResult
from hri_games.envs.spaces import action_space, observation_space
from hri_games.envs.vector_outputs import BatchedOutputs, partner_observations
from hri_games.envs.views import spawn_unchanged, split_seed
from hri_games.errors import NonFiniteError

__all__ = ["CoAssemblyVectorEnv"]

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
        num_envs = check_count(num_envs, "num_envs")
        if agent not in ("robot", "human"):
            raise ValueError(f"agent must be 'robot' or 'human', got {agent!r}")
        autoreset_mode = _autoreset_mode(autoreset_mode)
        deterministic_partner = check_bool(deterministic_partner, "deterministic_partner")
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
        self.config, self.num_envs = config, num_envs
        self.autoreset_mode = autoreset_mode
        self.metadata = {**type(self).metadata, "autoreset_mode": autoreset_mode}
        self.agent, self.partner = agent, ("human" if agent == "robot" else "robot")
        self._column = AGENTS.index(agent)  # the learner's column of the step's per-agent arrays
        self.partner_policy = partner_policy
        self.deterministic_partner = deterministic_partner
        mode = {"robot": config.robot_action, "human": config.human_action}
        self.single_observation_space = observation_space(agent, config.m)
        self.single_action_space = action_space(agent, mode[agent], config.m)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._obs_size = self.single_observation_space.shape[0]
        self._partner_obs_size = observation_space(self.partner, config.m).shape[0]
        self._sim = Simulation(config, self.num_envs)
        # the joint action, robot then human (the simulation's layout), written by _take
        self._joint = np.zeros((self.num_envs, self._sim.robot_dim + self._sim.human_dim))
        self._action_shapes = {
            agent: ((self.num_envs, *action_space(agent, mode[agent], config.m).shape), first)
            for agent, first in (("robot", 0), ("human", self._sim.robot_dim))
        }
        self._batched = BatchedOutputs(self.num_envs, config.m, self._column, self._obs_size)
        self._needs_reset = np.zeros(self.num_envs, dtype=bool)
        self._episode_start = np.ones(self.num_envs, dtype=bool)
        self._partner_state = None
        self._started = False

    def reset(self, *, seed=None, options=None):
        """Reset every sub-env (seeding: module docstring); ``options`` apply to all."""
        check_options(options)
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
        return self._outputs(None, np.zeros(self.num_envs, dtype=bool))[:2]

    def _seeds(self, seed):
        N = self.num_envs
        if seed is None:
            return [None] * N, None
        if isinstance(seed, np.random.SeedSequence):
            # N children and the partner's, those of spawn(N) then spawn(1) on the SeedSequence,
            # from a copy: the caller's is not changed, so it seeds the same episodes again
            *children, partner_root = spawn_unchanged(seed, N + 1)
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
            partner_root = np.random.SeedSequence([int(s) for s in seed]).spawn(1)[0]
        _, partner_seed = split_seed(partner_root)
        return [split_seed(child)[0] for child in children], partner_seed

    def step(self, actions):
        """One control step of every sub-env (autoreset: module docstring)."""
        if not self._started:
            if getattr(self, "closed", False):  # as the ParallelEnv (close_extras ended it)
                raise RuntimeError("step() called after close(): make a new env")
            raise RuntimeError(
                "step() called before reset(), or after a reset or autoreset of a sub-env "
                "failed (no valid episode): call reset()"
            )
        self._take(actions, self.agent)
        partner_obs = partner_observations(self._sim.state, self._partner_obs_size)
        partner_action, self._partner_state = self.partner_policy.predict(
            partner_obs, state=self._partner_state, episode_start=self._episode_start,
            deterministic=self.deterministic_partner,
        )  # fmt: skip
        self._take(partner_action, self.partner)
        resetting = self._needs_reset
        kept = ~resetting
        result = self._sim.advance(self._joint, active=kept)  # the joint action checked
        try:
            for i in np.flatnonzero(resetting):
                self._sim.reset_env(i)
        except BaseException:
            self._started = False  # that sub-env holds no valid episode
            raise
        # The step of a sub-env being reset (next-step mode) is discarded: reward 0, not done,
        # zero step infos.
        observations, infos, rewards, terminations, truncations = self._outputs(result, kept)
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
        # the reset: nothing integrated yet
        observations, infos = self._outputs(result, ~ended)[:2]
        infos.update(final_obs=final_obs, _final_obs=ended.copy(), final_info=final_info,
                     _final_info=ended.copy())  # fmt: skip
        return observations, infos

    def close_extras(self, **kwargs) -> None:
        # Gymnasium < 1.3 calls close() from __del__ even when __init__ raised before _sim.
        self._started = False  # step() refuses from now on, reset() too (the backend's refusal)
        sim = getattr(self, "_sim", None)
        if sim is not None:
            sim.backend.close()

    def _take(self, actions, agent: str) -> None:
        """Check ``agent``'s actions (shape, finite) and copy them, as float64, into its columns
        of the joint action (one compiled pass: :func:`~hri_games.envs.stages.joint_columns`)."""
        a = np.asarray(actions)
        shape, first = self._action_shapes[agent]
        if a.dtype.kind not in "biuf":  # as the ParallelEnv (spaces.check_action_shape)
            raise ValueError(
                f"actions of agent {agent!r} must be a numeric array of shape {shape}, got "
                f"dtype {a.dtype}"
            )
        if a.dtype != np.float64 and a.dtype != np.float32:  # the copy converts these exactly
            a = np.asarray(a, dtype=np.float64)
        if a.shape != shape:
            raise ValueError(f"actions of agent {agent!r} must have shape {shape}, got {a.shape}")
        if not stages.joint_columns(a, first, self._joint):
            bad = np.flatnonzero(~np.isfinite(a).all(axis=1))
            raise NonFiniteError(
                f"actions of agent {agent!r} must be finite; sub-env(s) {bad[:10]}"
            )

    def _outputs(self, result: StepResult | None, kept: np.ndarray) -> tuple:
        """The observations, batched infos, rewards, terminations and truncations
        (:class:`~hri_games.envs.vector_outputs.BatchedOutputs`); the step quantities are zero
        for the sub-envs not ``kept`` (those that were (re)set; ``result`` None: all)."""
        return self._batched(self._sim.keep_state(), result, kept)  # infos: views of the rows
