"""Each hand reaches a target within 2 cm (measured in physics) while the robot balances."""

from __future__ import annotations

import numpy as np
import pytest

from locoman.robot.models import mujoco_frame_pose


@pytest.mark.parametrize("side, target", [("left", [0.35, 0.25, 1.00]), ("right", [0.38, -0.20, 0.90])])
def test_hand_reaches_target_while_balancing(loop, side, target):
    loop.controller.set_hand_target(side, target, duration=1.5, orientation=False)
    result = loop.run(0.5, until_idle=True)
    assert result.ok, result.reason
    sim = loop.sim
    hand = mujoco_frame_pose(sim.model, sim.data, f"{side}_hand")[:3, 3]
    assert np.linalg.norm(hand - target) < 0.02
    state = sim.state()
    assert state.tilt < 0.05 and state.base_position[2] > 0.75
    other = "right" if side == "left" else "left"
    assert loop.controller.hand_target(other) is None


def test_hand_pose_with_orientation(loop):
    # palm turned to face forward (door pushing): rotate the hand -90 deg about z
    from locoman.wbc.controller import pose, rpy_matrix

    goal = pose([0.40, -0.22, 1.05], rpy_matrix(0.0, -1.2, 0.0))
    loop.controller.set_hand_target("right", goal, duration=1.5)
    result = loop.run(0.5, until_idle=True)
    assert result.ok, result.reason
    T = mujoco_frame_pose(loop.sim.model, loop.sim.data, "right_hand")
    assert np.linalg.norm(T[:3, 3] - goal[:3, 3]) < 0.02
    angle = np.arccos(np.clip((np.trace(T[:3, :3].T @ goal[:3, :3]) - 1) / 2, -1, 1))
    assert angle < 0.1


def test_a_released_hand_returns_to_the_posture_without_swinging(loop):
    """Let go of a raised hand: the arm goes back to where it hung, at walking-pace hand speeds.

    Sent as a step, the posture target swung the arm back at the joints' speed limit (6.3 m/s at the
    hand); next to a door such swings hit the leaf and the frame and toppled the robot.
    """
    sim, ctl = loop.sim, loop.controller
    hanging = mujoco_frame_pose(sim.model, sim.data, "left_hand")[:3, 3].copy()
    ctl.set_hand_target("left", [0.40, 0.25, 1.00], duration=1.5, orientation=False)
    assert loop.run(0.5, until_idle=True).ok
    last, peak = mujoco_frame_pose(sim.model, sim.data, "left_hand")[:3, 3].copy(), 0.0

    def hand_speed(_loop) -> None:
        nonlocal last, peak
        now = mujoco_frame_pose(sim.model, sim.data, "left_hand")[:3, 3].copy()
        peak, last = max(peak, float(np.linalg.norm(now - last)) / ctl.dt), now

    ctl.release_hand("left")
    result = loop.run(1.5, on_tick=hand_speed)
    assert result.ok, result.reason
    assert peak < 1.5  # m/s
    assert np.linalg.norm(last - hanging) < 0.05
    assert sim.state().tilt < 0.05


def test_the_frames_the_controller_reads_follow_the_model_every_tick(loop):
    """The controller reads each frame once per kinematics update: the hand moving in the reach
    and the model reset to a new pose both show in its reads at once, never a tick late."""
    ctl = loop.controller
    ctl.set_hand_target("left", [0.35, 0.25, 1.00], duration=0.5, orientation=False)
    heights, stale = [], []

    def compare(_loop) -> None:
        ctl.frame_height("left_hand")  # a read, so the next one may come from the cache
        for frame in ("left_hand", "right_hand", "trunk"):
            fresh = np.array(ctl.robot.get_T_world_frame(frame))
            fresh[:3, 3] += ctl._drift
            if not np.array_equal(ctl.frame_pose(frame), fresh):
                stale.append((frame, ctl.time))
        heights.append(ctl.frame_height("left_hand"))

    assert loop.run(0.6, on_tick=compare).ok
    assert not stale
    assert max(heights) - min(heights) > 0.05  # the hand did move while it was read
    before = ctl.frame_position("left_hand")
    state = loop.sim.state()
    state.base_position[0] += 0.3  # the measured robot 30 cm further on: the model follows it
    ctl.reset(state)
    assert ctl.frame_position("left_hand")[0] == pytest.approx(before[0] + 0.3, abs=0.02)
