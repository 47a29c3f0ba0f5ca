"""The one robot model, loaded into PlaCo (whole-body control) and into MuJoCo (physics).

PlaCo reads the MJCF with `placo.Flags.mjcf`; MuJoCo reads the same file into an `MjSpec` and gets
what only the simulator needs: the free joint, a floor, one position and one velocity servo per
joint (kp, kv from robot.yaml), torque limits, foot force/torque and trunk IMU sensors, the head
camera, and the palm pads. Joints are always mapped by name (the two engines need not order them
the same); base quaternions are x, y, z, w in PlaCo and w, x, y, z in MuJoCo.
"""

from __future__ import annotations

import contextlib
import os
import sys
from dataclasses import dataclass

import mujoco
import numpy as np
import placo

from locoman.robot.description import RobotDescription, load_robot_description

#: MuJoCo collision bits: robot geoms collide with world geoms (contype 1, MuJoCo's default) but
#: never with each other (MuJoCo filters only parent-child pairs by itself, DESIGN 3).
ROBOT_CONTYPE, ROBOT_CONAFFINITY = 2, 1

#: MuJoCo's no-slip pass after the main solver (`opt.noslip_iterations`). Its soft contacts let a
#: tangentially loaded contact creep: with elliptic cones and impratio 10 a box squeezed at 100-150 N
#: still slid 4 cm down the palms and pitched by 18° in 18 s of carrying, moving its load onto the
#: paddles' edges until it fell while the robot turned (docs/robot.md). Five iterations stop the creep.
NOSLIP_ITERATIONS = 5


def contact_options(option: mujoco.MjOption | mujoco.MjsOption) -> None:
    """Every model's contact settings: elliptic friction cones, impratio 10, the no-slip pass."""
    option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC  # the pyramidal cone lets a squeezed box creep (DESIGN 5b)
    option.impratio = 10.0
    option.noslip_iterations = NOSLIP_ITERATIONS


@contextlib.contextmanager
def _quiet_stdout():
    """PlaCo prints 'Loading model' and warnings from C++: keep them out of our stdout/stderr."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        for fd, copy in ((1, saved[0]), (2, saved[1])):
            os.dup2(copy, fd)
            os.close(copy)
        os.close(devnull)


def _describe(robot: RobotDescription | str) -> RobotDescription:
    return robot if isinstance(robot, RobotDescription) else load_robot_description(robot)


def load_placo(robot: RobotDescription | str) -> placo.HumanoidRobot:
    """A `placo.HumanoidRobot` with the description's joint, velocity and torque limits."""
    desc = _describe(robot)
    with _quiet_stdout():
        model = placo.HumanoidRobot(str(desc.model_path), placo.Flags.mjcf | placo.Flags.ignore_collisions)
    for j in desc.joints:
        model.set_joint_limits(j.name, j.lower, j.upper)
        model.set_velocity_limit(j.name, j.velocity_limit)
        model.set_torque_limit(j.name, j.torque_limit)
    return model


def _add_palm_pad(spec: mujoco.MjSpec, site: mujoco.MjsSite, name: str, surface) -> None:
    """A thin pad on two passive spring hinges at the palm site (DESIGN 5b: conforms to a box face).

    The pad's mass is taken out of the hand body, keeping the hand's total mass and centre of mass,
    so PlaCo and MuJoCo still agree on mass and CoM with the pad at rest.
    """
    pad = surface.pad
    hand = site.parent
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.asarray(site.quat, float))
    normal = rot.reshape(3, 3)[:, 2]
    pad_com = np.asarray(site.pos, float) + normal * pad.thickness / 2
    m_hand = hand.mass
    hand.ipos = (m_hand * np.asarray(hand.ipos, float) - pad.mass * pad_com) / (m_hand - pad.mass)
    hand.mass = m_hand - pad.mass
    body = hand.add_body(name=f"{name}_pad", pos=site.pos, quat=site.quat)
    for axis, tag in (((1, 0, 0), "x"), ((0, 1, 0), "y")):
        body.add_joint(
            name=f"{name}_pad_{tag}",
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=axis,
            stiffness=pad.stiffness,
            damping=pad.damping,
            range=[-pad.range, pad.range],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            armature=1e-4,
        )
    half = [surface.size[0] / 2, surface.size[1] / 2, pad.thickness / 2]
    body.add_geom(
        name=f"{name}_pad",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=half,
        pos=[0, 0, pad.thickness / 2],
        mass=pad.mass,
        friction=[surface.friction, 0.02, 0.001],
        condim=3,
        contype=ROBOT_CONTYPE,
        conaffinity=ROBOT_CONAFFINITY,
        rgba=[0.9, 0.45, 0.1, 1],
    )


def build_mjspec(
    robot: RobotDescription | str,
    *,
    floor: bool = True,
    palm_pads: bool = True,
    timestep: float = 0.001,
    elliptic_cones: bool = True,
) -> mujoco.MjSpec:
    """The robot as an `MjSpec` ready to compile, or to compose with props before compiling.

    Actuators: `<joint>` is a position servo (kp), `<joint>_vel` a velocity servo (kv) whose control
    is the velocity feed-forward; their sum is clamped to the joint's torque limit.
    Sensors: `<ft>_force`, `<ft>_torque` per force/torque site; `imu_quat`, `imu_gyro`, `imu_acc`.
    """
    desc = _describe(robot)
    spec = mujoco.MjSpec.from_file(str(desc.model_path))
    spec.modelname = desc.name
    spec.compiler.degree = False
    opt = spec.option
    opt.timestep = timestep
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST  # stiff servos' damping, implicitly
    if elliptic_cones:  # False: MuJoCo's defaults (pyramidal cone, impratio 1, no no-slip pass)
        contact_options(opt)
    trunk = spec.body("trunk")
    trunk.add_freejoint(name="root")
    if floor:
        spec.worldbody.add_geom(
            name="floor",
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[0, 0, 0.05],
            rgba=[0.55, 0.6, 0.65, 1],
            friction=[1.0, 0.02, 0.001],
        )
        spec.worldbody.add_light(
            name="sun", pos=[0, -1, 3], dir=[0, 0.3, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
        )
    for j in desc.joints:
        joint = spec.joint(j.name)
        joint.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
        joint.actfrcrange = [-j.torque_limit, j.torque_limit]
        pos = spec.add_actuator(name=j.name, target=j.name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        pos.set_to_position(kp=j.kp, kv=0.0)
        vel = spec.add_actuator(name=f"{j.name}_vel", target=j.name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        vel.set_to_velocity(kv=j.kv)
    site_type = mujoco.mjtObj.mjOBJ_SITE
    for name, sensor in desc.sensors.items():
        if sensor.type == "force_torque":
            spec.add_sensor(
                name=f"{name}_force", type=mujoco.mjtSensor.mjSENS_FORCE, objtype=site_type, objname=sensor.site
            )
            spec.add_sensor(
                name=f"{name}_torque", type=mujoco.mjtSensor.mjSENS_TORQUE, objtype=site_type, objname=sensor.site
            )
        else:
            spec.add_sensor(
                name=f"{name}_quat", type=mujoco.mjtSensor.mjSENS_FRAMEQUAT, objtype=site_type, objname=sensor.site
            )
            spec.add_sensor(
                name=f"{name}_gyro", type=mujoco.mjtSensor.mjSENS_GYRO, objtype=site_type, objname=sensor.site
            )
            spec.add_sensor(
                name=f"{name}_acc", type=mujoco.mjtSensor.mjSENS_ACCELEROMETER, objtype=site_type, objname=sensor.site
            )
    cam = desc.camera
    cam_site = spec.site(cam.site)
    cam_site.parent.add_camera(
        name=cam.name, pos=cam_site.pos, quat=cam_site.quat, fovy=cam.fovy_deg, resolution=[cam.width, cam.height]
    )
    if palm_pads:
        for name, surface in desc.spec.contact_surfaces.items():
            if surface.pad is not None:
                _add_palm_pad(spec, spec.site(surface.frame), name, surface)
    return spec


@dataclass(frozen=True)
class JointMap:
    """Index arrays that move joint vectors between the description's order and each engine, by name.

    Vectors in locoman's API are in description (model-file) order: `joint_names`.
    """

    joint_names: list[str]
    mj_qpos: np.ndarray  # qpos address of each joint in MuJoCo
    mj_dof: np.ndarray  # qvel address
    mj_pos_actuator: np.ndarray
    mj_vel_actuator: np.ndarray
    placo_q: np.ndarray  # index in placo's state.q (empty without a PlaCo model)
    placo_v: np.ndarray  # index in placo's state.qd

    @classmethod
    def build(cls, desc: RobotDescription, model: mujoco.MjModel, robot: placo.HumanoidRobot | None = None) -> JointMap:
        names = desc.joint_names
        jid = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in names]
        act = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in names]
        vact = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, f"{n}_vel") for n in names]
        if min(jid + act + vact) < 0:
            raise ValueError("MuJoCo model lacks a joint or actuator of the description")
        return cls(
            joint_names=list(names),
            mj_qpos=np.array([model.jnt_qposadr[i] for i in jid]),
            mj_dof=np.array([model.jnt_dofadr[i] for i in jid]),
            mj_pos_actuator=np.array(act),
            mj_vel_actuator=np.array(vact),
            placo_q=np.array([robot.get_joint_offset(n) for n in names] if robot is not None else [], dtype=int),
            placo_v=np.array([robot.get_joint_v_offset(n) for n in names] if robot is not None else [], dtype=int),
        )


def quat_xyzw_to_wxyz(q) -> np.ndarray:
    q = np.asarray(q, float)
    return np.array([q[3], q[0], q[1], q[2]])


def quat_wxyz_to_xyzw(q) -> np.ndarray:
    q = np.asarray(q, float)
    return np.array([q[1], q[2], q[3], q[0]])


_EYE4 = np.eye(4)


def mujoco_frame_address(model: mujoco.MjModel, frame: str) -> tuple[bool, int]:
    """(is a site, its id) of the site, else the body, named `frame`; KeyError if neither."""
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, frame)
    if sid >= 0:
        return True, sid
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, frame)
    if bid < 0:
        raise KeyError(frame)
    return False, bid


def mujoco_pose_at(data: mujoco.MjData, address: tuple[bool, int]) -> np.ndarray:
    """4x4 world pose of the site or body at `address` (`mujoco_frame_address`), after mj_kinematics."""
    site, i = address
    T = _EYE4.copy()  # a copy costs a fifth of `np.eye(4)`: stage programs read frames every tick
    if site:
        T[:3, :3] = data.site_xmat[i].reshape(3, 3)
        T[:3, 3] = data.site_xpos[i]
    else:
        T[:3, :3] = data.xmat[i].reshape(3, 3)
        T[:3, 3] = data.xpos[i]
    return T


def mujoco_frame_pose(model: mujoco.MjModel, data: mujoco.MjData, frame: str) -> np.ndarray:
    """4x4 world pose of a body or site named `frame` (after mj_kinematics)."""
    return mujoco_pose_at(data, mujoco_frame_address(model, frame))


@dataclass(frozen=True)
class Agreement:
    """How far PlaCo and MuJoCo disagree (max over the sampled configurations)."""

    ok: bool
    tolerance: float
    mass_error: float
    com_error: float
    frame_error: float
    worst_frame: str
    samples: int


def models_agree(
    robot: RobotDescription | str, *, samples: int = 5, seed: int = 0, tolerance: float = 1e-6
) -> Agreement:
    """Compare total mass, CoM and every declared frame's pose at random base poses and joint angles."""
    desc = _describe(robot)
    pl = load_placo(desc)
    model = build_mjspec(desc).compile()
    data = mujoco.MjData(model)
    jmap = JointMap.build(desc, model, pl)
    rng = np.random.default_rng(seed)
    lo = np.array([j.lower for j in desc.joints])
    hi = np.array([j.upper for j in desc.joints])
    mj_mass = float(model.body_subtreemass[0])
    mass_err = abs(mj_mass - pl.total_mass())
    com_err = frame_err = 0.0
    worst = ""
    for _ in range(samples):
        angles = rng.uniform(lo, hi)
        pos = rng.uniform([-1, -1, 0.5], [1, 1, 1.5])
        quat_wxyz = rng.normal(size=4)
        quat_wxyz /= np.linalg.norm(quat_wxyz)
        data.qpos[:] = model.qpos0  # pad hinges at rest
        data.qpos[0:3] = pos
        data.qpos[3:7] = quat_wxyz
        data.qpos[jmap.mj_qpos] = angles
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        q = pl.state.q.copy()
        q[0:3] = pos
        q[3:7] = quat_wxyz_to_xyzw(quat_wxyz)
        q[jmap.placo_q] = angles
        pl.state.q = q
        pl.update_kinematics()
        com_err = max(com_err, float(np.linalg.norm(data.subtree_com[0] - pl.com_world())))
        for f in desc.frame_names:
            err = float(np.abs(mujoco_frame_pose(model, data, f) - pl.get_T_world_frame(f)).max())
            if err > frame_err:
                frame_err, worst = err, f
    ok = max(mass_err, com_err, frame_err) <= tolerance
    return Agreement(ok, tolerance, mass_err, com_err, frame_err, worst, samples)
