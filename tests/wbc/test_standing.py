"""Standing under the whole-body controller: the robot stays up, also when pushed sideways."""

from __future__ import annotations

import numpy as np
import pytest


def test_stands_10_s_with_a_lateral_push(loop):
    start = loop.sim.state()
    loop.sim.push([0.0, 100.0, 0.0], duration=0.2, start=3.0)  # 20 N·s sideways at the trunk
    tilts = []
    result = loop.run(10.0, on_tick=lambda lp: tilts.append(lp.sim.state().tilt))
    end = loop.sim.state()
    assert result.ok, result.reason
    assert end.base_position[2] > start.base_position[2] - 0.02  # trunk height kept
    assert max(tilts) < 0.15  # rad, never close to falling
    assert end.tilt < 0.03
    feet = loop.sim.state().foot_force
    assert feet["left"][2] > 150 and feet["right"][2] > 150  # back on both feet
    ctl = loop.controller  # the model's frames as the signals read them: the fast height is the position's
    assert np.any(ctl._drift[:2] != 0.0)  # after a push the model's world has drifted from the simulator's
    for frame in ("left_hand", "right_hand", "trunk"):
        assert ctl.frame_height(frame) == float(ctl.frame_position(frame)[2])


def test_com_shift_is_tracked_by_the_measured_com(loop):
    com0 = loop.sim.state().com
    target = com0 + np.array([0.0, 0.05, -0.03])
    loop.controller.set_com_target(target, duration=1.0)
    result = loop.run(1.0, until_idle=True)
    assert result.ok, result.reason
    assert np.linalg.norm(loop.sim.state().com - target) < 0.01


def test_a_hard_shove_is_reported_as_a_fall_naming_the_stage(loop):
    loop.controller.set_context(task="stand", stage="hold")
    loop.sim.push([0.0, 1500.0, 0.0], duration=0.2)
    result = loop.run(4.0)
    assert not result.ok
    assert "fall" in result.reason and "stand/hold" in result.reason


@pytest.mark.slow
def test_dynamics_solver_also_stands_and_shifts_its_com(make_loop):
    loop = make_loop("dynamics")
    com0 = loop.sim.state().com
    loop.controller.set_com_target(com0 + [0.0, 0.04, 0.0], duration=1.0)
    result = loop.run(2.0)
    assert result.ok, result.reason
    end = loop.sim.state()
    assert abs(end.com[1] - (com0[1] + 0.04)) < 0.01
    assert end.tilt < 0.03


def test_the_soles_carry_the_robots_weight_as_the_rotated_sensor_forces(loop):
    """The F/T readout (plain floats, every control tick) is -R f of each sole's site and sensor,
    and standing still the two reactions carry the robot's weight."""
    import mujoco

    loop.sim.push([40.0, 60.0, 0.0], duration=0.3, start=0.2)  # a lean: the soles' frames and loads differ
    loop.run(0.4)
    sim = loop.sim
    state = sim.state()
    for side, reaction in state.foot_force.items():
        site = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_SITE, sim.description.sensors[f"{side}_foot_ft"].site)
        R = sim.data.site_xmat[site].reshape(3, 3)
        np.testing.assert_allclose(reaction, -R @ sim.sensor(f"{side}_foot_ft_force"), rtol=0, atol=1e-9)
    assert state.foot_force_total == pytest.approx(list(sum(state.foot_force.values())), abs=1e-9)
    loop.run(3.0)  # still again
    total = sim.state().foot_force_total
    weight = float(sim.model.body_subtreemass[sim.trunk_id]) * 9.81
    assert total[2] == pytest.approx(weight, rel=0.05) and abs(total[0]) < 0.05 * weight
