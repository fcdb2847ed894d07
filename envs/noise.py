"""Force-sensor noise: white plus first-order low-pass (drift) noise, per env and axis.

The measured force is ``f_measured = f_sensed + w + d`` at each observation (control step):

- ``w`` white Gaussian, std ``white_std`` (N; one value for every axis or one per axis, e.g.
  ``(0, 0.5)`` for Fig. 3's noise along Y only), independent per sample;
- ``d`` a first-order low-pass (Ornstein-Uhlenbeck) process with stationary std
  ``lowpass_std`` (N) and corner frequency ``bandwidth_hz``: ``d' = -2 pi f_c d + noise``. It is
  sampled exactly at the observation instants, ``d[j+1] = a d[j] + sqrt(1 - a^2) lowpass_std e``
  with ``a = exp(-2 pi f_c control_dt)``, and starts from its stationary law at reset.

Randomness comes from each env's own generator. Normals are drawn in blocks of
``BLOCK`` samples per env (one generator call per block instead of one per step, which is what
makes thousands of envs cheap); the stream an env sees does not depend on how many envs run.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["BLOCK", "ForceNoise"]

BLOCK = 128  # control steps of normals drawn per generator call


class ForceNoise:
    """Seeded sensor noise for ``N`` envs and ``m`` axes (module docstring).

    Args:
        num_envs, m: batch size and axes.
        white_std: std of the white part (N), >= 0: a scalar or ``(m,)``, one per axis.
        lowpass_std: stationary std of the low-pass part (N), >= 0.
        bandwidth_hz: corner frequency of the low-pass part (Hz), > 0.
        control_dt: time between observations (s).
    """

    def __init__(
        self,
        num_envs: int,
        m: int,
        *,
        white_std: float | np.ndarray | tuple[float, ...],
        lowpass_std: float,
        bandwidth_hz: float,
        control_dt: float,
    ) -> None:
        white = np.asarray(white_std, dtype=float)
        if white.shape not in ((), (m,)) or not np.all(np.isfinite(white)) or np.any(white < 0):
            raise ValueError(
                f"white_std must be a finite std >= 0 (N), scalar or one per axis ({m},), "
                f"got {white_std!r}"
            )
        # A scalar stays a float: the arithmetic is then the scalar one, bit for bit.
        self.white_std = float(white) if white.ndim == 0 else white
        self.lowpass_std = float(lowpass_std)
        self.enabled = bool(np.any(white > 0.0)) or self.lowpass_std > 0.0
        self.a = float(np.exp(-2.0 * np.pi * bandwidth_hz * control_dt))
        self.b = float(np.sqrt(1.0 - self.a * self.a)) * self.lowpass_std
        self.drift = np.zeros((num_envs, m))  # the low-pass state d (N)
        self.silent = np.zeros((num_envs, m))  # the noise of every step when not enabled
        self._width = 2 * m  # normals per env and step: white, then low-pass
        self._block = np.zeros((num_envs, BLOCK, self._width))
        self._cursor = np.full(num_envs, BLOCK)  # BLOCK = empty, refill before use
        self._rows = np.arange(num_envs)

    def reset(self, i: int, rng: np.random.Generator, reseeded: bool):
        """Env ``i`` starts an episode; ``reseeded``: its generator was just seeded (drop the
        block drawn from the old stream). The drift restarts from its stationary law. Returns
        the noise of the first observation, ``(m,)`` (or 0.0 without noise)."""
        if reseeded:
            self._cursor[i] = BLOCK
        if not self.enabled:
            return 0.0
        e = self._normals(i, rng)
        half = self._width // 2
        self.drift[i] = e[half:] * self.lowpass_std
        return self.white_std * e[:half] + self.drift[i]

    def _normals(self, i: int, rng: np.random.Generator) -> np.ndarray:
        if self._cursor[i] == BLOCK:
            self._block[i] = rng.standard_normal((BLOCK, self._width))
            self._cursor[i] = 0
        out = self._block[i, self._cursor[i]]
        self._cursor[i] += 1
        return out

    def sample(self, rngs: Sequence[np.random.Generator | None], active: np.ndarray | None = None):
        """The noise ``w + d`` of this control step, ``(N, m)``; rows not ``active`` get 0 and
        draw nothing (their step is discarded). Not enabled: :attr:`silent`, zeros (the
        simulation reads it without the call)."""
        if not self.enabled:
            return self.silent
        rows = self._rows if active is None else self._rows[active]
        for i in rows[self._cursor[rows] == BLOCK]:
            rng = rngs[i]
            if rng is None:
                raise RuntimeError(f"env {i} steps before its first reset(): no generator yet")
            self._block[i] = rng.standard_normal((BLOCK, self._width))
            self._cursor[i] = 0
        e = np.zeros((len(self._rows), self._width))
        e[rows] = self._block[rows, self._cursor[rows]]
        self._cursor[rows] += 1
        half = self._width // 2
        if self.lowpass_std > 0.0:
            self.drift[rows] = self.a * self.drift[rows] + self.b * e[rows, half:]
        noise = self.white_std * e[:, :half] + self.drift
        if active is not None:
            noise[~active] = 0.0
        return noise
