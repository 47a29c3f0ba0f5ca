"""A newly registered stage type, predicate or reward term appears everywhere with no extra work."""

from __future__ import annotations

from typing import Literal

import pytest
from pydantic import Field

from locoman.spec.base import FrameRef, PositiveReal, SpecModel, Vec3
from locoman.spec.conditions import predicates, register_predicate
from locoman.spec.schema import task_json_schema
from locoman.spec.stages import StageType, register_stage_type, stage_types
from tests.spec.conftest import MINIMAL, problems_of


@pytest.fixture
def wave_type():
    @register_stage_type
    class Wave(StageType):
        """Wave a hand."""

        type: Literal["wave"]
        effector: FrameRef
        amplitude: PositiveReal = Field(0.1, description="m")
        center: Vec3 = Field([0.3, 0.0, 1.2])
        targets = ("amplitude", "center")

    @register_predicate("waved", scopes=("stage",), shorthand="times")
    class Waved(SpecModel):
        """The hand waved `times` times."""

        times: int = 3

    yield Wave
    stage_types.remove("wave")
    predicates.remove("waved")


def test_registered_stage_type_validates_and_is_checked(wave_type):
    text = MINIMAL.replace(
        "type: walk\n    dx: 0.2",
        "type: wave\n    effector: left_hand\n    action: {center.z: {dims: 0, scale: 0.1}}\n    done: {waved: 2}",
    )
    assert problems_of(text) == []
    broken = text.replace("center.z", "centre.z").replace("left_hand", "left_hnd")
    messages = [m for _, _, m in problems_of(broken)]
    assert any("no target component 'centre.z'; did you mean 'center.z'?" in m for m in messages)
    assert any("no frame 'left_hnd'" in m for m in messages)


def test_registered_stage_type_appears_in_the_schema(wave_type):
    schema = task_json_schema()
    assert "WaveStage" in schema["$defs"]
    assert "waved" in schema["$defs"]["Condition"]["anyOf"][1]["properties"]


def test_unregistered_again_is_unknown(wave_type):
    stage_types.remove("wave")
    try:
        text = MINIMAL.replace("type: walk", "type: wave")
        assert any("unknown type 'wave'" in m for _, _, m in problems_of(text))
    finally:
        stage_types.add("wave", wave_type)


def test_midway_init_only_where_the_stage_type_allows(wave_type):
    wave_type.midway_ok = False
    try:
        text = MINIMAL.replace("type: walk\n    dx: 0.2", "type: wave\n    effector: left_hand\n    midway_init: true")
        messages = [m for _, _, m in problems_of(text)]
        assert any("cannot be a mid-way init stage" in m for m in messages)
    finally:
        wave_type.midway_ok = True
