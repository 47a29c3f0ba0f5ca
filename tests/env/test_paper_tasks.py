"""The paper's two tasks on their default FSM (zero action, file parameters) in physics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from locoman.env.episode import TaskRunner
from locoman.env.signals import holds
from locoman.paths import PROJECT_ROOT
from locoman.spec.check import load_task

TASKS = PROJECT_ROOT / "tasks"


def default_run(name: str) -> tuple[TaskRunner, object]:
    runner = TaskRunner(load_task(TASKS / f"{name}.yaml"), randomize=False)
    return runner, runner.run_episode(0)


def upright(runner: TaskRunner) -> None:
    state = runner.sim.state()
    assert math.degrees(state.tilt) < 10.0
    assert state.base_position[2] > runner.start_height - 0.1


@pytest.mark.slow
def test_door_opens_and_the_robot_walks_through():
    runner, result = default_run("door_opening")
    assert result.success, result.terminated_reason
    door = runner.signals.prop("door")
    assert door["angle_deg"] >= 60.0 and not door["latched"]
    trunk = np.asarray(runner.sim.state().base_position)
    beyond = (trunk - np.asarray(door["plane_point"]))[:2] @ np.asarray(door["plane_normal"])[:2]
    assert beyond >= 0.3  # the trunk is past the door plane
    upright(runner)
    stages = [o.stage for o in result.stages]
    assert stages.index("press_handle") < stages.index("push_left_1") < stages.index("walk_through")


@pytest.mark.slow
def test_box_is_lifted_carried_and_taken_away():
    runner, result = default_run("load_carrying")
    assert result.success, result.terminated_reason
    box = runner.signals.prop("box")
    table = runner.signals.prop("table")
    assert box["rise"] >= 0.05  # above where it rested on the table
    assert box["bottom"] > table["height"] + 0.05
    trunk = np.asarray(runner.sim.state().base_position)
    assert np.linalg.norm((trunk - np.asarray(table["top_center"]))[:2]) >= 0.5
    held = runner.task.success  # held, lifted, away from the table, not fallen
    assert holds(held, runner.signals)
    upright(runner)
