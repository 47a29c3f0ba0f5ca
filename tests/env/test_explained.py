"""Issue 12, section 2: failures explain themselves; `locoman run --trace`; what validate accepts runs."""

from __future__ import annotations

import json
from types import SimpleNamespace

import pytest
from click.testing import CliRunner

import locoman.env.signals as signals_module
from locoman.cli import main
from locoman.env.episode import TaskRunner
from locoman.env.signals import DoneBy, DropWatch
from locoman.paths import PROJECT_ROOT
from locoman.spec.check import check_text, load_task
from locoman.spec.conditions import Dropped

EXAMPLES = PROJECT_ROOT / "tasks" / "examples"

APPROACH = """\
task: approach
scene:
  table: {type: table, position: [0.8, 0.0], size: [0.4, 1.0], height: 0.7}
stages:
  approach:
    type: walk
    dx: 0.2
    done: {any: [{converged: 0.02}, {timeout: 5.0}]}
    terminal: true
    reward:
      progress: {target: table, weight: 1.0}
      time: {weight: 0.0}
success:
  all:
    - {distance: {prop: table, min: 2.0}}
    - not: fallen
    - {moved: {min: 0.1}}
failure: fallen
"""


def _runner(tmp_path, text: str, **options) -> TaskRunner:
    path = tmp_path / "task.yaml"
    path.write_text(text)
    return TaskRunner(load_task(path), randomize=False, **options)


def test_unmet_success_names_the_false_conditions_with_their_values_and_progress_reads_its_target(tmp_path):
    result = _runner(tmp_path, APPROACH).run_episode(0)
    assert not result.success and not result.fell
    reason = result.terminated_reason
    # the false leaf, with what it measured; the true ones are not listed
    assert reason.startswith("success condition not met: distance(prop=table, min=2) is false (trunk 0.")
    assert "m from table)" in reason
    assert "fallen" not in reason and "moved" not in reason
    (stage,) = result.stages
    assert stage.done_by is DoneBy.CONDITION and stage.done_by == "condition"
    # walking 0.2 m towards the table brings the trunk about 0.2 m nearer to it
    assert stage.terms["progress"] == pytest.approx(-0.2, abs=0.06)


def test_a_failure_says_what_it_measured(tmp_path):
    text = (EXAMPLES / "stand.yaml").read_text().replace("force: [0.0, 80.0, 0.0]", "force: [0.0, 2000.0, 0.0]")
    result = _runner(tmp_path, text).run_episode(0)
    assert result.fell
    assert result.terminated_reason.startswith("fell in stage 'stand': trunk ")
    assert "m high, tilted" in result.terminated_reason


def _watch(monkeypatch, rises, palms, touched=True, floor=False):
    """Run `dropped` over a sequence of box rises and commanded palm heights (no physics)."""
    state = {"rise": rises[0], "palms": palms[0]}
    monkeypatch.setattr(signals_module, "_commanded_palms_height", lambda s: state["palms"])
    monkeypatch.setattr(signals_module, "target_geoms", lambda s, ref: {1})
    monkeypatch.setattr(  # (on the world, on the robot): the robot's is not asked once the world's holds
        signals_module,
        "_touching_world_or_robot",
        lambda s, geoms, more_than: (floor, not floor and touched),
    )
    fake = SimpleNamespace(
        drops={}, box=lambda name: SimpleNamespace(rise=state["rise"]), box_rise=lambda name: state["rise"]
    )
    fired = []
    for rise, palm in zip(rises, palms):
        state.update(rise=rise, palms=palm)
        fired.append(signals_module.predicate_functions["dropped"](Dropped(prop="box"), fake))
    watch: DropWatch = fake.drops["box"]
    return fired, watch


def test_a_deliberate_lowering_is_no_drop(monkeypatch):
    # lifted 20 cm, then lowered 20 cm with the palms commanded down as far
    rises = [0.0, 0.1, 0.2, 0.1, 0.0]
    palms = [0.8, 0.9, 1.0, 0.9, 0.8]
    fired, watch = _watch(monkeypatch, rises, palms)
    assert not any(fired) and watch.reason is None and watch.lowered == pytest.approx(0.2)


def test_a_box_slipping_out_of_still_palms_is_a_drop_and_says_how_far(monkeypatch):
    rises = [0.0, 0.2, 0.1, 0.03]
    fired, watch = _watch(monkeypatch, rises, [1.0] * 4)
    assert fired == [False, False, False, True]
    assert watch.reason == "box 0.17 m below its highest point (max_drop 0.15 m)"


def test_a_box_on_the_floor_is_a_drop_and_says_so(monkeypatch):
    fired, watch = _watch(monkeypatch, [0.0, 0.1, 0.05], [1.0] * 3, touched=False, floor=True)
    assert fired == [False, False, True] and watch.reason == "box on the floor"


def test_a_box_never_lifted_is_never_dropped(monkeypatch):
    fired, _ = _watch(monkeypatch, [0.0, 0.02, -0.5], [1.0] * 3, floor=True)
    assert not any(fired)


def test_run_trace_text_and_json():
    reach = str(EXAMPLES / "reach.yaml")
    text = CliRunner().invoke(main, ["run", reach, "--no-randomize", "--trace", "--jobs", "1"])
    assert text.exit_code == 0, text.output
    assert "left: condition -> right" in text.output and "right: condition" in text.output
    assert "done     effector_at(effector=left_hand" in text.output and "m away)" in text.output
    assert "contact  left_sole - world:" in text.output
    result = CliRunner().invoke(main, ["run", reach, "--no-randomize", "--trace", "--json", "--jobs", "1"])
    assert result.exit_code == 0, result.output
    (episode,) = json.loads(result.output)["episodes_detail"]
    left, right = episode["trace"]
    assert [left["stage"], right["stage"]] == ["left", "right"]
    assert left["start_s"] == 0.0 and left["end_s"] == pytest.approx(right["start_s"]) and right["end_s"] > 1.0
    assert left["done_by"] == "condition" and left["next_stage"] == "right" and right["next_stage"] is None
    assert left["action"] == [0.0] and left["targets"]["position"] == [0.35, 0.25, 1.05]
    first = left["done"][0]
    assert first["holds"] is True and first["predicate"].startswith("effector_at") and "m away" in first["measured"]
    soles = {c["a"] for c in left["contacts"] if c["b"] == "world"}
    assert {"left_sole", "right_sole"} <= soles  # standing on both feet
    assert all(c["force_n"] > 0 for c in left["contacts"])


def test_trace_holds_prop_poses(tmp_path):
    runner = _runner(tmp_path, APPROACH, trace=True)
    (stage,) = runner.run_episode(0).stages
    assert stage.trace is not None
    table = stage.trace.to_dict()["props"]["table"]
    assert table["height"] == pytest.approx(0.7) and table["top_center"][:2] == pytest.approx([0.8, 0.0])
    readings = stage.trace.done
    assert [r.predicate for r in readings] == ["converged", "timeout"]


def test_validated_typos_never_reach_the_run():
    # each of these ran (and crashed or misbehaved) before issue 12; now validate refuses them
    for bad in ("rests_on: tabel", "door_angle: {prop: box}"):
        text = APPROACH.replace("table: {type: table,", "box: {type: box, rests_on: tabel}\n  table: {type: table,")
        if "door_angle" in bad:
            text = APPROACH.replace("- not: fallen", "- {door_angle: {prop: table}}")
        assert not check_text(text).ok


def test_one_definition_of_falling_the_tasks_tilt_is_not_capped_by_the_controller(tmp_path):
    import re

    text = (EXAMPLES / "stand.yaml").read_text().replace("force: [0.0, 80.0, 0.0]", "force: [0.0, 2000.0, 0.0]")
    text = text.replace("failure: fallen", "failure: {fallen: {max_tilt_deg: 60}}")
    result = _runner(tmp_path, text).run_episode(0)
    assert result.fell and result.stages[-1].done_by is DoneBy.FAILURE  # not a controller fault
    height, tilt = re.search(r"trunk ([\d.]+) m high, tilted (\d+)°", result.terminated_reason).groups()
    assert float(tilt) >= 59.5 or float(height) < 0.45  # the task's thresholds, not 0.7 rad / 0.5 m
