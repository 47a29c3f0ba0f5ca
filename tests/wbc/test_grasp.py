"""The palms squeeze a box from both sides and lift it off a pedestal (no welds: contact only)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from locoman.robot.models import build_mjspec
from locoman.sim.simulation import Simulation
from locoman.wbc.controller import WholeBodyController, pose, rpy_matrix
from locoman.wbc.loop import ControlLoop

BOX_X, BOX_Z = 0.34, 0.80  # a box on a pedestal, 0.34 m ahead of the trunk
PALM_TO_HAND = 0.01 + 0.012  # pad thickness + half the paddle: pad surface to hand centre


def box_scene(mass: float, half: float) -> Simulation:
    spec = build_mjspec("bhr10")
    pedestal = spec.worldbody.add_body(name="pedestal", pos=[BOX_X, 0, (BOX_Z - half) / 2])
    pedestal.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.04, 0.04, (BOX_Z - half) / 2])
    box = spec.worldbody.add_body(name="box", pos=[BOX_X, 0, BOX_Z])
    box.add_freejoint(name="box")
    box.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[half] * 3, mass=mass, friction=[1, 0.02, 0.001])
    return Simulation(spec=spec)


def hands_to(controller, half: float, inward: float, z: float, duration: float) -> None:
    """Both hands fingers-forward, palms facing each other, pad surfaces `inward` inside the box faces."""
    R = rpy_matrix(0.0, -np.pi / 2, 0.0)
    for side, sign in (("left", 1), ("right", -1)):
        controller.set_hand_target(side, pose([BOX_X, sign * (half + PALM_TO_HAND - inward), z], R), duration)


def lifted_box(mass: float):
    """A 0.2 m box of `mass` squeezed 2 cm deep and lifted 10 cm off the pedestal: (sim, wbc, loop, box body)."""
    sim = box_scene(mass, 0.10)
    wbc = WholeBodyController()
    wbc.reset(sim.reset())
    loop = ControlLoop(sim, wbc)
    box = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, "box")
    wbc.shift_com([-0.02, 0.0, -0.05], 1.0)
    for inward, lift, duration in ((-0.06, 0.02, 1.5), (0.02, 0.02, 1.0), (0.02, 0.12, 1.5)):  # open, squeeze, lift
        hands_to(wbc, 0.10, inward=inward, z=BOX_Z + lift, duration=duration)
        assert loop.run(0.3, until_idle=True).ok
    return sim, wbc, loop, box


@pytest.mark.slow
@pytest.mark.parametrize("mass, half", [(1.0, 0.10), (5.0, 0.10), (3.0, 0.05)])  # paper: 3 ± 2 kg, 0.2 ± 0.1 m
def test_palms_squeeze_and_lift_a_box(mass, half):
    sim = box_scene(mass, half)
    wbc = WholeBodyController()
    wbc.reset(sim.reset())
    loop = ControlLoop(sim, wbc)
    box = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, "box")
    wbc.shift_com([-0.02, 0.0, -0.05], 1.0)  # squat a little: the box is at the edge of the reach
    hands_to(wbc, half, inward=-0.06, z=BOX_Z + 0.02, duration=1.5)  # open, beside the box
    assert loop.run(0.3, until_idle=True).ok
    hands_to(wbc, half, inward=0.02, z=BOX_Z + 0.02, duration=1.0)  # squeeze: targets 2 cm inside
    wbc.add_contact("left_hand")
    wbc.add_contact("right_hand")
    assert loop.run(0.3, until_idle=True).ok
    hands_to(wbc, half, inward=0.02, z=BOX_Z + 0.12, duration=1.5)  # lift 10 cm
    result = loop.run(2.0, until_idle=True)  # and hold 2 s
    assert result.ok, result.reason
    assert sim.data.xpos[box][2] > BOX_Z + 0.05  # off the pedestal, in the palms
    assert np.allclose(wbc.external_force(), [0.0, 0.0, -9.81 * mass], atol=3.0)  # the observer feels the box
    touching = set()
    for c in sim.data.contact[: sim.data.ncon]:
        bodies = {sim.model.geom_bodyid[c.geom1], sim.model.geom_bodyid[c.geom2]}
        if box in bodies:
            touching |= {mujoco.mj_id2name(sim.model, mujoco.mjtObj.mjOBJ_BODY, b) for b in bodies - {box}}
    assert touching == {"left_palm_pad", "right_palm_pad"}
    assert sim.state().tilt < 0.05


@pytest.mark.slow
def test_carries_a_box_while_turning_and_stepping_back():
    sim, wbc, loop, box = lifted_box(3.0)
    for side in ("left", "right"):  # carry: the palms follow the trunk
        T = np.linalg.inv(wbc.frame_pose("trunk")) @ wbc.frame_pose(f"{side}_hand")
        wbc.set_hand_target(side, T, 0.01, frame="trunk")
    lowest = []
    wbc.walk(dx=-0.10, steps=2)  # step back from the pedestal
    assert loop.run(0.3, until_idle=True, on_tick=lambda lp: lowest.append(sim.data.xpos[box][2])).ok
    wbc.walk(dtheta=0.25, steps=4)  # and turn ~57 deg with the box
    result = loop.run(0.5, until_idle=True, on_tick=lambda lp: lowest.append(sim.data.xpos[box][2]))
    assert result.ok, result.reason
    assert min(lowest) > BOX_Z + 0.03  # never dropped
    assert np.degrees(sim.state().yaw) > 45.0
    assert np.allclose(wbc.external_force(), [0.0, 0.0, -29.4], atol=3.0)


@pytest.mark.slow
def test_a_held_box_does_not_creep_down_the_palms():
    """A heavy box squeezed and held still stays where the palms hold it. Without MuJoCo's no-slip
    pass the soft contacts let it creep (here 4.6 mm and 0.34° of pitch in 10 s, ~2 mm/s in a
    randomised carry, where it fell after 20 s); with it, 0.04 mm and 0.14°."""
    sim, wbc, loop, box = lifted_box(5.0)

    def below_palms_and_tilt() -> tuple[float, float]:
        palms = np.mean([wbc.frame_pose(f"{side}_hand")[2, 3] for side in ("left", "right")])
        up = sim.data.xmat[box].reshape(3, 3)[:, 2]
        return palms - sim.data.xpos[box][2], np.degrees(np.arccos(min(1.0, up[2])))

    below, tilt = below_palms_and_tilt()
    assert loop.run(10.0).ok
    below_after, tilt_after = below_palms_and_tilt()
    assert below_after - below < 0.001, f"the box slid {1000 * (below_after - below):.1f} mm down the palms in 10 s"
    assert abs(tilt_after - tilt) < 0.2, f"the box pitched {tilt_after - tilt:.2f}° in the palms in 10 s"
