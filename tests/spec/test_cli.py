"""The task-file commands as a user runs them."""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ET

from click.testing import CliRunner

from locoman.cli import main
from locoman.paths import PROJECT_ROOT
from tests.spec.conftest import MINIMAL, SHIPPED

DOOR = PROJECT_ROOT / "tasks" / "door_opening.yaml"
BOX = PROJECT_ROOT / "tasks" / "load_carrying.yaml"


def run(*args: str):
    return CliRunner().invoke(main, list(args))


def test_validate_shipped_tasks_exit_0_with_a_summary_line_each():
    result = run("validate", str(DOOR), str(BOX))
    assert result.exit_code == 0, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 2
    assert "door_opening" in lines[0] and "stages" in lines[0] and "action size 4" in lines[0]


def test_validate_invalid_file_exit_1_with_file_line_col(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(MINIMAL.replace("dx: 0.2", "dx: 0.2\n    bogus: 1"))
    result = run("validate", str(DOOR), str(bad))
    assert result.exit_code == 1
    assert f"{bad}:15:5: error: unknown key 'bogus'" in result.output
    assert "door_opening.yaml: ok" in result.output


def test_validate_usage_errors_exit_2(tmp_path):
    assert run("validate").exit_code == 2
    assert run("validate", str(tmp_path / "missing.yaml")).exit_code == 2


def test_validate_json(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("task: [\n")
    result = run("validate", "--json", str(BOX), str(bad))
    assert result.exit_code == 1
    report = json.loads(result.output)
    assert report["valid"] is False
    box, broken = report["files"]
    assert box["valid"] and box["stages"] == 12 and box["action_size"] == 5 and box["proprio_size"] == 47
    assert broken["problems"][0]["line"] == 2 and "syntax" in broken["problems"][0]["message"]


def test_schema_validates_the_shipped_tasks(tmp_path):
    import jsonschema
    import yaml

    out = tmp_path / "schema.json"
    assert run("schema", "-o", str(out)).exit_code == 0
    schema = json.loads(out.read_text())
    for task in (DOOR, BOX):
        jsonschema.validate(yaml.safe_load(task.read_text()), schema)
    with_typo = yaml.safe_load(BOX.read_text())
    with_typo["stages"]["lift"]["offest"] = [0, 0, 1]
    try:
        jsonschema.validate(with_typo, schema)
    except jsonschema.ValidationError:
        pass
    else:
        raise AssertionError("the schema accepted an unknown key")


def test_graph_writes_every_format(tmp_path):
    for extension in ("svg", "html", "mmd", "dot"):
        out = tmp_path / f"door.{extension}"
        result = run("graph", str(DOOR), "-o", str(out))
        assert result.exit_code == 0, result.output
        text = out.read_text()
        assert "push_left_1" in text and "walk_through" in text
    ET.fromstring((tmp_path / "door.svg").read_text())
    assert run("graph", str(DOOR), "-o", str(tmp_path / "door.png")).exit_code == 2


def test_graph_of_an_invalid_task_draws_nothing(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(MINIMAL.replace("type: walk", "type: wlak"))
    out = tmp_path / "bad.svg"
    result = CliRunner().invoke(main, ["graph", str(bad), "-o", str(out)])
    assert result.exit_code == 1 and not out.exists()


def test_new_writes_a_valid_commented_task(tmp_path):
    result = run("new", "pick_box", "--dir", str(tmp_path))
    assert result.exit_code == 0, result.output
    path = tmp_path / "pick_box.yaml"
    assert "#" in path.read_text()
    assert run("validate", str(path)).exit_code == 0
    assert run("new", "pick_box", "--dir", str(tmp_path)).exit_code == 2  # no silent overwrite
    assert run("new", "9lives", "--dir", str(tmp_path)).exit_code == 2


def test_task_commands_do_not_import_torch_mujoco_or_placo():
    code = (
        "import sys\n"
        "from click.testing import CliRunner\n"
        "from locoman.cli import main\n"
        f"r = CliRunner().invoke(main, ['validate', {str(DOOR)!r}])\n"
        "assert r.exit_code == 0, r.output\n"
        f"r = CliRunner().invoke(main, ['graph', {str(DOOR)!r}, '-o', '/dev/null.svg'])\n"
        "CliRunner().invoke(main, ['schema'])\n"
        "heavy = sorted(m for m in ('torch', 'mujoco', 'placo', 'gymnasium', 'matplotlib') if m in sys.modules)\n"
        "print(','.join(heavy))\n"
    )
    output = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert output.stdout.strip() == "", f"imported: {output.stdout}"


def test_python_dash_m_locoman():
    output = subprocess.run([sys.executable, "-m", "locoman", "validate", str(DOOR)], capture_output=True, text=True)
    assert output.returncode == 0 and "ok" in output.stdout


def test_validate_a_folder_checks_every_task_file_below_it(tmp_path):
    result = run("validate", str(PROJECT_ROOT / "tasks"))
    assert result.exit_code == 0, result.output
    assert result.output.count(": ok:") == len(SHIPPED) == 8  # the two paper tasks and the six examples
    assert run("validate", str(tmp_path)).exit_code == 2  # nothing to check
