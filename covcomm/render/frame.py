"""One picture of the team: the replay scene seen from above, with what a researcher reads off
it — the metrics above the arena, the legend below it.

:class:`FrameRenderer` draws (H, W, 3) uint8 frames of a scenario's MuJoCo scene
(:class:`~covcomm.render.scene.ReplayScene`: density, walls, masts, robots, Voronoi cells, safe
cells, links, point discs) for the video (:func:`covcomm.render.render_run`) and for the
Gymnasium environment's ``render_mode="rgb_array"``. Two bands of text frame the arena:

- above, :class:`Metrics`: the scenario and world, t, H/∫φ, the smallest point separation in
  units of 2ρ (now and so far) and the violation max_i max(0, −c_i) (now and so far);
- below, the legend: moving and stationary robots, links, Voronoi cells, safe cells.

MuJoCo's fonts are ASCII, so the text spells ``int phi`` and ``2rho``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from covcomm.render.gl import Offscreen
from covcomm.render.scene import (
    CELL_RGBA,
    LINK_RGBA,
    MOVING_RGBA,
    SAFE_RGBA,
    STILL_RGBA,
    ReplayScene,
)
from covcomm.scenario import Scenario

__all__ = ["LEGEND", "FrameRenderer", "Metrics", "font_scale", "line_height_px"]

#: The legend below the arena, two rows of (colour, shape, text); shape "disc" or "line".
LEGEND: tuple[tuple[tuple[tuple[float, ...], str, str], ...], ...] = (
    (
        (MOVING_RGBA, "disc", "moving"),
        (STILL_RGBA, "disc", "stationary"),
        (LINK_RGBA, "line", "link, width ~ R_ij"),
    ),
    (
        (CELL_RGBA, "line", "Voronoi cell V_i"),
        (SAFE_RGBA, "line", "safe cell F_i (V_i shrunk by rho)"),
    ),
)
_TEXT_RGB = (1.0, 1.0, 1.0)
_GROUND = (1.0, 0.97, 0.85)
_PAD_PX = 4


def font_scale(width: int) -> int:
    """MuJoCo font scale (percent) for a frame ``width`` pixels wide: 150 from 960 px, else
    100 (the metrics' lines hold about 64 characters at 640 px)."""
    return 150 if width >= 960 else 100


def line_height_px(scale: int) -> int:
    """Height of a line of MuJoCo's normal font at ``scale`` percent, pixels (its
    ``charHeight`` plus 2: 19 + 2 at 100 %, 28 + 2 at 150 %)."""
    return {100: 21, 150: 30}.get(scale, int(math.ceil(0.2 * scale)))


@dataclass(frozen=True)
class Metrics:
    """What the band above the arena says about one instant.

    Attributes
    ----------
    t_s : float, s
    coverage_ratio : float or None
        H / ∫_A φ.
    separation_ratio, min_separation_ratio : float or None
        Smallest distance between two controlled points / 2ρ, now and so far.
    violation, max_violation : float or None
        max_i max(0, −c_i), now and so far.
    """

    t_s: float
    coverage_ratio: float | None = None
    separation_ratio: float | None = None
    min_separation_ratio: float | None = None
    violation: float | None = None
    max_violation: float | None = None

    def lines(self, title: str) -> tuple[str, str]:
        """The two lines of text: ``title`` and t, then the metrics (``-`` when unknown)."""

        def fmt(v: float | None, spec: str) -> str:
            return "-" if v is None or not math.isfinite(v) else format(v, spec)

        first = f"{title}   t = {self.t_s:.2f} s   H/int phi = {fmt(self.coverage_ratio, '.3f')}"
        second = (
            f"min sep {fmt(self.separation_ratio, '.3f')} x 2rho "
            f"(so far {fmt(self.min_separation_ratio, '.3f')})   violation "
            f"{fmt(self.violation, '.2g')} (max {fmt(self.max_violation, '.2g')})"
        )
        return first, second


class FrameRenderer:
    """Frames of a scenario's scene with the metrics above and the legend below the arena.

    Parameters
    ----------
    scenario : Scenario
    width, height : int
        Pixels of each frame.
    title : str
        First words of the metrics band (e.g. ``"guarded-fast (kinematic)"``).
    max_geom : int, optional
        Capacity of the scene for the model and the overlays (default: enough for the cells,
        safe cells, links and discs of the scenario's team).

    Raises
    ------
    GLBackendError
        No OpenGL context.
    """

    def __init__(
        self,
        scenario: Scenario,
        *,
        width: int,
        height: int,
        title: str = "",
        max_geom: int | None = None,
    ) -> None:
        self.width, self.height = int(width), int(height)
        self.scenario = scenario
        self.title = title
        self.scale = font_scale(self.width)
        line = line_height_px(self.scale)
        self.bands_px = (2 * line + 2 * _PAD_PX, 2 * line + 2 * _PAD_PX)
        self.scene = ReplayScene(scenario, width=width, height=height, bands_px=self.bands_px)
        n, k = scenario.robots.count, scenario.n_access_points
        if max_geom is None:
            max_geom = self.scene.model.ngeom + 20 * n + n * (n + k) // 2 + 64
        self.screen = Offscreen(
            self.scene.model, width, height, max_geom=max_geom, font_scale=self.scale
        )
        self.dropped = 0
        self._line = line

    def draw(
        self,
        positions: np.ndarray,
        centres: np.ndarray,
        headings: np.ndarray,
        moving: np.ndarray | None = None,
        metrics: Metrics | None = None,
    ) -> np.ndarray:
        """One frame: the robots posed at ``centres`` (N, 2) m and ``headings`` (N,) rad, the
        overlays at the controlled points ``positions`` (N, 2) m, ``moving`` (N,) bool or None.

        Returns
        -------
        (H, W, 3) uint8, row 0 at the top: a view of an internal buffer (copy it to keep it).
        """
        s = self.scene
        s.pose(centres, headings)
        mj_scene = self.screen.update(s.data, s.camera, s.option)
        self.dropped += s.overlay(mj_scene, positions, moving)
        lines = metrics.lines(self.title) if metrics is not None else (self.title, "")
        return self.screen.render(draw=lambda con: self._text(con, lines))

    def _text(self, con: mujoco.MjrContext, lines: tuple[str, str]) -> None:
        """The metrics in the top band, the legend in the bottom band (pixels from the
        bottom-left corner; ``mjr_text`` takes fractions of the frame)."""
        w, h, line = self.width, self.height, self._line
        font = mujoco.mjtFont.mjFONT_NORMAL

        def text(x_px: float, y_px: float, words: str, rgb: tuple[float, ...]) -> None:
            mujoco.mjr_text(font, words, con, x_px / w, y_px / h, *rgb[:3])

        for row, words in enumerate(lines):  # baseline a fifth of a line above the row's foot
            text(_PAD_PX + 2, h - _PAD_PX - (row + 1) * line + 0.25 * line, words, _TEXT_RGB)
        # Text first: mjr_rectangle leaves its rectangle as the viewport mjr_text measures in.
        swatch = int(0.55 * line)
        rects: list[tuple[mujoco.MjrRect, tuple[float, ...]]] = []
        for row, entries in enumerate(LEGEND):
            base = self.bands_px[1] - _PAD_PX - (row + 1) * line + 0.25 * line  # the baseline
            cy = int(base + 0.47 * int(con.charHeight))  # the middle of the letters
            x = _PAD_PX + 2
            for rgba, shape, label in entries:
                if shape == "disc":
                    rects.append((mujoco.MjrRect(x, cy - swatch // 2, swatch, swatch), rgba))
                    x += swatch
                else:  # a line on a patch of the density's lightest colour, as in the arena
                    long = int(1.6 * swatch)
                    rects.append((mujoco.MjrRect(x, cy - swatch // 2, long, swatch), _GROUND))
                    rects.append((mujoco.MjrRect(x, cy - 1, long, 3), rgba))
                    x += long
                x += 6
                text(x, base, label, _TEXT_RGB)
                x += sum(int(con.charWidth[ord(c)]) for c in label if ord(c) < 128) + 16
        for rect, rgba in rects:
            mujoco.mjr_rectangle(rect, *rgba[:3], 1.0)

    def close(self) -> None:
        """Free the OpenGL context."""
        self.screen.close()

    def __enter__(self) -> FrameRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
