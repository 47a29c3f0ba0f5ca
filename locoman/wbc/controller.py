"""The whole-body controller: task-space targets in, joint position commands out.

Stage task types drive it through a small stage-agnostic API (see docs/controller.md):
`set_com_target`, `set_trunk_orientation`, `set_hand_target`, `release_hand`, `set_foot_target`,
`set_posture`, `add_contact` / `remove_contact`, `walk`, and once per control period
`tick(measured_state) -> TickResult`. Targets move from their current reference to the new value
along a minimum-jerk profile. Failures (infeasible QP, NaN, fall) come back as a TickResult with
`ok=False` and a reason naming the context (task/stage) the caller set, never as exceptions.

Solvers: "kinematics" (default, PlaCo KinematicsSolver: velocities integrated to position
commands) or "dynamics" (PlaCo DynamicsSolver: eqs. 1-5 of the paper; accelerations integrated
twice to position commands). Both send their one-step reference to stiff joint position servos,
with velocity feed-forward, and close the loop with a DCM stabiliser on the measured CoM.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import placo

from locoman.robot.description import RobotDescription, load_robot_description
from locoman.robot.models import load_placo, quat_wxyz_to_xyzw
from locoman.wbc.interpolation import MinJerkPose, MinJerkVector
from locoman.wbc.observer import ExternalForceObserver, load_compensation
from locoman.wbc.planner import (
    DEFAULT_LEAD,
    BackgroundPlanner,
    InlinePlanner,
    Ticket,
    WalkRequest,
    walk_duration,
)
from locoman.wbc.walking import (
    GRAVITY,
    DcmStabiliser,
    WalkParameters,
    WalkPlan,
    plan_footsteps,
)

Side = Literal["left", "right"]

#: Task weights (soft tasks of one QP). Feet dominate so the support never slides in the model.
#: `arm_posture` holds a free arm's joints (no hand target) to the posture as well: with the
#: whole-body posture's 0.001 alone nothing anchors it and the QP swung it with the other tasks, at
#: 5-10 m/s, into the door leaf and frame (both arms moving opposite ways, as a CoM correction would).
WEIGHTS = {
    "foot": 1000.0,
    "com": 100.0,
    "trunk": 10.0,
    "hand": 100.0,
    "hand_orientation": 10.0,
    "posture": 0.001,
    "arm_posture": 0.1,
}
#: s: a released arm returns from where it is to the posture in this time (not at the speed limit).
ARM_RETURN_DURATION = 1.0
#: the name of each hand's declared contact (`add_contact`), spelled once: read every control tick
HAND_CONTACT = {"left": "left_hand", "right": "right_hand"}


@dataclass(frozen=True, slots=True)
class HandGoal:
    """A controlled hand's final target, as it was given to `set_hand_target`."""

    #: 4x4 pose, in `frame`
    pose: np.ndarray
    #: "world": fixed in the world; "trunk": moves with the trunk (a carried load)
    frame: Literal["world", "trunk"]
    #: whether the hand's orientation is controlled (False: its position only)
    orientation: bool


@dataclass(slots=True)
class TickResult:
    """One control period's output: joint targets (description order) or a failure reason.

    `com_offset`: the stabiliser's (x, y) correction of the CoM reference this tick (m).
    """

    q: np.ndarray
    qd: np.ndarray
    ok: bool = True
    reason: str | None = None
    solve_time_s: float = 0.0
    com_offset: tuple[float, float] = (0.0, 0.0)


def pose(position, rotation=None) -> np.ndarray:
    """A 4x4 pose from a position and an optional 3x3 rotation."""
    T = np.eye(4)
    T[:3, 3] = position
    if rotation is not None:
        T[:3, :3] = rotation
    return T


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


class WholeBodyController:
    """PlaCo whole-body controller for one robot, ticked at `dt` (default 250 Hz, as in the paper)."""

    def __init__(
        self,
        robot: RobotDescription | str = "bhr10",
        *,
        solver: Literal["kinematics", "dynamics"] = "kinematics",
        dt: float = 0.004,
        walk: WalkParameters | None = None,
        stabiliser: DcmStabiliser | None = None,
        fall_height: float | None = 0.5,
        fall_tilt: float | None = 0.7,
        compensate_hand_loads: bool = True,
        planner: Literal["background", "inline"] = "background",
        planner_lead: float = DEFAULT_LEAD,
    ):
        if solver not in ("kinematics", "dynamics"):
            raise ValueError(f"solver must be 'kinematics' or 'dynamics', not {solver!r}")
        self.description = robot if isinstance(robot, RobotDescription) else load_robot_description(robot)
        self.solver_kind = solver
        self.dt = dt
        self.walk_parameters = walk or WalkParameters()
        self.stabiliser = stabiliser or DcmStabiliser()
        # None: no fall check; a task's episode runner leaves falling to the task's `fallen` predicate
        self.fall_height, self.fall_tilt = fall_height, fall_tilt
        self.robot = load_placo(self.description)
        if planner not in ("background", "inline"):
            raise ValueError(f"planner must be 'background' or 'inline', not {planner!r}")
        #: plans walks: in a planner process, the walk starting `lead` s after it is asked for
        #: (the loop never waits on PlaCo), or inline, at once (docs/controller.md)
        self.planner = (
            BackgroundPlanner(self.robot, str(self.description.model_path), planner_lead)
            if planner == "background"
            else InlinePlanner(self.robot)
        )
        self.last_walk: WalkPlan | None = None
        self.mass = float(self.robot.total_mass())
        below_sensors = sum(
            self.description.mass_below_site.get(x.site, 0.0)
            for x in self.description.sensors.values()
            if x.type == "force_torque"
        )
        self.observer = ExternalForceObserver(self.mass, sensed_mass=self.mass - below_sensors)
        self.compensate_hand_loads = compensate_hand_loads
        self.lean_time_constant = 1.0  # s
        #: m: how far a world-frame hand reference may lead the measured hand. A palm pressed on a
        #: door or a lever stops there instead of building up servo force (DESIGN 5b: rate-limit
        #: hand targets). Not applied to trunk-frame targets or hands in a declared contact.
        self.max_hand_lead = 0.025
        self.feedforward_time_constant = 0.02  # s, velocity feed-forward low-pass
        self.joint_names = self.description.joint_names
        self._q_index = np.array([self.robot.get_joint_offset(n) for n in self.joint_names])
        self._v_index = np.array([self.robot.get_joint_v_offset(n) for n in self.joint_names])
        arms = set(self.description.chains["left_arm"]) | set(self.description.chains["right_arm"])
        self._arm_index = np.array([i for i, n in enumerate(self.joint_names) if n in arms])
        # the model's sole poses; PlaCo's humanoid has direct getters for its 'left_foot'/'right_foot'
        self._model_foot = {
            side: (
                getattr(self.robot, f"get_T_world_{side}")
                if frame == f"{side}_foot"
                else (lambda frame=frame: self.robot.get_T_world_frame(frame))
            )
            for side, frame in (("left", self.description.feet.left), ("right", self.description.feet.right))
        }
        foot = self.description.spec.contact_surfaces.get("left_foot")
        self.foot_size: tuple[float, float] = foot.size if foot else (0.22, 0.12)
        self.context = ""
        self.time = 0.0
        self._ready = False
        self._frames: dict[str, np.ndarray] = {}  # `_frame`'s reads since the last kinematics update
        self._pending_walk: tuple[Ticket, float] | None = None  # (ticket, start time) of a walk being planned

    # ------------------------------------------------------------------ setup
    def set_context(self, task: str | None = None, stage: str | None = None) -> None:
        """Name what is running, so failure reasons say where they happened."""
        self.context = "/".join(p for p in (task, stage) if p)

    def reset(self, state) -> None:
        """Start from a measured `RobotState`: the model takes its pose; every target holds still."""
        q = self.robot.state.q.copy()
        q[0:3] = state.base_position
        q[3:7] = quat_wxyz_to_xyzw(state.base_quat_wxyz)
        q[self._q_index] = state.q
        self.robot.state.q = q
        self.robot.state.qd = np.zeros_like(self.robot.state.qd)
        self.robot.state.qdd = np.zeros_like(self.robot.state.qdd)
        self._update_kinematics()
        self.time = float(state.time)
        self._build_solver()
        self._q_prev = state.q.copy()
        self._qd_ff = np.zeros_like(self._q_prev)
        self.stabiliser.reset()
        self._has_ft = bool(getattr(state, "foot_force", None))
        if self._has_ft:
            self.observer.reset(state.com_velocity)
        self._lean = [0.0, 0.0, 0.0]  # floats: see tick()
        self._leaning = False  # the lean filter still holds a non-zero offset
        self._drift_tick = 0
        #: versions of the left foot, right foot and trunk references last sent (None: none yet)
        self._walk_sent: tuple[int | None, int | None, int | None] = (None, None, None)
        self._ff_alpha = self.dt / (self.dt + self.feedforward_time_constant)
        self._drift_xy = [0.0, 0.0]
        # where the measured world is, seen from the model's: soles that slip or land off their
        # planned spot move the robot, not the model; targets and the measured CoM are mapped
        self._drift = np.zeros(3)
        self._walk: WalkPlan | None = None
        if self._pending_walk is not None:
            self._pending_walk[0].cancel()
        self._pending_walk = None
        self._ready = True

    def _build_solver(self) -> None:
        r, d = self.robot, self.description
        if self.solver_kind == "kinematics":
            s = placo.KinematicsSolver(r)
            s.enable_velocity_limits(True)
        else:
            s = placo.DynamicsSolver(r)
            s.enable_torque_limits(True)
            s.enable_velocity_limits(False)
            s.gravity_only = False
            for n in self.joint_names:
                s.set_qdd_safe(
                    n, 50.0
                )  # the default 1 rad/s² limit braking is infeasible on measured state (DESIGN 5b)
        s.mask_fbase(False)
        s.enable_joint_limits(True)
        s.dt = self.dt
        self.solver = s
        self._feet: dict[str, dict[str, Any]] = {}
        #: by contact name: None (a foot off the floor), True (held still) or the dynamics solver's contact
        self._contacts: dict[str, Any] = {}
        for side in ("left", "right"):
            frame = getattr(d.feet, side)
            task = s.add_frame_task(frame, r.get_T_world_frame(frame))
            task.configure(f"{side}_foot", "soft", WEIGHTS["foot"], WEIGHTS["foot"])
            self._feet[side] = {"task": task, "traj": None, "frame": frame}
            self._contacts[f"{side}_foot"] = None
        self._com_task = s.add_com_task(r.com_world())
        self._com_task.configure("com", "soft", WEIGHTS["com"])
        self._trunk_task = s.add_orientation_task("trunk", r.get_T_world_frame("trunk")[:3, :3])
        self._trunk_task.configure("trunk", "soft", WEIGHTS["trunk"])
        self._posture_task = s.add_joints_task()
        self._posture_task.set_joints({n: float(r.get_joint(n)) for n in self.joint_names})
        self._posture_task.configure("posture", "soft", WEIGHTS["posture"])
        self._arm_posture: dict[str, Any] = {}  # by side: the posture task of a free arm's joints
        for side in ("left", "right"):
            task = s.add_joints_task()
            task.set_joints({n: float(r.get_joint(n)) for n in self.description.chains[f"{side}_arm"]})
            task.configure(f"{side}_arm_posture", "soft", WEIGHTS["arm_posture"])
            self._arm_posture[side] = task
        if self.solver_kind == "dynamics":
            for side in ("left", "right"):
                self.add_contact(f"{side}_foot")
        else:
            self._contacts = {"left_foot": True, "right_foot": True}
        self._hands: dict[str, dict[str, Any]] = {}
        #: m by side: while both hands are controlled, how much further towards the other hand each
        #: one's reference lies than its target says (a grip squeezing deeper, `locoman.wbc.stages`)
        self.hand_squeeze: dict[str, float] = {}
        self._com_traj = MinJerkVector(r.com_world(), r.com_world(), self.time, 0.0)
        self._trunk_traj = MinJerkPose(
            pose([0, 0, 0], r.get_T_world_frame("trunk")[:3, :3]),
            pose([0, 0, 0], r.get_T_world_frame("trunk")[:3, :3]),
            self.time,
            0.0,
        )
        self._posture_traj: MinJerkVector | None = None
        self._posture_held: MinJerkVector | None = None  # a finished posture trajectory, already sent

    # ------------------------------------------------------------------ targets
    def _require_ready(self) -> None:
        if not self._ready:
            raise RuntimeError("call reset(measured_state) before setting targets")

    def drift(self) -> np.ndarray:
        """(x, y, 0) offset of the simulator's world from the controller model's, from the loaded soles."""
        return self._drift.copy()

    def com_reference(self) -> np.ndarray:
        """The CoM reference now (world, m)."""
        return self._com_traj.sample(self.time)[0] + self._drift

    def set_com_target(self, xyz, duration: float = 1.0) -> None:
        """Move the CoM reference (world, m) to `xyz` in `duration` s."""
        self._require_ready()
        goal = np.asarray(xyz, float) - self._drift
        self._com_traj = MinJerkVector(self._com_traj.sample(self.time)[0], goal, self.time, duration)

    def shift_com(self, dxyz, duration: float = 1.0) -> None:
        """Move the CoM reference by `dxyz` (world, m) from its current goal."""
        self.set_com_target(self._com_traj.goal + self._drift + np.asarray(dxyz, float), duration)

    def set_trunk_orientation(self, rotation, duration: float = 1.0) -> None:
        """Trunk orientation target: a 3x3 matrix or (roll, pitch, yaw) in rad."""
        self._require_ready()
        R = np.asarray(rotation, float)
        R = rpy_matrix(*R) if R.shape == (3,) else R
        self._trunk_traj = MinJerkPose(self._trunk_traj.sample(self.time), pose([0, 0, 0], R), self.time, duration)

    def set_hand_target(
        self,
        side: Side,
        target,
        duration: float = 1.0,
        *,
        orientation: bool = True,
        frame: Literal["world", "trunk"] = "world",
    ) -> None:
        """Hand frame target: a 4x4 pose, or a position (orientation kept as it is now).

        `frame="trunk"` expresses the target in the trunk frame, so the hand moves with the body
        (carrying a box while walking); "world" keeps it fixed in the world (a door handle).
        """
        self._require_ready()
        if frame not in ("world", "trunk"):
            raise ValueError(f"frame must be 'world' or 'trunk', not {frame!r}")
        hand = getattr(self.description.hands, side)
        T_world_hand = self._hand_reference(side) if side in self._hands else self._model_pose(hand)
        T_now = np.linalg.inv(self._model_pose("trunk")) @ T_world_hand if frame == "trunk" else T_world_hand
        target = np.asarray(target, float)
        goal = target.copy() if target.shape == (4, 4) else pose(target, T_now[:3, :3])
        given = goal.copy()
        if frame == "world":
            goal[:3, 3] -= self._drift
        if side not in self._hands:
            self._hands[side] = {"task": self.solver.add_frame_task(hand, T_world_hand), "frame": hand}
        weight_o = WEIGHTS["hand_orientation"] if orientation else 0.0
        self._hands[side]["task"].configure(f"{side}_hand", "soft", WEIGHTS["hand"], weight_o)
        # a controlled arm goes where its hand must (a squeeze, a lever): only the whole-body posture
        self._arm_posture[side].configure(f"{side}_arm_posture", "soft", 0.0)
        self._hands[side]["traj"] = MinJerkPose(T_now, goal, self.time, duration)
        self._hands[side]["in"] = frame
        self._hands[side]["given"] = given
        self._hands[side]["orientation"] = orientation

    def _hand_reference(self, side: str, trunk: np.ndarray | None = None) -> np.ndarray:
        """The hand's current reference pose in the model's world (`trunk`: the model's trunk pose now)."""
        h = self._hands[side]
        T = h["traj"].sample(self.time)
        if h["in"] != "trunk":
            return T
        return (self._model_pose("trunk") if trunk is None else trunk) @ T

    def release_hand(self, side: Side) -> None:
        """Stop controlling the hand pose; the arm returns to the posture from where it is.

        The return is a trajectory of `ARM_RETURN_DURATION` from the model's arm joints: sent as a
        step, the posture target would swing the arm back at the joints' speed limit.
        """
        if side not in self._hands:
            return
        self.solver.remove_task(self._hands.pop(side)["task"])
        self.hand_squeeze.clear()  # a squeeze needs both hands
        self._arm_posture[side].configure(f"{side}_arm_posture", "soft", WEIGHTS["arm_posture"])
        now = self._posture_now()
        goal = self._posture_traj.goal if self._posture_traj is not None else now.copy()
        for name in self.description.chains[f"{side}_arm"]:
            i = self.joint_names.index(name)
            now[i] = float(self.robot.get_joint(name))
        self._posture_traj = MinJerkVector(now, goal, self.time, max(ARM_RETURN_DURATION, self._posture_left()))

    def _posture_left(self) -> float:
        """Seconds until the posture trajectory under way ends (0 if none)."""
        traj = self._posture_traj
        return 0.0 if traj is None else max(traj.t0 + traj.duration - self.time, 0.0)

    def hand_target(self, side: Side) -> np.ndarray | None:
        """The final target pose of a controlled hand (in the frame it was given in), or None."""
        return self._hands[side]["given"].copy() if side in self._hands else None

    def hand_goal(self, side: Side) -> HandGoal | None:
        """A controlled hand's final target with its frame and whether its orientation counts; None: free."""
        h = self._hands.get(side)
        return None if h is None else HandGoal(h["given"].copy(), h["in"], h["orientation"])

    def external_force(self) -> np.ndarray:
        """The momentum observer's estimate of the non-foot external force on the robot (world, N)."""
        return self.observer.estimate.copy()

    def set_foot_target(self, side: Side, target, duration: float = 1.0) -> None:
        """Move a foot (4x4 pose or position, world). Remove its contact first."""
        self._require_ready()
        if self._contacts.get(f"{side}_foot"):
            raise ValueError(f"the {side} foot is in contact: remove_contact('{side}_foot') first")
        f = self._feet[side]
        T_now = f["task"].T_world_frame if f["traj"] is None else f["traj"].sample(self.time)
        target = np.asarray(target, float)
        goal = target.copy() if target.shape == (4, 4) else pose(target, np.array(T_now)[:3, :3])
        goal[:3, 3] -= self._drift
        f["traj"] = MinJerkPose(np.array(T_now), goal, self.time, duration)

    def set_posture(self, angles: dict[str, float], duration: float = 1.0) -> None:
        """Joint-space posture targets (rad) for any subset of joints (the lowest-weight task)."""
        self._require_ready()
        unknown = set(angles) - set(self.joint_names)
        if unknown:
            raise ValueError(f"unknown joints: {', '.join(sorted(unknown))}")
        now = self._posture_now()
        goal = now.copy()
        for n, v in angles.items():
            goal[self.joint_names.index(n)] = v
        self._posture_traj = MinJerkVector(now, goal, self.time, duration)

    def _posture_now(self) -> np.ndarray:
        if self._posture_traj is not None:
            return self._posture_traj.sample(self.time)[0]
        return np.array([self._posture_task.get_joint(n) for n in self.joint_names])

    def add_contact(self, name: str) -> None:
        """Declare a contact ('left_foot', 'right_foot'; hands for the dynamics solver): it holds still."""
        side = name.split("_")[0]
        if name.endswith("_foot"):
            f = self._feet[side]
            f["traj"] = None
            f["task"].T_world_frame = self._model_pose(f["frame"])
            if self.solver_kind == "dynamics" and not self._contacts.get(name):
                c = self.solver.add_planar_contact(f["task"])
                c.length, c.width = self.foot_size
                c.mu = 0.8
                self._contacts[name] = c
            else:
                self._contacts[name] = True
        elif name.endswith("_hand") and self.solver_kind == "dynamics" and side in self._hands:
            c = self.solver.add_point_contact(self._hands[side]["task"].position())
            c.unilateral = False
            self._contacts[name] = c
        else:
            self._contacts[name] = True

    def remove_contact(self, name: str) -> None:
        """The contact breaks: the surface may now move (a foot lifts, a hand lets go)."""
        c = self._contacts.pop(name, None)
        if self.solver_kind == "dynamics" and c not in (None, True):
            self.solver.remove_contact(c)
        if name.endswith("_foot"):
            self._contacts[name] = None

    def contacts(self) -> list[str]:
        return [k for k, v in self._contacts.items() if v]

    def walk(self, dx: float = 0.0, dy: float = 0.0, dtheta: float = 0.0, steps: int = 4) -> float:
        """Plan `steps` footsteps of (dx, dy, dθ) in the robot's frame; returns the time until the walk ends (s).

        The plan is made off the control loop (`planner`): the walk starts `planner.lead` seconds
        from now (0 with the inline planner), the current references hold until then. A walk
        asked for while another is still being planned replaces it. One asked for while a walk is
        under way replaces that one when it starts, planned from where the model's feet were at
        the call (as before): stage programs ask between stages, mid-stride replanning is not built.
        """
        request = self.walk_request(dx, dy, dtheta, steps)
        duration = walk_duration(request, self.robot)
        if self._pending_walk is not None:
            self._pending_walk[0].cancel()
        start = self.time + self.planner.lead
        self._pending_walk = (self.planner.submit(request), start)
        return start - self.time + duration

    def walk_request(self, dx: float = 0.0, dy: float = 0.0, dtheta: float = 0.0, steps: int = 4) -> WalkRequest:
        """What `walk` asks the planner for: footsteps from where the model's feet are now."""
        self._require_ready()
        T_left = placo.flatten_on_floor(self.robot.get_T_world_left())
        T_right = placo.flatten_on_floor(self.robot.get_T_world_right())
        params = self.walk_parameters
        poses, sides = plan_footsteps(
            T_left, T_right, dx, dy, dtheta, steps, params.feet_spacing, min_spacing=self.foot_size[1] + 0.02
        )
        # start from the CoM reference, not the model's CoM (which carries the stabiliser's offset)
        return WalkRequest(
            robot_model=str(self.description.model_path),
            params=dataclasses.replace(params),
            foot_size=self.foot_size,
            footsteps=tuple(poses),
            sides=tuple(sides),
            com_start=self._com_traj.sample(self.time)[0],
            sample_dt=self.dt,
        )

    def _start_walk(self, ticket: Ticket, start: float) -> None:
        if not ticket.ready():
            self.planner.waits += 1  # simulation outran the planner: this tick waits for its plan
        self._walk = self.last_walk = WalkPlan(ticket.result(), start)
        self._pending_walk = None
        self._walk_sent = (-1, -1, -1)

    @property
    def walking(self) -> bool:
        """A walk is under way or planned."""
        return self._walk is not None or self._pending_walk is not None

    def busy(self) -> bool:
        """True while any target is still moving or a walk is under way."""
        t = self.time
        if self.walking or not self._com_traj.done(t) or not self._trunk_traj.done(t):
            return True
        if self._posture_traj is not None and not self._posture_traj.done(t):
            return True
        if any(not h["traj"].done(t) for h in self._hands.values()):
            return True
        return any(f["traj"] is not None and not f["traj"].done(t) for f in self._feet.values())

    # ------------------------------------------------------------------ control
    def _fail(self, reason: str) -> TickResult:
        where = f" in {self.context}" if self.context else ""
        return TickResult(
            q=self._q_prev.copy(),
            qd=np.zeros(len(self.joint_names)),
            ok=False,
            reason=f"{reason}{where} (t={self.time:.3f} s)",
        )

    def fallen(self, state) -> str | None:
        """Why the measured state counts as fallen, or None."""
        return self._fallen(float(state.com[2]), state)

    def _fallen(self, height: float, state) -> str | None:
        if self.fall_height is not None and height < self.fall_height:
            return f"fall: CoM at {height:.2f} m"
        if self.fall_tilt is None:
            return None
        _, x, y, _ = state.base_quat_wxyz.tolist()
        if (
            1.0 - 2.0 * (x * x + y * y) < math.cos(self.fall_tilt) + 1e-9 and state.tilt > self.fall_tilt
        ):  # R[2, 2] first
            return f"fall: trunk tilted {np.degrees(state.tilt):.0f} deg"
        return None

    def tick(self, state) -> TickResult:
        """One control period: update references, solve the QP, return joint targets for the servos.

        This runs at 250 Hz next to the physics, so it avoids numpy calls on tiny vectors where it
        can (docs/controller.md: the framework's overhead).
        """
        if not self._ready:
            self._require_ready()
        t = self.time = float(state.time)
        com_meas, com_vel = state.com.tolist(), state.com_velocity.tolist()  # floats: see above
        fall = self._fallen(com_meas[2], state)
        if fall:
            return self._fail(fall)
        pending = self._pending_walk
        if pending is not None and t >= pending[1] - 1e-9:  # a planned walk takes over now
            self._start_walk(*pending)
        walk = self._walk
        if walk is not None:
            k, table = walk.index(t), walk.table
            support = walk.support[k]
            com_ref, dcm_ref = table.com[k], walk.dcm[k]
            ref, dcm = walk.com_list[k], walk.dcm_list[k]
            sent, versions = self._walk_sent, walk.versions  # a reference that did not change is not resent
            if versions[0][k] != sent[0]:
                self._feet["left"]["task"].T_world_frame = table.T_left[k]
            if versions[1][k] != sent[1]:
                self._feet["right"]["task"].T_world_frame = table.T_right[k]
            if versions[2][k] != sent[2]:
                self._trunk_task.R_world_frame = table.R_trunk[k]
            self._walk_sent = (versions[0][k], versions[1][k], versions[2][k])
            if self.solver_kind == "dynamics":  # the swing foot is no contact
                for side, on in (("left", walk.left_in_contact[k]), ("right", walk.right_in_contact[k])):
                    contact = self._contacts.get(f"{side}_foot")
                    if contact not in (None, True):
                        contact.active = bool(on)
            omega = walk.omega
            if walk.done(t):  # hold the end of the walk
                R = table.R_trunk[k]
                self._com_traj = MinJerkVector(com_ref, com_ref, t, 0.0)
                self._trunk_traj = MinJerkPose(pose([0, 0, 0], R), pose([0, 0, 0], R), t, 0.0)
                self._walk = None
        else:
            support = ("left", "right")
            com_ref, com_vel_ref = self._com_traj.sample(t)
            omega = math.sqrt(GRAVITY / max(com_ref[2], 0.1))  # np.sqrt's value (both round correctly)
            dcm_ref = com_ref + com_vel_ref / omega
            ref, dcm = com_ref.tolist(), dcm_ref.tolist()
            self._trunk_task.R_world_frame = self._trunk_traj.sample(t)[:3, :3]
            for f in self._feet.values():
                if f["traj"] is not None:
                    f["task"].T_world_frame = f["traj"].sample(t)
        if self._hands:
            self._update_hands(state)
        posture = self._posture_traj
        if posture is not None and posture is not self._posture_held:
            target = posture.sample(t)[0]
            joints = dict(zip(self.joint_names, map(float, target)))
            self._posture_task.set_joints(joints)
            for side, task in self._arm_posture.items():
                task.set_joints({n: joints[n] for n in self.description.chains[f"{side}_arm"]})
            if posture.done(t):  # its final target is set: nothing left to send
                self._posture_held = posture
        self._drift_tick += 1
        if not self._drift_tick % 5:  # every 20 ms is plenty for a 0.1 s filter
            self._update_drift(state, support)
        com_meas[0] -= self._drift_xy[0]  # the measured CoM in the model's world
        com_meas[1] -= self._drift_xy[1]
        if self._has_ft:
            total = getattr(state, "foot_force_total", None)
            if total is None:  # a state without the fast readout
                total = sum(state.foot_force.values()).tolist()
            f_ext = self.observer.update(com_vel, total, self.dt)
            if self._hands or self._leaning:
                ref, dcm = self._lean_against(f_ext, ref, dcm)
        ox, oy = self.stabiliser.correction(ref, dcm, com_meas, com_vel, omega, self.dt)
        self._com_task.target_world = np.array([ref[0] + ox, ref[1] + oy, ref[2]])

        started = time.perf_counter()
        try:
            self._update_kinematics()
            if self.solver_kind == "kinematics":
                self.solver.solve(True)
            else:
                result = self.solver.solve(True)
                if not result.success:
                    return self._fail("infeasible dynamics QP")
        except RuntimeError as exc:
            return self._fail(f"infeasible QP: {exc}")
        solve_time = time.perf_counter() - started
        q = self.robot.state.q[self._q_index]  # fancy indexing copies
        # NaN and inf both make the sum non-finite (summed as floats: ndarray.sum's wrapper costs more)
        if not math.isfinite(sum(q.tolist())):
            return self._fail("NaN in the solver's joint solution")
        # velocity feed-forward; the arms' is low-passed: the raw difference of QP solutions jitters
        # while a hand is in contact, and through the velocity servos that shook a squeezed box loose
        # (the legs keep the raw one: filtering it made walks overshoot)
        qd = (q - self._q_prev) / self.dt
        ff, arms = self._qd_ff, self._arm_index
        ff += self._ff_alpha * (qd - ff)
        qd[arms] = ff[arms]
        self._q_prev = q
        return TickResult(q, qd, True, None, solve_time, (ox, oy))

    def _update_hands(self, state) -> None:
        measured_hands = trunk = None
        references = {}
        for side, h in self._hands.items():
            if h["in"] == "trunk" and trunk is None:
                trunk = self._model_pose("trunk")  # one read for both hands: the model moves in the solve
            references[side] = self._hand_reference(side, trunk)
        if self.hand_squeeze and len(references) == 2:
            self._squeeze_references(references)
        for side, h in self._hands.items():
            T = references[side]
            # world-fixed targets push on the world (door, lever, wall): limit the lead. A carried
            # object (trunk-frame target, or a declared hand contact) moves with the robot: its
            # squeeze must survive the arms' tracking lag while walking, so no limit there
            limited = h["in"] == "world" and not self._contacts.get(HAND_CONTACT[side])
            if limited and measured_hands is None:
                measured_hands = getattr(state, "hand_position", None)
                if measured_hands is None:  # a state without the fast readout
                    measured_hands = {s: P[:3, 3] for s, P in (getattr(state, "hand_pose", None) or {}).items()}
            if limited and measured_hands:
                lead = T[:3, 3] - (measured_hands[side] - self._drift)
                norm = math.sqrt(lead.dot(lead))  # np.linalg.norm's arithmetic, without its overhead
                if norm > self.max_hand_lead:
                    T[:3, 3] -= lead * (1.0 - self.max_hand_lead / norm)
            h["task"].T_world_frame = T

    def _squeeze_references(self, references: dict[str, np.ndarray]) -> None:
        """Move each hand's reference by `hand_squeeze[side]` towards the other's, horizontally."""
        left, right = references["left"], references["right"]
        bx, by = float(right[0, 3]) - float(left[0, 3]), float(right[1, 3]) - float(left[1, 3])
        between = np.array((bx, by, 0.0))
        norm = math.sqrt(between.dot(between))  # numpy's dot: its rounding, not a sum of squares'
        if norm < 1e-6:
            return
        bx, by = bx / norm, by / norm
        for side, sign in (("left", 1.0), ("right", -1.0)):
            depth = self.hand_squeeze.get(side, 0.0)
            if depth:  # each reference is a fresh array (a trajectory's sample, or trunk @ it): moved in place
                T, step = references[side], sign * depth
                T[0, 3] += step * bx
                T[1, 3] += step * by

    def _lean_against(self, f_ext: list[float], com_ref: list[float], dcm_ref: list[float]):
        """CoM and DCM references (lists) shifted against the load on the hands (filtered)."""
        # hands in a declared contact; else any controlled hand, since an undeclared contact
        # (a palm meeting a door) loads the robot just the same and the estimate is ~0 otherwise
        contacts = self._contacts
        loaded = [s for s in self._hands if contacts.get(HAND_CONTACT[s])] or list(self._hands)
        leaning = self.compensate_hand_loads and loaded
        lean = [0.0, 0.0, 0.0]
        if leaning:  # lean against what the hands hold or push: their mean point, as np.mean sums
            frame_of = self._frame
            points = [frame_of(self._hands[s]["frame"])[:3, 3].tolist() for s in loaded]
            if len(points) == 1:
                point = points[0]
            else:
                (ax, ay, az), (bx, by, bz) = points
                point = [(ax + bx) / 2, (ay + by) / 2, (az + bz) / 2]
            lean = load_compensation(f_ext, point, com_ref, self.mass)
        # first-order filter: a sudden load must not jerk the CoM reference, and a box
        # wobbling between compliant palms must not rock the robot through the observer
        gain = self.dt / self.lean_time_constant
        (fx, fy, fz), (lx, ly, lz) = self._lean, lean
        fx, fy, fz = fx + gain * (lx - fx), fy + gain * (ly - fy), fz + gain * (lz - fz)
        if not leaning and max(abs(fx), abs(fy), abs(fz)) < 1e-5:
            fx = fy = fz = 0.0
        self._lean = [fx, fy, fz]
        self._leaning = bool(fx or fy or fz)
        (cx, cy, cz), (dx, dy, dz) = com_ref, dcm_ref
        return [cx + fx, cy + fy, cz + fz], [dx + fx, dy + fy, dz + fz]

    def _update_drift(self, state, support) -> None:
        """Update the world drift from the loaded support soles (the tick calls it every 5th period)."""
        soles = getattr(state, "sole_xy", None)
        if soles is None:  # a state without the fast readouts
            poses = getattr(state, "foot_pose", None)
            if not poses:
                return
            soles = {side: T[:2, 3].tolist() for side, T in poses.items()}
        if self._has_ft:
            load = getattr(state, "foot_normal_force", None) or {s: float(f[2]) for s, f in state.foot_force.items()}
            support = [s for s in support if load[s] > 100.0]
        if not support:
            return
        ox = oy = 0.0
        for side in support:
            x, y = self._model_foot[side]()[:2, 3].tolist()
            ox += soles[side][0] - x
            oy += soles[side][1] - y
        gain = 5 * self.dt / 0.1
        dx, dy = self._drift_xy
        self._drift_xy = [dx + gain * (ox / len(support) - dx), dy + gain * (oy / len(support) - dy)]
        self._drift[:2] = self._drift_xy

    # ------------------------------------------------------------------ model readout
    def frame_pose(self, frame: str) -> np.ndarray:
        """The controller model's pose of a frame (what the servos track), in the simulator's world."""
        T = self._model_pose(frame)
        T[:3, 3] += self._drift
        return T

    def frame_position(self, frame: str) -> np.ndarray:
        """The translation of `frame_pose(frame)`, without building the pose."""
        return self._frame(frame)[:3, 3] + self._drift

    def frame_height(self, frame: str) -> float:
        """`frame_position(frame)[2]` as a float, without the vector arithmetic (read every control tick)."""
        return float(self._frame(frame)[2, 3]) + float(self._drift[2])

    def _model_pose(self, frame: str) -> np.ndarray:
        return np.array(self._frame(frame))

    def _frame(self, frame: str) -> np.ndarray:
        """PlaCo's pose of `frame` in the model's world, read once per kinematics update (a read
        costs ~5 µs, and the palms' and trunk's are asked for several times a control tick): not
        to be modified."""
        T = self._frames.get(frame)
        if T is None:
            T = self._frames[frame] = self.robot.get_T_world_frame(frame)
        return T

    def _update_kinematics(self) -> None:
        """The model's frames from its configuration; the solve moves the configuration, not the frames."""
        self.robot.update_kinematics()
        self._frames.clear()
