"""The point backend: the impedance model (1) itself, stepped exactly, for a batch of ``N`` envs.

Per physics step of length ``h`` the command of :mod:`~hri_games.envs.backends.base` is held and
``x_d`` is sampled once (zero-order hold at the physics rate). With the robot spring and the human
spring-damper moved to the left-hand side, model (1) becomes, per env::

    M_d x'' + (C_d + D_h) x' + (K + K_h) x = r,    r = u_0 + f_0 + K x_d + K_h p

with ``r`` constant over the step, so the step is the exact zero-order-hold discretisation
``z <- Ad z + Bd r`` (``z = [x; x']``) of a linear system: exact whatever the stiffness
(docs/paper_notes.md, "Sampled-data caution"). The forces recorded in the :class:`StepTrace` are the
force law of ``base.py`` at the start of each physics step.

``Ad`` and ``Bd`` are cached per env and recomputed only for the envs whose stiffness or damping
changed. Diagonal ``M_d`` and ``C_d`` (the paper's) decouple the axes into 2x2 systems whose
exponential has a closed form (:func:`diagonal_zoh`); a full ``M_d`` or ``C_d`` couples the axes
and takes ``scipy.linalg.expm`` of the Van Loan block. The step is compiled by numba (with
numpy's error model: a division by zero gives inf or NaN, as numpy would, not an exception).
:meth:`PointBackend.simulate` steps env after env: with a diagonal model :func:`discretise_env`
refreshes the axes whose stiffness or damping changed (:func:`discretise_axis` per axis), then
:func:`advance_env` takes the physics steps (per step, per axis, :func:`physics_sample`: the
forces of ``base.py``, then the exact map); :func:`_advance_coupled` steps the coupled case.
Each env's state and cached coefficients are one record (:func:`physics_dtype`), so the
simulation's compiled control step of a diagonal model
(:func:`~hri_games.envs.stages.point_step`, in lockstep over blocks of envs:
:mod:`hri_games.envs.lanes`) calls :func:`discretise_axis` and :func:`physics_sample` on the
records without going through :meth:`simulate`; a full ``M_d`` or ``C_d`` takes the
simulation's other path, through :meth:`simulate`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy.linalg import expm

from hri_games._validation import check_count, check_positive_scalar
from hri_games.envs.backends.base import COMMAND_FIELDS, Backend, PhysicsCommand, StepTrace
from hri_games.model import ImpedanceModel

__all__ = [
    "PointBackend",
    "advance_env",
    "axis_map",
    "diagonal_zoh",
    "discretise_axis",
    "discretise_env",
    "physics_dtype",
    "physics_sample",
]

# The pole-pair formula of ``diagonal_zoh`` has a relative error ~ eps / (q h) (q: half the gap
# between the two real poles); below this q h the cosh/sinh form is used (no overflow there).
_POLE_GAP = 1e-3


@njit(cache=True, error_model="numpy")
def _b1_series(s, k_over_m, h):
    """``int_0^h g`` for ``g'' = 2 s g' - (k/M) g``, ``g(0) = 0``, ``g'(0) = 1`` (Taylor, 24
    terms)."""
    a_prev, a_cur = 0.0, 1.0  # Taylor coefficients a_{j-1}, a_j of g
    power = h * h
    total = 0.5 * power * a_cur
    for j in range(1, 24):
        a_prev, a_cur = a_cur, (2.0 * s * j * a_cur - k_over_m * a_prev) / ((j + 1) * j)
        power = power * h
        total = total + a_cur * power / (j + 2)
    return total


@njit(cache=True, error_model="numpy")
def _zoh_2x2(mass, damping, stiffness, h):
    """Exact ZOH ``(a11, a12, a21, a22, b1, b2)`` of ``mass x'' + damping x' + stiffness x = r``.

    Real, well-separated poles ``lam1 >= lam2``: ``(lam1 exp(lam2 h) - ...)/(lam1 - lam2)``
    with ``expm1`` (exact down to ``stiffness = 0``). Otherwise ``e^{sh} [C I + S (A - s I)]``
    with ``C, S`` from ``cos``/``cosh``, and a Taylor series for ``b1`` where ``(1 - a11)/k``
    would cancel.
    """
    s = -0.5 * damping / mass
    q2 = s * s - stiffness / mass
    if q2 > 0.0 and math.sqrt(q2) * h >= _POLE_GAP:
        q = math.sqrt(q2)
        lam2 = s - q
        lam1 = (stiffness / mass) / lam2  # = s + q without the cancellation for small k
        gap = lam1 - lam2
        e1, e2 = math.exp(lam1 * h), math.exp(lam2 * h)
        a12 = (e1 - e2) / gap
        a11 = (lam1 * e2 - lam2 * e1) / gap
        a22 = (lam1 * e1 - lam2 * e2) / gap
        phi1 = h if lam1 == 0.0 else math.expm1(lam1 * h) / lam1  # int_0^h exp(lam1 t) dt
        phi2 = math.expm1(lam2 * h) / lam2
        b1 = (phi1 - phi2) / (gap * mass)
        return a11, a12, -(stiffness / mass) * a12, a22, b1, a12 / mass
    w = math.sqrt(abs(q2))
    wh = w * h
    if q2 < 0.0:
        C, S = math.cos(wh), (h if w == 0.0 else math.sin(wh) / w)
    else:
        C, S = math.cosh(wh), (h if w == 0.0 else math.sinh(wh) / w)
    es = math.exp(s * h)
    a11 = es * (C - s * S)
    a12 = es * S
    # b1 = (1 - a11)/k cancels when k h^2/M is small (k = 0 included); |s| h and sqrt(k/M) h are
    # then small too (|q| h < _POLE_GAP here), so the Taylor series converges fast.
    if stiffness * h * h / mass < 0.02:
        b1 = _b1_series(s, stiffness / mass, h) / mass
    else:
        b1 = (1.0 - a11) / stiffness
    return a11, a12, -(stiffness / mass) * a12, es * (C + s * S), b1, a12 / mass


@njit(cache=True, error_model="numpy")
def _diagonal_zoh_flat(mass, damping, stiffness, h, out):
    for e in range(mass.size):
        coefficients = _zoh_2x2(mass[e], damping[e], stiffness[e], h)
        for c in range(6):
            out[c, e] = coefficients[c]


def diagonal_zoh(mass, damping, stiffness, h: float) -> tuple[np.ndarray, ...]:
    """Exact ZOH of ``mass x'' + damping x' + stiffness x = r`` per element (broadcasting).

    Returns ``(a11, a12, a21, a22, b1, b2)`` with ``[x; v] <- [[a11, a12], [a21, a22]] [x; v] +
    [b1; b2] r``; equal to :func:`hri_games.model.zoh_discretize` of the 2x2 system. Needs
    ``mass, damping > 0``.
    """
    arrays = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (mass, damping, stiffness)))
    shape = arrays[0].shape
    mass, damping, stiffness = (np.ascontiguousarray(a).ravel() for a in arrays)
    out = np.empty((6, mass.size))
    _diagonal_zoh_flat(mass, damping, stiffness, float(h), out)
    return tuple(row.reshape(shape) for row in out)


def physics_dtype(m: int) -> np.dtype:
    """One env's record of the point backend: its state and its cached discretisation.

    ``x``, ``v``: position and velocity; ``mass``, ``damping``: the diagonal of ``M_d``, ``C_d``;
    ``P``, ``Q``, ``B`` ``(2, m)``: the per-axis ZOH ``x <- P[0] x + Q[0] x' + B[0] r``,
    ``x' <- P[1] x + Q[1] x' + B[1] r`` for the total stiffness ``seen_k`` and human damping
    ``seen_d`` last seen (NaN: none yet). A record array of these is one numba argument.
    """
    f8 = np.float64
    axes, pair = (m,), (2, m)
    return np.dtype(
        [("x", f8, axes), ("v", f8, axes), ("mass", f8, axes), ("damping", f8, axes),
         ("P", f8, pair), ("Q", f8, pair), ("B", f8, pair), ("seen_k", f8, axes),
         ("seen_d", f8, axes)],
        align=True,
    )  # fmt: skip


@njit(cache=True, inline="always", error_model="numpy")
def discretise_env(env, command, h):
    """Recompute the ZOH of the axes of one env (a :func:`physics_dtype` record) whose total
    stiffness ``K + K_h`` or human damping ``D_h`` changed since the last call; ``command``
    ``(6, m)`` holds the env's :class:`PhysicsCommand` fields in order."""
    for a in range(command.shape[1]):
        discretise_axis(env, a, command[1, a] + command[4, a], command[5, a], h)


@njit(cache=True, inline="always", error_model="numpy")
def discretise_axis(env, a, stiffness, D_h, h):
    """:func:`discretise_env` for axis ``a``: its ZOH recomputed if the total ``stiffness``
    ``K + K_h`` or the human damping ``D_h`` changed since the last call (the compiled control
    step's lockstep form calls it too: :mod:`hri_games.envs.lanes`)."""
    if stiffness == env.seen_k[a] and D_h == env.seen_d[a]:
        return
    env.seen_k[a], env.seen_d[a] = stiffness, D_h
    a11, a12, a21, a22, b1, b2 = _zoh_2x2(env.mass[a], env.damping[a] + D_h, stiffness, h)
    env.P[0, a], env.Q[0, a], env.B[0, a] = a11, a12, b1
    env.P[1, a], env.Q[1, a], env.B[1, a] = a21, a22, b2


@njit(cache=True, inline="always", error_model="numpy")
def advance_env(env, command, x_d, row, column, trace):
    """``n`` physics steps of one env of a diagonal model: every axis its own 2x2 system.
    ``command`` ``(6, m)`` (the :class:`PhysicsCommand` fields); step ``j`` samples
    ``x_d[row + j, column]``; ``env.x``, ``env.v`` advance in place; ``trace`` ``(4, n, m)``
    records each step's end position and velocity and its starting forces ``u``, ``f``. (The
    state and coefficients are locals over the steps: the compiler cannot tell that the trace's
    stores leave the record alone, and would reload them every step.)"""
    x, v = env.x, env.v
    for a in range(x.shape[0]):
        axis = axis_map(env, command, a)
        xe, ve = x[a], v[a]
        for j in range(trace.shape[1]):
            u, f, xe, ve = physics_sample(axis, xe, ve, x_d[row + j, column, a])
            trace[0, j, a], trace[1, j, a], trace[2, j, a], trace[3, j, a] = xe, ve, u, f
        x[a], v[a] = xe, ve


@njit(cache=True, inline="always")
def axis_map(env, command, a):
    """Axis ``a``'s constants over a control step, as one tuple of scalars (the compiler keeps
    them in registers; it would reload record fields after every store to a trace or result):
    ``(p0, q0, b0, p1, q1, b1)`` the ZOH rows, then ``K``, the robot force, ``f0 = f_h + K_h p``
    (the human force is ``f0 - K_h x - D_h x'``), ``K_h``, ``D_h``."""
    robot_force, K, human_force = command[0, a], command[1, a], command[2, a]
    point, K_h, D_h = command[3, a], command[4, a], command[5, a]
    P, Q, B = env.P, env.Q, env.B
    return (P[0, a], Q[0, a], B[0, a], P[1, a], Q[1, a], B[1, a], K, robot_force,
            human_force + K_h * point, K_h, D_h)  # fmt: skip


@njit(cache=True, inline="always")
def physics_sample(axis, xe, ve, target):
    """One physics step of one axis (:func:`axis_map`'s ``axis``) from ``xe``, ``ve`` with
    ``x_d = target`` held: ``(u, f, x, x')``, the starting forces of ``base.py`` and the state
    at the step's end (the exact map)."""
    p0, q0, b0, p1, q1, b1, K, robot_force, f0, K_h, D_h = axis
    u = (target - xe) * K + robot_force
    f = f0 - (K_h * xe + D_h * ve)
    r = K * target + (robot_force + f0)
    return u, f, p0 * xe + q0 * ve + b0 * r, p1 * xe + q1 * ve + b1 * r


@njit(cache=True, error_model="numpy")
def _simulate_diagonal(envs, h, command, x_d, pos, vel, u, f):
    """:meth:`PointBackend.simulate` of a diagonal model: the two stages per env; ``command``
    ``(6, N, m)``, ``x_d`` and the trace fields ``(n, N, m)``."""
    n, N, m = x_d.shape
    own, trace = np.empty((6, m)), np.empty((4, n, m))
    for i in range(N):
        own[:] = command[:, i]
        discretise_env(envs[i], own, h)
        advance_env(envs[i], own, x_d, 0, i, trace)
        pos[:, i], vel[:, i], u[:, i], f[:, i] = trace[0], trace[1], trace[2], trace[3]


@njit(cache=True, error_model="numpy")
def _advance_coupled(Ad, Bd, x, v, robot_force, K, human_force, point, K_h, D_h, x_d, pos,
                     vel, u, f):  # fmt: skip
    """As :func:`advance_env` for a full ``M_d`` or ``C_d``, for every env: per env,
    ``z = [x; x']`` steps by ``z <- Ad z + Bd r`` with ``Ad`` ``(N, 2m, 2m)``, ``Bd``
    ``(N, 2m, m)``; arrays are ``(N, m)`` and ``(n, N, m)``."""
    n, N, m = x_d.shape
    z, r = np.empty(2 * m), np.empty(m)
    for j in range(n):
        for i in range(N):
            for a in range(m):
                z[a], z[m + a], target = x[i, a], v[i, a], x_d[j, i, a]
                f0 = human_force[i, a] + K_h[i, a] * point[i, a]
                u[j, i, a] = (target - x[i, a]) * K[i, a] + robot_force[i, a]
                f[j, i, a] = f0 - (K_h[i, a] * x[i, a] + D_h[i, a] * v[i, a])
                r[a] = K[i, a] * target + (robot_force[i, a] + f0)
            for c in range(2 * m):  # Ad z + Bd r, summed in index order
                total = Ad[i, c, 0] * z[0]
                for b in range(1, 2 * m):
                    total += Ad[i, c, b] * z[b]
                for b in range(m):
                    total += Bd[i, c, b] * r[b]
                if c < m:
                    x[i, c] = pos[j, i, c] = total
                else:
                    v[i, c - m] = vel[j, i, c - m] = total


def full_zoh(mass, damping, stiffness, human_damping, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Batched Van Loan ZOH for full ``M_d``, ``C_d``: ``(Ad (N, 2m, 2m), Bd (N, 2m, m))``.

    ``stiffness`` and ``human_damping`` are ``(N, m)`` diagonals added to the model's matrices.
    """
    N, m = stiffness.shape
    Minv = np.linalg.inv(mass)
    block = np.zeros((N, 3 * m, 3 * m))
    block[:, :m, m : 2 * m] = np.eye(m)
    block[:, m : 2 * m, :m] = -Minv[None] * stiffness[:, None, :]
    block[:, m : 2 * m, m : 2 * m] = -Minv[None] @ (damping[None] + _diag(human_damping))
    block[:, m : 2 * m, 2 * m :] = Minv
    E = expm(block * h)
    return E[:, : 2 * m, : 2 * m], E[:, : 2 * m, 2 * m :]


def _diag(v: np.ndarray) -> np.ndarray:
    out = np.zeros((*v.shape, v.shape[-1]))
    idx = np.arange(v.shape[-1])
    out[..., idx, idx] = v
    return out


class PointBackend(Backend):
    """Model (1) stepped exactly for ``N`` envs at once: ``(N, m)`` commands, ``(n, N, m)``
    traces (the trace arrays are the backend's buffers, valid until the next call).

    Args:
        physics_dt: physics step ``h`` in s.
        impedance: the impedance model (1) (``M_d``, ``C_d``); default the paper's.
        num_envs: batch size ``N``.
    """

    def __init__(
        self,
        physics_dt: float = 1e-3,
        impedance: ImpedanceModel | None = None,
        num_envs: int = 1,
    ) -> None:
        self.physics_dt = check_positive_scalar(physics_dt, "physics_dt")
        self.impedance = ImpedanceModel.paper() if impedance is None else impedance
        if not isinstance(self.impedance, ImpedanceModel):
            raise TypeError(f"impedance must be an ImpedanceModel, got {impedance!r}")
        self.m = m = self.impedance.m
        self.num_envs = N = check_count(num_envs, "num_envs")
        self.diagonal = self.impedance.is_diagonal
        # Each env's state and cached discretisation (physics_dtype), read by field where it
        # is needed (a field view kept as an attribute would not survive a copy: pickle copies
        # a view as an array of its own).
        self.envs = np.zeros(N, physics_dtype(m))
        self.envs["mass"] = np.diag(self.impedance.M)
        self.envs["damping"] = np.diag(self.impedance.C)
        self.envs["seen_k"] = self.envs["seen_d"] = np.nan
        # A full M_d or C_d: the coupled maps per env, for the stiffness and damping last seen.
        self._Ad, self._Bd = np.zeros((N, 2 * m, 2 * m)), np.zeros((N, 2 * m, m))
        self._buffers: dict[int, tuple[np.ndarray, ...]] = {}

    _closed = False  # set by close(): a class default (instances pickled before it load open)

    # -- state -------------------------------------------------------------------------------
    def reset(self, position, velocity, envs=None) -> None:
        """Place envs (all, or the indices ``envs``) at ``position`` with ``velocity``; refused
        after :meth:`close`, as by the kuka backend (a closed env is done on both)."""
        if self._closed:
            raise RuntimeError(
                "reset() on a closed point backend (env.close() was called): make a new env"
            )
        sel = slice(None) if envs is None else envs
        self.envs["x"][sel] = position
        self.envs["v"][sel] = velocity

    def position(self) -> np.ndarray:
        return self.envs["x"].copy()

    def velocity(self) -> np.ndarray:
        return self.envs["v"].copy()

    def close(self) -> None:
        """Nothing to release; later resets are refused (see :meth:`reset`). Harmless twice."""
        self._closed = True

    # -- discretisation ----------------------------------------------------------------------
    def _update_full(self, stiffness: np.ndarray, human_damping: np.ndarray) -> None:
        """Refresh the cached Van Loan maps of the envs whose total stiffness or human damping
        changed (full ``M_d`` or ``C_d``)."""
        seen_k, seen_d = self.envs["seen_k"], self.envs["seen_d"]  # views: written below
        changed = np.flatnonzero(np.any((stiffness != seen_k) | (human_damping != seen_d), axis=1))
        if changed.size:
            M, C = self.impedance.M, self.impedance.C
            Ad, Bd = full_zoh(M, C, stiffness[changed], human_damping[changed], self.physics_dt)
            self._Ad[changed], self._Bd[changed] = Ad, Bd
            seen_k[changed], seen_d[changed] = stiffness[changed], human_damping[changed]

    def _trace_buffers(self, n: int) -> tuple[np.ndarray, ...]:
        buffers = self._buffers.get(n)
        if buffers is None:
            shape = (n, self.num_envs, self.m)
            buffers = self._buffers[n] = tuple(np.empty(shape) for _ in range(4))
        return buffers

    # -- stepping ----------------------------------------------------------------------------
    def simulate(self, command: PhysicsCommand, x_d: np.ndarray) -> StepTrace:
        """``len(x_d)`` exact physics steps under ``command`` (``(N, m)`` fields); ``x_d`` is
        ``(n, N, m)``."""
        shape = (self.num_envs, self.m)
        fields = []
        for name in COMMAND_FIELDS:
            value = np.ascontiguousarray(getattr(command, name), dtype=np.float64)
            if value.shape != shape:
                raise ValueError(f"command.{name} must have shape {shape}, got {value.shape}")
            fields.append(value)
        K, K_h, D_h = fields[1], fields[4], fields[5]
        x_d = np.ascontiguousarray(x_d, dtype=np.float64)
        if x_d.ndim != 3 or x_d.shape[1:] != shape:
            raise ValueError(f"x_d must have shape (n, {shape[0]}, {shape[1]}), got {x_d.shape}")
        trace = self._trace_buffers(len(x_d))
        if self.diagonal:
            _simulate_diagonal(self.envs, self.physics_dt, np.stack(fields), x_d, *trace)
        else:
            self._update_full(K + K_h, D_h)
            envs = self.envs
            _advance_coupled(self._Ad, self._Bd, envs["x"], envs["v"], *fields, x_d, *trace)
        pos, vel, u, f = trace
        return StepTrace(position=pos, velocity=vel, robot_force=u, human_force=f, sensed_force=f)
