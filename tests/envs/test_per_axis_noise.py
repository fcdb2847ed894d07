"""Per-axis white force-sensor noise (``force_noise_std`` a scalar or one std per axis)."""

from __future__ import annotations

import numpy as np
import pytest

from hri_games.envs.coassembly import CoAssemblyEnv
from hri_games.envs.config import CoAssemblyConfig
from hri_games.envs.spaces import state_slices

FORCE = state_slices()["human_force"]  # the true human force in the global state


def measured_noise(steps: int, **kwargs) -> np.ndarray:
    env = CoAssemblyEnv(scenario="case1", control_dt=0.01, **kwargs)
    env.reset(seed=5)
    out = []
    zero = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.possible_agents}
    zero["robot"][:] = -1.0 + 2.0 * 300.0 / 3000.0  # a 300 N/m spring (stiffness action)
    for _ in range(steps):
        _, _, _, _, infos = env.step(zero)
        out.append(infos["robot"]["f_measured"] - env.state()[FORCE])
    env.close()
    return np.array(out)


def test_noise_only_on_the_axis_that_has_it():
    noise = measured_noise(600, force_noise_std=(0.0, 0.5))
    np.testing.assert_allclose(noise[:, 0], 0.0, atol=1e-6)  # float32 observation rounding
    # 600 white samples: the sample std is within 10 % of 0.5 with probability > 0.98.
    assert noise[:, 1].std() == pytest.approx(0.5, rel=0.1)


def test_a_scalar_is_the_same_std_on_every_axis():
    np.testing.assert_array_equal(
        measured_noise(50, force_noise_std=0.3), measured_noise(50, force_noise_std=[0.3, 0.3])
    )


@pytest.mark.parametrize(
    ("value", "match"),
    [
        ([0.1, 0.2, 0.3], "2 numbers"),
        ([0.1, -0.2], r"force_noise_std\[1\] must be a finite number >= 0"),
        ([0.1, float("nan")], r"force_noise_std\[1\]"),
    ],
)
def test_bad_per_axis_noise_is_refused(value, match):
    with pytest.raises(ValueError, match=match):
        CoAssemblyConfig(force_noise_std=value)
