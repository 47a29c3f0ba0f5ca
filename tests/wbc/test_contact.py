"""A palm pushed into a rigid wall stops there: bounded force, the robot stays up."""

from __future__ import annotations

import mujoco
import numpy as np

from locoman.robot.models import build_mjspec
from locoman.sim.simulation import Simulation
from locoman.wbc.controller import WholeBodyController, pose, rpy_matrix
from locoman.wbc.loop import ControlLoop

WALL_X = 0.45  # front face of a fixed wall in front of the robot


def test_palm_pressed_into_a_wall_stops_with_bounded_force():
    spec = build_mjspec("bhr10")
    wall = spec.worldbody.add_body(name="wall", pos=[WALL_X + 0.05, 0, 1.0])
    wall.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.05, 0.6, 1.0])
    sim = Simulation(spec=spec)
    wbc = WholeBodyController()
    wbc.reset(sim.reset())
    loop = ControlLoop(sim, wbc)
    # palm facing forward (fingers up), target 12 cm beyond the wall's face
    facing_forward = rpy_matrix(0.0, 0.0, np.pi / 2)  # the right palm's +y normal turned to +x
    wbc.set_hand_target("right", pose([WALL_X + 0.12, -0.22, 1.05], facing_forward), duration=2.0)
    wall_id = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, "wall")
    pushes = []

    def wall_force(lp):
        f, total = np.zeros(6), 0.0
        for i in range(lp.sim.data.ncon):
            c = lp.sim.data.contact[i]
            if wall_id in (sim.model.geom_bodyid[c.geom1], sim.model.geom_bodyid[c.geom2]):
                mujoco.mj_contactForce(sim.model, sim.data, i, f)
                total += f[0]
        pushes.append(total)

    result = loop.run(2.0, until_idle=True, on_tick=wall_force)
    assert result.ok, result.reason
    assert max(pushes) > 5.0  # the palm did reach the wall
    # the reference leads the blocked palm by max_hand_lead only: measured 54 N peak, 52 N held,
    # upright; with no limit 156 N peak and the robot leaning back 7 deg
    assert max(pushes) < 100.0
    assert np.mean(pushes[-100:]) < 80.0
    state = sim.state()
    assert state.hand_pose["right"][0, 3] < WALL_X + 0.01
    assert state.tilt < 0.05 and state.base_position[2] > 0.7
