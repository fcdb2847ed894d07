"""The point backend: the impedance model (1) itself, stepped exactly, natively batched.

Per physics step of length ``h`` the command of :mod:`~hri_games.envs.backends.base` is held and
``x_d`` is sampled once (zero-order hold at the physics rate). With the robot spring and the human
spring-damper moved to the left-hand side, model (1) becomes, per env and axis::

    M_d x'' + (C_d + D_h) x' + (K + K_h) x = r,    r = u_0 + f_0 + K x_d + K_h p

with ``r`` constant over the step, so the step is the exact zero-order-hold discretisation
``[x; x'] <- Ad [x; x'] + Bd r`` of a linear system: exact whatever the stiffness
(docs/paper_notes.md, "Sampled-data caution"). The forces recorded in the :class:`StepTrace` are the
force law of ``base.py`` at the start of each physics step.

Diagonal ``M_d`` and ``C_d`` (the paper's) decouple the axes into 2x2 systems whose exponential
has a closed form (:func:`diagonal_zoh`); a full ``M_d`` or ``C_d`` falls back to
``scipy.linalg.expm`` on the Van Loan block, batched over the envs. The discretisation is cached
per env and recomputed only for the envs whose stiffness or damping changed.

Batching: ``PointBackend(num_envs=None)`` speaks the ``(m,)`` shapes of the Backend contract;
``num_envs=N`` speaks ``(N, m)`` commands and ``(n, N, m)`` traces, so N envs step in one numpy
call per physics step. The trace arrays are the backend's buffers, valid until the next call.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from hri_games._validation import check_positive_scalar
from hri_games.envs.backends.base import COMMAND_FIELDS, Backend, PhysicsCommand, StepTrace
from hri_games.model import ImpedanceModel

__all__ = ["PointBackend", "diagonal_zoh"]

# The pole-pair formula of ``diagonal_zoh`` has a relative error ~ eps / (q h) (q: half the gap
# between the two real poles); below this q h the cosh/sinh form is used (no overflow there).
_POLE_GAP = 1e-3
# From this batch size on (and for one substep), ``simulate`` steps one physics step at a time.
_STEPWISE = 64


def _overdamped(mass, damping, stiffness, h):
    """ZOH coefficients from the two real poles ``lam1 >= lam2`` (``k = 0`` included)."""
    s = -0.5 * damping / mass
    q = np.sqrt(s * s - stiffness / mass)
    lam2 = s - q
    lam1 = (stiffness / mass) / lam2  # = s + q without the cancellation for small k
    gap = lam1 - lam2
    e1, e2 = np.exp(lam1 * h), np.exp(lam2 * h)
    a12 = (e1 - e2) / gap
    a11 = (lam1 * e2 - lam2 * e1) / gap
    a22 = (lam1 * e1 - lam2 * e2) / gap
    safe1 = np.where(lam1 == 0.0, 1.0, lam1)
    phi1 = np.where(lam1 == 0.0, h, np.expm1(lam1 * h) / safe1)  # int_0^h exp(lam1 t) dt
    phi2 = np.expm1(lam2 * h) / lam2
    b1 = (phi1 - phi2) / (gap * mass)
    return a11, a12, -(stiffness / mass) * a12, a22, b1, a12 / mass


def _oscillatory(mass, damping, stiffness, h):
    """ZOH coefficients ``e^{sh} [C I + S (A - s I)]`` near and beyond critical damping."""
    s = -0.5 * damping / mass
    q2 = s * s - stiffness / mass
    w = np.sqrt(np.abs(q2))
    wh = w * h
    safe_w = np.where(w == 0.0, 1.0, w)
    with np.errstate(over="ignore"):  # cosh/sinh of the oscillatory entries are discarded
        C = np.where(q2 < 0.0, np.cos(wh), np.cosh(wh))
        S = np.where(w == 0.0, h, np.where(q2 < 0.0, np.sin(wh), np.sinh(wh)) / safe_w)
    es = np.exp(s * h)
    a11 = es * (C - s * S)
    a12 = es * S
    # b1 = (1 - a11)/k cancels when k h^2/M is small (k = 0 included); |s| h and sqrt(k/M) h are
    # then small too (|q| h < _POLE_GAP here), so the Taylor series converges fast.
    small = stiffness * h * h / mass < 0.02
    b1 = np.where(small, _b1_series(s, stiffness / mass, h) / mass, 0.0)
    np.divide(1.0 - a11, stiffness, out=b1, where=~small)
    return a11, a12, -(stiffness / mass) * a12, es * (C + s * S), b1, a12 / mass


def _b1_series(s, k_over_m, h, terms: int = 24):
    """``int_0^h g`` for ``g'' = 2 s g' - (k/M) g``, ``g(0) = 0``, ``g'(0) = 1`` (Taylor)."""
    a_prev, a_cur = np.zeros_like(s), np.ones_like(s)  # Taylor coefficients a_{j-1}, a_j of g
    power = h * h
    total = 0.5 * power * a_cur
    for j in range(1, terms):
        a_prev, a_cur = a_cur, (2.0 * s * j * a_cur - k_over_m * a_prev) / ((j + 1) * j)
        power = power * h
        total = total + a_cur * power / (j + 2)
    return total


def diagonal_zoh(mass, damping, stiffness, h: float) -> tuple[np.ndarray, ...]:
    """Exact ZOH of ``mass x'' + damping x' + stiffness x = r`` per element (broadcasting).

    Returns ``(a11, a12, a21, a22, b1, b2)`` with ``[x; v] <- [[a11, a12], [a21, a22]] [x; v] +
    [b1; b2] r``; equal to :func:`hri_games.model.zoh_discretize` of the 2x2 system. Real,
    well-separated poles use ``(lam1 exp(lam2 h) - ...)/(lam1 - lam2)`` with ``expm1`` (exact
    down to ``stiffness = 0``); otherwise ``e^{sh} [C I + S (A - s I)]`` with ``C, S`` from
    ``cos``/``cosh`` and a Taylor series for ``b1`` where ``(1 - a11)/k`` would cancel.
    Needs ``mass, damping > 0``.
    """
    mass, damping, stiffness = np.broadcast_arrays(
        *(np.asarray(a, dtype=float) for a in (mass, damping, stiffness))
    )
    q2 = (0.5 * damping / mass) ** 2 - stiffness / mass
    real = (q2 > 0.0) & (np.sqrt(np.maximum(q2, 0.0)) * h >= _POLE_GAP)
    if real.all():
        return _overdamped(mass, damping, stiffness, h)
    if not real.any():
        return _oscillatory(mass, damping, stiffness, h)
    out = [np.empty(mass.shape) for _ in range(6)]
    for mask, law in ((real, _overdamped), (~real, _oscillatory)):
        for buf, value in zip(out, law(mass[mask], damping[mask], stiffness[mask], h), strict=True):
            buf[mask] = value
    return tuple(out)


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
    """Model (1) stepped exactly, for one env (``num_envs=None``) or ``N`` envs at once.

    Args:
        physics_dt: physics step ``h`` in s.
        impedance: the impedance model (1) (``M_d``, ``C_d``); default the paper's.
        num_envs: ``None`` for the ``(m,)`` shapes of the Backend contract, else ``N``.
    """

    def __init__(
        self,
        physics_dt: float = 1e-3,
        impedance: ImpedanceModel | None = None,
        num_envs: int | None = None,
    ) -> None:
        self.physics_dt = check_positive_scalar(physics_dt, "physics_dt")
        self.impedance = ImpedanceModel.paper() if impedance is None else impedance
        if not isinstance(self.impedance, ImpedanceModel):
            raise TypeError(f"impedance must be an ImpedanceModel, got {impedance!r}")
        self.m = self.impedance.m
        if num_envs is not None and (int(num_envs) != num_envs or num_envs < 1):
            raise ValueError(f"num_envs must be None or a positive integer, got {num_envs!r}")
        self.batched = num_envs is not None
        self.num_envs = 1 if num_envs is None else int(num_envs)
        self.diagonal = self.impedance.is_diagonal
        self._mass = np.diag(self.impedance.M).copy()
        self._damping = np.diag(self.impedance.C).copy()
        shape = (self.num_envs, self.m)
        # State z = [x; x'] as (2, N, m): position z[0], velocity z[1].
        self._z = np.zeros((2, *shape))
        # Cached discretisation: z <- P x + Q x' + B r with P = [a11; a21], Q = [a12; a22],
        # B = [b1; b2], each (2, N, m), for the (stiffness, damping) whose bytes are in _key.
        self._P, self._Q, self._B = (np.zeros((2, *shape)) for _ in range(3))
        self._stiffness, self._total_damping = np.full(shape, np.nan), np.full(shape, np.nan)
        self._key = (b"", b"")
        self._full: tuple[np.ndarray, np.ndarray] | None = None
        self._buffers: dict[int, tuple[np.ndarray, ...]] = {}

    # -- state -------------------------------------------------------------------------------
    def reset(self, position, velocity, envs=None) -> None:
        """Place envs (all, or the index/mask ``envs``) at ``position`` with ``velocity``."""
        sel = slice(None) if envs is None else envs
        self._z[0, sel] = position
        self._z[1, sel] = velocity

    def position(self) -> np.ndarray:
        return self._z[0].copy() if self.batched else self._z[0, 0].copy()

    def velocity(self) -> np.ndarray:
        return self._z[1].copy() if self.batched else self._z[1, 0].copy()

    # -- discretisation ----------------------------------------------------------------------
    def _update_coefficients(self, stiffness: np.ndarray, human_damping: np.ndarray) -> None:
        """Refresh the cached ZOH where the total stiffness or the human damping changed."""
        key = (stiffness.tobytes(), human_damping.tobytes())
        if key == self._key:  # the common case: fixed impedance, force modes
            return
        self._key = key
        if not self.diagonal:
            M, C = self.impedance.M, self.impedance.C
            self._full = full_zoh(M, C, stiffness, human_damping, self.physics_dt)
            return
        damping = self._damping + human_damping
        changed = (stiffness != self._stiffness) | (damping != self._total_damping)
        self._stiffness[changed], self._total_damping[changed] = (
            stiffness[changed],
            damping[changed],
        )
        mass = np.broadcast_to(self._mass, changed.shape)[changed]
        a11, a12, a21, a22, b1, b2 = diagonal_zoh(
            mass, damping[changed], stiffness[changed], self.physics_dt
        )
        for buf, top, bottom in ((self._P, a11, a21), (self._Q, a12, a22), (self._B, b1, b2)):
            buf[0][changed], buf[1][changed] = top, bottom

    def _trace_buffers(self, n: int) -> tuple[np.ndarray, ...]:
        buf = self._buffers.get(n)
        if buf is None:
            shape = (self.num_envs, self.m)
            buf = self._buffers[n] = (
                np.empty((n, 2, *shape)),  # z after each physics step
                np.empty((n, *shape)),  # robot force at each start
                np.empty((n, *shape)),  # human force at each start
                np.empty((n, 2, *shape)),  # B r of each step
                np.empty((n, *shape)),  # r of each step, then scratch
                np.empty((2, *shape)),  # scratch
                np.empty(shape),  # scratch
            )
        return buf

    # -- stepping ----------------------------------------------------------------------------
    def simulate(self, command: PhysicsCommand, x_d: np.ndarray) -> StepTrace:
        """``len(x_d)`` exact physics steps under ``command``; ``x_d`` ``(n, m)`` or ``(n, N, m)``.

        Batched commands must be full ``(N, m)`` arrays (no broadcasting, for speed).

        Small batches with several substeps: only the state update is sequential; the input
        ``r`` of every physics step (it does not depend on the state) is computed for all steps
        at once before it, and the forces at each step's start from the recorded states after
        it, each value by the same operations as :meth:`_stepwise` (so the results do not
        depend on the batch size or on the path taken).
        """
        x_d = np.asarray(x_d, dtype=float)
        n = x_d.shape[0]
        if not self.batched:
            x_d = x_d[:, None, :]
            command = PhysicsCommand(
                *(np.asarray(getattr(command, f), dtype=float)[None] for f in COMMAND_FIELDS)
            )
        K, K_h, D_h = command.robot_stiffness, command.human_stiffness, command.human_damping
        u0 = command.robot_force
        f0 = command.human_force + K_h * command.human_point  # f = f0 - K_h x - D_h x'
        r0 = u0 + f0  # constant part of r = u0 + f0 + K x_d (N)
        z_all, u, f, Br, r, tmp2, tmp = self._trace_buffers(n)
        self._update_coefficients(K + K_h, D_h)
        # Terms that are zero for the whole batch (a force mode, a released hand) are skipped
        # when there are several substeps to save: adding an exact zero changes no value, so
        # the results do not depend on the batch or on the skipping.
        spring = feed_forward = arm = True
        if n > 1:
            nonzero = np.logical_or.reduce  # the ufunc: less call overhead than ndarray.any
            spring, feed_forward = nonzero(K, axis=None), nonzero(u0, axis=None)
            arm = nonzero(K_h, axis=None) or nonzero(D_h, axis=None)
        if n == 1 or self.num_envs >= _STEPWISE:
            self._stepwise(command, x_d, (z_all, u, f, tmp2, tmp), (f0, r0),
                           (spring, feed_forward, arm))  # fmt: skip
            pos, vel = z_all[:, 0], z_all[:, 1]
            if not self.batched:
                pos, vel, u, f = (a[:, 0, :] for a in (pos, vel, u, f))
            return StepTrace(pos, vel, robot_force=u, human_force=f, sensed_force=f)
        if spring:
            np.multiply(K, x_d, out=r)
            r += r0
        else:
            r[...] = r0
        z0 = self._z
        if self.diagonal:
            np.multiply(self._B, r[:, None], out=Br)
            P, Q = self._P, self._Q
            z = z0
            for j in range(n):
                out = z_all[j]
                np.multiply(P, z[0], out=out)
                np.multiply(Q, z[1], out=tmp2)
                out += tmp2
                out += Br[j]
                z = out
        else:
            assert self._full is not None  # set with the coefficients of a non-diagonal model
            Ad, Bd = self._full
            z = z0
            for j in range(n):
                zz = np.einsum("nij,nj->ni", Ad, np.concatenate([z[0], z[1]], axis=1))
                zz += np.einsum("nij,nj->ni", Bd, r[j])
                z_all[j, 0], z_all[j, 1] = zz[:, : self.m], zz[:, self.m :]
                z = z_all[j]
        # Forces at the start of each physics step (base.py force law): from z0, then from the
        # states after the steps 0 .. n-2.
        self._forces(z0, x_d[:1], command, f0, u[:1], f[:1], (spring, feed_forward, arm))
        if n > 1:
            self._forces(z_all[:-1].transpose(1, 0, 2, 3), x_d[1:], command, f0, u[1:], f[1:],
                         (spring, feed_forward, arm))  # fmt: skip
        self._z[...] = z_all[-1]
        pos, vel = z_all[:, 0], z_all[:, 1]
        if not self.batched:
            pos, vel, u, f = (a[:, 0, :] for a in (pos, vel, u, f))
        return StepTrace(position=pos, velocity=vel, robot_force=u, human_force=f, sensed_force=f)

    def _stepwise(self, command, x_d, buffers, constants, flags) -> None:
        """:meth:`simulate` one physics step at a time, forces included: for one substep or
        large batches, where (N, m) operations that stay in cache beat fewer, larger ones."""
        z_all, u, f, tmp2, tmp = buffers
        f0, r0 = constants
        spring, feed_forward, arm = flags
        K, K_h, D_h = command.robot_stiffness, command.human_stiffness, command.human_damping
        u0 = command.robot_force
        z = self._z
        for j in range(len(x_d)):
            x, v, xd = z[0], z[1], x_d[j]
            # Forces at the start of the physics step (base.py force law).
            if spring:
                np.subtract(xd, x, out=u[j])
                u[j] *= K
                if feed_forward:
                    u[j] += u0
            else:
                u[j] = u0
            if arm:
                np.multiply(K_h, x, out=f[j])
                np.multiply(D_h, v, out=tmp)
                f[j] += tmp
                np.subtract(f0, f[j], out=f[j])
            else:
                f[j] = f0
            r = r0
            if spring:
                r = np.multiply(K, xd, out=tmp)
                r += r0
            if self.diagonal:
                out = z_all[j]
                np.multiply(self._P, x, out=out)
                np.multiply(self._Q, v, out=tmp2)
                out += tmp2
                np.multiply(self._B, r, out=tmp2)
                out += tmp2
            else:
                assert self._full is not None  # set with the coefficients of a non-diagonal model
                Ad, Bd = self._full
                zz = np.einsum("nij,nj->ni", Ad, np.concatenate([x, v], axis=1))
                zz += np.einsum("nij,nj->ni", Bd, r)
                z_all[j, 0], z_all[j, 1] = zz[:, : self.m], zz[:, self.m :]
            z = z_all[j]
        self._z[...] = z

    @staticmethod
    def _forces(z, x_d, command, f0, u, f, flags) -> None:
        """``u``, ``f`` ``(T, N, m)`` at the states ``z`` ``(2, T, N, m)`` (or ``(2, N, m)``)."""
        spring, feed_forward, arm = flags
        x, v = z[0], z[1]
        if spring:
            np.subtract(x_d, x, out=u)
            u *= command.robot_stiffness
            if feed_forward:
                u += command.robot_force
        else:
            u[...] = command.robot_force
        if arm:
            np.multiply(command.human_stiffness, x, out=f)
            f += command.human_damping * v
            np.subtract(f0, f, out=f)
        else:
            f[...] = f0
