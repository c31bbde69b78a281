"""H.264 MP4 videos of a round from the scene's side camera (``bench --videos N``).

Browsers and GitHub previews play H.264 in MP4 with the ``yuv420p`` pixel format, not MPEG-4 Part 2 (OpenCV's
``mp4v``). The OpenCV wheels on PyPI ship no H.264 encoder (``avc1`` finds only the ``h264_v4l2m2m`` hardware
encoder, which needs a device), so frames are encoded with PyAV (``av``), whose wheels bundle libav with libx264.

One frame is written every ``Executor.frame_every`` (20) physics steps, so the video runs at
``1 / (20 * timestep)`` frames per second: 25 fps of simulated time for a 2 ms step, real-time playback.
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

#: Physics steps per video frame; must match ``Executor.frame_every`` (the runner calls :meth:`VideoWriter.frame`
#: from the executor's frame callback).
STEPS_PER_FRAME = 20


class H264Encoder:
    """Encodes RGB ``uint8`` frames of one size into an H.264 (``yuv420p``) MP4 at a constant frame rate."""

    def __init__(self, path: str | Path, width: int, height: int, fps: float, crf: int = 23, threads: int = 1):
        import av

        if width <= 0 or height <= 0 or width % 2 or height % 2:
            raise ValueError(f"H.264 in yuv420p needs an even, positive frame size, not {width} x {height}")
        if not (fps > 0 and np.isfinite(fps)):
            raise ValueError(f"fps must be positive and finite, not {fps}")
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        self.path = Path(path)
        self.width, self.height = width, height
        self.rate = Fraction(fps).limit_denominator(1001)
        # faststart: the index (moov atom) goes first, so a browser can start playing before the whole file arrives.
        self._container: Any = av.open(str(path), mode="w", format="mp4", options={"movflags": "+faststart"})
        try:
            stream = self._container.add_stream(
                "libx264", rate=self.rate, options={"crf": str(crf), "preset": "veryfast", "threads": str(threads)}
            )
            stream.width, stream.height = width, height
            stream.pix_fmt = "yuv420p"
        except BaseException:
            self._container.close()
            raise
        self._stream = stream
        self._av = av
        self.frames = 0

    def write(self, rgb: np.ndarray) -> None:
        """Append one ``(height, width, 3)`` RGB frame."""
        if self._container is None:
            raise ValueError(f"video {self.path} is closed")
        rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
        if rgb.shape != (self.height, self.width, 3):
            raise ValueError(f"frame of shape {rgb.shape}, expected {(self.height, self.width, 3)}")
        frame = self._av.VideoFrame.from_ndarray(rgb, format="rgb24")
        frame.pts = self.frames  # in units of 1 / rate: constant frame rate
        frame.time_base = 1 / self.rate
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        """Flush the encoder and finish the file (safe to call twice)."""
        if self._container is None:
            return
        try:
            for packet in self._stream.encode(None):
                self._container.mux(packet)
        finally:
            self._container.close()
            self._container = None

    def __enter__(self) -> H264Encoder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class VideoWriter:
    """MP4 (H.264) frames from the scene's side camera, one every ``Executor.frame_every`` steps (25 fps of sim
    time)."""

    def __init__(self, world: Any, path: str | Path, width: int = 640, height: int = 480):
        import mujoco

        from grasp_sim.world.scene import VIDEO_CAMERA_NAME

        fps = 1.0 / (STEPS_PER_FRAME * world.model.opt.timestep)
        self._world = world
        self._cam = VIDEO_CAMERA_NAME
        self._encoder = H264Encoder(path, width, height, fps)
        try:
            self._renderer: Any = mujoco.Renderer(world.model, height=height, width=width)
        except BaseException:
            self._encoder.close()
            raise

    @property
    def frames(self) -> int:
        return self._encoder.frames

    def frame(self) -> None:
        self._renderer.update_scene(self._world.data, camera=self._cam)
        self._encoder.write(self._renderer.render())

    def close(self) -> None:
        try:
            self._encoder.close()
        finally:
            if self._renderer is not None:
                self._renderer.close()
                self._renderer = None


def probe(path: str | Path) -> dict[str, Any]:
    """What a video file holds: ``codec`` (e.g. ``"h264"``), ``profile`` (e.g. ``"High"``), ``pix_fmt``,
    ``width``, ``height``, ``fps``, ``frames`` (decoded and counted) and ``duration`` (seconds)."""
    import av

    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        ctx = stream.codec_context
        info: dict[str, Any] = {
            "codec": ctx.name,
            "profile": ctx.profile,
            "pix_fmt": ctx.pix_fmt,
            "width": ctx.width,
            "height": ctx.height,
            "fps": float(stream.average_rate) if stream.average_rate else None,
            "duration": float(stream.duration * stream.time_base) if stream.duration is not None else None,
        }
        info["frames"] = sum(1 for _ in container.decode(stream))
    return info
