"""Shared fixtures for the physics tests: a fresh simulation and controller standing still."""

from __future__ import annotations

import pytest

from locoman.sim.simulation import Simulation
from locoman.wbc.controller import WholeBodyController
from locoman.wbc.loop import ControlLoop


def standing_loop(solver: str = "kinematics") -> ControlLoop:
    sim = Simulation("bhr10")
    controller = WholeBodyController("bhr10", solver=solver)
    controller.reset(sim.reset())
    return ControlLoop(sim, controller)


@pytest.fixture
def loop() -> ControlLoop:
    return standing_loop()


@pytest.fixture
def make_loop():
    """A factory: make_loop(solver) -> a standing ControlLoop."""
    return standing_loop
