"""The example tasks run in physics through the FSM executor and do what they say."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest
from click.testing import CliRunner

from locoman.cli import main
from locoman.env.episode import TaskNotExecutable, TaskRunner
from locoman.paths import PROJECT_ROOT
from locoman.spec.check import load_task

EXAMPLES = PROJECT_ROOT / "tasks" / "examples"


def run(name: str, seed: int = 0) -> tuple[TaskRunner, object]:
    runner = TaskRunner(load_task(EXAMPLES / f"{name}.yaml"))
    result = runner.run_episode(seed)
    return runner, result


def displacement(runner: TaskRunner) -> np.ndarray:
    return runner.signals.in_start_frame(runner.sim.state().base_position)


def test_stand_survives_the_declared_push():
    runner, result = run("stand")
    state = runner.sim.state()
    assert result.success, result.terminated_reason
    assert result.sim_time_s >= 10.0 - 1e-6
    assert state.base_position[2] > runner.start_height - 0.05  # trunk still at standing height
    assert math.degrees(state.tilt) < 5.0
    assert abs(displacement(runner)[1]) < 0.2


def test_walk_two_metres_forward():
    runner, result = run("walk")
    assert result.success, result.terminated_reason
    forward, lateral, _ = displacement(runner)
    assert forward >= 2.0 and abs(lateral) < 0.25
    assert math.degrees(runner.sim.state().tilt) < 8.0


def test_turn_in_place_ninety_degrees():
    runner, result = run("turn")
    assert result.success, result.terminated_reason
    relative = np.linalg.inv(runner.signals.start_frame)[:3, :3] @ runner.sim.state().trunk_rotation
    assert math.degrees(math.atan2(relative[1, 0], relative[0, 0])) >= 90.0
    assert np.linalg.norm(displacement(runner)[:2]) < 0.2


@pytest.mark.parametrize("seed", range(10))
def test_reach_each_hand_within_two_centimetres(seed):
    runner, result = run("reach", seed)
    assert result.success, result.terminated_reason
    for frame, target in (("left_hand", [0.35, 0.25, 1.05]), ("right_hand", [0.35, -0.25, 0.95])):
        position = runner.signals.in_start_frame(runner.signals.frame_pose(frame)[:3, 3])
        assert np.linalg.norm(position - target) <= 0.02
    assert runner.sim.state().base_position[2] > runner.start_height - 0.05


def test_start_frame_readings_follow_a_new_start_frame_and_a_new_model():
    """The signals keep the start frame's inverse and each frame's MuJoCo address between control
    ticks: readings must equal the direct computation, and follow a start frame assigned anew and
    another model."""
    from locoman.env.signals import predicate_functions
    from locoman.robot.models import mujoco_frame_pose
    from locoman.spec.conditions import condition_model

    def direct(signals, point):
        return (np.linalg.inv(signals.start_frame) @ np.r_[point, 1.0])[:3]

    runner = TaskRunner(load_task(EXAMPLES / "reach.yaml"))
    runner.reset(3)
    s = runner.signals
    for frame in ("left_hand", "trunk"):  # a site, a body
        assert np.array_equal(s.frame_pose(frame), mujoco_frame_pose(runner.sim.model, runner.sim.data, frame))
    hand = s.frame_pose("left_hand")[:3, 3]
    assert np.array_equal(s.in_start_frame(hand), direct(s, hand))
    target = [0.35, 0.25, 1.05]
    leaf = condition_model().model_validate({"effector_at": {"effector": "left_hand", "position": target}})
    effector_at = predicate_functions["effector_at"]
    far = float(np.linalg.norm(direct(s, hand) - target))

    moved = s.start_frame.copy()
    moved[:3, 3] += [0.4, -0.3, 0.0]  # the start frame assigned anew, 0.5 m away
    s.start_frame = moved
    assert np.array_equal(s.in_start_frame(hand), direct(s, hand))
    now = float(np.linalg.norm(direct(s, hand) - target))
    assert abs(now - far) > 0.1  # the reading moved with the frame
    assert effector_at(leaf.effector_at, s) == (now <= leaf.effector_at.tolerance)
    on_target = np.eye(4)
    on_target[:3, 3] = hand - np.asarray(target)  # a start frame in which the hand is on its target
    s.start_frame = on_target
    assert effector_at(leaf.effector_at, s)

    import mujoco  # another model, where `trunk` is another body: its address is looked up again

    model = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body name='a'/><body name='trunk' pos='1 2 3'/></worldbody></mujoco>"
    )
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    s.sim = SimpleNamespace(model=model, data=data)
    assert np.array_equal(s.frame_pose("trunk")[:3, 3], [1.0, 2.0, 3.0])


@pytest.mark.parametrize("seed", range(3))
def test_box_to_shelf_puts_the_box_level_on_the_shelf(seed):
    runner, result = run("box_to_shelf", seed)
    assert result.success, result.terminated_reason
    assert result.sim_time_s < 30.0
    box = runner.signals.box("box")
    shelf = runner.episode_task.scene["shelf"]
    assert abs(box.bottom - shelf.height) < 0.01  # on the board, not on the table (0.6) or the floor
    assert abs(box.position[1] - shelf.position[1]) < shelf.size[1] / 2 - 0.1  # carried 0.75 m to the left
    assert box.tilt_deg < 5.0
    assert runner.sim.state().base_position[2] > runner.start_height - 0.05  # standing


def test_run_json_report_shape():
    result = CliRunner().invoke(main, ["run", str(EXAMPLES / "reach.yaml"), "--episodes", "2", "--seed", "3", "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    assert report["task"] == "reach" and report["episodes"] == 2 and report["success_rate"] == 1.0
    assert report["fall_rate"] == 0.0
    detail = report["episodes_detail"][1]
    assert detail["seed"] == 4 and detail["success"] is True and detail["stages_completed"] == 2
    assert set(detail) == {
        "seed",
        "success",
        "return",
        "stages_completed",
        "terminated_reason",
        "sim_time_s",
        "wall_time_s",
        "fell",
    }
    assert detail["fell"] is False


def test_a_fall_is_a_result_naming_the_stage(tmp_path):
    task = tmp_path / "shove.yaml"
    task.write_text(
        (EXAMPLES / "stand.yaml").read_text().replace("force: [0.0, 80.0, 0.0]", "force: [0.0, 2000.0, 0.0]")
    )
    runner = TaskRunner(load_task(task))
    result = runner.run_episode(0)
    assert not result.success and result.fell
    assert result.terminated_reason.startswith("fell in stage 'stand': trunk ")


def test_a_stage_type_without_a_controller_program_is_refused_before_running(tmp_path):
    from typing import Literal

    from locoman.spec.stages import StageType, register_stage_type, stage_types

    @register_stage_type
    class Juggle(StageType):
        """Juggle (no controller program exists for it)."""

        type: Literal["juggle"]

    try:
        task = tmp_path / "juggle.yaml"
        task.write_text("task: juggle\nstages:\n  j: {type: juggle, terminal: true}\nsuccess: {not: fallen}\n")
        with pytest.raises(TaskNotExecutable, match="stage type 'juggle'"):
            TaskRunner(load_task(task))
        result = CliRunner().invoke(main, ["run", str(task)])
        assert result.exit_code == 1 and "cannot be executed yet" in result.output
    finally:
        stage_types.remove("juggle")
