"""`locoman run`: episodes of a task's FSM in physics."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import click


@click.command()
@click.argument("task", type=click.Path(path_type=Path))
@click.option("--episodes", default=1, show_default=True, type=click.IntRange(min=1), help="Episodes to run.")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0),
              help="Seed of the first episode; episode i uses seed + i.")
@click.option("--policy", default="zero", show_default=True,
              help="'zero': the default FSM (every action 0, the paper's method 4).")
@click.option("--no-randomize", is_flag=True, help="Use the file's parameters, not the randomize ranges.")
@click.option("--solver", type=click.Choice(["kinematics", "dynamics"]), default="kinematics", show_default=True,
              help="Whole-body QP: PlaCo's KinematicsSolver or DynamicsSolver (docs/controller.md).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@click.option("--video", type=click.Path(dir_okay=False, path_type=Path),
              help="Render the first episode to an .mp4 or .gif (a camera following the robot).")
def run(task: Path, episodes: int, seed: int, policy: str, no_randomize: bool, solver: str,
        as_json: bool, video: Path | None) -> None:
    """Run episodes of TASK in physics and report success, return and falls."""
    from locoman.spec.check import check_file

    if not task.exists():
        raise click.UsageError(f"no such file: {task}")
    if policy != "zero":
        raise click.UsageError("--policy: only 'zero' (the default FSM) runs today; trained policies need "
                               "the task environment, which is not available yet")
    if video is not None and video.suffix.lower() not in (".mp4", ".gif"):
        raise click.UsageError(f"--video {video.name!r}: use an .mp4 or .gif file")
    result = check_file(task)
    if not result.ok:
        for problem in result.problems:
            click.echo(str(problem), err=True)
        click.echo(f"{task}: invalid; nothing run", err=True)
        sys.exit(1)
    if video is not None:
        os.environ.setdefault("MUJOCO_GL", "egl")
    from locoman.env.episode import TaskNotExecutable, TaskRunner

    recorder = None
    try:
        runner = TaskRunner(result.spec, solver=solver, randomize=not no_randomize)
    except TaskNotExecutable as error:
        click.echo(f"{task}: {error}", err=True)
        sys.exit(1)
    details = []
    progress = click.progressbar(length=episodes, label=f"{result.spec.task}", file=sys.stderr,
                                 show_pos=True) if not as_json else None
    try:
        for index in range(episodes):
            if video is not None and index == 0:
                from locoman.sim.video import VideoRecorder

                recorder = VideoRecorder(video)
                runner.on_tick = recorder.capture
            episode = runner.run_episode(seed + index)
            if recorder is not None:
                runner.on_tick = None
                recorder.close()
                recorder = None
            details.append(episode)
            if progress is not None:
                progress.update(1)
    except KeyboardInterrupt:
        click.echo("interrupted: reporting the finished episodes", err=True)
    finally:
        if recorder is not None:
            recorder.close()
        if progress is not None:
            progress.render_finish()
    if not details:
        sys.exit(1)
    report = {
        "task": result.spec.task,
        "episodes": len(details),
        "success_rate": sum(e.success for e in details) / len(details),
        "mean_return": sum(e.episode_return for e in details) / len(details),
        "fall_rate": sum(e.terminated_reason.startswith("fell") or e.terminated_reason.startswith("fall")
                         for e in details) / len(details),
        "episodes_detail": [e.to_dict() for e in details],
    }
    if as_json:
        click.echo(json.dumps(report, indent=2))
        return
    click.echo(f"{'seed':>6} {'success':>8} {'return':>9} {'stages':>7} {'sim s':>7} {'wall s':>7}  reason")
    for e in details:
        click.echo(f"{e.seed:>6} {'yes' if e.success else 'no':>8} {e.episode_return:>9.3f} {e.stages_completed:>7} "
                   f"{e.sim_time_s:>7.2f} {e.wall_time_s:>7.2f}  {e.terminated_reason}")
    click.echo(f"{report['task']}: success {report['success_rate']:.0%} over {report['episodes']} episode(s), "
               f"mean return {report['mean_return']:.3f}, falls {report['fall_rate']:.0%}")
    if video is not None:
        click.echo(f"video: {video}")


COMMANDS = [run]
