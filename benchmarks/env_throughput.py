"""Task-environment throughput on one core: stage-steps/s, episodes/min, simulated s per wall s,
and the cost of `reset` with and without mid-way initialisation.

    python benchmarks/env_throughput.py [--episodes 3] [--tasks tasks/load_carrying.yaml ...]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time

import numpy as np
import torch

from locoman.env import make_env
from locoman.paths import PROJECT_ROOT


def measure(task: str, episodes: int) -> None:
    env = make_env(task)
    steps, sim, wall_steps = 0, 0.0, 0.0
    started = time.perf_counter()
    for seed in range(episodes):
        env.reset(seed=seed)
        done = False
        while not done:
            t0 = time.perf_counter()
            _, _, terminated, truncated, info = env.step(np.zeros(env.action_space.shape))
            wall_steps += time.perf_counter() - t0
            steps += 1
            done = terminated or truncated
        sim += info["sim_time_s"]
    total = time.perf_counter() - started
    resets = []
    for seed in range(5):
        t0 = time.perf_counter()
        env.reset(seed=100 + seed)
        resets.append(time.perf_counter() - t0)
    midway = []
    names = sorted(env.midway_states())  # records (or loads) the states first
    for seed in range(5):
        t0 = time.perf_counter()
        env.reset(seed=200 + seed, options={"midway_init": True})
        midway.append(time.perf_counter() - t0)
    name = env.spec_task.task
    print(f"{name}: {steps / wall_steps:.2f} stage-steps/s, {episodes / total * 60:.1f} episodes/min, "
          f"{sim / total:.1f} simulated s per wall s over {episodes} episodes")
    print(f"{name}: reset {statistics.median(resets) * 1e3:.1f} ms (median of 5), mid-way reset "
          f"{statistics.median(midway) * 1e3:.1f} ms ({len(names)} recorded stages: {', '.join(names)})")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--tasks", nargs="*", default=[str(PROJECT_ROOT / "tasks" / "load_carrying.yaml"),
                                                       str(PROJECT_ROOT / "tasks" / "door_opening.yaml")])
    args = parser.parse_args()
    torch.set_num_threads(1)
    os.environ.setdefault("LOCOMAN_CACHE", tempfile.mkdtemp(prefix="locoman-bench-"))
    for task in args.tasks:
        measure(task, args.episodes)


if __name__ == "__main__":
    main()
