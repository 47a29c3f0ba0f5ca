"""A task's scene as one `MjSpec`: the robot, the floor and every prop of `task.scene`.

Per episode: `sample_task(task, rng)` (the `randomize:` ranges), `build_scene(sampled)`, then
`Simulation(robot, spec=...)` compiles it and `sim.reset(**robot_start(sampled))` puts the robot at
its start pose; the props start where the spec put them (the model's `qpos0`). Rebuilding the spec
per episode is cheap (benchmarks/scene_reset.py): the robot's spec is parsed once per robot and
timestep and copied, and the props are a handful of primitives.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import mujoco
import numpy as np

from locoman.robot.description import RobotDescription, load_robot_description
from locoman.robot.models import ROBOT_CONTYPE, build_mjspec, contact_options
from locoman.sim.props import (
    BoxState,
    PropState,
    add_prop,
    prop_builders,
    prop_geoms,
    prop_names,
    prop_site,
    props_state,
)
from locoman.sim.simulation import Simulation

__all__ = [
    "FOLLOW_CAMERA",
    "box_support_gap",
    "build_props_scene",
    "build_scene",
    "look_at",
    "make_simulation",
    "prop_geoms",
    "prop_site",
    "props_state",
    "robot_start",
    "scene_state",
    "start_contacts",
]

#: The camera `--video` renders from: it keeps its offset from the robot's CoM, not its turns.
FOLLOW_CAMERA = "follow"


@functools.lru_cache(maxsize=8)
def _description(name: str) -> RobotDescription:
    return load_robot_description(name)


@functools.lru_cache(maxsize=8)
def _robot_spec(name: str, timestep: float) -> mujoco.MjSpec:
    """The robot's spec, parsed once: callers get a copy (about 0.3 ms instead of ~2 ms)."""
    return build_mjspec(_description(name), timestep=timestep)


def build_scene(task: Any, *, timestep: float = 0.001) -> mujoco.MjSpec:
    """Robot + floor + props of `task.scene` (a validated, already sampled `TaskSpec`), uncompiled."""
    missing = [p.type for p in task.scene.values() if p.type not in prop_builders]
    if missing:
        raise ValueError(f"the simulator has no builder for prop type(s) {', '.join(sorted(set(missing)))}")
    spec = _robot_spec(task.robot.name, timestep).copy()
    spec.modelname = task.task
    spec.compiler.degree = False  # the robot's spec is in radians; props convert the file's degrees
    contact_options(spec.option)
    for name, prop in task.scene.items():
        add_prop(spec, name, prop, task.scene)
    spec.body("trunk").add_camera(
        name=FOLLOW_CAMERA, mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM, pos=_FOLLOW_EYE, quat=_follow_quat(), fovy=45.0
    )
    return spec


# from behind the robot, on its right, looking at a point 0.6 m in front of the trunk
_FOLLOW_EYE, _FOLLOW_TARGET = [-0.5, -2.6, 0.6], [0.6, 0.0, -0.1]


@functools.lru_cache(maxsize=1)
def _follow_quat() -> list[float]:
    return look_at(np.array(_FOLLOW_EYE), np.array(_FOLLOW_TARGET)).tolist()


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z) of a MuJoCo camera at `eye` looking at `target` (it looks along -z, y up)."""
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.column_stack([right, up, -forward]).ravel())
    return quat


def build_props_scene(scene: dict[str, Any], *, timestep: float = 0.001) -> mujoco.MjSpec:
    """Floor + props, no robot: for testing and measuring props on their own (same options)."""
    spec = mujoco.MjSpec()
    spec.modelname = "props"
    spec.compiler.degree = False
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    contact_options(spec.option)
    spec.worldbody.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[0, 0, 0.05],
        rgba=[0.55, 0.6, 0.65, 1],
        friction=[1.0, 0.02, 0.001],
    )
    spec.worldbody.add_light(name="sun", pos=[0, -1, 3], dir=[0, 0.3, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    for name, prop in scene.items():
        add_prop(spec, name, prop, scene)
    return spec


def make_simulation(task: Any, *, timestep: float = 0.001) -> Simulation:
    """The task's scene compiled into a `Simulation`, reset to the robot's start pose.

    Passes the cached robot description: parsing it again costs ~8 ms per episode.
    """
    sim = Simulation(_description(task.robot.name), spec=build_scene(task, timestep=timestep))
    sim.reset(**robot_start(task))
    return sim


def robot_start(task: Any) -> dict[str, Any]:
    """Keyword arguments of `Simulation.reset` for the task's robot start (angles to radians)."""
    start = task.robot.start
    posture = None if start.posture == "default" else {k: math.radians(v) for k, v in start.posture.items()}
    return {"posture": posture, "xy": tuple(start.position), "yaw": math.radians(start.yaw_deg)}


def scene_state(model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, PropState]:
    """`props_state` of every prop in the model, by name."""
    return {name: props_state(model, data, name) for name in prop_names(model)}


def start_contacts(model: mujoco.MjModel, data: mujoco.MjData, *, depth: float = 1e-3) -> list[tuple[str, str, float]]:
    """Contacts deeper than `depth` (m) that a valid start must not have (after `mj_forward`).

    A valid start has the robot touching only the floor, and props touching only what they rest
    on without sinking into it: anything else is an overlap that physics would resolve by a kick.
    Returns (geom, geom, penetration in m) for each offending contact.
    """
    robot = model.geom_contype == ROBOT_CONTYPE
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")

    def name(g: int) -> str:
        return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom {g}"

    bad = []
    for c in data.contact[: data.ncon]:
        g1, g2 = int(c.geom[0]), int(c.geom[1])
        pen = -float(c.dist)
        robot_floor = (robot[g1] and g2 == floor) or (robot[g2] and g1 == floor)
        if pen > depth and not robot_floor:
            bad.append((name(g1), name(g2), pen))
    return bad


def box_support_gap(model: mujoco.MjModel, data: mujoco.MjData, name: str) -> float:
    """Lowest point of box `name` minus the highest thing under its centre (m; 0 when resting)."""
    state = props_state(model, data, name)
    if not isinstance(state, BoxState):
        raise TypeError(f"{name!r} is not a box")
    gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
    bid = model.geom_bodyid[gid]
    geomid = np.zeros(1, np.int32)
    down = mujoco.mj_ray(model, data, np.asarray(state.position), np.array([0.0, 0.0, -1.0]), None, True, bid, geomid)
    return float(state.bottom - (state.position[2] - down)) if down >= 0 else math.inf
