"""Stage task types compiled into whole-body-controller targets.

Every stage type the language registers (`locoman.spec.stages.stage_types`) has a program here,
registered under the same name: `start(stage, ctx)` turns the stage's targets `w` (already
adjusted by the policy's action) into controller targets and contacts, and returns a
`StageProgram` that reports its tracking error (for the `converged` predicate).

Positions in a stage are in its frame: `robot` (the floor between the feet when the stage starts,
x forward along the feet's mean heading) or `world`. `StageContext.to_world` maps them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import Any, Literal, TypeVar

import numpy as np
from numpy.typing import ArrayLike

from locoman.spec.base import Side
from locoman.spec.registry import implementation_binder
from locoman.spec.stages import (
    ComShift,
    Grasp,
    GripControl,
    Hold,
    Lift,
    Place,
    Posture,
    Push,
    Reach,
    Release,
    StageType,
    Step,
    TurnHandle,
    Walk,
    stage_types,
)
from locoman.wbc.controller import WholeBodyController, pose, rpy_matrix


@dataclass(frozen=True)
class Grasped:
    """The object squeezed between the palms, from its `grasp` stage until it is let go."""

    #: distance of each palm target from the object's centre plane, m (inside the face by `squeeze`)
    half: float
    #: object yaw in the frame of the stage using it, rad: the palms press the faces normal to it
    yaw: float
    #: distance between the faces the palms press, m
    width: float
    #: how far inside each face the palm targets are, m
    squeeze: float
    #: the grasp's `grip` (`GripControl`'s fields), or None: the squeeze stays as the grasp set it
    grip: dict[str, float] | None = None


@dataclass
class EpisodeMemory:
    """What stage programs keep between the stages of an episode (`StageContext.memory`)."""

    #: the held object, or None when the palms hold nothing
    grasp: Grasped | None = None
    #: the controller's own hand-lead limit, before any stage raised it (m); None until the first stage
    default_hand_lead: float | None = None
    #: a plugin's own state between its stages, under keys it chooses (JSON values: mid-way
    #: initialisation caches it on disk)
    plugins: dict[str, Any] = field(default_factory=dict)
    #: m by side: how much deeper than the grasp's squeeze the grip has pressed each palm
    grip_depth: dict[str, float] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON values (the mid-way cache keeps them with the recorded states)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EpisodeMemory:
        """From `as_dict()`, or from the plain dict earlier versions recorded (`{"grasp": {"half", "yaw",
        "frame"}, "default_hand_lead"}`)."""
        grasp = data.get("grasp")
        held = None
        if grasp is not None:
            squeeze = float(grasp.get("squeeze", 0.02))
            width = grasp.get("width", 2 * (grasp["half"] + squeeze - PALM_OFFSET))
            grip = grasp.get("grip")
            held = Grasped(float(grasp["half"]), float(grasp["yaw"]), float(width), squeeze, grip and dict(grip))
        depth = {side: float(value) for side, value in data.get("grip_depth", {}).items()}
        return cls(held, data.get("default_hand_lead"), dict(data.get("plugins", {})), depth)


@dataclass
class StageContext:
    """What a stage program needs: the controller, the measured state and the stage's frame."""

    controller: WholeBodyController
    state: Any
    #: 4x4 pose of the stage's frame in the world (robot frame at stage start, or identity).
    frame: np.ndarray
    #: Palm poses read from physics, by frame name (for error measurement).
    measure: Callable[[str], np.ndarray]
    #: Kept between the stages of an episode (the grasp in progress, ...).
    memory: EpisodeMemory = field(default_factory=EpisodeMemory)
    #: The normal force (N) a hand ("left", "right") presses on things not the robot, read from
    #: physics now; None where nothing measures it (a grasp's `grip` then stays off).
    hand_force: Callable[[Side], float] | None = None

    def to_world(self, position: ArrayLike) -> np.ndarray:
        return (self.frame @ np.r_[np.asarray(position, float), 1.0])[:3]

    def rotation_to_world(self, rpy_deg: ArrayLike) -> np.ndarray:
        return self.frame[:3, :3] @ rpy_matrix(*np.radians(np.asarray(rpy_deg, float)))


@dataclass
class StageProgram:
    """A started stage: its duration and how far the robot is from its targets."""

    duration: float
    #: (frame name, world position) pairs whose tracking error `converged` measures.
    tracked: list[tuple[str, np.ndarray]] = field(default_factory=list)
    #: Extra error source (e.g. the CoM), returning metres.
    extra_error: Callable[[Any], float] | None = None
    #: (seconds after the stage start, action) pairs: later phases of the stage (a push after
    #: the touch). The runner calls `update(elapsed)` every control tick.
    schedule: list[tuple[float, Callable[[], None]]] = field(default_factory=list)
    #: Called every control tick with the seconds since the stage start, before the schedule: a
    #: stage that reacts to what the robot senses (`place` stops lowering when the support takes the
    #: load); it may rewrite `schedule` and `tracked`.
    watch: Callable[[float], None] | None = None

    def update(self, elapsed: float) -> None:
        if self.watch is not None:
            self.watch(elapsed)
        while self.schedule and elapsed >= self.schedule[0][0] - 1e-9:
            self.schedule.pop(0)[1]()

    @property
    def phases_left(self) -> bool:
        return bool(self.schedule)

    def error(self, ctx: StageContext) -> float:
        errors = [_norm(ctx.measure(frame)[:3, 3] - target) for frame, target in self.tracked]
        if self.extra_error is not None:
            errors.append(self.extra_error(ctx.state))
        return max(errors, default=0.0)


Stage = TypeVar("Stage", bound=StageType)
#: A stage type's controller program: it sets the controller's targets for the stage (its validated
#: model, the FSM fields included) and returns the started stage.
Program = Callable[[Stage, StageContext], StageProgram]
# By stage type name; each program takes the model of its own type, which the table cannot say
# per entry: `Any` here is what `start_stage`'s lookup by `stage.type` guarantees.
stage_programs: dict[str, Program[Any]] = {}
_bind_program = implementation_binder(stage_types, stage_programs)


def stage_program(name: str) -> Callable[[Program[Stage]], Program[Stage]]:
    """`@stage_program(name)`: the controller program of the registered stage type `name`."""
    return _bind_program(name)


def start_stage(stage: StageType, ctx: StageContext) -> StageProgram:
    try:
        program = stage_programs[stage.type]
    except KeyError:
        raise NotImplementedError(f"stage type {stage.type!r} has no controller program") from None
    # Each stage starts from the controller's own limit on how far a hand's reference may lead
    # the measured hand; programs that need more (a squeeze, a push) raise it for their stage.
    ctl, memory = ctx.controller, ctx.memory
    if memory.default_hand_lead is None:
        memory.default_hand_lead = ctl.max_hand_lead
    default = memory.default_hand_lead
    ctl.max_hand_lead = max(default, GRASP_HAND_LEAD) if memory.grasp is not None else default
    started = program(stage, ctx)
    held = memory.grasp  # as the program left it: a grasp sets a new one, a place or release lets go
    if held is None or held.grip is None or isinstance(stage, Grasp) or ctx.hand_force is None:
        ctl.hand_squeeze.clear()  # a grasp presses its own squeeze; palms that let go press nothing
        if held is None or held.grip is None:
            memory.grip_depth.clear()
        return started
    ctl.hand_squeeze.update(memory.grip_depth)
    started.watch = _gripping(ctx, GripControl(**held.grip), ctx.hand_force, started.watch)
    return started


#: s between two corrections of a grasp's `grip` (each reads the palms' contacts): 5 of BHR10's 4 ms ticks
GRIP_PERIOD = 0.02


def _gripping(
    ctx: StageContext,
    grip: GripControl,
    hand_force: Callable[[Side], float],
    then: Callable[[float], None] | None,
) -> Callable[[float], None]:
    """A stage's `watch` that also moves each palm's reference towards the other, by `grip.rate`,
    while it presses less than `grip.min_force` (back while more than `max_force`), between the
    grasp's squeeze and `max_squeeze` deeper (`EpisodeMemory.grip_depth`, so later stages go on
    from there)."""
    ctl, depth = ctx.controller, ctx.memory.grip_depth
    step = grip.rate * GRIP_PERIOD
    due = [GRIP_PERIOD]

    def watch(elapsed: float) -> None:
        if elapsed >= due[0] - 1e-9:
            due[0] += GRIP_PERIOD
            for side in HANDS:
                force = hand_force(side)
                change = step if force < grip.min_force else -step if force > grip.max_force else 0.0
                depth[side] = ctl.hand_squeeze[side] = min(max(depth.get(side, 0.0) + change, 0.0), grip.max_squeeze)
        if then is not None:
            then(elapsed)

    return watch


def stance_frame(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """The robot frame: on the floor midway between the feet, x along their mean heading."""
    middle = (left[:3, 3] + right[:3, 3]) / 2
    yaw = math.atan2(left[1, 0] + right[1, 0], left[0, 0] + right[0, 0])
    return pose([middle[0], middle[1], 0.0], rpy_matrix(0.0, 0.0, yaw))


def _side(frame: str, ctl: WholeBodyController) -> tuple[Literal["hand", "foot"], Side]:
    """('hand'|'foot', 'left'|'right') of a robot frame used as an effector."""
    d = ctl.description
    side: Side
    for kind in ("hands", "feet", "palms"):
        sides = getattr(d, kind)
        for side in ("left", "right"):
            if getattr(sides, side) == frame:
                return ("foot" if kind == "feet" else "hand"), side
    raise ValueError(f"{frame!r} is not a hand or a foot of {d.name}")


def _norm(v: np.ndarray) -> float:
    """`np.linalg.norm` of a float vector with its arithmetic (the root of `v.dot(v)`), without its
    ~3 µs of overhead: `converged` reads the tracking error every control tick."""
    return math.sqrt(v.dot(v))


def _com_error(ctl: WholeBodyController, target: np.ndarray) -> Callable[[Any], float]:
    return lambda state: _norm(np.asarray(state.com)[:2] - target[:2])


# --- the built-in stage types -------------------------------------------------------------------


@stage_program("posture")
def posture(stage: Posture, ctx: StageContext) -> StageProgram:
    """All joints to the posture; with `hands: posture` a controlled hand is let go first, so its arm follows."""
    ctl = ctx.controller
    if stage.hands == "posture" and any(ctl.hand_goal(side) is not None for side in HANDS):
        for side in HANDS:
            ctl.release_hand(side)  # the arm's posture now starts from where it is
        ctx.memory.grasp = None
    angles = ctl.description.default_posture()
    angles.update({joint: math.radians(value) for joint, value in stage.joints_deg.items()})
    ctl.set_posture(angles, stage.duration)
    return StageProgram(stage.duration)


@stage_program("com_shift")
def com_shift(stage: ComShift, ctx: StageContext) -> StageProgram:
    ctl = ctx.controller
    target = ctx.to_world(stage.position)
    if stage.frame == "robot":
        target[2] = stage.position[2]  # height above the floor
    ctl.set_com_target(target, stage.duration)
    return StageProgram(stage.duration, extra_error=_com_error(ctl, target))


@stage_program("reach")
def reach(stage: Reach, ctx: StageContext) -> StageProgram:
    ctl = ctx.controller
    kind, side = _side(stage.effector, ctl)
    position = ctx.to_world(stage.position)
    target = position if stage.rpy_deg is None else pose(position, ctx.rotation_to_world(stage.rpy_deg))
    if kind == "hand":
        ctl.set_hand_target(side, target, stage.duration, orientation=stage.rpy_deg is not None)
    else:
        ctl.remove_contact(f"{side}_foot")
        ctl.set_foot_target(side, target, stage.duration)
    return StageProgram(stage.duration, tracked=[(stage.effector, position)])


def footsteps(dx: float, dy: float, dtheta: float, stage: Walk) -> int:
    """How many steps a walk of (dx, dy, dθ) needs within the stage's per-step limits."""
    return max(
        1,
        math.ceil(abs(dx) / stage.max_step_length - 1e-9),
        math.ceil(abs(dy) / stage.max_step_width - 1e-9),
        math.ceil(abs(math.degrees(dtheta)) / stage.max_step_turn_deg - 1e-9),
    )


def _walk(ctx: StageContext, stage: Walk | Step, dx: float, dy: float, dtheta: float, steps: int) -> StageProgram:
    ctl = ctx.controller
    # the language's ratio is a fraction of the whole step; PlaCo's is relative to single support
    ratio = stage.double_support_ratio
    ctl.walk_parameters.single_support_duration = stage.step_duration * (1 - ratio)
    ctl.walk_parameters.double_support_ratio = ratio / (1 - ratio)
    ctl.walk_parameters.foot_height = stage.step_height
    if stage.carry:
        for side in HANDS:
            goal = ctl.hand_goal(side)
            if goal is None:
                continue
            # keep the target (a squeeze: not where the blocked palm is) fixed to the trunk, controlled as
            # it was: forcing the orientation of a hand a `reach` placed by position turned its wrist at once
            target = goal.pose if goal.frame == "trunk" else np.linalg.inv(ctl.frame_pose("trunk")) @ goal.pose
            ctl.set_hand_target(side, target, 0.01, frame="trunk", orientation=goal.orientation)
    duration = ctl.walk(dx / steps, dy / steps, dtheta / steps, steps)
    return StageProgram(duration)


@stage_program("walk")
def walk(stage: Walk, ctx: StageContext) -> StageProgram:
    dtheta = math.radians(stage.dtheta_deg)
    steps = footsteps(stage.dx, stage.dy, dtheta, stage)
    return _walk(ctx, stage, stage.dx, stage.dy, dtheta, steps)


@stage_program("step")
def step(stage: Step, ctx: StageContext) -> StageProgram:
    return _walk(ctx, stage, stage.dx, stage.dy, math.radians(stage.dtheta_deg), 1)


# --- manipulation ---------------------------------------------------------------------------

#: Palm surface + pad: a hand frame's centre sits this far behind the face it presses (m).
PALM_OFFSET = 0.012 + 0.006
#: From a hand frame's centre to the paddle's lower edge (m), robots/bhr10/bhr10.xml.
PADDLE_HALF_LENGTH = 0.07
#: From a hand frame's centre to the paddle's front edge (m).
PADDLE_HALF_WIDTH = 0.05
#: How far a squeezing hand's reference may lead the measured hand (m).
GRASP_HAND_LEAD = 0.10
#: ... and a pushing hand's (m): a door leaf gives way, a latched door or a lever must not be pushed.
PUSH_HAND_LEAD = 0.06
#: A hand closer than this to its grasp target goes straight there (m).
APPROACH_SKIP = 0.04
HANDS: tuple[Side, Side] = ("left", "right")


def _palm_rotation(side: Side, direction: np.ndarray) -> np.ndarray:
    """Hand orientation whose palm faces `direction` (world), keeping the paddle upright when possible.

    At the zero posture the hand frame is world-aligned with the left palm facing -y and the right
    palm facing +y (robots/bhr10/robot.yaml).
    """
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    normal0 = np.array([0.0, -1.0, 0.0]) if side == "left" else np.array([0.0, 1.0, 0.0])
    if abs(d[2]) < 0.9:  # a horizontal push: turn about z
        yaw = math.atan2(d[1], d[0]) - math.atan2(normal0[1], normal0[0])
        return rpy_matrix(0.0, 0.0, yaw)
    roll = math.pi / 2 if (side == "left") == (d[2] < 0) else -math.pi / 2  # palm down / up
    return rpy_matrix(roll, 0.0, 0.0)


def _midpoint_error(ctx: StageContext, center: np.ndarray) -> Callable[[Any], float]:
    hands = ctx.controller.description.hands

    return lambda state: _norm((ctx.measure(hands.left)[:3, 3] + ctx.measure(hands.right)[:3, 3]) / 2 - center)


def _grasp_targets(ctx: StageContext, center: np.ndarray, half: float, yaw: float) -> dict[Side, np.ndarray]:
    """Palm poses on the two faces normal to the object's y axis, fingers pointing forward.

    The paddle continues the forearm, so the wrist and the forearm stay behind the object at the
    palm's height. Hanging the paddle down from a wrist above the object (the zero posture's hand
    orientation, this grasp before 2026-12-16) laid the forearms on a box's top edge: they took the
    squeeze (~200 N each) instead of the palms, the wrists pitched to their limit, the first lift
    pushed the box along the table and the box was carried tilted by ~40 degrees.
    """
    R = ctx.frame[:3, :3] @ rpy_matrix(0.0, 0.0, yaw) @ rpy_matrix(0.0, -math.pi / 2, 0.0)
    lateral = R[:, 1]
    return {"left": pose(center + half * lateral, R), "right": pose(center - half * lateral, R)}


@stage_program("grasp")
def grasp(stage: Grasp, ctx: StageContext) -> StageProgram:
    """Palms on the two faces normal to the object's y axis, `squeeze` inside them."""
    ctl = ctx.controller
    center = ctx.to_world(stage.center)
    yaw = math.radians(stage.yaw_deg)
    half = stage.width / 2 - stage.squeeze + PALM_OFFSET
    program = StageProgram(stage.duration, extra_error=_midpoint_error(ctx, center))
    hands = ctl.description.hands
    for side, target in _grasp_targets(ctx, center, half, yaw).items():
        now = ctl.frame_pose(getattr(hands, side))
        if np.linalg.norm(now[:3, 3] - target[:3, 3]) < APPROACH_SKIP:
            ctl.set_hand_target(side, target, stage.duration)
            continue
        # First up (or down) to the grasp height beside the object, then in: a hand that moves
        # straight from the hip to the object sweeps through the table's edge.
        waypoint = target.copy()
        back = ctx.frame[:3, :3].T @ (now[:3, 3] - target[:3, 3])
        waypoint[:3, 3] = target[:3, 3] + ctx.frame[:3, :3] @ np.array([min(back[0], 0.0), back[1], 0.0])
        ctl.set_hand_target(side, waypoint, stage.duration / 2)
        program.schedule.append((stage.duration / 2, partial(ctl.set_hand_target, side, target, stage.duration / 2)))
    grip = None if stage.grip is None else stage.grip.model_dump()
    ctx.memory.grasp = Grasped(half=half, yaw=yaw, width=stage.width, squeeze=stage.squeeze, grip=grip)
    ctx.memory.grip_depth.clear()  # a new grasp: its own squeeze first
    # The squeeze is the palm target inside the faces: the reference must lead the blocked palm
    # by the squeeze depth plus the arm's compliance, more than a lever press may.
    ctl.max_hand_lead = max(ctl.max_hand_lead, GRASP_HAND_LEAD)
    return program


def _grasp_memory(ctx: StageContext, stage: StageType) -> Grasped:
    if ctx.memory.grasp is None:
        raise ValueError(f"a {stage.type} stage needs a grasp stage before it (the palms hold nothing)")
    return ctx.memory.grasp


def _world_goal(ctl: WholeBodyController, side: Side, stage: StageType) -> np.ndarray:
    """A controlled hand's final target as a world pose (a trunk-frame one where the trunk is now)."""
    goal = ctl.hand_goal(side)  # the squeezing target, not where the compliant hand is
    if goal is None:
        raise ValueError(f"{stage.type}: the {side} hand holds nothing")
    return ctl.frame_pose("trunk") @ goal.pose if goal.frame == "trunk" else goal.pose


@stage_program("lift")
def lift(stage: Lift, ctx: StageContext) -> StageProgram:
    """Both hands move by the offset, keeping the squeeze."""
    ctl = ctx.controller
    _grasp_memory(ctx, stage)
    offset = ctx.frame[:3, :3] @ np.asarray(stage.offset, float)
    goals = []
    for side in HANDS:
        goal = _world_goal(ctl, side, stage)
        goal[:3, 3] += offset
        ctl.set_hand_target(side, goal, stage.duration)
        goals.append(goal[:3, 3])
    return StageProgram(stage.duration, extra_error=_midpoint_error(ctx, (goals[0] + goals[1]) / 2))


@stage_program("hold")
def hold(stage: Hold, ctx: StageContext) -> StageProgram:
    """The grasped object goes to `center`, palms upright and squeezing; a later `walk` with
    `carry: true` then keeps the hands fixed to the trunk."""
    ctl = ctx.controller
    memory = _grasp_memory(ctx, stage)
    center = ctx.to_world(stage.center)
    if stage.frame == "robot":
        center[2] = stage.center[2]
    for side, target in _grasp_targets(ctx, center, memory.half, memory.yaw).items():
        ctl.set_hand_target(side, target, stage.duration)
    return StageProgram(stage.duration, extra_error=_midpoint_error(ctx, center))


@stage_program("push")
def push(stage: Push, ctx: StageContext) -> StageProgram:
    """The paddle to the touch point, then along the push direction at `max_speed` at most.

    Only the position is controlled (the paddle's leading edge pushes): turning the palm to face
    the push direction swings the arm hard enough next to a door to topple the robot.
    """
    ctl = ctx.controller
    kind, side = _side(stage.effector, ctl)
    if kind != "hand":
        raise ValueError(f"push: {stage.effector!r} is not a hand")
    direction = ctx.frame[:3, :3] @ np.asarray(stage.direction, float)
    direction /= np.linalg.norm(direction)
    touch = ctx.to_world(stage.position) - PADDLE_HALF_WIDTH * direction
    end = touch + stage.distance * direction
    ctl.set_hand_target(side, touch, stage.duration, orientation=False)
    ctl.max_hand_lead = max(ctl.max_hand_lead, PUSH_HAND_LEAD)  # far reaches lag the reference
    travel = max(stage.distance / stage.max_speed, 0.05)
    program = StageProgram(stage.duration + travel, tracked=[(stage.effector, end)])
    program.schedule.append((stage.duration, lambda: ctl.set_hand_target(side, end, travel, orientation=False)))
    return program


@stage_program("turn_handle")
def turn_handle(stage: TurnHandle, ctx: StageContext) -> StageProgram:
    """The paddle's lower edge onto the lever from above, then down by `press` (0.1 m/s).

    Only the hand's position is controlled: turning the palm face-down takes the 7-DoF arm
    through large joint motions next to the door, and the edge presses the lever just as well.
    """
    ctl = ctx.controller
    kind, side = _side(stage.effector, ctl)
    if kind != "hand":
        raise ValueError(f"turn_handle: {stage.effector!r} is not a hand")
    lift = np.array([0.0, 0.0, PADDLE_HALF_LENGTH])
    above = ctx.to_world(stage.position) + lift
    pressed = above - np.array([0.0, 0.0, stage.press])
    ctl.set_hand_target(side, above, stage.duration, orientation=False)
    travel = max(stage.press / 0.1, 0.1)
    program = StageProgram(stage.duration + travel, tracked=[(stage.effector, pressed)])
    program.schedule.append((stage.duration, lambda: ctl.set_hand_target(side, pressed, travel, orientation=False)))
    return program


def _outward(ctx: StageContext) -> np.ndarray:
    """The left palm's outward direction (world; the right palm's is its opposite): the held
    object's grasp axis, or without a grasp the stage frame's y."""
    grasp = ctx.memory.grasp
    yaw = 0.0 if grasp is None else grasp.yaw
    return (ctx.frame[:3, :3] @ rpy_matrix(0.0, 0.0, yaw))[:, 1]


def _move_hands(
    ctl: WholeBodyController, moves: dict[Side, np.ndarray], duration: float, orientation: dict[Side, bool]
) -> None:
    for side, goal in moves.items():
        ctl.set_hand_target(side, goal, duration, orientation=orientation[side])


@stage_program("release")
def release(stage: Release, ctx: StageContext) -> StageProgram:
    """Each palm moves `open` away from the other (after a grasp: to `open` outside the face it
    squeezed), then by `retreat` (the left's y mirrored, so +y opens both), from where it is
    commanded (a free hand: where it is); then it lets go, or with `let_go: false` stays controlled
    there. A second release moves the palms again the same way."""
    ctl = ctx.controller
    sides: list[Side] = []
    for frame in stage.effectors:
        kind, side = _side(frame, ctl)
        if kind != "hand":
            raise ValueError(f"release: {frame!r} is not a hand")
        sides.append(side)
    outward = _outward(ctx)
    # after a grasp the commanded palm is `squeeze` inside the face it presses: `open` counts from the face
    grasp = ctx.memory.grasp
    opening = stage.open + (grasp.squeeze if grasp is not None and stage.open > 0 else 0.0)
    opened: dict[Side, np.ndarray] = {}
    retreated: dict[Side, np.ndarray] = {}
    # a hand keeps its orientation control: dropping it while squeezing jerks the arm and the object
    orientation: dict[Side, bool] = {}
    for side in sides:
        goal = ctl.hand_goal(side)
        orientation[side] = goal is not None and goal.orientation
        sign = 1.0 if side == "left" else -1.0
        now = ctl.frame_pose(getattr(ctl.description.hands, side))[:3, 3]  # the commanded pose
        opened[side] = now + sign * opening * outward
        retreat = np.asarray(stage.retreat, float) * ([1.0, -1.0, 1.0] if side == "left" else 1.0)
        retreated[side] = opened[side] + ctx.frame[:3, :3] @ retreat
    ctx.memory.grasp = None
    program = StageProgram(stage.duration)
    if stage.open > 0:  # outward first, then the retreat: a palm that rises while squeezing drags the object
        _move_hands(ctl, opened, stage.duration / 2, orientation)
        later = partial(_move_hands, ctl, retreated, stage.duration / 2, orientation)
        program.schedule.append((stage.duration / 2, later))
    else:
        _move_hands(ctl, retreated, stage.duration, orientation)
    if stage.let_go:

        def let_go() -> None:
            for side in sides:
                ctl.release_hand(side)

        program.schedule.append((stage.duration, let_go))
    return program


@stage_program("place")
def place(stage: Place, ctx: StageContext) -> StageProgram:
    """The held object down towards `center` (palms still squeezing) until it gets there or the
    support takes its weight; then both palms straight out from its faces, from where they are, to
    `open` outside them; then up by `lift`. The hands stay controlled there.

    Touchdown is sensed as the hands' load going (the momentum observer's vertical force on the
    robot rising past half the held weight): a box that slipped down in the palms meets the table
    above `center`, and palms lowered further pressed it into the table and pushed the robot over.
    The palms open about where they are, not about `center`: palms that lag their targets (at the
    edge of the reach) would otherwise drag the object towards it.
    """
    ctl = ctx.controller
    held = _grasp_memory(ctx, stage)
    center = ctx.to_world(stage.center)
    if stage.frame == "robot":
        center[2] = stage.center[2]  # height above the floor
    for side, target in _grasp_targets(ctx, center, held.half, held.yaw).items():
        ctl.set_hand_target(side, target, stage.duration)
    hands = ctl.description.hands
    program = StageProgram(stage.duration + 2 * stage.open_duration)
    outside = held.half + held.squeeze + stage.open  # the palm targets squeeze inside the faces

    def raised(middle: np.ndarray) -> dict[Side, np.ndarray]:
        targets = _grasp_targets(ctx, middle + [0.0, 0.0, stage.lift], outside, held.yaw)
        program.tracked[:] = [(hands.left, targets["left"][:3, 3]), (hands.right, targets["right"][:3, 3])]
        return targets

    def move(targets: dict[Side, np.ndarray]) -> None:
        for side, target in targets.items():
            ctl.set_hand_target(side, target, stage.open_duration)

    def open_here(now: float) -> None:
        middle = (ctx.measure(hands.left)[:3, 3] + ctx.measure(hands.right)[:3, 3]) / 2
        move(_grasp_targets(ctx, middle, outside, held.yaw))
        program.schedule[:] = [(now + stage.open_duration, partial(move, raised(middle)))]

    raised(center)  # until the palms open: where they would end after lowering all the way
    program.schedule.append((stage.duration, partial(open_here, stage.duration)))
    load = -float(ctl.external_force()[2])  # N the hands carry (the observer sees the held weight)
    lowering = load >= 5.0  # with no weight in the hands there is none to lose: lower all the way
    supported_since: list[float] = []

    def watch(elapsed: float) -> None:
        nonlocal lowering
        if not lowering or elapsed >= stage.duration:
            return
        if -float(ctl.external_force()[2]) > 0.5 * load:
            supported_since.clear()
            return
        supported_since.append(elapsed)
        if elapsed - supported_since[0] >= 0.02:  # for a few ticks: not a jolt of the lowering
            lowering = False
            open_here(elapsed)

    program.watch = watch
    ctx.memory.grasp = None  # once this stage has started the palms hold nothing for the stages after it
    return program
