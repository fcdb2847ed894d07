"""The per-step update laws of the adaptive optimal controller (Li et al., IROS 2015, III-B, IV).

:class:`AdaptiveLaw` holds the controller's memory (critic weights ``W`` and cost weights
``theta``) and runs one control step in plain Python floats, one axis at a time: with m = 2 and
l = 10 the arrays are so small that numpy's per-call overhead would dominate (the perf suite's
target: <= 20 us per step, :mod:`hri_games.benchmarks.perf`). :class:`AdaptiveConfig` names every
reading of the paper that docs/paper_notes.md lists as ambiguous; its defaults are the literal
reading, :meth:`AdaptiveConfig.robust` the stabilised variant. The equations, line by line, are
mapped in :mod:`hri_games.agents.adaptive`.

:func:`fast_loop_jacobian` linearises the fast loop (cost weight ``R1_hat`` <-> velocity) of one
axis about a quasi-static operating point, through this very code, and
:func:`literal_fast_eigenvalue` is the closed form of docs/paper_notes.md ("Known fragility").
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass

import numpy as np

from hri_games._validation import check_positive_scalar
from hri_games.cost import QuadraticCost
from hri_games.model import ImpedanceModel

# One axis of the paper's Section IV-A model and weights (the defaults of the analyses below).
_PAPER_MODEL = ImpedanceModel.paper(1)
_PAPER_COST = QuadraticCost.paper(1)
_PAPER_MASS = float(_PAPER_MODEL.mass[0, 0])
_PAPER_DAMPING = float(_PAPER_MODEL.damping[0, 0])
_PAPER_R1 = float(_PAPER_COST.R1[0, 0])

__all__ = [
    "RENAMED_OPTIONS",
    "AdaptiveConfig",
    "AdaptiveLaw",
    "fast_loop_jacobian",
    "literal_fast_eigenvalue",
    "renamed_options",
]

_CHOICES = {
    "theta_update": ("b2_pinv", "grad_pinv"),
    "coupling": ("summed", "per_axis"),
    "parametrization": ("linear", "log"),
    "projection": ("none", "box"),
    "driver": ("acceleration", "force_error"),
    "critic_normalization": ("none", "vamvoudakis"),
}


@dataclass(frozen=True)
class AdaptiveConfig:
    """Parameters (Section IV-A) and the named readings of docs/paper_notes.md; defaults are
    literal. The British spellings ``parametrisation`` and ``critic_normalisation`` are
    deprecated aliases (DeprecationWarning) of the keywords, and of the attributes, below.

    Args:
        nodes: ``l``, number of Gaussian nodes (10). All centres coincide (docs/paper_notes.md, item
            3), so only ``sum(W)`` acts; l is kept for fidelity.
        width: ``eta``, Gaussian width (100).
        gain: ``k`` of the centres ``mu_i`` and of (42) (10).
        initial_critic: ``W(0)``, a scalar (times ``1_l``) or ``l`` values (9e-4).
        alpha, beta: learning rate of (21)/(31) and leakage of (31) (1e-3, 1e-5).
        theta_update: (31) form, docs/paper_notes.md, item 4: ``"b2_pinv"`` (second form, ``B2^+
            z'``, default) or ``"grad_pinv"`` (first form, ``(grad S B2)^+ sigma``).
        coupling: docs/paper_notes.md, item 5: ``"summed"`` (literal: one scalar over all axes
            drives every weight) or ``"per_axis"`` (axis j's scalar drives only axis j's weights).
        parametrization: docs/paper_notes.md, item 6: ``"linear"`` (literal) or ``"log"`` (Euler on
            ``ln theta``, keeps every weight positive; the same ODE).
        projection: docs/paper_notes.md, item 6: ``"none"`` (literal) or ``"box"``: ``theta`` and
            ``W`` clipped to ``[w0 / box_ratio, w0 * box_ratio]`` of their initial values.
        box_ratio: half-width of the box, a factor > 1 (10).
        driver: the scalar that multiplies ``Y`` in (31): ``"acceleration"`` (literal,
            ``(R2_hat f_tilde)' B2^+ z'``) or ``"force_error"`` (robust deviation: minus the
            normalised power ``R2_hat f_bar^2 / (1 + f_bar^2 / F^2)`` of the low-passed force
            error ``f_bar`` on each axis where it opposes the robot, ``u f_bar > 0``; see
            :mod:`hri_games.agents.adaptive`).
        error_filter_hz: cut-off of the first-order low-pass on ``f_tilde`` (force_error driver).
        force_error_scale: ``F`` in N, where the force_error driver saturates.
        critic_normalization: ``"none"`` (literal (21)) or ``"vamvoudakis"``: (21) divided by
            ``(1 + sigma' sigma)^2`` as in the paper's reference [18].
    """

    nodes: int = 10
    width: float = 100.0
    gain: float = 10.0
    initial_critic: float | tuple[float, ...] = 9e-4
    alpha: float = 1e-3
    beta: float = 1e-5
    theta_update: str = "b2_pinv"
    coupling: str = "summed"
    parametrization: str = "linear"
    projection: str = "none"
    box_ratio: float = 10.0
    driver: str = "acceleration"
    error_filter_hz: float = 2.0
    force_error_scale: float = 0.4
    critic_normalization: str = "none"

    def __post_init__(self) -> None:
        for name, valid in _CHOICES.items():
            if getattr(self, name) not in valid:
                raise ValueError(f"{name} must be one of {valid}, got {getattr(self, name)!r}")
        if not isinstance(self.nodes, int) or self.nodes < 1:
            raise ValueError(f"nodes must be a positive int, got {self.nodes!r}")
        for name in ("width", "gain", "alpha", "error_filter_hz", "force_error_scale"):
            check_positive_scalar(getattr(self, name), name)
        if not (math.isfinite(self.beta) and self.beta >= 0.0):
            raise ValueError(f"beta must be a finite number >= 0, got {self.beta!r}")
        if not check_positive_scalar(self.box_ratio, "box_ratio") > 1.0:
            raise ValueError(f"box_ratio must be > 1, got {self.box_ratio!r}")
        w0 = self.critic_init_vector()
        if self.projection == "box" and min(w0) <= 0.0:
            raise ValueError(f"projection='box' needs positive initial_critic, got {w0}")

    def critic_init_vector(self) -> list[float]:
        """``W(0)`` as ``l`` floats."""
        w0 = np.atleast_1d(np.asarray(self.initial_critic, dtype=float))
        if w0.size == 1:
            w0 = np.full(self.nodes, float(w0[0]))
        if w0.shape != (self.nodes,) or not np.all(np.isfinite(w0)):
            raise ValueError(f"initial_critic must be a scalar or ({self.nodes},) finite, got {w0}")
        return w0.tolist()

    @classmethod
    def literal(cls, **changes) -> AdaptiveConfig:
        """Exactly Sections III-B and IV (the defaults)."""
        return cls(**renamed_options(changes))

    @classmethod
    def robust(cls, **changes) -> AdaptiveConfig:
        """The stabilised variant: force-error driver, log weights in a box, normalised critic."""
        preset = dict(
            driver="force_error",
            parametrization="log",
            projection="box",
            critic_normalization="vamvoudakis",
        )
        return cls(**{**preset, **renamed_options(changes)})

    @property
    def parametrisation(self) -> str:
        """Deprecated spelling of :attr:`parametrization`."""
        _warn_renamed("parametrisation")
        return self.parametrization

    @property
    def critic_normalisation(self) -> str:
        """Deprecated spelling of :attr:`critic_normalization`."""
        _warn_renamed("critic_normalisation")
        return self.critic_normalization


# Old (British) spelling -> the option's name; the old names still work, with a warning.
RENAMED_OPTIONS = {
    "parametrisation": "parametrization",
    "critic_normalisation": "critic_normalization",
}


def _warn_renamed(old: str, stacklevel: int = 3) -> None:
    warnings.warn(
        f"option {old!r} is deprecated: use {RENAMED_OPTIONS[old]!r}",
        DeprecationWarning,
        stacklevel=stacklevel,
    )


def renamed_options(options: dict) -> dict:
    """``options`` with deprecated names replaced by the current ones (DeprecationWarning,
    attributed to the caller's caller); both spellings of one option raise TypeError."""
    out = {}
    for name, value in options.items():
        if name in RENAMED_OPTIONS:
            if RENAMED_OPTIONS[name] in options:
                raise TypeError(
                    f"{name!r} and {RENAMED_OPTIONS[name]!r} name the same option: pass only "
                    f"{RENAMED_OPTIONS[name]!r}"
                )
            _warn_renamed(name, stacklevel=4)
            name = RENAMED_OPTIONS[name]
        out[name] = value
    return out


def _accept_renamed_keywords(init):
    """The dataclass's ``__init__``, taking the deprecated names of :data:`RENAMED_OPTIONS` too."""

    @functools.wraps(init)
    def init_with_renamed(self, *args, **kwargs):
        init(self, *args, **renamed_options(kwargs))

    return init_with_renamed


AdaptiveConfig.__init__ = _accept_renamed_keywords(AdaptiveConfig.__init__)  # type: ignore[method-assign]


class AdaptiveLaw:
    """Control (42) and update laws (19), (21), (22), (31) for a diagonal model, m axes.

    Args:
        config: the :class:`AdaptiveConfig`.
        mass, damping: diagonals of the designer's ``M_d`` (kg) and ``C_d`` (N s/m), m each.
        theta0: Remark 1's initial ``[diag Q1, diag Q2, diag R1, diag R2]`` (4m).
        dt: control period (s): the update laws are integrated by forward Euler at this rate.
        saturation: ``("stiffness", lo, hi)`` or ``("force", limit)``: the documented action
            range; the update laws use the commanded ``u`` after this saturation.
    """

    def __init__(self, config: AdaptiveConfig, mass, damping, theta0, dt: float, saturation):
        self.cfg = config
        self.m = m = len(mass)
        self._mass = [float(v) for v in mass]
        self._inv_mass = [1.0 / v for v in self._mass]
        self._damping = [float(v) for v in damping]
        self._theta0 = [float(v) for v in theta0]
        if len(self._theta0) != 4 * m or len(self._damping) != m:
            raise ValueError(f"theta0 must have 4m = {4 * m} and damping m = {m} entries")
        if config.parametrization == "log" and min(self._theta0) <= 0.0:
            raise ValueError(f"parametrization='log' needs positive cost weights, got {theta0}")
        self._W0 = config.critic_init_vector()
        self._dt = float(dt)
        self._spread = (1.0 + config.gain**2) / config.width**2  # |z - mu|^2 = (1 + k^2)|e|^2
        self._c_eta = config.gain / config.width**2  # k / eta^2 of (42)
        self._filter_gain = 1.0 - math.exp(-2.0 * math.pi * config.error_filter_hz * dt)
        rho = config.box_ratio
        self._box = (
            [(w / rho, w * rho) for w in self._theta0],
            (min(self._W0) / rho, max(self._W0) * rho),
        )
        if saturation[0] == "stiffness":  # (is stiffness mode, lower, upper limit)
            self.saturation = (True, float(saturation[1]), float(saturation[2]))
        elif saturation[0] == "force":
            self.saturation = (False, -float(saturation[1]), float(saturation[1]))
        else:
            raise ValueError("saturation must be ('stiffness', lo, hi) or ('force', limit)")
        self._g_scale = -2.0 / config.width**2  # grad s_i = -2/eta^2 s_i (z - mu)'
        self._force_error = config.driver == "force_error"
        self._b2_form = config.theta_update == "b2_pinv"
        self._summed = config.coupling == "summed"
        self._log = config.parametrization == "log"
        self._use_box = config.projection == "box"
        self._normalise = config.critic_normalization == "vamvoudakis"
        self.reset()

    def reset(self) -> None:
        """Initial weights of Section IV-A; filter, flags and last values cleared."""
        m = self.m
        self.W = list(self._W0)
        self.theta = list(self._theta0)
        self.filtered_error = [0.0] * m
        self.diverged = False
        # (42) on the path (x = x_d, so S(z) = 1): 300 N/m per axis with the paper's values
        c0 = self._c_eta * sum(self.W)
        self.stiffness = [_ratio(c0, self.theta[2 * m + j] * self._mass[j]) for j in range(m)]
        self.u = [0.0] * m
        self.force_hat = [0.0] * m
        self.last = (0.0, 0.0, 0.0)  # (sum of S'W, c_hat, driver scalar) for the history

    def step(self, obs: list[float]) -> None:
        """One control step from ``[x, x', x_d, x_d', f_measured]``; sets ``stiffness``, ``u``."""
        m, th, W, cfg = self.m, self.theta, self.W, self.cfg
        mass, inv_mass, damping = self._mass, self._inv_mass, self._damping
        stiff_mode, lo_u, hi_u = self.saturation
        gain = cfg.gain
        x, v, xd, f = obs[0:m], obs[m : 2 * m], obs[2 * m : 3 * m], obs[4 * m : 5 * m]
        e = [x[j] - xd[j] for j in range(m)]  # x-block of z - mu; x'-block is k e, x_d-block 0
        s = math.exp(-self._spread * sum([ej * ej for ej in e]))  # s_i(z), the same for all i
        sum_w = sum(W)
        c = self._c_eta * s * sum_w  # k/eta^2 S(z)'W
        K, u, fh, ft, a = [0.0] * m, [0.0] * m, [0.0] * m, [0.0] * m, [0.0] * m
        zdot = 0.0  # (z - mu)' z' = e' (x' + k x'')
        for j in range(m):
            r = -e[j]  # x_d - x
            K[j] = kj = _ratio(c, th[2 * m + j] * mass[j])  # stiffness of (42), R1_hat M_d
            if stiff_mode:
                uj = (lo_u if kj < lo_u else hi_u if kj > hi_u else kj) * r  # rendered K (x_d - x)
            else:
                uj = kj * r  # (42), then the force action range
                uj = lo_u if uj < lo_u else hi_u if uj > hi_u else uj
            u[j] = uj
            fh[j] = _ratio(c, th[3 * m + j] * mass[j]) * r  # (22), sign convention of (42)
            ft[j] = fh[j] - f[j]  # f_tilde
            a[j] = aj = uj + f[j] - damping[j] * v[j]  # M_d x'' from (1), = B2^+ z'
            zdot += e[j] * (v[j] + gain * aj * inv_mass[j])
        self.stiffness, self.u, self.force_hat = K, u, fh
        sigma = s * self._g_scale * zdot  # sigma_i = grad s_i z' (frozen centres), all i equal
        Y = [ej * ej for ej in e] + [q * q for q in v] + [q * q for q in u] + [q * q for q in f]
        c_hat = sum([th[i] * Y[i] for i in range(4 * m)])  # (19), Remark 1's diagonals
        drive = self._driver(e, v, u, a, ft)
        new_theta = self._theta_step(Y, drive)
        dw = -cfg.alpha * sigma * (sigma * sum_w + c_hat)  # (21)
        if self._normalise:  # ref. [18]: divided by (1 + sigma' sigma)^2
            dw /= (1.0 + cfg.nodes * sigma * sigma) ** 2
        dw *= self._dt
        new_W = [w + dw for w in W]
        if self._use_box:
            lo, hi = self._box[1]
            if min(new_W) < lo or max(new_W) > hi:
                new_W = [lo if w < lo else hi if w > hi else w for w in new_W]
        if math.isfinite(sum(new_theta) + sum(new_W)):
            self.theta, self.W = new_theta, new_W
        else:  # the literal ODE has left every bounded set: hold the last finite estimates
            self.diverged = True
        self.last = (s * sum_w, c_hat, sum(drive))

    def _driver(self, e, v, u, a, ft) -> list[float]:
        """Per-axis terms of the scalar multiplying ``Y`` in (31) (summed unless per_axis)."""
        m, cfg, R2 = self.m, self.cfg, self.theta[3 * self.m :]
        if self._force_error:  # robust: normalised power of the low-passed f_tilde ...
            q, lam, F2 = self.filtered_error, self._filter_gain, cfg.force_error_scale**2
            out = [0.0] * m
            for j in range(m):
                q[j] = qj = q[j] + lam * (ft[j] - q[j])
                if u[j] * qj > 0.0:  # ... where it opposes the robot's spring (the human leads)
                    out[j] = -R2[j] * qj * qj / (1.0 + qj * qj / F2)
            return out
        if self._b2_form:  # second form: B2^+ z' = M_d x''
            return [R2[j] * ft[j] * a[j] for j in range(m)]
        # first form: (grad S B2)^+ sigma = (1/k) (e'w) M^-1 e / |M^-1 e|^2, w = x' + k x''
        me = [e[j] * self._inv_mass[j] for j in range(m)]
        norm2 = sum(q * q for q in me)
        if norm2 == 0.0:  # grad S B2 = 0: its pseudo-inverse is 0
            return [0.0] * m
        ew = sum(e[j] * (v[j] + cfg.gain * a[j] * self._inv_mass[j]) for j in range(m))
        scale = ew / (cfg.gain * norm2)
        return [R2[j] * ft[j] * scale * me[j] for j in range(m)]

    def _theta_step(self, Y, drive) -> list[float]:
        """(31): theta' = -beta theta - 2 alpha Y * drive, forward Euler at dt (or on ln theta)."""
        m, dt, th = self.m, self._dt, self.theta
        beta, two_alpha = self.cfg.beta, 2.0 * self.cfg.alpha
        if self._summed:
            drive = [sum(drive)] * m
        out = []
        for i in range(4 * m):
            rate = -beta * th[i] - two_alpha * Y[i] * drive[i % m]
            if self._log:  # Euler on ln theta: the same ODE, positive by construction
                step = dt * rate / th[i]
                out.append(th[i] * math.exp(step) if step < 700.0 else math.inf)
            else:
                out.append(th[i] + dt * rate)
        if self._use_box:
            out = [
                lo if w < lo else hi if w > hi else w
                for w, (lo, hi) in zip(out, self._box[0], strict=True)
            ]
        return out


def _ratio(num: float, den: float) -> float:
    """``num / den``; a weight that crossed exactly zero gives an infinite gain, not an error."""
    return num / den if den != 0.0 else math.copysign(math.inf, num)


def literal_fast_eigenvalue(
    *, u, f_tilde, R1, R2, alpha=1e-3, mass=_PAPER_MASS, damping=_PAPER_DAMPING, human_damping=0.0
) -> float:
    """The fast eigenvalue (docs/paper_notes.md, "Known fragility") of one axis of the literal law
    (b2_pinv, quasi-static point).

    Linearising ``R1_hat' = -2 alpha u^2 R2_hat f_tilde a`` (31) with ``a = u + f - C_d x'`` and
    ``M_d x'' = a``, ``u = K(R1_hat) (x_d - x)``, ``f = f_0 - D_h x'`` about ``a = 0``, the
    Jacobian in ``(R1_hat, x')`` has eigenvalues ``0`` and its trace::

        lambda = -(C_d + D_h) / M_d + 2 alpha R2_hat u^3 f_tilde / R1_hat
    """
    return -(damping + human_damping) / mass + 2.0 * alpha * R2 * u**3 * f_tilde / R1


def fast_loop_jacobian(
    config: AdaptiveConfig,
    *,
    error: float,
    human_force: float,
    human_damping: float = 0.0,
    R1: float = _PAPER_R1,
    mass: float = _PAPER_MASS,
    damping: float = _PAPER_DAMPING,
    h: float = 1e-7,
) -> tuple[np.ndarray, dict]:
    """Jacobian of one axis's fast loop at its quasi-static point, through :class:`AdaptiveLaw`.

    States: ``ln R1_hat``, the velocity ``x'`` and, for the force_error driver, the filtered
    force error. Position, ``x_d``, the other weights and ``W`` are frozen (slow). The plant is
    ``M_d x'' = u + f - C_d x'`` with the human's force ``f = human_force - human_damping x'``
    (a spring-damper hand whose spring force is frozen). The weight rates are read off one Euler
    step of the law with the tiny period ``h``, so the linearisation is of the implemented code.

    Args:
        error: ``e = x - x_d`` (m). human_force: the hand's spring force ``f_0`` (N).
        human_damping: ``D_h`` (N s/m). R1: the operating ``R1_hat``. mass, damping: ``M_d, C_d``.

    Returns:
        ``(J, point)``: the Jacobian and the operating point (u, f_tilde, x', ...).
    """
    Q1, Q2, _, R2 = _PAPER_COST.to_theta()  # the paper's weights, R1 at the operating point
    theta0 = [Q1, Q2, R1, R2]
    law = AdaptiveLaw(config, [mass], [damping], theta0, h, ("force", math.inf))
    x, xd = float(error), 0.0
    c = law._c_eta * math.exp(-law._spread * error * error) * sum(law.W)
    u = -c / (R1 * mass) * error
    v_star = (u + human_force) / (damping + human_damping)
    f_star = human_force - human_damping * v_star
    f_tilde = -c / (R2 * mass) * error - f_star
    filtered = config.driver == "force_error"
    state0 = np.array([math.log(R1), v_star] + ([f_tilde] if filtered else []))

    def rates(state):
        law.reset()
        law.theta[2] = math.exp(state[0])
        if filtered:
            law.filtered_error[0] = state[2]
        f = human_force - human_damping * state[1]
        law.step([x, state[1], xd, 0.0, f])
        out = [(math.log(law.theta[2]) - state[0]) / h, (law.u[0] + f - damping * state[1]) / mass]
        if filtered:
            out.append((law.filtered_error[0] - state[2]) / h)
        return np.array(out)

    scales = np.array([1e-6, 1e-6 * max(abs(v_star), 1e-3), 1e-6 * max(abs(f_tilde), 1e-2)])
    J = np.empty((state0.size, state0.size))
    for i in range(state0.size):
        d = np.zeros_like(state0)
        d[i] = scales[i]
        J[:, i] = (rates(state0 + d) - rates(state0 - d)) / (2.0 * scales[i])
    point = {"u": u, "f_tilde": f_tilde, "velocity": v_star, "force": f_star, "R1": R1}
    return J, point
