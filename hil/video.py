"""`hil run --video FILE`: the MuJoCo plant rendered offscreen (EGL, or OSMesa with
MUJOCO_GL=osmesa: no display needed) into an MP4 (ffmpeg from imageio-ffmpeg) or a GIF (Pillow).

The camera looks at the payload from above and aside, far enough back for the whole
fleet, and circles it once a minute. Rendering reads the plant's state and changes
nothing, so a run with a video flies as one without.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from onboard.errors import ConfigError

FORMATS = (".mp4", ".gif")
ORBIT_DEG_PER_S = 6.0


def check_video_path(path: Path) -> Path:
    """path, or a ConfigError when it is not a .mp4 or a .gif."""
    if path.suffix.lower() not in FORMATS:
        raise ConfigError(f"--video: {path}: write a .mp4 or a .gif")
    return path


def _gl_context(width: int, height: int) -> Any:
    """An offscreen OpenGL context: EGL, or OSMesa when MUJOCO_GL=osmesa (PyOpenGL
    takes its platform once a process, so there is no falling back from one to the
    other); a ConfigError when it cannot be made."""
    backend = "osmesa" if os.environ.get("MUJOCO_GL", "").lower() == "osmesa" else "egl"
    try:
        if backend == "egl":
            from mujoco.egl import GLContext
        else:
            from mujoco.osmesa import GLContext
        ctx = GLContext(width, height)
        ctx.make_current()
    except Exception as exc:  # a missing GL library raises anything
        other = "MUJOCO_GL=osmesa" if backend == "egl" else "MUJOCO_GL=egl"
        raise ConfigError(f"--video: no offscreen OpenGL ({backend}: {exc}); try {other}") from None
    return ctx


class VideoWriter:
    """Frames of a MuJoCo model and data at fps of simulated time, into path."""

    def __init__(
        self,
        model: Any,
        data: Any,
        path: Path,
        fps: float = 25.0,
        size: tuple[int, int] = (480, 360),
    ) -> None:
        check_video_path(path)
        self.model, self.data, self.path, self.fps = model, data, path, fps
        self.width, self.height = size
        self._ctx = _gl_context(self.width, self.height)
        model.vis.headlight.ambient[:] = 0.45  # the plant has no lights: a bright headlight
        model.vis.headlight.diffuse[:] = 0.7
        self.scene = mujoco.MjvScene(model, maxgeom=10_000)
        self.camera = mujoco.MjvCamera()
        self.option = mujoco.MjvOption()
        self.context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.context)
        self.viewport = mujoco.MjrRect(0, 0, self.width, self.height)
        extent = float(model.stat.extent)
        self.camera.distance = 1.2 * extent + 1.0
        self.camera.elevation = -30.0
        self._payload = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "payload")
        self._next_s = 0.0
        self.frames = 0
        self._gif: list[Any] = []
        self._mp4: Any = None
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.suffix.lower() == ".mp4":
            import imageio_ffmpeg

            self._mp4 = imageio_ffmpeg.write_frames(
                str(path), (self.width, self.height), fps=fps, quality=6, macro_block_size=8
            )
            self._mp4.send(None)

    def sample(self, t_s: float) -> None:
        """A frame when one is due at simulated time t_s (s)."""
        if t_s + 1e-9 < self._next_s:
            return
        self._next_s += 1.0 / self.fps
        self.camera.lookat[:] = self.data.xpos[self._payload]
        self.camera.azimuth = 135.0 + ORBIT_DEG_PER_S * t_s
        mujoco.mjv_updateScene(
            self.model,
            self.data,
            self.option,
            None,
            self.camera,
            mujoco.mjtCatBit.mjCAT_ALL,
            self.scene,
        )
        mujoco.mjr_render(self.viewport, self.scene, self.context)
        rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)
        mujoco.mjr_readPixels(rgb, None, self.viewport, self.context)
        frame = np.ascontiguousarray(np.flipud(rgb))
        if self._mp4 is not None:
            self._mp4.send(frame.tobytes())
        else:
            from PIL import Image

            self._gif.append(Image.fromarray(frame).convert("P", palette=Image.Palette.ADAPTIVE))
        self.frames += 1

    def close(self) -> Path:
        """Finish the file; its path."""
        if self._mp4 is not None:
            self._mp4.close()
        elif self._gif:
            ms = round(1000.0 / self.fps)
            self._gif[0].save(
                self.path, save_all=True, append_images=self._gif[1:], duration=ms, loop=0
            )
        self._ctx.free()
        return self.path
