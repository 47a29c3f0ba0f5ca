"""PlaCo and MuJoCo load the same robot and agree; joints map by name; the CLI reports it."""

from __future__ import annotations

import json

import mujoco
import numpy as np
from click.testing import CliRunner

from locoman.cli import main
from locoman.robot.description import load_robot_description
from locoman.robot.models import (
    JointMap,
    build_mjspec,
    load_placo,
    models_agree,
    mujoco_frame_pose,
    quat_wxyz_to_xyzw,
    quat_xyzw_to_wxyz,
)


def test_models_agree_on_mass_com_and_frames():
    agreement = models_agree("bhr10", samples=10, seed=3)
    assert agreement.ok, agreement
    assert agreement.frame_error < 1e-6 and agreement.com_error < 1e-6 and agreement.mass_error < 1e-6


def test_robot_is_62_kg_with_plausible_segments():
    model = build_mjspec("bhr10").compile()
    assert abs(model.body_subtreemass[0] - 62.0) < 1e-9
    mass = {
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b): model.body_subtreemass[b] for b in range(model.nbody)
    }
    assert 12 < mass["left_hip_yaw_link"] < 15  # a leg: ~21 % of body mass, as in humans
    assert 3.5 < mass["left_shoulder_pitch_link"] < 5.5  # an arm: ~6 %
    assert (model.body_inertia[1:] > 0).all()


def test_joint_mapping_is_by_name():
    desc = load_robot_description("bhr10")
    robot = load_placo(desc)
    model = build_mjspec(desc).compile()
    data = mujoco.MjData(model)
    jmap = JointMap.build(desc, model, robot)
    for name in ("left_elbow", "right_knee", "left_wrist_roll"):
        i = desc.joint_names.index(name)
        assert model.joint(int(np.where(model.jnt_qposadr == jmap.mj_qpos[i])[0][0])).name == name
        robot.set_joint(name, 0.3)
        assert robot.state.q[jmap.placo_q[i]] == 0.3
        robot.set_joint(name, 0.0)
    # bend one elbow in each engine by name: only that hand moves, identically
    data.qpos[0:7] = [0, 0, 0, 1, 0, 0, 0]  # base at the origin (MuJoCo w, x, y, z)
    data.qpos[jmap.mj_qpos[desc.joint_names.index("left_elbow")]] = -1.0
    mujoco.mj_kinematics(model, data)
    q = robot.state.q.copy()
    q[0:7] = [0, 0, 0, 0, 0, 0, 1]
    q[7:] = 0
    robot.state.q = q
    robot.set_joint("left_elbow", -1.0)
    robot.update_kinematics()
    for frame in ("left_hand", "right_hand"):
        assert np.allclose(mujoco_frame_pose(model, data, frame), robot.get_T_world_frame(frame), atol=1e-9)


def test_quaternion_orders_convert_both_ways():
    wxyz = np.array([0.9, 0.1, -0.3, 0.2])
    assert np.allclose(quat_xyzw_to_wxyz(quat_wxyz_to_xyzw(wxyz)), wxyz)
    assert np.allclose(quat_wxyz_to_xyzw(wxyz), [0.1, -0.3, 0.2, 0.9])


def test_mujoco_model_has_servos_sensors_and_camera():
    model = build_mjspec("bhr10").compile()
    assert model.nu == 52  # a position and a velocity servo per joint
    names = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SENSOR, i) for i in range(model.nsensor)}
    assert {"left_foot_ft_force", "right_foot_ft_torque", "imu_gyro", "imu_acc"} <= names
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "head") >= 0
    assert model.opt.timestep == 0.001


def test_cli_robot_info_json():
    result = CliRunner().invoke(main, ["robot", "info", "bhr10", "--json"])
    assert result.exit_code == 0, result.output
    info = json.loads(result.output)
    assert info["dof"] == 26 and info["models_agree"] is True
    assert abs(info["mass"] - 62.0) < 1e-6 and abs(info["height"] - 1.6) < 0.01
    assert len(info["chains"]["left_arm"]) == 7 and "left_foot_ft" in info["sensors"]


def test_cli_missing_robot_is_one_line_without_traceback():
    result = CliRunner().invoke(main, ["robot", "info", "no_such_robot"])
    assert result.exit_code in (1, 2)
    assert "not found" in result.output and "Traceback" not in result.output
