"""Videos of runs: replay a run directory's recorded trajectory through MuJoCo's renderer.

:func:`render_run` reads ``scenario.toml`` and ``timeseries.npz`` of a run directory (MuJoCo or
kinematic, complete or interrupted), poses the robots of the run's MuJoCo scene at each video
frame (no physics: the recorded states), draws the density φ on the floor and the Voronoi cells,
the ρ-shrunk safe cells, links and controlled points over it, the metrics above and a legend
below, and encodes the frames as an H.264 MP4 (PyAV).

The modules: :mod:`~covcomm.render.replay` (the recorded poses, numpy only),
:mod:`~covcomm.render.scene` (the render model and the overlays), :mod:`~covcomm.render.gl`
(a headless OpenGL context, EGL by default), :mod:`~covcomm.render.frame` (one frame with its
metrics and legend, also the Gymnasium environment's ``rgb_array``),
:mod:`~covcomm.render.video` (the MP4 writer).

Examples
--------
>>> parse_size("640x480")
(640, 480)
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from covcomm.render.gl import BACKENDS, GLBackendError, backend_name
from covcomm.render.replay import Replay, frame_rows, kinematic_headings, load_replay

if TYPE_CHECKING:
    from covcomm.render.frame import Metrics

__all__ = [
    "BACKENDS",
    "DEFAULT_FPS",
    "DEFAULT_SIZE",
    "GLBackendError",
    "RenderResult",
    "Replay",
    "backend_name",
    "frame_rows",
    "kinematic_headings",
    "load_replay",
    "parse_fps",
    "parse_size",
    "render_run",
    "replay_metrics",
]

DEFAULT_FPS = 30
DEFAULT_SIZE = (640, 640)
_MAX_SIDE = 4096
_MAX_FPS = 240


def parse_size(text: str) -> tuple[int, int]:
    """``"WxH"`` → (W, H): even integers in [16, 4096] (H.264 in yuv420p needs even sides).

    Raises
    ------
    ValueError
        One line naming the value.
    """
    m = re.fullmatch(r"\s*(\d{1,5})\s*[xX]\s*(\d{1,5})\s*", str(text))
    if m is None:
        raise ValueError(f"--size {text!r} must be WIDTHxHEIGHT in pixels, e.g. 640x640")
    w, h = int(m.group(1)), int(m.group(2))
    for name, v in (("width", w), ("height", h)):
        if not 16 <= v <= _MAX_SIDE or v % 2:
            raise ValueError(
                f"--size {text}: {name} {v} must be an even number of pixels in "
                f"[16, {_MAX_SIDE}] (H.264 needs even sides)"
            )
    return w, h


def parse_fps(text: str | int) -> int:
    """Frames per second: an integer in [1, 240].

    Raises
    ------
    ValueError
        One line naming the value.
    """
    try:
        fps = int(str(text).strip())
    except ValueError:
        raise ValueError(f"--fps {text!r} must be a whole number of frames per second") from None
    if not 1 <= fps <= _MAX_FPS:
        raise ValueError(f"--fps {fps} must be in [1, {_MAX_FPS}]")
    return fps


@dataclass(frozen=True)
class RenderResult:
    """What :func:`render_run` wrote.

    Attributes
    ----------
    path : the MP4
    frames : int
    fps : int
    width, height : int, pixels
    sim_span_s : float
        Simulated time the video covers, ``t[-1] − t[0]`` of the recorded rows.
    backend : str
        The OpenGL backend used (``MUJOCO_GL``, default ``egl``).
    dropped_geoms : int
        Overlay geoms that did not fit in the scene, summed over frames (0 normally).
    """

    path: Path
    frames: int
    fps: int
    width: int
    height: int
    sim_span_s: float
    backend: str
    dropped_geoms: int


def render_run(
    run: str | Path | Replay,
    out: str | Path | None = None,
    *,
    fps: int = DEFAULT_FPS,
    size: tuple[int, int] = DEFAULT_SIZE,
    progress: Callable[[int, int], None] | None = None,
) -> RenderResult:
    """Render a run directory's trajectory into an H.264 MP4, in real time at ``fps``.

    Frame j shows the last recorded step at or before ``t[0] + j / fps`` (see
    :func:`frame_rows`); the band above the arena gives the scenario, the world, the simulated
    time, H/∫φ, the smallest point separation / 2ρ and the violation (now and so far), the band
    below the legend (:mod:`covcomm.render.frame`).

    Parameters
    ----------
    run : a run directory (``scenario.toml`` and ``timeseries.npz``) or its :class:`Replay`
    out : the ``.mp4`` to write; default ``RUN_DIR/video.mp4``. Missing folders are created;
        an existing file is replaced when the new one is complete.
    fps : frames per second of video (= of simulated time), see :func:`parse_fps`
    size : (width, height) pixels, see :func:`parse_size`
    progress : called as ``progress(frames_done, frames_total)`` after each frame

    Raises
    ------
    ValueError
        Bad run directory (named), size or fps, or ``out`` not ending in ``.mp4``.
    GLBackendError
        No OpenGL context (one line naming the backend and what to install).
    """
    import numpy as np

    from covcomm.render.frame import FrameRenderer
    from covcomm.render.video import Mp4Writer

    fps = parse_fps(fps)
    width, height = parse_size(f"{size[0]}x{size[1]}")
    replay = run if isinstance(run, Replay) else load_replay(run)
    path = Path(out) if out is not None else replay.run_dir / "video.mp4"
    if path.suffix.lower() != ".mp4":
        raise ValueError(f"--out {path} must end in .mp4 (the video is an H.264 MP4)")
    path.parent.mkdir(parents=True, exist_ok=True)
    rows = frame_rows(replay.t, fps)
    metrics = replay_metrics(replay)
    title = f"{replay.scenario.name} ({replay.world})"
    with FrameRenderer(replay.scenario, width=width, height=height, title=title) as frames:
        with Mp4Writer(path, width=width, height=height, fps=fps) as video:
            for j, row in enumerate(rows):
                moving = None if replay.moving is None else replay.moving[row]
                video.write(
                    frames.draw(
                        replay.positions[row],
                        replay.centres[row],
                        replay.headings[row],
                        moving,
                        metrics[row],
                    )
                )
                if progress is not None:
                    progress(j + 1, int(rows.size))
        backend, dropped = frames.screen.backend, frames.dropped
    return RenderResult(
        path=path,
        frames=int(rows.size),
        fps=fps,
        width=width,
        height=height,
        sim_span_s=float(np.ptp(replay.t)),
        backend=backend,
        dropped_geoms=dropped,
    )


def replay_metrics(replay: Replay) -> list[Metrics]:
    """The metrics band of every recorded row: t, H/∫φ, the smallest separation / 2ρ and the
    violation, each now and (separation, violation) the extreme of the rows up to it."""
    import numpy as np

    from covcomm.render.frame import Metrics

    two_rho = 2.0 * float(replay.scenario.motion.safety_margin_m)
    sep = None if replay.separation is None or two_rho <= 0 else replay.separation / two_rho
    low = None if sep is None else np.minimum.accumulate(sep)
    viol = replay.violation
    high = None if viol is None else np.maximum.accumulate(viol)

    def at(a: np.ndarray | None, k: int) -> float | None:
        return None if a is None else float(a[k])

    return [
        Metrics(
            t_s=float(replay.t[k]),
            coverage_ratio=at(replay.coverage_ratio, k),
            separation_ratio=at(sep, k),
            min_separation_ratio=at(low, k),
            violation=at(viol, k),
            max_violation=at(high, k),
        )
        for k in range(replay.steps)
    ]
