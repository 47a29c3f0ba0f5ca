"""Train the paper's tasks as the shipped policies were trained, and measure them on the test seeds.

For each task: `locoman train tasks/<task>.yaml --out OUT/<task>` (the task file's `training:`
section: budget, actors, method 1 and the additions of docs/training.md), the learner steps,
stages and episodes it took and its wall time (the run's own, selection included); then its
best.pt, and the default FSM, on 100 randomised episodes whose seeds no training run, evaluation
or selection uses (`locoman run ... --episodes 100 --seed 9000 --json`): success, falls, mean
return. These are the figures of docs/results.md's table (issue 10, point 1). A run takes ~40 min
(either task) on this 2-core machine, each measurement ~4 min.

    python benchmarks/train_paper_tasks.py [--tasks load_carrying door_opening] [--out runs/paper]
        [--seed 0] [--episodes 100] [--test-seed 9000] [--jobs 2] [--config key=value ...]
    python benchmarks/train_paper_tasks.py --eval-only --out runs/paper   # measure runs already there

`--test-seed 3000000` measures on the validation seeds instead (docs/results.md: where runs are
compared with each other, so that the test seeds pick nothing). An interrupted run is resumed by
calling it again (`--resume` is passed when OUT/<task> holds a checkpoint).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from locoman.paths import PROJECT_ROOT

TASKS = ("load_carrying", "door_opening")


def locoman(*args: str, capture: bool = True) -> str:
    """`locoman ARGS` in the project root; its stdout when captured. A failure ends the benchmark."""
    stdout = subprocess.PIPE if capture else None
    done = subprocess.run([sys.executable, "-m", "locoman", *args], cwd=PROJECT_ROOT, stdout=stdout, text=True)
    if done.returncode != 0:
        raise SystemExit(f"locoman {' '.join(args)} failed (exit status {done.returncode})")
    return done.stdout or ""


def train(task: str, run_dir: Path, seed: int, config: list[str]) -> float:
    """Wall seconds of `locoman train` for the task (its progress line goes to the terminal)."""
    args = ["train", f"tasks/{task}.yaml", "--out", str(run_dir), "--seed", str(seed)]
    args += [item for pair in (("--config", c) for c in config) for item in pair]
    if (run_dir / "checkpoints").is_dir():
        args.append("--resume")
    started = time.monotonic()
    locoman(*args, capture=False)
    return time.monotonic() - started


def run_summary(run_dir: Path) -> dict:
    """The run's end record (metrics.jsonl): learner steps, stages, episodes, its own wall time."""
    if not (run_dir / "metrics.jsonl").is_file():
        raise SystemExit(f"{run_dir}: no training run there (no metrics.jsonl)")
    end = None
    with open(run_dir / "metrics.jsonl") as lines:
        for line in lines:
            record = json.loads(line)
            if record.get("kind") == "end":
                end = record
    if end is None:
        raise SystemExit(f"{run_dir}: the run has not finished (no end record in metrics.jsonl)")
    return end


def measure(task: str, policy: str, episodes: int, seed: int, jobs: int) -> dict:
    args = ["run", f"tasks/{task}.yaml", "--policy", policy, "--episodes", str(episodes), "--seed", str(seed)]
    return json.loads(locoman(*args, "--json", "--jobs", str(jobs)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", nargs="+", choices=TASKS, default=list(TASKS))
    parser.add_argument("--out", type=Path, default=PROJECT_ROOT / "runs" / "paper")
    parser.add_argument("--seed", type=int, default=0, help="the training run's seed")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--test-seed", type=int, default=9000, help="the first measured episode's seed")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--config", action="append", default=[], metavar="KEY=VALUE", help="passed to locoman train")
    parser.add_argument("--eval-only", action="store_true", help="measure the runs in --out, train nothing")
    args = parser.parse_args()

    rows = []
    for task in args.tasks:
        run_dir = args.out / task
        wall = None if args.eval_only else train(task, run_dir, args.seed, args.config)
        end = run_summary(run_dir)
        seeds = (args.episodes, args.test_seed, args.jobs)
        trained = measure(task, str(run_dir), *seeds)
        default = measure(task, "zero", *seeds)
        rows.append((task, wall, end, trained, default))

    print(
        f"\n{args.episodes} randomised episodes, seeds {args.test_seed}-{args.test_seed + args.episodes - 1}"
        "\n| task | wall time (training + selection) | learner steps | stages | episodes | trained: success, falls, return "
        "| default FSM: success, falls, return |\n| --- | --- | --- | --- | --- | --- | --- |"
    )
    for task, wall, end, trained, default in rows:
        took = f"{end['time_s'] / 60:.0f} min" + ("" if wall is None else f" ({wall / 60:.0f} min with start-up)")
        figures = [
            f"{100 * r['success_rate']:.0f} %, {100 * r['fall_rate']:.0f} %, {r['mean_return']:.2f}"
            for r in (trained, default)
        ]
        print(
            f"| {task} | {took} | {end['learner_step']} | {end['env_steps']} | {end['episodes']} | "
            f"{figures[0]} | {figures[1]} |"
        )


if __name__ == "__main__":
    main()
