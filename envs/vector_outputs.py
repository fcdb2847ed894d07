"""The native vector env's observations and batched infos of a step, in one compiled pass.

:class:`BatchedOutputs` writes the learner's observations and every info key of a single view,
batched (Gymnasium's vector-env infos, each with its ``_key`` mask), from the simulation's state
rows and a step's result records. The infos of state fields (``x``, ``t``, ...) are views of
the state rows themselves (columns of the ``(N, size)`` rows: no copy, and the simulation never
writes rows it has handed out, :meth:`~hri_games.envs.simulation.Simulation.keep_state`); the
step quantities (``u``, ``cost``, ...) are views of one field-major block (a row per field),
written by :func:`_write_outputs` sub-env after sub-env with the observations. Their
memory is reused (:class:`_Blocks`) once nothing outside holds any of a step's arrays, which
spares the page faults of fresh memory every step.
"""

from __future__ import annotations

import sys

import numpy as np
from numba import njit

from hri_games.envs.simulation import COST_TERM_KEYS, StepResult
from hri_games.envs.spaces import state_slices
from hri_games.envs.stages import AGENTS, result_column, result_columns

__all__ = ["BatchedOutputs", "partner_observations"]

_PAD = 8  # floats after each row of the step block: one cache line (_write_outputs)
_INFO_FIELDS = ("x", "x_dot", "x_d", "x_d_dot", "x_h", "f_measured", "robot_stiffness",
                "human_stiffness")  # fmt: skip


class BatchedOutputs:
    """The outputs of ``num_envs`` sub-envs whose learner is agent ``column`` (``AGENTS``
    order), its observation the first ``obs_size`` entries of a state row."""

    def __init__(self, num_envs: int, m: int, column: int, obs_size: int) -> None:
        self._N, self._m = num_envs, m
        self._columns_of = state_slices(m)  # the state rows' columns
        self._rows = rows = _step_rows(m)
        size = rows[COST_TERM_KEYS[-1]].stop
        # _write_outputs' layout: the rows it writes (the terms' consecutive, in TERMS order)
        self._row_starts = (rows["u"].start, rows["f"].start, rows["cost"].start,
                            rows["termination_penalty"].start, rows[COST_TERM_KEYS[0]].start,
                            len(COST_TERM_KEYS))  # fmt: skip
        # _write_outputs' columns: the learner's reward, cost and first term, then the shared
        columns, learner = result_columns(m), AGENTS[column]
        own = [result_column(columns, name, learner) for name in ("reward", "cost", "terms")]
        shared = ("u_mean", "f_mean", "safety", "terminated", "truncated")
        self._columns = (*own, *(result_column(columns, name) for name in shared))
        # a reset's values: read, then replaced by zeros (reads of every row keep the kernel's
        # loops branch-free)
        self._no_values = np.zeros((num_envs, columns["truncated"].stop))
        # the step block's rows padded by a cache line (_write_outputs)
        self._blocks = _Blocks(((num_envs, obs_size), np.float32),
                               ((size, num_envs + _PAD), np.float64),
                               ((num_envs,), np.int64))  # fmt: skip

    def __call__(self, state: np.ndarray, result: StepResult | None, kept: np.ndarray):
        """``(observations, infos, rewards, terminations, truncations)`` from the state rows and
        the step's ``result`` (the learner's reward; ``terminated``, ``truncated`` as bool); the
        step quantities are zero (False) for the sub-envs not ``kept`` (``result`` None: all).
        The infos of state fields are views of ``state`` (the caller must not write it again);
        the last three are new arrays every call (small: their memory comes from the heap)."""
        N, rows, columns = self._N, self._rows, self._columns_of
        values = self._no_values if result is None else result.flat.reshape(N, -1)
        observations, padded, safety = self._blocks.take()
        # a view: the infos' views of it hold the padded block, reused once nothing holds it
        fields = padded[:, :N]
        rewards = np.empty(N)
        terminations, truncations = np.empty(N, np.bool_), np.empty(N, np.bool_)
        _write_outputs(state, values, kept, self._columns, self._row_starts, self._m,
                       observations, fields, safety, rewards, terminations,
                       truncations)  # fmt: skip
        infos = {name: state[:, columns[name]] for name in _INFO_FIELDS}
        infos.update(t=state[:, columns["t"].start], engaged=state[:, columns["engaged"].start])
        infos.update(u=fields[rows["u"]].T, f=fields[rows["f"]].T, cost=fields[rows["cost"].start],
                     safety=safety,
                     termination_penalty=fields[rows["termination_penalty"].start])  # fmt: skip
        infos.update((key, fields[rows[key].start]) for key in COST_TERM_KEYS)
        masks = np.ones((len(infos), N), dtype=bool)  # one block, a row per key
        for key, mask in zip(list(infos), masks, strict=True):
            infos["_" + key] = mask
        return observations, infos, rewards, terminations, truncations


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


def _step_rows(m: int) -> dict[str, slice]:
    """The rows of :class:`BatchedOutputs`' field-major block of step quantities: ``u``, ``f``
    ``(m,)``, ``cost``, ``termination_penalty`` and the :data:`COST_TERM_KEYS`."""
    rows, start = {}, 0
    for name, width in (("u", m), ("f", m), ("cost", 1), ("termination_penalty", 1),
                        *((key, 1) for key in COST_TERM_KEYS)):  # fmt: skip
        rows[name] = slice(start, start + width)
        start += width
    return rows


@njit(cache=True)
def _write_outputs(state, values, kept, columns, rows, m, observations, fields, safety, rewards,
                   terminations, truncations):  # fmt: skip
    """One pass over the sub-envs: ``observations`` (the first columns of ``state``, as
    float32), ``fields`` (:func:`_step_rows`: the step quantities of the learner), ``safety``,
    the learner's ``rewards`` and the bool ``terminations`` and ``truncations``, from the state
    rows and the step's values ``(N, K)`` (:func:`~hri_games.envs.stages.result_columns`).
    ``columns``: the start columns of the learner's reward, cost, terms, then of ``u_mean``,
    ``f_mean`` ``(m,)``, ``safety``, ``terminated``, ``truncated``; ``rows``: the first rows of
    ``fields``' ``u``, ``f`` ``(m,)``, ``cost``, ``termination_penalty`` and cost terms, then
    the number of terms. A sub-env not ``kept`` gets zero step quantities (as
    ``np.where(kept, value, 0)``; False as ``value & kept``).

    Sub-env after sub-env, its values read in order. The rows of ``fields`` are ``N + _PAD``
    floats apart: ``N`` apart (a power of two for the usual ``N``) they would all fall in one
    cache set, and writing a sub-env's fields one after the other would evict the lines the
    next sub-envs write (padded: 55 against 95 us at 4096 sub-envs, the earlier field-by-field
    pass by blocks of 64 sub-envs)."""
    reward, cost, terms, u, f, code, terminated, truncated = columns
    u_row, f_row, cost_row, penalty_row, terms_row, n_terms = rows
    for i in range(state.shape[0]):
        k = kept[i]
        for c in range(observations.shape[1]):
            observations[i, c] = state[i, c]
        for a in range(m):
            fields[u_row + a, i] = _kept(k, values[i, u + a])
            fields[f_row + a, i] = _kept(k, values[i, f + a])
        fields[cost_row, i] = _kept(k, values[i, cost])
        fields[penalty_row, i] = _kept(k, -values[i, reward] - values[i, cost])
        for t in range(n_terms):
            fields[terms_row + t, i] = _kept(k, values[i, terms + t])
        safety[i] = np.int64(_kept(k, values[i, code]))
        rewards[i] = _kept(k, values[i, reward])
        terminations[i] = k and values[i, terminated] != 0.0
        truncations[i] = k and values[i, truncated] != 0.0


@njit(cache=True)
def partner_observations(state, size):
    """The partner's observations: the first ``size`` columns of the state rows, as a new
    float32 ``(N, size)`` array: the values of ``np.ascontiguousarray(state[:, :size],
    np.float32)`` (without its overflow warning) in 60% of its time (18 against 30 us at 4096
    envs: numpy's cast loops over rows of a dozen values)."""
    out = np.empty((state.shape[0], size), np.float32)
    for i in range(state.shape[0]):
        for c in range(size):
            out[i, c] = state[i, c]
    return out


@njit(cache=True, inline="always")
def _kept(kept, value):
    """``np.where(kept, value, 0.0)`` for one value."""
    return value if kept else 0.0
