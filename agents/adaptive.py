"""The adaptive optimal controller of Li et al. (IROS 2015), Sections III-B and IV.

Registered as ``"adaptive_optimal"`` (literal) and ``"adaptive_robust"`` (``variant="robust"``).
The per-step law lives in :mod:`hri_games.agents.adaptive_law`; line by line
(``AdaptiveLaw.step`` and its helpers, ``e = x - x_d``):

- ``z - mu_i = [e; k e; 0]`` for ``z = [x; x'; x_d]``, ``mu_i = [x_d; x' + k(x_d - x); x_d]``:
  Section IV-A's centres, eta = 100, k = 10;
- ``s = exp(-(1 + k^2)|e|^2 / eta^2)``, the same for all l = 10 nodes: ``s_i(z)``
  (docs/paper_notes.md, item 3);
- ``K = k/eta^2 S'W / (R1_hat M_d)``, ``u = K (x_d - x)``: (42) with its printed sign
  (docs/paper_notes.md, item 1);
- ``f_hat = k/eta^2 S'W / (R2_hat M_d) (x_d - x)``: (22), the same sign convention;
- ``a = u + f - C_d x'`` ``= M_d x'' = B2^+ z'``: (1) and (3), no measured acceleration;
- ``sigma = s g 1_l``, ``g = -2/eta^2 (z - mu)' z'``: sigma of (21), frozen centres
  (docs/paper_notes.md, item 2);
- ``c_hat = sum_i theta_i Y_i``, ``Y = [e^2, x'^2, u^2, f^2]``: (19), (29)-(30), Remark 1;
- ``W' = -alpha sigma (W' sigma + c_hat)``: (21);
- ``theta' = -beta theta - 2 alpha Y (R2_hat f_tilde)' a``: (31), second form (docs/paper_notes.md,
  item 4);
- ``(grad S B2)^+ sigma = (e'w) M_d^-1 e / (k |M_d^-1 e|^2)``, ``w = x' + k x''``: (31), first
  form (the pseudo-inverse of the rank-one ``grad S B2``; zero at ``e = 0``).

Here ``e = x - x_d``. With the frozen-centre gradient only the ``x'`` block of ``z - mu`` meets
``B1 = [0; M_d^-1; 0]``, which yields (42); the ``x_d`` block is zero, so ``x_d'`` never enters
``sigma``. All ten centres coincide, so the ten weights receive the same update and only
``sum(W)`` acts; l = 10 is kept for fidelity. With Section IV-A's numbers
(``W(0) = 9e-4 1_10``, ``R1_hat = 1e-5``, ``M_d = 3e-3``, k = 10, eta = 100) the initial stiffness
is ``1e-3 * 9e-3 / (1e-5 * 3e-3) = 300 N/m`` per axis, the paper's value.

Discrete time: the update laws are integrated by forward Euler at the control period ``dt``
(the plant is integrated exactly by the env). Each step computes ``u`` of (42) from the current
estimates and feeds that commanded ``u`` (after the documented action saturation; in stiffness
mode ``u = clip(K) (x_d - x)`` at the sample, what the env renders at the step's start) and the
measured force into (19), (21), (31); then the estimates advance to the next step.

Action modes: ``"stiffness"`` (default) emits ``K`` through
:func:`hri_games.interface.stiffness_to_action` (the env renders ``u = K (x_d - x)`` inside the
physics step); ``"force"`` emits ``u / MAX_ROBOT_FORCE``, held over the control step.

Options of docs/paper_notes.md (:class:`~hri_games.agents.adaptive_law.AdaptiveConfig`, literal
defaults): ``theta_update`` (item 4), ``coupling`` (item 5), ``parametrization`` and ``projection``
(item 6). Pass them as keyword arguments: ``make_robot("adaptive_optimal", coupling="per_axis")``.

Robust variant (``variant="robust"``), a deviation from the paper. Measured with the exact
closed loop of ``tests/agents/test_adaptive.py`` (1 kHz; the env's point backend reproduces it
exactly), the literal law changes the stiffness only through second-order effects of (31):
``a = B2^+ z'`` averages zero, so ``(R2_hat f_tilde)' a`` drifts through (i) sensor noise ``n``,
which enters ``f_tilde`` with a minus and ``a`` with a plus (mean ``-R2_hat E n^2 < 0``: the
weights grow, the robot softens; Fig. 3's mechanism) and (ii) the jump of ``a`` at each sample
when the held ``x_d`` and the human's point step forward (a braking human stiffens the robot).
In case 2 the X stiffness falls (further with small sensor noise on Y, as in Fig. 3). The
literal law fails when (a) large sensor noise collapses the stiffness even in case 1, (b) a stiff
human without noise drives ``R1_hat`` through zero (a negative stiffness), (c) a force-mode hand
(no arm damping) pushes hard enough that the fast eigenvalue ``-(C_d + D_h)/M_d + 2 alpha R2 u^3
f_tilde / R1`` of docs/paper_notes.md (:func:`~hri_games.agents.adaptive_law.
literal_fast_eigenvalue`) crosses zero. The measured figures are the README's (case 2) and the
``robustness`` suite's map (``hri-games bench --suite robustness``); the tests of
``tests/agents/test_adaptive.py`` pin each failure mode. Besides the fast loop,
``R1_hat' ~ -u^2 ~ -1/R1_hat^2`` escapes in finite time whenever the drift is positive.

The robust variant keeps (42), (19), (21), (22) and the shape ``theta' = -beta theta - 2 alpha Y p``
of (31) and changes three things (:meth:`AdaptiveConfig.robust`):

1. the driver ``p``: sign-definite and slow, ``p = -sum_j R2_j fb_j^2 / (1 + fb_j^2 / F^2)`` over
   the axes where ``u_j fb_j > 0``, with ``fb`` the force error ``f_hat - f`` low-passed at 2 Hz
   and F = 0.4 N. It is the literal law's noise-averaged drift ``-R2_hat E n^2`` with the sensor
   noise replaced by the force the human exerts, beyond ``f_hat``, against the robot's spring:
   the robot softens when the human leads, not when its sensor is noisy. The filter separates
   the timescales (``x'`` no longer reaches the weights within the plant's time constant) and
   the gate keeps an assisting human from feeding the softening back on itself. Linearised
   (:func:`~hri_games.agents.adaptive_law.fast_loop_jacobian`, through the code) at
   ``u = f_tilde = 20 N``: literal +6,589 1/s (closed form 6,585), robust -3,333 (the plant's own
   pole), -12.6 (the filter) and -11.5 1/s; no positive eigenvalue on 96 operating points up to
   140 N (tested);
2. log-parametrised cost weights (positive by construction) in a box ``[theta0/10, 10 theta0]``,
   and ``W`` in ``[W0/10, 10 W0]``;
3. the critic update (21) divided by ``(1 + sigma' sigma)^2``, as in the paper's ref. [18].

Map: noise {0, 0.3, 1, 3} N x K_h {100, 300, 1500} N/m x intervention {0.1 m in 2.5 s, 0.25 m in
2.5 s, 0.25 m in 0.5 s}, plus case 1 at each noise level (peak human force against the fixed
300 N/m spring: 8 to 82 N). Robust: 40 of 40 runs within [30, 300] N/m; X falls to 30-118 N/m
while the human leads and rises by at most 0.4 % after release; every run ends within 1 mm of
P2; the human's peak force is below the fixed spring's in all 36 case-2 runs; case 1 stays
within 0.5 % of 300 N/m at 3 N noise; force-mode pushes of 12 to 140 N (126 N before the
workspace is left) keep it within [42, 317] N/m. Y falls to 204-276 N/m in the 2.5 s
interventions and to 69-142 N/m in the 0.5 s grab: the scenario's intent path is diagonal, so
the human leads along Y too. On the kuka backend, case 2: X 73 N/m, Y >= 231 N/m, P2 within
0.2 mm.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from hri_games._validation import check_positive_scalar
from hri_games.agents.adaptive_law import AdaptiveConfig, AdaptiveLaw, renamed_options
from hri_games.agents.base import Agent
from hri_games.cost import QuadraticCost
from hri_games.interface import MAX_ROBOT_FORCE, STIFFNESS_RANGE
from hri_games.model import ImpedanceModel

__all__ = [
    "DIVERGENCE_SLACK",
    "AdaptiveConfig",
    "AdaptiveOptimalController",
    "divergence",
]

DIVERGENCE_SLACK = 1e-6  # N/m, rounding slack on STIFFNESS_RANGE


def divergence(stiffness, theta=None) -> str:
    """Why an adaptive robot counts as diverged, "" if it does not: THE definition, used by
    :attr:`AdaptiveOptimalController.diverged` and the benchmark's ``diverged`` flag.

    Diverged means any of: a stiffness (N/m, any axis, any sample) that is not finite or lies
    outside :data:`~hri_games.interface.STIFFNESS_RANGE` (the range the env can render);
    estimates ``theta = [diag Q1, diag Q2, diag R1, diag R2]`` (Remark 1) that are not finite,
    or that lost the definiteness the cost (5) needs: ``Q1, Q2 >= 0`` and ``R1, R2 > 0``.
    ``stiffness`` may be one ``(m,)`` sample or a ``(steps, m)`` history; NaN entries of a
    history whose every entry is NaN (a robot without a stiffness) are ignored.
    """
    lo, hi = STIFFNESS_RANGE
    k = np.asarray(stiffness, dtype=float)
    if k.size and not np.all(np.isnan(k)):
        if not np.all(np.isfinite(k)):
            return "non-finite stiffness"
        k_min, k_max = float(k.min()), float(k.max())
        if k_min < lo - DIVERGENCE_SLACK or k_max > hi + DIVERGENCE_SLACK:
            return f"stiffness spans {k_min:.4g} to {k_max:.4g} N/m, outside [{lo}, {hi}] N/m"
    if theta is not None:
        th = np.asarray(theta, dtype=float).ravel()
        if not np.all(np.isfinite(th)):
            return "non-finite cost estimates"
        half = th.size // 2
        if np.any(th[:half] < 0.0) or np.any(th[half:] <= 0.0):
            names = ("Q1", "Q2", "R1", "R2")
            m = max(1, th.size // 4)
            bad = [names[i // m] for i in range(th.size) if th[i] < 0 or (i >= half and th[i] <= 0)]
            return (
                f"estimated {', '.join(dict.fromkeys(bad))} lost definiteness "
                f"(theta = {np.array2string(th, precision=4)})"
            )
    return ""


_HISTORY_KEYS = ("t", "stiffness", "u", "force_hat", "critic_sum", "theta", "cost_hat", "drive")


class AdaptiveOptimalController(Agent):
    """Variable-stiffness robot of (42) with the adaptive laws (19), (21), (22), (31).

    Args:
        dt: control period (s); the update laws are integrated at this rate.
        m: Cartesian axes.
        action_mode: ``"stiffness"`` (default) or ``"force"``.
        variant: ``"literal"`` (Sections III-B, IV) or ``"robust"`` (see the module docstring).
        model: the designer's :class:`~hri_games.model.ImpedanceModel` (default Section IV-A's
            ``M_d = 3e-3 I``, ``C_d = 10 I``); must be diagonal.
        initial_cost: initial estimates (default Q1 = 100 I, Q2 = I, R1 = 1e-5 I, R2 = 3e-4 I);
            must be diagonal (Remark 1).
        record_history: keep per-step values for plots (:attr:`history`).
        **options: fields of :class:`AdaptiveConfig` overriding the variant's preset.

    After each ``predict`` (and from construction, with the initial values): :attr:`stiffness`
    (N/m per axis, unclipped), :attr:`critic_weights`,
    :attr:`estimated_theta`, :attr:`estimated_cost`, :attr:`diverged`. Keeps per-episode state:
    one env at a time; ``reset`` (or ``episode_start``) restores the initial weights.
    """

    role = "robot"
    batched = False

    def __init__(
        self,
        *,
        dt: float = 1e-3,
        m: int = 2,
        action_mode: str = "stiffness",
        variant: str = "literal",
        model: ImpedanceModel | None = None,
        initial_cost: QuadraticCost | None = None,
        record_history: bool = False,
        **options,
    ) -> None:
        super().__init__(m=m)
        self.dt = check_positive_scalar(dt, "dt")
        if action_mode not in ("stiffness", "force"):
            raise ValueError(f"action_mode must be 'stiffness' or 'force', got {action_mode!r}")
        if variant not in ("literal", "robust"):
            raise ValueError(f"variant must be 'literal' or 'robust', got {variant!r}")
        options = renamed_options(options)
        fields = {f.name for f in dataclasses.fields(AdaptiveConfig)}
        unknown = sorted(set(options) - fields)
        if unknown:
            raise TypeError(f"unknown option(s) {unknown}; valid options: {sorted(fields)}")
        preset = AdaptiveConfig.literal if variant == "literal" else AdaptiveConfig.robust
        self.config = preset(**options)
        self.action_mode, self.variant = action_mode, variant
        self.model = ImpedanceModel.paper(m) if model is None else model
        cost = initial_cost
        if cost is None:  # Section IV-A's initial estimates, for any m
            cost = QuadraticCost.paper(m)
        if self.model.m != m or cost.m != m:
            raise ValueError(f"model and initial_cost must have m = {m} axes")
        if not self.model.is_diagonal:
            raise ValueError("model must be diagonal: the stiffness (42) is rendered per axis")
        saturation: tuple[str, float, float] | tuple[str, float]
        if action_mode == "stiffness":  # the update laws see u after the action's range
            saturation = ("stiffness", *STIFFNESS_RANGE)
        else:
            saturation = ("force", MAX_ROBOT_FORCE)
        M, C = np.diag(self.model.M), np.diag(self.model.C)
        self._law = AdaptiveLaw(self.config, M, C, cost.to_theta(), self.dt, saturation)
        self.record_history = bool(record_history)
        self._rows: list[tuple] = []
        self._steps = 0
        self._divergence = ""
        lo, hi = STIFFNESS_RANGE
        self._k_bounds = (lo - DIVERGENCE_SLACK, hi + DIVERGENCE_SLACK)

    def reset(self, *, seed: int | None = None) -> None:
        """Restore Section IV-A's initial weights; clear the history (no randomness)."""
        self._law.reset()
        self._rows = []
        self._steps = 0
        self._divergence = ""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """SB3-style ``(action, state)``; ``episode_start`` true resets the weights first.

        A single finite ``(5m,)`` array takes a fast path (the 1 kHz budget); anything else goes
        through :meth:`Agent.predict`'s validation and its error messages.
        """
        if episode_start is not None and np.any(episode_start):
            self.reset()
        if type(observation) is np.ndarray and observation.shape == (self.observation_size,):
            row = observation.tolist()
            if math.isfinite(sum(row)):  # all entries finite (an overflowing sum: the slow path)
                return np.array(self._control(row), dtype=np.float32), state
        return super().predict(observation, state, None, deterministic)

    def _act(self, obs: np.ndarray) -> np.ndarray:
        return np.array([self._control(obs[0].tolist())], dtype=np.float32)

    def _control(self, row: list[float]) -> list[float]:
        """One law step; the action in [-1, 1] per axis."""
        law = self._law
        law.step(row)
        self._steps += 1
        if not self._divergence:
            # A cheap sufficient test on the law's lists (the 1 kHz budget); only when it fails
            # does divergence() decide (a weight of exactly 0 passes there) and give the reason.
            K, th, (lo, hi) = law.stiffness, law.theta, self._k_bounds
            if law.diverged:
                self._divergence = divergence(K, th) or "non-finite estimates (held)"
            elif not (lo <= min(K) and max(K) <= hi and min(th) > 0.0 and math.isfinite(sum(K))):
                self._divergence = divergence(K, th)
        if self.record_history:
            self._record()
        if self.action_mode == "stiffness":
            lo, hi = STIFFNESS_RANGE
            action = [2.0 * (k - lo) / (hi - lo) - 1.0 for k in law.stiffness]
        else:
            action = [u / MAX_ROBOT_FORCE for u in law.u]
        return [-1.0 if a < -1.0 else 1.0 if a > 1.0 else a for a in action]

    def _record(self) -> None:
        law = self._law
        sw, c_hat, drive = law.last
        row = (self._steps * self.dt, law.stiffness, law.u, law.force_hat, sw, law.theta)
        self._rows.append((*row, c_hat, drive))

    @property
    def stiffness(self) -> np.ndarray:
        """Per-axis stiffness ``K`` of (42) from the last step (N/m, before the action clip);
        before the first step, its value on the path with the initial weights (300 N/m)."""
        return np.array(self._law.stiffness, dtype=float)

    @property
    def commanded_force(self) -> np.ndarray:
        """The commanded ``u`` the update laws used at the last step (N)."""
        return np.array(self._law.u, dtype=float)

    @property
    def critic_weights(self) -> np.ndarray:
        """A copy of ``W_hat`` (l,) after the last update."""
        return np.array(self._law.W, dtype=float)

    @property
    def estimated_theta(self) -> np.ndarray:
        """Remark 1's ``[diag Q1, diag Q2, diag R1, diag R2]`` estimates (4m,) after the update."""
        return np.array(self._law.theta, dtype=float)

    @property
    def estimated_cost(self) -> QuadraticCost | None:
        """The estimates as a QuadraticCost, or None once the literal law made one invalid."""
        try:
            return QuadraticCost.from_theta(self._law.theta)
        except ValueError:
            return None

    @property
    def diverged(self) -> bool:
        """True once a step of this episode met :func:`divergence` (a stiffness outside
        ``STIFFNESS_RANGE`` or non-finite, estimates non-finite or no longer definite);
        non-finite estimates are then held at the last finite ones."""
        return bool(self._divergence)

    @property
    def divergence_reason(self) -> str:
        """Why :attr:`diverged` is True (the first failing step's reason), else ""."""
        return self._divergence

    @property
    def history(self) -> dict[str, np.ndarray]:
        """Per-step records (``record_history=True``), time-major; ``t`` is the end of a step."""
        cols = list(zip(*self._rows, strict=True)) if self._rows else [()] * len(_HISTORY_KEYS)
        return {
            key: np.array(col, dtype=float) for key, col in zip(_HISTORY_KEYS, cols, strict=True)
        }


def _factory(variant: str):
    def make(**kwargs) -> AdaptiveOptimalController:
        return AdaptiveOptimalController(**{"variant": variant, **kwargs})

    make.__doc__ = f"``AdaptiveOptimalController(variant={variant!r}, ...)``."
    return make


adaptive_optimal = _factory("literal")
adaptive_robust = _factory("robust")
