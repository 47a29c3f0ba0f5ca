"""Randomisation samples inside the declared ranges, reproducibly."""

from __future__ import annotations

import random

from locoman.paths import PROJECT_ROOT
from locoman.spec.check import load_task
from locoman.spec.sampling import sample_task

BOX = load_task(PROJECT_ROOT / "tasks" / "load_carrying.yaml")
DOOR = load_task(PROJECT_ROOT / "tasks" / "door_opening.yaml")


def test_box_parameters_stay_in_the_paper_ranges():
    rng = random.Random(0)
    sizes, masses = [], []
    for _ in range(200):
        task = sample_task(BOX, rng)
        box = task.scene["box"]
        sizes += box.size
        masses.append(box.mass)
        assert all(0.1 <= s <= 0.3 for s in box.size)
        assert 1.0 <= box.mass <= 5.0
        assert abs(box.position[0] - 0.5) <= 0.025 and abs(box.position[1]) <= 0.025
        assert abs(box.yaw_deg) <= 17.19
        assert abs(task.scene["table"].height - 0.6) <= 0.025
    assert min(sizes) < 0.12 and max(sizes) > 0.28  # the whole range is used
    assert min(masses) < 1.3 and max(masses) > 4.7
    assert BOX.scene["box"].mass == 3.0  # the original is untouched


def test_same_seed_same_task_and_stages_survive():
    a = sample_task(DOOR, random.Random(7))
    b = sample_task(DOOR, random.Random(7))
    assert a == b
    assert a.robot.start.position != DOOR.robot.start.position
    assert list(a.stages) == list(DOOR.stages)
    assert a.stages["push_left_1"].effector == "left_hand"  # base: inheritance kept
    assert a.stage_graph().distance_to_goal() == DOOR.stage_graph().distance_to_goal()
