"""`locoman train` and `locoman eval`: thin shells over locoman.rl (torch imported inside).

Exit codes: 0 ok, 1 the run failed (or was interrupted: resume it with --resume), 2 usage error
(bad target or --config, a run directory that is in use, foreign, or has nothing to resume).
Errors are one line on stderr, never a traceback.
"""

from __future__ import annotations

import contextlib
import json
import signal
import sys
from pathlib import Path
from typing import NoReturn

import click

from locoman.spec.training import TrainingConfigError, TrainingSpec, apply_overrides, validate_training


def _fail(message: str, code: int) -> NoReturn:
    lines = str(message).strip().splitlines() or ["failed"]
    click.echo(f"error: {lines[0]}", err=True)  # one line, whatever a lower layer wrote
    sys.exit(code)


def _warn(message: str) -> None:
    click.echo(message, err=True)


def _duration(seconds: float) -> str:
    seconds = round(seconds)
    hours, rest = divmod(seconds, 3600)
    return f"{hours}h{rest // 60:02d}m" if hours else f"{rest // 60}m{rest % 60:02d}s"


class _ProgressLine:
    """One status line on stderr: rewritten in place on a terminal, every 30 s otherwise."""

    def __init__(self) -> None:
        self.tty = sys.stderr.isatty()
        self._last = 0.0

    def __call__(self, progress) -> None:
        import time

        gain = "--" if progress.episode_gain is None else f"{progress.episode_gain:.1f}"
        success = "--" if progress.success_rate is None else f"{100 * progress.success_rate:.0f}%"
        evaluation = "--" if progress.eval_return is None else f"{progress.eval_return:.1f}"
        eval_success = "" if progress.eval_success is None else f" ({100 * progress.eval_success:.0f}%)"
        eta = "--" if progress.eta_s is None else _duration(progress.eta_s)
        line = (
            f"env {progress.env_steps}/{progress.total_steps} ({progress.env_steps_per_s:.1f}/s) | "
            f"learner {progress.learner_steps} ({progress.learner_steps_per_s:.1f}/s) | "
            f"episode gain {gain} | success {success} | eval {evaluation}{eval_success} | "
            f"{_duration(progress.elapsed_s)} elapsed, ETA {eta}"
        )
        if self.tty:
            click.echo("\r" + line.ljust(150), err=True, nl=False)
        elif time.monotonic() - self._last >= 30 or progress.env_steps >= progress.total_steps:
            self._last = time.monotonic()
            click.echo(line, err=True)

    def close(self) -> None:
        if self.tty:
            click.echo("", err=True)


def _shipped(target: str) -> str:
    """A task-file TARGET that names a shipped task (`door_opening`) as that file's path."""
    from locoman.paths import resolve_task

    return target if target.startswith("gym:") else str(resolve_task(target))


def _task(target: str):
    """The validated task of a task-file TARGET (its first problem as one line), None for gym: or a missing file."""
    from locoman.rl.envs import is_task_file

    if not is_task_file(target) or not Path(target).is_file():
        return None  # make_env says what is wrong
    from locoman.spec.check import TaskFileError, load_task

    try:
        return load_task(target)
    except TaskFileError as error:
        more = f" (and {len(error.problems) - 1} more: locoman validate {target})" if len(error.problems) > 1 else ""
        raise TrainingConfigError(f"{error.problems[0]}{more}") from None


def _base_spec(target: str) -> TrainingSpec:
    """The task file's `training:` section (when the task language provides it), else the defaults."""
    training = getattr(_task(target), "training", None)
    return training if isinstance(training, TrainingSpec) else TrainingSpec()


DEFAULT_STEPS = 100_000  # without a training.steps budget


class _Interrupts:
    """SIGINT and SIGTERM during a run. The first stops it: a checkpoint, then exit 1. A second says
    it is stopping; a third stops at once without that checkpoint (the previous one stays), exit 1.
    Later ones are ignored, so no signal turns the exit into a traceback or 130."""

    def __init__(self, resume_command: str):
        self.resume_command = resume_command
        self.count = 0

    def __call__(self, signum, frame):
        self.count += 1
        if self.count == 1:
            raise KeyboardInterrupt
        if self.count == 2:
            click.echo("\nstopping: writing a checkpoint (interrupt once more to stop without it)", err=True)
        elif self.count == 3:  # a checkpoint being written is a temporary file: the newest complete one stays
            click.echo(
                f"\nerror: interrupted again: stopped at once (the newest complete checkpoint stays); "
                f"continue with: {self.resume_command}",
                err=True,
            )
            raise SystemExit(1)


@click.command()
@click.argument("target")
@click.option(
    "--steps",
    type=click.IntRange(min=1),
    default=None,
    help="Environment steps in total [default: the resumed run's, else training.steps, else 100000].",
)
@click.option(
    "--actors",
    type=click.IntRange(min=0),
    default=None,
    help="Actor processes K (0: in the learner process) [default: number of cores].",
)
@click.option(
    "--backend",
    type=click.Choice(["local", "ray"]),
    default=None,
    help="Where the actors run: processes here, or Ray actors [default: the resumed run's, else local].",
)
@click.option(
    "--address",
    default=None,
    metavar="ADDR",
    help="The Ray cluster of --backend ray (host:port of `ray start --head`, or auto) "
    "[default: the resumed run's, else a Ray instance started for the run].",
)
@click.option("--seed", type=click.IntRange(min=0), default=None, help="Seed (overrides training.seed).")
@click.option(
    "--out",
    "out",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Run directory [default: runs/<target>].",
)
@click.option("--resume", is_flag=True, help="Continue the run in --out from its latest complete checkpoint.")
@click.option(
    "--config",
    "overrides",
    multiple=True,
    metavar="KEY=VALUE",
    help="Override a training setting, e.g. replay.priority=td (repeatable).",
)
def train(
    target: str,
    steps: int | None,
    actors: int | None,
    backend: str | None,
    address: str | None,
    seed: int | None,
    out: Path | None,
    resume: bool,
    overrides: tuple[str, ...],
) -> None:
    """Train D4PG on TARGET: a task file or gym:ENV_ID (a Gymnasium task with a Box action)."""
    out = out or Path("runs") / target.replace("gym:", "gym-").replace("/", "_")
    target = _shipped(target)
    try:
        from locoman.rl.envs import TargetError, check_fits, make_env
        from locoman.rl.learner import learner_device
        from locoman.rl.train import BackendError, TrainingError, check_backend, open_run_dir, read_run_config
        from locoman.rl.train import train as run_training
    except ImportError as error:
        _fail(f"training needs torch and gymnasium: {error}", 1)
    with contextlib.ExitStack() as held:  # the run directory's lock, held until the command ends
        try:
            base = _base_spec(target)  # an invalid task file is its first problem, before any environment
            probe = make_env(target)  # a bad TARGET is a usage error, before any process starts
            if resume:
                held.enter_context(open_run_dir(out, resume=True))
                config = read_run_config(out)
                if config["target"] != target:
                    _fail(f"--resume: {out} trains {config['target']}, not {target}", 2)
                try:
                    spec = validate_training(config["training"])
                except TrainingConfigError as error:
                    _fail(f"--resume: {out / 'config.json'} holds invalid training settings ({error})", 2)
                steps = steps or config["steps"]
                actors = config["actors"] if actors is None else actors
                if backend is None:  # the run's own backend, and its cluster unless another is named
                    backend = config.get("backend") or "local"
                    address = config.get("address") if address is None and backend == "ray" else address
            else:
                spec = base
            if seed is not None:
                overrides = (*overrides, f"seed={seed}")
            stored = spec
            spec = apply_overrides(spec, list(overrides))
            steps = steps or spec.steps or DEFAULT_STEPS
            try:
                check_fits(spec, probe, target)
            finally:
                probe.close()
            if resume and (
                spec.network != stored.network or spec.atoms != stored.atoms or spec.support() != stored.support()
            ):
                _fail(
                    "--resume: the networks and the critic support of a run cannot change (network.*, atoms, "
                    "v_min, v_max, reward_bounds); start a new run with another --out",
                    2,
                )
            backend = backend or "local"
            check_backend(backend, spec.actors if actors is None else actors, address)  # e.g. is Ray installed?
            learner_device(spec.device)  # e.g. cuda on a machine without it
            if not resume:
                held.enter_context(open_run_dir(out, resume=False))
        except (TrainingConfigError, TargetError, TrainingError) as error:
            _fail(str(error), 2)
        except ValueError as error:  # e.g. a task the environment cannot build
            _fail(f"{target}: {error}", 2)
        interrupts = _Interrupts(f"locoman train {target} --out {out} --resume")
        previous = {number: signal.signal(number, interrupts) for number in (signal.SIGINT, signal.SIGTERM)}
        progress = _ProgressLine()
        code, message = 0, ""
        try:
            summary = run_training(
                target,
                out,
                steps,
                spec,
                actors=actors,
                resume=resume,
                report=progress,
                warn=_warn,
                backend="ray" if backend == "ray" else "local",
                address=address,
            )
        except KeyboardInterrupt:
            code, message = 1, f"interrupted; continue with: {interrupts.resume_command}"
            if not (out / "config.json").is_file():  # before the run began (e.g. while Ray started)
                code, message = 1, "interrupted before the run began; nothing was written"
        except TrainingError as error:  # refusals of the run directory or the backend are usage errors
            from locoman.rl.train import ClusterLostError, RunDirError

            code, message = (2 if isinstance(error, RunDirError | BackendError) else 1), str(error)
            if isinstance(error, ClusterLostError):  # the recorded cluster may be gone for good
                other = f" (with --address of a running cluster if {address} is gone)" if address else ""
                message = f"{message}; continue with: {interrupts.resume_command}{other}"
        except TargetError as error:
            code, message = 1, str(error)
        except Exception as error:  # noqa: BLE001 - one line, never a traceback
            code, message = (
                1,
                f"training failed: {type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''}",
            )
        finally:  # after an interrupt, later ones are ignored while this exits (no traceback, no 130)
            for number, handler in previous.items():
                signal.signal(number, handler if interrupts.count == 0 else signal.SIG_IGN)
    progress.close()
    if code:
        _fail(message, code)
    click.echo(json.dumps({"run_dir": str(out), **summary}))


@click.command("eval")
@click.argument("target")
@click.argument("run", metavar="RUN_DIR_OR_CHECKPOINT", type=click.Path(path_type=Path))
@click.option("--episodes", type=click.IntRange(min=1), default=10, show_default=True, help="Evaluation episodes.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Seed of the first episode.")
@click.option(
    "--checkpoint",
    "which",
    type=click.Choice(["best", "latest"]),
    default="best",
    show_default=True,
    help="Which checkpoint of a run directory.",
)
@click.option(
    "--json", "as_json", is_flag=True, help="Print mean_return, success_rate and per-episode returns as JSON."
)
def eval_(target: str, run: Path, episodes: int, seed: int, which: str, as_json: bool) -> None:
    """Evaluate a trained policy deterministically (no exploration noise) on TARGET."""
    from locoman.paths import resolve_policy

    target, run = _shipped(target), resolve_policy(run)
    try:
        from locoman.rl.actor import evaluate
        from locoman.rl.checkpoint import CheckpointError
        from locoman.rl.envs import TargetError, make_env, observation_layout
        from locoman.rl.policy import ObservationMismatch, load_policy
    except ImportError as error:
        _fail(f"evaluation needs torch and gymnasium: {error}", 1)
    try:
        task = _task(target)  # an invalid task file is its first problem
        policy = load_policy(run, which=which)
        if task is not None:
            policy.check_task(task)  # in the task file's words, before an environment is built
    except (CheckpointError, TrainingConfigError, ObservationMismatch) as error:
        _fail(str(error), 2)
    except Exception as error:  # noqa: BLE001 - e.g. an unreadable file
        _fail(f"{run}: cannot load the policy ({type(error).__name__}: {str(error).strip()})", 2)
    try:
        env = make_env(target)
    except TargetError as error:
        _fail(str(error), 2)
    except ValueError as error:  # e.g. a task the environment cannot build
        _fail(f"{target}: {error}", 2)
    try:
        policy.check_layout(observation_layout(env.observation_space))
    except ValueError as error:  # the policy of another environment
        env.close()
        _fail(str(error), 2)
    try:
        result = evaluate(policy.network, env, episodes, seed)
        assert result is not None  # only a stop event ends an evaluation early
    except Exception as error:  # noqa: BLE001
        _fail(f"evaluation failed: {type(error).__name__}: {error}", 1)
    finally:
        env.close()
    if as_json:
        click.echo(json.dumps(result))
    else:
        success = "" if result["success_rate"] is None else f", success rate {100 * result['success_rate']:.0f}%"
        click.echo(f"mean return {result['mean_return']:.2f} over {episodes} episodes{success}")


COMMANDS = [train, eval_]
