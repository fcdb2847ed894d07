"""Learned baselines: stable-baselines3 checkpoints behind the agents' protocol, loaded by name.

``make_robot("ppo")``, ``make_robot("sac")`` and ``make_human("ppo_human")`` load the checkpoints
shipped in ``hri_games/agents/checkpoints/`` (read with ``importlib.resources``, so they work from
an installed wheel). Each checkpoint is an SB3 ``.zip`` and a ``.json`` config written by
:mod:`hri_games.agents.training`: algorithm, env id and kwargs, action mode, control period,
observation-normalisation statistics (SB3 ``VecNormalize``), library versions and git commit.

:class:`LearnedAgent` is a thin wrapper: ``role`` and ``action_mode`` from the config, ``predict``
with SB3's signature (normalises the raw observation as in training, then delegates to the SB3
policy), ``reset(seed=None)``. The learned agents are not part of the paper; they are the RL
baselines of the benchmark.

Deviation from the agents' convention (``dt`` defaults to 1e-3 s): a learned policy is trained at
one control period (0.01 s for the shipped ones); ``dt`` defaults to that period and a different
``dt`` is accepted with a warning (stiffness-mode policies map the state to a stiffness that the
env renders at the physics rate, so they remain meaningful at other rates, but not tuned).
"""

from __future__ import annotations

import json
import math
import warnings
from importlib import resources
from pathlib import Path

import numpy as np

from hri_games._validation import check_positive_scalar, check_seed
from hri_games.agents.base import Agent
from hri_games.agents.hyperparams import sb3_algorithm
from hri_games.interface import STIFFNESS_RANGE, stiffness_to_action

__all__ = ["ACTION_TRANSFORMS", "SHIPPED", "CheckpointError", "LearnedAgent",
           "apply_action_transform", "check_config", "load", "load_shipped", "run_dt"]  # fmt: skip

# registered name -> (role, checkpoint stem in hri_games/agents/checkpoints/)
SHIPPED = {"ppo": ("robot", "ppo_robot"), "sac": ("robot", "sac_robot"),
           "ppo_human": ("human", "ppo_human")}  # fmt: skip


ACTION_TRANSFORMS = ("log_stiffness",)


def apply_action_transform(action, transform: dict | None) -> np.ndarray:
    """The env action for a policy action under the checkpoint's ``action_transform``.

    ``{"name": "log_stiffness", "low": K_lo, "high": K_hi}`` (robot stiffness mode, N/m): the
    policy's ``b`` in [-1, 1] means ``K = K_lo (K_hi / K_lo)^((b + 1) / 2)`` per axis, sent as
    ``stiffness_to_action(K)``. A stiffness matters by ratios (the closed loop's pole is
    ``K / C_d``), and the useful range under a human's pull (tens to hundreds of N/m) is the
    bottom tenth of the env's linear 0-3000 N/m scale. ``None``: the action as is.
    """
    a = np.asarray(action, dtype=np.float64)
    if transform is None:
        return a.astype(np.float32)
    if transform.get("name") != "log_stiffness":
        raise ValueError(
            f"action_transform name must be one of {ACTION_TRANSFORMS}, got {transform!r}"
        )
    low, high = float(transform["low"]), float(transform["high"])
    stiffness = low * (high / low) ** ((np.clip(a, -1.0, 1.0) + 1.0) / 2.0)
    return stiffness_to_action(stiffness)


def run_dt(dt, trained_dt, who: str) -> float:
    """The control period a trained policy runs at: ``dt`` (s, finite and > 0), or ``trained_dt``
    (the checkpoint's) if None; a warning names ``who`` when the two differ (a policy's
    actions mean other things at another period)."""
    trained_dt = float(trained_dt)
    if dt is None:
        return trained_dt
    dt = check_positive_scalar(dt, "dt")
    if not np.isclose(dt, trained_dt):
        warnings.warn(
            f"{who} was trained at control_dt = {trained_dt} s, run at dt = {dt} s", stacklevel=3
        )
    return dt


class CheckpointError(ValueError):
    """A checkpoint's files are missing, unreadable or do not match the config schema; the
    message names the file and the key."""


_ROLES = {"robot": ("stiffness", "force"), "human": ("impedance", "force")}
_ALGOS = ("ppo", "sac", "td3")


def _number(config: dict, key: str, where: str, *, positive: bool = False) -> float:
    value = config.get(key)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise CheckpointError(f"{where}: key {key!r} must be a finite number, got {value!r}")
    if positive and not value > 0:
        raise CheckpointError(f"{where}: key {key!r} must be > 0, got {value!r}")
    return float(value)


def check_config(config, where: str, observation_size: int | None = None) -> dict:
    """Validate a checkpoint's JSON config against the schema :mod:`~.training` writes.

    Required keys and their types: ``role`` (robot|human), ``action_mode`` (one of the role's),
    ``algo`` (ppo|sac|td3), ``control_dt`` (finite, > 0 s) and ``observation_normalization``
    (``mean`` and ``var`` lists of ``observation_size`` finite numbers, ``var >= 0``, ``epsilon``
    and ``clip`` finite and > 0): a policy fed unnormalised observations acts differently, so
    the statistics are required, never optional. ``action_transform``: absent, null, or
    ``{"name": "log_stiffness", "low", "high"}`` with ``0 < low < high`` finite (stiffness-mode
    robots only). Errors name ``where`` (the file) and the key. Returns ``config``.
    """
    if not isinstance(config, dict):
        raise CheckpointError(
            f"{where}: the config must be a JSON object, got {type(config).__name__}"
        )
    missing = [k for k in ("role", "action_mode", "algo", "control_dt",
                           "observation_normalization") if k not in config]  # fmt: skip
    if missing:
        raise CheckpointError(f"{where}: missing required key(s) {missing}")
    role = config["role"]
    if role not in _ROLES:
        raise CheckpointError(f"{where}: key 'role' must be one of {list(_ROLES)}, got {role!r}")
    if config["action_mode"] not in _ROLES[role]:
        raise CheckpointError(
            f"{where}: key 'action_mode' must be one of {list(_ROLES[role])} for a {role}, "
            f"got {config['action_mode']!r}"
        )
    if config["algo"] not in _ALGOS:
        raise CheckpointError(
            f"{where}: key 'algo' must be one of {list(_ALGOS)}, got {config['algo']!r}"
        )
    _number(config, "control_dt", where, positive=True)
    norm = config["observation_normalization"]
    key = "observation_normalization"
    if not isinstance(norm, dict):
        raise CheckpointError(f"{where}: key {key!r} must be an object, got {norm!r}")
    for stat in ("mean", "var"):
        values = norm.get(stat)
        ok = isinstance(values, list) and all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in values
        )
        if not ok or not np.all(np.isfinite(np.asarray(values, dtype=float))):
            raise CheckpointError(
                f"{where}: key '{key}.{stat}' must be a list of finite numbers, got {values!r}"
            )
        assert isinstance(values, list)  # checked above
        if observation_size is not None and len(values) != observation_size:
            raise CheckpointError(
                f"{where}: key '{key}.{stat}' has {len(values)} entries, the policy observes "
                f"{observation_size}"
            )
    if min(norm["var"], default=0.0) < 0:
        raise CheckpointError(f"{where}: key '{key}.var' must be >= 0, got {norm['var']}")
    for stat in ("epsilon", "clip"):
        _number(norm, stat, f"{where}: key {key!r}", positive=True)
    transform = config.get("action_transform")
    if transform is not None:
        t_key = "action_transform"
        if not isinstance(transform, dict) or transform.get("name") not in ACTION_TRANSFORMS:
            raise CheckpointError(
                f"{where}: key {t_key!r} must be null or {{name: one of {list(ACTION_TRANSFORMS)}"
                f", low, high}}, got {transform!r}"
            )
        if (role, config["action_mode"]) != ("robot", "stiffness"):
            raise CheckpointError(f"{where}: key {t_key!r} applies to stiffness-mode robots only")
        low = _number(transform, "low", f"{where}: key {t_key!r}", positive=True)
        high = _number(transform, "high", f"{where}: key {t_key!r}", positive=True)
        if not low < high:
            raise CheckpointError(f"{where}: key {t_key!r} needs low < high, got {low}, {high}")
    return config


def _check_spaces(model, config: dict, where: str, observation_size: int, m: int) -> None:
    """The SB3 model's spaces against the config: flat Box observations of the role's size and
    a Box(-1, 1) action of ``m`` values."""
    from gymnasium import spaces

    obs, act = getattr(model, "observation_space", None), getattr(model, "action_space", None)
    if not isinstance(obs, spaces.Box) or obs.shape != (observation_size,):
        shape = getattr(obs, "shape", None)
        raise CheckpointError(
            f"{where}: the model observes {type(obs).__name__} of shape {shape}, a "
            f"{config['role']} with m = {m} sees ({observation_size},)"
        )
    width = m if config["role"] == "robot" or config["action_mode"] == "force" else 2 * m
    if not isinstance(act, spaces.Box) or act.shape != (width,):
        raise CheckpointError(
            f"{where}: the model acts in {act!r}, a {config['role']} in {config['action_mode']} "
            f"mode acts with Box(-1, 1, ({width},))"
        )
    if not (np.all(act.low == -1.0) and np.all(act.high == 1.0)):
        raise CheckpointError(f"{where}: the model's action space must be Box(-1, 1), got {act}")


def _read_config(path: Path) -> dict:
    try:
        return json.loads(path.read_bytes().decode("utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"checkpoint config {path}: unreadable ({exc})") from None


def _load_model(algo: str, model_path, where: str):
    try:
        return sb3_algorithm(algo).load(model_path, device="cpu")
    except Exception as exc:  # SB3 raises zipfile, pickle, torch and KeyErrors for bad files
        raise CheckpointError(
            f"checkpoint model {where}: cannot load ({type(exc).__name__}: {exc})"
        ) from None


def _float64_layers(model, algo: str) -> dict:
    """Float64 copies of the actor's layers: ``latent``, ``mean`` and PPO's/SAC's ``log_std``."""
    import copy

    import torch
    from stable_baselines3.common.torch_layers import FlattenExtractor

    policy = model.policy
    if getattr(policy, "use_sde", False):
        raise ValueError(f"{algo} checkpoint uses gSDE exploration, which is not supported")
    if algo == "ppo":
        extractor = policy.pi_features_extractor
        parts = {"latent": policy.mlp_extractor.policy_net, "mean": policy.action_net}
    elif algo == "sac":
        actor = policy.actor
        extractor = actor.features_extractor
        parts = {"latent": actor.latent_pi, "mean": actor.mu, "log_std": actor.log_std}
    else:  # td3: mu is the whole MLP, ending in tanh
        extractor = policy.actor.features_extractor
        parts = {"latent": torch.nn.Identity(), "mean": policy.actor.mu}
    if not isinstance(extractor, FlattenExtractor):
        raise ValueError(f"{algo} checkpoint: only the MlpPolicy's flat observations are supported")
    layers = {k: copy.deepcopy(v).double().eval() for k, v in parts.items()}
    if algo == "ppo":
        layers["log_std"] = policy.log_std.detach().double()
    return layers


class LearnedAgent(Agent):
    """An SB3 model as a robot or human agent.

    After each single-observation ``predict`` of a stiffness-mode robot, :attr:`stiffness` holds
    the commanded stiffness (N/m per axis, ``(m,)``), as the impedance agents expose it; batched
    calls leave it unchanged.

    Args:
        model: a loaded SB3 ``BaseAlgorithm``.
        config: the checkpoint's JSON config (see :mod:`hri_games.agents.checkpoint_config`).
        dt: control period in s; default: the period the policy was trained at.
        m: number of axes (the shipped policies are planar, m = 2).
    """

    batched = True

    def __init__(
        self, model, config: dict, *, dt: float | None = None, m: int = 2, source: str = "config"
    ) -> None:
        super().__init__(m=m)
        role = config.get("role") if isinstance(config, dict) else None
        size = self.layout.robot_size if role == "robot" else self.layout.human_size
        check_config(config, source, size)
        _check_spaces(model, config, source, size, self.m)
        self.model = model
        self.config = config
        self.role = config["role"]
        self.action_mode = config["action_mode"]
        self.algo = config["algo"]
        self.dt = run_dt(dt, config["control_dt"], f"{self.algo} {self.role}")
        norm = config["observation_normalization"]  # required: check_config
        self._mean = np.asarray(norm["mean"], dtype=np.float64)
        self._std = np.sqrt(np.asarray(norm["var"]) + norm["epsilon"])
        self._clip = float(norm["clip"])
        self.action_transform = config.get("action_transform")
        self.stiffness = None  # N/m per axis, the last commanded (stiffness-mode robots)
        self._net = _float64_layers(model, self.algo)
        self._rng = np.random.default_rng()

    @property
    def action_space(self):
        """The policy's action space (the env's too: both are Box(-1, 1))."""
        return self.model.action_space

    def reset(self, *, seed: int | None = None) -> None:
        """New episode (the policies are feed-forward); ``seed`` seeds stochastic actions."""
        if check_seed(seed, sequence=False) is not None:
            self._rng = np.random.default_rng(seed)

    def normalize(self, observation: np.ndarray) -> np.ndarray:
        """The observation as the policy saw it in training (``VecNormalize``), float64."""
        obs = np.asarray(observation, dtype=np.float64)
        return np.clip((obs - self._mean) / self._std, -self._clip, self._clip)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """SB3 protocol on one ``(n,)`` or a batch ``(N, n)`` of raw observations."""
        batch, single = self._check_observation(observation)
        mean, log_std = self._distribution(batch)
        if deterministic or log_std is None:  # TD3's policy is deterministic
            raw = mean
        else:  # sampled from the agent's own generator, not torch's global one
            raw = mean + np.exp(log_std) * self._rng.standard_normal(mean.shape)
        action = self._to_action_space(raw)
        action = apply_action_transform(action[0] if single else action, self.action_transform)
        if self.role == "robot" and self.action_mode == "stiffness" and single:
            low, high = STIFFNESS_RANGE  # the env's linear scale (hri_games.interface)
            self.stiffness = low + (np.clip(action, -1.0, 1.0) + 1.0) / 2.0 * (high - low)
        return action, state

    def _distribution(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Gaussian mean and log-std (pre-squash for SAC; TD3: its action, None) in float64.

        The policy runs on float64 copies of its layers, so a row's action does not depend on
        the batch it came in (float32 GEMM kernels differ in the last bit between batch sizes),
        which the agents' protocol requires; the result agrees with SB3's float32 ``predict``.
        """
        import torch
        from stable_baselines3.sac.policies import LOG_STD_MAX, LOG_STD_MIN

        net = self._net
        with torch.no_grad():
            x = torch.as_tensor(np.atleast_2d(self.normalize(obs)), dtype=torch.float64)
            latent = net["latent"](x)
            mean = net["mean"](latent)
            if self.algo == "ppo":
                log_std = net["log_std"].expand_as(mean)
            elif self.algo == "sac":
                log_std = torch.clamp(net["log_std"](latent), LOG_STD_MIN, LOG_STD_MAX)
            else:
                return mean.numpy(), None
        return mean.numpy(), log_std.numpy()

    def _to_action_space(self, raw: np.ndarray) -> np.ndarray:
        """As SB3's ``predict``: SAC squashes with tanh (TD3's net ends in tanh), both rescale
        [-1, 1] to the space; PPO clips to the space."""
        low, high = self.action_space.low, self.action_space.high
        if self.algo == "ppo":
            return np.clip(raw, low, high)
        squashed = np.tanh(raw) if self.algo == "sac" else raw
        return low + 0.5 * (squashed + 1.0) * (high - low)

    def _who(self) -> str:
        return f"LearnedAgent({self.algo})"

    def __repr__(self) -> str:
        return f"LearnedAgent({self.algo}, role={self.role!r}, action_mode={self.action_mode!r})"


def load(path: str | Path, *, dt: float | None = None, m: int = 2) -> LearnedAgent:
    """A checkpoint from disk: ``path`` with or without ``.zip``; its ``.json`` sits beside it."""
    path = Path(path)
    stem = path.with_suffix("") if path.suffix == ".zip" else path
    config_path, model_path = stem.with_suffix(".json"), stem.with_suffix(".zip")
    for p in (config_path, model_path):
        if not p.is_file():
            raise FileNotFoundError(f"checkpoint file {p} not found")
    config = check_config(_read_config(config_path), f"checkpoint config {config_path}")
    model = _load_model(config["algo"], model_path, str(model_path))
    return LearnedAgent(model, config, dt=dt, m=m, source=f"checkpoint config {config_path}")


def load_shipped(name: str, *, dt: float | None = None, m: int = 2) -> LearnedAgent:
    """A shipped checkpoint by registered name ("ppo", "sac", "ppo_human")."""
    if name not in SHIPPED:
        raise ValueError(f"unknown shipped checkpoint {name!r}; valid names: {sorted(SHIPPED)}")
    stem = SHIPPED[name][1]
    root = resources.files("hri_games.agents.checkpoints")
    with (
        resources.as_file(root / f"{stem}.zip") as model_path,
        resources.as_file(root / f"{stem}.json") as config_path,
    ):
        if not model_path.is_file():
            raise FileNotFoundError(f"shipped checkpoint {stem}.zip is missing from the package")
        where = f"shipped checkpoint config {stem}.json"
        config = check_config(_read_config(Path(config_path)), where)
        model = _load_model(config["algo"], model_path, f"{stem}.zip")
    return LearnedAgent(model, config, dt=dt, m=m, source=where)


def shipped_factory(name: str):
    def make(*, dt: float | None = None, m: int = 2) -> LearnedAgent:
        return load_shipped(name, dt=dt, m=m)

    make.__name__ = make.__qualname__ = f"make_{name}"
    make.__doc__ = f"The shipped {name!r} checkpoint as an agent (see load_shipped)."
    return make
