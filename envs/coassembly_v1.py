"""CoAssembly-v1: robot and human co-carry a workpiece, a two-agent differential game.

Description
-----------
The physical human-robot interaction task of Li, Tee, Yan, Chan, Wu and Limbu, *Adaptive Optimal
Control for Coordination in Physical Human-Robot Interaction* (IROS 2015), Section IV: a robot
end-effector with the Cartesian impedance (1) ``M_d x'' + C_d x' = u + f`` (``M_d = 3 g``,
``C_d = 10 N s/m`` per axis) carries a workpiece along a prescribed path ``x_d(t)``
P0 -> P1 -> P2 in a horizontal plane, while a human holding the end-effector may take it
elsewhere (case 2: to P1', then release). The robot (input ``u``) and the human (force ``f``) are
the two agents, ``"robot"`` and ``"human"``, acting simultaneously every control step.

Backends: ``"point"`` is model (1) itself, integrated exactly (matrix exponential, the
impedances rendered inside every physics step); ``"kuka"`` a PyBullet KUKA LBR iiwa under a
joint-torque Cartesian impedance controller (model (1) is then the designer's model, not the plant).

From other libraries: ``pettingzoo.make``-style ``hri_games/CoAssembly-v1`` (PettingZoo's
registry), the Gymnasium single-agent ids ``hri_games/CoAssemblyRobot-v1`` and
``hri_games/CoAssemblyHuman-v1``; in a process that never imported ``hri_games`` (subprocess
vector envs, launchers) write ``gymnasium.make("hri_games:hri_games/CoAssemblyRobot-v1")``, which
imports the package first. The envs pass PettingZoo's test battery, Gymnasium's and SB3's
``check_env`` (on a headless machine with ``skip_render_check=True``, as for MuJoCo envs: the
``"human"`` mode needs a display) and wrap in SuperSuit, TorchRL and RLlib.

Action Space
------------
``Box(-1, 1)`` float32 per agent; out-of-range values are **clipped** to [-1, 1]; NaN, inf, a
wrong shape, a missing or an unknown agent raise ValueError naming the agent. Scales
(:mod:`hri_games.interface`), per axis X, Y:

=====  =============  =======================  =================================  ====  ====  ====
agent  mode           index                    physical value                     unit  min   max
=====  =============  =======================  =================================  ====  ====  ====
robot  stiffness      0, 1: ``a``              ``K = 1500 (a + 1)``,              N/m   0     3000
                                               ``u = K (x_d - x)``
robot  log_stiffness  0, 1: ``a``              ``K = 10 * 300^((a + 1)/2)``       N/m   10    3000
robot  force          0, 1: ``a``              ``u = 100 a``                      N     -100  100
human  impedance      0, 1: offset ``a_p``     virtual point ``p = x + 0.1 a_p``  m     -0.1  0.1
human  impedance      2, 3: stiffness ``a_k``  ``K_h = 500 (a_k + 1)``,           N/m   0     1000
                                               ``D_h = 0.02 K_h``
human  force          0, 1: ``a``              ``f = 100 a``                      N     -100  100
=====  =============  =======================  =================================  ====  ====  ====

The robot spring and the human arm ``f = K_h (p - x) - D_h x'`` act inside every physics step
(exact); ``x`` in ``p`` is the position at the start of the control step, so the arm's spring
pulls with at most ``1000 N/m * 0.1 m = 100 N`` per axis (the force-mode scale): uniformly random
actions stay below the 150 N force limit and random play reaches the task. Defaults:
``robot_action="stiffness"``, ``human_action="impedance"``.

Observation Space
-----------------
float32 Boxes, the layout of :mod:`hri_games.interface` (m = 2, X then Y in each pair):

=======  ===============================================  =====  =====  =====
index    observation                                      unit   min    max
=======  ===============================================  =====  =====  =====
0, 1     ``x``: end-effector position                     m      -inf   inf
2, 3     ``x_dot``: end-effector velocity                 m/s    -inf   inf
4, 5     ``x_d``: robot's desired position                m      -inf   inf
6, 7     ``x_d_dot``: desired velocity                    m/s    -inf   inf
8, 9     ``f_measured``: measured interaction force       N      -inf   inf
10, 11   ``x_h``: human's intent (human only)             m      -inf   inf
12, 13   ``x_h_dot``: intent velocity (human only)        m/s    -inf   inf
14       ``engaged``: hand on the end-effector (human)    -      0      1
=======  ===============================================  =====  =====  =====

The robot observes indices 0-9, the human 0-14. ``f_measured`` is the sensed human force at the
last physics sample plus white noise (``force_noise_std``) plus first-order low-pass noise
(``force_noise_lowpass_std``, ``force_noise_bandwidth_hz``), seeded. ``state()`` returns the
global state (``state_space``, 29 entries: the human observation, then the true forces, both
impedances, the arm's virtual point, the noise drift, ``t`` and the time remaining; table in
:mod:`hri_games.envs.spaces`).

Rewards
-------
Each agent receives ``-cost`` with ``cost`` its instantaneous cost (5) integrated over the
control step by the rectangle rule on the physics samples (``k``: start of each physics step)::

    cost = sum_k [e_k' Q1 e_k + x'_k' Q2 x'_k + u_k' R1 u_k + f_k' R2 f_k] physics_dt

and, on the step that ends the episode at a safety limit (terminated), ``-termination_penalty``
on top. Without that term a learner gains by ending the episode early: every step's reward is
negative, so two steps into a force spike would cost less than a whole episode. The default
``termination_penalty="auto"`` is each agent's cost of holding the force limit on every axis for
the whole scenario, ``duration * trace(R2) * force_limit**2`` (162 with the paper's weights and
case 1/2: a complete episode of the fixed 300 N/m robot costs about 1), so a safety stop at any
step returns less than completing the episode with any sensible policy. A number sets the
penalty of both agents; ``0`` restores the bare ``-cost`` (the paper's cost, for analysis).

- ``game="coordination"`` (Definition 1): both agents bear the human's cost, ``e = x - x_h``,
  weights ``human_cost``.
- ``game="general_sum"``: the robot's cost has ``e = x - x_d`` and weights ``robot_cost``; the
  human's is as above.

Default weights: the paper's Section IV-A values ``Q1 = 100 I``, ``Q2 = I``, ``R1 = 1e-5 I``,
``R2 = 3e-4 I``. ``infos[agent]``: ``t``, ``x``, ``x_dot``, ``x_d``, ``x_d_dot``, ``x_h``,
``engaged``, ``u`` and ``f`` (means over the physics substeps, N), ``f_measured``,
``robot_stiffness``, ``human_stiffness`` (N/m), ``cost``, the integrated terms of the cost
``cost_tracking``, ``cost_velocity``, ``cost_robot_effort``, ``cost_human_effort``,
``termination_penalty`` (charged this step, else 0) and ``safety``, an integer code whose names
are :data:`hri_games.envs.SAFETY` (``0`` ok, ``1`` workspace, ``2`` force). Every value is a
number or a numeric array, so RLlib, TorchRL and SuperSuit build their specs from them.

Starting State
--------------
At rest on ``x_d(0)`` (P0), no force applied. ``reset(options=...)``: ``scenario`` (a name or a
:class:`~hri_games.scenarios.Scenario`), ``randomize`` (bool: a random variant drawn from the
env's generator), ``initial_offset`` (m: a uniform offset in +-initial_offset per axis); other
keys are ignored. ``reset(seed=...)`` seeds the env's one generator (int or SeedSequence);
``seed=None`` continues it (fresh entropy on a new env).

Episode End
-----------
- Termination: the end-effector leaves the scenario's workspace box (``info["safety"] == 1``,
  workspace) or the human force exceeds the scenario's ``force_limit`` (150 N) on an axis
  (``2``, force), checked at every physics sample; the reward then carries the termination
  penalty (Rewards).
- Truncation: the first control step that reaches ``scenario.duration`` (12 s for case1/case2),
  or the ``max_cycles``-th control step (PettingZoo's convention), whichever comes first.

Both agents end together; ``agents`` is then empty and ``step`` raises until ``reset``.

Arguments
---------
============================  ==============  ===============  =====================================
name                          type            default          meaning
============================  ==============  ===============  =====================================
``backend``                   str             ``"point"``      ``"point"`` (exact model (1)) or
                                                               ``"kuka"`` (PyBullet LBR iiwa)
``scenario``                  str | Scenario  ``"case2"``      ``"case1"``, ``"case2"`` or a
                                                               Scenario
``game``                      str             coordination     ``"coordination"``, ``"general_sum"``
``robot_action``              str             ``"stiffness"``  ``"stiffness"``, ``"log_stiffness"``
                                                               or ``"force"``
``human_action``              str             ``"impedance"``  ``"impedance"`` or ``"force"``
``physics_dt``                float           ``1e-3``         physics step (s)
``control_dt``                float | None    physics_dt       control step (s), a multiple of it
``force_noise_std``           float           ``0.0``          white sensor noise std (N)
``force_noise_lowpass_std``   float           ``0.0``          low-pass sensor noise std (N)
``force_noise_bandwidth_hz``  float           ``2.0``          corner of the low-pass noise (Hz)
``randomize``                 bool            ``False``        random scenario variant every reset
``termination_penalty``       float | "auto"  ``"auto"``       reward penalty of a safety stop
                                                               (Rewards); ``0`` disables it
``max_cycles``                int | None      None             truncate after this many control
                                                               steps (None: the scenario's end)
``human_cost``                QuadraticCost   paper            the human's weights (5)
``robot_cost``                QuadraticCost   paper            the robot's weights (general sum)
``impedance``                 ImpedanceModel  paper            ``M_d``, ``C_d`` of model (1)
``render_mode``               str | None      None             ``"rgb_array"`` or ``"human"``
``backend_options``           dict | None     None             kuka: ``KukaOptions`` fields
============================  ==============  ===============  =====================================

Unknown keywords raise TypeError listing these. ``render_mode="rgb_array"`` returns a
``(480, 480, 3)`` uint8 top view (point) or the PyBullet TinyRenderer image (kuka);
``"human"`` opens a matplotlib window (point, needs a display) or the PyBullet GUI (kuka).

Example
-------
>>> import numpy as np
>>> from hri_games.envs import coassembly_v1
>>> from hri_games.interface import human_impedance_to_action, stiffness_to_action
>>> env = coassembly_v1.parallel_env(scenario="case2", control_dt=0.01)
>>> observations, infos = env.reset(seed=0)
>>> observations["robot"]
array([ 0.4, -0.2,  0. ,  0. ,  0.4, -0.2,  0. ,  0. ,  0. ,  0. ],
      dtype=float32)
>>> env.action_space("robot"), env.action_space("human")
(Box(-1.0, 1.0, (2,), float32), Box(-1.0, 1.0, (4,), float32))
>>> robot = stiffness_to_action([300.0, 300.0])  # the paper's 300 N/m
>>> human = human_impedance_to_action([0.4, -0.2], [0.4, -0.2], 0.0)  # hand released
>>> _, rewards, terminations, truncations, infos = env.step({"robot": robot, "human": human})
>>> infos["robot"]["robot_stiffness"].round(3), infos["robot"]["t"]  # float32 action
(array([300., 300.]), 0.01)
>>> rewards["robot"] == rewards["human"]  # coordination: the shared human cost
True

Version History
---------------
- v1: a termination penalty in the rewards (``termination_penalty``, default ``"auto"``);
  the human's impedance action reaches 0.1 m and 1000 N/m (v0: 0.2 m, 1500 N/m, with which
  uniformly random play tripped the force limit within two steps; median random episode now
  the whole scenario); ``max_cycles``; numeric infos (``safety`` an integer code, the cost
  terms as flat ``cost_*`` keys, ``termination_penalty``); the native vector env seeds sub-env
  ``i`` with ``seed + i`` like Gymnasium's vector envs; a ``"log_stiffness"`` robot action mode
  (10-3000 N/m on a log scale, for learners). Results differ from v0. Later in v1, with
  the same behaviour: the step compiled by numba (exp of the exact discretisation now from the
  system's libm: results agree with the first v1 to about 1e-11, no episode ends otherwise on
  the tested set) and a same-step autoreset mode for the native vector env; then the whole
  point step in one compiled call (results bit for bit those before it) and a leaner kuka
  controller loop (results within 1e-10 relative); then the compiled calls of the one-env step
  through their entry points and both agents' outputs built in fewer Python steps (results
  bit for bit those before).
- v0: initial release (point and kuka backends, coordination and general-sum games).
"""

from __future__ import annotations

from pettingzoo.utils.conversions import parallel_to_aec

from hri_games.envs.coassembly import CoAssemblyEnv

__all__ = ["env", "parallel_env", "raw_env"]

raw_env = CoAssemblyEnv


def parallel_env(**kwargs) -> CoAssemblyEnv:
    """The ParallelEnv (keyword arguments: the Arguments table above)."""
    return CoAssemblyEnv(**kwargs)


def env(**kwargs):
    """The AEC version, ``parallel_to_aec(parallel_env(**kwargs))`` (robot acts first)."""
    return parallel_to_aec(parallel_env(**kwargs))
