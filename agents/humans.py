"""Human models: passive, corrective (the paper's case-2 human) and, in human_lq.py, LQ humans.

Every model is an :class:`~hri_games.agents.base.Agent` with ``role = "human"``: it reads the
human observation ``[x, x', x_d, x_d', f_measured, x_h, x_h', engaged]`` (``7m + 1``, see
:mod:`hri_games.interface`), single ``(n,)`` or batched ``(N, n)``, and emits an action in
[-1, 1] in its ``action_mode``:

- ``"force"``: ``a = f / MAX_HUMAN_FORCE`` (f in N, clipped to +-100 N); the force is held over
  the control step, i.e. fed back only at the sample instants.
- ``"impedance"``: ``a = [offset, stiffness]`` (:func:`~hri_games.interface.
  human_impedance_to_action`): the env renders the arm ``f = K_h (p - x) - D_h x'`` with
  ``D_h = HUMAN_DAMPING_TIME K_h`` inside every physics step, so a stiff arm stays exact.

While ``engaged == 0`` the hand is off the end-effector: every model then applies no force (zero
force, zero stiffness). Randomness comes from the model's own ``numpy.random.Generator``, created
from fresh entropy and re-seeded by ``reset(seed=...)`` (``seed=None`` keeps the stream).
Models with memory (integral action, reaction delay) keep it per batch row; ``episode_start``
(SB3's argument of ``predict``) clears the rows that start a new episode.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hri_games._validation import check_positive_scalar, check_seed, per_axis
from hri_games.agents.base import Agent
from hri_games.interface import (
    HUMAN_DAMPING_TIME,
    HUMAN_OFFSET_SCALE,
    HUMAN_STIFFNESS_RANGE,
    MAX_HUMAN_FORCE,
    human_impedance_to_action,
)
from hri_games.model import ImpedanceModel, zoh_discretize

__all__ = [
    "CorrectiveHuman",
    "HumanModel",
    "PassiveHuman",
    "corrective_x",
    "sampled_damping_limit",
]

_ACTION_MODES = ("force", "impedance")


def sampled_damping_limit(mass, damping, dt: float) -> np.ndarray:
    """Largest human damping ``D_h`` (N s/m) a force fed back every ``dt`` s keeps stable.

    Exact ZOH of (1) per axis for the velocity, force ``F`` held over the step:
    ``v[k+1] = a v[k] + (1 - a)/C_d F[k]`` with ``a = exp(-C_d dt / M_d)``. Sampled damping
    ``F = -D_h v`` gives the pole ``a - (1 - a) D_h / C_d``, which leaves the unit circle at -1
    when ``D_h > C_d (1 + a)/(1 - a) = C_d coth(C_d dt / (2 M_d))``. For ``M_d = 3 g``,
    ``C_d = 10 N s/m``, ``dt = 1 ms``: ``a = 0.0357``, limit 10.74 N s/m (tends to ``2 M_d/dt``
    for short steps, to ``C_d`` for long ones). Arguments: per-axis scalars or ``(m,)`` vectors
    (kg, N s/m) and ``dt`` in s.
    """
    dt = check_positive_scalar(dt, "dt")
    M, C = np.asarray(mass, dtype=float), np.asarray(damping, dtype=float)
    if np.any(M <= 0) or np.any(C <= 0):
        raise ValueError(f"mass and damping must be > 0, got {mass} and {damping}")
    return C / np.tanh(C * dt / (2.0 * M))


def _engaged_axes(value, m: int) -> np.ndarray:
    """``engaged_axes``: None (every axis) or ``m`` booleans, at least one True."""
    if value is None:
        return np.ones(m, dtype=bool)
    arr = np.asarray(value)
    if arr.shape != (m,) or not all(isinstance(v, (bool, np.bool_)) for v in arr.tolist()):
        raise ValueError(f"engaged_axes must be None or {m} booleans (one per axis), got {value!r}")
    if not arr.any():
        raise ValueError(f"engaged_axes must engage at least one axis, got {value!r}")
    return arr.astype(bool)


@njit(cache=True, error_model="numpy")
def _outside_unit(obs, column):
    """Whether some ``obs[:, column]`` lies below 0 or above 1 (NaN does not, as in numpy's
    ``any(e < 0) or any(e > 1)``)."""
    for j in range(obs.shape[0]):  # noqa: SIM110 (a compiled loop: numba has no any(generator))
        if obs[j, column] < 0.0 or obs[j, column] > 1.0:
            return True
    return False


@njit(cache=True)
def _all_finite(obs):
    """Whether every entry of the C-contiguous ``obs`` is finite (numpy's
    ``all(isfinite(obs))``, in one loop that vectorises: 4 against numpy's 8 us at 4096 x 15)."""
    flat = obs.ravel()
    finite = True
    for k in range(flat.size):
        finite &= math.isfinite(flat[k])
    return finite


@njit(cache=True, error_model="numpy")
def _corrective_action(obs, fields, axes, stiffness, damping, extra, force_mode, constants, out):
    """:class:`CorrectiveHuman`'s law on the ``(N, n)`` observation, one row at a time, into
    ``out`` (``(N, m)`` forces or ``(N, 2 m)`` impedance actions).

    ``fields``: the start columns of ``x, x', x_h, x_h', engaged``; ``axes``: 1.0 or 0.0 per
    axis (``engaged_axes``); ``extra``: ``(N, m)`` integral force plus noise; ``constants``:
    ``(HUMAN_DAMPING_TIME, HUMAN_OFFSET_SCALE, K_min, K_max, MAX_HUMAN_FORCE)`` (arguments:
    the cache would keep an imported constant's old value). The operations are those of the
    numpy formulas in :meth:`CorrectiveHuman._act`'s history, element for element (the
    values are theirs bit for bit): ``engaged * axis``, ``x_h + T x_h' + extra / K`` or
    ``K e + D (x_h' - x') + extra``, :func:`~hri_games.interface.human_impedance_to_action`'s
    ``(p - x) / scale`` and ``2 (K_e - lo) / (hi - lo) - 1``, clipped to [-1, 1]. ``obs``
    float64, or float32 (each value read as float64: the same numbers as numpy's conversion).
    """
    damping_time, offset_scale, k_lo, k_hi, max_force = constants
    x0, v0, xh0, vh0, e0 = fields
    m = axes.shape[0]
    for j in range(obs.shape[0]):
        e = np.float64(obs[j, e0])  # (a float32 batch read as float64, as numpy converts it)
        for a in range(m):
            engaged = e * axes[a]
            x, x_h = np.float64(obs[j, x0 + a]), np.float64(obs[j, xh0 + a])
            v, v_h = np.float64(obs[j, v0 + a]), np.float64(obs[j, vh0 + a])
            if force_mode:
                f = stiffness[a] * (x_h - x)
                f = f + damping[a] * (v_h - v) + extra[j, a]
                out[j, a] = min(max(engaged * f / max_force, -1.0), 1.0)
            else:
                point = x
                if engaged > 0.0:
                    point = x_h + damping_time * v_h
                    point = point + extra[j, a] / stiffness[a]
                offset = (point - x) / offset_scale
                unit = 2.0 * (engaged * stiffness[a] - k_lo) / (k_hi - k_lo) - 1.0
                out[j, a] = min(max(offset, -1.0), 1.0)
                out[j, m + a] = min(max(unit, -1.0), 1.0)


class HumanModel(Agent):
    """Shared machinery: ``dt``, ``m``, the generator, the action encodings, per-row memory.

    Args:
        dt: control period in s (the agent acts every ``dt``).
        m: number of Cartesian axes.
    """

    role = "human"
    action_modes: tuple[str, ...] = _ACTION_MODES

    def __init__(self, *, action_mode: str = "force", dt: float = 1e-3, m: int = 2) -> None:
        super().__init__(m=m)  # sets self.m, checked
        self.dt = check_positive_scalar(dt, "dt")
        if action_mode not in self.action_modes:
            raise ValueError(
                f"{type(self).__name__}: action_mode must be one of {self.action_modes}, "
                f"got {action_mode!r}"
            )
        self.action_mode = action_mode
        self._rng = np.random.default_rng()
        self._memory: dict[str, np.ndarray] = {}

    def reset(self, *, seed: int | None = None) -> None:
        """New episode: clear the memory; an integer ``seed`` re-seeds the noise generator."""
        if check_seed(seed, sequence=False) is not None:
            self._rng = np.random.default_rng(seed)
        self._memory = {}

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """SB3 protocol; ``episode_start`` (bool per row) clears those rows' memory first."""
        if episode_start is not None and self._memory:
            starts = np.broadcast_to(np.asarray(episode_start, dtype=bool).ravel(), (self._rows,))
            for buf in self._memory.values():
                buf[..., starts, :] = 0.0
        return super().predict(observation, state, episode_start, deterministic)

    @property
    def _rows(self) -> int:
        return next(iter(self._memory.values())).shape[-2]

    def _state(self, name: str, shape: tuple[int, ...], rows: int) -> np.ndarray:
        """Per-row memory ``(*shape, rows, m)``, zero at the episode start."""
        buf = self._memory.get(name)
        if buf is None:
            buf = self._memory[name] = np.zeros((*shape, rows, self.m))
        elif buf.shape[-2] != rows:
            raise ValueError(
                f"{type(self).__name__} keeps per-row memory for {buf.shape[-2]} env(s) this "
                f"episode, got a batch of {rows}; call reset() before changing the batch size"
            )
        return buf

    def _fields(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """The fields of the float64 ``(N, n)`` observation as views (the laws only read them:
        no copies), ``engaged`` checked."""
        fields = {name: obs[..., sl] for name, sl in self.layout.slices.items()}
        engaged = fields["engaged"]
        if np.any(engaged < 0.0) or np.any(engaged > 1.0):
            raise ValueError(f"engaged must lie in [0, 1], got {engaged.ravel()}")
        return fields

    def _noise(self, std: np.ndarray, rows: int) -> np.ndarray:
        """White motor noise, one draw per axis and control step (zero std draws nothing)."""
        if not np.any(std):
            return np.zeros((rows, self.m))
        return self._rng.standard_normal((rows, self.m)) * std

    @staticmethod
    def _force_action(force: np.ndarray) -> np.ndarray:
        """Force mode: ``a = f / MAX_HUMAN_FORCE``, clipped to [-1, 1] (|f| <= 100 N)."""
        return np.clip(force / MAX_HUMAN_FORCE, -1.0, 1.0)


class PassiveHuman(HumanModel):
    """A hand that applies nothing: ``f = 0`` (force mode) or stiffness 0 (impedance mode).

    Args:
        action_mode: ``"force"`` (default) or ``"impedance"``.
        dt, m: as :class:`HumanModel` (accepted for uniformity; the model is stateless).
    """

    def _act(self, obs: np.ndarray) -> np.ndarray:
        x = self.layout.get(obs, "x")
        if self.action_mode == "force":
            return np.zeros_like(x)
        return human_impedance_to_action(x, x, 0.0)


class CorrectiveHuman(HumanModel):
    """The paper's case-2 human: a spring-damper arm pulling the end-effector along its intent.

    During the intervention (``engaged == 1``) the arm tracks the intent ``x_h`` (the
    minimum-jerk virtual path to its target P1', from the observation)::

        f = engaged (K_h (x_h - x) + D_h (x_h' - x') + f_I + w)

    with motor noise ``w`` and integral action ``f_I' = K_I (x_h - x)`` (off by default,
    ``|f_I| <= integral_limit``, reset on release). Released (``engaged == 0``): zero force.

    Per-axis engagement: ``engaged_axes`` says along which axes the hand acts. On an axis it
    leaves out the arm is compliant: no force at all (stiffness 0 in impedance mode), so the
    end-effector moves freely there. The paper's case-2 human (Sec. IV-B, Fig. 3) pulls along X
    only and leaves Y to the robot: ``engaged_axes=(True, False)``, registered as
    ``"corrective_x"``; the Y-axis force noise of Fig. 3(b, e) then belongs to the force sensor
    (the env's per-axis ``force_noise_std``), since a compliant axis applies no motor noise.

    ``action_mode="impedance"`` (default) asks the env to render this arm inside the physics
    step: stiffness ``engaged K_h`` towards the virtual point
    ``p = x_h + HUMAN_DAMPING_TIME x_h' + (f_I + w)/K_h``, so the rendered
    ``K_h (p - x) - D_h x'`` equals the law above at each instant with
    ``D_h = HUMAN_DAMPING_TIME K_h`` (the interface fixes D_h; the noise and integral force are
    moved onto the virtual point). The offset ``p - x`` is clipped to +-HUMAN_OFFSET_SCALE
    (0.1 m) per axis, K_h to HUMAN_STIFFNESS_RANGE.

    ``action_mode="force"`` computes f from the observation and holds it over the control step.

    Warning (sampled-data limit, docs/paper_notes.md): a damping fed back every ``dt`` is unstable
    above :func:`sampled_damping_limit` ``= C_d coth(C_d dt / (2 M_d))``, 10.74 N s/m for the
    paper's ``M_d = 3 g``, ``C_d = 10 N s/m`` at 1 ms (10.67 N s/m once the arm's 300 N/m spring is
    in the loop). Force mode refuses a damping at or above it, and an arm whose sampled
    spring-damper loop on model (1) alone is unstable, unless ``allow_unstable=True`` (for
    demonstrations). With the default damping ``0.02 K_h`` this refuses force-mode arms stiffer than
    about
    530 N/m at 1 ms. Impedance mode has no such limit: the env renders the arm continuously.

    Args:
        stiffness: ``K_h`` in N/m, scalar or per axis (default 300), > 0.
        damping: ``D_h`` in N s/m, scalar or per axis; default ``HUMAN_DAMPING_TIME K_h``
            (6 N s/m at 300 N/m). In impedance mode it must equal that default.
        action_mode: ``"impedance"`` (default) or ``"force"``.
        force_noise_std: std of the white motor noise ``w`` in N, per axis (default 0).
        integral_gain: ``K_I`` in N/(m s), scalar or per axis (default 0 = off).
        integral_limit: bound on ``|f_I|`` in N per axis (anti-windup, default 50).
        model: the impedance model (1) used for the force-mode stability check (default: the
            paper's ``M_d = 3e-3``, ``C_d = 10`` per axis).
        allow_unstable: skip the force-mode sampled-data check.
        engaged_axes: ``None`` (every axis, default) or one bool per axis: where the hand acts
            (class docstring); at least one axis. A compliant axis must have no motor noise.
        dt, m: control period (s) and number of axes.
    """

    def __init__(
        self,
        *,
        stiffness=300.0,
        damping=None,
        action_mode: str = "impedance",
        force_noise_std=0.0,
        integral_gain=0.0,
        integral_limit=50.0,
        model: ImpedanceModel | None = None,
        allow_unstable: bool = False,
        engaged_axes=None,
        dt: float = 1e-3,
        m: int = 2,
    ) -> None:
        super().__init__(action_mode=action_mode, dt=dt, m=m)
        self.engaged_axes = _engaged_axes(engaged_axes, self.m)
        self._axes = self.engaged_axes.astype(np.float64)  # the kernel's per-axis factor
        high = HUMAN_STIFFNESS_RANGE[1] if action_mode == "impedance" else np.inf
        self.stiffness = per_axis(stiffness, "stiffness", self.m, high=high)
        if np.any(self.stiffness <= 0.0):
            raise ValueError(f"stiffness must be > 0 on every axis, got {stiffness!r}")
        default_damping = HUMAN_DAMPING_TIME * self.stiffness
        self.damping = default_damping if damping is None else per_axis(damping, "damping", self.m)
        if action_mode == "impedance" and not np.allclose(self.damping, default_damping):
            raise ValueError(
                "damping: impedance mode renders D_h = HUMAN_DAMPING_TIME * K_h = "
                f"{default_damping} N s/m (hri_games.interface), got {damping!r}; use "
                "action_mode='force' for another damping"
            )
        self.force_noise_std = per_axis(force_noise_std, "force_noise_std", self.m)
        if np.any(self.force_noise_std[~self.engaged_axes] > 0.0):
            raise ValueError(
                f"force_noise_std {self.force_noise_std} N: a compliant axis (engaged_axes = "
                f"{self.engaged_axes.tolist()}) applies no force, motor noise included; put "
                "sensor noise on it with the env's per-axis force_noise_std instead"
            )
        self.integral_gain = per_axis(integral_gain, "integral_gain", self.m)
        self.integral_limit = per_axis(integral_limit, "integral_limit", self.m)
        self.model = ImpedanceModel.paper(self.m) if model is None else model
        if not isinstance(self.model, ImpedanceModel) or self.model.m != self.m:
            raise ValueError(f"model must be an ImpedanceModel with m = {self.m}, got {model!r}")
        if action_mode == "force" and not allow_unstable:
            self._check_sampled_stability()

    def _check_sampled_stability(self) -> None:
        """Refuse a force-mode arm that the sampling alone destabilises (class docstring)."""
        M, C = np.diag(self.model.M), np.diag(self.model.C)
        limit = sampled_damping_limit(M, C, self.dt)
        if np.any(self.damping >= limit):
            raise ValueError(
                f"damping {self.damping} N s/m: a damping fed back every dt = {self.dt} s is "
                f"unstable at or above C_d coth(C_d dt / 2 M_d) = {limit} N s/m; lower it, use "
                "action_mode='impedance', or pass allow_unstable=True"
            )
        A, B = self.model.state_space()
        Ad, Bd = zoh_discretize(A, B, self.dt)
        K = np.hstack([np.diag(self.stiffness), np.diag(self.damping)])
        rho = np.max(np.abs(np.linalg.eigvals(Ad - Bd @ K)))
        if rho >= 1.0:
            raise ValueError(
                f"stiffness {self.stiffness} N/m with damping {self.damping} N s/m: the arm "
                f"sampled every dt = {self.dt} s on model (1) is unstable (spectral radius "
                f"{rho:.6g}); lower them, use action_mode='impedance' or allow_unstable=True"
            )

    def _extra_force(self, error: np.ndarray, engaged: np.ndarray) -> np.ndarray:
        """Integral force (per-row memory, reset on release) plus motor noise, in N."""
        rows = error.shape[0]
        extra = self._noise(self.force_noise_std, rows)
        if np.any(self.integral_gain):
            f_I = self._state("integral", (), rows)
            f_I += self.integral_gain * self.dt * error
            np.clip(f_I, -self.integral_limit, self.integral_limit, out=f_I)
            f_I *= engaged > 0.0
            extra = extra + f_I
        return extra

    def _check_observation(self, observation) -> tuple[np.ndarray, bool]:
        """The base's check; a float32 ``(N, n)`` batch (a vector env's) is checked in one
        compiled pass and kept float32 (the law reads it as float64): the float64 copy and
        numpy's ``isfinite`` cost a third of a 4096-row ``predict``. The integral action's
        numpy formulas take the float64 copy."""
        if (
            type(observation) is np.ndarray
            and observation.dtype == np.float32
            and observation.ndim == 2
            and observation.shape[1] == self.observation_size
            and observation.flags.c_contiguous
            and not self.integral_gain.any()
            and _all_finite(observation)
        ):
            return observation, False
        return super()._check_observation(observation)  # (names what is wrong, if anything)

    def _act(self, obs: np.ndarray) -> np.ndarray:
        if obs.dtype != np.float32 or self.integral_gain.any():
            obs = np.ascontiguousarray(obs, dtype=np.float64)
        rows, m, sl = obs.shape[0], self.m, self.layout.slices
        if _outside_unit(obs, sl["engaged"].start):
            # raises the ValueError that names the engaged values
            self._fields(np.asarray(obs, dtype=np.float64))
        if np.any(self.integral_gain):  # the integral's memory needs the error and engagement
            get = self.layout.get
            engaged = get(obs, "engaged") * self.engaged_axes
            extra = self._extra_force(get(obs, "x_h") - get(obs, "x"), engaged)
        else:
            extra = self._noise(self.force_noise_std, rows)
        force = self.action_mode == "force"
        out = np.empty((rows, m), np.float64) if force else np.empty((rows, 2 * m), np.float32)
        fields = tuple(sl[name].start for name in ("x", "x_dot", "x_h", "x_h_dot", "engaged"))
        constants = (HUMAN_DAMPING_TIME, HUMAN_OFFSET_SCALE, *HUMAN_STIFFNESS_RANGE,
                     MAX_HUMAN_FORCE)  # fmt: skip
        _corrective_action(obs, fields, self._axes, self.stiffness, self.damping,
                           np.ascontiguousarray(extra, dtype=np.float64), force, constants,
                           out)  # fmt: skip
        return out


def corrective_x(**kwargs) -> CorrectiveHuman:
    """The case-2 human as Sec. IV-B describes it: pulls along X only, compliant along Y."""
    return CorrectiveHuman(**{"engaged_axes": (True, False), **kwargs})
