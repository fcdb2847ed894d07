"""Flat keyword arguments of the CoAssembly env -> one frozen, validated configuration.

``gymnasium.make`` and ``pettingzoo.make`` forward flat keywords; inside the env they become a
:class:`CoAssemblyConfig`, validated once in ``__post_init__`` (never per step). Unknown keywords
raise TypeError listing the valid ones; bad values raise ValueError naming the argument.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from hri_games._validation import check_number, check_positive_scalar
from hri_games.cost import QuadraticCost
from hri_games.envs.backends import BACKENDS, check_backend_options
from hri_games.model import ImpedanceModel
from hri_games.scenarios import Scenario, get_scenario

__all__ = [
    "GAMES",
    "HUMAN_ACTIONS",
    "MAX_FORCE_NOISE_STD",
    "MAX_PHYSICS_STEPS_PER_EPISODE",
    "MAX_SUBSTEPS",
    "RENDER_MODES",
    "ROBOT_ACTIONS",
    "CoAssemblyConfig",
    "check_episode_length",
    "config_from_kwargs",
    "termination_penalties",
]

# Limits at the edge (every one named in its error). Episodes are precomputed at reset, about
# 180 B per physics step: 2e6 steps is 360 MB. A control step of more than 1e4 physics steps is
# a configuration mistake (1 kHz physics, 10 s per action). Sensor noise above 1e4 N (a hundred
# times the largest force the agents command) is no measurement, and keeps float32
# observations far from overflow (3.4e38) whatever the draw.
MAX_PHYSICS_STEPS_PER_EPISODE = 2_000_000
MAX_SUBSTEPS = 10_000
MAX_FORCE_NOISE_STD = 1e4  # N

GAMES = ("coordination", "general_sum")
ROBOT_ACTIONS = ("stiffness", "log_stiffness", "force")
HUMAN_ACTIONS = ("impedance", "force")
RENDER_MODES = ("human", "rgb_array")


def _choice(value, name: str, valid: tuple[str, ...]) -> None:
    if value not in valid:
        raise ValueError(f"{name} must be one of {list(valid)}, got {value!r}")


def _non_negative(value, name: str, high: float | None = None, unit: str = "") -> float:
    return check_number(value, name, low=0.0, high=high, unit=unit)


def check_episode_length(duration: float, physics_dt: float, where: str = "") -> None:
    """Refuse an episode of more than :data:`MAX_PHYSICS_STEPS_PER_EPISODE` physics steps."""
    steps = duration / physics_dt
    if not steps <= MAX_PHYSICS_STEPS_PER_EPISODE:
        raise ValueError(
            f"{where}an episode of {duration} s at physics_dt = {physics_dt} s is {steps:.3g} "
            f"physics steps, more than MAX_PHYSICS_STEPS_PER_EPISODE = "
            f"{MAX_PHYSICS_STEPS_PER_EPISODE} (each is precomputed at reset): raise physics_dt"
        )


def _per_axis_std(value, name: str, high: float, m: int = 2) -> float | tuple[float, ...]:
    """A std in ``[0, high]`` N for every axis (float) or one per axis (tuple of ``m``)."""
    if isinstance(value, (str, bytes, dict)) or not hasattr(value, "__len__"):
        return _non_negative(value, name, high, "N")
    if len(value) != m:
        raise ValueError(f"{name} must be a number or {m} numbers (one per axis), got {value!r}")
    return tuple(_non_negative(v, f"{name}[{i}]", high, "N") for i, v in enumerate(value))


@dataclass(frozen=True)
class CoAssemblyConfig:
    """Everything that defines a CoAssembly env instance (the Arguments table of the spec page).

    ``scenario`` is resolved to a :class:`Scenario`, ``control_dt=None`` to ``physics_dt``,
    ``human_cost`` / ``robot_cost`` / ``impedance`` ``None`` to the paper's values.
    """

    backend: str = "point"
    # Fields given as a name or None are resolved in __post_init__; annotated with their type after.
    scenario: Scenario = "case2"  # type: ignore[assignment]  # a name or a Scenario
    game: str = "coordination"
    robot_action: str = "stiffness"
    human_action: str = "impedance"
    physics_dt: float = 1e-3
    control_dt: float = None  # type: ignore[assignment]  # None: physics_dt
    force_noise_std: float | tuple[float, ...] = 0.0  # N: every axis, or one value per axis
    force_noise_lowpass_std: float = 0.0
    force_noise_bandwidth_hz: float = 2.0
    randomize: bool = False
    termination_penalty: float | str = "auto"
    max_cycles: int | None = None
    human_cost: QuadraticCost = None  # type: ignore[assignment]  # None: the paper's
    robot_cost: QuadraticCost = None  # type: ignore[assignment]  # None: the paper's
    impedance: ImpedanceModel = None  # type: ignore[assignment]  # None: the paper's
    render_mode: str | None = None
    backend_options: dict | None = None  # the backend's own options (kuka: KukaOptions fields)
    substeps: int = field(init=False)  # physics steps per control step

    def __post_init__(self) -> None:
        _choice(self.backend, "backend", BACKENDS)
        _choice(self.game, "game", GAMES)
        _choice(self.robot_action, "robot_action", ROBOT_ACTIONS)
        _choice(self.human_action, "human_action", HUMAN_ACTIONS)
        if self.render_mode is not None:
            _choice(self.render_mode, "render_mode", RENDER_MODES)
        if not isinstance(self.randomize, bool):
            raise ValueError(f"randomize must be a bool, got {self.randomize!r}")
        set_ = object.__setattr__
        set_(self, "scenario", _scenario(self.scenario, "scenario"))
        physics_dt = check_positive_scalar(self.physics_dt, "physics_dt")
        control_dt = physics_dt if self.control_dt is None else self.control_dt
        control_dt = check_positive_scalar(control_dt, "control_dt")
        ratio = control_dt / physics_dt
        if not ratio <= MAX_SUBSTEPS:
            raise ValueError(
                f"control_dt / physics_dt = {ratio:.3g} physics steps per control step, more "
                f"than MAX_SUBSTEPS = {MAX_SUBSTEPS} (control_dt = {control_dt} s, physics_dt "
                f"= {physics_dt} s)"
            )
        substeps = round(ratio)
        if substeps < 1 or abs(substeps * physics_dt - control_dt) > 1e-9 * control_dt:
            raise ValueError(
                f"control_dt must be a positive integer multiple of physics_dt = {physics_dt} s, "
                f"got control_dt = {control_dt} s"
            )
        set_(self, "physics_dt", physics_dt)
        set_(self, "control_dt", substeps * physics_dt)
        set_(self, "substeps", substeps)
        check_episode_length(self.scenario.duration, physics_dt, f"scenario {self.scenario.name}: ")
        std = _per_axis_std(self.force_noise_std, "force_noise_std", MAX_FORCE_NOISE_STD)
        set_(self, "force_noise_std", std)
        name = "force_noise_lowpass_std"
        set_(self, name, _non_negative(getattr(self, name), name, MAX_FORCE_NOISE_STD, "N"))
        bandwidth = check_positive_scalar(self.force_noise_bandwidth_hz, "force_noise_bandwidth_hz")
        set_(self, "force_noise_bandwidth_hz", bandwidth)
        for name in ("human_cost", "robot_cost"):
            set_(self, name, _cost(getattr(self, name), name))
        set_(self, "termination_penalty", _termination_penalty(self.termination_penalty))
        if self.max_cycles is not None and (
            isinstance(self.max_cycles, bool)
            or not isinstance(self.max_cycles, (int, np.integer))
            or self.max_cycles < 1
        ):
            raise ValueError(
                f"max_cycles must be a positive integer (control steps) or None, "
                f"got {self.max_cycles!r}"
            )
        if self.max_cycles is not None:
            set_(self, "max_cycles", int(self.max_cycles))
        impedance = ImpedanceModel.paper() if self.impedance is None else self.impedance
        if not isinstance(impedance, ImpedanceModel) or impedance.m != 2:
            raise ValueError(f"impedance must be an ImpedanceModel with m = 2, got {impedance!r}")
        set_(self, "impedance", impedance)
        set_(self, "backend_options", check_backend_options(self.backend, self.backend_options))

    @property
    def m(self) -> int:
        """Cartesian axes (the planar task: 2)."""
        return 2


def _termination_penalty(value) -> float | str:
    if value == "auto" and isinstance(value, str):
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(
            f"termination_penalty must be 'auto' or a finite number >= 0 (0 disables it), "
            f"got {value!r}"
        )
    return _non_negative(value, "termination_penalty")


def termination_penalties(config: CoAssemblyConfig, scenario: Scenario) -> dict[str, float]:
    """Each agent's reward penalty for a safety termination in ``scenario``.

    ``"auto"``: the agent's cost of holding the force limit on every axis for the whole episode,
    ``duration * trace(R2) * force_limit**2`` (R2: the human-force weight of the agent's cost
    (5); coordination: the human's weights for both). With the paper's weights and case 1/2
    (150 N, 12 s) that is 162, two orders of magnitude above a complete episode of the fixed
    300 N/m robot, so a policy never gains by ending the episode at a safety limit. A number
    is used as given for both agents; 0 disables the term.
    """
    if config.termination_penalty != "auto":
        value = float(config.termination_penalty)
        return {"robot": value, "human": value}
    bound = scenario.duration * scenario.force_limit**2
    robot_cost = config.robot_cost if config.game == "general_sum" else config.human_cost
    return {
        "robot": bound * float(np.trace(robot_cost.R2)),
        "human": bound * float(np.trace(config.human_cost.R2)),
    }


def _scenario(value, name: str) -> Scenario:
    if not isinstance(value, (str, Scenario)):
        raise ValueError(f"{name} must be a scenario name or a Scenario, got {value!r}")
    try:
        return get_scenario(value)
    except ValueError as err:
        raise ValueError(f"{name}: {err}") from None


def _cost(value, name: str) -> QuadraticCost:
    if value is None:
        return QuadraticCost.paper()
    if not isinstance(value, QuadraticCost) or value.m != 2:
        raise ValueError(f"{name} must be a QuadraticCost with m = 2 or None, got {value!r}")
    return value


VALID_KWARGS = tuple(f.name for f in fields(CoAssemblyConfig) if f.init)


def config_from_kwargs(kwargs: dict) -> CoAssemblyConfig:
    """Validate flat keywords into a :class:`CoAssemblyConfig`; unknown names raise TypeError."""
    unknown = sorted(set(kwargs) - set(VALID_KWARGS))
    if unknown:
        raise TypeError(
            f"unknown keyword argument(s) {unknown} for the CoAssembly env; "
            f"valid: {sorted(VALID_KWARGS)}"
        )
    return CoAssemblyConfig(**kwargs)


def resolve_scenario(value) -> Scenario:
    """A reset option ``scenario`` (name or Scenario) as a Scenario, errors naming the option."""
    return _scenario(value, "options['scenario']")
