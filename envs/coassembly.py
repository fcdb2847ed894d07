"""The CoAssembly PettingZoo ParallelEnv (spec page: :mod:`hri_games.envs.coassembly_v1`).

A thin dict-API shell over :class:`~hri_games.envs.simulation.Simulation` with one env: it checks
the actions, turns the simulation's :class:`~hri_games.envs.simulation.StepResult` into per-agent
dicts and infos, manages ``agents``, and renders.
"""

from __future__ import annotations

import operator
import time
from typing import TYPE_CHECKING, ClassVar

import numpy as np
from pettingzoo import ParallelEnv

from hri_games._validation import check_options, check_seed
from hri_games.envs.config import config_from_kwargs
from hri_games.envs.simulation import AGENTS, TERMS, Simulation
from hri_games.envs.spaces import (
    action_space,
    check_action_shape,
    observation_space,
    state_slices,
    state_space,
)
from hri_games.envs.stages import joint_action, result_column, result_columns
from hri_games.errors import NonFiniteError

if TYPE_CHECKING:
    from hri_games.envs.render import HumanWindow, TopView

__all__ = ["CoAssemblyEnv"]

RENDER_SIZE = (480, 480)  # (width, height) of rgb_array frames
_HUMAN_FPS = 30.0  # refresh cap of the human-mode window (wall clock)
# What CoAssemblyEnv._step_numbers takes from a step's result row, in order (the names of
# _infos' unpacking): the flags and the code, then each agent's reward, cost and cost terms.
_STEP_NUMBERS = (
    "terminated",
    "truncated",
    "safety",
    *(f"{agent}_{name}" for agent in AGENTS for name in ("reward", "cost", *TERMS)),
)
_ROBOT_REWARD, _HUMAN_REWARD = (_STEP_NUMBERS.index(f"{agent}_reward") for agent in AGENTS)
# A reset's numbers: no step, no cost, no penalty (a reward of -0.0 makes the penalty +0.0).
_RESET_NUMBERS = tuple(-0.0 if name.endswith("_reward") else 0.0 for name in _STEP_NUMBERS)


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
        # The infos' state fields (_infos), and the result row's numbers each step reads, in the
        # order of _STEP_NUMBERS: one C call takes them all from the row's list.
        self._info_slices = tuple(sl[name] for name in ("x", "x_dot", "x_d", "x_d_dot", "x_h",
                                  "f_measured", "robot_stiffness", "human_stiffness"))  # fmt: skip
        self._t, self._engaged = sl["t"].start, sl["engaged"].start
        columns = result_columns(config.m)
        self._u_mean, self._f_mean = columns["u_mean"], columns["f_mean"]
        self._step_numbers = operator.itemgetter(
            *(_result_column(columns, name) for name in _STEP_NUMBERS)
        )
        self._obs_size = {a: self._observation_spaces[a].shape[0] for a in AGENTS}
        robot_dim = self._action_spaces["robot"].shape[0]
        self._robot_shape = self._action_spaces["robot"].shape
        self._human_shape = self._action_spaces["human"].shape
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
        self.agents = []  # a reset that fails leaves no episode: step() refuses until one works
        check_seed(seed, "seed")  # None, an int >= 0 (not a bool) or a SeedSequence
        check_options(options)
        row = self._sim.reset_env(0, seed, options)
        self._view = None
        self.agents = list(AGENTS)
        m = self.config.m  # no step yet: zero forces, nothing integrated
        infos = self._infos(row, np.zeros(m), np.zeros(m), _RESET_NUMBERS)  # row: a copy
        observations = self._observations(row)
        if self.render_mode == "human":
            self.render()
        return observations, infos

    def step(self, actions: dict):
        """One control step: ``actions = {"robot": a_r, "human": a_h}`` (see the spec page)."""
        if not self.agents:
            if self._closed:  # both backends alike (the kuka one would refuse, the point not)
                raise RuntimeError("step() called after close(): make a new env")
            raise RuntimeError(
                "step() called without a running episode (it ended, or reset() was never "
                "called): call reset() first"
            )
        state, flat, _ = self._sim.advance(self._check_actions(actions))
        row = state[0]
        numbers = self._step_numbers(flat.tolist())
        terminated, truncated = numbers[0] != 0.0, numbers[1] != 0.0
        rewards = {"robot": numbers[_ROBOT_REWARD], "human": numbers[_HUMAN_REWARD]}
        terminations = {"robot": terminated, "human": terminated}
        truncations = {"robot": truncated, "human": truncated}
        # The infos' arrays: views of a copy of the row (a caller who writes them leaves state()
        # alone) and of the step's result (u, f: nothing writes it again).
        infos = self._infos(row.copy(), flat[self._u_mean], flat[self._f_mean], numbers)
        if terminated or truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return self._observations(row), rewards, terminations, truncations, infos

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
        robot = check_action_shape("robot", actions["robot"], self._robot_shape)
        human = check_action_shape("human", actions["human"], self._human_shape)
        joint = self._joint
        if not joint_action(robot, human, joint):  # copied into the joint row, then checked
            for agent, a in (("robot", robot), ("human", human)):
                if not np.isfinite(a).all():
                    raise NonFiniteError(
                        f"action of agent {agent!r} must be finite (no NaN or inf), got {a}"
                    )
        return joint

    def _observations(self, row: np.ndarray) -> dict[str, np.ndarray]:
        """Each agent's observation, its own float32 copy of the first entries of ``row``."""
        human = row[: self._obs_size["human"]].astype(np.float32)
        return {"robot": human[: self._obs_size["robot"]].copy(), "human": human}

    def _infos(self, row: np.ndarray, u: np.ndarray, f: np.ndarray, numbers: tuple) -> dict:
        """The spec page's infos from the state ``row`` (the caller's copy: they hold views), the
        step's mean forces ``u``, ``f`` and its ``numbers`` (:data:`_STEP_NUMBERS`). Numbers and
        numeric arrays only; the arrays and the state's numbers are shared by the two agents'
        dicts, the cost terms are flat keys ``cost_<term>``.

        Written out key by key, the robot's dict then a copy with the human's own entries: a
        dict per agent merged from a common one cost the 1 kHz step 0.65 us (a tenth)."""
        x, x_dot, x_d, x_d_dot, x_h, f_measured, robot_k, human_k = self._info_slices
        (_, _, safety, reward, cost, tracking, velocity, robot_effort, human_effort,
         human_reward, human_cost, *human_terms) = numbers  # fmt: skip
        robot = {
            "x": row[x], "x_dot": row[x_dot], "x_d": row[x_d], "x_d_dot": row[x_d_dot],
            "x_h": row[x_h], "t": row.item(self._t), "engaged": row.item(self._engaged),
            "u": u, "f": f, "f_measured": row[f_measured], "robot_stiffness": row[robot_k],
            "human_stiffness": row[human_k], "safety": int(safety),
            "cost": cost, "cost_tracking": tracking, "cost_velocity": velocity,
            "cost_robot_effort": robot_effort, "cost_human_effort": human_effort,
            "termination_penalty": -reward - cost,  # what the reward charges beyond the cost
        }  # fmt: skip
        human = robot.copy()
        human["cost"] = human_cost
        human["cost_tracking"], human["cost_velocity"] = human_terms[0], human_terms[1]
        human["cost_robot_effort"], human["cost_human_effort"] = human_terms[2], human_terms[3]
        human["termination_penalty"] = -human_reward - human_cost
        return {"robot": robot, "human": human}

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

    _closed = False  # set by close(); a class default, so that __init__ may close on failure

    def close(self) -> None:
        """Release the physics client and the window; calling it twice is harmless. The env is
        then done: step() and reset() raise RuntimeError (reset: the backend's refusal)."""
        self._closed = True
        self.agents = []  # no running episode: step() refuses
        sim = getattr(self, "_sim", None)
        if sim is not None:
            sim.backend.close()
        if self._window is not None:
            self._window.close()
            self._window = None


def _result_column(columns: dict[str, slice], name: str) -> int:
    """The column of a :data:`_STEP_NUMBERS` name in a result row read as flat float64
    (``columns``: :func:`~hri_games.envs.stages.result_columns`): a field's (terminated,
    truncated, safety), or ``"{agent}_{field}"``'s (``"human_robot_effort"``: the human's
    term)."""
    if name in columns:
        return result_column(columns, name)
    agent, _, field = name.partition("_")
    return result_column(columns, field, agent)
