"""The task-language half: what a task file may write, checked by `locoman validate`.

Nothing heavy here (no numpy, mujoco or torch): validate, graph and schema import this module.
"""

from __future__ import annotations

from typing import ClassVar, Literal

from pydantic import Field

from locoman.spec.base import FrameRef, NonNegativeReal, PositiveReal, SpecModel
from locoman.spec.conditions import register_predicate
from locoman.spec.stages import StageType, register_stage_type


@register_stage_type
class Wave(StageType):
    """Raise one hand beside the head and wave it side to side while balancing."""

    type: Literal["wave"]
    effector: FrameRef = Field(description="the waving hand (a palm frame)")
    height: PositiveReal = Field(1.25, description="hand height above the floor while waving, m")
    reach: PositiveReal = Field(0.25, description="hand forward of the stance centre, m")
    amplitude: NonNegativeReal = Field(0.08, le=0.2, description="sideways sweep to each side, m")
    waves: int = Field(2, ge=1, le=10, description="how many times the hand sweeps out and back")
    period: PositiveReal = Field(1.0, ge=0.4, description="seconds per wave")
    duration: PositiveReal = Field(1.5, description="seconds to raise the hand")
    #: What a policy's action may adjust (`w = w0 + δw(a)`).
    targets: ClassVar[tuple[str, ...]] = ("height", "amplitude")

    def default_duration(self) -> float:
        return self.duration + self.waves * self.period


@register_predicate("hand_above", scopes=("stage", "task"))
class HandAbove(SpecModel):
    """A robot frame is at least `height` above the floor."""

    effector: FrameRef
    height: PositiveReal = Field(description="m above the floor")
