"""Scenes built from the task files: the robot with its props, valid for every randomised draw."""

from __future__ import annotations

import math
import random
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

from locoman.paths import PROJECT_ROOT
from locoman.sim.scene import (
    FOLLOW_CAMERA,
    box_support_gap,
    build_scene,
    make_simulation,
    robot_start,
    scene_state,
    start_contacts,
)
from locoman.spec.check import load_task
from locoman.spec.sampling import sample_task, with_parameters

BOX = load_task(PROJECT_ROOT / "tasks" / "load_carrying.yaml")
DOOR = load_task(PROJECT_ROOT / "tasks" / "door_opening.yaml")


def test_load_carrying_scene_has_robot_table_and_box_where_the_file_says():
    sim = make_simulation(BOX)
    state = scene_state(sim.model, sim.data)
    assert list(state) == ["table", "box"]
    assert state["table"]["height"] == pytest.approx(0.6)
    assert state["box"]["position"] == pytest.approx([0.5, 0.0, 0.7])  # rests on the 0.6 m top
    assert start_contacts(sim.model, sim.data) == []
    assert sim.model.nu == 52  # the robot's 26 position + 26 velocity servos, props are passive
    assert mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_CAMERA, FOLLOW_CAMERA) >= 0
    assert sim.model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC and sim.model.opt.impratio == 10.0


def test_robot_start_pose_comes_from_the_task():
    task = with_parameters(DOOR, {"robot.start.position": [-0.08, 0.02], "robot.start.yaw_deg": 12.0})
    sim = make_simulation(task)
    state = sim.state()
    assert state.base_position[:2] == pytest.approx([-0.08, 0.02], abs=1e-9)
    assert math.degrees(state.yaw) == pytest.approx(12.0)
    assert robot_start(task)["posture"] is None  # 'default'


def test_the_robot_stands_and_the_box_stays_on_the_table_for_a_second():
    sim = make_simulation(BOX)
    box0 = scene_state(sim.model, sim.data)["box"]
    assert sim.step(1000) is None
    box = scene_state(sim.model, sim.data)["box"]
    assert box["bottom"] == pytest.approx(0.6, abs=0.002)
    assert np.linalg.norm(np.subtract(box["position"], box0["position"])) < 0.002
    assert sim.state().tilt < math.radians(5)  # servos alone hold the default posture this long


@pytest.mark.parametrize("task, seed", [(BOX, 0), (DOOR, 1)])
def test_every_randomised_scene_is_valid(task, seed):
    rng = random.Random(seed)
    for i in range(12):
        sampled = sample_task(task, rng)
        if "door" in sampled.scene:  # the file randomises the robot only: move the door too
            sampled = with_parameters(
                sampled,
                {
                    "scene.door.position": [rng.uniform(0.65, 0.9), rng.uniform(-0.1, 0.1)],
                    "scene.door.yaw_deg": rng.uniform(-10, 10),
                },
            )
        sim = make_simulation(sampled)
        m, d = sim.model, sim.data
        assert start_contacts(m, d) == [], f"draw {i}: overlapping at the start"
        state = scene_state(m, d)
        if "box" in state:
            box = sampled.scene["box"]
            top = sampled.scene["table"].height
            assert state["box"]["bottom"] == pytest.approx(top, abs=1e-9)
            assert state["box"]["position"][:2] == pytest.approx(box.position[:2])
            assert state["box"]["yaw_deg"] == pytest.approx(box.yaw_deg)
            assert m.body_mass[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "box")] == pytest.approx(box.mass)
        else:
            assert state["door"]["latched"] and state["door"]["angle_deg"] == pytest.approx(0.0)
            assert state["door"]["plane_point"][:2] == pytest.approx(sampled.scene["door"].position)
        assert sim.step(200) is None, f"draw {i}: {sim.fault}"
        after = scene_state(m, d)
        if "box" in after:
            assert abs(box_support_gap(m, d, "box")) < 0.002  # resting, neither sunk nor floating
        else:
            assert after["door"]["latched"] and abs(after["door"]["angle_deg"]) < 0.1


def test_a_robot_inside_a_prop_is_an_invalid_start_and_unknown_props_are_refused():
    inside = with_parameters(BOX, {"scene.table.position": [0.15, 0.0]})  # the table's edge through the robot
    sim = make_simulation(inside)
    bad = start_contacts(sim.model, sim.data)
    assert bad and all("table" in g1 + g2 or "box" in g1 + g2 for g1, g2, _ in bad)
    cupboard = SimpleNamespace(task="t", robot=BOX.robot, scene={"cupboard": SimpleNamespace(type="cupboard")})
    with pytest.raises(ValueError, match=r"no builder for prop type.*cupboard"):
        build_scene(cupboard)


def test_a_task_without_props_is_the_robot_on_the_floor():
    bare = SimpleNamespace(task="bare", robot=BOX.robot, scene={})
    model = build_scene(bare).compile()
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor") >= 0
    assert model.ntext == 0 and model.nbody == build_scene(BOX).compile().nbody - 2  # no table, no box
