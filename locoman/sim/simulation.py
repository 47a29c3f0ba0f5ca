"""MuJoCo simulation of a robot on a floor: reset, servo commands, stepping, measured state, faults.

Physics runs at 1 kHz by default; a controller sends joint position targets (and velocity
feed-forward) and steps the physics `substeps` times per control tick. Instability (NaN, MuJoCo
warnings, huge accelerations) is reported as a `fault` string, never raised.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from locoman.robot.description import RobotDescription, load_robot_description
from locoman.robot.models import JointMap, build_mjspec


@dataclass
class RobotState:
    """What the robot measures (and what the simulator knows exactly), joints in description order."""

    time: float
    base_position: np.ndarray  # world, m
    base_quat_wxyz: np.ndarray  # MuJoCo order
    base_linear_velocity: np.ndarray  # world, m/s
    base_angular_velocity: np.ndarray  # trunk frame, rad/s (MuJoCo free-joint convention)
    q: np.ndarray  # joint angles, rad
    qd: np.ndarray  # joint velocities, rad/s
    com: np.ndarray  # world, m
    com_velocity: np.ndarray  # world, m/s
    foot_force: dict[str, np.ndarray] = field(default_factory=dict)  # floor reaction on each sole (world, N)
    foot_pose: dict[str, np.ndarray] = field(default_factory=dict)  # 4x4 world pose of each sole frame (leg kinematics)
    hand_pose: dict[str, np.ndarray] = field(default_factory=dict)  # 4x4 world pose of each hand frame (arm kinematics)
    imu_quat_wxyz: np.ndarray | None = None
    imu_gyro: np.ndarray | None = None
    imu_acc: np.ndarray | None = None

    @property
    def trunk_rotation(self) -> np.ndarray:
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, self.base_quat_wxyz)
        return R.reshape(3, 3)

    @property
    def tilt(self) -> float:
        """Angle between the trunk's z axis and the world's (rad)."""
        w, x, y, z = self.base_quat_wxyz
        r22 = 1.0 - 2.0 * (x * x + y * y)  # R[2, 2] of the unit quaternion
        return math.acos(min(1.0, max(-1.0, r22)))

    @property
    def yaw(self) -> float:
        w, x, y, z = self.base_quat_wxyz
        return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class Simulation:
    """One robot (optionally with props already in `spec`) in MuJoCo."""

    def __init__(self, robot: RobotDescription | str = "bhr10", *, spec: mujoco.MjSpec | None = None,
                 timestep: float = 0.001, elliptic_cones: bool = True):
        self.description = robot if isinstance(robot, RobotDescription) else load_robot_description(robot)
        self.spec = spec if spec is not None else build_mjspec(self.description, timestep=timestep,
                                                               elliptic_cones=elliptic_cones)
        self.model = self.spec.compile()
        self.data = mujoco.MjData(self.model)
        self.jmap = JointMap.build(self.description, self.model)  # MuJoCo side only: no PlaCo load
        self.trunk_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "trunk")
        self.fault: str | None = None
        self._pushes: list[tuple[int, float, float, np.ndarray]] = []  # (body, t_start, t_end, force)
        self._sensor = {mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_SENSOR, i): (self.model.sensor_adr[i], self.model.sensor_dim[i])
                        for i in range(self.model.nsensor)}
        # (side, sole site id, force sensor slice) for each foot with a force/torque sensor
        self._feet = []
        for side in ("left", "right"):
            sensor = self.description.sensors.get(f"{side}_foot_ft")
            if sensor is not None:
                adr, dim = self._sensor[f"{side}_foot_ft_force"]
                site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, sensor.site)
                self._feet.append((side, site, slice(adr, adr + dim)))
        # sole and hand frames: left foot, right foot, left hand, right hand
        self._limb_sites = np.array([mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, getattr(group, side))
                                     for group in (self.description.feet, self.description.hands)
                                     for side in ("left", "right")])
        # one gather per tick: the F/T sites and their force sensors' addresses
        self._ft_sides = [side for side, _, _ in self._feet]
        self._ft_sites = np.array([site for _, site, _ in self._feet], dtype=int)
        self._ft_adr = np.array([[f.start + k for k in range(3)] for _, _, f in self._feet], dtype=int).reshape(-1, 3)
        self._imu = {k: np.arange(a, a + d) for k, (a, d) in self._sensor.items() if k.startswith("imu_")}
        self._bad = [int(w) for w in (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS,
                                      mujoco.mjtWarning.mjWARN_BADQVEL)]

    @property
    def timestep(self) -> float:
        return float(self.model.opt.timestep)

    @property
    def time(self) -> float:
        return float(self.data.time)

    def reset(self, posture: dict[str, float] | None = None, *, xy=(0.0, 0.0), yaw: float = 0.0) -> RobotState:
        """Put the robot at `posture` (default: the description's) with its lowest sole point on the floor."""
        mujoco.mj_resetData(self.model, self.data)
        self.fault = None
        self._pushes = []
        angles = self.description.default_posture() | (posture or {})
        q = np.array([angles[n] for n in self.jmap.joint_names])
        self.data.qpos[self.jmap.mj_qpos] = q
        self.data.qpos[0:2] = xy
        self.data.qpos[3:7] = [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]
        self.data.qpos[2] = 1.0
        mujoco.mj_kinematics(self.model, self.data)
        feet = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, f)
                for f in (self.description.feet.left, self.description.feet.right)]
        self.data.qpos[2] -= min(self.data.site_xpos[f][2] for f in feet)
        self.set_command(q)
        mujoco.mj_forward(self.model, self.data)
        return self.state()

    def set_command(self, q_target: np.ndarray, qd_target: np.ndarray | None = None) -> None:
        """Joint position targets and velocity feed-forward (description order)."""
        self.data.ctrl[self.jmap.mj_pos_actuator] = q_target
        self.data.ctrl[self.jmap.mj_vel_actuator] = 0.0 if qd_target is None else qd_target

    def push(self, force_world, duration: float, start: float | None = None, body: str = "trunk") -> None:
        """Apply a force (N, world frame) at a body's CoM for `duration` s from `start` (default: now)."""
        t0 = self.time if start is None else start
        bid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, body)
        if bid < 0:
            raise KeyError(f"no body '{body}'")
        self._pushes.append((bid, t0, t0 + duration, np.asarray(force_world, float)))

    def step(self, n: int = 1) -> str | None:
        """Advance n physics steps; returns (and keeps) a fault description when physics went wrong."""
        if self.fault:
            return self.fault
        for _ in range(n):
            if self._pushes:
                self.data.xfrc_applied[:, :3] = 0.0
                for bid, t0, t1, f in self._pushes:
                    if t0 <= self.data.time < t1:
                        self.data.xfrc_applied[bid, :3] += f
            mujoco.mj_step(self.model, self.data)
        counts = self.data.warning.number[self._bad]
        if counts.any() or not np.isfinite(self.data.qpos).all():
            warnings = [mujoco.mjtWarning(w) for w, n in zip(self._bad, counts) if n > 0]
            self.fault = f"physics instability at t={self.data.time:.3f} s ({', '.join(w.name for w in warnings) or 'NaN'})"
        elif np.abs(self.data.qvel).max() > 100.0:
            self.fault = f"physics instability at t={self.data.time:.3f} s (joint speed {np.abs(self.data.qvel).max():.0f})"
        return self.fault

    def sensor(self, name: str) -> np.ndarray:
        adr, dim = self._sensor[name]
        return self.data.sensordata[adr:adr + dim].copy()

    def state(self) -> RobotState:
        d, jm = self.data, self.jmap
        mujoco.mj_subtreeVel(self.model, d)
        root = self.trunk_id  # the robot's subtree only: props in the scene are not part of its CoM
        # MuJoCo's force sensor gives the force of the parent (foot) on the sole plate, in the site
        # frame; rotated to the world and negated it is the load the sole carries, i.e. the floor's
        # reaction on the robot, +z when standing.
        R = d.site_xmat[self._ft_sites].reshape(-1, 3, 3)
        forces = -np.einsum("nij,nj->ni", R, d.sensordata[self._ft_adr])
        feet = dict(zip(self._ft_sides, forces))
        T = np.zeros((4, 4, 4))
        T[:, :3, :3] = d.site_xmat[self._limb_sites].reshape(4, 3, 3)
        T[:, :3, 3] = d.site_xpos[self._limb_sites]
        T[:, 3, 3] = 1.0
        imu = self._imu
        return RobotState(
            time=float(d.time), base_position=d.qpos[0:3].copy(), base_quat_wxyz=d.qpos[3:7].copy(),
            base_linear_velocity=d.qvel[0:3].copy(), base_angular_velocity=d.qvel[3:6].copy(),
            q=d.qpos[jm.mj_qpos], qd=d.qvel[jm.mj_dof],  # fancy indexing copies
            com=d.subtree_com[root].copy(), com_velocity=d.subtree_linvel[root].copy(), foot_force=feet,
            foot_pose={"left": T[0], "right": T[1]}, hand_pose={"left": T[2], "right": T[3]},
            imu_quat_wxyz=d.sensordata[imu["imu_quat"]] if imu else None,
            imu_gyro=d.sensordata[imu["imu_gyro"]] if imu else None,
            imu_acc=d.sensordata[imu["imu_acc"]] if imu else None,
        )
