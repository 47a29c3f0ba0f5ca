"""Walking and turning in physics from the measured state (walk pattern generator + DCM stabiliser)."""

from __future__ import annotations

import numpy as np
import pytest

from locoman.robot.models import mujoco_frame_pose


class StanceWatch:
    """Records how far each loaded sole slides and how deep it sinks during its stance."""

    def __init__(self):
        self.anchor = {"left": None, "right": None}
        self.slip, self.sink = 0.0, 0.0

    def __call__(self, loop):
        state = loop.sim.state()
        for side in ("left", "right"):
            p = mujoco_frame_pose(loop.sim.model, loop.sim.data, f"{side}_foot")[:3, 3]
            if state.foot_force[side][2] > 200.0:  # N: this foot carries weight
                if self.anchor[side] is None:
                    self.anchor[side] = p.copy()
                self.slip = max(self.slip, float(np.linalg.norm(p[:2] - self.anchor[side][:2])))
                self.sink = max(self.sink, float(-p[2]))
            else:
                self.anchor[side] = None


@pytest.mark.slow
def test_walks_at_least_2_m_forward_without_sliding_feet(loop):
    start = loop.sim.state()
    loop.controller.walk(dx=0.2, steps=11)  # the stance moves 11 x 0.2 = 2.2 m
    watch = StanceWatch()
    result = loop.run(0.5, until_idle=True, on_tick=watch)
    end = loop.sim.state()
    assert result.ok, result.reason
    assert end.base_position[0] - start.base_position[0] >= 2.0
    assert abs(end.base_position[0] - start.base_position[0] - 2.2) < 0.15  # measured: ~5 % overshoot
    assert abs(end.base_position[1] - start.base_position[1]) < 0.15
    assert end.tilt < 0.05 and end.base_position[2] > 0.75
    assert watch.slip < 0.01  # m, a loaded sole stays put
    assert watch.sink < 0.005  # m, MuJoCo's soft contact penetration
    # the controller's references are in the simulator's world, however far the soles drifted
    assert np.linalg.norm(loop.controller.com_reference()[:2] - end.com[:2]) < 0.02
    for side in ("left", "right"):
        assert np.linalg.norm(loop.controller.frame_pose(f"{side}_foot")[:2, 3] - end.foot_pose[side][:2, 3]) < 0.01


@pytest.mark.slow
def test_walk_then_turn_in_sequence(loop):
    """Two walk stages back to back: the second plans from the first one's end."""
    loop.controller.walk(dx=0.2, steps=10)
    assert loop.run(0.3, until_idle=True).ok
    mid = loop.sim.state()
    loop.controller.walk(dtheta=0.3, steps=4)
    result = loop.run(0.3, until_idle=True)
    assert result.ok, result.reason
    assert np.degrees((loop.sim.state().yaw - mid.yaw) % (2 * np.pi)) > 60.0


@pytest.mark.slow
def test_side_steps_and_walks_an_arc(loop):
    start = loop.sim.state()
    loop.controller.walk(dy=-0.08, steps=4)
    assert loop.run(0.3, until_idle=True).ok
    side = loop.sim.state()
    assert -0.40 < side.base_position[1] - start.base_position[1] < -0.25
    loop.controller.walk(dx=0.15, dtheta=0.15, steps=4)
    result = loop.run(0.3, until_idle=True)
    assert result.ok, result.reason
    assert np.degrees((loop.sim.state().yaw - side.yaw) % (2 * np.pi)) > 25.0


@pytest.mark.slow
def test_turns_in_place_at_least_90_degrees(loop):
    start = loop.sim.state()
    loop.controller.walk(dtheta=0.3, steps=6)  # 6 x 0.3 rad = 103 deg
    result = loop.run(0.5, until_idle=True)
    end = loop.sim.state()
    assert result.ok, result.reason
    assert 90.0 <= np.degrees((end.yaw - start.yaw) % (2 * np.pi)) < 115.0
    assert np.linalg.norm(end.base_position[:2] - start.base_position[:2]) < 0.15
    assert end.tilt < 0.05


def test_feet_do_not_slide_while_standing_in_double_support(loop):
    sim = loop.sim
    before = mujoco_frame_pose(sim.model, sim.data, "left_foot")[:3, 3].copy()
    loop.controller.shift_com([0.0, 0.05, 0.0], duration=1.0)
    loop.run(1.5)
    after = mujoco_frame_pose(sim.model, sim.data, "left_foot")[:3, 3]
    assert np.linalg.norm(after[:2] - before[:2]) < 0.003
    assert abs(after[2]) < 0.003  # on the floor, not sunk


@pytest.mark.slow
@pytest.mark.parametrize("push_time", [1.0, 1.4, 1.8])  # different phases of the gait
def test_walking_survives_a_150_N_lateral_push(make_loop, push_time):
    loop = make_loop()
    loop.controller.walk(dx=0.15, steps=8)
    loop.sim.push([0.0, 150.0, 0.0], duration=0.1, start=push_time)
    result = loop.run(0.5, until_idle=True)
    assert result.ok, result.reason
    end = loop.sim.state()
    assert end.tilt < 0.05 and end.base_position[0] > 1.0
