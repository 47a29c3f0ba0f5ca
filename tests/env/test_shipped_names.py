"""Shipped tasks, robots and policies: found in the package when installed from a wheel, at the
repository's top level in a clone, and named without their paths on the command line."""

from __future__ import annotations

import json
import shutil

import pytest
from click.testing import CliRunner

import locoman.paths as paths
from locoman.cli import main
from locoman.paths import PROJECT_ROOT, resolve_policy, resolve_task, shipped_dir, shipped_policies, shipped_tasks


def test_a_clone_reads_the_top_level_folders():
    for kind in ("robots", "tasks", "policies"):
        assert shipped_dir(kind) == PROJECT_ROOT / kind
    with pytest.raises(ValueError, match="no shipped folder 'meshes'"):
        shipped_dir("meshes")


def test_an_installed_wheel_reads_its_own_copies(tmp_path, monkeypatch):
    inside = tmp_path / "shipped"
    shutil.copytree(PROJECT_ROOT / "tasks" / "examples", inside / "tasks" / "demos")
    (inside / "robots").mkdir()
    monkeypatch.setattr(paths, "SHIPPED_IN_PACKAGE", inside)
    assert shipped_dir("tasks") == inside / "tasks"
    assert shipped_dir("robots") == inside / "robots"
    assert shipped_dir("policies") == PROJECT_ROOT / "policies"  # a folder the wheel lacks: the clone's
    assert set(shipped_tasks()) == {f"demos/{p.stem}" for p in (PROJECT_ROOT / "tasks" / "examples").glob("*.yaml")}


def test_names_stand_for_shipped_files_only_when_no_such_path_exists(tmp_path, monkeypatch):
    tasks = PROJECT_ROOT / "tasks"
    assert resolve_task("door_opening") == tasks / "door_opening.yaml"
    assert resolve_task("examples/reach.yaml") == tasks / "examples" / "reach.yaml"
    assert resolve_task("no_such_task") == paths.Path("no_such_task")  # for the caller's "no such file"
    assert resolve_policy("load_carrying") == PROJECT_ROOT / "policies" / "load_carrying"
    assert set(shipped_policies()) == {"door_opening", "load_carrying"}
    monkeypatch.chdir(tmp_path)
    (tmp_path / "door_opening").write_text("a user's own file wins over the shipped name\n")
    assert resolve_task("door_opening") == paths.Path("door_opening")


def test_tasks_lists_the_shipped_tasks_and_their_policies():
    done = CliRunner().invoke(main, ["tasks", "--json"])
    assert done.exit_code == 0, done.output
    rows = {row["name"]: row for row in json.loads(done.output)["tasks"]}
    assert set(rows) == set(shipped_tasks())
    assert rows["door_opening"]["policy"] == str(PROJECT_ROOT / "policies" / "door_opening")
    assert rows["door_opening"]["description"].startswith("Reach and turn the lever handle")
    assert rows["examples/stand"]["policy"] is None
    assert rows["examples/stand"]["description"].startswith("Stand for 10 s")  # its first comment
    text = CliRunner().invoke(main, ["tasks"]).output
    assert "load_carrying" in text and "[trained policy: --policy load_carrying]" in text


def test_validate_and_graph_take_shipped_names(tmp_path):
    done = CliRunner().invoke(main, ["validate", "door_opening", "examples/reach"])
    assert done.exit_code == 0, done.output
    assert f"{PROJECT_ROOT / 'tasks' / 'door_opening.yaml'}: ok: task 'door_opening'" in done.output
    drawn = CliRunner().invoke(main, ["graph", "load_carrying", "-o", str(tmp_path / "box.svg")])
    assert drawn.exit_code == 0, drawn.output
    missing = CliRunner().invoke(main, ["validate", "door_openin"])
    assert missing.exit_code == 2
    assert "no such file or shipped task: door_openin (see `locoman tasks`)" in missing.output


def test_run_takes_a_shipped_task_name():
    done = CliRunner().invoke(main, ["run", "examples/reach", "--episodes", "1", "--json"])
    assert done.exit_code == 0, done.output
    assert json.loads(done.output)["success_rate"] == 1.0


def test_eval_takes_shipped_task_and_policy_names():
    done = CliRunner().invoke(main, ["eval", "examples/approach_table", "approach_table", "--episodes", "1", "--json"])
    assert done.exit_code == 2  # no shipped policy of that name: the run argument is not found
    done = CliRunner().invoke(main, ["eval", "load_carrying", "load_carrying", "--episodes", "1", "--json"])
    assert done.exit_code == 0, done.output
    assert len(json.loads(done.output)["returns"]) == 1
