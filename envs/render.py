"""Rendering of the point backend: a top view drawn with numpy, and a matplotlib window.

:class:`TopView` draws the plane seen from above into an ``(height, width, 3)`` uint8 array:
the workspace box (grey), the robot's path ``x_d(t)`` (light blue) and the human's intended
detour (light red), then per frame ``x_d`` (blue dot), ``x_h`` (red ring, filled while the hand
is engaged), the end-effector ``x`` (black dot) and the measured force as an arrow (green,
``FORCE_SCALE`` m per N). The static layer is drawn once per scenario, so a frame costs a copy
and a few small stamps; matplotlib is only used by :class:`HumanWindow` (``render_mode="human"``).
World X runs to the right, world Y up.
"""

from __future__ import annotations

import itertools
import os
import sys
from typing import TYPE_CHECKING

import numpy as np

from hri_games.scenarios import Scenario

if TYPE_CHECKING:
    from matplotlib.image import AxesImage

__all__ = ["FORCE_SCALE", "HumanWindow", "TopView", "display_available", "require_display"]

FORCE_SCALE = 0.004  # m of arrow per N of measured force
_GREY, _PATH, _INTENT = (200, 200, 200), (170, 200, 240), (240, 180, 180)
_BLUE, _RED, _BLACK, _GREEN = (30, 90, 220), (220, 40, 40), (0, 0, 0), (20, 150, 40)


class TopView:
    """Numpy top view of one scenario (module docstring).

    Args:
        scenario: the episode's scenario (workspace and paths).
        width, height: image size in pixels.
    """

    def __init__(self, scenario: Scenario, width: int = 480, height: int = 480) -> None:
        self.width, self.height = int(width), int(height)
        low, high = np.asarray(scenario.workspace_low), np.asarray(scenario.workspace_high)
        margin = 0.05 * (high - low)
        self._low, span = low - margin, (high - low) + 2 * margin
        self._scale = min((self.width - 1) / span[0], (self.height - 1) / span[1])  # px per m
        self._pad = 0.5 * (np.array([self.width - 1, self.height - 1]) - span * self._scale)
        self.background = np.full((self.height, self.width, 3), 255, dtype=np.uint8)
        corners = np.array([low, (high[0], low[1]), high, (low[0], high[1]), low])
        self._polyline(self.background, corners, _GREY)
        t = np.linspace(0.0, scenario.duration, 400)
        if scenario.intervention is not None:
            self._polyline(self.background, scenario.intent(t)[0], _INTENT, width=2)
        self._polyline(self.background, scenario.reference(t)[0], _PATH, width=2)

    def pixel(self, point) -> np.ndarray:
        """World (x, y) in m -> pixel (row, col) as floats."""
        p = (np.asarray(point, dtype=float) - self._low) * self._scale + self._pad  # centred
        return np.array([self.height - 1 - p[..., 1], p[..., 0]]).T

    def draw(self, x, x_d, x_h, f_measured, engaged: float) -> np.ndarray:
        """One frame: a fresh ``(height, width, 3)`` uint8 array."""
        img = self.background.copy()
        self._disk(img, self.pixel(x_d), 5, _BLUE)
        self._disk(img, self.pixel(x_h), 7, _RED)
        if not engaged:
            self._disk(img, self.pixel(x_h), 4, (255, 255, 255))
        tip = np.asarray(x, dtype=float) + FORCE_SCALE * np.asarray(f_measured, dtype=float)
        tail, head = self._clipped(self.pixel(x), self.pixel(tip))
        if tail is not None:
            self._arrow(img, tail, head, _GREEN)
        self._disk(img, self.pixel(x), 4, _BLACK)
        return img

    def _clipped(self, tail, tip):
        """The arrow clipped to what can be seen: None if its tail is off the image (or not
        finite), else its tip pulled in to at most twice the image size from the tail (huge
        forces would otherwise draw, and allocate, an arrow millions of pixels long)."""
        size = float(max(self.width, self.height))
        if not (np.all(np.isfinite(tail)) and np.all(np.abs(tail) <= 2.0 * size)):
            return None, None
        d = np.where(np.isfinite(tip), tip, tail) - tail
        length = float(np.hypot(*d))
        if length > 2.0 * size:
            d = d * (2.0 * size / length)
        return tail, tail + d

    # -- primitives ----------------------------------------------------------------------------
    def _polyline(self, img, points, color, width: int = 1) -> None:
        px = self.pixel(points)
        for a, b in itertools.pairwise(px):
            self._line(img, a, b, color, width)

    @staticmethod
    def _line(img, a, b, color, width: int = 2) -> None:
        steps = int(np.ceil(np.max(np.abs(b - a)))) + 1
        rc = np.rint(np.linspace(a, b, steps)).astype(int)
        for dr in range(-(width // 2), width - width // 2):
            for dc in range(-(width // 2), width - width // 2):
                r, c = rc[:, 0] + dr, rc[:, 1] + dc
                keep = (r >= 0) & (r < img.shape[0]) & (c >= 0) & (c < img.shape[1])
                img[r[keep], c[keep]] = color

    @staticmethod
    def _disk(img, center, radius: int, color) -> None:
        size = max(img.shape[0], img.shape[1]) + radius
        if not np.all(np.isfinite(center)) or np.any(np.abs(center) > size):
            return  # off the image (or not a number): nothing to draw
        r0, c0 = np.rint(center).astype(int)
        rows = np.arange(max(r0 - radius, 0), min(r0 + radius + 1, img.shape[0]))
        cols = np.arange(max(c0 - radius, 0), min(c0 + radius + 1, img.shape[1]))
        if rows.size == 0 or cols.size == 0:
            return
        inside = (rows[:, None] - r0) ** 2 + (cols[None, :] - c0) ** 2 <= radius * radius
        block = img[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1]
        block[inside] = color

    def _arrow(self, img, tail, tip, color) -> None:
        self._line(img, tail, tip, color)
        d = tip - tail
        length = float(np.hypot(*d))
        if length < 3.0:
            return
        back = -d / length * min(8.0, 0.4 * length)
        for angle in (0.45, -0.45):
            c, s = np.cos(angle), np.sin(angle)
            self._line(
                img,
                tip,
                tip + np.array([c * back[0] - s * back[1], s * back[0] + c * back[1]]),
                color,
            )


def display_available() -> bool:
    """Whether a window can be opened (an X11 or Wayland display on Linux)."""
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def require_display() -> None:
    """Raise a RuntimeError with the fix when no window can be opened."""
    if not display_available():
        raise RuntimeError(
            "render_mode='human' needs a display (neither DISPLAY nor WAYLAND_DISPLAY is set); "
            "use render_mode='rgb_array' and save or show the frames yourself"
        )


class HumanWindow:
    """A matplotlib window showing :class:`TopView` frames (``render_mode="human"``)."""

    def __init__(self, title: str = "CoAssembly") -> None:
        require_display()
        import matplotlib.pyplot as plt  # lazy: matplotlib only for the window

        self._plt = plt
        self.figure = plt.figure(title)
        if plt.get_backend().lower() in {"agg", "pdf", "ps", "svg", "cairo", "template"}:
            plt.close(self.figure)
            raise RuntimeError(
                f"render_mode='human' needs an interactive matplotlib backend, got "
                f"{plt.get_backend()!r}; set MPLBACKEND (e.g. TkAgg) or use render_mode='rgb_array'"
            )
        self._axes = self.figure.add_subplot()
        self._axes.set_axis_off()
        self._image: AxesImage | None = None

    def show(self, frame: np.ndarray) -> None:
        if self._image is None:
            self._image = self._axes.imshow(frame)
        else:
            self._image.set_data(frame)
        self._plt.pause(1e-3)

    def close(self) -> None:
        self._plt.close(self.figure)
