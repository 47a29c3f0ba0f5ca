"""Task-environment throughput on one core.

For each task: the default episode (file parameters, zero action, seed 0) run by `TaskRunner` —
simulated s per wall s, stage-steps/s, and its wall time split into physics (`mj_step`), solve
(PlaCo: kinematics update and QP), conditions/signals (the stage's done and failure checks, with
the readouts they make) and the rest (controller, stage programs and loop in Python; of it, the
walks' planning by PlaCo's pattern generator), each as a ratio to physics + solve, and how fast
physics + solve alone would run (this design's bound on the core); the cost of a 640x480, 30 fps
video of the same episode (its wall time against the plain run's, `locoman run --video`'s
recorder); then the Gymnasium environment
(observations included) over randomised episodes: stage-steps/s, episodes/min, simulated s per
wall s, and the cost of `reset` with and without mid-way initialisation; and the speed-up of
`locoman run TASK --episodes 2J --jobs J` over `--jobs 1` (J = `--jobs`, 2 by default; 0 skips it).

    python benchmarks/env_throughput.py [--episodes 2] [--jobs 2] [--tasks tasks/load_carrying.yaml ...]

Pin it to one core (`taskset -c 1`) for the per-core figures; the `--jobs` and video figures then
have one core too (llvmpipe and ffmpeg included), so run it unpinned for those.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # read when MuJoCo is imported: the video's headless OpenGL

import mujoco
import numpy as np
import torch

import locoman.env.episode as episode
import locoman.wbc.planner as planner
from locoman.env import make_env
from locoman.paths import PROJECT_ROOT
from locoman.spec.check import load_task


def default_episode(task: str) -> float:
    """The default episode three times: a warm-up (a process's first episode pays one-off costs: it
    ran ~30 % longer here), plain (the speed), then with timers (the split); the plain wall time."""
    spec = load_task(Path(task))
    runner = episode.TaskRunner(spec, randomize=False)
    runner.run_episode(0)
    plain = runner.run_episode(0)
    wall = {"physics": 0.0, "solve": 0.0, "conditions": 0.0, "walks": 0.0}
    clock = time.perf_counter
    compile_condition, mj_step, plan_walk = episode.compile_condition, mujoco.mj_step, planner.plan_walk

    def timed_condition(condition):
        check = compile_condition(condition)

        def timed(signals):
            t0 = clock()
            held = check(signals)
            wall["conditions"] += clock() - t0
            return held

        return timed

    def timed_step(*args):
        t0 = clock()
        mj_step(*args)
        wall["physics"] += clock() - t0

    def on_tick(run: episode.TaskRunner) -> None:
        wall["solve"] += run.loop.last.solve_time_s

    def timed_plan(*args, **kwargs):
        table = plan_walk(*args, **kwargs)
        wall["walks"] += table.plan_time_s + table.sample_time_s
        return table

    episode.compile_condition, mujoco.mj_step, runner.on_tick = timed_condition, timed_step, on_tick
    planner.plan_walk = timed_plan
    try:
        timed = runner.run_episode(0)
    finally:
        episode.compile_condition, mujoco.mj_step, runner.on_tick = compile_condition, mj_step, None
        planner.plan_walk = plan_walk
    base = wall["physics"] + wall["solve"]
    rest = timed.wall_time_s - base - wall["conditions"]
    name = spec.task
    stages = len(plain.stages)
    print(
        f"{name}: default episode {plain.sim_time_s:.1f} s simulated in {plain.wall_time_s:.2f} s: "
        f"{plain.sim_time_s / plain.wall_time_s:.1f} simulated s per wall s, "
        f"{stages / plain.wall_time_s:.2f} stage-steps/s ({stages} stages, {plain.terminated_reason})"
    )
    print(
        f"{name}: split (timed run, {timed.wall_time_s:.2f} s) as a ratio to physics + solve ({base:.2f} s): "
        f"physics {wall['physics'] / base:.2f}, solve {wall['solve'] / base:.2f}, "
        f"conditions/signals {wall['conditions'] / base:.2f}, rest {rest / base:.2f} (of it walk planning, "
        f"PlaCo's pattern generator and its table, {wall['walks'] / base:.2f}); "
        f"framework {(timed.wall_time_s - base) / base:.2f}; physics + solve alone would run "
        f"{timed.sim_time_s / base:.1f} simulated s per wall s"
    )
    return plain.wall_time_s


def video_cost(task: str, plain_wall_s: float) -> None:
    """The default episode recorded as `locoman run --video` records it, against its plain wall time."""
    from locoman.sim.video import VideoRecorder

    spec = load_task(Path(task))
    runner = episode.TaskRunner(spec, randomize=False)
    with tempfile.TemporaryDirectory() as folder:
        recorder = VideoRecorder(Path(folder) / "episode.mp4")
        runner.on_tick = recorder.capture
        started = time.perf_counter()
        try:
            runner.run_episode(0)
        finally:
            recorder.close()
        wall = time.perf_counter() - started
    print(
        f"{spec.task}: video (640x480, 30 fps, MUJOCO_GL={os.environ['MUJOCO_GL']}) {recorder.frames_written} "
        f"frames in {wall:.2f} s: {wall / plain_wall_s:.2f}x the plain run ({plain_wall_s:.2f} s)"
    )


def environment(task: str, episodes: int) -> None:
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
    print(
        f"{name}: environment {steps / wall_steps:.2f} stage-steps/s, {episodes / total * 60:.1f} episodes/min, "
        f"{sim / total:.1f} simulated s per wall s over {episodes} randomised episodes"
    )
    print(
        f"{name}: reset {statistics.median(resets) * 1e3:.1f} ms (median of 5), mid-way reset "
        f"{statistics.median(midway) * 1e3:.1f} ms ({len(names)} recorded stages: {', '.join(names)})"
    )


def parallel(task: str, episodes: int, jobs: int) -> None:
    from locoman.cli.run_commands import run_episodes

    times = {}
    for j in (1, jobs):
        t0 = time.perf_counter()
        list(run_episodes(Path(task), range(episodes), jobs=j))
        times[j] = time.perf_counter() - t0
    print(
        f"{Path(task).stem}: {episodes} episodes with --jobs 1 {times[1]:.1f} s, --jobs {jobs} {times[jobs]:.1f} s: "
        f"{times[1] / times[jobs]:.2f}x"
    )


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--episodes", type=int, default=2, help="randomised environment episodes per task")
    parser.add_argument(
        "--tasks",
        nargs="*",
        default=[str(PROJECT_ROOT / "tasks" / "load_carrying.yaml"), str(PROJECT_ROOT / "tasks" / "door_opening.yaml")],
    )
    parser.add_argument("--jobs", type=int, default=2, help="time `locoman run --jobs JOBS` against --jobs 1 (0: skip)")
    parser.add_argument("--no-video", action="store_true", help="skip the video's cost")
    args = parser.parse_args()
    torch.set_num_threads(1)
    os.environ.setdefault("LOCOMAN_CACHE", tempfile.mkdtemp(prefix="locoman-bench-"))
    print(
        f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} cores, "
        f"{time.strftime('%Y-%m-%d %H:%M')}"
    )
    for task in args.tasks:
        plain_wall_s = default_episode(task)
        if not args.no_video:
            video_cost(task, plain_wall_s)
    for task in args.tasks:
        if args.episodes:
            environment(task, args.episodes)
        if args.jobs > 1:
            parallel(task, 2 * args.jobs, args.jobs)


if __name__ == "__main__":
    main()
