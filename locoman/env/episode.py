"""Running a task's FSM in physics, one stage at a time.

`TaskRunner` is the engine under both `locoman run` and the Gymnasium environment: `reset(seed)`
samples the task's randomisation, builds the scene and the controller; `run_stage(action)` applies
the action to the next stage's targets (`w = w0 + δw(a)`), runs that stage in physics until its
completion condition, a failure or a limit, picks the transition, and returns the stage's reward.
Failures (a fall, an infeasible QP, a physics instability) are outcomes with a reason naming the
task and stage, never exceptions.
"""

from __future__ import annotations

import random
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from locoman.env.signals import (
    DoneBy,
    Reading,
    Signals,
    StageEnd,
    compile_condition,
    compile_watches,
    explain_unmet,
    hand_force,
    holds,
    readings,
    reward_of,
    unsupported,
)
from locoman.spec.actions import adjust_targets
from locoman.spec.base import Side
from locoman.spec.sampling import sample_focused, sample_task, with_parameters

if TYPE_CHECKING:
    from locoman.sim.props import PropState
    from locoman.sim.simulation import RobotState


class TaskNotExecutable(ValueError):
    """The task uses something the execution layers cannot run (yet): said before anything runs."""


@dataclass(frozen=True)
class Contact:
    """A contact at the end of a stage, between two named bodies' geoms."""

    a: str
    b: str
    #: normal force, N
    force: float


@dataclass
class StageTrace:
    """What one stage did (`locoman run --trace`): kept when `TaskRunner.trace` is set."""

    stage: str
    #: simulated seconds since the episode started
    start: float
    end: float
    done_by: DoneBy
    #: the policy's action for this stage (None: the default targets)
    action: list[float] | None
    #: the stage's targets after the action (`w = w0 + δw(a)`), by target name
    targets: dict[str, object]
    #: the leaves of its done condition (or the default completion) at its end
    done: list[Reading]
    contacts: list[Contact]
    #: prop readouts at its end, by prop name
    props: dict[str, dict[str, object]]
    next_stage: str | None = None

    def to_dict(self) -> dict[str, object]:
        return {
            "stage": self.stage,
            "start_s": round(self.start, 4),
            "end_s": round(self.end, 4),
            "done_by": str(self.done_by),
            "next_stage": self.next_stage,
            "action": self.action,
            "targets": self.targets,
            "done": [r.to_dict() for r in self.done],
            "contacts": [{"a": c.a, "b": c.b, "force_n": round(c.force, 2)} for c in self.contacts],
            "props": self.props,
        }


@dataclass
class StageOutcome:
    stage: str
    next_stage: str | None
    reward: float
    terms: dict[str, float]
    #: how the stage ended (`DoneBy`; equal to its text, 'condition', 'timeout', ...)
    done_by: DoneBy
    success: bool | None = None
    failure_reason: str | None = None
    sim_time_s: float = 0.0
    #: the robot fell (the task's `fallen`, or the controller's fall check)
    fell: bool = False
    #: what the stage did, when the runner traces (`TaskRunner.trace`)
    trace: StageTrace | None = None

    @property
    def episode_over(self) -> bool:
        return self.next_stage is None


@dataclass
class EpisodeResult:
    seed: int
    success: bool
    episode_return: float
    stages_completed: int
    terminated_reason: str
    sim_time_s: float
    wall_time_s: float
    stages: list[StageOutcome] = field(default_factory=list, repr=False)

    @property
    def fell(self) -> bool:
        return bool(self.stages) and self.stages[-1].fell

    def to_dict(self) -> dict[str, Any]:
        return {
            "seed": self.seed,
            "success": self.success,
            "return": round(self.episode_return, 6),
            "stages_completed": self.stages_completed,
            "terminated_reason": self.terminated_reason,
            "sim_time_s": round(self.sim_time_s, 4),
            "wall_time_s": round(self.wall_time_s, 4),
        }


class _CachedSignals(Signals):
    """Signals that read the measured state, each prop and the contacts once per control tick.

    The snapshot taken after a tick's physics steps is also the next tick's controller input
    (nothing moves the physics in between), so one `Simulation.state()` serves both.
    """

    _time: float = -1.0  # simulated time of the readouts below
    _state: RobotState | None
    _props: dict[str, PropState]
    _contacts: list[list[int]] | None

    def _at(self, now: float) -> None:
        self._time, self._state, self._props, self._contacts = now, None, {}, None

    def forget(self) -> None:
        """Drop the readouts: the physics state was set without time moving on (`restore`)."""
        self._time = -1.0

    def state(self) -> RobotState:
        now = self.sim.time
        if self._time != now:
            self._at(now)
        if self._state is None:
            self._state = self.sim.state()
        return self._state

    def prop(self, name: str) -> PropState:
        now = self.sim.time
        if self._time != now:
            self._at(now)
        readout = self._props.get(name)
        if readout is None:
            readout = self._props[name] = super().prop(name)
        return readout

    def contact_pairs(self) -> list[list[int]]:
        now = self.sim.time
        if self._time != now:
            self._at(now)
        if self._contacts is None:
            self._contacts = super().contact_pairs()
        return self._contacts


class TaskRunner:
    """One task, executed episode after episode."""

    def __init__(
        self,
        task: Any,
        *,
        solver: Literal["kinematics", "dynamics"] = "kinematics",
        randomize: bool = True,
        control_dt: float = 0.004,
        on_tick: Callable[[TaskRunner], None] | None = None,
        trace: bool = False,
    ) -> None:
        from locoman.plugins import load
        from locoman.wbc.stages import stage_programs

        load("execution")  # installed plugins bind their stage programs, props, predicates, rewards
        missing = unsupported(task)

        missing += [f"stage type {s.type!r}" for s in task.stages.values() if s.type not in stage_programs]
        if missing:
            raise TaskNotExecutable(
                f"task {task.task!r} uses {', '.join(sorted(set(missing)))}, which cannot be executed yet"
            )
        self.task = task
        self.solver = solver
        self.randomize = randomize
        self.control_dt = control_dt
        self.on_tick = on_tick
        #: keep a `StageTrace` in every `StageOutcome` (`locoman run --trace`)
        self.trace = trace
        self.episode_task = task
        self.stage_name: str | None = None
        #: the `@watch` of the task's predicates with episode memory (`was_held`), every tick
        self.watch = compile_watches(task)

    # -- episode ---------------------------------------------------------------------------------

    def reset(self, seed: int, *, ranges: dict[str, Any] | None = None) -> None:
        """Start an episode: the task's parameters sampled from `seed` (when randomising), those in
        `ranges` (dotted path -> Distribution, sub-ranges of the task's) from these ranges instead."""
        from locoman.sim.scene import make_simulation
        from locoman.wbc.controller import WholeBodyController
        from locoman.wbc.loop import ControlLoop
        from locoman.wbc.stages import EpisodeMemory, stance_frame

        self.seed = seed
        if not self.randomize:
            task = self.task
        elif ranges:
            task = with_parameters(self.task, sample_focused(self.task, ranges, random.Random(seed)))
        else:
            task = sample_task(self.task, random.Random(seed))
        self.episode_task = task
        self.sim = make_simulation(task)
        state = self.sim.state()
        self.start_height = float(state.base_position[2])
        # episodes run faster than real time: a walk planned in the background could only make its
        # handoff tick wait for the plan, and the walk would start later. Planning inline keeps
        # every episode's timing as measured (docs/controller.md, "Walk planning").
        # one definition of falling: the task's `fallen` (in its failure condition), not the
        # controller's own check, whose faults are then numerical and QP failures only
        self.controller = WholeBodyController(
            task.robot.name,
            solver=self.solver,
            dt=self.control_dt,
            planner="inline",
            fall_height=None,
            fall_tilt=None,
        )
        self.controller.reset(state)
        self.controller.set_context(task.task)
        self.loop = ControlLoop(self.sim, self.controller)
        for push in task.disturbances:
            self.sim.push(push.force, push.duration, start=push.at, body=self._body_of(push.frame))
        feet = self.controller.description.feet
        self.signals = _CachedSignals(
            sim=self.sim,
            controller=self.controller,
            start_frame=np.eye(4),
            episode_start=self.sim.time,
            props=self._prop_reader(),
        )
        self.signals.start_frame = stance_frame(self.signals.frame_pose(feet.left), self.signals.frame_pose(feet.right))
        self.signals.start_trunk = self.signals.in_start_frame(state.base_position)
        self.stage_name = task.initial_stage()
        self.stages_run = 0
        self.memory = EpisodeMemory()
        self.wall_start = time.perf_counter()

    def _body_of(self, frame: str) -> str:
        import mujoco

        model = self.sim.model
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, frame) >= 0:
            return frame
        site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, frame)
        if site < 0:
            raise TaskNotExecutable(f"disturbance frame {frame!r} is neither a body nor a site")
        return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(model.site_bodyid[site]))

    def _prop_reader(self) -> Callable[[str], PropState] | None:
        if not self.episode_task.scene:
            return None
        from locoman.sim.props import props_state

        return lambda name: props_state(self.sim.model, self.sim.data, name)

    def run_stage(self, action: np.ndarray | None = None) -> StageOutcome:
        """Run the current stage with its targets adjusted by `action`; advance the FSM."""
        from locoman.wbc.stages import StageContext, stance_frame, start_stage

        if self.stage_name is None:
            raise RuntimeError("the episode is over: call reset()")
        task, name = self.episode_task, self.stage_name
        stage = adjust_targets(task.stages[name], action)
        s, ctl = self.signals, self.controller
        ctl.set_context(task.task, name)
        s.stage, s.stage_start = name, s.time
        s.stages_started.add(name)
        s.settled_since = {}
        self._action = None if action is None else [round(float(a), 6) for a in np.asarray(action).ravel()]
        feet = ctl.description.feet
        frame = stance_frame(s.frame_pose(feet.left), s.frame_pose(feet.right)) if stage.frame == "robot" else np.eye(4)
        context = StageContext(
            controller=ctl,
            state=s.state(),
            frame=frame,
            measure=s.frame_pose,
            memory=self.memory,
            hand_force=partial(hand_force, s),
        )
        outcome_info: StageEnd = {
            "stage_start_position": s.in_start_frame(s.state().base_position),
            "stage_start_world": np.asarray(s.state().base_position, float).copy(),
            "stage_start_props": {p: s.prop(p) for p in task.scene} if task.scene else {},
        }
        try:
            program = start_stage(stage, context)
        except ValueError as error:  # an impossible target the controller refuses
            return self._end(stage, name, DoneBy.FAILURE, f"{task.task}/{name}: {error}", outcome_info)

        def tracking_error() -> float:
            context.state = s.state()  # the context of the stage, with this tick's measurement
            return program.error(context)

        s.tracking_error = tracking_error
        s.targets_moving = lambda: program.phases_left or ctl.busy()
        done = stage.done
        failed = compile_condition(task.failure)
        completed = compile_condition(done) if done is not None else None
        timeout = program.duration + 3.0
        episode = task.episode
        tick, update, watch = self.loop.tick, program.update, self.watch
        while True:
            update(s.time - s.stage_start)
            fault = tick(s.state())
            watch(s)
            if self.on_tick is not None:
                self.on_tick(self)
            if fault:
                fell = fault.startswith("fall")
                reason = fault if fell or "instability" in fault else f"controller: {fault}"
                return self._end(stage, name, DoneBy.FAULT, reason, outcome_info, fell=fell)
            if failed(s):
                reason, detail, fell = self._failure_reason(task)
                return self._end(stage, name, DoneBy.FAILURE, reason, outcome_info, detail=detail, fell=fell)
            finished = (
                completed(s) if completed is not None else (_default_done(s) or s.time - s.stage_start >= timeout)
            )
            if finished:
                by = DoneBy.CONDITION if done is None or not _only_timeout(done, s) else DoneBy.TIMEOUT
                if done is None and s.time - s.stage_start >= timeout:
                    by = DoneBy.TIMEOUT
                return self._transition(stage, name, by, outcome_info)
            if s.time - s.episode_start >= episode.max_time:
                return self._end(
                    stage,
                    name,
                    DoneBy.TRUNCATED,
                    f"time limit {episode.max_time:g} s in stage {name!r}",
                    outcome_info,
                )

    def _failure_reason(self, task: Any) -> tuple[str, str | None, bool]:
        """(the failure's name, what it measured, whether it is a fall) for the first leaf of the
        failure condition that holds (its top-level `any`'s members, or the condition itself)."""
        from locoman.spec.conditions import condition_key, condition_value, describe

        condition = task.failure
        leaves = condition_value(condition) if condition_key(condition) == "any" else [condition]
        for leaf in leaves:
            if holds(leaf, self.signals):
                key = condition_key(leaf)
                measured = [r.measured for r in readings(leaf, self.signals) if r.measured]
                detail = "; ".join(measured) if measured else None
                name = "fell" if key == "fallen" else describe(leaf) if key in ("all", "any", "not") else key
                return name, detail, key == "fallen"
        return "failure", None, False

    def _transition(self, stage: Any, name: str, done_by: DoneBy, info: StageEnd) -> StageOutcome:
        task = self.episode_task
        self.stages_run += 1
        if stage.terminal:
            success = holds(task.success, self.signals)
            info.update({"done_by": done_by, "success": success})
            reward, terms = reward_of(stage.reward, self.signals, info)
            self.stage_name = None
            reason = None
            if not success:
                unmet = explain_unmet(task.success, self.signals)
                reason = "success condition not met" + (f": {unmet}" if unmet else "")
            return self._traced(StageOutcome(name, None, reward, terms, done_by, success, reason, self.sim.time), stage)
        target = next((to for to, when in task.transitions(name) if when is None or holds(when, self.signals)), None)
        if target is None:  # the checker rules this out for task files; a hand-built spec may not
            return self._end(stage, name, DoneBy.FAILURE, f"no transition out of stage {name!r} applies", info)
        info.update({"done_by": done_by})
        reward, terms = reward_of(stage.reward, self.signals, info)
        if self.stages_run >= task.episode.max_stages:
            self.stage_name = None
            return self._traced(
                StageOutcome(
                    name,
                    None,
                    reward,
                    terms,
                    DoneBy.TRUNCATED,
                    False,
                    f"stage limit {task.episode.max_stages} after {name!r}",
                    self.sim.time,
                ),
                stage,
            )
        self.stage_name = target
        return self._traced(StageOutcome(name, target, reward, terms, done_by, None, None, self.sim.time), stage)

    def _end(
        self,
        stage: Any,
        name: str,
        done_by: DoneBy,
        reason: str,
        info: StageEnd,
        *,
        detail: str | None = None,
        fell: bool = False,
    ) -> StageOutcome:
        self.stages_run += 1
        info.update({"done_by": done_by, "fallen": fell})
        reward, terms = reward_of(stage.reward, self.signals, info)
        self.stage_name = None
        if not reason.startswith(f"{self.episode_task.task}/"):
            reason = f"{reason} in stage {name!r}" if " in " not in reason else reason
        if detail:
            reason += f": {detail}"
        outcome = StageOutcome(name, None, reward, terms, done_by, False, reason, self.sim.time, fell=fell)
        return self._traced(outcome, stage)

    def _traced(self, outcome: StageOutcome, stage: Any) -> StageOutcome:
        if not self.trace:
            return outcome
        s = self.signals
        if stage.done is not None:
            done = readings(stage.done, s)
        else:
            error = s.tracking_error()
            settled = not s.targets_moving() and error <= 0.01
            done = [
                Reading(
                    "converged",
                    "converged 0.01 (the stage type's own completion)",
                    settled,
                    f"tracking error {error:.3f}",
                )
            ]
        outcome.trace = StageTrace(
            stage=outcome.stage,
            start=s.stage_start - s.episode_start,
            end=s.time - s.episode_start,
            done_by=outcome.done_by,
            action=self._action,
            targets=_rounded({t: getattr(stage, t) for t in stage.targets}),
            done=done,
            contacts=contacts(self.sim.model, self.sim.data),
            props={p: _rounded(s.prop(p).as_dict()) for p in self.episode_task.scene},
            next_stage=outcome.next_stage,
        )
        return outcome

    # -- mid-way initialisation (paper §4.2) ---------------------------------------------------------

    def record_midway_states(self) -> dict[str, dict[str, Any]]:
        """Run the default episode (file parameters, zero action) and record the full simulator
        state at the start of every `midway_init` stage it reaches."""
        import mujoco

        randomize, self.randomize = self.randomize, False
        records: dict[str, dict[str, Any]] = {}
        try:
            self.reset(0)
            kind = mujoco.mjtState.mjSTATE_INTEGRATION
            while self.stage_name is not None:
                name = self.stage_name
                if self.task.stages[name].midway_init and name not in records:
                    state = np.empty(mujoco.mj_stateSize(self.sim.model, kind))
                    mujoco.mj_getState(self.sim.model, self.sim.data, state, kind)
                    records[name] = {
                        "state": state,
                        "memory": self.memory.as_dict(),
                        "started": sorted(self.signals.stages_started),
                        "held_once": [[p, f, t] for (p, f), t in self.signals.held_once.items()],
                        "elapsed": self.sim.time - self.signals.episode_start,
                    }
                outcome = self.run_stage(None)
                if outcome.episode_over and not outcome.done_by.completed:
                    break
        finally:
            self.randomize = randomize
        return records

    def restore(
        self, stage: str, record: dict[str, Any], seed: int, *, max_shift: float = 0.03, max_yaw_deg: float = 3.0
    ) -> None:
        """Start an episode at `stage` from a recorded state, the robot (and what it holds) displaced
        by a random shift of up to `max_shift` m and `max_yaw_deg`."""
        import mujoco

        randomize, self.randomize = self.randomize, False
        try:
            self.reset(seed)
        finally:
            self.randomize = randomize
        model, data = self.sim.model, self.sim.data
        mujoco.mj_setState(model, data, record["state"], mujoco.mjtState.mjSTATE_INTEGRATION)
        rng = np.random.default_rng(seed)
        shift = rng.uniform(-max_shift, max_shift, 2)
        yaw = np.radians(rng.uniform(-max_yaw_deg, max_yaw_deg))
        from locoman.wbc.stages import EpisodeMemory

        memory = EpisodeMemory.from_dict(record["memory"])
        held = memory.grasp
        pivot = data.qpos[0:2].copy()
        for joint in range(model.njnt):
            if model.jnt_type[joint] != mujoco.mjtJoint.mjJNT_FREE:
                continue
            if joint != 0 and not held:
                continue  # a prop the robot does not hold stays where it is
            adr = model.jnt_qposadr[joint]
            c, s_ = np.cos(yaw), np.sin(yaw)
            offset = data.qpos[adr : adr + 2] - pivot
            data.qpos[adr : adr + 2] = pivot + shift + [c * offset[0] - s_ * offset[1], s_ * offset[0] + c * offset[1]]
            turn = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
            quat = np.empty(4)
            mujoco.mju_mulQuat(quat, turn, data.qpos[adr + 3 : adr + 7].copy())
            data.qpos[adr + 3 : adr + 7] = quat
        mujoco.mj_forward(model, data)
        self.signals.forget()
        state = self.sim.state()
        self.controller.reset(state)
        self.controller.set_context(self.task.task)
        self.memory = memory
        if held is not None:  # keep squeezing: palms back to their targets inside the held object
            hands = self.controller.description.hands
            left = self.signals.frame_pose(hands.left)
            right = self.signals.frame_pose(hands.right)
            centre = (left[:3, 3] + right[:3, 3]) / 2
            lateral = (left[:3, 3] - right[:3, 3]) / np.linalg.norm(left[:3, 3] - right[:3, 3])
            half = held.half
            hand_poses: tuple[tuple[Side, np.ndarray, float], ...] = (("left", left, 1.0), ("right", right, -1.0))
            for side, T, sign in hand_poses:
                target = T.copy()
                target[:3, 3] = centre + sign * half * lateral
                self.controller.set_hand_target(side, target, 0.2)
        self.signals.episode_start = self.sim.time - record["elapsed"]
        self.signals.stages_started = set(record["started"])
        # `was_held` remembers what the recorded episode held before this stage (an older cache: nothing)
        self.signals.held_once = {(p, f): t for p, f, t in record.get("held_once", [])}
        self.stage_name = stage

    def run_episode(self, seed: int, policy: Callable[[TaskRunner], np.ndarray | None] | None = None) -> EpisodeResult:
        """A whole episode; `policy(runner)` gives each stage's action (None: the default targets)."""
        self.reset(seed)
        outcomes: list[StageOutcome] = []
        while self.stage_name is not None:
            action = policy(self) if policy is not None else None
            outcomes.append(self.run_stage(action))
        last = outcomes[-1]
        completed = sum(o.done_by.completed for o in outcomes)
        reason = "success" if last.success else (last.failure_reason or last.done_by)
        return EpisodeResult(
            seed,
            bool(last.success),
            sum(o.reward for o in outcomes),
            completed,
            reason,
            self.sim.time - self.signals.episode_start,
            time.perf_counter() - self.wall_start,
            outcomes,
        )


def _default_done(s: Signals) -> bool:
    """A stage without `done:` ends when its targets are reached (within 1 cm) and still."""
    return not s.targets_moving() and s.tracking_error() <= 0.01


def _only_timeout(condition: Any, s: Signals) -> bool:
    """Did the stage end because of a `timeout` leaf alone (so it did not really complete)?"""
    from locoman.spec.conditions import condition_key, condition_value

    key = condition_key(condition)
    if key == "timeout":
        return True
    if key == "any":
        held = [c for c in condition_value(condition) if holds(c, s)]
        return bool(held) and all(condition_key(c) == "timeout" for c in held)
    return False


def contacts(model: Any, data: Any) -> list[Contact]:
    """The contacts now, by pair of bodies (their normal forces summed), strongest first."""
    import mujoco

    forces: dict[tuple[str, str], float] = {}
    wrench = np.zeros(6)
    for index, (a, b) in enumerate(data.contact.geom[: data.ncon].tolist()):
        names = sorted(
            mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(model.geom_bodyid[g])) or "world" for g in (a, b)
        )
        mujoco.mj_contactForce(model, data, index, wrench)
        key = (names[0], names[1])
        forces[key] = forces.get(key, 0.0) + abs(float(wrench[0]))
    return [Contact(a, b, f) for (a, b), f in sorted(forces.items(), key=lambda item: -item[1]) if f > 0.5]


def _rounded(values: dict[str, object]) -> dict[str, object]:
    def round_(value: object) -> object:
        if isinstance(value, float):
            return round(value, 4)
        if isinstance(value, list):
            return [round_(v) for v in value]
        if isinstance(value, dict):
            return {k: round_(v) for k, v in value.items()}
        return value

    return {k: round_(v) for k, v in values.items()}
