"""Co-trained policies (RLlib, :mod:`hri_games.agents.rllib_training`) behind the agents' protocol.

A co-training run exports each trained policy as ``<out>/<role>.pt`` (a TorchScript float64 map
from the scaled observation to the action distribution's inputs, needing only torch to run) and
``<out>/<role>.json`` (role, action mode, control period, the spaces it was trained on, the
observation scale, the action transform, the distribution, the run's config and provenance).
:func:`load` reads the pair by path; ``make_robot("ppo_cotrained")`` / ``make_human(
"ppo_cotrained")`` load the small shipped pair of ``hri_games/agents/checkpoints/``;
:func:`load` (or ``{"name": "cotrained", "kwargs": {"path": ...}}`` as a co-training partner)
any exported one by path.

A checkpoint whose spaces differ from those of the env the agent is built for (another ``m``,
another action mode) refuses to load, naming the spaces it expected and found. ``dt`` defaults to
the checkpoint's control period; another one is accepted with a warning, as for the SB3 policies
(:func:`hri_games.agents.learned.run_dt`).
"""

from __future__ import annotations

import json
import warnings
from importlib import resources
from pathlib import Path

import numpy as np

from hri_games._validation import check_seed
from hri_games.agents.base import Agent
from hri_games.agents.learned import apply_action_transform, run_dt
from hri_games.interface import STIFFNESS_RANGE

__all__ = ["DISTRIBUTIONS", "SHIPPED", "CoTrainedAgent", "cotrained_factory", "describe_space",
           "load", "load_shipped"]  # fmt: skip

DISTRIBUTIONS = ("TorchDiagGaussian", "TorchSquashedGaussian")
SHIPPED = {"ppo_cotrained": "ppo_cotrained"}  # name -> stem: <stem>_<role>.{pt,json}


def describe_space(space) -> dict:
    """A JSON-clean description of a Box: shape, low, high (compared on load)."""
    return {
        "shape": list(space.shape),
        "low": np.asarray(space.low, dtype=float).tolist(),
        "high": np.asarray(space.high, dtype=float).tolist(),
    }


def _expected_spaces(role: str, action_mode: str, m: int) -> dict:
    from hri_games.envs.spaces import action_space, observation_space

    return {
        "observation": describe_space(observation_space(role, m)),
        "action": describe_space(action_space(role, action_mode, m)),
    }


def _same(a: dict, b: dict) -> bool:
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


class CoTrainedAgent(Agent):
    """An exported RLlib policy as a robot or human agent (module doc).

    Args:
        actor: the TorchScript module (float64 ``(N, n) -> (N, 2 * action_dim)``).
        config: the checkpoint's JSON config.
        dt: control period in s (default: the one it was trained at).
        m: number of axes; the checkpoint's spaces must be those of this ``m``.
    """

    batched = True

    def __init__(self, actor, config: dict, *, dt: float | None = None, m: int = 2) -> None:
        super().__init__(m=m)
        self.actor, self.config = actor, config
        self.role, self.action_mode = config["role"], config["action_mode"]
        if config.get("distribution") not in DISTRIBUTIONS:
            raise ValueError(
                f"co-trained {self.role}: distribution must be one of {DISTRIBUTIONS}, got "
                f"{config.get('distribution')!r}"
            )
        expected = _expected_spaces(self.role, self.action_mode, self.m)
        found = config.get("spaces")
        if found is None or not _same(expected, found):
            raise ValueError(
                f"co-trained {self.role} checkpoint was trained on other spaces: a {self.role} "
                f"with m = {self.m} and action_mode {self.action_mode!r} expects {expected}, the "
                f"checkpoint has {found}"
            )
        self.dt = run_dt(dt, config["control_dt"], f"co-trained {self.role}")
        self.scale = np.asarray(config["observation_scale"], dtype=np.float64)
        self.action_transform = config.get("action_transform")
        self.stiffness = None  # N/m per axis, last commanded (stiffness-mode robots)
        self._rng = np.random.default_rng()

    def reset(self, *, seed: int | None = None) -> None:
        """New episode (the policy is feed-forward); ``seed`` seeds stochastic actions."""
        if check_seed(seed, sequence=False) is not None:
            self._rng = np.random.default_rng(seed)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """SB3 protocol on one ``(n,)`` or a batch ``(N, n)`` of raw observations (validated by
        :class:`~hri_games.agents.base.Agent`)."""
        import torch

        batch, single = self._check_observation(observation)
        with torch.no_grad():
            x = torch.as_tensor(batch / self.scale, dtype=torch.float64)
            inputs = self.actor(x).numpy()
        mean, log_std = np.split(inputs, 2, axis=-1)
        raw = mean
        if not deterministic:  # sampled from the agent's own generator, not torch's global one
            raw = mean + np.exp(log_std) * self._rng.standard_normal(mean.shape)
        if self.config["distribution"] == "TorchSquashedGaussian":
            raw = np.tanh(raw)  # the action space is Box(-1, 1): no rescaling
        action = np.clip(raw, -1.0, 1.0)
        action = apply_action_transform(action[0] if single else action, self.action_transform)
        if self.role == "robot" and self.action_mode == "stiffness" and single:
            low, high = STIFFNESS_RANGE
            self.stiffness = low + (np.clip(action, -1.0, 1.0) + 1.0) / 2.0 * (high - low)
        return action, state

    def _who(self) -> str:
        return f"co-trained {self.role}"

    def __repr__(self) -> str:
        return f"CoTrainedAgent({self.config.get('algo')}, role={self.role!r})"


def _read(pt: Path, js: Path, role: str | None, dt, m) -> CoTrainedAgent:
    import torch

    for p in (pt, js):
        if not p.is_file():
            raise FileNotFoundError(f"co-trained checkpoint file {p} not found")
    config = json.loads(js.read_text())
    if role is not None and config.get("role") != role:
        raise ValueError(f"checkpoint {js} is a {config.get('role')!r} policy, not a {role!r}")
    with warnings.catch_warnings():  # torch 2.13 deprecates TorchScript for torch.export, which
        warnings.simplefilter("ignore", DeprecationWarning)  # cannot trace RLlib's RLModules yet
        actor = torch.jit.load(str(pt), map_location="cpu").eval()
    return CoTrainedAgent(actor, config, dt=dt, m=m)


def load(path: str | Path, role: str | None = None, *, dt: float | None = None, m: int = 2):
    """An exported policy: ``path`` is a run folder (with ``role``) or ``<stem>[.pt|.json]``."""
    path = Path(path)
    if path.is_dir():
        if role not in ("robot", "human"):
            raise ValueError(f"{path} is a run folder: give role 'robot' or 'human', got {role!r}")
        path = path / role
    stem = path.with_suffix("") if path.suffix in (".pt", ".json") else path
    return _read(stem.with_suffix(".pt"), stem.with_suffix(".json"), role, dt, m)


def load_shipped(name: str, role: str, *, dt: float | None = None, m: int = 2):
    """A shipped co-trained policy by registered name and role."""
    if name not in SHIPPED:
        raise ValueError(f"unknown shipped co-trained policy {name!r}; valid: {sorted(SHIPPED)}")
    root = resources.files("hri_games.agents.checkpoints")
    stem = f"{SHIPPED[name]}_{role}"
    with (
        resources.as_file(root / f"{stem}.pt") as pt,
        resources.as_file(root / f"{stem}.json") as js,
    ):
        return _read(Path(pt), Path(js), role, dt, m)


def cotrained_factory(role: str, name: str):
    """The registry's factory of the shipped co-trained ``role`` policy ``name``."""

    def make(*, dt: float | None = None, m: int = 2):
        return load_shipped(name, role, dt=dt, m=m)

    make.__name__ = make.__qualname__ = f"make_{name}_{role}"
    make.__doc__ = f"The shipped co-trained {role} {name!r} as an agent (see load_shipped)."
    return make
