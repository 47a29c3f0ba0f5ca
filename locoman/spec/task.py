"""The task file as one model: `TaskSpec`, assembled from the registries.

The models that depend on registries (stages, conditions, rewards, props) are built on demand
and cached until a registry changes, so a stage type registered by a user's package shows up in
validation and in `locoman schema` with no extra work.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Any, Union

from pydantic import Field, create_model, field_validator

from locoman.fsm.graph import StageGraph, StageNode
from locoman.fsm.graph import Transition as GraphEdge
from locoman.spec.base import (
    Distribution,
    FrameRef,
    Identifier,
    JointAngles,
    PositiveReal,
    Real,
    SpecModel,
    StageRef,
    Vec2,
    Vec3,
)
from locoman.spec.conditions import condition_model, describe
from locoman.spec.observation import Observation
from locoman.spec.registry import cached_on_registries
from locoman.spec.rewards import reward_model
from locoman.spec.scene import prop_union
from locoman.spec.stages import StageType, stage_types
from locoman.spec.training import TrainingSpec


class ActionTerm(SpecModel):
    """How action components move one target component: `δw = clip(scale * a[dims], clip)`."""

    dims: Annotated[int, Field(ge=0)] | Annotated[list[Annotated[int, Field(ge=0)]], Field(min_length=1)] = Field(
        description="index (or indices, one per component) into the action vector"
    )
    scale: PositiveReal | Annotated[list[PositiveReal], Field(min_length=1)] = Field(
        description="target change at action +1 (per component or one for all), in the target's unit"
    )
    clip: Vec2 | None = Field(None, description="bounds of the target change [low, high]")

    @field_validator("clip")
    @classmethod
    def _ordered(cls, clip: list[float] | None) -> list[float] | None:
        if clip is not None and clip[0] > clip[1]:
            raise ValueError(f"clip low ({clip[0]}) is above high ({clip[1]})")
        return clip

    def dim_list(self) -> list[int]:
        return [self.dims] if isinstance(self.dims, int) else list(self.dims)

    def scale_list(self, size: int) -> list[float]:
        return [self.scale] * size if isinstance(self.scale, float) else list(self.scale)


class RobotStart(SpecModel):
    position: Vec2 = Field(
        [0.0, 0.0],
        description="where the trunk (pelvis) stands, x y on the floor, m; the feet's midpoint, the start "
        "frame's origin, is a few cm ahead of it (bhr10: 4 cm)",
    )
    yaw_deg: Real = Field(0.0, description="heading, degrees (0: facing +x)")
    posture: Annotated[str, Field(pattern="^default$")] | JointAngles = Field(
        "default", description="'default' (the robot's) or joint angles in degrees"
    )


class RobotSpec(SpecModel):
    name: Identifier = Field("bhr10", description="a folder under robots/ (or $LOCOMAN_ROBOT_PATH)")
    start: RobotStart = Field(RobotStart(), description="where and how the robot stands at t = 0")


class Disturbance(SpecModel):
    """An external push applied to a robot frame during the episode (a lateral shove, say)."""

    at: Annotated[float, Field(ge=0, allow_inf_nan=False)] = Field(description="s after the episode starts")
    frame: FrameRef = "trunk"
    force: Vec3 = Field(description="N, world frame")
    duration: PositiveReal = Field(0.1, description="s")


class Episode(SpecModel):
    max_time: PositiveReal = Field(120.0, description="simulated seconds before truncation")
    max_stages: Annotated[int, Field(ge=1)] = Field(200, description="stage steps before truncation")


@cached_on_registries
def stage_model_map() -> dict[str, type[SpecModel]]:
    """The full stage model of every registered stage type (type-specific targets + FSM fields)."""
    Condition = condition_model()
    Reward = reward_model()
    transition = create_model(
        "Transition",
        __base__=SpecModel,
        to=(StageRef, Field(description="the next stage")),
        when=(Condition | None, Field(None, description="taken when this holds; omitted: always")),
    )
    common: dict[str, Any] = {
        "base": (str | None, Field(None, description="inherit fields from a template or stage")),
        "description": (str, ""),
        "action": (
            dict[str, ActionTerm],
            Field(default_factory=dict, description="target component (`position`, `position.z`) -> action term"),
        ),
        "done": (
            Condition | None,
            Field(None, description="completion condition; default: converged 0.01 or timeout (duration + 3 s)"),
        ),
        "next": (
            StageRef | Annotated[list[transition], Field(min_length=1)] | None,
            Field(
                None,
                description="next stage, or transitions tried in order when the stage is "
                "done; omitted: the following stage in the file",
            ),
        ),
        "terminal": (bool, Field(False, description="the FSM ends when this stage is done")),
        "reward": (Reward | None, Field(None, description="reward terms of this stage")),
        "midway_init": (bool, Field(False, description="a stable stage where episodes may start (§4.2)")),
    }
    models: dict[str, type[SpecModel]] = {}
    for name, stage_type in stage_types.items():
        title = "".join(part.title() for part in name.split("_")) + "Stage"
        models[name] = create_model(title, __base__=stage_type, **common)
        models[name].__doc__ = stage_type.__doc__
    return models


def stage_union() -> Any:
    models = tuple(stage_model_map().values())
    return Annotated[Union[models], Field(discriminator="type")]  # noqa: UP007 - a runtime tuple


@cached_on_registries
def task_model() -> type[SpecModel]:
    """The `TaskSpec` model over the registries as they are now."""
    Condition = condition_model()
    # the registries' unions, as runtime types (mypy sees only `Any`)
    prop: Any = prop_union()
    stage: Any = stage_union()
    fields: dict[str, Any] = {
        "task": (Identifier, Field(description="task name")),
        "description": (str, Field("", description="free text")),
        "robot": (RobotSpec, Field(RobotSpec(), description="the robot and where it starts")),
        "scene": (dict[Identifier, prop], Field(default_factory=dict, description="props by name")),
        "randomize": (
            dict[str, Distribution],
            Field(default_factory=dict, description="dotted parameter path (`scene.box.mass`) -> distribution"),
        ),
        "observation": (Observation, Field(Observation(), description="what the policy sees after each stage")),
        "action_size": (
            Annotated[int, Field(ge=0, le=256)],
            Field(0, description="length of the policy's action vector"),
        ),
        "initial": (StageRef | None, Field(None, description="first stage; omitted: the first in the file")),
        "templates": (
            dict[Identifier, dict[str, Any]],
            Field(default_factory=dict, description="partial stage definitions that stages inherit with `base:`"),
        ),
        "stages": (
            Annotated[dict[Identifier, stage], Field(min_length=1)],
            Field(description="the FSM's stages, in order"),
        ),
        "success": (Condition, Field(description="the task is done well (checked when the FSM ends)")),
        "failure": (
            Condition,
            Field(
                {"fallen": {}}, validate_default=True, description="the episode ends in failure as soon as this holds"
            ),
        ),
        "disturbances": (
            list[Disturbance],
            Field(default_factory=list, description="external pushes on the robot during the episode"),
        ),
        "episode": (Episode, Field(Episode(), description="truncation limits")),
        "training": (TrainingSpec, Field(default_factory=TrainingSpec, description="D4PG settings (training.md)")),
    }
    model = create_model("TaskSpec", __base__=TaskSpecBase, **fields)
    model.__doc__ = "A locoman task: a humanoid loco-manipulation FSM."
    return model


class TaskSpecBase(SpecModel):
    """Methods of the assembled TaskSpec."""

    if TYPE_CHECKING:  # fields of the assembled model (`task_model`) that the methods read
        task: str
        initial: str | None
        stages: dict[str, Any]

    def initial_stage(self) -> str:
        return self.initial or next(iter(self.stages))

    def transitions(self, name: str) -> list[tuple[str, Any]]:
        """(target, condition or None) pairs leaving stage `name`, in the order they are tried."""
        stages = self.stages
        stage = stages[name]
        if stage.terminal:
            return []
        if stage.next is None:
            names = list(stages)
            index = names.index(name)
            return [(names[index + 1], None)] if index + 1 < len(names) else []
        if isinstance(stage.next, str):
            return [(stage.next, None)]
        return [(t.to, t.when) for t in stage.next]

    def stage_action_size(self, name: str) -> int:
        stage = self.stages[name]
        dims = [d for term in stage.action.values() for d in term.dim_list()]
        return max(dims) + 1 if dims else 0

    def stage_graph(self) -> StageGraph:
        nodes = []
        edges = []
        for name, stage in self.stages.items():
            dims = sorted({d for term in stage.action.values() for d in term.dim_list()})
            nodes.append(
                StageNode(
                    name=name,
                    task_type=stage.type,
                    terminal=stage.terminal,
                    midway_init=stage.midway_init,
                    action_dims=tuple(dims),
                    summary=summarise_targets(stage),
                    done=describe_done(stage),
                )
            )
            for target, when in self.transitions(name):
                edges.append(GraphEdge(name, target, describe(when) if when is not None else ""))
        return StageGraph(self.task, self.initial_stage(), nodes, edges)


def summarise_targets(stage: StageType) -> str:
    parts = []
    for field in stage.targets:
        value = getattr(stage, field)
        if value is None:
            continue
        if isinstance(value, list):
            shown = "[" + ", ".join(f"{v:g}" for v in value) + "]"
        elif isinstance(value, dict):
            shown = "{" + ", ".join(f"{k}: {v:g}" for k, v in value.items()) + "}"
        else:
            shown = f"{value:g}"
        parts.append(f"{field}={shown}")
    return "; ".join(parts)


def describe_done(stage: Any) -> str:
    if stage.done is None:
        return f"converged 0.01 or timeout {stage.default_duration() + 3:g}"
    return describe(stage.done)
