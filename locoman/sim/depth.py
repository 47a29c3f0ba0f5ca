"""The robot's egocentric depth image by ray casting (`mujoco.mj_multiRay`): no OpenGL needed.

One origin (the camera), one ray per pixel. Ray directions are fixed in the camera frame with
z = -1 (MuJoCo cameras look along -z, y up), so the distance `mj_multiRay` returns along each
unnormalised direction is the pixel's z-depth directly: the same quantity as `mujoco.Renderer`'s
depth image (DESIGN 5). Pixels with no hit, nearer than `min_range` or beyond `max_range` (the
paper masks beyond 2.0 m) get `fill`; then the noise model acts on the valid pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from locoman.robot.description import load_robot_description


@dataclass(frozen=True)
class DepthNoise:
    """Per-pixel noise on valid pixels: d + N(0, std) + d * N(0, relative_std); `dropout` -> fill."""

    std: float = 0.0  # m
    relative_std: float = 0.0  # fraction of the depth
    dropout: float = 0.0  # probability that a pixel is lost

    @property
    def active(self) -> bool:
        return self.std > 0 or self.relative_std > 0 or self.dropout > 0


class DepthCamera:
    """A pinhole depth camera on a MuJoCo camera or site, rendered with `mj_multiRay`.

    `camera`: a camera name of the model (its pose and field of view are used) or a site name
    (its frame must follow MuJoCo's camera convention; the field of view then comes from `fovy_deg`
    or the robot description's camera). The body carrying the camera is excluded from the rays
    (the head's own sphere and neck), as are geoms outside `geomgroups` (by default groups 0-2,
    what `mujoco.Renderer` draws: the latch parts in group 3 are hidden from both).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        camera: str = "head",
        *,
        width: int = 64,
        height: int = 64,
        fovy_deg: float | None = None,
        max_range: float = 2.0,
        min_range: float = 0.0,
        fill: float = 0.0,
        noise: DepthNoise | None = None,
        rng: np.random.Generator | None = None,
        robot: str = "bhr10",
        geomgroups: tuple[int, ...] = (0, 1, 2),
    ):
        self.model = model
        self.width, self.height = int(width), int(height)
        self.max_range, self.min_range, self.fill = float(max_range), float(min_range), float(fill)
        self.noise = noise or DepthNoise()
        self.rng = rng if rng is not None else np.random.default_rng()
        cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, camera) if cam < 0 else -1
        if cam < 0 and site < 0:
            raise KeyError(f"no camera or site {camera!r} in the model")
        self._cam, self._site = cam, site
        if fovy_deg is None:
            fovy_deg = float(model.cam_fovy[cam]) if cam >= 0 else load_robot_description(robot).camera.fovy_deg
        self.fovy_deg = float(fovy_deg)
        self.body = int(model.cam_bodyid[cam] if cam >= 0 else model.site_bodyid[site])
        self.focal_px = self.height / (2.0 * math.tan(math.radians(self.fovy_deg) / 2.0))
        # camera-frame directions, row 0 at the top of the image, pixel centres; z = -1
        cols = (np.arange(self.width) + 0.5 - self.width / 2) / self.focal_px
        rows = (np.arange(self.height) + 0.5 - self.height / 2) / self.focal_px
        x, y = np.meshgrid(cols, -rows)
        self._dirs_cam = np.stack([x.ravel(), y.ravel(), -np.ones(x.size)], axis=1)
        self._cutoff = self.max_range * float(np.linalg.norm(self._dirs_cam, axis=1).max())
        group = np.zeros(mujoco.mjNGROUP, np.uint8)
        group[list(geomgroups)] = 1
        self._groups = group
        self._dirs_world = np.empty_like(self._dirs_cam)
        self._dist = np.empty(self.width * self.height)
        self._geom = np.empty(self.width * self.height, np.int32)

    @classmethod
    def from_spec(
        cls, model: mujoco.MjModel, depth: Any, *, rng: np.random.Generator | None = None, robot: str = "bhr10"
    ) -> DepthCamera:
        """From a task file's `observation.depth` (`locoman.spec.observation.Depth`; size is height, width)."""
        noise = DepthNoise(depth.noise.std, depth.noise.relative_std, depth.noise.dropout)
        height, width = depth.size
        return cls(
            model,
            depth.camera,
            width=width,
            height=height,
            max_range=depth.max_range,
            fill=depth.fill,
            noise=noise,
            rng=rng,
            robot=robot,
        )

    def pose(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """World position and rotation (columns: camera x right, y up, z backwards) of the camera."""
        if self._cam >= 0:
            return data.cam_xpos[self._cam], data.cam_xmat[self._cam].reshape(3, 3)
        return data.site_xpos[self._site], data.site_xmat[self._site].reshape(3, 3)

    def ray_depth(self, data: mujoco.MjData) -> np.ndarray:
        """Noise-free z-depth (m) of every pixel, -1 where a ray hit nothing within range."""
        origin, R = self.pose(data)
        np.matmul(self._dirs_cam, R.T, out=self._dirs_world)
        mujoco.mj_multiRay(
            self.model,
            data,
            origin,
            self._dirs_world.ravel(),
            self._groups,
            1,
            self.body,
            self._geom,
            self._dist,
            None,
            self._dirs_cam.shape[0],
            self._cutoff,
        )
        return self._dist.reshape(self.height, self.width)

    def hit_geoms(self) -> np.ndarray:
        """Geom id seen by each pixel of the last image (-1: nothing), e.g. for a segmentation mask."""
        return self._geom.reshape(self.height, self.width).copy()

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """The depth image (height, width), float32 m: masked, filled and noisy as configured.

        `data` must hold current poses (after `mj_step`, `mj_forward` or `mj_kinematics`).
        """
        depth = self.ray_depth(data).copy()
        valid = (depth >= self.min_range) & (depth <= self.max_range) & (depth >= 0)
        noise = self.noise
        if noise.active:
            n = depth.shape
            if noise.std > 0:
                depth += self.rng.normal(0.0, noise.std, n)
            if noise.relative_std > 0:
                depth += depth * self.rng.normal(0.0, noise.relative_std, n)
            np.clip(depth, self.min_range, self.max_range, out=depth)
            if noise.dropout > 0:
                valid &= self.rng.random(n) >= noise.dropout
        depth[~valid] = self.fill
        return depth.astype(np.float32)

    def valid_mask(self, image: np.ndarray) -> np.ndarray:
        """Pixels of a rendered image that carry a measurement (not the fill value)."""
        return image != np.float32(self.fill)


def depth_to_gray(image: np.ndarray, max_range: float, fill: float = 0.0) -> np.ndarray:
    """8-bit picture of a depth image: near is bright, far is dark, masked pixels black."""
    gray = np.clip(1.0 - image / max_range, 0.0, 1.0) * 235 + 20
    gray[image == fill] = 0
    return gray.astype(np.uint8)


__all__ = ["DepthCamera", "DepthNoise", "depth_to_gray"]
