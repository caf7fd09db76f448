"""H.264 MP4 files from RGB frames, through PyAV (its wheels bring FFmpeg with libx264).

The file is written under a hidden temporary name in the target's folder and moved into place
when it is complete, so an interrupted or failed render never leaves a truncated video (nor
destroys an earlier one).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

__all__ = ["PRESET", "Mp4Writer", "read_mp4_info"]

#: x264 speed preset of the videos.
PRESET = "veryfast"


class Mp4Writer:
    """Encode (H, W, 3) uint8 RGB frames at a constant frame rate into an H.264 MP4.

    Parameters
    ----------
    path : Path
        The ``.mp4`` to write (replaced if it exists, once the video is complete).
    width, height : int
        Even pixel counts (H.264 in yuv420p halves the chroma planes).
    fps : int
        Frames per second.
    crf : int
        x264 constant rate factor (lower: better and larger). Default 23, x264's own.

    Examples
    --------
    >>> import tempfile
    >>> path = Path(tempfile.mkdtemp()) / "grey.mp4"
    >>> with Mp4Writer(path, width=32, height=16, fps=10) as video:
    ...     for _ in range(5):
    ...         video.write(np.full((16, 32, 3), 128, np.uint8))
    >>> read_mp4_info(path)
    {'codec': 'h264', 'width': 32, 'height': 16, 'frames': 5, 'fps': 10.0}
    """

    def __init__(self, path: str | Path, *, width: int, height: int, fps: int, crf: int = 23):
        import av

        if width % 2 or height % 2:
            raise ValueError(f"H.264 frames must have even sides, got {width}x{height}")
        self.path = Path(path)
        self._partial = self.path.with_name(f".{self.path.name}.partial")
        self._container = av.open(str(self._partial), mode="w", format="mp4")
        stream = self._container.add_stream("libx264", rate=int(fps))
        stream.width, stream.height = int(width), int(height)
        stream.pix_fmt = "yuv420p"
        # x264's "veryfast" preset: 36 ms a 640x640 frame instead of 82 ms ("medium", its
        # default), and no larger (950 vs 985 KiB for 3 s of a replay: flat colours).
        stream.options = {"crf": str(int(crf)), "preset": PRESET}
        self._stream = stream
        self._frame_type = av.VideoFrame
        self.frames = 0

    def write(self, rgb: np.ndarray) -> None:
        """Append one frame, (H, W, 3) uint8, row 0 at the top."""
        frame = self._frame_type.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> Path:
        """Flush the encoder, close the file and move it into place; returns :attr:`path`."""
        for packet in self._stream.encode():
            self._container.mux(packet)
        self._container.close()
        os.replace(self._partial, self.path)
        return self.path

    def abort(self) -> None:
        """Close and delete the partial file (the target is left as it was)."""
        try:
            self._container.close()
        finally:
            self._partial.unlink(missing_ok=True)

    def __enter__(self) -> Mp4Writer:
        return self

    def __exit__(self, exc_type: object, *rest: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def read_mp4_info(path: str | Path) -> dict[str, object]:
    """Codec, frame size, decoded frame count and frame rate of a video's first video stream."""
    import av

    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        frames = sum(1 for _ in container.decode(stream))
        return {
            "codec": stream.codec_context.name,
            "width": stream.codec_context.width,
            "height": stream.codec_context.height,
            "frames": frames,
            "fps": float(stream.average_rate),
        }
