"""Issue 12: a task file composed from the registries that `validate` accepts runs on the default
FSM without a traceback (a bounded property test: short episodes, few examples)."""

from __future__ import annotations

import textwrap
from typing import Any, Literal, get_args, get_origin

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from locoman.env.episode import TaskRunner
from locoman.env.signals import DoneBy
from locoman.robot.description import load_robot_description
from locoman.spec.base import FRAME_KINDS, reference_of
from locoman.spec.check import check_text
from locoman.spec.conditions import predicates

ROBOT = load_robot_description("bhr10")
FRAMES: dict[str, list[str]] = {kind: [] for kind in FRAME_KINDS}
for kind, lists in FRAME_KINDS.items():
    for attribute in lists:
        sides = getattr(ROBOT, attribute)
        FRAMES[kind] += [sides.left, sides.right]
SCENE = {
    "table": {"type": "table", "position": [0.9, 0.0], "height": 0.7},
    "box": {"type": "box", "position": [0.9, 0.0, 0.8], "rests_on": "table", "size": [0.2, 0.2, 0.2]},
    "door": {"type": "door", "position": [0.9, 1.5]},
    "shelf": {"type": "shelf", "position": [0.9, -1.2], "height": 0.9},
    "parcel": {"type": "box", "position": [0.9, -1.2, 0.0], "rests_on": "shelf", "size": [0.15, 0.15, 0.15]},
    "wall": {"type": "wall", "position": [2.5, 0.0]},
}
STAGES = {
    "posture": {"type": "posture", "joints_deg": {"left_elbow": -30.0}, "duration": 0.3},
    "com_shift": {"type": "com_shift", "position": [0.0, 0.0, 0.78], "duration": 0.4},
    "reach": {"type": "reach", "effector": "right_hand", "position": [0.3, -0.25, 1.0], "duration": 0.4},
    "walk": {"type": "walk", "dx": 0.05, "step_duration": 0.5},
    "step": {"type": "step", "foot": "left", "dx": 0.05},
    "release": {"type": "release", "duration": 0.3},
    "grasp": {"type": "grasp", "center": [0.9, 0.0, 0.8], "frame": "world", "width": 0.2, "duration": 0.4},
    "lift": {"type": "lift", "duration": 0.4},
    "push": {"type": "push", "effector": "left_hand", "position": [0.4, 0.2, 1.0], "duration": 0.3},
}


def _value(annotation: Any, metadata: tuple = ()) -> st.SearchStrategy[Any]:
    """A value for a predicate parameter: a name of the right kind for references, else a number."""
    ref = reference_of(annotation, metadata)
    if ref is not None:
        reference, accepts, _ = ref
        if reference.kind == "prop":
            kinds = accepts.kinds if accepts else tuple(SCENE)
            return st.sampled_from([n for n, p in SCENE.items() if p["type"] in kinds])
        if reference.kind == "frame":
            kinds = accepts.kinds if accepts else tuple(FRAMES)
            return st.sampled_from([f for k in kinds for f in FRAMES[k]] + ([] if accepts else ["trunk"]))
        if reference.kind == "stage":
            return st.sampled_from(["first", "second"])
    while hasattr(annotation, "__metadata__"):
        annotation = get_args(annotation)[0]
    origin = get_origin(annotation)
    if origin is Literal:
        return st.sampled_from(get_args(annotation))
    members = [a for a in get_args(annotation) if a is not type(None)]
    if members and origin is not list:
        return _value(members[0])
    if origin is list:
        return st.lists(st.floats(-0.5, 1.2, allow_nan=False).map(lambda v: round(v, 2)), min_size=3, max_size=3)
    return st.floats(0.01, 1.5, allow_nan=False).map(lambda v: round(v, 2))


@st.composite
def leaf(draw: st.DrawFn, scope: str) -> dict[str, Any]:
    names = [n for n, p in predicates.items() if scope in p.scopes and n not in ("elapsed", "timeout")]
    name = draw(st.sampled_from(names))
    params = predicates.get(name).params
    values: dict[str, Any] = {}
    for field, info in params.model_fields.items():
        if info.is_required() or draw(st.booleans()):
            values[info.alias or field] = draw(_value(info.annotation, tuple(info.metadata)))
    try:
        params.model_validate(values)
    except ValidationError:
        return {"fallen": {}}  # out of range for this predicate: a valid leaf instead
    return {name: values}


@st.composite
def condition(draw: st.DrawFn, scope: str) -> dict[str, Any]:
    leaves = draw(st.lists(leaf(scope), min_size=1, max_size=3))
    combined = {draw(st.sampled_from(["all", "any"])): leaves} if len(leaves) > 1 else leaves[0]
    return {"not": combined} if draw(st.booleans()) else combined


@st.composite
def task_file(draw: st.DrawFn) -> str:
    first, second = draw(st.sampled_from(list(STAGES))), draw(st.sampled_from(list(STAGES)))
    done = {"any": [draw(condition("stage")), {"timeout": 0.6}]}
    task = {
        "task": "composed",
        "scene": SCENE,
        "stages": {
            "first": {**STAGES[first], "done": done, "reward": {"upright": {}, "time": {"weight": -0.1}}},
            "second": {**STAGES[second], "done": {"timeout": 0.5}, "terminal": True},
        },
        "success": draw(condition("task")),
        "failure": {"any": ["fallen", draw(condition("task")), {"elapsed": 2.0}]},
        "episode": {"max_time": 2.5},
    }
    return yaml.safe_dump(task, sort_keys=False)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(task_file())
def test_a_task_validate_accepts_runs_without_a_traceback(text):
    result = check_text(text, "composed.yaml")
    if not result.ok:  # a composition validate refuses is fine: it says why, at a line
        assert all(p.position.line >= 1 for p in result.problems)
        return
    episode = TaskRunner(result.spec, randomize=False).run_episode(0)
    assert episode.stages, textwrap.indent(text, "  ")
    assert episode.sim_time_s <= 2.5 + 0.01
    for outcome in episode.stages:
        assert isinstance(outcome.done_by, DoneBy)
    if not episode.success:
        assert episode.terminated_reason  # every end says why
