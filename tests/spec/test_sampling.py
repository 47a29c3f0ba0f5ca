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


def test_a_focus_range_is_checked_against_the_tasks_own_range():
    from locoman.spec.base import Distribution
    from locoman.spec.sampling import focus_problems

    def problems(key, **distribution):
        return [message for _, message in focus_problems(BOX, {key: Distribution(**distribution)})]

    assert problems("scene.box.size", offset=[[-0.1, -0.1, -0.1], [0.1, -0.06, 0.1]]) == []
    assert problems("scene.box.mass", offset=[-2.0, -1.0]) == []
    assert "not randomised by the task" in problems("scene.box.friction", offset=[0, 1])[0]
    assert "did you mean 'scene.box.mass'" in problems("scene.box.mas", offset=[0, 1])[0]
    assert "give the focus range as 'offset'" in problems("scene.box.mass", uniform=[1, 2])[0]
    assert "has 3 component(s) but a focus bound lists 2" in problems("scene.box.size", offset=[[0, 0], [0, 0]])[0]
    assert "is empty" in problems("scene.box.mass", offset=[1.0, -1.0])[0]
    (outside,) = problems("scene.box.size", offset=[[-0.1, -0.2, -0.1], [0.1, 0.0, 0.1]])
    assert outside.startswith(
        "'scene.box.size' component 1: focus range [-0.2, 0] is not inside the task's [-0.1, 0.1]"
    )


def test_focused_draws_keep_every_other_parameter():
    from locoman.spec.base import Distribution
    from locoman.spec.sampling import sample_focused, sample_parameters

    narrow = {"scene.box.size": Distribution(offset=[[-0.1, -0.1, -0.1], [0.1, -0.06, 0.1]])}
    for seed in range(20):
        plain, focused = sample_parameters(BOX, random.Random(seed)), sample_focused(BOX, narrow, random.Random(seed))
        assert 0.1 <= focused["scene.box.size"][1] <= 0.14
        assert {k: v for k, v in focused.items() if k != "scene.box.size"} == {
            k: v for k, v in plain.items() if k != "scene.box.size"
        }
    assert sample_focused(BOX, {}, random.Random(3)) == sample_parameters(BOX, random.Random(3))
