"""The generated reference stays in sync with the registries; the docs' examples are valid."""

from __future__ import annotations

import re

from locoman.paths import PROJECT_ROOT
from locoman.spec.reference import render_reference

DOCS = PROJECT_ROOT / "docs"


def test_reference_is_up_to_date():
    committed = (DOCS / "task-language-reference.md").read_text()
    assert committed == render_reference(), (
        "docs/task-language-reference.md is stale: run "
        "`python -m locoman.spec.reference > docs/task-language-reference.md`"
    )


def test_every_registered_name_is_documented():
    from locoman.spec.conditions import predicates
    from locoman.spec.stages import stage_types

    text = (DOCS / "task-language-reference.md").read_text()
    for name in stage_types.names() + predicates.names():
        assert f"`{name}`" in text


def test_tutorial_typo_message_is_what_validate_prints(tmp_path):
    from click.testing import CliRunner

    from locoman.cli import main

    CliRunner().invoke(main, ["new", "reach_box", "--dir", str(tmp_path)])
    path = tmp_path / "reach_box.yaml"
    path.write_text(path.read_text().replace("    effector: right_hand", "    efector: right_hand", 1))
    result = CliRunner().invoke(main, ["validate", str(path)])
    tutorial = (DOCS / "tutorial.md").read_text()
    expected = re.search(r"reach_box\.yaml:(\d+):(\d+): error: (.*)", tutorial)
    assert f"{path}:{expected.group(1)}:{expected.group(2)}: error: {expected.group(3)}" in result.output


def test_manipulation_tutorial_shows_what_validate_prints_for_the_shipped_example(tmp_path):
    from click.testing import CliRunner

    from locoman.cli import main

    tutorial = (DOCS / "tutorial-manipulation.md").read_text()
    shipped = PROJECT_ROOT / "tasks" / "examples" / "box_to_shelf.yaml"
    path = tmp_path / "box_to_shelf.yaml"
    path.write_text(shipped.read_text())
    result = CliRunner().invoke(main, ["validate", str(path)])
    assert result.exit_code == 0
    final = result.output.strip().replace(str(path), "box_to_shelf.yaml")
    assert final in tutorial  # the file the tutorial ends with is the one shipped
    path.write_text(shipped.read_text().replace("on: shelf}", "on: shlef}"))
    result = CliRunner().invoke(main, ["validate", str(path)])
    assert result.exit_code == 1
    message = re.search(r"error: (.*)", result.output).group(1)
    assert message == "unknown prop 'shlef'; did you mean 'shelf'?" and f"error: {message}" in tutorial
