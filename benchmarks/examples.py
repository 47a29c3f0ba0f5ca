"""The example tasks over 10 seeds each (issue: stand, walk, turn, reach must succeed over 10 seeds).

python benchmarks/examples.py [--seeds 10]
"""

from __future__ import annotations

import argparse

from locoman.env.episode import TaskRunner
from locoman.paths import PROJECT_ROOT
from locoman.spec.check import load_task


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, default=10)
    args = parser.parse_args()
    for name in ("stand", "walk", "turn", "reach"):
        runner = TaskRunner(load_task(PROJECT_ROOT / "tasks" / "examples" / f"{name}.yaml"))
        results = [runner.run_episode(seed) for seed in range(args.seeds)]
        sim = sum(r.sim_time_s for r in results)
        wall = sum(r.wall_time_s for r in results)
        failures = [f"seed {r.seed}: {r.terminated_reason}" for r in results if not r.success]
        print(
            f"{name}: {sum(r.success for r in results)}/{len(results)} succeeded, "
            f"{sim / wall:.1f}x real time" + (f"; {'; '.join(failures)}" if failures else "")
        )


if __name__ == "__main__":
    main()
