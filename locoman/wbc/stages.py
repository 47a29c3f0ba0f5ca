"""Stage task types compiled into whole-body-controller targets.

Every stage type the language registers (`locoman.spec.stages.stage_types`) has a program here,
registered under the same name: `start(stage, ctx)` turns the stage's targets `w` (already
adjusted by the policy's action) into controller targets and contacts, and returns a
`StageProgram` that reports its tracking error (for the `converged` predicate).

Positions in a stage are in its frame: `robot` (the floor between the feet when the stage starts,
x forward along the feet's mean heading) or `world`. `StageContext.to_world` maps them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from locoman.spec.stages import stage_types
from locoman.wbc.controller import WholeBodyController, pose, rpy_matrix


@dataclass
class StageContext:
    """What a stage program needs: the controller, the measured state and the stage's frame."""

    controller: WholeBodyController
    state: Any
    #: 4x4 pose of the stage's frame in the world (robot frame at stage start, or identity).
    frame: np.ndarray
    #: Palm poses read from physics, by frame name (for error measurement).
    measure: Callable[[str], np.ndarray]
    #: The grasp in progress, kept between stages (centre in world, width, yaw), or None.
    grasp: dict[str, Any] | None = None

    def to_world(self, position) -> np.ndarray:
        return (self.frame @ np.r_[np.asarray(position, float), 1.0])[:3]

    def rotation_to_world(self, rpy_deg) -> np.ndarray:
        return self.frame[:3, :3] @ rpy_matrix(*np.radians(np.asarray(rpy_deg, float)))


@dataclass
class StageProgram:
    """A started stage: its duration and how far the robot is from its targets."""

    duration: float
    #: (frame name, world position) pairs whose tracking error `converged` measures.
    tracked: list[tuple[str, np.ndarray]] = field(default_factory=list)
    #: Extra error source (e.g. the CoM), returning metres.
    extra_error: Callable[[Any], float] | None = None

    def error(self, ctx: StageContext) -> float:
        errors = [float(np.linalg.norm(ctx.measure(frame)[:3, 3] - target)) for frame, target in self.tracked]
        if self.extra_error is not None:
            errors.append(self.extra_error(ctx.state))
        return max(errors, default=0.0)


Program = Callable[[Any, StageContext], StageProgram]
stage_programs: dict[str, Program] = {}


def stage_program(name: str) -> Callable[[Program], Program]:
    """Register the program of the stage type `name` (it must be a registered stage type)."""

    def decorate(function: Program) -> Program:
        if name not in stage_types:
            raise ValueError(f"no stage type {name!r} is registered in the task language")
        stage_programs[name] = function
        return function

    return decorate


def start_stage(stage: Any, ctx: StageContext) -> StageProgram:
    try:
        program = stage_programs[stage.type]
    except KeyError:
        raise NotImplementedError(f"stage type {stage.type!r} has no controller program") from None
    return program(stage, ctx)


def stance_frame(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """The robot frame: on the floor midway between the feet, x along their mean heading."""
    middle = (left[:3, 3] + right[:3, 3]) / 2
    yaw = math.atan2(left[1, 0] + right[1, 0], left[0, 0] + right[0, 0])
    return pose([middle[0], middle[1], 0.0], rpy_matrix(0.0, 0.0, yaw))


def _side(frame: str, ctl: WholeBodyController) -> tuple[str, str]:
    """('hand'|'foot', 'left'|'right') of a robot frame used as an effector."""
    d = ctl.description
    for kind in ("hands", "feet", "palms"):
        sides = getattr(d, kind)
        for side in ("left", "right"):
            if getattr(sides, side) == frame:
                return ("foot" if kind == "feet" else "hand"), side
    raise ValueError(f"{frame!r} is not a hand or a foot of {d.name}")


def _com_error(ctl: WholeBodyController, target: np.ndarray) -> Callable[[Any], float]:
    return lambda state: float(np.linalg.norm(np.asarray(state.com)[:2] - target[:2]))


# --- the built-in stage types -------------------------------------------------------------------


@stage_program("posture")
def posture(stage: Any, ctx: StageContext) -> StageProgram:
    ctl = ctx.controller
    angles = ctl.description.default_posture()
    angles.update({joint: math.radians(value) for joint, value in stage.joints_deg.items()})
    ctl.set_posture(angles, stage.duration)
    return StageProgram(stage.duration)


@stage_program("com_shift")
def com_shift(stage: Any, ctx: StageContext) -> StageProgram:
    ctl = ctx.controller
    target = ctx.to_world(stage.position)
    if stage.frame == "robot":
        target[2] = stage.position[2]  # height above the floor
    ctl.set_com_target(target, stage.duration)
    return StageProgram(stage.duration, extra_error=_com_error(ctl, target))


@stage_program("reach")
def reach(stage: Any, ctx: StageContext) -> StageProgram:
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


def footsteps(dx: float, dy: float, dtheta: float, stage: Any) -> int:
    """How many steps a walk of (dx, dy, dθ) needs within the stage's per-step limits."""
    return max(1, math.ceil(abs(dx) / stage.max_step_length - 1e-9),
               math.ceil(abs(dy) / stage.max_step_width - 1e-9),
               math.ceil(abs(math.degrees(dtheta)) / stage.max_step_turn_deg - 1e-9))


def _walk(ctx: StageContext, stage: Any, dx: float, dy: float, dtheta: float, steps: int) -> StageProgram:
    ctl = ctx.controller
    # the language's ratio is a fraction of the whole step; PlaCo's is relative to single support
    ratio = stage.double_support_ratio
    ctl.walk_parameters.single_support_duration = stage.step_duration * (1 - ratio)
    ctl.walk_parameters.double_support_ratio = ratio / (1 - ratio)
    ctl.walk_parameters.foot_height = stage.step_height
    if stage.carry:
        for side in ("left", "right"):
            if ctl.hand_target(side) is not None:
                hand = getattr(ctl.description.hands, side)
                T = np.linalg.inv(ctl.frame_pose("trunk")) @ ctl.frame_pose(hand)
                ctl.set_hand_target(side, T, 0.01, frame="trunk")
    duration = ctl.walk(dx / steps, dy / steps, dtheta / steps, steps)
    return StageProgram(duration)


@stage_program("walk")
def walk(stage: Any, ctx: StageContext) -> StageProgram:
    dtheta = math.radians(stage.dtheta_deg)
    steps = footsteps(stage.dx, stage.dy, dtheta, stage)
    return _walk(ctx, stage, stage.dx, stage.dy, dtheta, steps)


@stage_program("step")
def step(stage: Any, ctx: StageContext) -> StageProgram:
    return _walk(ctx, stage, stage.dx, stage.dy, math.radians(stage.dtheta_deg), 1)
