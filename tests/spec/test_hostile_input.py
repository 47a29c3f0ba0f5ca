"""Input a hostile or careless user writes: every case is one clean problem at FILE:LINE:COL, or
the value the user meant (issue 13)."""

from __future__ import annotations

import os

import pytest

from locoman.paths import PROJECT_ROOT
from locoman.spec.check import TaskFileError, check_bytes, check_file
from locoman.spec.source import MAX_FILE_BYTES, MAX_NODES, load_yaml
from locoman.spec.training import TrainingConfigError, TrainingSpec, apply_overrides
from tests.spec.conftest import MINIMAL, line_of, problems_of


def _only(text: str) -> tuple[int, int, str]:
    found = problems_of(text)
    assert len(found) == 1, found
    return found[0]


# --- numbers: YAML 1.2, not YAML 1.1's surprises ------------------------------------------------


def test_base60_number_is_an_error_with_a_hint_not_90():
    text = MINIMAL.replace("action_size: 3", "action_size: 1:30")
    line, column, message = _only(text)
    assert (line, column) == (line_of(text, "action_size"), 14)
    assert "base-60" in message and "write 90" in message and "'1:30'" in message


def test_leading_zero_number_is_an_error_with_a_hint_not_octal_8():
    text = MINIMAL.replace("action_size: 3", "action_size: 010")
    line, column, message = _only(text)
    assert (line, column) == (line_of(text, "action_size"), 14)
    assert "octal 8" in message and "write 10" in message and "'010'" in message


def test_exponents_without_a_dot_are_numbers():
    text = MINIMAL.replace("dx: 0.2", "dx: 2e-1").replace("scale: 0.05", "scale: 5E-2")
    spec = check_bytes(text.encode(), "t.yaml").spec
    assert spec is not None
    assert spec.stages["walk"].dx == 0.2 and spec.stages["reach"].action["position"].scale == 0.05


def test_a_large_exponent_is_a_number_and_reported_as_one():
    text = MINIMAL.replace("action_size: 3", "action_size: 1e308")
    _, _, message = _only(text)
    assert "should be a whole number" in message and "1e+308" in message and "(text)" not in message
    _, _, message = _only(MINIMAL.replace("dx: 0.2", "dx: 1e400"))
    assert "finite" in message


@pytest.mark.parametrize(
    "written, value",
    [
        ("2e-2", 0.02),
        ("1e308", 1e308),
        ("1.0e5", 1e5),
        ("-3E+2", -300.0),
        (".5", 0.5),
        ("1_000", 1000),
        ("0x1f", 31),
        ("0o17", 15),
        ("0", 0),
        ("'1:30'", "1:30"),
        ("'010'", "010"),
        ("0:30", "0:30"),
        ("0b101", "0b101"),
        ("=", "="),
    ],
)
def test_scalars_read_as_yaml_1_2_reads_them(written, value):
    data, problems = load_yaml(f"a: {written}\n".encode(), "t.yaml")
    assert problems == [] and data["a"] == value and type(data["a"]) is type(value)


def test_keys_stay_names_even_when_they_look_like_numbers():
    data, problems = load_yaml(b"010: a\n1:30: b\n2e-2: c\n", "t.yaml")
    assert problems == [] and list(data) == ["010", "1:30", "2e-2"]


def test_an_explicit_int_tag_does_not_bring_back_octal():
    _, problems = load_yaml(b"a: !!int 010\n", "t.yaml")
    assert len(problems) == 1 and "write 10" in problems[0].message


def test_a_value_rejected_by_both_forms_of_a_shorthand_is_reported_once():
    # `timeout: x` is tried as `{seconds: x}` and as a bare number: one problem, not two.
    text = MINIMAL.replace("    terminal: true\n", "    terminal: true\n    done: {timeout: x}\n")
    line, _, message = _only(text)
    assert line == line_of(text, "timeout") and "should be a number" in message and "'x' (text)" in message
    text = MINIMAL.replace("    terminal: true\n", "    terminal: true\n    done: {timeout: {seconds: x}}\n")
    _, _, message = _only(text)
    assert "timeout.seconds" in message


def test_a_value_that_fits_no_member_of_a_union_is_one_line():
    text = MINIMAL + "randomize:\n  scene.box.mass: {offset: [a, 1.0]}\n"
    _, _, message = _only(text)
    assert "should be a number or a list" in message and "'a' (text)" in message


def test_config_values_read_numbers_as_task_files_do():
    spec = apply_overrides(TrainingSpec(), ["policy_lr=2e-4", "replay.size=1_000", "steps=1e5"])
    assert spec.policy_lr == 2e-4 and spec.replay.size == 1000 and spec.steps == 100_000
    for override, hint in (("batch_size=1:30", "write 90"), ("seed=010", "write 10")):
        with pytest.raises(TrainingConfigError) as error:
            apply_overrides(TrainingSpec(), [override])
        assert hint in str(error.value) and override in str(error.value) and "\n" not in str(error.value)


def test_config_value_errors_are_worded_as_the_checker_words_them():
    for override, message in (
        ("steps=many", "steps: should be a whole number, got 'many' (text)"),
        (
            "replay.priority=fms",
            "replay.priority: should be 'uniform', 'td' or 'fsm', got 'fms' (text); did you mean 'fsm'?",
        ),
        ("batch_size=-3", "batch_size: should be at least 1, got -3"),
    ):
        with pytest.raises(TrainingConfigError) as error:
            apply_overrides(TrainingSpec(), [override])
        assert str(error.value) == message


def test_config_values_never_construct_objects():
    with pytest.raises(TrainingConfigError, match="not allowed"):
        apply_overrides(TrainingSpec(), ["seed=!!python/object/apply:os.system ['true']"])


# --- limits hold while reading and composing -----------------------------------------------------


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="needs /dev/zero")
def test_an_endless_file_is_refused_after_the_limit():
    result = check_file("/dev/zero")  # read to the end, this is a MemoryError
    (problem,) = result.problems
    assert "larger than" in problem.message and str(MAX_FILE_BYTES) in problem.message


def test_a_file_one_byte_over_the_limit_is_too_large(tmp_path):
    path = tmp_path / "big.yaml"
    path.write_bytes(b"#" * MAX_FILE_BYTES + b"\n")
    (problem,) = check_file(path).problems
    assert "larger than" in problem.message


def test_a_long_flat_list_stops_at_the_node_limit_not_the_end():
    items = MAX_NODES + 100_000
    data = ("x: [" + ",".join(["1"] * items) + "]\n").encode()
    (problem,) = check_bytes(data, "t.yaml").problems
    assert "more than" in problem.message and "nodes" in problem.message
    assert "alias" not in problem.message  # there are none
    # Composing stopped at the limit: the problem is at the item over it, not at the end of the file.
    assert problem.position.line == 1 and problem.position.column < 2 * MAX_NODES + 10 < len(data)


def test_alias_expansion_is_named_as_such():
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 10)}]" for i in range(1, 8)]
    (problem,) = check_bytes(("\n".join(lines) + "\n").encode(), "t.yaml").problems
    assert "aliases" in problem.message and "alias bomb" in problem.message


def test_deep_nesting_is_reported_where_it_passes_the_limit():
    data = b"x: " + b"[" * 100_000 + b"]" * 100_000 + b"\n"
    (problem,) = check_bytes(data, "t.yaml").problems
    assert "nesting deeper than" in problem.message
    assert problem.position.line == 1 and 200 < problem.position.column < 300


# --- what errors echo ----------------------------------------------------------------------------


def test_terminal_escapes_in_stage_names_are_shown_escaped():
    text = MINIMAL.replace("  walk:\n", '  "\\e[2Jwalk\\u202e":\n')
    result = check_bytes(text.encode(), "t.yaml")
    assert result.problems
    for problem in result.problems:
        shown = str(problem)
        assert shown.isprintable(), shown
    assert any("stages.\\x1b[2Jwalk\\u202e:" in str(p) for p in result.problems)


def test_control_characters_in_the_file_name_are_escaped():
    shown = str(TaskFileError(check_bytes(b"task: [\n", "evil\x1b[2J.yaml")))
    assert "\x1b" not in shown and "evil\\x1b[2J.yaml" in shown


def test_unknown_config_keys_are_shown_escaped():
    with pytest.raises(TrainingConfigError) as error:
        apply_overrides(TrainingSpec(), ["\x1b[2J=1"])
    assert "\x1b" not in str(error.value) and "\\x1b[2J" in str(error.value)


def test_a_nul_byte_is_one_line_at_its_line_and_column():
    (problem,) = check_bytes(b"task: t\nrobot: {name: bhr10}\nstages: x\x00y\n", "t.yaml").problems
    assert (problem.position.line, problem.position.column) == (3, 10)
    assert "\\x00" in problem.message and "U+0000" in problem.message
    assert "\n" not in str(problem)


def test_validate_escapes_the_file_name_in_its_summary_lines(tmp_path):
    from click.testing import CliRunner

    from locoman.cli import main

    valid = tmp_path / "ok\x1b[2J.yaml"
    valid.write_text((PROJECT_ROOT / "tasks" / "examples" / "stand.yaml").read_text())
    invalid = tmp_path / "bad\x1b[2J.yaml"
    invalid.write_text("task: [\n")
    for path, word in ((valid, ": ok:"), (invalid, ": invalid:")):
        result = CliRunner().invoke(main, ["validate", str(path)])
        assert "\x1b" not in result.output and "\\x1b[2J.yaml" + word in result.output
