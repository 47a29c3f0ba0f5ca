"""Control-loop timings on this machine (one core): raw mj_step, WBC solve (both solvers), a full
control tick, the framework's overhead, the real-time factor of walking, and whether walk
planning makes a loop paced at real time miss its control periods (inline vs background planner).

    python benchmarks/control_loop.py [--walk-steps 12]

Prints medians (and p99 where it matters). Physics 1 kHz, control 250 Hz (4 physics steps a tick).
"""

from __future__ import annotations

import argparse
import os
import time

import mujoco
import numpy as np

from locoman.sim.simulation import Simulation
from locoman.wbc.controller import WholeBodyController
from locoman.wbc.loop import ControlLoop
from locoman.wbc.planner import _Worker


def _us(xs) -> str:
    xs = np.asarray(xs) * 1e6
    return f"median {np.median(xs):7.1f} µs   p99 {np.percentile(xs, 99):7.1f} µs"


def raw_mj_step(n: int = 4000) -> list[float]:
    """mj_step of the standing robot with constant servo targets (no controller)."""
    sim = Simulation()
    sim.reset()
    times = []
    for _ in range(n):
        t = time.perf_counter()
        mujoco.mj_step(sim.model, sim.data)
        times.append(time.perf_counter() - t)
    return times


def standing_with_reach(solver: str, seconds: float = 3.0) -> ControlLoop:
    sim = Simulation()
    wbc = WholeBodyController(solver=solver)
    wbc.reset(sim.reset())
    loop = ControlLoop(sim, wbc)
    wbc.shift_com([0.0, 0.03, 0.0], 1.0)
    wbc.set_hand_target("right", [0.35, -0.25, 1.0], 1.5, orientation=False)
    loop.result = loop.run(seconds)
    return loop


class _TimedMjStep:
    """Wraps mujoco.mj_step to add up the time spent inside it: the raw physics of each tick."""

    def __init__(self):
        self.raw, self.total = mujoco.mj_step, 0.0

    def __call__(self, *args):
        t = time.perf_counter()
        self.raw(*args)
        self.total += time.perf_counter() - t

    def __enter__(self):
        mujoco.mj_step = self
        return self

    def __exit__(self, *exc):
        mujoco.mj_step = self.raw


def walk(solver: str, steps: int) -> dict:
    """Walk `steps` steps of 0.2 m through the framework's `ControlLoop.tick`; times each part of every tick.

    physics = time inside mj_step, solve = the controller's QP (with its kinematics update);
    overhead = the rest of the tick: state readout, references, stabiliser, observer, commands.
    """
    sim = Simulation()
    wbc = WholeBodyController(solver=solver, planner="inline")  # planning is timed on its own below
    wbc.reset(sim.reset())
    loop = ControlLoop(sim, wbc)
    wbc.walk(dx=0.2, steps=steps)
    ticks, physics, solves = [], [], []
    start_sim, start = sim.time, time.perf_counter()
    with _TimedMjStep() as mj:
        while wbc.busy():
            mj.total = 0.0
            t0 = time.perf_counter()
            reason = loop.tick()
            t1 = time.perf_counter()
            if reason:
                print("  walk failed:", reason)
                break
            ticks.append(t1 - t0)
            physics.append(mj.total)
            solves.append(loop.last.solve_time_s)
    rtf = (sim.time - start_sim) / (time.perf_counter() - start)
    plan_ms, table_ms = wbc.last_walk.plan_time_s * 1e3, wbc.last_walk.sample_time_s * 1e3
    return {
        "rtf": rtf,
        "walked": float(sim.state().base_position[0]),
        "ticks": ticks,
        "physics": physics,
        "solves": solves,
        "plan_ms": plan_ms,
        "table_ms": table_ms,
        "substeps": loop.substeps,
    }


def walk_untimed(solver: str, steps: int) -> float:
    """Real-time factor of the same walk with no timers in the loop."""
    sim = Simulation()
    wbc = WholeBodyController(solver=solver, planner="inline")
    wbc.reset(sim.reset())
    loop = ControlLoop(sim, wbc)
    wbc.walk(dx=0.2, steps=steps)
    start_sim, start = sim.time, time.perf_counter()
    result = loop.run(0.0, until_idle=True)
    return (sim.time - start_sim) / (time.perf_counter() - start) if result.ok else float("nan")


def paced_walks(planner: str, walks: int = 3, steps: int = 4) -> dict:
    """Ticks paced at real time (250 Hz) through `walks` walk stages, each asked for between ticks
    as a stage program does; counts control periods that ended after their deadline."""
    sim = Simulation()
    wbc = WholeBodyController(planner=planner)
    wbc.reset(sim.reset())
    loop = ControlLoop(sim, wbc)
    loop.run(1.0)  # settle (and let a new planner process load its robot)
    missed, late, walk_calls = 0, [], []
    deadline = time.perf_counter()
    for _ in range(walks):
        started = time.perf_counter()
        wbc.walk(dx=0.15, steps=steps)
        walk_calls.append(time.perf_counter() - started)
        while wbc.busy():
            deadline += wbc.dt
            if loop.tick():
                break
            now = time.perf_counter()
            if now > deadline:
                missed += 1
                late.append(now - deadline)
            else:
                time.sleep(deadline - now)
        deadline = time.perf_counter()  # the stage machine may take its time between stages
    return {
        "missed": missed,
        "late_ms": 1e3 * max(late, default=0.0),
        "walk_call_ms": 1e3 * max(walk_calls),
        "waits": wbc.planner.waits,
        "walked": float(sim.state().base_position[0]),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--walk-steps", type=int, default=12)
    args = parser.parse_args()
    _Worker.shared()  # the planner process starts before the pinning below: it plans on another core
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # the control loop: one core
    print("raw mj_step (standing, 1 ms):           ", _us(raw_mj_step()))
    for solver in ("kinematics", "dynamics"):
        r = standing_with_reach(solver).result
        print(f"WBC solve, {solver:10s} (stand + reach):", _us(r.solve_time_s), f"  ok={r.ok}")
    for planner in ("inline", "background"):
        p = paced_walks(planner)
        print(
            f"paced at 250 Hz, 3 walks of 4 x 0.15 m, {planner:10s} planner: {p['missed']} late control periods"
            f" (worst {p['late_ms']:.1f} ms late), walk() call {p['walk_call_ms']:.1f} ms, walked {p['walked']:.2f} m"
        )
    for solver in ("kinematics", "dynamics"):
        w = walk(solver, args.walk_steps)
        ticks, physics, solves = (np.asarray(w[k]) for k in ("ticks", "physics", "solves"))
        overhead = ticks - physics - solves
        print(
            f"walk {args.walk_steps} x 0.2 m, {solver}: walked {w['walked']:.2f} m, real-time factor"
            f" {walk_untimed(solver, args.walk_steps):.1f}x (untimed loop),"
            f" plan {w['plan_ms']:.1f} ms + tabulate {w['table_ms']:.1f} ms (once, inline)"
        )
        print(f"  full control tick ({w['substeps']} mj_step + solve + rest):", _us(ticks))
        print("  mj_step while walking (per step):       ", _us(physics / w["substeps"]))
        print("  WBC solve while walking:                 ", _us(solves))
        print(
            f"  framework overhead (tick - mj_step - solve): median {np.median(overhead) * 1e6:.1f} µs"
            f" = {100 * np.median(overhead) / np.median(physics + solves):.0f} % of physics + solve"
            f" (totals: {100 * overhead.sum() / (physics + solves).sum():.0f} %)"
        )


if __name__ == "__main__":
    main()
