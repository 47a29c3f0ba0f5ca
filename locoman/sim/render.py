"""Headless pictures and videos of a simulation.

Without a display, start Python with MUJOCO_GL=egl (or osmesa, Debian package libosmesa6): MuJoCo
reads it when it is first imported, so setting it later from Python has no effect.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np


class VideoRecorder:
    """Grabs frames at `fps` of simulated time from a camera that follows the robot's trunk."""

    def __init__(self, sim, *, width: int = 640, height: int = 368, fps: int = 25, distance: float = 3.5,
                 azimuth: float = 120.0, elevation: float = -12.0, camera: str | None = None):
        self.sim, self.fps = sim, fps
        try:
            self.renderer = mujoco.Renderer(sim.model, height, width)
        except mujoco.FatalError as exc:
            raise RuntimeError(f"cannot render ({exc}); without a display run with MUJOCO_GL=egl or MUJOCO_GL=osmesa") from None
        if camera is None:  # a free camera that tracks the trunk
            self.camera = mujoco.MjvCamera()
            self.camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
            self.camera.trackbodyid = sim.trunk_id
            self.camera.distance, self.camera.azimuth, self.camera.elevation = distance, azimuth, elevation
        else:
            self.camera = camera
        self.frames: list[np.ndarray] = []
        self._next = 0.0

    def __call__(self, *_) -> None:
        """Grab a frame if one is due (usable as a ControlLoop `on_tick`)."""
        if self.sim.time + 1e-9 >= self._next:
            self.renderer.update_scene(self.sim.data, self.camera)
            self.frames.append(self.renderer.render().copy())
            self._next += 1.0 / self.fps

    def save(self, path: str | Path) -> Path:
        """Write an MP4 (or GIF, by the suffix) of the frames so far."""
        import imageio

        path = Path(path)
        if path.suffix.lower() == ".gif":
            imageio.mimsave(path, self.frames, duration=1.0 / self.fps)
        else:
            imageio.mimsave(path, self.frames, fps=self.fps, macro_block_size=8)
        return path

    def close(self) -> None:
        self.renderer.close()
