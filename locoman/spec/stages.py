"""Stage task types: what one FSM stage asks of the whole-body controller.

Each type is a pydantic model with a `type` literal and its default targets `w0` (paper Fig. 2).
`targets` names the fields the policy's action may move (`w = w0 + δw(a)`). Positions are in the
stage's `frame` — `robot` (default): the floor frame midway between the feet when the stage
starts, x forward, z up; `world`: the scene frame. Angles are in degrees. The controller
(`locoman.wbc`) binds an implementation to every registered name.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar, Literal

from pydantic import Field, model_validator

from locoman.spec.base import (
    EffectorRef,
    HandRef,
    JointAngles,
    NonNegativeReal,
    PositiveReal,
    Real,
    SpecModel,
    Vec3,
)
from locoman.spec.registry import Registry, add_by_type_literal

stage_types: Registry[type[StageType]] = Registry("stage type")


class StageType(SpecModel):
    """Fields every stage type has (the FSM fields are added by `locoman.spec.task`)."""

    #: Fields the policy's action may move; their values are the default targets w0.
    targets: ClassVar[tuple[str, ...]] = ()
    #: Whether the stage starts from a statically stable state, so mid-way init may start there.
    midway_ok: ClassVar[bool] = True

    if TYPE_CHECKING:  # every registered type declares its discriminator, `type: Literal["name"]`
        type: str
    frame: Literal["robot", "world"] = Field("robot", description="frame of the stage's positions")

    def default_duration(self) -> float:
        return float(getattr(self, "duration", 1.0))


def register_stage_type(model: type[StageType]) -> type[StageType]:
    """Register a stage type; its name is the value of its `type` literal."""
    return add_by_type_literal(stage_types, model)


def _duration(default: float) -> Any:
    return Field(default, gt=0, allow_inf_nan=False, description="seconds for the minimum-jerk move to the targets")


@register_stage_type
class Posture(StageType):
    """Move joints to given angles (others keep the robot's default posture)."""

    type: Literal["posture"]
    joints_deg: JointAngles = Field(default_factory=dict)
    hands: Literal["posture", "keep"] = Field(
        "posture",
        description="posture: a hand with a target (reach, grasp, release with let_go false) is let go and its "
        "arm follows the posture too; keep: such a hand keeps its target",
    )
    duration: PositiveReal = _duration(1.0)
    targets: ClassVar[tuple[str, ...]] = ("joints_deg",)


@register_stage_type
class ComShift(StageType):
    """Move the centre of mass (lean, squat) over the chosen support."""

    type: Literal["com_shift"]
    position: Vec3 = Field(description="CoM target, m (z: height above the floor)")
    support: Literal["both", "left", "right"] = "both"
    duration: PositiveReal = _duration(1.0)
    targets: ClassVar[tuple[str, ...]] = ("position",)


@register_stage_type
class Reach(StageType):
    """Move one end effector (a palm or a foot) to a pose while balancing."""

    type: Literal["reach"]
    effector: EffectorRef
    position: Vec3 = Field(description="m")
    rpy_deg: Vec3 | None = Field(None, description="roll pitch yaw; omitted: keep the current orientation")
    duration: PositiveReal = _duration(1.0)
    targets: ClassVar[tuple[str, ...]] = ("position", "rpy_deg")


class GripControl(SpecModel):
    """Keep each palm's force on the grasped object within a band, from the end of the grasp until
    the palms let go (`place`, `release`, a `posture` that frees the hands, the next `grasp`): every
    20 ms a palm pressing less than `min_force` moves its reference deeper into the object, one
    pressing more than `max_force` eases back, never past the grasp's own squeeze. A squeeze of
    fixed depth presses what the arm's compliance gives: a box can slip out of it in the lift or
    lose its force step by step in a turn (docs/results.md, "The grasp's grip")."""

    min_force: PositiveReal = Field(100.0, description="N: a palm pressing less squeezes deeper")
    max_force: PositiveReal = Field(200.0, description="N: a palm pressing more eases off")
    rate: PositiveReal = Field(0.05, description="m/s: how fast a palm target moves in or out")
    max_squeeze: NonNegativeReal = Field(0.015, description="m: at most this much deeper than the grasp's squeeze")

    @model_validator(mode="after")
    def _band(self) -> GripControl:
        if self.min_force >= self.max_force:
            raise ValueError(f"min_force ({self.min_force}) must be below max_force ({self.max_force})")
        return self


@register_stage_type
class Grasp(StageType):
    """Squeeze an object between both palms, fingers forward: the hold comes from contact friction."""

    type: Literal["grasp"]
    center: Vec3 = Field(description="object centre, m")
    width: PositiveReal = Field(description="distance between the faces the palms press, m")
    squeeze: NonNegativeReal = Field(0.02, description="palm targets this far inside each face, m")
    yaw_deg: Real = Field(0.0, description="object yaw: the palms press faces normal to it")
    grip: GripControl | None = Field(None, description="after this stage, hold each palm's force within a band")
    duration: PositiveReal = _duration(1.0)
    targets: ClassVar[tuple[str, ...]] = ("center", "width", "yaw_deg")


@register_stage_type
class Lift(StageType):
    """Move a grasped object by an offset, keeping the squeeze."""

    type: Literal["lift"]
    offset: Vec3 = Field([0.0, 0.0, 0.1], description="m")
    duration: PositiveReal = _duration(1.5)
    targets: ClassVar[tuple[str, ...]] = ("offset",)


@register_stage_type
class Place(StageType):
    """Put a grasped object down on a support, open the palms away from it, then raise them."""

    type: Literal["place"]
    center: Vec3 = Field(
        description="object centre where it is put down, m (robot frame: z is the height above the floor; "
        "on a support: its top plus half the object's height); lowering stops early where the support takes "
        "the object's weight"
    )
    open: PositiveReal = Field(0.05, description="each palm ends this far outside the face it squeezed, m")
    lift: NonNegativeReal = Field(0.10, description="then the open palms rise by this, m")
    duration: PositiveReal = _duration(1.5)
    open_duration: PositiveReal = Field(0.8, description="seconds to open the palms, and again to raise them")
    targets: ClassVar[tuple[str, ...]] = ("center", "open")

    def default_duration(self) -> float:
        return self.duration + 2 * self.open_duration


@register_stage_type
class Hold(StageType):
    """Bring a grasped object to a place (against the torso, say) and keep squeezing it there."""

    type: Literal["hold"]
    center: Vec3 = Field(description="object centre, m (robot frame: z is the height above the floor)")
    duration: PositiveReal = _duration(1.5)
    targets: ClassVar[tuple[str, ...]] = ("center",)


class _Footsteps(StageType):
    carry: bool = Field(False, description="keep the hands fixed to the trunk (carrying a load)")
    step_duration: PositiveReal = Field(0.5, description="seconds per step (single + double support)")
    double_support_ratio: float = Field(
        0.2, ge=0, lt=1, allow_inf_nan=False, description="fraction of each step in double support"
    )
    step_height: PositiveReal = Field(0.05, description="foot clearance, m")


@register_stage_type
class Walk(_Footsteps):
    """Walk by a displacement of the feet midpoint: PlaCo plans the footsteps, a DCM stabiliser tracks."""

    type: Literal["walk"]
    dx: Real = Field(0.0, description="forward, m")
    dy: Real = Field(0.0, description="left, m")
    dtheta_deg: Real = Field(0.0, description="turn, degrees (positive: left)")
    max_step_length: PositiveReal = Field(0.15, description="m")
    max_step_width: PositiveReal = Field(0.08, description="lateral displacement per step, m")
    max_step_turn_deg: PositiveReal = Field(20.0, description="degrees per step")
    targets: ClassVar[tuple[str, ...]] = ("dx", "dy", "dtheta_deg")


@register_stage_type
class Step(_Footsteps):
    """One footstep of one foot, then back to double support."""

    type: Literal["step"]
    foot: Literal["left", "right"]
    dx: Real = 0.0
    dy: Real = 0.0
    dtheta_deg: Real = 0.0
    targets: ClassVar[tuple[str, ...]] = ("dx", "dy", "dtheta_deg")


@register_stage_type
class Push(StageType):
    """Put a palm on a surface and push it along a direction (a door leaf)."""

    type: Literal["push"]
    effector: HandRef
    position: Vec3 = Field(
        description="where the paddle's leading edge touches, m (the hand frame stops 5 cm behind it, against "
        "the push direction; only the hand's position is controlled)"
    )
    direction: Vec3 = Field([1.0, 0.0, 0.0], description="push direction (normalised)")
    distance: NonNegativeReal = Field(0.15, description="travel past the touch point, m")
    max_speed: PositiveReal = Field(0.2, description="m/s: pushing faster than this flings doors")
    duration: PositiveReal = _duration(1.0)
    targets: ClassVar[tuple[str, ...]] = ("position", "distance")


@register_stage_type
class TurnHandle(StageType):
    """Put a palm on a lever handle from above and press it down."""

    type: Literal["turn_handle"]
    effector: HandRef
    position: Vec3 = Field(description="where the palm meets the lever, m")
    press: PositiveReal = Field(0.06, description="downward travel of the palm, m")
    duration: PositiveReal = _duration(1.0)
    targets: ClassVar[tuple[str, ...]] = ("position", "press")


@register_stage_type
class Release(StageType):
    """Move palms off what they hold or push (outward, then by an offset each), then let go or keep them there."""

    type: Literal["release"]
    effectors: list[HandRef] = Field(["left_hand", "right_hand"], min_length=1, description="the palms that let go")
    open: NonNegativeReal = Field(
        0.0,
        description="first each palm moves this far away from the other, m: after a grasp along its axis, to this "
        "far outside the face it squeezed; else along the stage frame's y",
    )
    retreat: Vec3 = Field([-0.05, 0.0, 0.0], description="then this palm motion, m; the left palm's y is mirrored")
    let_go: bool = Field(
        True,
        description="true: after the motion the hand is no longer controlled and its arm returns to the posture; "
        "false: the hand stays controlled where the motion ended",
    )
    duration: PositiveReal = _duration(1.0)
    targets: ClassVar[tuple[str, ...]] = ("open", "retreat")
