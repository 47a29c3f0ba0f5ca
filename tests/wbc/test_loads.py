"""Hand loads: the momentum observer estimates them and the CoM leans against them (paper §3.1)."""

from __future__ import annotations

import numpy as np


def test_observer_estimates_a_carried_load_and_the_robot_leans_back(loop):
    c = loop.controller
    c.set_hand_target("left", [0.40, 0.15, 1.0], 1.0, orientation=False)
    c.set_hand_target("right", [0.40, -0.15, 1.0], 1.0, orientation=False)
    assert loop.run(1.2).ok
    com_before = loop.sim.state().com
    c.add_contact("left_hand")
    c.add_contact("right_hand")
    for hand in ("left_hand_link", "right_hand_link"):  # a 6 kg box, 3 kg per hand
        loop.sim.push([0.0, 0.0, -29.4], duration=100.0, body=hand)
    result = loop.run(3.0)
    assert result.ok, result.reason
    assert np.allclose(c.external_force(), [0.0, 0.0, -58.8], atol=3.0)
    # the load's moment about the CoM, 58.8 N x ~0.38 m, asks for ~3.7 cm of lean back
    lean = com_before[0] - loop.sim.state().com[0]
    assert 0.025 < lean < 0.05
    assert loop.sim.state().tilt < 0.05
