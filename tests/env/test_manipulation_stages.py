"""Stage programs for everyday manipulation, in physics: place, release, posture over hand targets,
a carrying walk after reach stages, and what `moved` reads at the start (task files: tests/env/tasks)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from locoman.env.episode import TaskRunner
from locoman.env.signals import hand_force, holds
from locoman.spec.check import check_text, load_task
from locoman.spec.task import TaskSpecBase as TaskSpec
from locoman.wbc.stages import PALM_OFFSET, EpisodeMemory, Grasped, stance_frame

TASKS = Path(__file__).parent / "tasks"
HANDS = ("left_hand", "right_hand")


def task(name: str, **replace: str) -> TaskSpec:
    """A task file of tests/env/tasks, with text replacements (a variant of it)."""
    path = TASKS / f"{name}.yaml"
    if not replace:
        return load_task(path)
    text = path.read_text()
    for old, new in replace.items():
        assert old in text, old
        text = text.replace(old, new)
    result = check_text(text, path.name)
    assert result.spec is not None, result
    return result.spec


class Recorder:
    """Per control tick: the running stage, the time, the palm positions and the box's centre; per
    stage its robot frame (at its first tick)."""

    def __init__(self) -> None:
        self.ticks: list[tuple[str, float, dict[str, np.ndarray], np.ndarray | None]] = []
        self.frames: dict[str, np.ndarray] = {}
        #: palm positions in the trunk frame at each stage's first tick
        self.in_trunk: dict[str, dict[str, np.ndarray]] = {}
        #: by stage: the props the robot touched at some tick
        self.touched: dict[str, set[str]] = {}

    def __call__(self, runner: TaskRunner) -> None:
        s = runner.signals
        hands = {frame: s.frame_pose(frame)[:3, 3].copy() for frame in HANDS}
        box = np.array(s.prop("box").position) if "box" in runner.episode_task.scene else None
        self.ticks.append((s.stage, s.time, hands, box))
        touched = self.touched.setdefault(s.stage, set())
        touched.update(prop for prop in runner.episode_task.scene if robot_touches(runner, prop))
        if s.stage not in self.frames:
            feet = runner.controller.description.feet
            self.frames[s.stage] = stance_frame(s.frame_pose(feet.left), s.frame_pose(feet.right))
            self.in_trunk[s.stage] = {frame: in_trunk(runner, hands[frame]) for frame in HANDS}

    def stage(self, name: str) -> list[tuple[float, dict[str, np.ndarray], np.ndarray | None]]:
        return [(t, hands, box) for stage, t, hands, box in self.ticks if stage == name]


def episode(spec: TaskSpec) -> tuple[TaskRunner, Recorder, object]:
    recorder = Recorder()
    runner = TaskRunner(spec, randomize=False, on_tick=recorder)
    result = runner.run_episode(0)
    return runner, recorder, result


def in_trunk(runner: TaskRunner, point: np.ndarray) -> np.ndarray:
    trunk = runner.signals.frame_pose("trunk")
    return trunk[:3, :3].T @ (point - trunk[:3, 3])


def test_moved_reads_zero_at_the_start():
    text = """
task: moved_zero
robot: {name: bhr10}
stages: {stand: {type: posture, terminal: true}}
success: {all: [{moved: {axis: x, min: -0.002, max: 0.002}}, {moved: {axis: y, min: -0.002, max: 0.002}}]}
"""
    spec = check_text(text, "moved_zero.yaml").spec
    assert spec is not None
    runner = TaskRunner(spec, randomize=False)
    runner.reset(0)
    # the trunk stands ~4 cm behind the feet's midpoint (the start frame's origin): before, x read -0.04
    assert runner.signals.start_trunk[0] < -0.02
    assert holds(spec.success, runner.signals)


@pytest.mark.slow
def test_a_carrying_walk_after_reach_stages_keeps_the_hands_on_the_trunk():
    # before: the first walk forced the orientation of the palms the reaches had placed by position
    # (the robot fell in walk_1); the second read the trunk-frame targets as world ones (fell in walk_2)
    runner, recorder, result = episode(task("carry_after_reach"))
    assert result.success, result.terminated_reason
    assert runner.signals.in_start_frame(runner.sim.state().base_position)[0] > 0.35  # three 15 cm walks
    for frame in HANDS:  # the palms stayed where the reaches put them, relative to the trunk
        now = in_trunk(runner, runner.signals.frame_pose(frame)[:3, 3])
        assert np.linalg.norm(now - recorder.in_trunk["walk_1"][frame]) < 0.03, frame


@pytest.mark.slow
def test_posture_overrides_the_hand_targets_of_reach_stages():
    posture_pose = episode(task("posture_only"))[0]
    runner, _, result = episode(task("posture_after_reach"))
    keep, _, kept = episode(task("posture_after_reach", **{"duration: 1.5\n": "duration: 1.5\n    hands: keep\n"}))
    assert result.success and kept.success
    for frame, reached in (("left_hand", [0.35, 0.25, 1.05]), ("right_hand", [0.35, -0.25, 0.95])):
        # default `hands: posture`: the arms come back to the posture pose (before: they stayed out)
        after = runner.signals.in_start_frame(runner.signals.frame_pose(frame)[:3, 3])
        expected = posture_pose.signals.in_start_frame(posture_pose.signals.frame_pose(frame)[:3, 3])
        assert np.linalg.norm(after - expected) < 0.02, frame
        # `hands: keep`: the reach targets still hold
        held = keep.signals.in_start_frame(keep.signals.frame_pose(frame)[:3, 3])
        assert np.linalg.norm(held - reached) < 0.02, frame


def box_distance(runner: TaskRunner, point: np.ndarray) -> float:
    """Distance of a point from the box's surface (0 inside), m."""
    box = runner.signals.prop("box")
    w, x, y, z = box.quat_wxyz
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    half = np.asarray(runner.episode_task.scene["box"].size) / 2
    local = R.T @ (np.asarray(point) - np.asarray(box.position))
    return float(np.linalg.norm(np.maximum(np.abs(local) - half, 0.0)))


def robot_touches(runner: TaskRunner, prop: str) -> bool:
    import mujoco

    model, data = runner.sim.model, runner.sim.data
    robot = {b for b in range(model.nbody) if model.body_rootid[b] == model.body_rootid[1]}  # the robot's tree
    for contact in data.contact[: data.ncon]:
        bodies = {int(model.geom_bodyid[contact.geom1]), int(model.geom_bodyid[contact.geom2])}
        names = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or "" for b in bodies}
        if bodies & robot and any(n == prop or n.startswith(f"{prop}/") for n in names):
            return True
    return False


@pytest.mark.slow
def test_place_puts_the_box_on_the_table_and_opens_the_palms_without_dragging_it():
    runner, recorder, result = episode(task("place_on_table"))
    assert result.success, result.terminated_reason
    stage = task("place_on_table").stages["put_down"]
    frame = recorder.frames["put_down"]
    target = frame[:3, :3] @ np.array([*stage.center[:2], 0.0]) + frame[:3, 3]
    ticks = recorder.stage("put_down")
    opening = [box for t, _, box in ticks if t >= ticks[0][0] + stage.duration - 1e-9]
    table_top = runner.signals.prop("table").height
    box = runner.signals.prop("box")
    # the box rests level on the table, within 5 cm of the target (measured 3.1 cm: it sits off the
    # palms' midpoint), and moved 2 mm while the palms opened and rose
    assert abs(box.bottom - table_top) < 0.005 and box.tilt_deg < 3.0
    assert np.linalg.norm(np.asarray(box.velocity)) < 0.01
    assert np.linalg.norm(np.asarray(box.position)[:2] - target[:2]) < 0.05
    assert np.linalg.norm(opening[-1] - opening[0]) < 0.01
    # the palms ended clear of it (5-8 cm), never dipped towards the table, and hold nothing
    end_hands = ticks[-1][1]
    assert all(box_distance(runner, end_hands[f]) > 0.04 for f in HANDS)
    assert min(hands[f][2] for _, hands, _ in ticks for f in HANDS) > table_top + 0.03
    # drawn back, standing up and the arms down along the body (the posture overrides the hand
    # targets): the robot touched neither the box nor the table after the place
    assert all(box_distance(runner, runner.signals.frame_pose(f)[:3, 3]) > 0.12 for f in HANDS)
    assert not any(recorder.touched[name] for name in ("back_off", "stand_up", "arms_in"))


@pytest.mark.slow
def test_release_with_let_go_false_opens_the_palms_and_keeps_them_above_the_table():
    runner, recorder, result = episode(task("release_box"))
    assert result.success, result.terminated_reason
    table_top = runner.signals.prop("table").height
    released = [tick for name in ("open_1", "open_2", "wait") for tick in recorder.stage(name)]
    # the palms stay controlled, 8 cm or more above the table top (let_go true: down to 17 cm below it)
    assert min(hands[f][2] for _, hands, _ in released for f in HANDS) > table_top + 0.05
    # the box is not dragged (0.6 mm) and still rests on the table
    assert np.linalg.norm(released[-1][2] - released[0][2]) < 0.01
    assert abs(runner.signals.prop("box").bottom - table_top) < 0.005
    assert not robot_touches(runner, "box") and not robot_touches(runner, "table")

    def gap(tick: tuple[float, dict[str, np.ndarray], np.ndarray | None]) -> float:
        return float(np.linalg.norm(tick[1]["left_hand"][:2] - tick[1]["right_hand"][:2]))

    # the second release opened the palms again (by 2 x 5 cm) and the wait kept them there
    assert gap(recorder.stage("wait")[-1]) - gap(recorder.stage("open_1")[-1]) > 0.08


@pytest.mark.slow
def test_a_second_release_moves_free_hands_from_where_they_are():
    runner, recorder, result = episode(task("release_twice"))
    assert result.success, result.terminated_reason
    before, after = recorder.stage("let_go")[-1][1], recorder.stage("wait")[-1][1]
    for frame in HANDS:  # before: a release of a free hand did nothing
        moved = runner.signals.in_start_frame(after[frame]) - runner.signals.in_start_frame(before[frame])
        assert np.linalg.norm(moved - [0.05, 0.0, 0.10]) < 0.02, (frame, moved)


def test_the_grasp_memory_round_trips_and_reads_what_earlier_versions_recorded():
    memory = EpisodeMemory(Grasped(half=0.103, yaw=0.1, width=0.2, squeeze=0.015), 0.025, {"waves": 2})
    assert EpisodeMemory.from_dict(json.loads(json.dumps(memory.as_dict()))) == memory  # the mid-way cache is JSON
    grip = {"min_force": 100.0, "max_force": 200.0, "rate": 0.05, "max_squeeze": 0.015}
    gripping = EpisodeMemory(Grasped(0.103, 0.1, 0.2, 0.015, grip), 0.025, {}, {"left": 0.004, "right": 0.006})
    assert EpisodeMemory.from_dict(json.loads(json.dumps(gripping.as_dict()))) == gripping
    # a mid-way cache written before the memory was typed: {"grasp": {"half", "yaw", "frame"}, ...}
    old = EpisodeMemory.from_dict({"grasp": {"half": 0.098, "yaw": 0.0, "frame": "trunk"}, "default_hand_lead": 0.025})
    assert old.grasp is not None and old.grasp.half == 0.098 and old.grasp.squeeze == 0.02
    assert old.grasp.width == pytest.approx(2 * (0.098 + 0.02 - PALM_OFFSET))
    assert EpisodeMemory.from_dict({"default_hand_lead": 0.025}).grasp is None


@pytest.mark.slow
def test_a_box_carried_to_a_second_table_is_put_down_on_it():
    # the box slips in the palms on the way: it meets the table above the place target, and the
    # place stops lowering there (before, the palms pressed it into the table and the robot fell)
    runner, recorder, result = episode(task("carry_to_second_table"))
    assert result.success, result.terminated_reason  # rests_on second_table, standing
    box, table = runner.signals.prop("box"), runner.signals.prop("second_table")
    assert abs(box.bottom - table.height) < 0.005 and box.tilt_deg < 3.0
    # carried 1.1 m, and not pushed along the table while the palms opened and drew back, the robot
    # stepped away and its arms came down
    assert np.linalg.norm(np.asarray(box.displacement)[:2]) > 1.0
    later = ("back_off", "step_away", "stand_again", "arms_in")
    assert np.linalg.norm(recorder.stage("arms_in")[-1][2] - recorder.stage("put_down")[-1][2]) < 0.01
    assert not any(recorder.touched[name] for name in later)


@pytest.mark.slow
def test_a_grasp_with_grip_keeps_the_palms_force_in_its_band_until_the_carry_ends():
    """The box squeezed 1 cm deep is held at ~63 N a palm to the end of a turn; with the squeeze's
    `grip` the palms press deeper from the lift on, to 100-200 N (measured: 135 N in the turn, each
    palm 15 mm deeper, `max_squeeze`)."""

    def carry(**replace: str) -> tuple[TaskRunner, dict[str, list[tuple[float, float]]], object]:
        forces: dict[str, list[tuple[float, float]]] = {}

        def record(runner: TaskRunner) -> None:
            s = runner.signals
            forces.setdefault(s.stage, []).append((hand_force(s, "left"), hand_force(s, "right")))

        runner = TaskRunner(task("carry_grip", **replace), randomize=False, on_tick=record)
        return runner, forces, runner.run_episode(0)

    runner, forces, result = carry()
    assert result.success, result.terminated_reason
    turn = np.array(forces["turn"][-250:])  # the last second: 250 control ticks of 4 ms
    assert turn.min() > 85.0 and 100.0 <= turn.mean() <= 200.0
    assert np.array(forces["bring_to_torso"][-50:]).mean() >= 95.0  # already in the band before the walk
    # each palm went deeper than the grasp's squeeze, by no more than `max_squeeze`
    depth = runner.memory.grip_depth
    assert all(0.002 < depth[side] <= 0.015 for side in ("left", "right"))
    assert runner.controller.hand_squeeze == depth

    _, loose, result = carry(**{"    grip: {min_force: 100.0, max_force: 200.0}\n": ""})
    assert result.success, result.terminated_reason
    assert np.array(loose["turn"][-250:]).mean() < 75.0


def test_grip_needs_a_force_band():
    text = (TASKS / "carry_grip.yaml").read_text()
    band = check_text(
        text.replace("min_force: 100.0, max_force: 200.0", "min_force: 200.0, max_force: 100.0"), "g.yaml"
    )
    assert band.spec is None and "min_force (200.0) must be below max_force (100.0)" in str(band)
