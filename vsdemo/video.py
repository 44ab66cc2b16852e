"""Videos of a run: H.264 MP4 (browsers and GitHub play it) and small looping GIFs.

:class:`Mp4Writer` pipes raw RGB frames to the ffmpeg binary bundled with imageio-ffmpeg
(OpenCV's wheels cannot encode H.264): libx264, yuv420p (the chroma layout every player
decodes; it needs an even width and height, so an odd size is padded by repeating the last
column / row), ``-movflags +faststart`` (the index at the front, so a browser starts playing
before the download ends). The video is written under a temp name in the same folder and
renamed on :meth:`Mp4Writer.close`: an MP4 is only playable once finalized, so the final name
never holds a broken one. Closing through the context manager on an exception still
finalizes the frames written so far.

:func:`write_gif` uses Pillow (a dependency of matplotlib).
"""

from __future__ import annotations

import os
from fractions import Fraction
from pathlib import Path

import imageio_ffmpeg
import numpy as np
from PIL import Image


def _check_rgb(rgb, width: int | None = None, height: int | None = None) -> np.ndarray:
    arr = np.asarray(rgb)
    if arr.dtype != np.uint8 or arr.ndim != 3 or arr.shape[2] != 3:
        raise ValueError(f"frame must be an (H, W, 3) uint8 RGB array, got {arr.dtype} {arr.shape}")
    if width is not None and arr.shape[:2] != (height, width):
        raise ValueError(f"frame is {arr.shape[1]}x{arr.shape[0]} px, the video is {width}x{height}")
    return arr


class Mp4Writer:
    """``Mp4Writer(path, fps, width, height)``; ``write(rgb)`` one (height, width, 3) uint8 frame;
    ``close()`` finalizes (also ``with Mp4Writer(...) as w:``). No file when no frame was written.

    quality: imageio-ffmpeg's 1-10 scale; the default 6.5 is libx264 crf 17 (visually lossless).
    """

    def __init__(self, path: Path, fps: float, width: int, height: int, quality: float = 6.5):
        if isinstance(fps, bool) or not (isinstance(fps, (int, float, Fraction)) and 0 < fps < 1000):
            raise ValueError(f"fps must be a positive number, got {fps!r}")
        if not (isinstance(quality, (int, float)) and 1 <= quality <= 10):
            raise ValueError(f"quality must be in [1, 10], got {quality!r}")
        for name, value in (("width", width), ("height", height)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
                raise ValueError(f"{name} must be a positive integer number of pixels, got {value!r}")
        self.path = Path(path)
        self.fps = Fraction(fps).limit_denominator(1001)  # 30000/1001 stays exact
        self.quality = float(quality)
        self.width, self.height = int(width), int(height)
        # yuv420p: even sizes only. Pad with the last column / row (no resampling, no crop).
        self.encoded_size = (self.width + self.width % 2, self.height + self.height % 2)
        self.frames_written = 0
        self._tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        self._gen = None
        self._failed = False
        self._closed = False

    def _start(self) -> None:
        self._gen = imageio_ffmpeg.write_frames(
            str(self._tmp),
            self.encoded_size,
            pix_fmt_in="rgb24",
            pix_fmt_out="yuv420p",
            fps=self.fps,
            quality=self.quality,
            codec="libx264",
            macro_block_size=2,  # sizes are already even: never let it rescale
            output_params=["-movflags", "+faststart", "-f", "mp4"],
        )
        self._gen.send(None)

    def write(self, rgb: np.ndarray) -> None:
        if self._closed:
            raise ValueError(f"video {self.path} is closed")
        frame = _check_rgb(rgb, self.width, self.height)
        if frame.shape[1] % 2 or frame.shape[0] % 2:
            frame = np.pad(frame, ((0, frame.shape[0] % 2), (0, frame.shape[1] % 2), (0, 0)), mode="edge")
        try:
            if self._gen is None:
                self._start()
            self._gen.send(np.ascontiguousarray(frame))
        except BaseException:
            self._failed = True
            raise
        self.frames_written += 1

    def close(self) -> None:
        """Finalize: wait for ffmpeg, then rename the temp file to ``path``. Idempotent."""
        if self._closed:
            return
        self._closed = True
        if self._gen is None:
            return
        try:
            self._gen.close()  # closes ffmpeg's stdin and waits for it to exit
            if self._failed:
                return  # ffmpeg broke mid-way: leave no file rather than a broken one
            if not self._tmp.is_file() or self._tmp.stat().st_size == 0:
                raise RuntimeError(f"ffmpeg wrote no video for {self.path}")
            os.replace(self._tmp, self.path)
        finally:
            self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> "Mp4Writer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_gif(frames: list[np.ndarray], path: Path, fps: float, max_width: int = 320) -> None:
    """A looping GIF of ``frames`` ((H, W, 3) uint8, all the same size), downscaled to at most
    ``max_width`` px wide (aspect kept). GIF delays are in 1/100 s, so fps is rounded to that."""
    if len(frames) == 0:
        raise ValueError("write_gif: no frames")
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps!r}")
    first = _check_rgb(frames[0])
    h, w = first.shape[:2]
    size = (w, h) if w <= max_width else (max_width, max(1, round(h * max_width / w)))
    images = []
    for rgb in frames:
        img = Image.fromarray(_check_rgb(rgb, w, h))
        if img.size != size:
            img = img.resize(size, Image.Resampling.LANCZOS)
        images.append(img)
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                       duration=round(1000.0 / fps), loop=0)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
