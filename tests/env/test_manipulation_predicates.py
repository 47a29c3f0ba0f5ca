"""Issue 12, section 3: the predicates of everyday manipulation, read in physics.

`displaced`, `rests_on`, `distance ... to`, `latched` and `was_held` on scenes with the robot in
them (tables, a shelf, stacked boxes, a wall, the paper's door and box tasks).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import yaml

from locoman.env.episode import TaskRunner
from locoman.env.signals import Reading, holds, readings
from locoman.paths import PROJECT_ROOT
from locoman.spec.check import check_text, load_task
from locoman.spec.conditions import condition_model

TASKS = PROJECT_ROOT / "tasks"

SCENE = """\
task: props_at_rest
scene:
  table: {type: table, position: [0.65, 0.0], height: 0.6}
  box: {type: box, position: [0.55, 0.0, 0.0], rests_on: table, size: [0.2, 0.2, 0.1], mass: 2.0}
  shelf: {type: shelf, position: [0.2, 1.0], yaw_deg: 90.0, height: 0.9}
  parcel: {type: box, position: [0.2, 1.0, 0.0], rests_on: shelf, size: [0.2, 0.3, 0.15], mass: 1.5}
  cube: {type: box, position: [0.2, 1.0, 0.0], rests_on: parcel, size: [0.1, 0.1, 0.1], mass: 0.5}
  wall: {type: wall, position: [0.0, -1.2], yaw_deg: -90.0}
stages:
  stand: {type: posture, duration: 0.5, done: {timeout: 1.5}, terminal: true}
success:
  all:
    - {rests_on: {prop: cube, on: parcel}}
    - {rests_on: {prop: parcel, on: shelf}}
    - {displaced: {prop: box, axis: x, min: 0.1}}
"""


def runner_for(text: str) -> TaskRunner:
    result = check_text(text, "task.yaml")
    assert result.ok, [str(p) for p in result.problems]
    return TaskRunner(result.spec, randomize=False)


def read(runner: TaskRunner, condition: dict[str, Any]) -> Reading:
    """One predicate leaf, evaluated on the running episode: its truth and what it measured."""
    (reading,) = readings(condition_model().model_validate(condition), runner.signals)
    return reading


def box_xy(runner: TaskRunner, name: str) -> np.ndarray:
    import mujoco

    body = mujoco.mj_name2id(runner.sim.model, mujoco.mjtObj.mjOBJ_BODY, name)
    return runner.sim.data.xpos[body].copy()


def test_a_pushed_box_reads_its_displacement_and_still_rests_on_the_table():
    runner = runner_for(SCENE)
    runner.reset(0)
    start = box_xy(runner, "box")
    runner.sim.step(4)  # contact forces, which `rests_on` reads, exist from the first physics step on
    assert read(runner, {"displaced": {"prop": "box", "max": 0.002}}).holds
    assert read(runner, {"rests_on": {"prop": "box", "on": "table"}}).holds
    runner.sim.push([25.0, 0.0, 0.0], 0.3, body="box")  # 2 kg, friction 1: it slides ~15 cm
    outcome = runner.run_stage()
    assert outcome.success, outcome.failure_reason
    moved = box_xy(runner, "box") - start
    assert 0.1 < moved[0] < 0.25 and abs(moved[1]) < 0.01
    along_x = read(runner, {"displaced": {"prop": "box", "axis": "x", "min": 0.1}})
    assert along_x.holds and along_x.measured == f"box displaced {moved[0]:.3f} m (x)"
    assert read(runner, {"displaced": {"prop": "box", "axis": "xy", "min": moved[0] - 0.002}}).holds
    assert not read(runner, {"displaced": {"prop": "box", "axis": "y", "min": 0.01}}).holds
    assert not read(runner, {"displaced": {"prop": "box", "max": 0.05}}).holds
    # it slid along the top: still resting on the table, now 0.1 m nearer to its far edge
    assert read(runner, {"rests_on": {"prop": "box", "on": "table"}}).holds
    to_table = read(runner, {"distance": {"prop": "box", "to": "table", "min": 0.0}})
    assert to_table.measured == f"table {abs(start[0] + moved[0] - 0.65):.2f} m from box"


def test_boxes_rest_on_a_shelf_and_on_each_other_and_not_on_what_they_do_not_touch():
    runner = runner_for(SCENE)
    result = runner.run_episode(0)
    assert not result.success  # nothing pushed the box: the displacement leaf is false, alone
    assert result.terminated_reason.startswith(
        "success condition not met: displaced(prop=box, axis=x, min=0.1) is false (box displaced "
    )
    on_shelf = read(runner, {"rests_on": {"prop": "parcel", "on": "shelf"}})
    assert on_shelf.holds
    # the parcel carries the cube: 1.5 + 0.5 kg on the board
    force = float(on_shelf.measured.split(" N ")[0])
    assert force == pytest.approx(2.0 * 9.81, rel=0.05)
    assert read(runner, {"rests_on": {"prop": "cube", "on": "parcel"}}).holds
    assert not read(runner, {"rests_on": {"prop": "cube", "on": "shelf"}}).holds  # above it, not touching
    assert not read(runner, {"rests_on": {"prop": "parcel", "on": "table"}}).holds
    assert not read(runner, {"rests_on": {"prop": "box", "on": "shelf"}}).holds
    # the shelf's top surface is where the parcel stands: 0.9 m high, under the parcel's centre
    shelf = runner.signals.prop("shelf")
    parcel = runner.signals.box("parcel")
    assert shelf["height"] == pytest.approx(0.9) and parcel.bottom == pytest.approx(0.9, abs=0.002)
    assert read(runner, {"distance": {"prop": "parcel", "to": "shelf.top", "max": 0.005}}).holds
    assert read(runner, {"distance": {"prop": "cube", "to": "parcel", "max": 0.005}}).holds


def test_a_box_knocked_off_the_table_no_longer_rests_on_it():
    runner = runner_for(SCENE)
    runner.reset(0)
    runner.sim.push([60.0, 0.0, 0.0], 0.4, body="box")  # off the far edge, onto the floor
    runner.run_stage()
    box = runner.signals.box("box")
    assert box.bottom < 0.3  # it fell
    reading = read(runner, {"rests_on": {"prop": "box", "on": "table"}})
    assert not reading.holds and "not over its top" in reading.measured
    assert read(runner, {"displaced": {"prop": "box", "axis": "z", "max": -0.3}}).holds


def test_the_latch_holds_at_the_start_and_releases_when_the_handle_is_pressed():
    runner = TaskRunner(load_task(TASKS / "door_opening.yaml"), randomize=False)
    runner.reset(0)
    at_start = read(runner, "latched")
    assert at_start.holds and at_start.measured.startswith("door latched: handle pressed 0.")
    seen = []
    while runner.stage_name not in (None, "push_unlatched"):
        stage = runner.stage_name
        runner.run_stage()
        seen.append((stage, read(runner, {"latched": "door"}).holds))
        door = runner.signals.door("door")  # the fast read of the angles is the whole readout's
        assert runner.signals.door_angles("door") == (door.angle_deg, door.handle_deg)
    assert seen[:2] == [("approach", True), ("raise_hand", True)]
    assert seen[-1] == ("press_handle", False)
    assert holds(condition_model().model_validate({"not": "latched"}), runner.signals)
    assert read(runner, "latched").measured.startswith("door released: handle pressed 2")
    handle = runner.signals.door("door").handle_deg
    assert handle >= 25.0  # the lever past its release angle


def test_the_door_angles_of_a_prop_that_is_no_door_are_refused_as_its_readout_is():
    runner = TaskRunner(load_task(TASKS / "load_carrying.yaml"), randomize=False)
    runner.reset(0)
    for _ in range(2):  # not remembered as read: refused every time
        with pytest.raises(TypeError, match="prop 'box' reads as a BoxState, not a DoorState"):
            runner.signals.door_angles("box")


def _grasp_then_let_go() -> str:
    """The box task up to its lift, then both palms open: the box goes back down."""
    task = yaml.safe_load((TASKS / "load_carrying.yaml").read_text())
    keep = ["approach", "lean", "pre_grasp", "squeeze", "lift"]
    task["stages"] = {name: task["stages"][name] for name in keep}
    task["stages"]["lift"]["next"] = "let_go"
    task["stages"]["let_go"] = {
        "type": "release",
        "duration": 1.0,
        "midway_init": True,
        "done": {"timeout": 1.5},
        "terminal": True,
    }
    task["success"] = {"all": [{"was_held": {"prop": "box"}}, {"not": {"held": {"prop": "box"}}}]}
    task["failure"] = "fallen"
    del task["randomize"], task["training"]
    return yaml.safe_dump(task, sort_keys=False)


@pytest.mark.slow
def test_was_held_remembers_a_hold_after_the_palms_let_go_and_forgets_it_on_reset():
    runner = runner_for(_grasp_then_let_go())
    result = runner.run_episode(0)
    assert result.success, result.terminated_reason  # held during the lift, not held at the end
    assert [o.stage for o in result.stages][-2:] == ["lift", "let_go"]
    remembered = read(runner, {"was_held": {"prop": "box"}})
    first = float(remembered.measured.split("first held ")[1].split(" s")[0])
    pre_grasp, _, lifted = (o.sim_time_s - runner.signals.episode_start for o in result.stages[-4:-1])
    assert remembered.holds and pre_grasp < first <= lifted  # the palms touch the box from `squeeze` on
    assert not read(runner, {"held": {"prop": "box"}}).holds
    # a harder bar the squeeze never reached is not remembered
    assert not read(runner, {"was_held": {"prop": "box", "min_force": 1000.0}}).holds

    runner.reset(1)  # a new episode forgets
    assert not read(runner, {"was_held": {"prop": "box"}}).holds

    records = runner.record_midway_states()  # mid-way starts: what the recorded episode had held
    assert set(records) == {"lean", "let_go"}
    runner.restore("lean", records["lean"], seed=2)
    assert not read(runner, {"was_held": {"prop": "box"}}).holds
    runner.restore("let_go", records["let_go"], seed=3)
    assert read(runner, {"was_held": {"prop": "box"}}).holds


FLOOR_BOX = """\
task: box_on_the_floor
scene:
  box: {type: box, position: [0.6, 0.0, 0.1], size: [0.2, 0.2, 0.2], mass: 8.0}   # 78 N on the floor
stages:
  stand: {type: posture, duration: 0.5, done: {timeout: 1.0}, terminal: true}
success: {not: fallen}
"""


@pytest.mark.slow
def test_dropped_reads_the_box_contacts_as_touching_does():
    """`dropped`'s one pass over the contacts answers what `touching` answers for the world and,
    when the world's does not hold, the robot: with the box on the floor, on the table and carried."""
    from locoman.env.signals import _touching_world_or_robot, robot_geoms, target_geoms, touching, world_geoms

    seen = set()

    def compare(run: TaskRunner) -> None:
        s = run.signals
        box = target_geoms(s, "box")
        for more_than in (1.0, 60.0):  # 60 N: the palms' sums cross it part-way through the contacts
            on_world = touching(s, box, world_geoms(s), more_than)
            on_robot = not on_world and touching(s, box, robot_geoms(s), more_than)
            assert _touching_world_or_robot(s, box, more_than) == (on_world, on_robot), (s.time, more_than)
            seen.add((more_than, on_world, on_robot))

    for runner in (runner_for(FLOOR_BOX), TaskRunner(load_task(TASKS / "load_carrying.yaml"), randomize=False)):
        runner.on_tick = compare
        result = runner.run_episode(0)
        assert result.success, result.terminated_reason
    for more_than in (1.0, 60.0):  # on the floor; on the table; in the palms
        assert {(more_than, True, False), (more_than, False, False), (more_than, False, True)} <= seen
