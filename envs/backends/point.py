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
exponential has a closed form (:func:`diagonal_zoh`); a full ``M_d`` or ``C_d`` takes
``scipy.linalg.expm`` of the Van Loan block. Either way the step itself is one loop,
:func:`_advance`, compiled by numba: per env, per physics step, the forces, then ``Ad z + Bd r``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy.linalg import expm

from hri_games._validation import check_positive_scalar
from hri_games.envs.backends.base import Backend, PhysicsCommand, StepTrace
from hri_games.model import ImpedanceModel

__all__ = ["PointBackend", "diagonal_zoh"]

# The pole-pair formula of ``diagonal_zoh`` has a relative error ~ eps / (q h) (q: half the gap
# between the two real poles); below this q h the cosh/sinh form is used (no overflow there).
_POLE_GAP = 1e-3


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
def _update_diagonal(mass, damping, h, stiffness, human_damping, seen_k, seen_d, Ad, Bd):
    """Recompute ``Ad``, ``Bd`` of the envs whose total stiffness or human damping changed;
    returns the number of envs recomputed."""
    N, m = stiffness.shape
    changed = 0
    for i in range(N):
        same = True
        for a in range(m):
            same = same and stiffness[i, a] == seen_k[i, a] and human_damping[i, a] == seen_d[i, a]
        if same:
            continue
        changed += 1
        for a in range(m):
            seen_k[i, a], seen_d[i, a] = stiffness[i, a], human_damping[i, a]
            a11, a12, a21, a22, b1, b2 = _zoh_2x2(
                mass[a], damping[a] + human_damping[i, a], stiffness[i, a], h
            )
            Ad[i, a, a], Ad[i, a, m + a] = a11, a12
            Ad[i, m + a, a], Ad[i, m + a, m + a] = a21, a22
            Bd[i, a, a], Bd[i, m + a, a] = b1, b2
    return changed


@njit(cache=True)
def _advance(Ad, Bd, z, robot_force, K, human_force, point, K_h, D_h, x_d, pos, vel, u, f):
    """``n = len(x_d)`` physics steps of every env (module docstring), in place on ``z``
    ``(N, 2m)``; records each step's end state and its starting forces ``(n, N, m)``. Time is
    the outer loop, so each physics step streams through the ``(N, m)`` arrays in order."""
    n, N, m = x_d.shape
    w = 2 * m
    r = np.empty(m)
    new = np.empty(w)
    for j in range(n):
        for i in range(N):
            for a in range(m):
                x, v, target = z[i, a], z[i, m + a], x_d[j, i, a]
                f0 = human_force[i, a] + K_h[i, a] * point[i, a]  # f = f0 - K_h x - D_h x'
                u[j, i, a] = (target - x) * K[i, a] + robot_force[i, a]
                f[j, i, a] = f0 - (K_h[i, a] * x + D_h[i, a] * v)
                r[a] = K[i, a] * target + (robot_force[i, a] + f0)
            for c in range(w):  # Ad z + Bd r, summed in index order
                total = Ad[i, c, 0] * z[i, 0]
                for b in range(1, w):
                    total += Ad[i, c, b] * z[i, b]
                for b in range(m):
                    total += Bd[i, c, b] * r[b]
                new[c] = total
            for c in range(w):
                z[i, c] = new[c]
            for a in range(m):
                pos[j, i, a], vel[j, i, a] = z[i, a], z[i, m + a]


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
        if isinstance(num_envs, bool) or int(num_envs) != num_envs or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.num_envs = N = int(num_envs)
        self.diagonal = self.impedance.is_diagonal
        self._mass = np.diag(self.impedance.M).copy()
        self._damping = np.diag(self.impedance.C).copy()
        self._z = np.zeros((N, 2 * m))  # state [x; x'] per env
        # Cached discretisation for the (total stiffness, human damping) last seen per env.
        self._Ad, self._Bd = np.zeros((N, 2 * m, 2 * m)), np.zeros((N, 2 * m, m))
        self._seen_k, self._seen_d = np.full((N, m), np.nan), np.full((N, m), np.nan)
        self._buffers: dict[int, tuple[np.ndarray, ...]] = {}

    # -- state -------------------------------------------------------------------------------
    def reset(self, position, velocity, envs=None) -> None:
        """Place envs (all, or the indices ``envs``) at ``position`` with ``velocity``."""
        sel = slice(None) if envs is None else envs
        self._z[sel, : self.m] = position
        self._z[sel, self.m :] = velocity

    def position(self) -> np.ndarray:
        return self._z[:, : self.m].copy()

    def velocity(self) -> np.ndarray:
        return self._z[:, self.m :].copy()

    # -- discretisation ----------------------------------------------------------------------
    def _update_coefficients(self, stiffness: np.ndarray, human_damping: np.ndarray) -> None:
        """Refresh the cached ZOH of the envs whose total stiffness or human damping changed."""
        if self.diagonal:
            _update_diagonal(
                self._mass,
                self._damping,
                self.physics_dt,
                stiffness,
                human_damping,
                self._seen_k,
                self._seen_d,
                self._Ad,
                self._Bd,
            )
            return
        changed = np.flatnonzero(
            np.any((stiffness != self._seen_k) | (human_damping != self._seen_d), axis=1)
        )
        if changed.size:
            M, C = self.impedance.M, self.impedance.C
            Ad, Bd = full_zoh(M, C, stiffness[changed], human_damping[changed], self.physics_dt)
            self._Ad[changed], self._Bd[changed] = Ad, Bd
            self._seen_k[changed], self._seen_d[changed] = (
                stiffness[changed],
                human_damping[changed],
            )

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
        c = command
        self._update_coefficients(c.robot_stiffness + c.human_stiffness, c.human_damping)
        pos, vel, u, f = self._trace_buffers(len(x_d))
        _advance(
            self._Ad,
            self._Bd,
            self._z,
            c.robot_force,
            c.robot_stiffness,
            c.human_force,
            c.human_point,
            c.human_stiffness,
            c.human_damping,
            x_d,
            pos,
            vel,
            u,
            f,
        )
        return StepTrace(position=pos, velocity=vel, robot_force=u, human_force=f, sensed_force=f)
