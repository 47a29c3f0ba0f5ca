"""The control loop: controller ticks at its `dt`, physics steps in between."""

from __future__ import annotations

import time
from dataclasses import dataclass, field


@dataclass
class LoopResult:
    ok: bool
    reason: str | None
    sim_time_s: float
    wall_time_s: float
    ticks: int
    solve_time_s: list[float] = field(default_factory=list, repr=False)


class ControlLoop:
    """Runs a `WholeBodyController` on a `Simulation` (any object with state/set_command/step/timestep)."""

    def __init__(self, sim, controller):
        self.sim, self.controller = sim, controller
        self.substeps = max(1, round(controller.dt / sim.timestep))

    def tick(self, state=None) -> str | None:
        """One control period from the measured `state` (None: read it now); a failure reason or None."""
        result = self.controller.tick(self.sim.state() if state is None else state)
        if not result.ok:
            return result.reason
        self.last = result
        self.sim.set_command(result.q, result.qd)
        fault = self.sim.step(self.substeps)
        if fault:
            where = f" in {self.controller.context}" if self.controller.context else ""
            return f"{fault}{where}"
        return None

    def run(
        self, seconds: float | None = None, *, until_idle: bool = False, max_seconds: float = 60.0, on_tick=None
    ) -> LoopResult:
        """Tick for `seconds`, or until the controller is no longer busy (then `seconds` is the settle time)."""
        start_sim, start_wall = self.sim.time, time.perf_counter()
        ticks, solves, reason = 0, [], None
        settle = seconds or 0.0
        idle_since = None
        while True:
            elapsed = self.sim.time - start_sim
            if until_idle:
                if self.controller.busy():
                    idle_since = None
                elif idle_since is None:
                    idle_since = self.sim.time
                if idle_since is not None and self.sim.time - idle_since >= settle - 1e-9:
                    break
                if elapsed >= max_seconds:
                    break
            elif elapsed >= settle - 1e-9:
                break
            reason = self.tick()
            if reason:
                break
            ticks += 1
            solves.append(self.last.solve_time_s)
            if on_tick is not None:
                on_tick(self)
        return LoopResult(
            reason is None, reason, self.sim.time - start_sim, time.perf_counter() - start_wall, ticks, solves
        )
