"""Walk planning off the control loop: the planner process, its deterministic handoff, its fallback."""

from __future__ import annotations

import numpy as np
import pytest

from locoman.sim.simulation import Simulation
from locoman.wbc.controller import WholeBodyController
from locoman.wbc.loop import ControlLoop
from locoman.wbc.planner import BackgroundPlanner, InlinePlanner, _Worker


def _standing(planner: str) -> ControlLoop:
    sim = Simulation()
    wbc = WholeBodyController(planner=planner)
    wbc.reset(sim.reset())
    return ControlLoop(sim, wbc)


def test_the_planner_process_gives_the_inline_plan_bit_for_bit():
    wbc = _standing("inline").controller
    request = wbc.walk_request(dx=0.15, dtheta=0.1, steps=3)
    inline = InlinePlanner(wbc.robot).submit(request).result()
    background = BackgroundPlanner(wbc.robot, request.robot_model).submit(request).result()
    assert (inline.planned_by, background.planned_by) == ("inline", "background")
    assert background.duration == inline.duration
    for name in ("com", "com_velocity", "T_left", "T_right", "R_trunk", "left_in_contact", "right_in_contact"):
        assert np.array_equal(getattr(background, name), getattr(inline, name)), name


def test_a_background_walk_starts_after_the_lead_while_the_loop_keeps_ticking():
    loop = _standing("background")
    wbc, sim = loop.controller, loop.sim
    t0, com0 = wbc.time, sim.state().com.copy()
    total = wbc.walk(dx=0.2, steps=6)
    assert wbc.walking and wbc.last_walk is None  # planned, not started
    lead = wbc.planner.lead
    result = loop.run(lead - wbc.dt / 2)  # the ticks before the handoff run on the standing references
    assert result.ok and result.ticks == round(lead / wbc.dt)
    assert np.linalg.norm(sim.state().com[:2] - com0[:2]) < 0.01
    result = loop.run(0.5, until_idle=True)
    assert result.ok, result.reason
    assert wbc.last_walk.t_start == pytest.approx(t0 + lead)
    assert total == pytest.approx(lead + wbc.last_walk.duration)
    state = sim.state()
    assert state.base_position[0] > 1.0  # 6 x 0.2 m planned; the stance closes on the last one
    assert np.degrees(state.tilt) < 5.0


def test_walks_planned_in_the_background_are_reproducible():
    ends = []
    for _ in range(2):
        loop = _standing("background")
        loop.controller.walk(dx=0.15, steps=3)
        assert loop.run(0.2, until_idle=True).ok
        ends.append(loop.sim.data.qpos.copy())
    assert np.array_equal(ends[0], ends[1])  # the handoff time is simulated: planner speed does not matter


def test_a_dead_planner_process_falls_back_to_planning_inline():
    loop = _standing("background")
    worker = _Worker.shared()
    worker._process.kill()
    worker._process.wait()
    with pytest.warns(RuntimeWarning, match="planned inline"):
        loop.controller.walk(dx=0.15, steps=2)
        result = loop.run(0.2, until_idle=True)
    assert result.ok, result.reason
    assert loop.controller.last_walk.table.planned_by == "inline"
    assert loop.sim.state().base_position[0] > 0.2
    assert not _Worker.shared().dead  # the next controller gets a fresh planner process


def test_a_walk_still_being_planned_is_replaced_by_the_next_one():
    loop = _standing("background")
    wbc = loop.controller
    wbc.walk(dx=0.3, steps=2)
    wbc.walk(dx=0.1, steps=2)  # still being planned: replaced
    assert loop.run(0.5, until_idle=True).ok
    steps = wbc.last_walk.footstep_poses
    assert steps[-1][0, 3] - steps[0][0, 3] == pytest.approx(0.2)  # the 2 x 0.1 m walk, not 2 x 0.3 m
    assert 0.1 < loop.sim.state().base_position[0] < 0.4


def test_several_plans_in_flight_all_come_back_from_the_planner_process():
    wbc = _standing("inline").controller
    planner = BackgroundPlanner(wbc.robot, str(wbc.description.model_path))
    tickets = [planner.submit(wbc.walk_request(dx=0.1, steps=n)) for n in (1, 2, 3, 4)]
    tables = [ticket.result() for ticket in reversed(tickets)]  # answers read out of order
    assert [t.planned_by for t in tables] == ["background"] * 4
    assert [len(t.footsteps) for t in reversed(tables)] == [4, 5, 6, 7]
