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
    """The default FSM: the palms (not the forearms) take the squeeze, the first lift lifts the box
    without pushing it along the table, and the box rides level from there on.

    With the paddle hanging from a wrist above the box (the grasp before 2026-12-16) the forearms
    pressed the box's top edge with ~200 N each, the first lift pushed it 23 cm along the table and
    turned it by 94°, and after a regrasp it was carried tilted by 30-44°.
    """
    from locoman.env.signals import contact_force, effector_geoms, target_geoms

    runner = TaskRunner(load_task(TASKS / "load_carrying.yaml"), randomize=False)
    squeeze: dict[str, float] = {}
    tilt: list[float] = []

    def watch(r: TaskRunner) -> None:
        s = r.signals
        if s.stage == "squeeze":
            box = target_geoms(s, "box")
            hands = effector_geoms(s, "left_hand") | effector_geoms(s, "right_hand")
            forearms = effector_geoms(s, "left_forearm") | effector_geoms(s, "right_forearm")
            squeeze["palms"] = contact_force(s, hands, box)
            squeeze["forearms"] = contact_force(s, forearms - hands, box)
        elif s.box("box").rise > 0.05:
            tilt.append(s.box("box").tilt_deg)

    runner.on_tick = watch
    result = runner.run_episode(0)
    assert result.success, result.terminated_reason
    stages = [o.stage for o in result.stages]
    assert "regrasp" not in stages, stages
    assert squeeze["palms"] >= 40.0 and squeeze["forearms"] < 5.0, squeeze
    assert tilt and max(tilt) < 8.0, max(tilt)
    assert abs(runner.signals.box("box").yaw_deg) > 150.0  # turned with the robot (two 90° turns), not in the palms
    box = runner.signals.prop("box")
    table = runner.signals.prop("table")
    assert box["rise"] >= 0.05  # above where it rested on the table
    assert box["bottom"] > table["height"] + 0.05
    trunk = np.asarray(runner.sim.state().base_position)
    assert np.linalg.norm((trunk - np.asarray(table["top_center"]))[:2]) >= 0.5
    held = runner.task.success  # held, lifted, away from the table, not fallen
    assert holds(held, runner.signals)
    upright(runner)


def test_the_door_approach_reward_measures_how_far_the_spawn_pose_is_undone():
    """`stance_to` on the door's approach: ~0 where the unrandomised robot stands after it; a robot
    spawned turned and shifted that does not correct scores its planar and heading error, and a
    step that turns and walks back to the nominal stance scores ~0 again."""
    import locoman.env

    nominal = locoman.env.make_env(TASKS / "door_opening.yaml", randomize=False)
    nominal.reset(seed=0)
    assert nominal.step(np.zeros(4))[4]["reward_terms"]["stance_to"] == pytest.approx(0.0, abs=0.06)

    env = locoman.env.make_env(TASKS / "door_opening.yaml")
    env.reset(seed=3)
    feet = env.runner.controller.description.feet
    left, right = (env.runner.signals.frame_pose(f) for f in (feet.left, feet.right))
    x, y = (left[:2, 3] + right[:2, 3]) / 2
    yaw = math.atan2(left[1, 0] + right[1, 0], left[0, 0] + right[0, 0])
    terms = env.step(np.zeros(4))[4]["reward_terms"]
    assert terms["stance_to"] < -0.2  # the spawn pose is still there

    # undo it: walk to the nominal stance (0.15, 0) and turn to heading 0, within the action ranges
    approach = env.spec_task.stages["approach"]
    world = np.array([0.15 - x, 0.0 - y])
    c, s = math.cos(yaw), math.sin(yaw)
    local = np.array([c * world[0] + s * world[1], -s * world[0] + c * world[1]])
    wanted = {"dx": local[0] - approach.dx, "dy": local[1], "dtheta_deg": -math.degrees(yaw)}
    action = np.zeros(4)
    for name, term in approach.action.items():
        action[term.dims] = wanted[name] / term.scale
    assert np.all(np.abs(action) <= 1.0)
    env.reset(seed=3)
    corrected = env.step(action)[4]["reward_terms"]["stance_to"]
    assert corrected > 0.25 * terms["stance_to"] and corrected == pytest.approx(0.0, abs=0.15)


@pytest.mark.slow
def test_after_the_lever_the_arms_open_the_door_without_toppling_the_robot():
    """Seed 9004 with the spawn pose undone at `approach` (the benchmark's oracle): the robot is
    through `step_2` upright, the leaf open past 50°, no robot-door contact above 250 N after the lever.

    Before free arms were held to their posture, the free right arm swung into the leaf (382 N)
    while the left palm let go, and the robot fell in `step_2` with the leaf at 27°.
    """
    import importlib.util

    import mujoco

    import locoman.env

    spec = importlib.util.spec_from_file_location("stage_corrections", PROJECT_ROOT / "benchmarks/stage_corrections.py")
    assert spec is not None and spec.loader is not None
    benchmark = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(benchmark)
    env = locoman.env.make_env(TASKS / "door_opening.yaml")
    oracle = benchmark.DoorApproach(env)
    lever = ("approach", "raise_hand", "press_handle", "retry_handle", "push_unlatched")
    peak = 0.0

    def door_contact(runner: TaskRunner) -> None:
        nonlocal peak
        if runner.stage_name in lever:
            return  # pressing and pushing the lever is not what is measured here
        model, data, force = runner.sim.model, runner.sim.data, np.zeros(6)
        for i in range(data.ncon):
            contact = data.contact[i]
            names = [
                mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or "" for g in (contact.geom1, contact.geom2)
            ]
            if sum(n.startswith("door/") for n in names) == 1:
                mujoco.mj_contactForce(model, data, i, force)
                peak = max(peak, float(force[0]))

    env.runner.on_tick = door_contact
    _, info = env.reset(seed=9004)
    done, stage = False, None
    while not done and stage != "step_2":
        stage = info["stage"]
        _, _, done, _, info = env.step(oracle(env, info))
    assert stage == "step_2" and not done, info["failure_reason"]
    assert env.runner.signals.prop("door")["angle_deg"] >= 50.0
    upright(env.runner)
    assert peak < 250.0


@pytest.mark.slow
def test_a_narrow_box_is_held_by_the_grip_after_one_regrasp_and_by_the_grasp_correction_at_once():
    """Seed 5000003 draws a box 0.105 m across the palms: the default FSM's squeeze (palms 0.20 m
    apart) does not press it, the first lift leaves it on the table, and only the grasp's `grip`
    (the palms pressed deeper while they press under 100 N) holds it after one regrasp; the
    benchmark's `grasp` oracle, which corrects the grasp stages from the true box within the task's
    action ranges, carries it away without a regrasp (docs/results.md, "Where the box policies
    fail: narrow boxes", "The grasp's grip")."""
    import importlib.util

    import locoman.env

    spec = importlib.util.spec_from_file_location("stage_corrections", PROJECT_ROOT / "benchmarks/stage_corrections.py")
    assert spec is not None and spec.loader is not None
    benchmark = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(benchmark)
    from locoman.env.signals import reward_functions
    from locoman.spec.rewards import Grip

    env = locoman.env.make_env(TASKS / "load_carrying.yaml")
    oracle = benchmark.BoxGrasp(env, margin=0.04, clearance=0.015)
    ends, grips, stages = [], [], []
    for act in (lambda info: np.zeros(env.action_space.shape), lambda info: oracle(env, info)):
        _, info = env.reset(seed=5000003)
        width = float(info["privileged"][4])
        done, grip, completed = False, None, []
        while not done:
            _, _, done, _, info = env.step(act(info))
            completed.append(info["completed_stage"])
            if info["completed_stage"] == "lift" and grip is None:  # the `grip` reward term after the first lift
                grip = reward_functions["grip"](Grip(prop="box", max_force=60.0), env.runner.signals, {})
        ends.append(info)
        grips.append(grip)
        stages.append(completed)
    assert width < 0.11
    zero, corrected = ends
    assert zero["success"], zero["failure_reason"]
    assert stages[0].count("regrasp") == 1, stages[0]  # the first lift lost it
    assert corrected["success"], corrected["failure_reason"]
    assert "regrasp" not in stages[1], stages[1]
    assert env.runner.signals.box("box").rise >= 0.05  # the box is carried, not pushed
    # the palms set for a 0.2 m box do not press the narrow one; the corrected squeeze holds it in the air
    assert grips[0] is not None and grips[0] < 0.2, grips
    assert grips[1] is not None and grips[1] == 1.0, grips
