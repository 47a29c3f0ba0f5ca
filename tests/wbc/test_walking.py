"""Walking and turning in physics from the measured state (walk pattern generator + DCM stabiliser)."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.mark.slow
def test_walks_at_least_2_m_forward(loop):
    start = loop.sim.state()
    loop.controller.walk(dx=0.2, steps=12)
    result = loop.run(0.5, until_idle=True)
    end = loop.sim.state()
    assert result.ok, result.reason
    assert end.base_position[0] - start.base_position[0] >= 2.0
    assert abs(end.base_position[1] - start.base_position[1]) < 0.15
    assert end.tilt < 0.05 and end.base_position[2] > 0.75


@pytest.mark.slow
def test_turns_in_place_at_least_90_degrees(loop):
    start = loop.sim.state()
    loop.controller.walk(dtheta=0.3, steps=8)
    result = loop.run(0.5, until_idle=True)
    end = loop.sim.state()
    assert result.ok, result.reason
    assert np.degrees(end.yaw - start.yaw) >= 90.0
    assert np.linalg.norm(end.base_position[:2] - start.base_position[:2]) < 0.15
    assert end.tilt < 0.05


def test_feet_do_not_slide_while_standing_in_double_support(loop):
    sim = loop.sim
    from locoman.robot.models import mujoco_frame_pose

    before = mujoco_frame_pose(sim.model, sim.data, "left_foot")[:3, 3].copy()
    loop.controller.shift_com([0.0, 0.05, 0.0], duration=1.0)
    loop.run(1.5)
    after = mujoco_frame_pose(sim.model, sim.data, "left_foot")[:3, 3]
    assert np.linalg.norm(after[:2] - before[:2]) < 0.003
    assert abs(after[2]) < 0.003  # on the floor, not sunk
