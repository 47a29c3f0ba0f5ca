"""robot.yaml: loading, cross-checks against the model file, clear errors, no heavy imports."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from locoman.paths import PROJECT_ROOT
from locoman.robot.description import RobotDescriptionError, load_robot_description

BHR10 = PROJECT_ROOT / "robots" / "bhr10"


def test_bhr10_has_26_joints_in_four_chains():
    d = load_robot_description("bhr10")
    assert d.name == "bhr10" and d.dof == 26
    assert set(d.chains) >= {"left_leg", "right_leg", "left_arm", "right_arm"}
    assert [len(d.chains[c]) for c in ("left_leg", "right_leg", "left_arm", "right_arm")] == [6, 6, 7, 7]
    assert sorted(joint for chain in d.chains.values() for joint in chain) == sorted(d.joint_names)
    assert {"trunk", "left_foot", "right_foot", "left_hand", "right_hand", "head_camera"} <= set(d.frame_names)
    assert (d.hands.left, d.hands.right, d.feet.left, d.feet.right) == (
        "left_hand",
        "right_hand",
        "left_foot",
        "right_foot",
    )
    assert d.joint("left_knee").kp == 3000 and d.joint("left_knee").lower == 0.0
    assert d.camera.intrinsics["cx"] == d.camera.width / 2


def _copy_with(tmp_path: Path, edit) -> Path:
    target = tmp_path / "bhr10"
    shutil.copytree(BHR10, target)
    data = yaml.safe_load((target / "robot.yaml").read_text())
    edit(data)
    (target / "robot.yaml").write_text(yaml.safe_dump(data))
    return target


def test_unknown_key_is_an_error_naming_the_file(tmp_path):
    folder = _copy_with(tmp_path, lambda d: d.update(colour="red"))
    with pytest.raises(RobotDescriptionError, match=r"robot\.yaml.*colour"):
        load_robot_description(folder)


def test_chain_with_unknown_joint_is_an_error(tmp_path):
    folder = _copy_with(tmp_path, lambda d: d["chains"]["left_leg"].append("left_toe"))
    with pytest.raises(RobotDescriptionError, match="left_toe"):
        load_robot_description(folder)


def test_frame_missing_from_the_model_is_an_error(tmp_path):
    folder = _copy_with(tmp_path, lambda d: d["frames"].update(tail="a tail"))
    with pytest.raises(RobotDescriptionError, match="'tail' is neither a body nor a site"):
        load_robot_description(folder)


def test_missing_robot_is_an_error():
    with pytest.raises(RobotDescriptionError, match="not found"):
        load_robot_description("no_such_robot")


def test_robots_are_found_on_the_search_path(tmp_path, monkeypatch):
    folder = _copy_with(tmp_path, lambda d: d.update(name="bhr10_copy"))
    folder.rename(tmp_path / "bhr10_copy")
    monkeypatch.setenv("LOCOMAN_ROBOT_PATH", str(tmp_path))
    assert load_robot_description("bhr10_copy").name == "bhr10_copy"


def test_description_imports_no_physics_engine():
    code = "import sys, locoman.robot.description as d; d.load_robot_description('bhr10'); print(sorted(m for m in ('mujoco', 'placo', 'torch') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
