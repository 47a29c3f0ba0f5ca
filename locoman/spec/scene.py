"""Scene props: a registry of prop types, each a pydantic model discriminated by `type`.

Positions are in the world frame (the robot's default start is the origin, x forward, z up);
angles are in degrees. `sim` builds the MuJoCo bodies from these models.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Any, ClassVar, Literal, Union

from pydantic import Field, model_validator

from locoman.spec.base import (
    NonNegativeReal,
    PositiveReal,
    PositiveVec2,
    PositiveVec3,
    Real,
    SpecModel,
    SupportRef,
    Vec2,
    Vec3,
)
from locoman.spec.registry import Registry, add_by_type_literal, cached_on_registries

prop_types: Registry[type[Prop]] = Registry("prop type")


class Prop(SpecModel):
    """Fields every prop has."""

    #: Named parts other parts of the file may refer to (`door.handle`).
    parts: ClassVar[tuple[str, ...]] = ()
    if TYPE_CHECKING:  # every registered type declares its discriminator, `type: Literal["name"]`
        type: str


def register_prop(model: type[Prop]) -> type[Prop]:
    """Register a prop model; its name is the value of its `type` literal."""
    return add_by_type_literal(prop_types, model)


@register_prop
class Table(Prop):
    """A rigid table: a top on four legs."""

    type: Literal["table"]
    position: Vec2 = Field([0.6, 0.0], description="centre of the top, x y, m")
    yaw_deg: Real = 0.0
    size: Vec2 = Field([0.6, 1.0], description="top depth (x) and width (y), m")
    height: PositiveReal = Field(0.6, description="height of the top surface, m")
    friction: PositiveReal = 1.0
    parts: ClassVar[tuple[str, ...]] = ("top",)


@register_prop
class Box(Prop):
    """A rigid box, free to move: held only by contact friction."""

    type: Literal["box"]
    position: Vec3 = Field([0.5, 0.0, 0.7], description="centre, m (paper: 0.5, 0, 0.7)")
    rests_on: SupportRef | None = Field(
        None,
        description="rests on this prop's top: z is then the top's "
        "height plus half the box's height, whatever `position` says",
    )
    yaw_deg: Real = 0.0
    size: PositiveVec3 = Field([0.2, 0.2, 0.2], description="x y z extent, m (paper: 0.2)")
    mass: PositiveReal = Field(3.0, description="kg (paper: 3)")
    friction: PositiveReal = 1.0


class Leaf(SpecModel):
    width: PositiveReal = Field(0.9, description="m")
    height: PositiveReal = Field(2.0, description="m")
    thickness: PositiveReal = Field(0.04, description="m")
    mass: PositiveReal = Field(20.0, description="kg")


class Hinge(SpecModel):
    side: Literal["left", "right"] = Field("left", description="hinge side, seen from the robot")
    damping: NonNegativeReal = Field(20.0, description="N·m·s/rad")
    frictionloss: NonNegativeReal = Field(10.0, description="dry friction, N·m (0.5-1 per kg of leaf)")
    opens: Literal["push", "pull"] = Field("push", description="away from the robot, or towards it")
    max_angle_deg: PositiveReal = Field(110.0, le=180)


class Handle(SpecModel):
    height: PositiveReal = Field(1.0, description="above the floor, m")
    length: PositiveReal = Field(0.12, description="lever length, m")
    inset: PositiveReal = Field(0.07, description="from the leaf's free edge to the pivot, m")
    stiffness: NonNegativeReal = Field(2.0, description="return spring, N·m/rad")
    release_deg: PositiveReal = Field(25.0, lt=90, description="lever angle at which the latch releases")
    max_deg: PositiveReal = Field(45.0, lt=90)

    @model_validator(mode="after")
    def _release_before_stop(self) -> Handle:
        if self.release_deg >= self.max_deg:
            raise ValueError(
                f"release_deg ({self.release_deg}) must be below max_deg ({self.max_deg}): "
                "the latch could never release"
            )
        return self


@register_prop
class Door(Prop):
    """A door in a frame: a leaf on a damped, dry-friction hinge, a lever handle and a latch."""

    type: Literal["door"]
    position: Vec2 = Field([0.75, 0.0], description="centre of the doorway at the floor, x y, m")
    yaw_deg: Real = Field(0.0, description="0: the door faces the robot (its plane is y-z)")
    leaf: Leaf = Leaf()
    hinge: Hinge = Hinge()
    handle: Handle = Handle()
    latch: bool = Field(True, description="the door stays shut until the handle is turned")
    parts: ClassVar[tuple[str, ...]] = ("leaf", "handle", "hinge")


@register_prop
class Shelf(Prop):
    """A static shelf: a board between two side panels, with a lip along its back and sides (open at the front)."""

    type: Literal["shelf"]
    position: Vec2 = Field([0.6, 0.0], description="centre of the board's top surface, x y, m")
    yaw_deg: Real = Field(0.0, description="0: the open front faces the robot (-x), the back is at +x")
    size: PositiveVec2 = Field([0.35, 0.8], description="board depth (x) and width (y) inside the side panels, m")
    height: PositiveReal = Field(1.0, description="height of the board's top surface, m")
    thickness: PositiveReal = Field(0.03, description="board thickness, m")
    lip_height: NonNegativeReal = Field(
        0.03, le=0.3, description="rim above the board along the back (the side panels rise as high), m (0: none)"
    )
    friction: PositiveReal = 1.0
    parts: ClassVar[tuple[str, ...]] = ("top",)

    @model_validator(mode="after")
    def _board_above_the_floor(self) -> Shelf:
        if self.thickness >= self.height:
            raise ValueError(f"thickness ({self.thickness}) must be below height ({self.height})")
        return self


@register_prop
class Wall(Prop):
    """A static wall: a slab standing on the floor."""

    type: Literal["wall"]
    position: Vec2 = Field([1.5, 0.0], description="centre of the slab at the floor, x y, m")
    yaw_deg: Real = Field(0.0, description="0: the wall faces the robot (its plane is y-z, like a door)")
    width: PositiveReal = Field(2.0, description="along its face, m")
    height: PositiveReal = Field(2.2, description="m")
    thickness: PositiveReal = Field(0.1, description="m")
    friction: PositiveReal = 1.0


@cached_on_registries
def prop_union() -> Any:
    models = tuple(model for _, model in prop_types.items())
    return Annotated[Union[models], Field(discriminator="type")]  # noqa: UP007 - a runtime tuple
