"""The observation the policy sees after each stage: depth image, proprioception, stage one-hot."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from pydantic import Field, field_validator

from locoman.spec.base import CameraRef, NonNegativeReal, PositiveReal, SpecModel
from locoman.spec.registry import Registry


@dataclass(frozen=True)
class ProprioTerm:
    name: str
    size: int
    unit: str
    description: str


proprio_terms: Registry[ProprioTerm] = Registry("proprioceptive term")


def register_proprio_term(name: str, size: int, unit: str, description: str) -> ProprioTerm:
    return proprio_terms.add(name, ProprioTerm(name, size, unit, description))


# Frames: "robot frame" is the floor frame between the feet at the episode start, x forward.
register_proprio_term("com_position", 3, "m", "centre of mass, robot frame")
register_proprio_term("com_velocity", 3, "m/s", "centre-of-mass velocity, robot frame")
register_proprio_term("trunk_orientation", 3, "rad", "trunk roll, pitch, yaw")
register_proprio_term("trunk_angular_velocity", 3, "rad/s", "trunk rates (IMU gyro), trunk frame")
register_proprio_term("left_hand_pose", 6, "m, rad", "left palm position and roll-pitch-yaw, robot frame")
register_proprio_term("right_hand_pose", 6, "m, rad", "right palm position and roll-pitch-yaw, robot frame")
register_proprio_term("left_foot_pose", 6, "m, rad", "left sole position and roll-pitch-yaw, robot frame")
register_proprio_term("right_foot_pose", 6, "m, rad", "right sole position and roll-pitch-yaw, robot frame")
register_proprio_term("left_foot_force", 3, "N, m", "left F/T sensor: normal force, centre of pressure x, y")
register_proprio_term("right_foot_force", 3, "N, m", "right F/T sensor: normal force, centre of pressure x, y")
register_proprio_term("hand_load", 3, "N", "external force on the hands, momentum-observer estimate")
register_proprio_term("foot_contact", 2, "1", "left and right foot in contact (0 or 1)")

#: The paper's 47-d proprioceptive state (Fig. 4), as used by the shipped tasks.
PAPER_PROPRIO = (
    "com_position",
    "com_velocity",
    "trunk_orientation",
    "trunk_angular_velocity",
    "left_hand_pose",
    "right_hand_pose",
    "left_foot_pose",
    "right_foot_pose",
    "left_foot_force",
    "right_foot_force",
    "hand_load",
    "foot_contact",
)


class DepthNoise(SpecModel):
    """Simulated sensor noise (the paper's Fig. 3 shows noisy depth)."""

    std: NonNegativeReal = Field(0.0, description="Gaussian noise, m, per pixel")
    relative_std: NonNegativeReal = Field(0.0, description="Gaussian noise proportional to depth")
    dropout: Annotated[float, Field(ge=0, le=1)] = Field(
        0.0, description="fraction of pixels lost (set to the fill value)"
    )


class Depth(SpecModel):
    """Egocentric depth image from a robot camera, by ray casting (no OpenGL needed)."""

    camera: CameraRef = "head"
    size: Annotated[list[Annotated[int, Field(ge=8, le=512)]], Field(min_length=2, max_length=2)] = Field(
        [64, 64], description="height, width in pixels"
    )
    max_range: PositiveReal = Field(2.0, description="m; farther pixels are masked (paper: 2.0 m)")
    fill: NonNegativeReal = Field(0.0, description="value of masked pixels, m")
    noise: DepthNoise = DepthNoise()


class Observation(SpecModel):
    depth: Depth | None = Field(Depth(), description="depth image; null for none")
    proprio: list[str] = Field(list(PAPER_PROPRIO), min_length=1, description="proprioceptive terms, in order")
    stage_onehot: bool = Field(True, description="append the one-hot of the current stage")
    clock: bool = Field(
        True,
        description="observe the episode clock: simulated time / episode.max_time and stages run / "
        "episode.max_stages (the limits end the episode, so the policy should see them)",
    )

    @field_validator("proprio")
    @classmethod
    def _unique(cls, terms: list[str]) -> list[str]:
        seen = set()
        for term in terms:
            if term in seen:
                raise ValueError(f"proprioceptive term {term!r} listed twice")
            seen.add(term)
        return terms

    def proprio_size(self) -> int:
        return sum(proprio_terms.get(t).size for t in self.proprio if t in proprio_terms)

    def shapes(self, stages: int) -> dict[str, tuple[int, ...]]:
        """key -> shape of the observation a task with `stages` stages gives (docs/env.md, Spaces)."""
        shapes: dict[str, tuple[int, ...]] = {}
        if self.depth is not None:
            shapes["depth"] = (self.depth.size[0], self.depth.size[1])
        shapes["proprio"] = (self.proprio_size(),)
        if self.stage_onehot:
            shapes["stage"] = (stages,)
        if self.clock:
            shapes["clock"] = (2,)
        return shapes
