"""Issue 12, section 1: what `validate` accepts runs; each defect found by authors, at its line."""

from __future__ import annotations

import pytest

from tests.spec.conftest import MINIMAL, line_of, problems_of


def only(text: str) -> tuple[int, int, str]:
    found = problems_of(text)
    assert len(found) == 1, found
    return found[0]


def with_success(condition: str) -> str:
    return MINIMAL.replace("success: {lifted: {prop: box}}", f"success: {condition}")


def test_rests_on_an_unknown_prop_is_reported_at_its_line():
    text = MINIMAL.replace("box: {type: box}", "box: {type: box, rests_on: tabel}")
    line, _, message = only(text)
    assert line == line_of(text, "rests_on: tabel")
    assert message == "unknown prop 'tabel' (scene props: box, door)"


def test_rests_on_needs_a_prop_with_a_top():
    text = MINIMAL.replace("box: {type: box}", "box: {type: box, rests_on: door}")
    assert "prop 'door' is a door; rests_on needs a table, a shelf or a box" in only(text)[2]


def test_rests_on_cycle_is_reported():
    text = MINIMAL.replace("box: {type: box}", "box: {type: box, rests_on: box}")
    assert "'rests_on' cycle: box -> box" in only(text)[2]


def test_contact_with_a_misspelt_prop_is_reported():
    text = with_success("{contact: {effector: left_hand, prop: bx}}")
    line, _, message = only(text)
    assert line == line_of(text, "prop: bx")
    assert message == "unknown prop 'bx'; did you mean 'box'?"


@pytest.mark.parametrize(
    ("condition", "message"),
    [
        ("{door_angle: {prop: box}}", "prop 'box' is a box; door_angle needs a door (scene: door)"),
        ("{handle_angle: {prop: box, min_deg: 5}}", "prop 'box' is a box; handle_angle needs a door (scene: door)"),
        ("{lifted: {prop: door}}", "prop 'door' is a door; lifted needs a box (scene: box)"),
        ("{dropped: {prop: door}}", "prop 'door' is a door; dropped needs a box (scene: box)"),
        ("{past: {prop: box}}", "prop 'box' is a box; past needs a door (scene: door)"),
        ("{door_angle: {prop: door.handle}}", "door_angle needs a whole door, not its part 'door.handle'"),
        ("{displaced: {prop: door, min: 0.1}}", "prop 'door' is a door; displaced needs a box (scene: box)"),
        ("{latched: box}", "prop 'box' is a box; latched needs a door (scene: door)"),
        ("{rests_on: {prop: door, on: box}}", "prop 'door' is a door; rests_on needs a box (scene: box)"),
        (
            "{rests_on: {prop: box, on: door}}",
            "prop 'door' is a door; rests_on needs a table, a shelf or a box (scene: box)",
        ),
    ],
)
def test_a_predicate_that_reads_one_prop_kind_refuses_another(condition, message):
    text = with_success(condition)
    line, _, found = only(text)
    assert line == line_of(text, "success:")
    assert message in found


def test_prop_kind_of_a_reward_term():
    text = MINIMAL.replace("    terminal: true\n", "    terminal: true\n    reward: {door_opening: {prop: box}}\n")
    line, _, message = only(text)
    assert line == line_of(text, "door_opening")
    assert "prop 'box' is a box; door_opening needs a door" in message


def test_force_on_a_hand_is_refused():
    text = with_success("{force: {effector: right_hand, min: 10}}")
    line, _, message = only(text)
    assert line == line_of(text, "force:")
    assert message == "frame 'right_hand' is a hand; force needs a foot (left_foot, right_foot)"


def test_push_with_a_foot_is_refused():
    text = MINIMAL.replace(
        "  walk:\n", "  push:\n    type: push\n    effector: left_foot\n    position: [0.5, 0, 1]\n  walk:\n"
    )
    line, _, message = only(text)
    assert line == line_of(text, "effector: left_foot")
    assert "frame 'left_foot' is a foot; push needs a hand" in message


def test_grip_names_hands_and_a_prop():
    foot = MINIMAL.replace(
        "    terminal: true\n", "    terminal: true\n    reward: {grip: {prop: box, hands: [left_hand, left_foot]}}\n"
    )
    line, _, message = only(foot)
    assert line == line_of(foot, "grip:")
    assert message == "frame 'left_foot' is a foot; grip needs a hand (left_hand, right_hand, left_palm, right_palm)"
    typo = MINIMAL.replace("    terminal: true\n", "    terminal: true\n    reward: {grip: {prop: bx}}\n")
    assert only(typo)[2] == "unknown prop 'bx'; did you mean 'box'?"


def test_progress_target_is_checked():
    text = MINIMAL.replace("    terminal: true\n", "    terminal: true\n    reward: {progress: {target: dor}}\n")
    line, _, message = only(text)
    assert line == line_of(text, "target: dor")
    assert message == "unknown prop 'dor'; did you mean 'door'?"


def test_a_template_value_every_stage_overrides_is_still_checked():
    text = MINIMAL.replace(
        "stages:\n", "templates:\n  r: {type: reach, effector: right_hand, position: [abc, -0.2, 1.05]}\nstages:\n"
    ).replace("    type: reach\n    effector: right_hand\n", "    base: r\n")
    line, _, message = only(text)
    assert line == line_of(text, "[abc")
    assert message == "templates.r.position[0]: should be a number, got 'abc' (text)"


def test_a_template_without_type_is_checked_as_its_users_type():
    text = MINIMAL.replace("stages:\n", "templates:\n  r: {effector: right_hand, duration: -1}\nstages:\n").replace(
        "    type: reach\n    effector: right_hand\n", "    base: r\n    type: reach\n"
    )
    messages = [m for _, _, m in problems_of(text)]
    assert any("duration: should be greater than 0, got -1" in m for m in messages), messages


def test_misspelt_key_in_a_transition_says_did_you_mean():
    text = MINIMAL.replace(
        "    action: {position: {dims: [0, 1, 2], scale: 0.05}}\n",
        "    action: {position: {dims: [0, 1, 2], scale: 0.05}}\n    next:\n      - {to: walk, whne: fallen}\n"
        "      - {to: walk}\n",
    )
    line, _, message = only(text)
    assert line == line_of(text, "whne")
    assert message == "unknown key 'whne' in stages.reach.next[0]; did you mean 'when'?"


def test_a_typo_in_next_is_one_error():
    text = MINIMAL.replace(
        "    action: {position: {dims: [0, 1, 2], scale: 0.05}}\n",
        "    action: {position: {dims: [0, 1, 2], scale: 0.05}}\n    next: wlak\n",
    )
    line, _, message = only(text)
    assert line == line_of(text, "next: wlak")
    assert message == "stage 'reach': next stage 'wlak' does not exist; did you mean 'walk'?"


def test_too_short_a_list_in_plain_words():
    text = MINIMAL.replace("[0.3, -0.2, 1.0]", "[0.3, -0.2]")
    assert only(text)[2] == "stages.reach.position: needs at least 3 values, got 2"


@pytest.mark.parametrize(
    ("text", "wording"),
    [
        ("task: a\nstages:\n    a: 1\n  b: 2\n", "the indentation is off"),
        ("task: a\nstages:\n  - a\n  b: 1\n", "found a key where the indented block above ends"),
        ("task: a\nstages: {a: {type: walk}\n", "a '{' is never closed with '}' (opened at line 2)"),
        ("task: a\n\tb: 1\n", "a tab cannot indent YAML"),
        ("a: b: c\n", "a ':' where no key can start"),
    ],
)
def test_yaml_syntax_errors_in_plain_words(text, wording):
    (found,) = problems_of(text)
    assert wording in found[2]
    assert "<block" not in found[2] and "<stream" not in found[2]


SHELF_SCENE = MINIMAL.replace(
    "  box: {type: box}\n",
    "  box: {type: box, rests_on: shelf}\n  shelf: {type: shelf, height: 1.1}\n  wall: {type: wall}\n",
)


def test_the_manipulation_predicates_and_props_validate():
    condition = """
  all:
    - {rests_on: {prop: box, on: shelf}}
    - {displaced: {prop: box, axis: xy, max: 0.05}}
    - {distance: {prop: box, to: shelf.top, max: 0.1}}
    - {was_held: {prop: box, min_force: 10}}
    - not: latched
    - {contact: {effector: right_hand, prop: wall}}"""
    assert problems_of(SHELF_SCENE.replace(" {lifted: {prop: box}}", condition)) == []


@pytest.mark.parametrize(
    ("condition", "needle", "message"),
    [
        ("{rests_on: {prop: box, on: wall}}", "on: wall", "prop 'wall' is a wall; rests_on needs a table, a shelf"),
        ("{rests_on: {prop: box, on: shelve}}", "on: shelve", "unknown prop 'shelve'; did you mean 'shelf'?"),
        ("{rests_on: {prop: box, on: box}}", "on: box", "a prop cannot rest on itself ('box')"),
        ("{rests_on: {prop: box}}", "{rests_on: {prop: box}}", "missing required key 'on'"),
        ("{distance: {prop: box, to: bx}}", "to: bx", "unknown prop 'bx'; did you mean 'box'?"),
        ("{distance: {prop: box, to: box}}", "to: box", "'to' names the same prop as 'prop' ('box')"),
        ("{distance: {prop: box, to: shelf.back}}", "to: shelf", "shelf 'shelf' has no part 'back' (parts: top)"),
        ("{displaced: {prop: box}}", "displaced", "give 'min', 'max' or both"),
        ("{displaced: {prop: box, axis: w, min: 0.1}}", "axis: w", "'xyz', 'xy', 'x', 'y' or 'z'"),
        ("{was_held: {prop: shelff}}", "prop: shelff", "unknown prop 'shelff'; did you mean 'shelf'?"),
        ("{latched: {prop: wall}}", "prop: wall", "prop 'wall' is a wall; latched needs a door (scene: door)"),
    ],
)
def test_the_manipulation_predicates_refuse_wrong_props_at_their_line(condition, needle, message):
    text = SHELF_SCENE.replace("success: {lifted: {prop: box}}", f"success:\n  {condition}")
    line, _, found = only(text)
    assert line == line_of(text, needle) and message in found, found


@pytest.mark.parametrize(
    ("prop", "needle", "message"),
    [
        ("{type: shelf, lip_height: -0.01}", "lip_height", "lip_height"),
        ("{type: shelf, height: 0.02}", "wall2:", "thickness (0.03) must be below height (0.02)"),
        ("{type: shelf, size: [0.3, 0]}", "size", "greater than 0"),
        ("{type: wall, hight: 2.0}", "hight", "did you mean 'height'?"),
    ],
)
def test_shelf_and_wall_parameters_are_checked_at_their_line(prop, needle, message):
    text = SHELF_SCENE.replace("  wall: {type: wall}\n", f"  wall2: {prop}\n  wall: {{type: wall}}\n")
    line, _, found = only(text)
    assert line == line_of(text, needle) and message in found, found


def test_shelf_and_wall_parameters_can_be_randomised():
    text = SHELF_SCENE.replace(
        "action_size: 3\n",
        "action_size: 3\nrandomize:\n  scene.shelf.height: {offset: [-0.1, 0.1]}\n"
        "  scene.wall.position: {offset: [[-0.2, 0.0], [0.2, 0.0]]}\n",
    )
    assert problems_of(text) == []
    wrong = text.replace("scene.shelf.height: {offset: [-0.1, 0.1]}", "scene.shelf.height: {offset: [-1.1, 0.1]}")
    assert any("shelf" in message for _, _, message in problems_of(wrong))
