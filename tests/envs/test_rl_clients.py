"""The envs in the clients RL researchers bring, used as their documentation says, unwrapped by
anything of ours: PettingZoo's whole test battery, SB3 with subprocess workers started in fresh
interpreters, Gymnasium's async vector env, SuperSuit's padding wrappers into SB3, and TorchRL's
wrappers with its spec checker. (Gymnasium's and SB3's ``check_env``: tests/envs/test_views.py.)
"""

import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pybullet
import pytest
import supersuit as ss
import torchrl.envs as torchrl_envs
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    performance_benchmark,
    seed_test,
)
from pettingzoo.test.state_test import state_test
from stable_baselines3 import PPO
from stable_baselines3.common.logger import configure
from torchrl.envs.utils import check_env_specs

import hri_games
from hri_games.envs import coassembly_v1

pytestmark = [
    pytest.mark.filterwarnings("ignore:We recommend agents to be named"),
    pytest.mark.filterwarnings("ignore:.*(infinity|different observation space|different shapes)"),
    pytest.mark.filterwarnings("ignore:Agents have different action space sizes"),
]

BACKENDS = ["point", pytest.param("kuka", marks=pytest.mark.kuka)]
CYCLES = 1000  # control steps of 10 ms: 10 of the scenario's 12 s, through the intervention
DT = 0.01
MAX_CLIENTS = 64  # client ids are reused from 0, so the connected ones sit among the first


def _connected_clients() -> set[int]:
    return {i for i in range(MAX_CLIENTS) if pybullet.isConnected(physicsClientId=i)}


@pytest.fixture(autouse=True)
def _no_physics_client_left():
    """Each test closes every env it makes (a kuka env holds a PyBullet client until closed)."""
    before = _connected_clients()
    yield
    left = _connected_clients() - before
    assert not left, f"the test left PyBullet clients {sorted(left)} connected"


@pytest.fixture
def closing():
    """``closing(env)`` returns ``env`` and closes it when the test ends, passed or failed."""
    made = []
    yield lambda env: made.append(env) or env
    for env in made:
        env.close()


class CountSteps:
    """Counts the control steps PettingZoo's checker takes (it reports none)."""

    def __init__(self, env) -> None:
        self.env, self.steps = env, 0
        original = env.step

        def step(actions):
            self.steps += 1
            return original(actions)

        env.step = step


@pytest.mark.parametrize("backend", BACKENDS)
def test_pettingzoo_battery_runs_whole_episodes(backend, closing):
    def make(**extra):
        return closing(coassembly_v1.parallel_env(backend=backend, control_dt=DT, **extra))

    def make_aec():
        return closing(coassembly_v1.env(backend=backend, control_dt=DT))

    counted = CountSteps(make())
    parallel_api_test(counted.env, num_cycles=CYCLES)
    assert counted.steps >= CYCLES  # random play survives: the checker saw the task
    api_test(make_aec(), num_cycles=CYCLES)
    seed_test(make_aec, num_cycles=CYCLES)
    parallel_seed_test(lambda: make(force_noise_std=0.5), num_cycles=CYCLES)
    state_test(make_aec(), make(), num_cycles=CYCLES)
    max_cycles_test(coassembly_v1)  # truncation after max_cycles control steps


def test_pettingzoo_performance_benchmark_smoke(capsys):
    performance_benchmark(coassembly_v1.env(control_dt=DT))  # runs for 5 s, prints the rates
    assert "turns per second" in capsys.readouterr().out


FRESH_PROCESS = textwrap.dedent(
    """
    import sys
    import numpy as np
    import gymnasium as gym
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    env_id = "hri_games:hri_games/CoAssemblyRobot-v1"  # the module prefix imports the package
    for method in ("spawn", "forkserver"):
        venv = make_vec_env(env_id, n_envs=2, seed=0, vec_env_cls=SubprocVecEnv,
                            vec_env_kwargs={"start_method": method})
        venv.reset()
        obs, rewards, dones, infos = venv.step(np.zeros((2, 2), np.float32))
        assert obs.shape == (2, 10) and np.isfinite(rewards).all(), method
        venv.close()
    assert "hri_games" not in sys.modules  # only the workers imported it
    vec = gym.make_vec(env_id, num_envs=2, vectorization_mode="async")
    obs, _ = vec.reset(seed=0)
    obs, rewards, *_ = vec.step(np.zeros((2, 2), np.float32))
    assert obs.shape == (2, 10) and np.isfinite(rewards).all()
    vec.close()
    print("fresh-process ids ok")
    """
)


def test_ids_work_in_processes_that_never_imported_the_package(tmp_path):
    """SB3 SubprocVecEnv with spawn and forkserver workers, and Gymnasium's async vector env,
    from an interpreter started outside the checkout that never imports hri_games itself."""
    result = subprocess.run(
        [sys.executable, "-c", FRESH_PROCESS],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert "fresh-process ids ok" in result.stdout


@pytest.mark.parametrize("backend", BACKENDS)
def test_supersuit_padding_into_sb3(backend, tmp_path, closing):
    """SuperSuit's recipe for PettingZoo + SB3 (one shared policy): pad the two agents' spaces to
    one shape, turn the ParallelEnv into a vector env and train a few PPO steps."""

    # closing: the vector env's close() closes its copy of the env, not the env it was given
    padded = closing(ss.pad_action_space_v0(
        ss.pad_observations_v0(coassembly_v1.parallel_env(backend=backend, control_dt=DT))
    ))  # fmt: skip
    parallel_api_test(padded, num_cycles=200)
    assert padded.observation_space("robot").shape == padded.observation_space("human").shape
    venv = ss.concat_vec_envs_v1(
        ss.pettingzoo_env_to_vec_env_v1(padded), 1, num_cpus=0, base_class="stable_baselines3"
    )
    # No seed=: SuperSuit's ConcatVecEnv has no seed(), which SB3 calls for a seeded model
    # (a known gap between SuperSuit 3.x and SB3 2.x); the assertions below need none.
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, device="cpu")
    model.set_logger(configure(str(tmp_path / "sb3"), []))  # not SB3's default temp folder
    model.learn(128)
    venv.reset()
    actions, _ = model.predict(venv.reset(), deterministic=True)
    assert actions.shape == (2, 4) and np.isfinite(actions).all()
    venv.close()


@pytest.mark.parametrize("backend", BACKENDS)
def test_torchrl_pettingzoo_wrapper_checks_specs_and_rolls_out(backend):
    env = torchrl_envs.PettingZooWrapper(
        env=coassembly_v1.parallel_env(backend=backend, control_dt=DT), use_mask=False
    )
    check_env_specs(env)
    rollout = env.rollout(300)
    assert rollout.batch_size[0] == 300  # random play did not stop early
    env.close()


@pytest.mark.parametrize("env_id", [hri_games.ROBOT_VIEW_ID, hri_games.HUMAN_VIEW_ID])
def test_torchrl_gym_wrapper_checks_specs_and_rolls_out(env_id):
    env = torchrl_envs.GymWrapper(gym.make(env_id))
    check_env_specs(env)
    rollout = env.rollout(300)
    assert rollout["next", "reward"].isfinite().all()
    env.close()


def test_every_info_value_is_a_number_or_a_numeric_array():
    """What RLlib, TorchRL and SuperSuit build specs from (both agents, reset and step)."""
    env = coassembly_v1.parallel_env(control_dt=DT)
    _, infos = env.reset(seed=0)
    steps = [infos]
    for _ in range(3):
        steps.append(env.step({a: env.action_space(a).sample() for a in env.agents})[-1])
    for infos in steps:
        for info in infos.values():
            for key, value in info.items():
                assert isinstance(value, (int, float, np.ndarray)), key
                assert np.asarray(value).dtype.kind in "if", key
