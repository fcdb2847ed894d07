"""Rendering: the numpy top view of the point backend, the kuka image, the human-mode guard."""

import gymnasium as gym
import numpy as np
import pytest

import hri_games
from hri_games.envs import coassembly_v1
from hri_games.envs.coassembly import RENDER_SIZE
from hri_games.envs.render import TopView
from hri_games.scenarios import CASE2


def test_rgb_array_is_the_documented_top_view():
    env = coassembly_v1.parallel_env(render_mode="rgb_array", human_action="force")
    env.reset(seed=0)
    frame = env.render()
    width, height = RENDER_SIZE
    assert frame.shape == (height, width, 3) and frame.dtype == np.uint8
    view = TopView(CASE2, width, height)
    row, col = np.rint(view.pixel(CASE2.via_points[0])).astype(int)
    np.testing.assert_array_equal(frame[row, col], [0, 0, 0])  # the end-effector, black
    corner = np.rint(view.pixel(CASE2.workspace_low)).astype(int)
    np.testing.assert_array_equal(frame[corner[0], corner[1]], [200, 200, 200])  # workspace box
    for _ in range(200):  # push along +X: the black dot moves right
        env.step({"robot": np.zeros(2), "human": np.array([0.5, 0.0])})
    moved = env.render()
    x = env.state()[:2]
    row, col = np.rint(view.pixel(x)).astype(int)
    np.testing.assert_array_equal(moved[row, col], [0, 0, 0])
    assert col > np.rint(view.pixel(CASE2.via_points[0]))[1] + 5
    assert not np.array_equal(frame, moved)


def test_render_without_mode_warns_and_returns_none():
    env = coassembly_v1.parallel_env()
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="without a render_mode"):
        assert env.render() is None


def test_human_mode_without_a_display_is_a_clear_error(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    for backend in ("point", "kuka"):  # kuka: before the PyBullet GUI is asked for
        with pytest.raises(RuntimeError, match=r"needs a display.*rgb_array"):
            coassembly_v1.parallel_env(render_mode="human", backend=backend)


def test_view_renders_through_gym_make():
    env = gym.make(hri_games.ROBOT_VIEW_ID, render_mode="rgb_array")
    env.reset(seed=0)
    assert env.render().shape == (*RENDER_SIZE[::-1], 3)


@pytest.mark.kuka
def test_kuka_rgb_array_comes_from_the_backend():
    env = coassembly_v1.parallel_env(backend="kuka", render_mode="rgb_array", control_dt=0.01)
    try:
        env.reset(seed=0)
        frame = env.render()
        assert frame.shape == (*RENDER_SIZE[::-1], 3) and frame.dtype == np.uint8
        assert frame.std() > 0  # an image, not a blank
    finally:
        env.close()
