"""Every class of error a task author can make, at the right line, with a useful message."""

from __future__ import annotations

import pytest

from tests.spec.conftest import MINIMAL, line_of, problems_of


def only(text: str) -> tuple[int, int, str]:
    found = problems_of(text)
    assert len(found) == 1, found
    return found[0]


def test_minimal_task_is_valid():
    assert problems_of(MINIMAL) == []


def test_unknown_key_with_did_you_mean():
    text = MINIMAL.replace("    dx: 0.2\n", "    dx: 0.2\n    termnal: true\n")
    line, column, message = problems_of(text)[0]
    assert line == line_of(text, "termnal")
    assert column == 5
    assert "unknown key 'termnal'" in message and "did you mean 'terminal'?" in message


def test_unknown_top_level_key():
    text = MINIMAL + "sucess: fallen\n"
    line, _, message = only(text)
    assert line == line_of(text, "sucess")
    assert "did you mean 'success'?" in message


def test_duplicate_key_is_an_error():
    text = MINIMAL.replace("    dx: 0.2\n", "    dx: 0.2\n    dx: 0.3\n")
    line, _, message = only(text)
    assert line == line_of(text, "dx: 0.3")
    assert "duplicate key 'dx'" in message and "line" in message


def test_wrong_type_names_what_was_expected_and_got():
    text = MINIMAL.replace("dx: 0.2", 'dx: "0.2"')
    line, _column, message = only(text)
    assert line == line_of(text, 'dx: "0.2"')
    assert "should be a number" in message and "'0.2' (text)" in message


@pytest.mark.parametrize("value", [".nan", ".inf", "-.inf"])
def test_non_finite_numbers_are_rejected(value):
    text = MINIMAL.replace("dx: 0.2", f"dx: {value}")
    line, _, message = only(text)
    assert line == line_of(text, f"dx: {value}")
    assert "finite" in message


def test_out_of_range_value_says_the_range():
    text = MINIMAL.replace("scene:\n  box: {type: box}", "scene:\n  box: {type: box, mass: -1}")
    line, _, message = only(text)
    assert line == line_of(text, "mass: -1")
    assert "greater than 0" in message


def test_unknown_stage_type_suggests_the_registered_one():
    text = MINIMAL.replace("type: walk", "type: wlak")
    line, _, message = only(text)
    assert line == line_of(text, "type: wlak")
    assert "unknown type 'wlak'" in message and "did you mean 'walk'?" in message


def test_a_list_as_the_type_of_a_stage_built_on_a_template_is_reported_not_a_crash():
    # found by tests/spec/test_fuzz.py: the template check collected the users' types in a set
    text = """task: t
robot: {name: bhr10}
templates:
  step: {dx: 0.1}
stages:
  a: {base: step, type: [], terminal: true}
"""
    found = problems_of(text)
    assert any(line == line_of(text, "type: []") and "unknown type" in message for line, _, message in found), found


def test_missing_required_target():
    text = MINIMAL.replace("    position: [0.3, -0.2, 1.0]\n", "")
    line, _, message = only(text)
    assert line == line_of(text, "type: reach")
    assert "missing required key 'position'" in message


def test_reference_to_missing_stage():
    text = MINIMAL.replace(
        "    action: {position: {dims: [0, 1, 2], scale: 0.05}}\n",
        "    action: {position: {dims: [0, 1, 2], scale: 0.05}}\n    next: wlk\n",
    )
    found = problems_of(text)
    assert (
        line_of(text, "next: wlk"),
        11,
        "stage 'reach': next stage 'wlk' does not exist; did you mean 'walk'?",
    ) in found


def test_reference_to_missing_prop_and_part():
    text = MINIMAL.replace(
        "success: {lifted: {prop: box}}",
        "success: {all: [{lifted: {prop: bx}}, {door_angle: {prop: door.handel, min_deg: 5}}]}",
    )
    messages = [m for _, _, m in problems_of(text)]
    assert any("unknown prop 'bx'; did you mean 'box'?" in m for m in messages)
    assert any("no part 'handel'; did you mean 'handle'?" in m for m in messages)


def test_reference_to_missing_robot_frame_and_joint():
    text = MINIMAL.replace("effector: right_hand", "effector: right_hnd")
    line, _, message = only(text)
    assert line == line_of(text, "right_hnd")
    assert "no frame 'right_hnd'" in message and "did you mean 'right_hand'?" in message
    text = MINIMAL.replace(
        "  walk:\n    type: walk\n    dx: 0.2\n", "  walk:\n    type: posture\n    joints_deg: {left_elbw: -30}\n"
    )
    line, _, message = only(text)
    assert "no joint 'left_elbw'" in message and "did you mean 'left_elbow'?" in message


def test_unknown_robot():
    text = "robot: {name: bhr01}\n" + MINIMAL
    line, _, message = only(text)
    assert line == 1 and "unknown robot 'bhr01'" in message and "bhr10" in message


def test_action_index_outside_the_action_vector():
    text = MINIMAL.replace("dims: [0, 1, 2]", "dims: [0, 1, 3]")
    line, _, message = only(text)
    assert line == line_of(text, "dims: [0, 1, 3]")
    assert "action index 3 is outside the action vector (action_size: 3" in message


def test_action_on_unknown_target_component():
    text = MINIMAL.replace("action: {position:", "action: {positon:")
    _, _, message = only(text)
    assert "no target component 'positon'" in message and "did you mean 'position'?" in message


def test_action_dims_count_must_match_the_component():
    text = MINIMAL.replace("dims: [0, 1, 2]", "dims: [0, 1]")
    _, _, message = only(text)
    assert "'position' has 3 component(s) but 'dims' lists 2" in message


def test_dead_end_that_is_not_terminal():
    text = MINIMAL.replace(
        "    action: {position: {dims: [0, 1, 2], scale: 0.05}}\n",
        "    action: {position: {dims: [0, 1, 2], scale: 0.05}}\n    next: [{to: stuck, when: fallen}, {to: walk}]\n",
    ).replace("success:", "  stuck:\n    type: walk\nsuccess:")
    line, _, message = only(text)
    assert line == line_of(text, "stuck:")
    assert "stage 'stuck' has no way out and is not terminal" in message


def test_no_terminal_stage_is_one_error_naming_the_dead_end():
    text = MINIMAL.replace("    terminal: true\n", "")
    assert problems_of(text) == [
        (6, 1, "no stage is terminal ('terminal: true'): the FSM never ends; 'walk' has no way out: mark it terminal?")
    ]


def test_unreachable_stage():
    text = MINIMAL.replace("success:", "  lonely:\n    type: walk\n    next: walk\nsuccess:")
    line, _, message = only(text)
    assert line == line_of(text, "lonely:")
    assert "stage 'lonely' can never be reached" in message


def test_no_terminal_stage_reachable():
    text = MINIMAL.replace("    terminal: true\n", "    next: reach\n")
    messages = [m for _, _, m in problems_of(text)]
    assert any("no stage is terminal" in m for m in messages)


def test_loop_without_exit_is_reported():
    text = MINIMAL.replace(
        "    action: {position: {dims: [0, 1, 2], scale: 0.05}}\n",
        "    action: {position: {dims: [0, 1, 2], scale: 0.05}}\n    next: [{to: walk, when: fallen}, {to: loop}]\n",
    ).replace("success:", "  loop:\n    type: walk\n    next: reach\nsuccess:")
    assert problems_of(text) == []  # reach -> walk (terminal) is possible: the loop has an exit
    text = text.replace("{to: walk, when: fallen}, ", "")
    messages = [m for _, _, m in problems_of(text)]
    assert any("can never be reached" in m and "'walk'" in m for m in messages)


def test_transition_list_needs_an_otherwise_branch():
    text = MINIMAL.replace(
        "    action: {position: {dims: [0, 1, 2], scale: 0.05}}\n",
        "    action: {position: {dims: [0, 1, 2], scale: 0.05}}\n    next: [{to: walk, when: {timeout: 1}}]\n",
    )
    _, _, message = only(text)
    assert "no way out" in message and "without 'when'" in message


def test_predicate_in_the_wrong_place():
    text = MINIMAL.replace("success: {lifted: {prop: box}}", "success: {timeout: 3}")
    line, _, message = only(text)
    assert line == line_of(text, "success:")
    assert "predicate 'timeout' cannot be used in 'success'" in message


def test_condition_with_two_keys():
    text = MINIMAL.replace("success: {lifted: {prop: box}}", "success: {lifted: {prop: box}, fallen: {}}")
    _, _, message = only(text)
    assert "exactly one key" in message


def test_randomize_checks_paths_and_ranges():
    text = MINIMAL + "randomize:\n  scene.box.mas: {offset: [-1, 1]}\n  scene.box.mass: {offset: [-5, 1]}\n"
    found = problems_of(text)
    messages = [m for _, _, m in found]
    assert any("no parameter 'mas'" in m and "did you mean 'mass'?" in m for m in messages)
    assert any("low end gives an invalid task" in m and "greater than 0" in m for m in messages)
    assert {line for line, _, _ in found} == {line_of(text, "mas:"), line_of(text, "mass:")}


def test_base_inheritance_merges_and_reports_missing_base():
    text = MINIMAL.replace("success:", "templates:\n  far: {type: walk, dx: 1.0}\nsuccess:").replace(
        "  walk:\n    type: walk\n    dx: 0.2\n", "  walk:\n    base: far\n"
    )
    assert problems_of(text) == []
    broken = text.replace("base: far", "base: fra")
    _, _, message = only(broken)
    assert "unknown base 'fra'" in message and "did you mean 'far'?" in message


def test_base_cycle_is_reported():
    text = MINIMAL.replace("success:", "templates:\n  a: {base: b}\n  b: {base: a}\nsuccess:").replace(
        "  walk:\n    type: walk\n", "  walk:\n    base: a\n    type: walk\n"
    )
    messages = [m for _, _, m in problems_of(text)]
    assert any("inheritance cycle" in m for m in messages)


def test_all_problems_are_reported_not_just_the_first():
    text = MINIMAL.replace("dx: 0.2", "dx: .nan\n    bogus: 1").replace("type: reach", "type: rech")
    assert len(problems_of(text)) == 3


@pytest.mark.parametrize(
    "text, needle",
    [
        ("", "empty"),
        ("- a\n- b\n", "not a list"),
        ("task: [unclosed\n", "YAML syntax error"),
        ("a: 1\n---\nb: 2\n", "more than one YAML document"),
        ("x: !!python/object/apply:os.system ['echo pwned']\n", "not allowed"),
        ("x: !custom 3\n", "not allowed"),
        ("a: &a [*a]\n", "recursive alias"),
        ("<<: {a: 1}\n", "merge keys"),
        ("a: b: c\n", "YAML syntax error"),
    ],
)
def test_hostile_or_broken_yaml_is_a_problem_not_a_crash(text, needle):
    found = problems_of(text)
    assert found and needle in found[0][2], found


def test_alias_bomb_is_bounded():
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    for i in range(1, 10):
        previous = f"*a{i - 1}"
        lines.append(f"a{i}: &a{i} [{', '.join([previous] * 10)}]")
    found = problems_of("\n".join(lines) + "\n")
    assert found and "alias bomb" in found[0][2]


def test_non_utf8_bytes_point_at_the_byte():
    from locoman.spec.check import check_bytes

    result = check_bytes(b"task: ok\nname: caf\xe9\n", "t.yaml")
    (problem,) = result.problems
    assert (problem.position.line, problem.position.column) == (2, 10)
    assert "not UTF-8" in problem.message


def test_yaml_booleans_as_keys_stay_names():
    text = MINIMAL.replace("scene:\n  box: {type: box}", "scene:\n  box: {type: box, on: table}")
    _, _, message = only(text)
    assert "unknown key 'on'" in message  # not "Keys should be strings, got true"


@pytest.mark.parametrize(
    "old, new, needle, expected",
    [
        (
            "    dx: 0.2\n",
            "    dx: 0.2\n    frame: wrld\n",
            "frame: wrld",
            "stages.walk.frame: should be 'robot' or 'world', got 'wrld' (text); did you mean 'world'?",
        ),
        ("action_size: 3", "action_size: 3.5", "action_size", "action_size: should be a whole number, got 3.5"),
        (
            "action_size: 3",
            "action_size: three",
            "action_size",
            "action_size: should be a whole number, got 'three' (text)",
        ),
        (
            "terminal: true",
            "terminal: maybe",
            "terminal",
            "stages.walk.terminal: should be true or false, got 'maybe' (text)",
        ),
        (
            "    dx: 0.2\n",
            "    dx: 0.2\n    reward: {time: {weight: big}}\n",
            "reward",
            "stages.walk.reward.time.weight: should be a number, got 'big' (text)",
        ),
        (
            "dims: [0, 1, 2]",
            "dims: [-1, 1, 2]",
            "dims",
            "stages.reach.action.position.dims[0]: should be at least 0, got -1",
        ),
        (
            "dims: [0, 1, 2]",
            "dims: a",
            "dims",
            "stages.reach.action.position.dims: should be a whole number or a list (`- item` lines or `[a, b]`), "
            "got 'a' (text)",
        ),
        (
            "success: {lifted: {prop: box}}",
            "success: {lifted: {prop: box}}\nrobot: {start: {posture: upright}}",
            "posture",
            "robot.start.posture: should be 'default' or a mapping (`key: value` lines or `{key: value}`), "
            "got 'upright' (text)",
        ),
        (
            "success: {lifted: {prop: box}}",
            "success: {lifted: {prop: box}}\ndisturbances: {at: 1.0}",
            "disturbances",
            "disturbances: should be a list (`- item` lines or `[a, b]`), got a mapping",
        ),
        (
            "success: {lifted: {prop: box}}",
            "success: {force: {effector: left_foot, axis: w}}",
            "axis",
            "success.force.axis: should be 'x', 'y', 'z' or 'norm', got 'w' (text)",
        ),
        (
            "success: {lifted: {prop: box}}",
            "success: {lifted: {prop: box}}\nrobot: {start: {positon: [0, 0]}}",
            "positon",
            "unknown key 'positon' in robot.start; did you mean 'position'?",
        ),
        (
            "    dx: 0.2\n",
            "    dx: 0.2\n    reward: {tme: {weight: 1}}\n",
            "tme",
            "unknown key 'tme' in stages.walk.reward; did you mean 'time'?",
        ),
    ],
)
def test_rarer_value_errors_are_worded_for_authors(old, new, needle, expected):
    text = MINIMAL.replace(old, new)
    line, _, message = only(text)
    assert line == line_of(text, needle)
    assert message == expected


def test_training_sigma_per_index_and_focus_are_checked_against_the_task():
    assert problems_of(MINIMAL + "training: {sigma: [0.3, 0.3, 0.6]}\n") == []
    ((line, _, message),) = problems_of(MINIMAL + "training: {sigma: [0.3, 0.6]}\n")
    assert line == 17 and message.startswith("'sigma' lists 2 values for an action of 3 (action_size)")
    focus = (
        "randomize:\n  scene.box.mass: {offset: [-2, 2]}\ntraining:\n  focus:\n    probability: 0.3\n    randomize:\n"
    )
    assert problems_of(MINIMAL + focus + "      scene.box.mass: {offset: [-2, -1]}\n") == []
    ((line, _, message),) = problems_of(MINIMAL + focus + "      scene.box.mass: {offset: [-3, -1]}\n")
    assert line == 23 and "focus range [-3, -1] is not inside the task's [-2, 2]" in message
    ((_, _, message),) = problems_of(MINIMAL + "training: {focus: {probability: 0.3}}\n")
    assert "needs focus.randomize" in message
    cases = (
        "randomize:\n  scene.box.mass: {offset: [-2, 2]}\ntraining:\n  focus:\n    cases:\n"
        "      - {probability: 0.3, randomize: {scene.box.mass: {offset: [-2, -1]}}}\n"
        "      - {probability: 0.3, randomize: {scene.box.mass: {offset: [1, 3]}}}\n"
    )
    ((line, _, message),) = problems_of(MINIMAL + cases)  # the second case's range, on its own line
    assert line == 23 and "focus range [1, 3] is not inside the task's [-2, 2]" in message
    ((_, _, message),) = problems_of(MINIMAL + cases.replace("0.3", "0.6").replace("[1, 3]", "[1, 2]"))
    assert "the focus probabilities sum to 1.2" in message


def test_a_focus_on_a_task_without_its_randomisation_or_its_prop_is_a_problem_not_a_crash():
    focus = "training:\n  focus:\n    probability: 0.3\n    randomize:\n      scene.box.mass: {offset: [-2, -1]}\n"
    # both cases crashed the checker once (found by tests/spec/test_fuzz.py on the box task's focus.cases)
    messages = [message for _, _, message in problems_of(MINIMAL + "randomize: null\n" + focus)]
    assert messages == [
        "randomize: should be a mapping (`key: value` lines or `{key: value}`), got null",
        "'scene.box.mass' is not randomised by the task (randomize: lists none)",
    ]
    crate = (MINIMAL + "randomize:\n  scene.box.mass: {offset: [-2, 2]}\n" + focus).replace("scene.box", "scene.crate")
    assert problems_of(crate) == [(18, 3, "randomize 'scene.crate.mass': no parameter 'crate' in scene")]


def test_no_message_is_pydantic_wording():
    broken = [
        MINIMAL.replace("action_size: 3", "action_size: 2.5"),
        MINIMAL.replace("position: [0.3, -0.2, 1.0]", "position: [0.3, -0.2]"),
        MINIMAL.replace("terminal: true", "terminal: 3"),
        MINIMAL.replace("task: mini", "task: 3"),
        MINIMAL + "episode: {max_stages: 0}\n",
        MINIMAL + "training: {replay: {priority: fms}}\n",
        MINIMAL + "training: {sigma: [0.3, -1, 0.3]}\n",
        MINIMAL + "training: {sigma: []}\n",
        MINIMAL + "training: {focus: {probability: 2}}\n",
        MINIMAL + "training: {focus: {cases: [{probability: 2}]}}\n",
        MINIMAL + "training: {focus: {cases: 3}}\n",
        MINIMAL + "randomize:\n  scene.box.mass: {offset: [-4, 1]}\n",
    ]
    for text in broken:
        for _, _, message in problems_of(text):
            for phrase in ("Input should", "String should", "List should", "after validation", "a valid "):
                assert phrase not in message, message


@pytest.mark.parametrize(
    "text, line, expected",
    [
        ("task: {a: 1\nb: 2\n", 2, "found ':' inside a '{' (opened at line 1) that is not closed"),
        ("task: [1, 2\nb: 2\n", 2, "found ':' inside a '[' (opened at line 1) that is not closed"),
        ("task: x\nstages\n  a: 1\n", 2, "a key without ':' (write `key: value`"),
        ("a: *nope\n", 1, "the alias '*nope' names no anchor ('&nope') above it"),
        ("a: @x\n", 1, "'@' cannot start a value: put the value in quotes"),
        ('a: "abc\\q"\n', 1, "unknown escape \\q in double-quoted text"),
        ("a:\n  b: 1\n  - c\n", 3, "found '-' where the indented block above ends: the indentation is off"),
    ],
)
def test_yaml_syntax_errors_are_worded_for_authors(text, line, expected):
    ((found_line, _, message),) = problems_of(text)
    assert found_line == line and message.startswith("YAML syntax error: ") and expected in message
    for token in ("<block", "<flow", "simple key", "token", "scalar"):
        assert token not in message, message


def test_training_aux_stages_and_a_separate_estimator_are_checked_against_the_task():
    estimate = "training: {aux_weight: 1.0, aux_stages: [reach, walk], network: {estimator: separate}}\n"
    assert problems_of(MINIMAL + estimate) == []
    ((line, _, message),) = problems_of(MINIMAL + "training: {aux_weight: 1.0, aux_stages: [reach, wlk]}\n")
    assert line == 17 and message == "aux_stages: no stage 'wlk'; did you mean 'walk'? (stages: reach, walk)"
    problems = problems_of(MINIMAL + "observation: {stage_onehot: false, depth: null}\n" + estimate)
    assert [message for _, _, message in problems] == [
        "aux_stages needs observation.stage_onehot: true (the policy reads the stage from its one-hot)",
        "network.estimator 'separate' is a depth encoder of its own: the task's observation has no depth",
    ]
    ((_, _, message),) = problems_of(MINIMAL + "training: {aux_stages: [reach]}\n")
    assert "aux_stages needs aux_weight > 0" in message


def test_training_residual_alpha_stages_are_checked_against_the_task():
    staged = "training: {residual_alpha: 10.0, residual_alpha_stages: {reach: 20.0}}\n"
    assert problems_of(MINIMAL + staged) == []
    ((line, _, message),) = problems_of(MINIMAL + staged.replace("{reach:", "{rech:"))
    assert line == 17 and message == (
        "residual_alpha_stages: no stage 'rech'; did you mean 'reach'? (stages: reach, walk)"
    )
    ((_, _, message),) = problems_of(MINIMAL + "observation: {stage_onehot: false}\n" + staged)
    assert message.startswith("residual_alpha_stages needs observation.stage_onehot: true")
    ((_, _, message),) = problems_of(MINIMAL + "training: {residual_alpha_stages: {reach: 20.0}}\n")
    assert "residual_alpha_stages needs residual_alpha" in message
