"""Per-episode scene reset timings on this machine (one core), for both paper tasks.

    python benchmarks/scene_reset.py [--episodes 100]

One reset = sample the task's `randomize:` ranges, build the scene spec (robot copy + props),
compile it, and put the robot at its start (what `locoman.sim.scene.make_simulation` does).
`Simulation(...)` compiles and also loads the robot into PlaCo for its joint map, hence the
separate `spec.compile` line. Prints medians and p90.
"""

from __future__ import annotations

import argparse
import os
import random
import time

import numpy as np

from locoman.paths import PROJECT_ROOT
from locoman.robot.description import load_robot_description
from locoman.sim.scene import build_scene, robot_start
from locoman.sim.simulation import Simulation
from locoman.spec.check import load_task
from locoman.spec.sampling import sample_task


def _ms(xs) -> str:
    xs = np.asarray(xs) * 1e3
    return f"median {np.median(xs):6.2f} ms   p90 {np.percentile(xs, 90):6.2f} ms"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    for name in ("load_carrying", "door_opening"):
        task = load_task(PROJECT_ROOT / "tasks" / f"{name}.yaml")
        rng = random.Random(0)
        description = load_robot_description(task.robot.name)  # parsed once, as make_simulation does
        build_scene(task)  # the robot's spec is parsed once per process
        phases: dict[str, list[float]] = {
            k: [] for k in ("sample_task", "build_scene", "spec.compile", "Simulation(...)", "sim.reset", "total")
        }
        for _ in range(args.episodes):
            t0 = time.perf_counter()
            sampled = sample_task(task, rng)
            t1 = time.perf_counter()
            spec = build_scene(sampled)
            t2 = time.perf_counter()
            sim = Simulation(description, spec=spec)
            t3 = time.perf_counter()
            sim.reset(**robot_start(sampled))
            t4 = time.perf_counter()
            phases["sample_task"].append(t1 - t0)
            phases["build_scene"].append(t2 - t1)
            phases["Simulation(...)"].append(t3 - t2)
            phases["sim.reset"].append(t4 - t3)
            phases["total"].append(t4 - t0)
            t = time.perf_counter()
            build_scene(sampled).compile()
            phases["spec.compile"].append(time.perf_counter() - t - phases["build_scene"][-1])
        print(f"{name} ({args.episodes} randomised episodes)")
        for phase, xs in phases.items():
            note = "   (build + compile, minus build)" if phase == "spec.compile" else ""
            print(f"  {phase:16s} {_ms(xs)}{note}")


if __name__ == "__main__":
    main()
