"""Building blocks shared by every part of the task language: strict models and typed numbers.

Every model forbids unknown keys (`extra="forbid"`), rejects NaN and infinity, and is strict
(a quoted "0.5" is not a number, `true` is not 1), so a task file means exactly what it says.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

MODEL_CONFIG = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, populate_by_name=False)


class SpecModel(BaseModel):
    """Base of every task-language model."""

    model_config = MODEL_CONFIG


Real = Annotated[float, Field(allow_inf_nan=False)]
PositiveReal = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegativeReal = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Vec2 = Annotated[list[Real], Field(min_length=2, max_length=2)]
Vec3 = Annotated[list[Real], Field(min_length=3, max_length=3)]
PositiveVec3 = Annotated[list[PositiveReal], Field(min_length=3, max_length=3)]
Side = Literal["left", "right"]
Identifier = Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$", max_length=64)]

#: Component names of 3-vectors, used by action maps (`position.x`) and randomisation.
VECTOR_COMPONENTS = ("x", "y", "z")


def _reference(kind: str, description: str) -> Any:  # a FieldInfo, typed Any as `Field()` is
    return Field(description=description, json_schema_extra={"x-locoman-ref": kind})


#: A scene prop, or a named part of one: `box`, `door.handle`.
PropRef = Annotated[str, _reference("prop", "a scene prop, or one of its parts (`door.handle`)")]
#: A frame of the robot's description (`left_hand`, `right_foot`, ...).
FrameRef = Annotated[str, _reference("frame", "a frame of the robot (`left_hand`, `right_foot`)")]
#: A camera of the robot's description.
CameraRef = Annotated[str, _reference("camera", "a camera of the robot")]
#: A stage of this task.
StageRef = Annotated[str, _reference("stage", "a stage of this task")]
#: Joint angles in degrees, keyed by the robot's joint names.
JointAngles = Annotated[
    dict[str, Real],
    _reference("joint-keys", "joint angles in degrees, keyed by the robot's joint names"),
]
