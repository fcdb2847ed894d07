"""The CoAssembly PettingZoo ParallelEnv (spec page: :mod:`hri_games.envs.coassembly_v1`).

A thin dict-API shell over :class:`~hri_games.envs.simulation.Simulation` with one env: it checks
the actions, turns the simulation's :class:`~hri_games.envs.simulation.StepResult` into per-agent
dicts and infos, manages ``agents``, and renders.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, ClassVar

import numpy as np
from pettingzoo import ParallelEnv

from hri_games._validation import check_seed
from hri_games.envs.config import config_from_kwargs
from hri_games.envs.simulation import AGENTS, TERMS, Simulation
from hri_games.envs.spaces import (
    action_space,
    check_action_shape,
    observation_space,
    state_slices,
    state_space,
)
from hri_games.envs.stages import joint_action, result_columns
from hri_games.errors import NonFiniteError

if TYPE_CHECKING:
    from hri_games.envs.render import HumanWindow, TopView

__all__ = ["CoAssemblyEnv"]

RENDER_SIZE = (480, 480)  # (width, height) of rgb_array frames
_HUMAN_FPS = 30.0  # refresh cap of the human-mode window (wall clock)


class CoAssemblyEnv(ParallelEnv):
    """Robot and human co-carry a workpiece; see :mod:`hri_games.envs.coassembly_v1`.

    Keyword arguments: the Arguments table of the spec page (unknown ones raise TypeError).
    """

    metadata: ClassVar[dict] = {
        "render_modes": ["human", "rgb_array"],
        "render_fps": 1000,
        "name": "coassembly_v1",
        "is_parallelizable": True,
    }

    def __init__(self, **kwargs) -> None:
        self.config = config = config_from_kwargs(kwargs)
        # render_fps depends on control_dt: a new dict on the instance, the class dict untouched.
        self.metadata = {  # type: ignore[misc]  # PettingZoo declares it a ClassVar
            **type(self).metadata,
            "render_fps": round(1.0 / config.control_dt),
        }
        self.render_mode = config.render_mode
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        self._observation_spaces = {a: observation_space(a, config.m) for a in AGENTS}
        self._action_spaces = {
            "robot": action_space("robot", config.robot_action, config.m),
            "human": action_space("human", config.human_action, config.m),
        }
        self.state_space = state_space(config.m)
        self._slices = sl = state_slices(config.m)
        # The infos' state fields (_infos); the result's columns, per agent (cost, reward, terms)
        self._info_slices = tuple(sl[name] for name in ("x", "x_dot", "x_d", "x_d_dot", "x_h",
                                  "f_measured", "robot_stiffness", "human_stiffness"))  # fmt: skip
        self._t, self._engaged = sl["t"].start, sl["engaged"].start
        self._result_columns = columns = result_columns(config.m)
        terms = columns["terms"].start
        self._agent_columns = [
            (columns["cost"].start + j, columns["reward"].start + j,
             slice(terms + j * len(TERMS), terms + (j + 1) * len(TERMS)))
            for j in range(len(AGENTS))
        ]  # fmt: skip
        self._obs_size = {a: self._observation_spaces[a].shape[0] for a in AGENTS}
        robot_dim = self._action_spaces["robot"].shape[0]
        self._action_shapes = {a: space.shape for a, space in self._action_spaces.items()}
        self._joint = np.zeros((1, robot_dim + self._action_spaces["human"].shape[0]))
        self._view: TopView | None = None
        self._window: HumanWindow | None = None
        self._last_frame = 0.0
        if self.render_mode == "human":  # fail here, with the fix, if there is no display
            from hri_games.envs.render import HumanWindow, require_display

            require_display()
            if config.backend == "point":
                self._window = HumanWindow()
        try:
            self._sim = Simulation(config, num_envs=1)
        except BaseException:
            self.close()
            raise

    # -- spaces --------------------------------------------------------------------------------
    def observation_space(self, agent: str):
        """The agent's observation space (the same object on every call)."""
        return self._space(self._observation_spaces, agent)

    def action_space(self, agent: str):
        """The agent's action space (the same object on every call)."""
        return self._space(self._action_spaces, agent)

    @staticmethod
    def _space(table: dict, agent: str):
        try:
            return table[agent]
        except (KeyError, TypeError):
            raise ValueError(f"unknown agent {agent!r}; agents are {list(AGENTS)}") from None

    # -- episode -------------------------------------------------------------------------------
    def reset(self, seed=None, options=None):
        """Start an episode. ``seed``: int, ``numpy.random.SeedSequence`` or None (continue the
        env's generator; fresh entropy on a new env). ``options``: ``scenario``, ``randomize``,
        ``initial_offset`` (see the spec page)."""
        check_seed(seed, "seed")  # None, an int >= 0 (not a bool) or a SeedSequence
        if options is not None and not isinstance(options, dict):
            raise TypeError(f"options must be a dict or None, got {options!r}")
        self.agents = []  # a reset that fails leaves no episode: step() refuses until one works
        row = self._sim.reset_env(0, seed, options)
        self._view = None
        self.agents = list(AGENTS)
        observations, infos = self._observations(row), self._infos(row)
        if self.render_mode == "human":
            self.render()
        return observations, infos

    def step(self, actions: dict):
        """One control step: ``actions = {"robot": a_r, "human": a_h}`` (see the spec page)."""
        if not self.agents:
            raise RuntimeError(
                "step() called without a running episode (it ended, or reset() was never "
                "called): call reset() first"
            )
        result = self._sim.step(self._check_actions(actions))
        row, flat = result.state[0], result.flat
        numbers = flat.tolist()  # every number of the step (stages.result_dtype's layout)
        columns = self._result_columns
        terminated = numbers[columns["terminated"].start] != 0.0
        truncated = numbers[columns["truncated"].start] != 0.0
        rewards = dict(zip(AGENTS, numbers[columns["reward"]], strict=True))
        terminations = {"robot": terminated, "human": terminated}
        truncations = {"robot": truncated, "human": truncated}
        observations, infos = self._observations(row), self._infos(row, flat, numbers)
        if terminated or truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def _check_actions(self, actions) -> np.ndarray:
        """The joint ``(1, robot_dim + human_dim)`` float64 action (a buffer reused every step:
        the simulation copies what it keeps); bad input raises ValueError naming the agent."""
        if not isinstance(actions, dict):
            raise ValueError(
                f"actions must be a dict {{agent: action}} for {list(AGENTS)}, "
                f"got {type(actions).__name__}"
            )
        if len(actions) != 2 or "robot" not in actions or "human" not in actions:
            unknown = sorted(map(repr, set(actions) - set(AGENTS)))
            if unknown:
                raise ValueError(f"unknown agent(s) {', '.join(unknown)}; agents: {list(AGENTS)}")
            missing = [a for a in AGENTS if a not in actions]
            raise ValueError(f"missing action for agent(s) {missing}: every agent acts each step")
        robot, human = self._check_shape("robot", actions), self._check_shape("human", actions)
        joint = self._joint
        if not joint_action(robot, human, joint):  # copied into the joint row, then checked
            for agent, a in (("robot", robot), ("human", human)):
                if not np.isfinite(a).all():
                    raise NonFiniteError(
                        f"action of agent {agent!r} must be finite (no NaN or inf), got {a}"
                    )
        return joint

    def _check_shape(self, agent: str, actions: dict) -> np.ndarray:
        return check_action_shape(agent, actions[agent], self._action_shapes[agent])

    def _observations(self, row: np.ndarray) -> dict[str, np.ndarray]:
        return {a: row[:size].astype(np.float32) for a, size in self._obs_size.items()}

    def _infos(self, row: np.ndarray, flat=None, numbers=None) -> dict[str, dict]:
        """The spec page's infos from the state ``row`` and the step's numbers (``flat``: the
        step's result row as float64, ``numbers`` the same as a list; None after a reset:
        nothing integrated yet): numbers and numeric arrays only (copies, shared between the two
        agents' dicts); the cost terms are flat keys ``cost_<term>``."""
        row = row.copy()
        x, x_dot, x_d, x_d_dot, x_h, f_measured, robot_k, human_k = self._info_slices
        if numbers is None:
            zeros = np.zeros(self.config.m)
            u, f, safety = zeros, zeros.copy(), 0
            per_agent = [(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)] * 2
        else:  # u, f: views of the step's own result, never written again
            columns = self._result_columns
            u, f = flat[columns["u_mean"]], flat[columns["f_mean"]]
            safety = int(numbers[columns["safety"].start])
            per_agent = []
            for cost, reward, terms in self._agent_columns:  # cost, the terms, the penalty
                per_agent.append((numbers[cost], *numbers[terms], -numbers[reward] - numbers[cost]))
        common = {
            "x": row[x], "x_dot": row[x_dot], "x_d": row[x_d], "x_d_dot": row[x_d_dot],
            "x_h": row[x_h], "t": float(row[self._t]), "engaged": float(row[self._engaged]),
            "u": u, "f": f, "f_measured": row[f_measured], "robot_stiffness": row[robot_k],
            "human_stiffness": row[human_k], "safety": safety,
        }  # fmt: skip
        infos = {}  # the cost terms in TERMS order, as the keys COST_TERM_KEYS
        for agent, (cost, tracking, velocity, robot_effort, human_effort, penalty) in zip(
            AGENTS, per_agent, strict=True
        ):
            infos[agent] = {
                **common,
                "cost": cost,
                "cost_tracking": tracking,
                "cost_velocity": velocity,
                "cost_robot_effort": robot_effort,
                "cost_human_effort": human_effort,
                "termination_penalty": penalty,
            }
        return infos

    def state(self) -> np.ndarray:
        """The global state (layout: :mod:`hri_games.envs.spaces`), float32, a copy."""
        return self._sim.state[0].astype(np.float32)

    # -- rendering -----------------------------------------------------------------------------
    def render(self):
        """``rgb_array``: a ``(480, 480, 3)`` uint8 frame (point: numpy top view; kuka: the
        backend's TinyRenderer). ``human``: the matplotlib window (point) or the PyBullet GUI
        (kuka, live by itself); returns None. Without a render_mode: a warning, None."""
        if self.render_mode is None:
            from gymnasium import logger

            logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        if self.config.backend == "kuka":
            if self.render_mode == "rgb_array":
                return self._sim.backend.render(*RENDER_SIZE)
            return None
        if self.render_mode == "human":
            now = time.monotonic()
            if now - self._last_frame >= 1.0 / _HUMAN_FPS or not self.agents:
                self._last_frame = now
                self._window.show(self._frame())
            return None
        return self._frame()

    def _frame(self) -> np.ndarray:
        from hri_games.envs.render import TopView

        if self._view is None:
            scenario = self._sim.scenarios[0]
            assert scenario is not None  # set by reset(), which render() needs first
            self._view = TopView(scenario, *RENDER_SIZE)
        row, sl = self._sim.state[0], self._slices
        return self._view.draw(
            row[sl["x"]], row[sl["x_d"]], row[sl["x_h"]], row[sl["f_measured"]],
            row[sl["engaged"].start],
        )  # fmt: skip

    def close(self) -> None:
        """Release the physics client and the window; calling it twice is harmless."""
        sim = getattr(self, "_sim", None)
        if sim is not None:
            sim.backend.close()
        if self._window is not None:
            self._window.close()
            self._window = None
