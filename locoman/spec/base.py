"""Building blocks shared by every part of the task language: strict models and typed numbers.

Every model forbids unknown keys (`extra="forbid"`), rejects NaN and infinity, and is strict
(a quoted "0.5" is not a number, `true` is not 1), so a task file means exactly what it says.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from types import UnionType
from typing import Annotated, Any, Literal, Union, get_args, get_origin

from pydantic import BaseModel, ConfigDict, Field, GetJsonSchemaHandler, model_validator
from pydantic.json_schema import JsonSchemaValue

MODEL_CONFIG = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, populate_by_name=False)


class SpecModel(BaseModel):
    """Base of every task-language model."""

    model_config = MODEL_CONFIG


Real = Annotated[float, Field(allow_inf_nan=False)]
PositiveReal = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegativeReal = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Vec2 = Annotated[list[Real], Field(min_length=2, max_length=2)]
Vec3 = Annotated[list[Real], Field(min_length=3, max_length=3)]
PositiveVec2 = Annotated[list[PositiveReal], Field(min_length=2, max_length=2)]
PositiveVec3 = Annotated[list[PositiveReal], Field(min_length=3, max_length=3)]
Side = Literal["left", "right"]
IDENTIFIER_PATTERN = r"^[A-Za-z_][A-Za-z0-9_]*$"
Identifier = Annotated[str, Field(pattern=IDENTIFIER_PATTERN, max_length=64)]

#: Component names of 3-vectors, used by action maps (`position.x`) and randomisation.
VECTOR_COMPONENTS = ("x", "y", "z")


@dataclass(frozen=True)
class Reference:
    """Marks a text field as the name of something in the task, which the checker looks up: a
    scene prop, a robot frame, camera or joints, a stage. The JSON Schema carries it as
    `x-locoman-ref`."""

    kind: Literal["prop", "frame", "camera", "stage", "joint-keys"]

    def __get_pydantic_json_schema__(self, core: Any, handler: GetJsonSchemaHandler) -> JsonSchemaValue:
        schema = handler(core)
        schema["x-locoman-ref"] = self.kind
        return schema


#: What the frame kinds of `Accepts` mean, by the robot description's lists (`robot.yaml`).
FRAME_KINDS = {"hand": ("hands", "palms"), "foot": ("feet",)}


@dataclass(frozen=True, init=False)
class Accepts:
    """Narrows a reference to what its implementation can read: prop types for a `PropRef`
    (`Annotated[PropRef, Accepts("door")]`: a door's readout), frame kinds (`hand`, `foot`) for a
    `FrameRef`. A prop reference narrowed to types names a whole prop, not one of its parts,
    unless `parts=True`. `locoman validate` reports any other name at its line."""

    kinds: tuple[str, ...]
    parts: bool

    def __init__(self, *kinds: str, parts: bool = False) -> None:
        if not kinds:
            raise TypeError("Accepts() needs at least one kind")
        object.__setattr__(self, "kinds", kinds)
        object.__setattr__(self, "parts", parts)

    def phrase(self) -> str:
        """`a door`, `a table or a box`, `a table, a shelf or a box`."""
        named = [f"{'an' if k[:1] in 'aeiou' else 'a'} {k}" for k in self.kinds]
        return " or ".join([", ".join(named[:-1]), named[-1]] if len(named) > 1 else named)

    def __get_pydantic_json_schema__(self, core: Any, handler: GetJsonSchemaHandler) -> JsonSchemaValue:
        schema = handler(core)
        schema["x-locoman-accepts"] = list(self.kinds)
        schema["description"] = f"{schema.get('description', '')}: {self.phrase()}".lstrip(": ")
        return schema


#: A scene prop, or a named part of one: `box`, `door.handle`.
PropRef = Annotated[str, Reference("prop"), Field(description="a scene prop, or one of its parts (`door.handle`)")]
#: A frame of the robot's description (`left_hand`, `right_foot`, ...).
FrameRef = Annotated[str, Reference("frame"), Field(description="a frame of the robot (`left_hand`, `right_foot`)")]
#: A camera of the robot's description.
CameraRef = Annotated[str, Reference("camera"), Field(description="a camera of the robot")]
#: A stage of this task.
StageRef = Annotated[str, Reference("stage"), Field(description="a stage of this task")]
#: Joint angles in degrees, keyed by the robot's joint names.
JointAngles = Annotated[
    dict[str, Real],
    Reference("joint-keys"),
    Field(description="joint angles in degrees, keyed by the robot's joint names"),
]

#: A palm (`left_hand`, `right_palm`, ...): the frames a hand's target or sensor belongs to.
HandRef = Annotated[FrameRef, Accepts("hand")]
#: A sole (`left_foot`, `right_foot`): the frames with force/torque sensors.
FootRef = Annotated[FrameRef, Accepts("foot")]
#: A hand or a foot: an end effector the controller can move.
EffectorRef = Annotated[FrameRef, Accepts("hand", "foot")]
#: A whole box (its readout: pose, rise, ...).
BoxRef = Annotated[PropRef, Accepts("box")]
#: A whole door (its readout: leaf and handle angles, latch, plane).
DoorRef = Annotated[PropRef, Accepts("door")]
#: A prop with a top surface something can rest on (`rests_on`).
SupportRef = Annotated[PropRef, Accepts("table", "shelf", "box")]


def reference_of(annotation: Any, metadata: Iterable[object] = ()) -> tuple[Reference, Accepts | None, bool] | None:
    """The reference a field's type marks, what narrows it, and whether the field is a list of
    them (`list[FrameRef]`); None for a field that names nothing. Looks through `X | None`."""
    found: Reference | None = None
    accepts: Accepts | None = None
    for item in metadata:
        if isinstance(item, Reference):
            found = item
        elif isinstance(item, Accepts):
            accepts = item
    if found is not None:
        return found, accepts, False
    origin = get_origin(annotation)
    if origin is Annotated:
        inner, *extra = get_args(annotation)
        return reference_of(inner, extra)
    if origin is Union or origin is UnionType:
        for member in get_args(annotation):
            if member is not type(None):
                ref = reference_of(member)
                if ref is not None:
                    return ref
        return None
    if origin is list:
        ref = reference_of(get_args(annotation)[0])
        return (ref[0], ref[1], True) if ref is not None else None
    return None


Bound = Real | list[Real]


class Distribution(SpecModel):
    """Per-episode sampling of one parameter: exactly one of `uniform` (absolute) or `offset`."""

    uniform: Annotated[list[Bound], Field(min_length=2, max_length=2)] | None = Field(
        None, description="[low, high], scalars or vectors: the value itself"
    )
    offset: Annotated[list[Bound], Field(min_length=2, max_length=2)] | None = Field(
        None, description="[low, high], scalars or vectors: added to the file's value"
    )
    shared: bool = Field(False, description="one draw for every component of a vector")

    @model_validator(mode="after")
    def _one_kind(self) -> Distribution:
        if (self.uniform is None) == (self.offset is None):
            raise ValueError("give exactly one of 'uniform' or 'offset'")
        return self

    @property
    def bounds(self) -> list[Any]:
        bounds = self.uniform if self.uniform is not None else self.offset
        assert bounds is not None  # `_one_kind`: exactly one of them is given
        return bounds
