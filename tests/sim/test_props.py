"""Props on their own (floor + props, no robot): the box rests, the door latches, opens as far as pushed."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from locoman.sim.depth import DepthCamera
from locoman.sim.props import missing_builders, prop_geoms, prop_site, props_state, top_surface
from locoman.sim.scene import box_support_gap, build_props_scene, look_at
from locoman.spec.scene import Box, Door, Shelf, Table, Wall, prop_types


def compiled(scene: dict, pusher: bool = False) -> tuple[mujoco.MjModel, mujoco.MjData]:
    spec = build_props_scene(scene)
    if pusher:  # a kinematic "palm": a sphere moved by mocap, colliding like the robot's geoms
        body = spec.worldbody.add_body(name="pusher", mocap=True, pos=[-1.0, 0.0, 1.2])
        body.add_geom(name="pusher", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.04, 0, 0], contype=2, conaffinity=1)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def test_every_prop_type_of_the_language_has_a_builder():
    assert missing_builders() == []
    assert set(prop_types.names()) >= {"table", "box", "door", "shelf", "wall"}


@pytest.mark.parametrize(
    "size, mass, yaw",
    [
        ((0.2, 0.2, 0.2), 3.0, 0.0),
        ((0.1, 0.1, 0.1), 1.0, 17.0),
        ((0.3, 0.3, 0.3), 5.0, -17.0),
        ((0.3, 0.12, 0.25), 4.0, 8.0),
    ],
)
def test_box_rests_on_the_table_without_sinking_or_sliding(size, mass, yaw):
    table = Table(type="table", position=[0.65, 0.0], height=0.6)
    box = Box(type="box", position=[0.5, 0.02, 0.0], rests_on="table", size=list(size), mass=mass, yaw_deg=yaw)
    model, data = compiled({"table": table, "box": box})
    start = props_state(model, data, "box")
    assert start["bottom"] == pytest.approx(0.6, abs=1e-9)  # z follows the table top, whatever position says
    for _ in range(2000):  # 2 s
        mujoco.mj_step(model, data)
    end = props_state(model, data, "box")
    assert 0.6 - end["bottom"] < 0.002  # sinks less than 2 mm into the top
    assert end["bottom"] - 0.6 < 0.001  # and does not float
    assert np.linalg.norm(np.subtract(end["position"][:2], start["position"][:2])) < 0.001
    assert abs(end["yaw_deg"] - yaw) < 0.2 and end["tilt_deg"] < 0.2
    assert np.linalg.norm(end["velocity"]) < 1e-3
    assert abs(box_support_gap(model, data, "box")) < 0.002


def test_box_on_a_box_stacks_and_a_door_cannot_carry_one():
    table = Table(type="table")
    lower = Box(type="box", rests_on="table", size=[0.3, 0.3, 0.2])
    upper = Box(type="box", rests_on="lower", size=[0.1, 0.1, 0.1], mass=1.0)
    model, data = compiled({"table": table, "lower": lower, "upper": upper})
    assert props_state(model, data, "upper")["bottom"] == pytest.approx(0.8)
    for _ in range(1000):
        mujoco.mj_step(model, data)
    assert props_state(model, data, "upper")["bottom"] == pytest.approx(0.8, abs=0.002)
    with pytest.raises(ValueError, match="no top"):
        build_props_scene({"door": Door(type="door"), "box": Box(type="box", rests_on="door")})


def leaf_push(model, data, force_world, point) -> None:
    """Apply a world force at a world point of the leaf (replaces earlier applied forces)."""
    leaf = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "door/leaf")
    data.qfrc_applied[:] = 0.0
    mujoco.mj_applyFT(
        model, data, np.asarray(force_world, float), np.zeros(3), np.asarray(point, float), leaf, data.qfrc_applied
    )


def door_frame(model, data):
    """World rotation of the door body: x = normal away from the robot, y = left."""
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "door")
    return data.xpos[bid].copy(), data.xmat[bid].reshape(3, 3).copy()


@pytest.mark.parametrize(
    "side, opens, yaw",
    [("left", "push", 0.0), ("right", "push", 30.0), ("left", "pull", -20.0), ("right", "pull", 0.0)],
)
def test_latched_door_holds_a_50_N_push_and_opens_after_the_handle_turns(side, opens, yaw):
    door = Door(type="door", position=[0.8, 0.1], yaw_deg=yaw, hinge={"side": side, "opens": opens})
    model, data = compiled({"door": door})
    _origin, R = door_frame(model, data)
    assert R[:, 0] @ [math.cos(math.radians(yaw)), math.sin(math.radians(yaw)), 0] == pytest.approx(1.0)
    direction = R[:, 0] * (1.0 if opens == "push" else -1.0)  # the way the door opens
    handle_site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "door/handle")
    lever = model.jnt_dofadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "door/handle")]
    point = data.site_xpos[handle_site].copy()
    point[2] = 1.2  # above the lever, near the latch edge
    state = props_state(model, data, "door")
    assert state["latched"] and state["angle_deg"] == pytest.approx(0.0, abs=1e-6)
    for _ in range(1000):  # 1 s of 50 N
        leaf_push(model, data, 50.0 * direction, point)
        mujoco.mj_step(model, data)
    state = props_state(model, data, "door")
    assert state["latched"] and abs(state["angle_deg"]) < 0.2  # the latch's play only
    for i in range(800):  # turn the lever slowly past release (spring: 2 N·m/rad), still pushing
        leaf_push(model, data, 50.0 * direction, point)
        data.qfrc_applied[lever] += min(1.5, 0.3 + 2e-3 * i)
        mujoco.mj_step(model, data)
    state = props_state(model, data, "door")
    assert state["handle_deg"] > door.handle.release_deg
    assert not state["latched"] and state["angle_deg"] > 3.0
    moved = data.site_xpos[handle_site] - point
    assert moved @ direction > 0.02  # the handle went the way the door opens


def push_open(door: Door, hold_handle: bool) -> tuple[float, dict, float]:
    """Push the leaf with a kinematic palm at 0.15 m/s for 1.5 s, then hold the palm still for 1.5 s.

    Returns the leaf angle when the palm stopped, the door's state 1.5 s later, and the hinge speed.
    """
    model, data = compiled({"door": door}, pusher=True)
    lever = model.jnt_dofadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "door/handle")]
    hinge = model.jnt_dofadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "door/hinge")]
    mocap = model.body_mocapid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "pusher")]
    # the "palm" (4 cm sphere) starts 2 cm in front of the leaf, 0.6 m from the hinge, above the handle
    start = np.array([door.position[0] - door.leaf.thickness / 2 - 0.06, door.leaf.width / 2 - 0.6, 1.2])
    data.mocap_pos[mocap] = start
    for _ in range(400 if hold_handle else 0):  # press the handle past release
        data.qfrc_applied[lever] = 1.5
        mujoco.mj_step(model, data)
    speed = 0.15  # m/s, like the task's push stage (max_speed 0.15)
    for i in range(1500):
        data.qfrc_applied[lever] = 1.5 if hold_handle and i < 500 else 0.0  # let go once off the latch
        data.mocap_pos[mocap] = start + [speed * i * 1e-3, 0.0, 0.0]
        mujoco.mj_step(model, data)
    at_stop = props_state(model, data, "door")["angle_deg"]
    data.qfrc_applied[:] = 0.0
    for _ in range(1500):  # the palm stays where it stopped
        mujoco.mj_step(model, data)
    return at_stop, props_state(model, data, "door"), float(data.qvel[hinge])


def test_door_opens_only_as_far_as_pushed_and_the_handle_springs_back():
    door = Door(type="door")  # defaults: left hinge, push, damping 20, frictionloss 10, 20 kg leaf
    at_stop, state, speed = push_open(door, hold_handle=True)
    assert at_stop > 10.0
    assert abs(state["angle_deg"] - at_stop) < 1.0  # dry friction stopped the leaf with the palm
    assert abs(speed) < 1e-3
    assert abs(state["handle_deg"]) < 1.0  # the lever sprang back onto its stop
    assert not state["latched"]  # open: the tongue is past the strike


def test_without_hinge_friction_a_pushed_door_runs_ahead_of_the_palm():
    free = Door(type="door", latch=False, hinge={"frictionloss": 0.0, "damping": 0.0})
    at_stop, state, _ = push_open(free, hold_handle=False)
    assert at_stop > 10.0 and state["angle_deg"] - at_stop > 10.0
    unlatched = Door(type="door", latch=False)  # no handle needed, and friction still stops it
    at_stop, state, _ = push_open(unlatched, hold_handle=False)
    assert at_stop > 10.0 and abs(state["angle_deg"] - at_stop) < 1.0 and not state["latched"]


def test_prop_geoms_and_parts_are_named_by_prop():
    model, data = compiled(
        {
            "table": Table(type="table"),
            "box": Box(type="box", rests_on="table"),
            "door": Door(type="door", position=[2.0, 0.0]),
            "shelf": Shelf(type="shelf", position=[0.0, 2.0]),
            "wall": Wall(type="wall", position=[0.0, -2.0], yaw_deg=-90.0),
        }
    )

    def names(ids):
        return {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(i)) for i in ids}

    assert names(prop_geoms(model, "box")) == {"box"}
    assert {"door/leaf", "door/handle", "door/tongue", "door/strike"} <= names(prop_geoms(model, "door"))
    assert "table/top" in names(prop_geoms(model, "table"))
    assert names(prop_geoms(model, "shelf")) == {"shelf/top", "shelf/panel_0", "shelf/panel_1", "shelf/lip"}
    assert names(prop_geoms(model, "wall")) == {"wall"}
    parts = (("table", Table), ("box", Box), ("door", Door), ("shelf", Shelf), ("wall", Wall))
    for name, model_type in parts:  # every part the language names
        for ref in [name] + [f"{name}.{part}" for part in model_type.parts]:
            assert prop_site(model, ref) >= 0
    assert data.site_xpos[prop_site(model, "box")] == pytest.approx(props_state(model, data, "box")["position"])
    assert data.site_xpos[prop_site(model, "door.handle")] == pytest.approx(
        props_state(model, data, "door")["handle_position"]
    )
    # the door stands on the floor: no part below it, the leaf clear of it
    door_geoms = prop_geoms(model, "door")
    lowest = min(
        data.geom_xpos[g][2] - np.abs(data.geom_xmat[g].reshape(3, 3)[2]) @ model.geom_size[g]
        for g in door_geoms
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
    )
    assert lowest >= -1e-9
    with pytest.raises(KeyError, match="no prop 'cupboard'"):
        props_state(model, data, "cupboard")


@pytest.mark.parametrize("release_deg", [10.0, 25.0, 40.0])
def test_latch_releases_at_the_declared_lever_angle(release_deg):
    door = Door(type="door", handle={"release_deg": release_deg, "max_deg": max(45.0, release_deg + 10)})
    model, data = compiled({"door": door})
    hinge = model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "door/hinge")]
    lever = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "door/handle")
    point = data.site_xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "door/leaf")].copy()
    for i in range(16000):  # lever torque ramps at 0.125 N·m/s, 30 N push on the leaf
        leaf_push(model, data, [30.0, 0.0, 0.0], point)
        data.qfrc_applied[model.jnt_dofadr[lever]] += 0.1 + 1.25e-4 * i
        mujoco.mj_step(model, data)
        if math.degrees(data.qpos[hinge]) > 0.5:  # past the latch's play
            break
    assert math.degrees(data.qpos[hinge]) > 0.5, "never released"
    assert math.degrees(data.qpos[model.jnt_qposadr[lever]]) == pytest.approx(release_deg, abs=1.5)


def test_latch_holds_and_releases_for_varied_doors():
    rng = np.random.default_rng(0)
    for i in range(6):
        mass = float(rng.uniform(10, 40))
        door = Door(
            type="door",
            position=[float(rng.uniform(0.6, 1.0)), float(rng.uniform(-0.2, 0.2))],
            yaw_deg=float(rng.uniform(-30, 30)),
            leaf={
                "width": float(rng.uniform(0.7, 1.1)),
                "height": float(rng.uniform(1.9, 2.2)),
                "thickness": float(rng.uniform(0.03, 0.06)),
                "mass": mass,
            },
            hinge={
                "side": ["left", "right"][i % 2],
                "opens": ["push", "pull"][(i // 2) % 2],
                "frictionloss": 0.5 * mass,
                "damping": mass,
            },
            handle={
                "height": float(rng.uniform(0.9, 1.1)),
                "inset": float(rng.uniform(0.05, 0.1)),
                "release_deg": float(rng.uniform(15, 35)),
            },
        )
        model, data = compiled({"door": door})
        _origin, R = door_frame(model, data)
        direction = R[:, 0] * (1.0 if door.hinge.opens == "push" else -1.0)
        point = data.site_xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "door/handle")].copy()
        lever = model.jnt_dofadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "door/handle")]
        for _ in range(500):
            leaf_push(model, data, 50.0 * direction, point)
            mujoco.mj_step(model, data)
        held = props_state(model, data, "door")
        for _ in range(1000):
            leaf_push(model, data, 50.0 * direction, point)
            data.qfrc_applied[lever] += 1.5
            mujoco.mj_step(model, data)
        opened = props_state(model, data, "door")
        assert held["latched"] and abs(held["angle_deg"]) < 0.2, (i, door, held)
        assert opened["angle_deg"] > 3.0 and not opened["latched"], (i, door, opened)


def test_the_lever_and_the_leaf_stop_firmly_at_their_limits():
    door = Door(type="door")
    model, data = compiled({"door": door})
    lever = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "door/handle")
    for torque, limit in ((-7.0, 0.0), (7.0, door.handle.max_deg)):  # a palm pushing the lever up, or hard down
        for _ in range(500):
            data.qfrc_applied[model.jnt_dofadr[lever]] = torque
            mujoco.mj_step(model, data)
        assert math.degrees(data.qpos[model.jnt_qposadr[lever]]) == pytest.approx(limit, abs=1.0)
    point = data.site_xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "door/leaf")].copy()
    for _ in range(500):  # pull a push door shut against its stop with 200 N
        leaf_push(model, data, [-200.0, 0.0, 0.0], point)
        mujoco.mj_step(model, data)
    assert props_state(model, data, "door")["angle_deg"] > -0.3


def shove(model, data, name: str, force, seconds: float, then: float = 1.0) -> None:
    """Apply a world force at prop `name`'s centre of mass for `seconds`, then let it settle `then` s."""
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
    for step in range(int((seconds + then) / model.opt.timestep)):
        data.xfrc_applied[body, :3] = force if step * model.opt.timestep < seconds else 0.0
        mujoco.mj_step(model, data)


@pytest.mark.parametrize("height, yaw", [(1.0, 0.0), (0.8, 30.0), (1.3, -90.0)])
def test_a_box_rests_on_a_shelf_at_its_height_and_stays(height, yaw):
    shelf = Shelf(type="shelf", position=[0.6, 0.2], yaw_deg=yaw, height=height)
    box = Box(type="box", position=[0.6, 0.2, 0.0], rests_on="shelf", size=[0.15, 0.25, 0.15], mass=2.0, yaw_deg=yaw)
    model, data = compiled({"shelf": shelf, "box": box})
    assert props_state(model, data, "box")["bottom"] == pytest.approx(height, abs=1e-9)
    top = top_surface(model, data, "shelf")
    assert top.height == pytest.approx(height) and top.covers(np.array([0.6, 0.2, 0.0]))
    assert props_state(model, data, "shelf")["top_center"] == pytest.approx([0.6, 0.2, height])
    for _ in range(2000):
        mujoco.mj_step(model, data)
    end = props_state(model, data, "box")
    assert abs(end["bottom"] - height) < 0.002 and np.linalg.norm(end["displacement"]) < 0.002
    assert end["tilt_deg"] < 0.2 and abs(box_support_gap(model, data, "box")) < 0.002


@pytest.mark.parametrize("lip, stays", [(0.03, True), (0.0, False)])
def test_the_shelf_lip_stops_a_box_slid_to_the_back(lip, stays):
    """24 N on a 2 kg box (friction 1: 19.6 N) slides it to the back edge; the lip keeps it on the
    board, without a lip it goes over the edge."""
    shelf = Shelf(type="shelf", position=[0.6, 0.0], size=[0.35, 0.8], height=1.0, lip_height=lip)
    box = Box(type="box", position=[0.55, 0.0, 0.0], rests_on="shelf", size=[0.15, 0.15, 0.1], mass=2.0)
    model, data = compiled({"shelf": shelf, "box": box})
    shove(model, data, "box", [24.0, 0.0, 0.0], 2.0)
    end = props_state(model, data, "box")
    back_inside = 0.6 + 0.35 / 2 - (0.015 if lip else 0.0)  # the lip's inner face
    if stays:
        assert end["position"][0] + 0.075 == pytest.approx(back_inside, abs=0.003)  # against the lip
        assert abs(end["bottom"] - 1.0) < 0.002 and end["tilt_deg"] < 2.0  # may lean ~1° on the lip
    else:
        assert end["bottom"] < 0.2  # fell off the back onto the floor


def test_a_wall_stops_a_pushed_box_and_does_not_move():
    wall = Wall(type="wall", position=[1.0, 0.0], thickness=0.1)
    box = Box(type="box", position=[0.6, 0.0, 0.1], size=[0.2, 0.2, 0.2], mass=2.0)
    model, data = compiled({"wall": wall, "box": box})
    state = props_state(model, data, "wall")
    assert state["plane_point"] == pytest.approx([0.95, 0.0, 0.0]) and state["plane_normal"] == pytest.approx([1, 0, 0])
    assert state["height"] == pytest.approx(2.2)
    shove(model, data, "box", [200.0, 0.0, 0.0], 1.0, then=0.5)  # 200 N: into the wall and held there
    assert props_state(model, data, "box")["position"][0] + 0.1 == pytest.approx(0.95, abs=0.003)
    assert props_state(model, data, "wall") == state  # static: welded to the world


def test_a_wall_and_a_shelf_are_seen_by_the_depth_camera():
    scene = {"wall": Wall(type="wall", position=[1.5, 0.0]), "shelf": Shelf(type="shelf", position=[0.8, 0.0])}
    spec = build_props_scene(scene)
    eye = np.array([0.0, 0.0, 1.2])
    spec.worldbody.add_camera(name="eye", pos=eye.tolist(), quat=look_at(eye, eye + [1.0, 0, 0]).tolist(), fovy=58.0)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    camera = DepthCamera(model, "eye", max_range=3.0)
    image = camera.render(data)
    hit = camera.hit_geoms()
    wall = hit == mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "wall")
    assert wall[28:36].all() and np.abs(image[wall] - 1.45).max() < 1e-6  # its face, square to the axis
    shelf = np.isin(hit, prop_geoms(model, "shelf"))
    assert shelf.any() and image[shelf].min() == pytest.approx(0.8 - 0.35 / 2, abs=1e-6)  # the board's front
