"""`locoman run`: episodes of a task's FSM in physics, in parallel processes with `--jobs`."""

from __future__ import annotations

import contextlib
import functools
import json
import multiprocessing
import os
import signal
import sys
import threading
from collections.abc import Generator, Iterator
from pathlib import Path

import click

from locoman import usable_cores
from locoman.processes import children_ignore_interrupts


@click.command()
@click.argument("task", type=click.Path(path_type=Path))
@click.option("--episodes", default=1, show_default=True, type=click.IntRange(min=1), help="Episodes to run.")
@click.option(
    "--seed",
    default=0,
    show_default=True,
    type=click.IntRange(min=0),
    help="Seed of the first episode; episode i uses seed + i.",
)
@click.option(
    "--policy",
    default="zero",
    show_default=True,
    help="'zero': the default FSM (every action 0, the paper's method 4); or a training run "
    "directory / checkpoint from `locoman train`.",
)
@click.option("--no-randomize", is_flag=True, help="Use the file's parameters, not the randomize ranges.")
@click.option(
    "--solver",
    type=click.Choice(["kinematics", "dynamics"]),
    default="kinematics",
    show_default=True,
    help="Whole-body QP: PlaCo's KinematicsSolver or DynamicsSolver (docs/controller.md).",
)
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@click.option(
    "--trace",
    is_flag=True,
    help="Also report each stage: its start and end, how it ended, the action and the adjusted "
    "targets, its done condition's predicates with their values, contacts and prop poses at its end.",
)
@click.option(
    "--video",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Render the first episode to an .mp4 or .gif (a camera following the robot).",
)
@click.option(
    "--video-size",
    default="640x480",
    show_default=True,
    callback=lambda ctx, param, value: _size(value),
    help="--video's width x height in pixels (WxH).",
)
@click.option(
    "--video-fps",
    default=30,
    show_default=True,
    type=click.IntRange(min=1),
    help="--video's frames per second of simulated time.",
)
@click.option(
    "--depth-video",
    type=click.Path(dir_okay=False, path_type=Path),
    help="The first episode as the policy's depth camera sees it (.mp4 or .gif).",
)
@click.option(
    "--jobs",
    type=click.IntRange(min=1),
    default=None,
    help="Episodes run at once, each job in its own process; 1: all in this process. "
    "The results do not depend on it.  [default: the number of cores]",
)
def run(
    task: Path,
    episodes: int,
    seed: int,
    policy: str,
    no_randomize: bool,
    solver: str,
    as_json: bool,
    trace: bool,
    video: Path | None,
    video_size: tuple[int, int],
    video_fps: int,
    depth_video: Path | None,
    jobs: int | None,
) -> None:
    """Run episodes of TASK in physics (through its Gymnasium environment) and report them.

    Exit status (docs/cli.md): 0 every episode ran and every video was written; 1 the task cannot
    run, or a video failed (the results are printed first); 2 usage error; 130 Ctrl-C (SIGINT) and
    143 SIGTERM, after reporting the episodes that finished.
    """
    from locoman.cli.task_commands import Refused, checked_task
    from locoman.paths import resolve_policy, resolve_task

    task = resolve_task(task)  # a shipped task's name stands for its file
    if policy != "zero":
        policy = str(resolve_policy(policy))  # and a shipped policy's name for its folder
    if video is not None or depth_video is not None:
        os.environ.setdefault("MUJOCO_GL", "egl")  # before the check below imports MuJoCo (locoman.sim)
    if video is not None and depth_video is not None and video.resolve() == depth_video.resolve():
        raise Refused(f"--video and --depth-video are the same file, {video}")
    for option, path in (("--video", video), ("--depth-video", depth_video)):
        if path is not None and path.suffix.lower() not in (".mp4", ".gif"):
            raise click.UsageError(f"{option} {path.name!r}: use an .mp4 or .gif file")
        if path is not None:
            _check_writable(option, path, inputs=(task,) if policy == "zero" else (task, Path(policy)))
    details: list[dict] = []
    recording_failures: dict[str, str] = {}  # option: what went wrong
    stopped_by: str | None = None  # "SIGINT" or "SIGTERM"
    with _sigterm_interrupts():
        try:
            spec = checked_task(task, "nothing run")
            act = _policy(policy)  # a bad --policy is a usage error before anything runs
            from locoman.env.episode import TaskNotExecutable

            if act is not None:
                try:
                    act.check_task(spec)  # trained for another observation or action: refused, one line
                except TaskNotExecutable as error:
                    raise Refused(f"--policy {error}") from None
        except KeyboardInterrupt as interrupt:
            stopped_by = _signal_name(interrupt)
            click.echo(f"{task}: interrupted by {stopped_by} before any episode ran", err=True)
            sys.exit(128 + signal.Signals[stopped_by])
        progress = (
            None if as_json else click.progressbar(length=episodes, label=spec.task, file=sys.stderr, show_pos=True)
        )
        episode_reports = run_episodes(
            task,
            range(seed, seed + episodes),
            policy,
            jobs or default_jobs(),
            randomize=not no_randomize,
            solver=solver,
            trace=trace,
            video=video,
            depth_video=depth_video,
            recording_failures=recording_failures,
            video_options={"width": video_size[0], "height": video_size[1], "fps": video_fps},
        )
        try:
            for detail in episode_reports:
                details.append(detail)
                if progress is not None:
                    progress.update(1)
        except KeyboardInterrupt as interrupt:
            stopped_by = _signal_name(interrupt)
            details += _finished_after(episode_reports, interrupt)
        except TaskNotExecutable as error:
            click.echo(f"{task}: {error}", err=True)
            sys.exit(1)
        finally:
            if progress is not None:
                progress.render_finish()
    details.sort(key=lambda e: e["seed"])
    if details:
        _report(spec.task, details, as_json, stopped_by)
    for option, path in (("--video", video), ("--depth-video", depth_video)):
        if option in recording_failures:  # after the results: a failed video never costs them
            click.echo(recording_failures[option], err=True)
        elif path is not None and path.is_file() and path.stat().st_size > 0 and not as_json:
            click.echo(f"{option.removeprefix('--').replace('-', ' ')}: {path}")
    if stopped_by is not None:
        click.echo(f"{spec.task}: interrupted by {stopped_by} after {len(details)} of {episodes} episode(s)", err=True)
        sys.exit(128 + signal.Signals[stopped_by])  # what a shell reports for a process the signal killed
    if recording_failures or not details:
        sys.exit(1)


def _report(task: str, details: list[dict], as_json: bool, stopped_by: str | None) -> None:
    n = len(details)
    report = {
        "task": task,
        "episodes": n,
        "success_rate": sum(e["success"] for e in details) / n,
        "mean_return": sum(e["return"] for e in details) / n,
        "fall_rate": sum(e["fell"] for e in details) / n,
        "interrupted": stopped_by,
        "episodes_detail": details,
    }
    if as_json:
        click.echo(json.dumps(report, indent=2))
        return
    click.echo(f"{'seed':>6} {'success':>8} {'return':>9} {'stages':>7} {'sim s':>7} {'wall s':>7}  reason")
    for e in details:
        click.echo(
            f"{e['seed']:>6} {'yes' if e['success'] else 'no':>8} {e['return']:>9.3f} "
            f"{e['stages_completed']:>7} {e['sim_time_s']:>7.2f} {e['wall_time_s']:>7.2f}  "
            f"{e['terminated_reason']}"
        )
    for e in details:
        if "trace" in e:
            click.echo(f"\nseed {e['seed']}:")
            for stage in e["trace"]:
                click.echo(format_stage_trace(stage))
    click.echo(
        f"{report['task']}: success {report['success_rate']:.0%} over {n} episode(s), "
        f"mean return {report['mean_return']:.3f}, falls {report['fall_rate']:.0%}"
    )


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C raises KeyboardInterrupt, so both stop a run the same way."""


def _signal_name(interrupt: KeyboardInterrupt) -> str:
    return "SIGTERM" if isinstance(interrupt, Terminated) else "SIGINT"


@contextlib.contextmanager
def _sigterm_interrupts() -> Iterator[None]:
    """Within: SIGTERM raises Terminated (in the main thread; elsewhere signals cannot be handled)."""
    if not _in_main_thread():
        yield
        return

    def terminated(signum, frame):
        raise Terminated()

    previous = signal.signal(signal.SIGTERM, terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _finished_after(episode_reports: Generator[dict, None, None], interrupt: KeyboardInterrupt) -> list[dict]:
    """The episodes that finished but were not yet taken from `run_episodes` when `interrupt` came.

    The interrupt may have been raised in the loop taking them rather than inside the generator:
    thrown in, the generator yields what is ready and raises it again (nothing when it already has).
    """
    ready = []
    try:
        ready.append(episode_reports.throw(interrupt))
        ready.extend(episode_reports)
    except KeyboardInterrupt:
        pass
    return ready


def _size(value: str) -> tuple[int, int]:
    width, _, height = value.lower().partition("x")
    if not (width.isdigit() and height.isdigit() and int(width) > 0 and int(height) > 0):
        raise click.BadParameter(f"{value!r}: use WxH, e.g. 320x240")
    return int(width), int(height)


def _check_writable(option: str, path: Path, inputs: tuple[Path, ...]) -> None:
    """Before anything runs: a video over an input, or where it cannot be written, is a one-line error."""
    from locoman.cli.task_commands import check_output
    from locoman.sim.video import check_writable

    check_output(path, option=option, inputs=inputs)
    try:
        check_writable(path)
    except OSError as error:
        raise click.ClickException(f"{option} {path}: cannot write it ({error.strerror or error})") from None


def format_stage_trace(stage: dict) -> str:
    """One stage of `--trace` as text: a header line, then indented details."""
    lines = [
        f"  {stage['start_s']:7.2f}-{stage['end_s']:7.2f} s  {stage['stage']}: {stage['done_by']}"
        + (f" -> {stage['next_stage']}" if stage["next_stage"] else "")
    ]
    if stage["action"] is not None:
        lines.append(f"      action   {stage['action']}")
    if stage["targets"]:
        lines.append("      targets  " + ", ".join(f"{k}={v}" for k, v in stage["targets"].items()))
    for leaf in stage["done"]:
        measured = f" ({leaf['measured']})" if leaf["measured"] else ""
        lines.append(f"      done     {leaf['predicate']}: {'true' if leaf['holds'] else 'false'}{measured}")
    for contact in stage["contacts"]:
        lines.append(f"      contact  {contact['a']} - {contact['b']}: {contact['force_n']:.1f} N")
    for name, state in stage["props"].items():
        lines.append(f"      prop     {name}: " + ", ".join(f"{k}={v}" for k, v in state.items()))
    return "\n".join(lines)


def default_jobs() -> int:
    """The cores this process may run on."""
    return usable_cores()


def run_episodes(
    task: Path,
    seeds,
    policy: str = "zero",
    jobs: int = 1,
    *,
    randomize: bool = True,
    solver: str = "kinematics",
    trace: bool = False,
    video: Path | None = None,
    depth_video: Path | None = None,
    video_options: dict | None = None,
    recording_failures: dict[str, str] | None = None,
) -> Generator[dict, None, None]:
    """The report of each episode of TASK (one per seed) as it finishes: sort on "seed" for seed order.

    jobs 1 runs them in this process on one environment. With more, each of `jobs` spawned processes
    builds its own environment and policy once and runs episodes by seed; an episode's result
    depends only on its seed, so it does not matter which process ran it. The first episode, when
    it is recorded (`video`, `depth_video`), runs in this process while jobs - 1 processes run the
    rest; `video_options` go to its `VideoRecorder` (width, height, fps). A recording that fails does
    not stop the episode: its one-line reason goes into `recording_failures` under the option's name
    (--video, --depth-video; without the dict, on stderr). On Ctrl-C (KeyboardInterrupt; `Terminated`
    for SIGTERM) the episodes finished so far are yielded, the worker processes are terminated and
    the interrupt is raised again (a video being recorded is closed: a valid, shorter file).
    """
    seeds = list(seeds)
    recorded = video is not None or depth_video is not None
    if recorded:
        os.environ.setdefault("MUJOCO_GL", "egl")  # before MuJoCo is imported; the pool inherits it
    if jobs == 1 or len(seeds) == 1:
        env = _episode_env(task, randomize, solver, trace)
        act = _policy(policy)
        for index, seed in enumerate(seeds):
            if index == 0 and recorded:
                yield _recorded_episode(env, seed, act, video, depth_video, video_options, recording_failures)
            else:
                yield _episode(env, seed, act)
        return
    in_pool = seeds[1:] if recorded else seeds
    workers = min(len(in_pool), max(1, jobs - recorded))
    # spawn: a fresh interpreter per worker (fork would copy MuJoCo/PlaCo state and threads); Ctrl-C
    # is the main process's to handle.
    with children_ignore_interrupts():
        pool = multiprocessing.get_context("spawn").Pool(
            workers, _start_worker, (str(task), policy, randomize, solver, trace)
        )
    with pool:  # leaving it terminates the workers, also on an interrupt
        finished = pool.imap_unordered(_worker_episode, in_pool)
        try:
            if recorded:
                env = _episode_env(task, randomize, solver, trace)
                yield _recorded_episode(
                    env, seeds[0], _policy(policy), video, depth_video, video_options, recording_failures
                )
            yield from finished
        except KeyboardInterrupt:
            yield from _ready(finished)
            raise


def _ready(finished) -> Iterator[dict]:
    """The results a pool has already delivered, without waiting for the others."""
    while True:
        try:
            yield finished.next(timeout=0)
        except (StopIteration, multiprocessing.TimeoutError):
            return


_worker: dict = {}  # a pool process's task, policy and (once built) its environment


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def _start_worker(task: str, policy: str, randomize: bool, solver: str, trace: bool = False) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # also in a worker the pool starts later, to replace one
    _worker.update(task=Path(task), policy=policy, randomize=randomize, solver=solver, trace=trace)


def _worker_episode(seed: int) -> dict:
    # built at the first episode, not in the initializer: a pool restarts failing initializers forever
    if "env" not in _worker:
        _worker["env"] = _episode_env(_worker["task"], _worker["randomize"], _worker["solver"], _worker["trace"])
    return _episode(_worker["env"], seed, _policy(_worker["policy"]))


def _episode_env(task: Path, randomize: bool, solver: str, trace: bool = False):
    from locoman.env.gym_env import make_env

    return make_env(task, randomize=randomize, solver=solver, trace=trace)


@functools.lru_cache(maxsize=4)  # loaded once per process, whoever asks first
def _policy(policy: str):
    """The action function: None for the default FSM, else a trained policy."""
    if policy == "zero":
        return None
    path = Path(policy)
    if not path.exists():
        raise click.UsageError(
            f"--policy {policy!r}: not 'zero', a shipped policy (`locoman tasks`) or a run directory or checkpoint"
        )
    try:
        from locoman.rl.policy import load_policy

        return load_policy(path)
    except (ValueError, OSError, KeyError) as error:
        raise click.UsageError(f"--policy: {error}") from None  # the error names the file


def _recorded_episode(
    env,
    seed: int,
    act,
    video: Path | None,
    depth_video: Path | None,
    video_options: dict | None = None,
    recording_failures: dict[str, str] | None = None,
) -> dict:
    from locoman.sim.video import DepthVideoRecorder, VideoRecorder

    recorders = {}
    if video is not None:
        recorders["--video"] = VideoRecorder(video, **(video_options or {}))
    if depth_video is not None:
        recorders["--depth-video"] = DepthVideoRecorder(depth_video, env)
    failed: dict[str, Exception] = {}

    def capture(runner) -> None:
        for option, recorder in recorders.items():
            if option not in failed:
                try:
                    recorder.capture(runner)
                except Exception as error:  # noqa: BLE001 - a video must not cost the episode (e.g. no OpenGL context)
                    failed[option] = error

    env.runner.on_tick = capture
    try:
        return _episode(env, seed, act)
    finally:
        env.runner.on_tick = None
        for option, recorder in recorders.items():  # also on Ctrl-C: the frames so far make a valid file
            try:
                recorder.close()
            except Exception as error:  # noqa: BLE001 - reported below, as a failed capture is
                failed.setdefault(option, error)
        for option, failure in failed.items():
            reason = (str(failure).strip().splitlines() or [type(failure).__name__])[0]
            message = (
                f"{option} {recorders[option].path}: recording stopped after "
                f"{recorders[option].frames_written} frame(s): {reason}"
            )
            if recording_failures is None:
                click.echo(message, err=True)
            else:
                recording_failures[option] = message


def _episode(env, seed: int, act) -> dict:
    import time

    import numpy as np

    started = time.perf_counter()
    obs, info = env.reset(seed=seed)
    total, stages, done = 0.0, 0, False
    trace = []
    while not done:
        action = np.zeros(env.action_space.shape, np.float32) if act is None else act(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
        stages += info["done_by"].completed
        done = terminated or truncated
        if "trace" in info:
            trace.append(info["trace"])
    reason = "success" if info["success"] else (info["failure_reason"] or str(info["done_by"]))
    report = {
        "seed": seed,
        "success": bool(info["success"]),
        "return": round(total, 6),
        "stages_completed": stages,
        "terminated_reason": reason,
        "sim_time_s": round(info["sim_time_s"], 4),
        "wall_time_s": round(time.perf_counter() - started, 4),
        "fell": bool(info["fell"]),
    }
    if trace:
        report["trace"] = trace
    return report


COMMANDS = [run]
