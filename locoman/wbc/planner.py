"""Walk planning off the control loop: a planner process computes each walk while the loop ticks.

A walk's references come from PlaCo's walk pattern generator: one QP over the whole walk
(25-50 ms here for 12 steps) and its trajectory tabulated at the control period (as long again).
At 250 Hz that is 15-25 control periods. `BackgroundPlanner` runs both in a planner process; the
controller keeps ticking on its current references meanwhile, and the new walk takes over at a
fixed *simulated* time, `lead` seconds after the request, so a run's result never depends on how
fast the planner happened to be. When simulation outruns real time the handoff tick waits for the
plan (counted in `BackgroundPlanner.waits`); a loop paced at real time never does as long as
`lead` covers the planning time (`benchmarks/control_loop.py` measures both).

`InlinePlanner` plans in the calling thread at once (lead 0): the same tables, bit for bit.
The protocol is pickled `WalkRequest`s and `WalkTable`s over the worker's stdin/stdout; the worker
is an ordinary child process (not multiprocessing), so it also runs under daemonic actor
processes. If it cannot start, dies or hangs, planning falls back to inline with a warning.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import pickle
import select
import struct
import subprocess
import sys
import time
import warnings
from dataclasses import dataclass
from typing import IO, Any

import numpy as np
import placo

from locoman.wbc.walking import WalkParameters

#: s of simulated time between a background request and its walk's start (50 control periods)
DEFAULT_LEAD = 0.2
#: s of wall time after which a planner that has not answered is taken for hung
ANSWER_TIMEOUT = 30.0


@dataclass(frozen=True)
class WalkRequest:
    """Everything a planner needs, as plain data: footsteps (4x4 world poses, PlaCo's order:
    the two current feet first) with their sides, the gait, the CoM to start from."""

    robot_model: str  # the MJCF PlaCo loads (its path)
    params: WalkParameters
    foot_size: tuple[float, float]  # (length, width) m
    footsteps: tuple[np.ndarray, ...]
    sides: tuple[str, ...]
    com_start: np.ndarray
    sample_dt: float


@dataclass
class WalkTable:
    """A planned walk sampled every `sample_dt` from its start: arrays with one row per sample."""

    sample_dt: float
    duration: float
    omega: float
    com: np.ndarray  # (n, 3)
    com_velocity: np.ndarray  # (n, 3)
    T_left: np.ndarray  # (n, 4, 4)
    T_right: np.ndarray  # (n, 4, 4)
    R_trunk: np.ndarray  # (n, 3, 3)
    left_in_contact: np.ndarray  # (n,) bool
    right_in_contact: np.ndarray  # (n,) bool
    footsteps: tuple[np.ndarray, ...] = ()
    plan_time_s: float = 0.0
    sample_time_s: float = 0.0
    planned_by: str = "inline"


def _supports(request: WalkRequest, params: placo.HumanoidParameters) -> Any:  # PlaCo's supports
    footsteps = placo.Footsteps()
    length, width = request.foot_size
    for T, side in zip(request.footsteps, request.sides):
        f = placo.Footstep(width, length)
        f.side = placo.HumanoidRobot_Side.left if side == "left" else placo.HumanoidRobot_Side.right
        f.frame = T
        footsteps.append(f)
    return placo.FootstepsPlanner.make_supports(footsteps, 0.0, True, params.has_double_support(), True)


def walk_duration(request: WalkRequest, robot: placo.HumanoidRobot) -> float:
    """How long the planned walk will last (s), from its supports' durations: no QP."""
    params = request.params.to_placo(request.foot_size[0], request.foot_size[1], float(request.com_start[2]))
    generator = placo.WalkPatternGenerator(robot, params)
    return float(sum(generator.support_default_duration(s) for s in _supports(request, params)))


def plan_walk(request: WalkRequest, robot: placo.HumanoidRobot, planned_by: str = "inline") -> WalkTable:
    """Plan the walk with PlaCo's pattern generator and tabulate it (the planner's whole job)."""
    com = np.asarray(request.com_start, float)
    params = request.params.to_placo(request.foot_size[0], request.foot_size[1], float(com[2]))
    supports = _supports(request, params)
    started = time.perf_counter()
    trajectory = placo.WalkPatternGenerator(robot, params).plan(supports, com, 0.0)
    plan_time = time.perf_counter() - started
    started = time.perf_counter()
    duration = float(trajectory.t_end)
    omega = float(np.sqrt(9.81 / com[2]))
    n = int(np.ceil(duration / request.sample_dt)) + 1
    taus = [min(k * request.sample_dt, duration) for k in range(n)]
    table = WalkTable(
        sample_dt=request.sample_dt,
        duration=duration,
        omega=omega,
        com=np.array([trajectory.get_p_world_CoM(t) for t in taus]),
        com_velocity=np.array([trajectory.get_v_world_CoM(t) if t < duration else np.zeros(3) for t in taus]),
        T_left=np.array([trajectory.get_T_world_left(t) for t in taus]),
        T_right=np.array([trajectory.get_T_world_right(t) for t in taus]),
        R_trunk=np.array([trajectory.get_R_world_trunk(t) for t in taus]),
        left_in_contact=np.ones(n, bool),
        right_in_contact=np.ones(n, bool),
        footsteps=tuple(request.footsteps),
        plan_time_s=plan_time,
        planned_by=planned_by,
    )
    for k, t in enumerate(taus):
        if not trajectory.support_is_both(t):
            left = trajectory.support_side(t) == placo.HumanoidRobot_Side.left
            table.left_in_contact[k], table.right_in_contact[k] = left, not left
    table.sample_time_s = time.perf_counter() - started
    return table


class InlinePlanner:
    """Plans in the caller's thread, at once: the walk starts at the request's time."""

    lead = 0.0
    waits = 0

    def __init__(self, robot: placo.HumanoidRobot):
        self.robot = robot

    def submit(self, request: WalkRequest) -> Ticket:
        return Ticket(table=plan_walk(request, self.robot))


@dataclass
class Ticket:
    """A plan being made: `result()` gives its table (waiting for it if need be)."""

    table: WalkTable | None = None
    request: WalkRequest | None = None
    number: int = 0
    worker: _Worker | None = None

    def ready(self) -> bool:
        return self.table is not None or (self.worker is not None and self.worker.answered(self.number))

    def cancel(self) -> None:
        """The plan is no longer wanted (a newer walk replaced it): its answer is dropped."""
        if self.table is None and self.worker is not None:
            self.worker.discard(self.number)

    def result(self) -> WalkTable:
        if self.table is None:
            assert self.worker is not None and self.request is not None  # a background plan's ticket
            self.table = self.worker.take(self.number, self.request)
        return self.table


class BackgroundPlanner:
    """Plans in a planner process; each walk starts `lead` seconds (simulated) after its request."""

    def __init__(self, robot: placo.HumanoidRobot, robot_model: str, lead: float = DEFAULT_LEAD):
        self.robot, self.lead = robot, lead
        self.waits = 0  # handoffs that had to wait for the plan (simulation outran the planner)
        # start it now and have it load the robot: that takes it ~0.3 s, the controller's first walk should not
        _Worker.shared().preload(robot_model)

    def submit(self, request: WalkRequest) -> Ticket:
        worker = _Worker.shared()
        return Ticket(request=request, number=worker.send(request), worker=worker)


class _Worker:
    """The planner process of this Python process (one, shared by its controllers), and its pipe."""

    _instance: _Worker | None = None

    @classmethod
    def shared(cls) -> _Worker:
        if cls._instance is None or cls._instance.dead:
            cls._instance = cls()
        return cls._instance

    def __init__(self):
        self.dead, self._next, self._answers, self._discarded, self._preloaded = False, 0, {}, set(), set()
        self._robots: dict[str, placo.HumanoidRobot] = {}
        try:
            # unbuffered pipes: select() on the answers' pipe must see every byte not yet read
            self._process = subprocess.Popen(
                [sys.executable, "-c", "from locoman.wbc.planner import serve; serve()"],
                stdin=subprocess.PIPE,
                bufsize=0,
                stdout=subprocess.PIPE,
                env=os.environ | {"PYTHONUNBUFFERED": "1"},
            )
            atexit.register(self.stop)
        except OSError as exc:
            self._give_up(f"cannot start the planner process ({exc})")

    def send(self, request: WalkRequest) -> int:
        self._next += 1
        if not self.dead:
            try:
                _write(self._request_stream, (self._next, request))
            except (OSError, ValueError) as exc:
                self._give_up(f"the planner process is gone ({exc})")
        return self._next

    def preload(self, robot_model: str) -> None:
        """Have the worker load a robot model before its first request (no answer comes back)."""
        if not self.dead and robot_model not in self._preloaded:
            self._preloaded.add(robot_model)
            try:
                _write(self._request_stream, (0, robot_model))
            except (OSError, ValueError) as exc:
                self._give_up(f"the planner process is gone ({exc})")

    def discard(self, number: int) -> None:
        if self._answers.pop(number, None) is None:
            self._discarded.add(number)

    def answered(self, number: int) -> bool:
        if number in self._answers or self.dead:
            return True
        while select.select([self._answer_stream], [], [], 0)[0]:
            self._read_one()
            if number in self._answers or self.dead:
                return True
        return False

    def take(self, number: int, request: WalkRequest) -> WalkTable:
        deadline = time.monotonic() + ANSWER_TIMEOUT
        while number not in self._answers and not self.dead:
            if not select.select([self._answer_stream], [], [], max(0.0, deadline - time.monotonic()))[0]:
                self._give_up(f"the planner process did not answer in {ANSWER_TIMEOUT:.0f} s")
                break
            self._read_one()
        answer = self._answers.pop(number, None)
        if isinstance(answer, WalkTable):
            return answer
        if isinstance(answer, str):  # the worker could not plan: say so, plan here for the message
            warnings.warn(f"planner process: {answer}; planning inline", RuntimeWarning, stacklevel=3)
        return plan_walk(request, self._robot(request.robot_model))

    @property
    def _request_stream(self) -> IO[bytes]:
        stream = self._process.stdin
        assert stream is not None  # opened with stdin=PIPE
        return stream

    @property
    def _answer_stream(self) -> IO[bytes]:
        stream = self._process.stdout
        assert stream is not None  # opened with stdout=PIPE
        return stream

    def _read_one(self) -> None:
        try:
            number, answer = _read(self._answer_stream)
            if number in self._discarded:
                self._discarded.discard(number)
            else:
                self._answers[number] = answer
        except Exception as exc:  # noqa: BLE001 - a broken answer stream: whatever the cause, plan inline
            self._give_up(f"the planner process is gone ({exc or type(exc).__name__})")

    def _robot(self, model: str) -> placo.HumanoidRobot:
        if model not in self._robots:
            self._robots[model] = _load_robot(model)
        return self._robots[model]

    def _give_up(self, why: str) -> None:
        if not self.dead:
            warnings.warn(f"{why}; walks are planned inline from now on", RuntimeWarning, stacklevel=4)
        self.dead = True
        self.stop()

    def stop(self) -> None:
        process = getattr(self, "_process", None)
        if process is not None and process.poll() is None:
            try:
                process.stdin.close()
                process.wait(timeout=2.0)
            except (OSError, subprocess.TimeoutExpired):
                process.kill()


def _write(stream: IO[bytes], obj: object) -> None:
    payload = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    data = memoryview(struct.pack("<Q", len(payload)) + payload)
    while data:  # an unbuffered pipe may take part of it
        written = stream.write(data)
        data = data[written if written is not None else len(data) :]
    stream.flush()


def _read_exactly(stream: IO[bytes], n: int) -> bytes:
    chunks, left = [], n
    while left:
        chunk = stream.read(left)
        if not chunk:
            raise EOFError
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def _read(stream: IO[bytes]) -> Any:
    (n,) = struct.unpack("<Q", _read_exactly(stream, 8))
    return pickle.loads(_read_exactly(stream, n))


def _load_robot(model: str) -> placo.HumanoidRobot:
    from locoman.robot.models import _quiet_stdout

    with _quiet_stdout():
        return placo.HumanoidRobot(model, placo.Flags.mjcf | placo.Flags.ignore_collisions)


def serve() -> None:
    """The planner process: answer requests from stdin until it closes."""
    stdin = sys.stdin.buffer
    # the answers get their own copy of the pipe; file descriptor 1 (where PlaCo's C++ prints)
    # and Python's stdout both go to stderr, so nothing else can write into the answers
    stdout = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    robots: dict[str, placo.HumanoidRobot] = {}
    while True:
        try:
            number, request = _read(stdin)
        except EOFError:
            return
        if isinstance(request, str):  # a model to load ahead of the requests
            with contextlib.suppress(Exception):  # the first real request reports it
                robots.setdefault(request, _load_robot(request))
            continue
        answer: WalkTable | str
        try:
            if request.robot_model not in robots:
                robots[request.robot_model] = _load_robot(request.robot_model)
            answer = plan_walk(request, robots[request.robot_model], planned_by="background")
        except Exception as exc:  # noqa: BLE001 - any failure goes back as a message, the worker lives on
            answer = f"{type(exc).__name__}: {exc}"
        _write(stdout, (number, answer))
