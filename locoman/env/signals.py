"""What predicates and reward terms read: the episode as measured in physics.

`Signals` is built by the episode runner and handed to every predicate and reward term; each
registered predicate / reward term of the task language has an implementation here under the
same name: a small function of (params, signals).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING, Any, TypedDict, TypeVar, overload

import numpy as np
from numpy.typing import ArrayLike

from locoman.spec.base import SpecModel
from locoman.spec.conditions import (
    Contact,
    Converged,
    Displaced,
    Distance,
    DoorAngle,
    Dropped,
    EffectorAt,
    Elapsed,
    Fallen,
    Force,
    HandleAngle,
    Held,
    Latched,
    Lifted,
    Moved,
    Past,
    RestsOn,
    StageReached,
    Timeout,
    Turned,
    WasHeld,
    condition_key,
    condition_value,
    iter_predicates,
    predicates,
)
from locoman.spec.conditions import describe as describe_condition
from locoman.spec.registry import implementation_binder
from locoman.spec.rewards import (
    ComMargin,
    DoorOpening,
    Fall,
    Grip,
    HandTo,
    Progress,
    PropHeight,
    RewardTerm,
    StageDone,
    StanceTo,
    Success,
    Time,
    Upright,
    reward_terms,
)

if TYPE_CHECKING:
    from locoman.sim.props import BoxState, DoorState, PropState
    from locoman.sim.simulation import RobotState, Simulation
    from locoman.wbc.controller import WholeBodyController

StateT = TypeVar("StateT", bound="PropState")


class DoneBy(StrEnum):
    """How a stage ended (equal to its text: `DoneBy.TIMEOUT == "timeout"`)."""

    CONDITION = "condition"  # its done condition (or the stage type's own completion) held
    TIMEOUT = "timeout"  # its `timeout` leaf, or the default timeout, ended it: it did not complete
    FAILURE = "failure"  # the task's failure condition held, or the stage could not start
    FAULT = "fault"  # the controller failed (an infeasible QP, NaN) or the physics went unstable
    TRUNCATED = "truncated"  # an episode limit (max_time, max_stages)

    @property
    def completed(self) -> bool:
        """The FSM moved on: the stage ran to its end, by its condition or its timeout."""
        return self in (DoneBy.CONDITION, DoneBy.TIMEOUT)


@dataclass
class DropWatch:
    """What `dropped` keeps per prop between control ticks."""

    #: the prop's highest rise so far, m
    peak: float
    #: mean commanded height of the palms when the prop was at its peak, m
    hands_at_peak: float
    #: how far the commanded palms went down since the peak while touching the prop, m
    lowered: float = 0.0
    #: the rule that fired, once it has ('on the floor', '0.16 m below its peak ...')
    reason: str | None = None


@dataclass
class Signals:
    """Measurements of the running episode (world frame unless said otherwise)."""

    sim: Simulation
    controller: WholeBodyController
    #: 4x4 pose of the episode's start frame: the robot frame at t = 0 (on the floor midway between
    #: the feet, x along their mean heading).
    start_frame: np.ndarray
    episode_start: float
    #: The trunk's position at t = 0 in the start frame (a few cm behind the feet's midpoint): `moved`
    #: measures from it, so it reads 0 at the start.
    start_trunk: np.ndarray = field(default_factory=lambda: np.zeros(3))
    stage: str = ""
    stage_start: float = 0.0
    stages_started: set[str] = field(default_factory=set)
    #: Tracking error of the running stage's targets (m), and whether they still move.
    tracking_error: Callable[[], float] = lambda: 0.0
    targets_moving: Callable[[], bool] = lambda: False
    #: How long the tracking error has been below each tolerance (s), kept by `converged`.
    settled_since: dict[float, float] = field(default_factory=dict)
    #: Prop readouts (`locoman.sim.props`), by prop name; None without props.
    props: Callable[[str], PropState] | None = None
    #: `dropped`'s state, by prop
    drops: dict[str, DropWatch] = field(default_factory=dict)
    #: `was_held`'s memory: when (episode time, s) each (prop, min_force) was first held
    held_once: dict[tuple[str, float], float] = field(default_factory=dict)

    @property
    def time(self) -> float:
        return float(self.sim.time)

    def state(self) -> RobotState:
        return self.sim.state()

    def frame_pose(self, frame: str) -> np.ndarray:
        """4x4 world pose of a MuJoCo site or body (`locoman.robot.models.mujoco_frame_pose`), its
        address looked up once per model: the tracking error and `effector_at` read it every tick."""
        import locoman.robot.models as models  # not `from ... import`: a third of its cost

        model = self.sim.model
        cache = self.__dict__.get("_frame_addresses")
        if cache is None or cache[0] is not model:
            cache = self.__dict__["_frame_addresses"] = (model, {})
        addresses: dict[str, tuple[bool, int]] = cache[1]
        address = addresses.get(frame)
        if address is None:
            address = addresses[frame] = models.mujoco_frame_address(model, frame)
        return models.mujoco_pose_at(self.sim.data, address)

    def start_inverse(self) -> np.ndarray:
        """`np.linalg.inv(start_frame)`, inverted once per start frame: conditions such as
        `effector_at`, `moved` and `turned` read it every control tick (an inversion costs ~11 µs).
        A new start frame is a new array assigned to `start_frame`, not one changed in place."""
        cached = self.__dict__.get("_start_inverse")
        if cached is None or cached[0] is not self.start_frame:
            cached = self.__dict__["_start_inverse"] = (self.start_frame, np.linalg.inv(self.start_frame))
        return cached[1]

    def in_start_frame(self, point: ArrayLike) -> np.ndarray:
        x, y, z = np.asarray(point, float)[:3].tolist()  # the homogeneous point without `np.r_` (~11 µs)
        return (self.start_inverse() @ np.array((x, y, z, 1.0)))[:3]

    def contact_pairs(self) -> list[list[int]]:
        """The two geoms of each contact MuJoCo found, in its order: `contact_force` scans them."""
        data = self.sim.data
        # the pairs in one read: `data.contact[i]` builds a wrapper object per contact
        return data.contact.geom.tolist() if data.ncon else []

    def prop(self, name: str) -> PropState:
        """The readout of prop `name`: its type's `PropState` (`BoxState`, `DoorState`, ...)."""
        if self.props is None:
            raise KeyError(f"the scene has no prop {name!r}")
        return self.props(name)

    def prop_as(self, name: str, kind: type[StateT]) -> StateT:
        """The readout of prop `name` as `kind`: what a predicate declaring the prop type reads."""
        state = self.prop(name)
        if not isinstance(state, kind):
            raise TypeError(f"prop {name!r} reads as a {type(state).__name__}, not a {kind.__name__}")
        return state

    def box(self, name: str) -> BoxState:
        import locoman.sim.props as props  # a third of `from ... import`'s cost: this runs every control tick

        return self.prop_as(name, props.BoxState)

    def box_rise(self, name: str) -> float:
        """`box(name).rise` without the rest of the readout: what `dropped` reads every control tick."""
        import locoman.sim.props as props  # a third of `from ... import`'s cost: this runs every control tick

        return props.box_rise(self.sim.model, self.sim.data, name)

    def door(self, name: str) -> DoorState:
        import locoman.sim.props as props  # a third of `from ... import`'s cost: this runs every control tick

        return self.prop_as(name, props.DoorState)

    def door_angles(self, name: str) -> tuple[float, float]:
        """`door(name)`'s (angle_deg, handle_deg) without the rest of the readout: what `door_angle`
        and `handle_angle` read every control tick. The first read of a prop is the whole readout,
        which checks that the prop is a door."""
        import locoman.sim.props as props  # a third of `from ... import`'s cost: this runs every control tick

        doors = self.__dict__.setdefault("_doors_read", set())
        if name not in doors:
            self.door(name)
            doors.add(name)
        return props.door_angles(self.sim.model, self.sim.data, name)


class StageEnd(TypedDict, total=False):
    """How a stage ended, and where it started from: what reward terms read besides the signals."""

    #: trunk position in the episode's start frame when the stage started
    stage_start_position: np.ndarray
    #: trunk position in the world when the stage started
    stage_start_world: np.ndarray
    #: prop readouts (`Signals.prop`) when the stage started, by prop name
    stage_start_props: dict[str, PropState]
    done_by: DoneBy  # as `StageOutcome.done_by`
    success: bool  # the task's success condition, checked when the FSM ends
    fallen: bool


Params = TypeVar("Params", bound=SpecModel)
Term = TypeVar("Term", bound=RewardTerm)
#: A predicate's implementation: its validated parameters (the model registered under its name)
#: and the signals in, whether it holds out.
Predicate = Callable[[Params, Signals], bool]
#: A reward term's implementation: its parameters, the signals and how the stage ended in; the
#: term's value (before its weight) out.
RewardFunction = Callable[[Term, Signals, StageEnd], float]
# By name; each entry takes the parameter model registered under its name, which the tables
# cannot say per entry: `Any` here is what the name lookup guarantees.
#: What a predicate measured, in words (`door at 12.3°`): failures and `--trace` show it.
Measure = Callable[[Params, Signals], str]
predicate_functions: dict[str, Predicate[Any]] = {}
reward_functions: dict[str, RewardFunction[Any]] = {}
measure_functions: dict[str, Measure[Any]] = {}
#: What a predicate with episode memory sees every control tick (`was_held`).
Watch = Callable[[Params, Signals], None]
watch_functions: dict[str, Watch[Any]] = {}
_bind_predicate = implementation_binder(predicates, predicate_functions)
_bind_reward = implementation_binder(reward_terms, reward_functions)
_bind_measure = implementation_binder(predicates, measure_functions)
_bind_watch = implementation_binder(predicates, watch_functions)


def predicate(name: str) -> Callable[[Predicate[Params]], Predicate[Params]]:
    """`@predicate(name)`: the implementation of the language predicate `name`."""
    return _bind_predicate(name)


def reward(name: str) -> Callable[[RewardFunction[Term]], RewardFunction[Term]]:
    """`@reward(name)`: the implementation of the language reward term `name`."""
    return _bind_reward(name)


def measure(name: str) -> Callable[[Measure[Params]], Measure[Params]]:
    """`@measure(name)`: what predicate `name` reads, in words, for failure messages and traces
    (optional: a predicate without one is explained by its truth alone)."""
    return _bind_measure(name)


def watch(name: str) -> Callable[[Watch[Params]], Watch[Params]]:
    """`@watch(name)`: what predicate `name` must see every control tick, whether or not a condition
    reads it then (optional: for predicates with episode memory, such as `was_held`; a `success`
    condition is read only when the FSM ends). The runner calls it after every tick."""
    return _bind_watch(name)


def task_conditions(task: Any) -> list[Any]:
    """Every condition of a task: success, failure, each stage's `done` and transitions."""
    conditions = [task.success, task.failure]
    for stage in task.stages.values():
        if stage.done is not None:
            conditions.append(stage.done)
        if isinstance(stage.next, list):
            conditions += [t.when for t in stage.next if t.when is not None]
    return conditions


def compile_watches(task: Any) -> Callable[[Signals], None]:
    """One function that runs the `@watch` of every predicate leaf in the task (each once)."""
    calls: dict[tuple[str, str], tuple[Watch[Any], Any]] = {}
    for condition in task_conditions(task):
        for name, params in iter_predicates(condition):
            if name in watch_functions:
                calls[(name, params.model_dump_json())] = (watch_functions[name], params)
    watches = tuple(calls.values())

    def run(s: Signals) -> None:
        for function, params in watches:
            function(params, s)

    return run


Check = Callable[[Signals], bool]


def compile_condition(condition: Any) -> Check:
    """A validated condition (n-ary all / any / not over predicates) as one function of the signals.

    The tree is walked once: the stage loop evaluates its conditions every control tick, and
    looking up keys and implementations there cost more than the predicates. The children are
    evaluated in order and short-circuit, as `all` / `any` do (`converged` and `dropped` keep state).
    """
    key = condition_key(condition)
    value = condition_value(condition)
    if key in ("all", "any"):
        children = tuple(compile_condition(c) for c in value)
        return _all_of(children) if key == "all" else _any_of(children)
    if key == "not":
        inner = compile_condition(value)
        return lambda s: not inner(s)
    function = predicate_functions[key]
    return lambda s: bool(function(value, s))


def _all_of(children: tuple[Check, ...]) -> Check:
    def check(s: Signals) -> bool:
        for child in children:  # noqa: SIM110 - all() over a generator costs more, every control tick
            if not child(s):
                return False
        return True

    return check


def _any_of(children: tuple[Check, ...]) -> Check:
    def check(s: Signals) -> bool:
        for child in children:  # noqa: SIM110 - any() over a generator costs more, every control tick
            if child(s):
                return True
        return False

    return check


def holds(condition: Any, signals: Signals) -> bool:
    """Evaluate a validated condition once (the stage loop compiles its conditions instead)."""
    return compile_condition(condition)(signals)


@dataclass(frozen=True)
class Reading:
    """One predicate of a condition, evaluated: what `--trace` and failure messages show."""

    predicate: str
    #: the leaf as written (`door_angle(min_deg=60)`)
    text: str
    holds: bool
    #: what it measured, in words (None: the predicate has no `measure`)
    measured: str | None

    def to_dict(self) -> dict[str, object]:
        return {"predicate": self.text, "holds": self.holds, "measured": self.measured}

    def __str__(self) -> str:
        return f"{self.text} is {'true' if self.holds else 'false'}" + (f" ({self.measured})" if self.measured else "")


def read_leaf(key: str, params: Any, signals: Signals, condition: Any) -> Reading:
    holds_now = bool(predicate_functions[key](params, signals))
    measured = measure_functions[key](params, signals) if key in measure_functions else None
    return Reading(key, describe_condition(condition), holds_now, measured)


def readings(condition: Any, signals: Signals) -> list[Reading]:
    """Every leaf of a condition with its truth and measurement now, in the file's order."""
    key = condition_key(condition)
    value = condition_value(condition)
    if key in ("all", "any"):
        return [r for child in value for r in readings(child, signals)]
    if key == "not":
        return readings(value, signals)
    return [read_leaf(key, value, signals, condition)]


def why_not(condition: Any, signals: Signals, want: bool = True) -> list[Reading]:
    """The leaves that make `condition` differ from `want`, with their measurements: for a failed
    `all`, its false members; for a failed `any`, all of them; `not` turns the wish around."""
    key = condition_key(condition)
    value = condition_value(condition)
    if key == "not":
        return why_not(value, signals, not want)
    if key in ("all", "any"):
        return [r for child in value for r in why_not(child, signals, want)]
    reading = read_leaf(key, value, signals, condition)
    return [] if reading.holds == want else [reading]


def explain_unmet(condition: Any, signals: Signals) -> str:
    """`door_angle(min_deg=60) is false (door at 12.3°); fallen is true (...)`"""
    return "; ".join(str(reading) for reading in why_not(condition, signals))


def _within(value: float, low: float | None, high: float | None) -> bool:
    return (low is None or value >= low) and (high is None or value <= high)


def _yaw(R: np.ndarray) -> float:
    return math.atan2(R[1, 0], R[0, 0])


# --- robot predicates -------------------------------------------------------------------------


@predicate("timeout")
def _timeout(p: Timeout, s: Signals) -> bool:
    return s.time - s.stage_start >= p.seconds - 1e-9


@predicate("elapsed")
def _elapsed(p: Elapsed, s: Signals) -> bool:
    return s.time - s.episode_start >= p.seconds - 1e-9


@predicate("converged")
def _converged(p: Converged, s: Signals) -> bool:
    if s.targets_moving() or s.tracking_error() > p.tolerance:
        s.settled_since.pop(p.tolerance, None)
        return False
    since = s.settled_since.setdefault(p.tolerance, s.time)
    return s.time - since >= p.settle - 1e-9


@predicate("fallen")
def _fallen(p: Fallen, s: Signals) -> bool:
    state = s.state()
    return bool(state.base_position[2] < p.min_height or math.degrees(state.tilt) > p.max_tilt_deg)


@predicate("stage_reached")
def _stage_reached(p: StageReached, s: Signals) -> bool:
    return p.stage in s.stages_started


# What a predicate reads, once: its `@measure` below reports the same value.


def _moved_m(p: Moved, s: Signals) -> float:
    return float((s.in_start_frame(s.state().base_position) - s.start_trunk)["xy".index(p.axis)])


def _turned_deg(s: Signals) -> float:
    return math.degrees(_yaw(s.start_inverse()[:3, :3] @ s.state().trunk_rotation))


def _norm(v: np.ndarray) -> float:
    """`np.linalg.norm` of a float vector with its arithmetic (the root of `v.dot(v)`), without its
    ~3 µs of overhead: predicates run every control tick."""
    return math.sqrt(v.dot(v))


def _effector_off_m(p: EffectorAt, s: Signals) -> float:
    return _norm(s.in_start_frame(s.frame_pose(p.effector)[:3, 3]) - np.asarray(p.position))


@predicate("moved")
def _moved(p: Moved, s: Signals) -> bool:
    return _within(_moved_m(p, s), p.min, p.max)


@predicate("turned")
def _turned(p: Turned, s: Signals) -> bool:
    return _within(_turned_deg(s), p.min_deg, p.max_deg)


@predicate("effector_at")
def _effector_at(p: EffectorAt, s: Signals) -> bool:
    return _effector_off_m(p, s) <= p.tolerance


def _force_n(p: Force, s: Signals) -> float:
    state = s.state()
    feet = s.controller.description.feet
    side = "left" if p.effector == feet.left else "right" if p.effector == feet.right else None
    if side is None or side not in state.foot_force:
        raise ValueError(f"force: only the feet carry force sensors, not {p.effector!r}")
    f = np.asarray(state.foot_force[side])
    return float(np.linalg.norm(f)) if p.axis == "norm" else float(f["xyz".index(p.axis)])


@predicate("force")
def _force(p: Force, s: Signals) -> bool:
    return _within(_force_n(p, s), p.min, p.max)


# --- reward terms -----------------------------------------------------------------------------


@reward("stage_done")
def _stage_done(p: StageDone, s: Signals, outcome: StageEnd) -> float:
    return 1.0 if outcome.get("done_by") == DoneBy.CONDITION else 0.0


@reward("success")
def _success(p: Success, s: Signals, outcome: StageEnd) -> float:
    return 1.0 if outcome.get("success") else 0.0


@reward("fall")
def _fall(p: Fall, s: Signals, outcome: StageEnd) -> float:
    return 1.0 if outcome.get("fallen") else 0.0


@reward("upright")
def _upright(p: Upright, s: Signals, outcome: StageEnd) -> float:
    return math.cos(s.state().tilt)


@reward("time")
def _time(p: Time, s: Signals, outcome: StageEnd) -> float:
    return s.time - s.stage_start


@reward("progress")
def _progress(p: Progress, s: Signals, outcome: StageEnd) -> float:
    if p.target is not None:  # the horizontal distance gained away from the prop
        prop = prop_position(s, p.target)[:2]
        start = np.asarray(outcome["stage_start_world"])[:2]
        now = np.asarray(s.state().base_position)[:2]
        return float(np.linalg.norm(now - prop) - np.linalg.norm(start - prop))
    start = outcome["stage_start_position"]
    now = s.in_start_frame(s.state().base_position)
    return float(now["xy".index(p.axis)] - start["xy".index(p.axis)])


@reward("com_margin")
def _com_margin(p: ComMargin, s: Signals, outcome: StageEnd) -> float:
    feet = s.controller.description.feet
    middle = (s.frame_pose(feet.left)[:2, 3] + s.frame_pose(feet.right)[:2, 3]) / 2
    return float(np.linalg.norm(np.asarray(s.state().com)[:2] - middle)) / p.scale


def reward_of(reward_spec: Any, signals: Signals, outcome: StageEnd) -> tuple[float, dict[str, float]]:
    """The weighted sum of a stage's reward terms, and each term's weighted value."""
    from locoman.spec.rewards import iter_terms

    if reward_spec is None:
        return 0.0, {}
    terms = {
        name: params.weight * reward_functions[name](params, signals, outcome)
        for name, params in iter_terms(reward_spec)
    }
    return float(sum(terms.values())), terms


def unsupported(task: Any) -> list[str]:
    """Predicates and reward terms the task uses that have no implementation (yet)."""
    from locoman.spec.rewards import iter_terms

    missing: set[str] = set()
    for stage in task.stages.values():
        if stage.reward is not None:
            missing |= {f"reward term {n!r}" for n, _ in iter_terms(stage.reward) if n not in reward_functions}
    for condition in task_conditions(task):
        missing |= {f"predicate {n!r}" for n, _ in iter_predicates(condition) if n not in predicate_functions}
    return sorted(missing)


# --- props: contact, objects, the door ----------------------------------------------------------


def _subtree_geoms(model: Any, body: int) -> set[int]:
    bodies = {body}
    for b in range(model.nbody):  # children come after their parents in MuJoCo's body order
        if int(model.body_parentid[b]) in bodies and b != 0:
            bodies.add(b)
    return {g for g in range(model.ngeom) if int(model.geom_bodyid[g]) in bodies}


def effector_geoms(s: Signals, frame: str) -> set[int]:
    """Geoms of the body carrying a robot frame and of everything attached below it (palm pads)."""
    import mujoco

    cache = s.__dict__.setdefault("_effector_geoms", {})
    if frame not in cache:
        model = s.sim.model
        site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, frame)
        body = int(model.site_bodyid[site]) if site >= 0 else mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, frame)
        cache[frame] = _subtree_geoms(model, body)
    return cache[frame]


@overload
def target_geoms(s: Signals, ref: str) -> set[int]: ...
@overload
def target_geoms(s: Signals, ref: None) -> None: ...
@overload
def target_geoms(s: Signals, ref: str | None) -> set[int] | None: ...
def target_geoms(s: Signals, ref: str | None) -> set[int] | None:
    """Geoms of a prop or a prop part (`door.handle`); None means anything."""
    if ref is None:
        return None
    cache = s.__dict__.setdefault("_prop_geoms", {})
    if ref not in cache:
        from locoman.sim.props import prop_geoms

        cache[ref] = set(int(g) for g in prop_geoms(s.sim.model, ref.replace(".", "/")))
    return cache[ref]


def contact_force(s: Signals, geoms: set[int], others: set[int] | None) -> float:
    """Total normal force (N) of the contacts between `geoms` and `others` (None: anything else)."""
    total = 0.0
    for force in contact_normals(s, geoms, others):
        total += force
    return total


def touching(s: Signals, geoms: set[int], others: set[int] | None, more_than: float) -> bool:
    """Whether `contact_force(s, geoms, others) > more_than`, summed only until the total passes it
    (a held box touches the palms at eight points: the first one usually decides)."""
    total = 0.0
    for force in contact_normals(s, geoms, others):
        total += force  # the same sums in the same order: a partial sum never exceeds the whole
        if total > more_than:
            return True
    return False


def contacts_of(s: Signals, geoms: set[int]) -> Iterator[tuple[int, int]]:
    """(index, the other geom) of each contact of one of `geoms`, in MuJoCo's order of the contacts."""
    for index, (a, b) in enumerate(s.contact_pairs()):
        if a in geoms:
            yield index, b
        elif b in geoms:
            yield index, a


def _touching_world_or_robot(s: Signals, geoms: set[int], more_than: float) -> tuple[bool, bool]:
    """(`touching(s, geoms, world_geoms(s), more_than)`, and, when that is False, the same for
    `robot_geoms(s)`) in one pass over the contacts: what `dropped` asks every control tick."""
    import mujoco

    world, robot = world_geoms(s), robot_geoms(s)
    model, data = s.sim.model, s.sim.data
    wrench = np.zeros(6)
    on_world = on_robot = 0.0  # the sums of `touching`, in the same order
    robot_touches = False  # once its sum passes `more_than`, the robot's contacts need no more forces
    for index, other in contacts_of(s, geoms):
        counts_world, counts_robot = other in world, not robot_touches and other in robot
        if counts_world or counts_robot:
            mujoco.mj_contactForce(model, data, index, wrench)
            force = abs(float(wrench[0]))
            if counts_world:
                on_world += force
                if on_world > more_than:
                    return True, False
            if counts_robot:
                on_robot += force
                robot_touches = on_robot > more_than
    return False, robot_touches


def contact_normals(s: Signals, geoms: set[int], others: set[int] | None) -> Iterator[float]:
    """The normal force (N) of each contact between `geoms` and `others` (None: anything else),
    in MuJoCo's order of the contacts."""
    import mujoco

    model, data = s.sim.model, s.sim.data
    wrench = np.zeros(6)
    for index, other in contacts_of(s, geoms):
        if (others is None and other not in geoms) or (others is not None and other in others):
            mujoco.mj_contactForce(model, data, index, wrench)
            yield abs(float(wrench[0]))


def prop_position(s: Signals, ref: str) -> np.ndarray:
    """World position of a prop's centre site or of a named part (`door.handle`)."""
    from locoman.sim.props import prop_site

    return np.asarray(s.sim.data.site_xpos[prop_site(s.sim.model, ref)], float)


def _contact_n(p: Contact, s: Signals) -> float:
    return contact_force(s, effector_geoms(s, p.effector), target_geoms(s, p.prop))


@predicate("contact")
def _contact(p: Contact, s: Signals) -> bool:
    return _contact_n(p, s) >= p.min_force


def robot_geoms(s: Signals) -> set[int]:
    cache = s.__dict__
    if "_robot_geoms" not in cache:
        from locoman.robot.models import ROBOT_CONTYPE  # an import statement costs a µs: once

        cache["_robot_geoms"] = {int(g) for g in np.flatnonzero(s.sim.model.geom_contype == ROBOT_CONTYPE)}
    return cache["_robot_geoms"]


def not_robot_geoms(s: Signals) -> set[int]:
    """Geoms that are not the robot's: props, the floor, the world."""
    cache = s.__dict__
    if "_not_robot_geoms" not in cache:
        cache["_not_robot_geoms"] = set(range(s.sim.model.ngeom)) - robot_geoms(s)
    return cache["_not_robot_geoms"]


def hand_force(s: Signals, side: str) -> float:
    """The normal force (N) a hand presses on things not the robot (what it holds or pushes)."""
    hands = s.controller.description.hands
    return contact_force(s, effector_geoms(s, getattr(hands, side)), not_robot_geoms(s))


def world_geoms(s: Signals) -> set[int]:
    """Geoms of the world body: the floor (and whatever else is welded to the world)."""
    cache = s.__dict__
    if "_world_geoms" not in cache:
        cache["_world_geoms"] = {int(g) for g in np.flatnonzero(s.sim.model.geom_bodyid == 0)}
    return cache["_world_geoms"]


def _held_n(p: Held, s: Signals) -> tuple[float, float]:
    """(normal force on the prop from the robot, from anything else), N."""
    box = target_geoms(s, p.prop)
    by_robot = contact_force(s, box, robot_geoms(s))
    return by_robot, contact_force(s, box, None) - by_robot


@predicate("held")
def _held(p: Held, s: Signals) -> bool:
    by_robot, elsewhere = _held_n(p, s)
    return by_robot >= p.min_force and elsewhere < 1.0


@watch("was_held")
def _watch_held(p: WasHeld, s: Signals) -> None:
    key = (p.prop, p.min_force)
    if key not in s.held_once and _held(p, s):
        s.held_once[key] = s.time - s.episode_start


@predicate("was_held")
def _was_held(p: WasHeld, s: Signals) -> bool:
    _watch_held(p, s)  # this tick too, should a condition read it before the runner's watch
    return (p.prop, p.min_force) in s.held_once


@predicate("lifted")
def _lifted(p: Lifted, s: Signals) -> bool:
    return s.box(p.prop).rise >= p.min_height


def _commanded_palms_height(s: Signals) -> float:
    """Mean height of the palms in the controller's model: where the robot means them to be."""
    ctl = s.controller
    hands = ctl.description.hands
    return (ctl.frame_height(hands.left) + ctl.frame_height(hands.right)) / 2


#: A prop that never rose this far (m) was never lifted: nothing to drop.
LIFTED_AT = 0.03


@predicate("dropped")
def _dropped(p: Dropped, s: Signals) -> bool:
    """Two rules: on the floor after it was lifted; or more than `max_drop` below its highest
    point, less what the robot lowered it on purpose (its palms commanded down while touching it)."""
    watch = s.drops.get(p.prop)
    if watch is None:  # the whole readout once: it checks that the prop is a box
        rise = s.box(p.prop).rise
        watch = s.drops[p.prop] = DropWatch(rise, _commanded_palms_height(s))
    else:
        rise = s.box_rise(p.prop)
    if watch.reason is not None:
        return True
    if rise >= watch.peak:
        watch.peak, watch.lowered = rise, 0.0
        if watch.peak >= LIFTED_AT:
            watch.hands_at_peak = _commanded_palms_height(s)
        return False
    if watch.peak < LIFTED_AT:
        return False
    on_world, on_robot = _touching_world_or_robot(s, target_geoms(s, p.prop), 1.0)
    if on_world:
        watch.reason = f"{p.prop} on the floor"
    else:
        if on_robot:  # a deliberate lowering moves the palms down
            watch.lowered = max(0.0, watch.hands_at_peak - _commanded_palms_height(s))
        fall = watch.peak - rise
        if fall > p.max_drop + watch.lowered:
            lowered = f", {watch.lowered:.2f} m of it lowered by the palms" if watch.lowered > 0.005 else ""
            watch.reason = f"{p.prop} {fall:.2f} m below its highest point (max_drop {p.max_drop:g} m{lowered})"
    return watch.reason is not None


@predicate("door_angle")
def _door_angle(p: DoorAngle, s: Signals) -> bool:
    return _within(s.door_angles(p.prop)[0], p.min_deg, p.max_deg)


@predicate("handle_angle")
def _handle_angle(p: HandleAngle, s: Signals) -> bool:
    return s.door_angles(p.prop)[1] >= p.min_deg


def _distance_m(p: Distance, s: Signals) -> float:
    other = np.asarray(s.state().base_position) if p.to is None else prop_position(s, p.to)
    return _norm((prop_position(s, p.prop) - other)[:2])


@predicate("distance")
def _distance(p: Distance, s: Signals) -> bool:
    return _within(_distance_m(p, s), p.min, p.max)


def _displaced_m(p: Displaced, s: Signals) -> float:
    moved = np.asarray(s.box(p.prop).displacement)
    if p.axis == "xyz":
        return _norm(moved)
    if p.axis == "xy":
        return _norm(moved[:2])
    return float((s.start_frame[:3, :3].T @ moved)["xyz".index(p.axis)])


@predicate("displaced")
def _displaced(p: Displaced, s: Signals) -> bool:
    return _within(_displaced_m(p, s), p.min, p.max)


#: How far (m) a resting prop's bottom may be below its support's highest point: contact
#: penetration, and a support box tilted by what sits on it.
SINK_TOLERANCE = 0.01


@dataclass(frozen=True)
class _Resting:
    #: normal force between the prop and the support, N
    force: float
    #: the prop's centre is over the support's top
    over: bool
    #: the prop's bottom above the support's highest point, m (negative: below it)
    gap: float


def _resting(p: RestsOn, s: Signals) -> _Resting:
    from locoman.sim.props import top_surface

    box = s.box(p.prop)
    top = top_surface(s.sim.model, s.sim.data, p.on)
    force = contact_force(s, target_geoms(s, p.prop), target_geoms(s, p.on))
    return _Resting(force, top.covers(np.asarray(box.position)), box.bottom - top.height)


@predicate("rests_on")
def _rests_on(p: RestsOn, s: Signals) -> bool:
    resting = _resting(p, s)
    return resting.force >= p.min_force and resting.over and resting.gap >= -SINK_TOLERANCE


@predicate("latched")
def _latched(p: Latched, s: Signals) -> bool:
    return s.door(p.prop).latched


def _beyond(p: Past, s: Signals) -> float:
    door = s.door(p.prop)
    offset = np.asarray(s.state().base_position) - np.asarray(door.plane_point)
    return float(offset[:2] @ np.asarray(door.plane_normal)[:2])


@predicate("past")
def _past(p: Past, s: Signals) -> bool:
    return _beyond(p, s) >= p.min_distance


@reward("hand_to")
def _hand_to(p: HandTo, s: Signals, outcome: StageEnd) -> float:
    target = prop_position(s, p.target) + np.asarray(p.offset)
    return float(np.linalg.norm(s.frame_pose(p.effector)[:3, 3] - target))


@reward("stance_to")
def _stance_to(p: StanceTo, s: Signals, outcome: StageEnd) -> float:
    from locoman.wbc.stages import stance_frame

    feet = s.controller.description.feet
    stance = stance_frame(s.frame_pose(feet.left), s.frame_pose(feet.right))
    value = float(np.linalg.norm(stance[:2, 3] - (prop_position(s, p.target)[:2] + np.asarray(p.offset))))
    if p.heading_deg is not None:
        heading = math.atan2(stance[1, 0], stance[0, 0])
        error = (heading - math.radians(p.heading_deg) + math.pi) % (2 * math.pi) - math.pi
        value += p.yaw_weight * abs(error)
    return value


def _at_stage_start(outcome: StageEnd, name: str, kind: type[StateT]) -> StateT | None:
    state = outcome.get("stage_start_props", {}).get(name)
    return state if isinstance(state, kind) else None


@reward("prop_height")
def _prop_height(p: PropHeight, s: Signals, outcome: StageEnd) -> float:
    from locoman.sim.props import BoxState

    start = _at_stage_start(outcome, p.prop, BoxState)
    return s.box(p.prop).rise - (start.rise if start is not None else 0.0)


@reward("grip")
def _grip(p: Grip, s: Signals, outcome: StageEnd) -> float:
    prop = target_geoms(s, p.prop)
    least = min(contact_force(s, effector_geoms(s, hand), prop) for hand in p.hands)
    return min(least, p.max_force) / p.max_force


@reward("door_opening")
def _door_opening(p: DoorOpening, s: Signals, outcome: StageEnd) -> float:
    from locoman.sim.props import DoorState

    start = _at_stage_start(outcome, p.prop, DoorState)
    return math.radians(s.door(p.prop).angle_deg - (start.angle_deg if start is not None else 0.0))


# --- what each predicate measured, in words ---------------------------------------------------


@measure("timeout")
def _timeout_measure(p: Timeout, s: Signals) -> str:
    return f"stage ran {s.time - s.stage_start:.2f} s"


@measure("elapsed")
def _elapsed_measure(p: Elapsed, s: Signals) -> str:
    return f"episode ran {s.time - s.episode_start:.2f} s"


@measure("converged")
def _converged_measure(p: Converged, s: Signals) -> str:
    moving = "targets still moving, " if s.targets_moving() else ""
    return f"{moving}tracking error {s.tracking_error():.3f}"


@measure("fallen")
def _fallen_measure(p: Fallen, s: Signals) -> str:
    state = s.state()
    return f"trunk {float(state.base_position[2]):.2f} m high, tilted {math.degrees(state.tilt):.0f}°"


@measure("stage_reached")
def _stage_reached_measure(p: StageReached, s: Signals) -> str:
    return f"stages started: {', '.join(sorted(s.stages_started)) or 'none'}"


@measure("moved")
def _moved_measure(p: Moved, s: Signals) -> str:
    return f"trunk moved {_moved_m(p, s):.3f} m along {p.axis}"


@measure("turned")
def _turned_measure(p: Turned, s: Signals) -> str:
    return f"trunk turned {_turned_deg(s):.1f}°"


@measure("effector_at")
def _effector_at_measure(p: EffectorAt, s: Signals) -> str:
    return f"{p.effector} {_effector_off_m(p, s):.3f} m away"


@measure("force")
def _force_measure(p: Force, s: Signals) -> str:
    return f"{p.axis} force {_force_n(p, s):.1f} N"


@measure("contact")
def _contact_measure(p: Contact, s: Signals) -> str:
    return f"{_contact_n(p, s):.1f} N between {p.effector} and {p.prop or 'anything'}"


@measure("held")
def _held_measure(p: Held, s: Signals) -> str:
    by_robot, elsewhere = _held_n(p, s)
    return f"{by_robot:.1f} N from the robot, {elsewhere:.1f} N from elsewhere"


@measure("was_held")
def _was_held_measure(p: WasHeld, s: Signals) -> str:
    since = s.held_once.get((p.prop, p.min_force))
    if since is None:
        return f"{p.prop} not held so far ({_held_measure(p, s)})"
    return f"{p.prop} first held {since:.2f} s into the episode"


@measure("lifted")
def _lifted_measure(p: Lifted, s: Signals) -> str:
    return f"{p.prop} {s.box(p.prop).rise:.3f} m above its start"


@measure("dropped")
def _dropped_measure(p: Dropped, s: Signals) -> str:
    watch = s.drops.get(p.prop)
    if watch is None:
        return "not watched yet"
    if watch.reason is not None:
        return watch.reason
    return f"{p.prop} {watch.peak - s.box(p.prop).rise:.3f} m below its highest point"


@measure("door_angle")
def _door_angle_measure(p: DoorAngle, s: Signals) -> str:
    return f"{p.prop} open {s.door(p.prop).angle_deg:.1f}°"


@measure("handle_angle")
def _handle_angle_measure(p: HandleAngle, s: Signals) -> str:
    return f"{p.prop} handle pressed {s.door(p.prop).handle_deg:.1f}°"


@measure("distance")
def _distance_measure(p: Distance, s: Signals) -> str:
    return f"{p.to or 'trunk'} {_distance_m(p, s):.2f} m from {p.prop}"


@measure("displaced")
def _displaced_measure(p: Displaced, s: Signals) -> str:
    return f"{p.prop} displaced {_displaced_m(p, s):.3f} m ({p.axis})"


@measure("rests_on")
def _rests_on_measure(p: RestsOn, s: Signals) -> str:
    r = _resting(p, s)
    over = "over" if r.over else "not over"
    return f"{r.force:.1f} N between {p.prop} and {p.on}; centre {over} its top, bottom {r.gap:+.3f} m from it"


@measure("latched")
def _latched_measure(p: Latched, s: Signals) -> str:
    door = s.door(p.prop)
    state = "latched" if door.latched else "released"
    return f"{p.prop} {state}: handle pressed {door.handle_deg:.1f}°, leaf open {door.angle_deg:.1f}°"


@measure("past")
def _past_measure(p: Past, s: Signals) -> str:
    return f"trunk {_beyond(p, s):.2f} m beyond {p.prop}'s plane"
