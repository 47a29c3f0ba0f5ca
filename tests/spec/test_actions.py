"""An action at +1 moves the mapped target by exactly the declared scale; bounds hold."""

from __future__ import annotations

import pytest

from locoman.paths import PROJECT_ROOT
from locoman.spec.actions import adjust_targets
from locoman.spec.check import load_task

BOX = load_task(PROJECT_ROOT / "tasks" / "load_carrying.yaml")
DOOR = load_task(PROJECT_ROOT / "tasks" / "door_opening.yaml")


def test_plus_one_moves_by_the_scale():
    stage = BOX.stages["pre_grasp"]
    moved = adjust_targets(stage, [1.0, 0.0, -1.0, 1.0, 0.5])
    assert moved.center == pytest.approx([0.32 + 0.04, 0.0, 0.70 - 0.04])
    assert moved.width == pytest.approx(0.34 + 0.10)
    assert moved.yaw_deg == pytest.approx(10.0)
    assert stage.center == [0.32, 0.0, 0.70]  # w0 untouched


def test_per_component_scale_and_clip():
    lean = BOX.stages["lean"]
    moved = adjust_targets(lean, [1.0, 1.0, 1.0])
    assert moved.position == pytest.approx([0.03 + 0.03, 0.02, 0.72 + 0.04])
    push = DOOR.stages["push_left_1"]
    far = adjust_targets(push, [5.0, 5.0, 5.0, 5.0])  # out-of-range actions are clipped to ±1
    assert far.position == pytest.approx([p + 0.05 for p in push.position])  # scale 0.05, clip ±0.08
    assert far.distance == pytest.approx(push.distance + 0.05)


def test_zero_action_is_the_default_stage():
    stage = DOOR.stages["press_handle"]
    assert adjust_targets(stage, [0.0] * 4) == stage
    assert adjust_targets(stage, None) is stage
