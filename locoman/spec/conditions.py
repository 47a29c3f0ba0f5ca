"""Conditions: n-ary `all` / `any` / `not` over registered predicates.

A condition is a mapping with exactly one key: `all: [...]`, `any: [...]`, `not: {...}`, or a
predicate name with its parameters. A predicate without parameters may be written bare
(`fallen`), one with a single main parameter with it (`timeout: 2.0`). Predicates declare where
they make sense: `stage` conditions (completion, transitions) see the running stage; `task`
conditions (success, failure) see the whole episode.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, ForwardRef, Literal, Self, TypeVar

from pydantic import Field, create_model, model_validator

from locoman.spec.base import (
    BoxRef,
    DoorRef,
    FootRef,
    FrameRef,
    NonNegativeReal,
    PositiveReal,
    PropRef,
    Real,
    SpecModel,
    StageRef,
    SupportRef,
    Vec3,
)
from locoman.spec.registry import Registry, cached_on_registries

Scope = Literal["stage", "task"]


@dataclass(frozen=True)
class PredicateType:
    name: str
    params: type[SpecModel]
    scopes: frozenset[str]
    #: The parameter a bare scalar stands for (`timeout: 2.0` means `timeout: {seconds: 2.0}`).
    shorthand: str | None
    description: str


predicates: Registry[PredicateType] = Registry("predicate")


Params = TypeVar("Params", bound=SpecModel)


def register_predicate(
    name: str, *, scopes: tuple[Scope, ...], shorthand: str | None = None
) -> Callable[[type[Params]], type[Params]]:
    """Register a predicate's parameter model under `name` (use as a class decorator)."""

    def decorate(params: type[Params]) -> type[Params]:
        description = (params.__doc__ or name).strip().splitlines()[0]
        predicates.add(name, PredicateType(name, params, frozenset(scopes), shorthand, description))
        return params

    return decorate


# --- the built-in predicates -------------------------------------------------------------------


@register_predicate("timeout", scopes=("stage",), shorthand="seconds")
class Timeout(SpecModel):
    """The stage has run for `seconds` of simulated time."""

    seconds: PositiveReal = Field(description="seconds since the stage started")


@register_predicate("converged", scopes=("stage",), shorthand="tolerance")
class Converged(SpecModel):
    """The stage's interpolated targets are reached and every tracked target is within tolerance."""

    tolerance: PositiveReal = Field(0.01, description="tracking error, metres (radians for angles)")
    settle: NonNegativeReal = Field(0.0, description="seconds the error must stay below tolerance")


@register_predicate("contact", scopes=("stage", "task"))
class Contact(SpecModel):
    """A robot frame's body touches a prop (or anything, without `prop`) with at least `min_force`."""

    effector: FrameRef
    prop: PropRef | None = Field(None, description="the prop touched; omitted: anything")
    min_force: NonNegativeReal = Field(1.0, description="normal force, N")


@register_predicate("force", scopes=("stage", "task"))
class Force(SpecModel):
    """The contact force on a robot frame (feet: the force/torque sensor) is within bounds."""

    effector: FootRef = Field(description="a sole: only the feet carry force/torque sensors")
    axis: Literal["x", "y", "z", "norm"] = Field("norm", description="component, in the world frame")
    min: Real | None = Field(None, description="N")
    max: Real | None = Field(None, description="N")

    @model_validator(mode="after")
    def _bounded(self) -> Force:
        _check_bounds(self.min, self.max)
        return self


def _check_bounds(low: float | None, high: float | None) -> None:
    if low is None and high is None:
        raise ValueError("give 'min', 'max' or both")
    if low is not None and high is not None and low > high:
        raise ValueError(f"min ({low}) is larger than max ({high})")


@register_predicate("fallen", scopes=("stage", "task"))
class Fallen(SpecModel):
    """The trunk is lower than `min_height` or tilted more than `max_tilt_deg`."""

    min_height: PositiveReal = Field(0.45, description="trunk (pelvis) height above the floor, m")
    max_tilt_deg: PositiveReal = Field(45.0, le=90, description="trunk tilt from vertical, degrees")


@register_predicate("elapsed", scopes=("task",), shorthand="seconds")
class Elapsed(SpecModel):
    """The episode has run for `seconds` of simulated time."""

    seconds: PositiveReal


@register_predicate("stage_reached", scopes=("task",), shorthand="stage")
class StageReached(SpecModel):
    """The FSM has started `stage` in this episode."""

    stage: StageRef


@register_predicate("door_angle", scopes=("stage", "task"))
class DoorAngle(SpecModel):
    """The door leaf's hinge angle (opening direction positive) is within bounds."""

    prop: DoorRef = "door"
    min_deg: Real | None = None
    max_deg: Real | None = None


@register_predicate("handle_angle", scopes=("stage", "task"))
class HandleAngle(SpecModel):
    """The door's lever handle is pressed at least `min_deg` (past it the latch releases)."""

    prop: DoorRef = "door"
    min_deg: Real


@register_predicate("lifted", scopes=("stage", "task"))
class Lifted(SpecModel):
    """A prop's lowest point is at least `min_height` above where it rested at the episode start."""

    prop: BoxRef
    min_height: NonNegativeReal = Field(0.05, description="m")


@register_predicate("held", scopes=("stage", "task"))
class Held(SpecModel):
    """The robot alone carries a prop: it touches the robot (palms, arms, torso) and nothing else."""

    prop: PropRef
    min_force: NonNegativeReal = Field(5.0, description="total normal force from the robot, N")


@register_predicate("dropped", scopes=("stage", "task"))
class Dropped(SpecModel):
    """A prop that had been lifted touches the floor, or fell more than `max_drop` after the robot let go of it."""

    prop: BoxRef
    max_drop: PositiveReal = Field(
        0.15, description="m below where the robot last held it (lowering it while held is no drop)"
    )


@register_predicate("distance", scopes=("stage", "task"))
class Distance(SpecModel):
    """The horizontal distance between the robot's trunk (or prop `to`) and a prop is within bounds."""

    prop: PropRef
    to: PropRef | None = Field(
        None, description="a second prop (or part): the distance between the two; omitted: from the trunk"
    )
    min: NonNegativeReal | None = Field(None, description="m")
    max: NonNegativeReal | None = Field(None, description="m")

    @model_validator(mode="after")
    def _two_props(self) -> Distance:
        if self.to == self.prop:
            raise ValueError(f"'to' names the same prop as 'prop' ({self.prop!r}): the distance is always 0")
        return self


@register_predicate("displaced", scopes=("stage", "task"))
class Displaced(SpecModel):
    """A prop's centre has moved from where it was at the episode start by `min` to `max` metres."""

    prop: BoxRef
    axis: Literal["xyz", "xy", "x", "y", "z"] = Field(
        "xyz",
        description="xyz: the length of the displacement; xy: its horizontal length; x, y, z: its signed "
        "component along an axis of the episode's start frame (z up)",
    )
    min: Real | None = Field(None, description="m")
    max: Real | None = Field(None, description="m")

    @model_validator(mode="after")
    def _bounded(self) -> Displaced:
        _check_bounds(self.min, self.max)
        return self


@register_predicate("rests_on", scopes=("stage", "task"))
class RestsOn(SpecModel):
    """A prop rests on another's top: it touches it with at least `min_force`, its centre over the top, its bottom not below it."""

    prop: BoxRef
    on: SupportRef = Field(description="the support: a table, a shelf or a box")
    min_force: NonNegativeReal = Field(1.0, description="normal force between the two, N")

    @model_validator(mode="after")
    def _two_props(self) -> RestsOn:
        if self.on == self.prop:
            raise ValueError(f"a prop cannot rest on itself ({self.prop!r})")
        return self


@register_predicate("latched", scopes=("stage", "task"), shorthand="prop")
class Latched(SpecModel):
    """The door's latch holds it shut: the handle is below its release angle and the leaf closed (`not: latched`: released)."""

    prop: DoorRef = "door"


@register_predicate("was_held", scopes=("stage", "task"))
class WasHeld(Held):
    """The robot alone carried a prop (as `held`) at some control tick of this episode so far."""


@register_predicate("past", scopes=("stage", "task"))
class Past(SpecModel):
    """The robot's trunk is at least `min_distance` beyond a prop's plane (a door's closed leaf)."""

    prop: DoorRef
    min_distance: Real = Field(0.3, description="m, along the prop's outward normal")


@register_predicate("moved", scopes=("stage", "task"))
class Moved(SpecModel):
    """The trunk has moved along an axis of the episode's start frame by at least `min` (m) since t = 0."""

    axis: Literal["x", "y"] = "x"
    min: Real | None = Field(None, description="m")
    max: Real | None = Field(None, description="m")


@register_predicate("turned", scopes=("stage", "task"))
class Turned(SpecModel):
    """The trunk's yaw has changed since the episode start by at least `min_deg` (signed: left +)."""

    min_deg: Real | None = None
    max_deg: Real | None = None


@register_predicate("effector_at", scopes=("stage", "task"))
class EffectorAt(SpecModel):
    """A robot frame is within `tolerance` of a position in the episode's start frame."""

    effector: FrameRef
    position: Vec3 = Field(description="m, in the episode's start frame (robot frame at t = 0)")
    tolerance: PositiveReal = Field(0.02, description="m")


# --- the condition model, built from the registry ---------------------------------------------

LOGIC_KEYS = ("all", "any", "not")


def _leaf_field(predicate: PredicateType) -> Any:
    params = predicate.params

    def normalise(value: Any) -> Any:
        if value is None or value is True:
            return {}
        if predicate.shorthand is not None and not isinstance(value, dict):
            return {predicate.shorthand: value}
        return value

    from typing import Annotated

    from pydantic import BeforeValidator

    if predicate.shorthand is None:
        return Annotated[params | None, BeforeValidator(normalise)]
    # The scalar member documents the shorthand in the JSON Schema; `normalise` has already
    # turned a scalar into the parameter mapping by the time the union is tried.
    scalar = params.model_fields[predicate.shorthand].annotation
    return Annotated[params | scalar | None, BeforeValidator(normalise)]


def _bare_names(value: Any) -> Any:
    """`fallen` (a bare predicate name) means `{fallen: {}}`."""
    if isinstance(value, str):
        return {value: None}
    return value


class _ConditionBase(SpecModel):
    """The checks of the `Condition` model (its fields come from the predicate registry)."""

    @model_validator(mode="before")
    @classmethod
    def _bare(cls, value: Any) -> Any:
        return _bare_names(value)

    @model_validator(mode="after")
    def _one(self) -> Self:
        given = list(self.model_fields_set)
        if len(given) != 1:
            keys = ", ".join(sorted(type(self).model_fields[n].alias or n for n in given)) or "none"
            raise ValueError(f"a condition has exactly one key (all, any, not or a predicate); got {keys}")
        (name,) = given
        if getattr(self, name) is None:
            key = type(self).model_fields[name].alias
            raise ValueError(f"'{key}' needs {'a condition' if key == 'not' else 'a list of conditions'}, got null")
        return self


@cached_on_registries
def condition_model() -> type[SpecModel]:
    """The `Condition` model over the predicates registered now."""
    # The model is recursive: its logic keys hold conditions, a reference resolved by `model_rebuild`.
    condition: Any = ForwardRef("Condition")
    fields: dict[str, Any] = {
        "all_": (
            list[condition] | None,
            Field(None, alias="all", min_length=1, description="every condition holds"),
        ),
        "any_": (
            list[condition] | None,
            Field(None, alias="any", min_length=1, description="at least one condition holds"),
        ),
        "not_": (condition | None, Field(None, alias="not", description="the condition fails")),
    }
    for name, predicate in predicates.items():
        fields[name] = (_leaf_field(predicate), Field(None, description=predicate.description))

    model = create_model("Condition", __base__=_ConditionBase, **fields)
    model.__doc__ = f"A condition: exactly one of `all`, `any`, `not` or a predicate ({', '.join(predicates.names())})."
    model.model_rebuild(_types_namespace={"Condition": model})
    return model


def condition_key(condition: Any) -> str:
    """The one key of a validated condition: 'all', 'any', 'not' or a predicate name."""
    (name,) = condition.model_fields_set
    return type(condition).model_fields[name].alias or name


def condition_value(condition: Any) -> Any:
    (name,) = condition.model_fields_set
    return getattr(condition, name)


def iter_predicates(condition: Any) -> Iterator[tuple[str, Any]]:
    """Yield (predicate name, params) for every leaf of a validated condition."""
    key = condition_key(condition)
    value = condition_value(condition)
    if key in ("all", "any"):
        for child in value:
            yield from iter_predicates(child)
    elif key == "not":
        yield from iter_predicates(value)
    else:
        yield key, value


def describe(condition: Any) -> str:
    """A short human-readable rendering ('converged 0.01 or timeout 2 s')."""
    key = condition_key(condition)
    value = condition_value(condition)
    if key == "all":
        return " and ".join(_group(describe(c), c) for c in value)
    if key == "any":
        return " or ".join(_group(describe(c), c) for c in value)
    if key == "not":
        return f"not {_group(describe(value), value)}"
    predicate = predicates.get(key)
    params = value.model_dump(exclude_defaults=True)
    if predicate.shorthand and set(params) <= {predicate.shorthand}:
        shown = params.get(predicate.shorthand, getattr(value, predicate.shorthand))
        return f"{key} {_fmt(shown)}"
    if not params:
        return key
    return f"{key}(" + ", ".join(f"{k}={_fmt(v)}" for k, v in params.items()) + ")"


def _group(text: str, condition: Any) -> str:
    return f"({text})" if condition_key(condition) in ("all", "any") else text


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)
