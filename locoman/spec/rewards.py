"""Reward terms: registered, parameterised, weighted.

A stage's `reward:` is a mapping from term name to the term's parameters; every term has a
`weight`. The reward of an RL step (one stage) is the weighted sum of its terms, evaluated when
the stage ends (paper §3.2: each stage has its own reward function).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, Literal, TypeVar

from pydantic import Field, create_model

from locoman.spec.base import (
    BoxRef,
    DoorRef,
    FrameRef,
    HandRef,
    NonNegativeReal,
    PositiveReal,
    PropRef,
    Real,
    SpecModel,
    Vec2,
    Vec3,
)
from locoman.spec.registry import Registry, cached_on_registries


class RewardTerm(SpecModel):
    """Parameters every reward term has."""

    weight: Real = Field(1.0, description="multiplies the term's value")


@dataclass(frozen=True)
class RewardTermType:
    name: str
    params: type[RewardTerm]
    description: str
    unit: str
    #: the range of the term's value (before its weight) that episodes reach in practice
    bounds: tuple[float, float] = (-1.0, 1.0)
    #: an event that can happen at most once per episode (a fall, the success check)
    once: bool = False


reward_terms: Registry[RewardTermType] = Registry("reward term")


Params = TypeVar("Params", bound=RewardTerm)


def register_reward_term(
    name: str, *, unit: str, bounds: tuple[float, float] = (-1.0, 1.0), once: bool = False
) -> Callable[[type[Params]], type[Params]]:
    """Register a reward term's parameter model (a subclass of RewardTerm) under `name`.

    `bounds`: the range of the term's value per stage (before the weight) that episodes reach in
    practice; `once`: the term can be non-zero in one stage of an episode only. Together they give
    the range of a task's returns (`return_bounds`), from which training derives its critic support.
    """

    def decorate(params: type[Params]) -> type[Params]:
        if not issubclass(params, RewardTerm):
            raise TypeError(f"reward term {name!r}: parameters must subclass RewardTerm")
        description = (params.__doc__ or name).strip().splitlines()[0]
        reward_terms.add(
            name, RewardTermType(name, params, description, unit, (float(bounds[0]), float(bounds[1])), once)
        )
        return params

    return decorate


@register_reward_term("stage_done", unit="1", bounds=(0.0, 1.0))
class StageDone(RewardTerm):
    """1 when the stage ends by its completion condition before its timeout, else 0."""


@register_reward_term("success", unit="1", bounds=(0.0, 1.0), once=True)
class Success(RewardTerm):
    """1 when the task's success condition holds at the end of this stage, else 0."""


@register_reward_term("fall", unit="1", bounds=(0.0, 1.0), once=True)
class Fall(RewardTerm):
    """1 when the robot has fallen by the end of this stage (use a negative weight)."""


@register_reward_term("hand_to", unit="m", bounds=(0.0, 1.5))
class HandTo(RewardTerm):
    """Distance from a robot frame to a prop (plus an offset) at the end of the stage."""

    effector: FrameRef
    target: PropRef
    offset: Vec3 = Field([0.0, 0.0, 0.0], description="m, in the prop's frame")


@register_reward_term("stance_to", unit="m", bounds=(0.0, 2.0))
class StanceTo(RewardTerm):
    """How far the robot stands from a place next to a prop at the end of the stage: the planar distance of the floor between the feet from the prop (plus an offset), plus `yaw_weight` m per radian of heading error."""

    target: PropRef
    offset: Vec2 = Field([0.0, 0.0], description="m, along the scene's x and y axes, from the prop")
    heading_deg: Real | None = Field(
        None, description="the heading wanted, degrees in the scene's frame (0: along +x); omitted: any heading"
    )
    yaw_weight: NonNegativeReal = Field(0.5, description="m of distance per radian of heading error")


@register_reward_term("prop_height", unit="m", bounds=(-0.5, 0.5))
class PropHeight(RewardTerm):
    """Height gained by a prop during the stage."""

    prop: BoxRef


@register_reward_term("grip", unit="1", bounds=(0.0, 1.0))
class Grip(RewardTerm):
    """How firmly the hands squeeze a prop at the end of the stage: the normal force of the hand that presses it least, as a share of `max_force` (at most 1)."""

    prop: PropRef
    hands: list[HandRef] = Field(["left_hand", "right_hand"], min_length=1, description="the hands that must press it")
    max_force: PositiveReal = Field(60.0, description="N: a hand pressing this hard counts as a full grip")


@register_reward_term("door_opening", unit="rad", bounds=(-0.5, 1.6))
class DoorOpening(RewardTerm):
    """Door-leaf angle gained during the stage."""

    prop: DoorRef = "door"


@register_reward_term("progress", unit="m", bounds=(-1.0, 1.0))
class Progress(RewardTerm):
    """Trunk displacement during the stage along an axis of the episode's start frame (or away from a prop)."""

    axis: Literal["x", "y"] = "x"
    target: PropRef | None = Field(
        None, description="measure the horizontal distance gained away from this prop instead of along `axis`"
    )


@register_reward_term("upright", unit="1", bounds=(-1.0, 1.0))
class Upright(RewardTerm):
    """Cosine of the trunk's tilt at the end of the stage (1 = upright)."""


@register_reward_term("time", unit="s", bounds=(0.0, 10.0))
class Time(RewardTerm):
    """Simulated seconds the stage took (use a negative weight)."""


@register_reward_term("com_margin", unit="m", bounds=(0.0, 0.3))
class ComMargin(RewardTerm):
    """Horizontal distance of the CoM from the support-polygon centre at the end of the stage."""

    scale: PositiveReal = Field(1.0, description="divides the distance")


@cached_on_registries
def reward_model() -> type[SpecModel]:
    """The `Reward` model: one optional field per registered term."""
    fields: dict[str, Any] = {
        name: (term.params | None, Field(None, description=f"{term.description} [{term.unit}]"))
        for name, term in reward_terms.items()
    }
    model = create_model("Reward", __base__=SpecModel, **fields)
    model.__doc__ = "Weighted reward terms of one stage: " + ", ".join(reward_terms.names()) + "."
    return model


def iter_terms(reward: Any) -> Iterator[tuple[str, RewardTerm]]:
    """Yield (term name, params) for the terms a validated Reward sets, in registry order (a stage's
    reward is then summed in the same order in every process, whatever PYTHONHASHSEED is)."""
    for name in type(reward).model_fields:
        if name not in reward.model_fields_set:
            continue
        value = getattr(reward, name)
        if value is not None:
            yield name, value


def return_bounds(stage_rewards: list[Any]) -> tuple[float, float]:
    """[low, high] of an episode's (undiscounted) return, from the stages' validated rewards.

    Each stage runs once on the way to the goal and adds its terms' weighted bounds; a term that is
    an event (`once`: a fall, the success check) counts once per episode, at its most extreme stage.
    Loops that repeat stages can exceed this range; the critic clips to its support.
    """
    low = high = 0.0
    event_low: dict[str, float] = {}
    event_high: dict[str, float] = {}
    for reward in stage_rewards:
        if reward is None:
            continue
        for name, params in iter_terms(reward):
            term = reward_terms.get(name)
            a, b = (params.weight * term.bounds[0], params.weight * term.bounds[1])
            lo, hi = min(a, b), max(a, b)
            if term.once:
                event_low[name] = min(event_low.get(name, 0.0), lo)
                event_high[name] = max(event_high.get(name, 0.0), hi)
            else:
                low, high = low + min(0.0, lo), high + max(0.0, hi)
    return low + sum(event_low.values()), high + sum(event_high.values())
