"""Pictures of the mirror game: ``render_mode="rgb_array"`` frames and the ``"human"`` window.

A frame has one horizontal lane per virtual trainer (player order), then one lane for the
cyber player; the track ``[-0.5, 0.5]`` runs left to right in every lane and each player
is a dot at its position. The CP's dot is red, the target VT's orange, the other VTs'
blue. Frames are drawn with NumPy alone (a few microseconds), so rendering every step of
a training run costs little; the ``"human"`` window shows them with Matplotlib.

Examples
--------
>>> img = frame(0.25, np.array([-0.5, 0.0, 0.1, 0.5]), target=3)
>>> img.shape, img.dtype.name
((120, 320, 3), 'uint8')
>>> tuple(int(c) for c in img[4 * LANE_PX + LANE_PX // 2, column(0.25)])  # the CP's dot
(214, 39, 40)
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping, Sequence
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cyberplayer.core.constants import X_MAX, X_MIN
from cyberplayer.core.errors import CyberplayerError

__all__ = [
    "RENDER_MODES",
    "HumanViewer",
    "column",
    "display_problem",
    "frame",
    "has_display",
    "lanes",
]

#: Render modes of :class:`~cyberplayer.envs.MirrorGameEnv`.
RENDER_MODES: tuple[str, ...] = ("rgb_array", "human")
#: Height of a player's lane and width of the frame, pixels.
LANE_PX, WIDTH_PX = 24, 320
#: Margin left and right of the track, and the dots' radius, pixels.
MARGIN_PX, DOT_RADIUS_PX = 12, 7

BACKGROUND = (255, 255, 255)
TRACK = (200, 200, 200)
CENTRE = (150, 150, 150)
VT_COLOUR = (31, 119, 180)
TARGET_COLOUR = (255, 127, 14)
CP_COLOUR = (214, 39, 40)

_NON_INTERACTIVE = frozenset({"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"})
_R = DOT_RADIUS_PX
_DY, _DX = np.nonzero(np.hypot(*np.mgrid[-_R : _R + 1, -_R : _R + 1]) <= _R + 0.25)
_DY, _DX = _DY - _R, _DX - _R


def column(x: float) -> int:
    """Pixel column of track position ``x`` (clipped to the track)."""
    frac = (min(max(float(x), X_MIN), X_MAX) - X_MIN) / (X_MAX - X_MIN)
    return MARGIN_PX + round(frac * (WIDTH_PX - 1 - 2 * MARGIN_PX))


@lru_cache(maxsize=16)
def _background(n_lanes: int) -> NDArray[np.uint8]:
    img = np.empty((n_lanes * LANE_PX, WIDTH_PX, 3), dtype=np.uint8)
    img[:] = BACKGROUND
    rows = np.arange(n_lanes) * LANE_PX + LANE_PX // 2
    img[rows, MARGIN_PX : WIDTH_PX - MARGIN_PX] = TRACK
    for r in rows:
        img[r - 4 : r + 5, column(0.0)] = CENTRE
    img.setflags(write=False)
    return img


def frame(cp_x: float, vt_x: ArrayLike, target: int) -> NDArray[np.uint8]:
    """One RGB frame of the game with one cyber player.

    Parameters
    ----------
    cp_x : float
        The cyber player's position (units).
    vt_x : array_like, shape (n,)
        Every VT's position, player order (the target's column holds its shadow copy in
        closed loop).
    target : int
        The target VT's index (drawn orange).

    Returns
    -------
    ndarray of uint8, shape ((n + 1) * LANE_PX, WIDTH_PX, 3)
        Lanes 0..n-1 the VTs, lane n the CP.
    """
    xs = np.asarray(vt_x, dtype=np.float64).reshape(-1)
    colours = [TARGET_COLOUR if i == target else VT_COLOUR for i in range(xs.size)]
    return lanes(np.append(xs, float(cp_x)), [*colours, CP_COLOUR])


def lanes(x: ArrayLike, colours: Sequence[tuple[int, int, int]]) -> NDArray[np.uint8]:
    """A frame with one lane per position of ``x`` (top to bottom), dots in ``colours``."""
    xs = np.asarray(x, dtype=np.float64).reshape(-1)
    if len(colours) != xs.size:
        raise CyberplayerError(f"got {len(colours)} colours for {xs.size} lanes")
    img = _background(xs.size).copy()
    for lane, (pos, colour) in enumerate(zip(xs.tolist(), colours, strict=True)):
        img[lane * LANE_PX + LANE_PX // 2 + _DY, column(pos) + _DX] = colour
    return img


def has_display(env: Mapping[str, str] | None = None, platform: str | None = None) -> bool:
    """Whether a window can be opened: always on macOS and Windows, else with an X11 or
    Wayland display (``DISPLAY`` or ``WAYLAND_DISPLAY`` set)."""
    env = os.environ if env is None else env
    platform = sys.platform if platform is None else platform
    if platform in ("darwin", "win32", "cygwin"):
        return True
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))


def display_problem(
    env: Mapping[str, str] | None = None, platform: str | None = None
) -> str | None:
    """Why ``render_mode="human"`` cannot show a window here, or None if it can."""
    if not has_display(env, platform):
        return "no display (neither DISPLAY nor WAYLAND_DISPLAY is set)"
    import matplotlib

    backend = str(matplotlib.get_backend())
    if backend.lower() in _NON_INTERACTIVE:
        return f"Matplotlib's backend {backend!r} cannot open a window"
    return None


class HumanViewer:
    """A Matplotlib window showing frames at ``fps`` (``render_mode="human"``).

    Raises
    ------
    CyberplayerError
        At construction, if no window can be opened (:func:`display_problem`).
    """

    def __init__(self, fps: float) -> None:
        problem = display_problem()
        if problem is not None:
            raise CyberplayerError(
                f"render_mode='human' needs a display: {problem}; use render_mode='rgb_array'"
            )
        self.fps = float(fps)
        self._fig: Any = None
        self._image: Any = None

    def show(self, img: NDArray[np.uint8]) -> None:
        """Draw ``img`` and wait one frame period."""
        import matplotlib.pyplot as plt

        if self._fig is None or not plt.fignum_exists(self._fig.number):
            self._fig, ax = plt.subplots(figsize=(img.shape[1] / 80, img.shape[0] / 80))
            ax.set_axis_off()
            self._image = ax.imshow(img)
            self._fig.canvas.manager.set_window_title("cyberplayer mirror game")
        else:
            self._image.set_data(img)
        plt.pause(1.0 / self.fps)

    def close(self) -> None:
        """Close the window (if open)."""
        if self._fig is not None:
            import matplotlib.pyplot as plt

            plt.close(self._fig)
            self._fig = None
