"""Any task file as a Gymnasium environment: one step per FSM stage (paper §3.2, Fig. 2).

After a stage ends the policy observes the depth image, the proprioception and the one-hot of
the next stage; its action adjusts that stage's targets (`w = w0 + δw(a)`), `step` runs the stage
in physics and returns the stage's reward. `terminated` whenever the episode ends: the FSM ends
(success or not), a failure holds (a fall, a drop), or one of the task's limits (`episode.max_time`,
`episode.max_stages`) is reached. The limits belong to the task, and the `clock` observation shows
how much of them is used, so the state stays Markov and a learner never bootstraps past the end
(`truncated` is left to wrappers such as Gymnasium's TimeLimit).

Observation (`Dict`):
- `depth` (H, W) float32 metres, from the head camera by ray casting; pixels farther than
  `max_range` (or with no hit) hold the task's `fill` value (0.0 by default);
- `proprio` (P,) float32: the task's proprioceptive terms in order (`docs/env.md` lists units);
- `stage` (n_stages,) float32 one-hot of the stage the next action applies to (all zero at the end);
- `clock` (2,) float32: simulated time over `episode.max_time` and stages run over
  `episode.max_stages` (`observation.clock`, on by default).

`info["privileged"]` (not observed): the props' state in the robot's current stance frame (a box's
centre, size and yaw; a door's handle position, leaf and handle angles; a table's top centre), the
ground truth the paper's depth network estimates (its Table 1: box 6-D pose from depth). Training
uses it as the target of an auxiliary loss on the depth features (`training.aux_weight`); the
policy never sees it.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from locoman.env.episode import StageOutcome, TaskNotExecutable, TaskRunner
from locoman.env.proprio import missing_terms, proprioception

if TYPE_CHECKING:
    from locoman.sim.depth import DepthCamera

#: Values per prop in `info["privileged"]`, by prop type.
PRIVILEGED_SIZES = {"box": 8, "door": 5, "table": 3, "shelf": 3}


def _load(task: Any) -> Any:
    if isinstance(task, (str, Path)):
        from locoman.spec.check import TaskFileError, load_task

        try:
            return load_task(task)
        except TaskFileError as error:
            raise ValueError(str(error)) from None
    return task


class TaskEnv(gym.Env):
    """A locoman task file as a Gymnasium environment."""

    metadata = {"render_modes": ["depth_array"], "render_fps": 1}  # noqa: RUF012 - gymnasium.Env declares it an instance attribute
    observation_space: spaces.Dict
    action_space: spaces.Box

    def __init__(
        self,
        task: str | Path | Any,
        *,
        randomize: bool = True,
        solver: Literal["kinematics", "dynamics"] = "kinematics",
        render_mode: str | None = None,
        trace: bool = False,
    ) -> None:
        from locoman.plugins import load

        self.spec_task = _load(task)
        load("execution")  # before asking which terms can be computed
        missing = missing_terms(self.spec_task.observation.proprio)
        if missing:
            raise TaskNotExecutable(f"proprioceptive term(s) {', '.join(missing)} cannot be computed yet")
        self.runner = TaskRunner(self.spec_task, solver=solver, randomize=randomize, trace=trace)
        self.stage_names = list(self.spec_task.stages)
        self.distance = self.spec_task.stage_graph().distance_to_goal()
        observation = self.spec_task.observation
        self.depth_spec = observation.depth
        depth_high = 0.0 if self.depth_spec is None else max(self.depth_spec.max_range, self.depth_spec.fill)
        bounds = {"depth": (0.0, depth_high), "proprio": (-np.inf, np.inf), "stage": (0.0, 1.0), "clock": (0.0, np.inf)}
        self.observation_space = spaces.Dict(
            {
                key: spaces.Box(np.float32(bounds[key][0]), np.float32(bounds[key][1]), shape, np.float32)
                for key, shape in observation.shapes(len(self.stage_names)).items()
            }
        )
        # A task without action components still takes a one-element action (ignored).
        self.action_space = spaces.Box(-1.0, 1.0, (max(1, self.spec_task.action_size),), np.float32)
        self.render_mode = render_mode
        self._camera: DepthCamera | None = None
        self._last_depth: np.ndarray | None = None
        self._start_stage: str | None = None
        self._midway: dict[str, dict[str, Any]] | None = None

    # -- Gymnasium API ------------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        episode_seed = int(self.np_random.integers(0, 2**31 - 1))
        midway = options.get("midway_init", False)
        try:
            ranges = self.focus_ranges(options.get("randomize") or {})
        except ValueError as error:
            raise ValueError(f"options 'randomize': {error}") from None
        if midway and ranges:
            raise ValueError("options 'randomize' applies to whole episodes; a midway_init start is not randomised")
        if midway:
            records = self.midway_states()
            if midway is True:
                names = sorted(records)
                if not names:
                    raise ValueError(f"task {self.spec_task.task!r}: the default run reached no midway_init stage")
                name = names[int(self.np_random.integers(len(names)))]
            else:
                name = str(midway)
                if name not in records:
                    known = ", ".join(sorted(records)) or "none"
                    raise ValueError(f"no mid-way state for stage {name!r} (recorded: {known})")
            self.runner.restore(name, records[name], episode_seed)
        else:
            self.runner.reset(episode_seed, ranges=ranges)
        self._camera = None
        if self.depth_spec is not None:
            from locoman.sim.depth import DepthCamera

            self._camera = DepthCamera.from_spec(
                self.runner.sim.model,
                self.depth_spec,
                rng=np.random.default_rng(episode_seed),
                robot=self.spec_task.robot.name,
            )
        self._start_stage = self.runner.stage_name
        self._return = 0.0
        return self._observation(), self._info(None)

    def step(self, action):
        if self.runner.stage_name is None:
            raise RuntimeError("step() after the episode ended: call reset()")
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if not np.all(np.isfinite(action)):
            action = np.nan_to_num(action, nan=0.0, posinf=1.0, neginf=-1.0)
        outcome = self.runner.run_stage(action)
        self._return += outcome.reward
        return self._observation(), float(outcome.reward), bool(outcome.episode_over), False, self._info(outcome)

    def focus_ranges(self, ranges: dict[str, Any]) -> dict[str, Any]:
        """`reset(options={"randomize": ranges})`'s ranges (dotted path -> a `randomize:` entry, as a
        dict or a Distribution) as Distributions; ValueError unless each is a sub-range of the task's."""
        from pydantic import ValidationError

        from locoman.spec.base import Distribution
        from locoman.spec.sampling import focus_problems

        try:
            parsed = {key: Distribution.model_validate(value) for key, value in ranges.items()}
        except ValidationError as error:
            first = error.errors(include_url=False)[0]
            raise ValueError(f"{'.'.join(str(part) for part in first['loc'])}: {first['msg']}") from None
        problems = focus_problems(self.spec_task, parsed)
        if problems:
            raise ValueError(problems[0][1])
        return parsed

    def midway_states(self) -> dict[str, dict[str, Any]]:
        """Recorded start states of the mid-way stages, cached on disk keyed by the task's content."""
        if self._midway is None:
            from locoman.env.midway import load_or_record

            self._midway = load_or_record(self.spec_task, self.runner)
        return self._midway

    def render(self):
        if self.render_mode == "depth_array":
            return self._last_depth
        return None

    def close(self) -> None:
        self._camera = None

    # -- pieces -------------------------------------------------------------------------------------

    def _observation(self) -> dict[str, np.ndarray]:
        runner = self.runner
        obs: dict[str, np.ndarray] = {}
        if self._camera is not None:
            # Poses are those of the last physics step's start (1 ms old): recomputing them with
            # mj_kinematics would make observing change the episode, and runs must not depend on it.
            self._last_depth = self._camera.render(runner.sim.data)
            obs["depth"] = self._last_depth
        obs["proprio"] = proprioception(self.spec_task.observation.proprio, runner.signals)
        if "stage" in self.observation_space.spaces:
            onehot = np.zeros(len(self.stage_names), np.float32)
            if runner.stage_name is not None:
                onehot[self.stage_names.index(runner.stage_name)] = 1.0
            obs["stage"] = onehot
        if "clock" in self.observation_space.spaces:
            episode = self.spec_task.episode
            elapsed = runner.sim.time - runner.signals.episode_start
            obs["clock"] = np.array([elapsed / episode.max_time, runner.stages_run / episode.max_stages], np.float32)
        return obs

    @property
    def privileged_size(self) -> int:
        """Length of `info["privileged"]` (0: the scene has no prop with a privileged readout)."""
        return sum(PRIVILEGED_SIZES.get(prop.type, 0) for prop in self.spec_task.scene.values())

    def _privileged(self) -> np.ndarray:
        from locoman.sim.props import BoxState, DoorState, TableState
        from locoman.wbc.stages import stance_frame

        runner = self.runner
        signals, feet = runner.signals, runner.controller.description.feet
        frame = stance_frame(signals.frame_pose(feet.left), signals.frame_pose(feet.right))
        rotation, origin = frame[:3, :3], frame[:3, 3]
        yaw = math.atan2(frame[1, 0], frame[0, 0])

        def local(point: Any) -> list[float]:
            return (rotation.T @ (np.asarray(point, dtype=np.float64) - origin)).tolist()

        values: list[float] = []
        scene = runner.episode_task.scene
        for name in sorted(scene):
            prop = scene[name]
            if prop.type not in PRIVILEGED_SIZES:
                continue
            state = signals.prop(name)
            if isinstance(state, BoxState):
                relative = math.radians(state.yaw_deg) - yaw
                # a box looks the same turned by 90 deg: its yaw is read modulo a quarter turn
                values += local(state.position) + list(prop.size) + [math.sin(4 * relative), math.cos(4 * relative)]
            elif isinstance(state, DoorState):
                values += local(state.handle_position) + [state.angle_deg / 90.0, state.handle_deg / 45.0]
            elif isinstance(state, TableState):
                values += local(state.top_center)
        return np.asarray(values, dtype=np.float32)

    def _info(self, outcome: StageOutcome | None) -> dict[str, Any]:
        runner = self.runner
        current = runner.stage_name
        info: dict[str, Any] = {
            "stage": current,
            "start_stage": self._start_stage,
            "success": bool(outcome.success) if outcome is not None and outcome.success is not None else False,
            "failure_reason": outcome.failure_reason if outcome is not None else None,
            # the paper's l (eq. 6): stage steps still needed to complete the task; 0 only on success
            "distance_to_goal": self._distance(outcome),
            "sim_time_s": runner.sim.time - runner.signals.episode_start,
        }
        if self.spec_task.scene:
            info["privileged"] = self._privileged()
        if outcome is not None:
            info.update(
                completed_stage=outcome.stage,
                done_by=outcome.done_by,
                reward_terms=dict(outcome.terms),
                fell=outcome.fell,
            )
            if outcome.trace is not None:
                info["trace"] = outcome.trace.to_dict()
        return info

    def _distance(self, outcome: StageOutcome | None) -> int:
        """The paper's l (eq. 6) of the step that led here: the stage steps still needed to complete
        the task from this point, counting the terminal stage itself. 0 only for the step that
        completes the task; 1 for the step into the terminal stage; a failure, a fall or a limit in
        stage s leaves s unfinished: 1 + hops(s -> terminal). Stages with no way to the end count
        as the number of stages + 1."""
        unreachable = len(self.stage_names) + 1
        if outcome is not None and outcome.episode_over:
            if outcome.success:
                return 0
            return 1 + int(self.distance.get(outcome.stage, unreachable - 1))
        current = self.runner.stage_name
        return 1 + int(self.distance.get(current, unreachable - 1)) if current else unreachable


def make_env(task: str | Path | Any, **overrides: Any) -> TaskEnv:
    """The Gymnasium environment of a task file (or a validated TaskSpec).

    Keyword overrides: `randomize` (default True), `solver` ('kinematics' or 'dynamics'),
    `render_mode` ('depth_array'), `trace` (each step's info holds the stage's `trace`).
    """
    return TaskEnv(task, **overrides)
