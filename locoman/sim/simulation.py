"""MuJoCo simulation of a robot on a floor: reset, servo commands, stepping, measured state, faults.

Physics runs at 1 kHz by default; a controller sends joint position targets (and velocity
feed-forward) and steps the physics `substeps` times per control tick. Instability (NaN, MuJoCo
warnings, huge accelerations) is reported as a `fault` string, never raised.

`state()` and `step()` run every control tick, next to a few hundred microseconds of physics and
QP: they copy MuJoCo's buffers once and compute the rest on first use, in plain floats where a
handful of numbers is all there is (numpy's per-call cost dominates 3-vectors).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from locoman.robot.description import RobotDescription, load_robot_description
from locoman.robot.models import JointMap, build_mjspec

#: rad/s (or m/s): a generalised velocity beyond this is taken for a physics instability
MAX_JOINT_SPEED = 100.0


@dataclass(frozen=True)
class StateLayout:
    """Where a `RobotState` finds each quantity in its snapshot of MuJoCo's buffers (one per Simulation)."""

    qpos: np.ndarray  # qpos address of each joint, description order
    dof: np.ndarray  # qvel address of each joint
    ft_sides: tuple[str, ...]  # feet with a force/torque sensor
    limb_sites: np.ndarray  # left sole, right sole, left hand, right hand
    imu: dict[str, slice]  # imu_quat, imu_gyro, imu_acc in sensordata
    ft_site_rows: slice | np.ndarray  # their sites, as a slice where evenly spaced (a view, not a gather)
    ft_force_rows: slice | np.ndarray  # the force sensors' block (slice) or their (n, 3) addresses
    ft_force_stride: int  # row length of that block, 0 with addresses


def _force_rows(adr: np.ndarray) -> tuple[slice | np.ndarray, int]:
    """Force sensor addresses (n, 3) as one evenly strided block of sensordata, where they are one."""
    if len(adr) > 1 and (adr == adr[:, :1] + np.arange(3)).all():
        starts = _as_slice(adr[:, 0])
        if isinstance(starts, slice) and starts.step >= 3:
            return slice(starts.start, starts.start + starts.step * len(adr)), starts.step
    return adr, 0


class RobotState:
    """What the robot measures (and what the simulator knows exactly), joints in description order.

    A snapshot: `Simulation.state()` copies MuJoCo's buffers once and the quantities are read
    from that copy on first use.

    time (s); base_position (world, m); base_quat_wxyz (MuJoCo order); base_linear_velocity (world,
    m/s); base_angular_velocity (trunk frame, rad/s, MuJoCo's free-joint convention); q, qd (joint
    angles, rad, and velocities, rad/s); com, com_velocity (the robot's, world); foot_force (floor
    reaction on each sole, world, N); foot_pose, hand_pose (4x4 world poses of the sole and hand
    frames); imu_quat_wxyz, imu_gyro, imu_acc (None without an IMU). Fast readouts for the control
    loop, in plain floats: foot_force_total, foot_normal_force, sole_xy; hand_position.
    """

    __slots__ = (
        "_layout",
        "_poses",
        "_q",
        "_qd",
        "_qpos",
        "_qvel",
        "_reaction",
        "_sensors",
        "_xmat",
        "_xpos",
        "com",
        "com_velocity",
        "time",
    )
    # readouts computed on first use
    _q: np.ndarray | None
    _qd: np.ndarray | None
    _reaction: list[list[float]] | None
    _poses: np.ndarray | None

    def __init__(
        self,
        time: float,
        qpos: np.ndarray,
        qvel: np.ndarray,
        sensors: np.ndarray,
        site_xpos: np.ndarray,
        site_xmat: np.ndarray,
        com: np.ndarray,
        com_velocity: np.ndarray,
        layout: StateLayout,
    ):
        self.time, self.com, self.com_velocity = time, com, com_velocity
        self._qpos, self._qvel, self._sensors, self._xpos, self._xmat = qpos, qvel, sensors, site_xpos, site_xmat
        self._layout = layout
        self._q = self._qd = self._reaction = self._poses = None

    base_position = property(lambda self: self._qpos[0:3])
    base_quat_wxyz = property(lambda self: self._qpos[3:7])
    base_linear_velocity = property(lambda self: self._qvel[0:3])
    base_angular_velocity = property(lambda self: self._qvel[3:6])

    @property
    def q(self) -> np.ndarray:
        if self._q is None:
            self._q = self._qpos[self._layout.qpos]
        return self._q

    @property
    def qd(self) -> np.ndarray:
        if self._qd is None:
            self._qd = self._qvel[self._layout.dof]
        return self._qd

    def _reactions(self) -> list[list[float]]:
        """The floor's reaction on each F/T sole (world, N) as plain floats, computed once.

        MuJoCo's force sensor gives the force of the parent (foot) on the sole plate, in the site
        frame; rotated to the world and negated it is the load the sole carries, i.e. the floor's
        reaction on the robot, +z when standing.
        """
        if self._reaction is None:
            layout = self._layout
            R = self._xmat[layout.ft_site_rows]  # a view where the layout allows
            force = self._sensors[layout.ft_force_rows]
            if layout.ft_force_stride:
                force = force.reshape(-1, layout.ft_force_stride)[:, :3]
            reactions = []
            for r, (x, y, z) in zip(R.tolist(), force.tolist()):  # r: a 3x3 rotation, row-major
                # -R @ f in floats, summed as numpy's einsum sums three terms on this machine (the
                # first and third, then the second): the same bits, without its call (~3 µs a tick)
                reactions.append(
                    [
                        -((r[0] * x + r[2] * z) + r[1] * y),
                        -((r[3] * x + r[5] * z) + r[4] * y),
                        -((r[6] * x + r[8] * z) + r[7] * y),
                    ]
                )
            self._reaction = reactions
        return self._reaction

    @property
    def foot_force(self) -> dict[str, np.ndarray]:
        return {side: np.array(f) for side, f in zip(self._layout.ft_sides, self._reactions())}

    @property
    def foot_force_total(self) -> list[float]:
        """The reaction on all F/T soles together (world, N), 3 floats: the momentum observer's input."""
        forces = self._reactions()
        if len(forces) == 2:
            (ax, ay, az), (bx, by, bz) = forces
            return [ax + bx, ay + by, az + bz]
        return [math.fsum(f[k] for f in forces) for k in range(3)]

    @property
    def foot_normal_force(self) -> dict[str, float]:
        """The vertical reaction on each F/T sole (N): which feet carry the robot."""
        return {side: f[2] for side, f in zip(self._layout.ft_sides, self._reactions())}

    @property
    def sole_xy(self) -> dict[str, list[float]]:
        """(x, y) of each sole frame (world, m), plain floats."""
        left, right = self._xpos[self._layout.limb_sites[:2], :2].tolist()
        return {"left": left, "right": right}

    @property
    def hand_position(self) -> dict[str, np.ndarray]:
        """World position of each hand frame (m): the controller's lead limit reads only these."""
        left, right = self._xpos[self._layout.limb_sites[2:]]
        return {"left": left, "right": right}

    def _limb_poses(self) -> np.ndarray:
        if self._poses is None:
            sites = self._layout.limb_sites
            T = np.zeros((4, 4, 4))
            T[:, :3, :3] = self._xmat[sites].reshape(4, 3, 3)
            T[:, :3, 3] = self._xpos[sites]
            T[:, 3, 3] = 1.0
            self._poses = T
        return self._poses

    @property
    def foot_pose(self) -> dict[str, np.ndarray]:
        T = self._limb_poses()
        return {"left": T[0], "right": T[1]}

    @property
    def hand_pose(self) -> dict[str, np.ndarray]:
        T = self._limb_poses()
        return {"left": T[2], "right": T[3]}

    def _imu(self, name: str) -> np.ndarray | None:
        where = self._layout.imu.get(name)
        return None if where is None else self._sensors[where]

    imu_quat_wxyz = property(lambda self: self._imu("imu_quat"))
    imu_gyro = property(lambda self: self._imu("imu_gyro"))
    imu_acc = property(lambda self: self._imu("imu_acc"))

    @property
    def trunk_rotation(self) -> np.ndarray:
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, self.base_quat_wxyz)
        return R.reshape(3, 3)

    @property
    def tilt(self) -> float:
        """Angle between the trunk's z axis and the world's (rad)."""
        _, x, y, _ = self._qpos[3:7].tolist()
        r22 = 1.0 - 2.0 * (x * x + y * y)  # R[2, 2] of the unit quaternion
        return math.acos(min(1.0, max(-1.0, r22)))

    @property
    def yaw(self) -> float:
        w, x, y, z = self._qpos[3:7].tolist()
        return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _as_slice(index: np.ndarray) -> slice | np.ndarray:
    """An evenly spaced index array as a slice (a faster assignment), else the array."""
    step = int(index[1] - index[0]) if len(index) > 1 else 1
    if len(index) and step > 0 and np.array_equal(index, np.arange(index[0], index[0] + step * len(index), step)):
        return slice(int(index[0]), int(index[-1]) + 1, step)
    return index


class Simulation:
    """One robot (optionally with props already in `spec`) in MuJoCo."""

    def __init__(
        self,
        robot: RobotDescription | str = "bhr10",
        *,
        spec: mujoco.MjSpec | None = None,
        timestep: float = 0.001,
        elliptic_cones: bool = True,
    ):
        self.description = robot if isinstance(robot, RobotDescription) else load_robot_description(robot)
        self.spec = (
            spec
            if spec is not None
            else build_mjspec(self.description, timestep=timestep, elliptic_cones=elliptic_cones)
        )
        self.model = self.spec.compile()
        self.data = mujoco.MjData(self.model)
        self.jmap = JointMap.build(self.description, self.model)  # MuJoCo side only: no PlaCo load
        self.trunk_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "trunk")
        self.fault: str | None = None
        self._pushes: list[tuple[int, float, float, np.ndarray]] = []  # (body, t_start, t_end, force)
        self._sensor = {
            mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_SENSOR, i): (
                self.model.sensor_adr[i],
                self.model.sensor_dim[i],
            )
            for i in range(self.model.nsensor)
        }
        # (side, sole site id, force sensor slice) for each foot with a force/torque sensor
        feet = []
        for side in ("left", "right"):
            sensor = self.description.sensors.get(f"{side}_foot_ft")
            if sensor is not None:
                adr, _ = self._sensor[f"{side}_foot_ft_force"]
                site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, sensor.site)
                feet.append((side, site, adr))
        # sole and hand frames: left foot, right foot, left hand, right hand
        limb_sites = np.array(
            [
                mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, getattr(group, side))
                for group in (self.description.feet, self.description.hands)
                for side in ("left", "right")
            ]
        )
        ft_adr = np.array([[adr + k for k in range(3)] for _, _, adr in feet], dtype=int).reshape(-1, 3)
        ft_sites = np.array([site for _, site, _ in feet], dtype=int)
        force_rows, force_stride = _force_rows(ft_adr)
        self._layout = StateLayout(
            qpos=self.jmap.mj_qpos,
            dof=self.jmap.mj_dof,
            ft_sides=tuple(side for side, _, _ in feet),
            limb_sites=limb_sites,
            imu={k: slice(a, a + d) for k, (a, d) in self._sensor.items() if k.startswith("imu_")},
            ft_site_rows=_as_slice(ft_sites) if len(ft_sites) else ft_sites,
            ft_force_rows=force_rows,
            ft_force_stride=force_stride,
        )
        self._bad = [
            int(w)
            for w in (
                mujoco.mjtWarning.mjWARN_BADQACC,
                mujoco.mjtWarning.mjWARN_BADQPOS,
                mujoco.mjtWarning.mjWARN_BADQVEL,
            )
        ]
        self._dt = float(self.model.opt.timestep)
        self._pos_actuators = _as_slice(self.jmap.mj_pos_actuator)
        self._vel_actuators = _as_slice(self.jmap.mj_vel_actuator)
        # views of MjData's buffers, taken once: attribute access on MjData builds a new array
        # object each time, and state()/step() run every control tick
        d = self.data
        self._v = {
            name: getattr(d, name)
            for name in (
                "qpos",
                "qvel",
                "sensordata",
                "site_xpos",
                "site_xmat",
                "subtree_com",
                "subtree_linvel",
                "ctrl",
            )
        }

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
        feet = [
            mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, f)
            for f in (self.description.feet.left, self.description.feet.right)
        ]
        self.data.qpos[2] -= min(self.data.site_xpos[f][2] for f in feet)
        self.set_command(q)
        mujoco.mj_forward(self.model, self.data)
        return self.state()

    def set_command(self, q_target: np.ndarray, qd_target: np.ndarray | None = None) -> None:
        """Joint position targets and velocity feed-forward (description order)."""
        ctrl = self._v["ctrl"]
        ctrl[self._pos_actuators] = q_target
        ctrl[self._vel_actuators] = 0.0 if qd_target is None else qd_target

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
        m, d, dt = self.model, self.data, self._dt
        t_end = d.time + n * dt
        if self._pushes:
            self._pushes = [p for p in self._pushes if p[2] > d.time]  # drop the pushes that are over
            if not self._pushes:
                d.xfrc_applied[:, :3] = 0.0
        if self._pushes:
            for _ in range(n):
                d.xfrc_applied[:, :3] = 0.0
                for bid, t0, t1, f in self._pushes:
                    if t0 <= d.time < t1:
                        d.xfrc_applied[bid, :3] += f
                mujoco.mj_step(m, d)
        else:
            mujoco.mj_step(m, d, n)
        # MuJoCo resets the data (time back to 0) and counts a warning when qpos, qvel or qacc go
        # bad; a squared speed below the limit is also False for NaN. Both checks are cheap; the
        # diagnosis runs only when one fails.
        qvel = self._v["qvel"]
        if abs(d.time - t_end) > 0.5 * dt or not qvel.dot(qvel) < MAX_JOINT_SPEED**2:
            self._diagnose()
        return self.fault

    def _diagnose(self) -> None:
        d = self.data
        counts = d.warning.number[self._bad]
        speed = float(np.abs(d.qvel).max()) if np.isfinite(d.qvel).all() else math.nan
        if counts.any() or not np.isfinite(d.qpos).all() or math.isnan(speed):
            warnings = [mujoco.mjtWarning(w) for w, n in zip(self._bad, counts) if n > 0]
            self.fault = f"physics instability at t={d.time:.3f} s ({', '.join(w.name for w in warnings) or 'NaN'})"
        elif speed > MAX_JOINT_SPEED:
            self.fault = f"physics instability at t={d.time:.3f} s (joint speed {speed:.0f})"

    def sensor(self, name: str) -> np.ndarray:
        adr, dim = self._sensor[name]
        return self.data.sensordata[adr : adr + dim].copy()

    def state(self) -> RobotState:
        """A snapshot of what the robot measures now: a few buffer copies (it runs every control tick)."""
        d, v = self.data, self._v
        mujoco.mj_subtreeVel(self.model, d)
        root = self.trunk_id  # the robot's subtree only: props in the scene are not part of its CoM
        return RobotState(
            float(d.time),
            v["qpos"].copy(),
            v["qvel"].copy(),
            v["sensordata"].copy(),
            v["site_xpos"].copy(),
            v["site_xmat"].copy(),
            v["subtree_com"][root].copy(),
            v["subtree_linvel"][root].copy(),
            self._layout,
        )
