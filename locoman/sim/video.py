"""Headless videos of a simulation: a camera that follows the robot, written as MP4 or GIF."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import mujoco
import numpy as np


class VideoRecorder:
    """Collects frames at `fps` of simulated time; `close()` writes the file."""

    def __init__(self, path: Path, *, fps: int = 30, width: int = 640, height: int = 480,
                 distance: float = 3.2, azimuth: float = 150.0, elevation: float = -15.0) -> None:
        self.path = Path(path)
        self.fps = fps
        self.size = (width, height)
        self.camera_pose = (distance, azimuth, elevation)
        self.frames: list[np.ndarray] = []
        self._renderer: mujoco.Renderer | None = None
        self._next = 0.0

    def capture(self, runner: Any) -> None:
        """Called after every control tick (TaskRunner.on_tick)."""
        sim = runner.sim
        if sim.time + 1e-9 < self._next:
            return
        self._next = sim.time + 1.0 / self.fps
        if self._renderer is None or self._renderer_model is not sim.model:
            width = min(self.size[0], sim.model.vis.global_.offwidth)
            height = min(self.size[1], sim.model.vis.global_.offheight)
            self._renderer = mujoco.Renderer(sim.model, height, width)
            self._renderer_model = sim.model
            self._camera = mujoco.MjvCamera()
            follow = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_CAMERA, "follow")
            if follow >= 0:  # the scene's camera that follows the robot (locoman.sim.scene)
                self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
                self._camera.fixedcamid = follow
            else:
                self._camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
                self._camera.trackbodyid = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, "trunk")
                self._camera.distance, self._camera.azimuth, self._camera.elevation = self.camera_pose
        self._renderer.update_scene(sim.data, self._camera)
        self.frames.append(self._renderer.render().copy())

    def close(self) -> None:
        import imageio.v2 as imageio

        if self.frames:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            if self.path.suffix.lower() == ".gif":
                imageio.mimsave(self.path, self.frames, duration=1.0 / self.fps, loop=0)
            else:
                imageio.mimsave(self.path, self.frames, fps=self.fps, macro_block_size=8)
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.frames = []


class DepthVideoRecorder(VideoRecorder):
    """What the policy sees: the environment's depth camera at `fps`, near bright, far dark."""

    def __init__(self, path: Path, env: Any, *, fps: int = 10, scale: int = 4) -> None:
        super().__init__(path, fps=fps)
        self.env = env
        self.scale = scale

    def capture(self, runner: Any) -> None:
        from locoman.sim.depth import depth_to_gray

        camera = self.env._camera
        if camera is None or runner.sim.time + 1e-9 < self._next:
            return
        self._next = runner.sim.time + 1.0 / self.fps
        image = camera.render(runner.sim.data)
        gray = depth_to_gray(image, camera.max_range, camera.fill)
        gray = np.kron(gray, np.ones((self.scale, self.scale), dtype=gray.dtype))
        self.frames.append(np.repeat(gray[..., None], 3, axis=2))
