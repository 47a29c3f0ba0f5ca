"""A D4PG training run: K actors, the learner loop, evaluation, checkpoints, resume.

`train(target, run_dir, steps, spec, ...)` is what `locoman train` calls. The learner loop lives in
this (the main) process; the actors run where the backend puts them (`locoman.rl.actor_pool`):
`spawn`ed processes on this machine (`--backend local`) or Ray actors on a cluster (`--backend
ray`, `locoman.rl.ray_actors`). Either way they receive the policy weights every
`actor_update_period` learner steps and send back N-step transitions; a dead actor is restarted
with a new seed, and one that keeps dying stops the run with its error.

Rate limiting (samples per insert): the learner may take step L+1 only when the environment steps
received R satisfy L * batch / spi <= R - min_replay; actors may start a step only while the steps
started E < min_replay + L * batch / spi + buffer. So the ratio of learner steps to environment
steps is the configured one on any machine, and only the small buffer depends on timing.

Resume: the newest verified checkpoint restores networks, targets, optimiser, replay table (when
saved), counters and RNGs; episodes in progress at the kill are lost and their steps redone.

The run directory: `open_run_dir` holds an OS lock (flock on RUN_DIR/lock) for the run's life,
refuses a directory that is neither empty nor a locoman run, and a fresh run where one exists;
a resume refuses to restart a run that has records but no usable checkpoint (docs/training.md,
"Run directories").
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import torch

from locoman import __version__, usable_cores
from locoman.rl import checkpoint
from locoman.rl.actor import ActorLoop, Episode, RateLimit, aux_size, aux_stages, evaluate, stage_alphas
from locoman.rl.actor_pool import (
    EVAL_SEED_OFFSET,
    MAX_RESTARTS,
    ActorPool,
    BackendError,
    ClusterLostError,
    LocalActorPool,
    TrainingError,
    actor_seed,
)
from locoman.rl.envs import check_fits, make_env, observation_layout
from locoman.rl.learner import D4PGLearner, to_tensors, tune_malloc
from locoman.rl.metrics import MetricsLog, read_metrics
from locoman.rl.networks import Policy
from locoman.rl.policy import policy_meta
from locoman.rl.replay import Replay, Transition
from locoman.spec.training import TrainingSpec

if TYPE_CHECKING:
    from locoman.rl.ray_actors import RayCluster

Backend = Literal["local", "ray"]
BACKENDS: tuple[Backend, ...] = ("local", "ray")


def default_actors() -> int:
    return usable_cores()


@dataclass
class Progress:
    env_steps: int
    total_steps: int
    learner_steps: int
    env_steps_per_s: float
    learner_steps_per_s: float
    episode_gain: float | None  # mean return of the last 20 exploring episodes
    success_rate: float | None
    eval_return: float | None
    elapsed_s: float = 0.0  # training time so far, summed over resumed sessions
    eta_s: float | None = None  # at the environment-step rate of the whole session so far
    eval_success: float | None = None


@dataclass
class _State:
    learner_steps: int = 0
    env_steps: int = 0  # environment steps whose data reached the learner (R)
    episodes: int = 0
    best_return: float | None = None
    last_eval: float | None = None
    last_eval_success: float | None = None
    last_eval_step: int = -1  # learner step of the weights last evaluated
    elapsed: float = 0.0
    generations: list[int] = field(default_factory=list)


class RunDirError(TrainingError):
    """The run directory cannot be used as asked (in use, foreign, nothing to resume): a usage error (exit 2)."""


LOCK = "lock"  # RUN_DIR/lock: flock'ed for the run's life; holds the owner's pid, host and start time
RUN_KEYS = {"target": str, "steps": int, "actors": int, "training": dict}  # what makes config.json locoman's
_held: dict[Path, int] = {}  # the run directories this process holds the lock of, and the lock's descriptor


def read_run_config(run_dir: Path) -> dict[str, Any]:
    """A run directory's config.json, checked to be one that `write_run_config` wrote."""
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise RunDirError(f"{run_dir}: not a locoman run directory (no config.json)")
    try:
        config = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise RunDirError(f"{path}: unreadable ({error})") from None
    wrong = [
        key for key, kind in RUN_KEYS.items() if not isinstance(config, dict) or not isinstance(config.get(key), kind)
    ]
    if wrong:
        raise RunDirError(f"{run_dir}: not a locoman run directory (its config.json lacks or mistypes {wrong})")
    return config


def _check_run_dir(run_dir: Path, resume: bool) -> None:
    if resume:
        read_run_config(run_dir)
        return
    if not run_dir.exists():
        return
    if not run_dir.is_dir():
        raise RunDirError(f"{run_dir}: not a directory")
    entries = sorted(entry.name for entry in run_dir.iterdir() if entry.name != LOCK)
    if not entries:
        return
    try:
        read_run_config(run_dir)
    except RunDirError:
        shown = ", ".join(entries[:4]) + (f" and {len(entries) - 4} more" if len(entries) > 4 else "")
        raise RunDirError(
            f"{run_dir} is not empty ({shown}) and not a locoman run: neither a new run nor --resume "
            "may use it; choose a new or empty --out"
        ) from None
    raise RunDirError(f"{run_dir} already holds a run: continue it with --resume, or choose another --out")


@contextmanager
def open_run_dir(run_dir: Path, resume: bool) -> Iterator[Path]:
    """Hold the run directory for a run: checked, then locked (flock) until the block ends.

    A fresh run needs `run_dir` absent or empty (it is created); a resume needs a locoman run. The
    lock is the kernel's: it goes with the process that holds it, so the lock of a killed run is
    free and the next run takes it. Nested use in the process that holds it only checks again.
    """
    run_dir = Path(run_dir)
    key = run_dir.resolve()
    try:
        _check_run_dir(run_dir, resume)  # before the lock file is created: a foreign directory stays untouched
    except RunDirError:
        owner = None if key in _held else _lock_owner(run_dir)
        if owner is not None:  # a run that is starting, or running: say that, not what it looks like
            raise RunDirError(f"{run_dir} is in use by another run ({owner}); wait for it to end or stop it") from None
        raise
    if key in _held:
        yield run_dir
        return
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        descriptor = os.open(run_dir / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as error:
        raise RunDirError(f"{run_dir}: cannot lock it ({error.strerror or error})") from None
    try:
        fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        owner = _owner(os.pread(descriptor, 4096, 0))
        os.close(descriptor)
        raise RunDirError(f"{run_dir} is in use by another run ({owner}); wait for it to end or stop it") from None
    os.ftruncate(descriptor, 0)
    os.pwrite(
        descriptor,
        json.dumps(
            {"pid": os.getpid(), "host": socket.gethostname(), "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        ).encode(),
        0,
    )
    _held[key] = descriptor
    try:
        _check_run_dir(run_dir, resume)  # again under the lock: another run may have begun meanwhile
        yield run_dir
    finally:
        del _held[key]
        os.close(descriptor)  # releases the lock


def _owner(text: bytes) -> str:
    try:
        owner = json.loads(text)
        return f"pid {owner['pid']} on {owner['host']}, started {owner['started']}"
    except (ValueError, KeyError, TypeError):
        return "its owner has not said who it is yet"


def _lock_owner(run_dir: Path) -> str | None:
    """Who holds the lock of `run_dir` now, or None when nobody does (nothing is created)."""
    try:
        descriptor = os.open(Path(run_dir) / LOCK, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(descriptor, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:
        return _owner(os.pread(descriptor, 4096, 0))
    else:
        return None
    finally:
        os.close(descriptor)  # a shared lock taken here goes with it


class Trainer:
    """The learner's side of a run: learner, replay, evaluation, checkpoints; the host of an `ActorPool`.

    `cluster`: the Ray cluster of `--backend ray` (its actors are Ray actors), None for local actors.
    """

    def __init__(
        self,
        target: str,
        run_dir: Path,
        total_steps: int,
        spec: TrainingSpec,
        actors: int,
        resume: bool = False,
        report: Callable[[Progress], None] | None = None,
        warn: Callable[[str], None] | None = None,
        cluster: RayCluster | None = None,
    ):
        self.target, self.run_dir, self.total_steps, self.spec = target, Path(run_dir), total_steps, spec
        self.actors, self.report, self.cluster = actors, report, cluster
        self.warn = warn or (lambda message: None)
        tune_malloc()
        if actors > 0:  # the actors here take a core each; more learner threads than free cores only spin
            here = actors if cluster is None else min(actors, cluster.cpus_here)
            torch.set_num_threads(max(1, default_actors() - here))
        self.eval_env = make_env(target)
        self.layout = observation_layout(self.eval_env.observation_space)
        self.action_space = self.eval_env.action_space
        check_fits(spec, self.eval_env, target)
        self.aux_size, self.aux_stages = aux_size(self.eval_env, spec), aux_stages(self.eval_env, spec)
        self.learner = D4PGLearner(
            self.layout,
            self.action_space.shape[0],
            spec,
            aux_size=self.aux_size,
            aux_stages=self.aux_stages,
            stage_alpha=stage_alphas(self.eval_env, spec),
        )
        self.replay = Replay(spec.replay, seed=spec.seed)
        self.limit = RateLimit(spec, actors)
        self.state = _State(generations=[0] * max(1, actors))
        self.episode_returns: deque[float] = deque(maxlen=20)
        self.episode_successes: deque[bool] = deque(maxlen=20)
        try:
            resume_step = self._restore() if resume else None  # a refusal comes before anything is written
            backend: Backend = "local" if cluster is None else "ray"
            address = None if cluster is None else cluster.address
            write_run_config(self.run_dir, target, total_steps, actors, spec, backend, address)
            self.metrics = MetricsLog(self.run_dir, resume_step=resume_step)
        except BaseException:
            self.eval_env.close()
            raise
        self._session_start = time.monotonic()
        self._session_env_start = self.state.env_steps
        self._normalization_fitted = resume_step is not None and resume_step > 0
        self._last_report = (0.0, self.state.env_steps, self.state.learner_steps)
        self._rates = (0.0, 0.0)
        self._saved_step = -1  # the learner step of the checkpoint this session wrote last
        self._pool: ActorPool | None = None  # while actors run

    # -- persistence ------------------------------------------------------------------------------
    def _restore(self) -> int:
        skipped: list[Path] = []
        try:
            payload, replay, info = checkpoint.load_latest(
                self.run_dir, with_replay=True, warn=self.warn, skipped=skipped
            )
        except checkpoint.CheckpointError:
            return self._start_over()
        try:
            self.learner.load_state_dict(payload["learner"])
            counters = payload["counters"]
            self.state.learner_steps = counters["learner_steps"]
            self.state.env_steps = counters["env_steps"]
            self.state.episodes = counters["episodes"]
            self.state.best_return = counters["best_return"]
            self.state.last_eval = counters["last_eval"]
            self.state.last_eval_success = counters.get("last_eval_success")  # absent before 2026-12-25
            self.state.last_eval_step = int(counters.get("last_eval_step", -1))
            self.state.elapsed = counters["elapsed"]
            saved = list(counters["generations"]) + [0] * len(self.state.generations)
            torch.set_rng_state(payload["torch_rng"])
            if replay is not None:
                self.replay.load_state_dict(
                    {k: (v.numpy() if isinstance(v, torch.Tensor) else v) for k, v in replay.items()}
                )
        except (KeyError, TypeError, ValueError, RuntimeError) as error:  # verified, but not this run's kind
            reason = (str(error).strip().splitlines() or [type(error).__name__])[0]
            raise RunDirError(
                f"--resume: checkpoint {info['learner_step']} of {self.run_dir} does not fit this "
                f"run ({type(error).__name__}: {reason}); nothing was changed"
            ) from None
        self.state.generations = [g + 1 for g in saved[: len(self.state.generations)]]  # fresh seeds
        if replay is None:
            self.warn("warning: the checkpoint has no replay table; learning resumes from an empty replay")
        # best.pt may come from the lost work after this checkpoint: it is replaced only when beaten.
        best = checkpoint.best_return(self.run_dir)
        if best is not None and (self.state.best_return is None or best > self.state.best_return):
            self.state.best_return = best
        for sidecar in skipped:  # the damaged newer ones: never loaded again, never counted as kept
            checkpoint.set_aside(sidecar)
            self.warn(
                f"warning: set aside the damaged checkpoint {sidecar.stem} as {sidecar.stem}.*{checkpoint.DAMAGED}"
            )
        return self.state.learner_steps

    def _start_over(self) -> int:
        """A resume with no usable checkpoint: only a run that left nothing behind starts again."""
        records = read_metrics(self.run_dir)
        folder = self.run_dir / "checkpoints"
        files = sorted(path.name for path in folder.iterdir()) if folder.is_dir() else []
        if not records and not files:  # killed before it wrote anything
            self.warn("warning: the run has no checkpoint yet; starting it from the beginning")
            return 0
        held = []
        if records:
            last = max(
                (r["learner_step"] for r in records if isinstance(r, dict) and isinstance(r.get("learner_step"), int)),
                default=0,
            )
            held.append(f"{len(records)} records up to learner step {last}")
        best = checkpoint.best_return(self.run_dir)
        if (folder / "best.pt").is_file():
            held.append("best.pt" + (f" (eval {best:.1f})" if best is not None else ""))
        others = [name for name in files if name not in ("best.pt", "best.json")]
        if others or not held:
            held.append(f"{len(others or files)} file(s) in checkpoints/ (none a usable checkpoint)")
        listed = ", ".join(held[:-1]) + " and " + held[-1] if len(held) > 1 else held[0]
        raise RunDirError(
            f"--resume: {self.run_dir} has no usable checkpoint but holds {listed}; starting over "
            "would replace them, so nothing was changed (start a new run with another --out)"
        )

    def _payload(self) -> dict[str, Any]:
        return {
            "policy_meta": self._policy_meta(),
            "policy": {key: value.cpu() for key, value in self.learner.evaluated_policy().state_dict().items()},
        }

    def save_checkpoint(self) -> None:
        state = self.state
        payload = self._payload()
        payload["learner"] = self.learner.state_dict()
        payload["counters"] = {
            "learner_steps": state.learner_steps,
            "env_steps": state.env_steps,
            "episodes": state.episodes,
            "best_return": state.best_return,
            "last_eval": state.last_eval,
            "last_eval_success": state.last_eval_success,
            "last_eval_step": state.last_eval_step,  # a resumed finished run does not evaluate its policy again
            "elapsed": self._elapsed(),
            "generations": list(state.generations),
        }
        payload["torch_rng"] = torch.get_rng_state()
        payload["spec"] = self.spec.model_dump_json()
        replay = None
        if self.spec.checkpoint_replay:
            replay = {
                k: (torch.from_numpy(np.ascontiguousarray(v)) if isinstance(v, np.ndarray) else v)
                for k, v in self.replay.state_dict().items()
            }
        info = {"env_steps": state.env_steps, "eval_return": state.last_eval, "target": self.target}
        checkpoint.save(self.run_dir, state.learner_steps, payload, replay, info)
        self._saved_step = state.learner_steps
        self._record("checkpoint", step=state.learner_steps)

    # -- bookkeeping ------------------------------------------------------------------------------
    def _elapsed(self) -> float:
        return self.state.elapsed + time.monotonic() - self._session_start

    def _record(self, kind: str, at_step: int | None = None, /, **values: Any) -> None:
        step = self.state.learner_steps if at_step is None else at_step
        self.metrics.write(kind, step, self.state.env_steps, self._elapsed(), **values)

    def _on_episode(self, episode: Episode) -> None:
        self.state.episodes += 1
        self.episode_returns.append(episode.episode_return)
        if episode.success is not None:
            self.episode_successes.append(episode.success)
        self._record(
            "episode",
            actor=episode.actor,
            episode_return=episode.episode_return,
            length=episode.length,
            success=episode.success,
        )

    def _progress(self, force: bool = False) -> None:
        now = time.monotonic()
        then, env_then, learner_then = self._last_report
        if not force and now - then < 1.0:
            return
        if then:
            span = now - then
            self._rates = ((self.state.env_steps - env_then) / span, (self.state.learner_steps - learner_then) / span)
        self._last_report = (now, self.state.env_steps, self.state.learner_steps)
        if self.report is not None:
            session = now - self._session_start
            done = self.state.env_steps - self._session_env_start
            eta = (self.total_steps - self.state.env_steps) * session / done if done > 0 else None
            self.report(
                Progress(
                    self.state.env_steps,
                    self.total_steps,
                    self.state.learner_steps,
                    *self._rates,
                    float(np.mean(self.episode_returns)) if self.episode_returns else None,
                    float(np.mean(self.episode_successes)) if self.episode_successes else None,
                    self.state.last_eval,
                    self._elapsed(),
                    eta,
                    self.state.last_eval_success,
                )
            )

    # -- learning ---------------------------------------------------------------------------------
    def _may_learn(self) -> bool:
        return len(self.replay) > 0 and self.limit.learner_may_step(self.state.learner_steps, self.state.env_steps)

    def _fit_normalization(self) -> None:
        """Standardise the vector inputs with the statistics of the replay when learning starts."""
        self._normalization_fitted = True
        if not self.learner.net.policy.encoder.standardize and self.learner.net.aux_target is None:
            return
        obs = {
            key[len("obs/") :]: torch.from_numpy(np.ascontiguousarray(array[: len(self.replay)])).float()
            for key, array in self.replay.data.items()
            if key.startswith("obs/")
        }
        self.learner.fit_normalization(obs)
        encoder = self.learner.net.policy.encoder
        self._record(
            "normalization",
            **{
                key: {
                    "mean": [round(v, 4) for v in module.mean.tolist()],
                    "std": [round(v, 4) for v in module.std.tolist()],
                }
                for key, module in encoder.standardize.items()
                if isinstance(module.mean, torch.Tensor) and isinstance(module.std, torch.Tensor)
            },
        )

    def _learn_step(self, push: Callable[[], None]) -> None:
        spec = self.spec
        if not self._normalization_fitted:
            self._fit_normalization()
            push()  # the actors act with the standardised inputs from now on
        index, fields, weights = self.replay.sample(spec.batch_size, self.state.learner_steps)  # line 6
        batch = to_tensors(fields, self.learner.device)
        metrics, td_error = self.learner.update(batch, torch.from_numpy(weights))  # lines 7-10
        self.replay.update_td(index, td_error)
        self.state.learner_steps = step = self.learner.steps
        if step % spec.actor_update_period == 0:
            push()  # line 11
        if step % spec.log_period == 0:
            metrics.update(self.learner.diagnostics(batch["obs"].get("stage")))
            self._record("train", **metrics, env_steps_per_s=self._rates[0], learner_steps_per_s=self._rates[1])
        if step % spec.eval_period == 0 and not self._evaluator_running():
            self.evaluate()
        if step % spec.checkpoint_period == 0:
            self.save_checkpoint()

    def _evaluator_running(self) -> bool:
        return self._pool is not None and self._pool.evaluating

    def evaluate(self) -> dict[str, Any]:
        """Evaluate the current policy (or its average) here, in the learner process, and record it."""
        policy = self._evaluated_policy()
        policy.eval()
        result = evaluate(policy, self.eval_env, self.spec.eval_episodes, self.spec.seed + EVAL_SEED_OFFSET)
        policy.train()
        assert result is not None  # only a stop event ends an evaluation early
        self._evaluated(self.state.learner_steps, result, self._payload())
        return result

    def _evaluated(self, step: int, result: dict[str, Any], payload: dict[str, Any]) -> None:
        """Record an evaluation of the policy of learner step `step`; keep it if it is the best."""
        self.state.last_eval = result["mean_return"]
        self.state.last_eval_success = result["success_rate"]
        self.state.last_eval_step = step
        self._record("eval", step, **result)
        if self.spec.selection.candidates:
            rates = {key: result[key] for key in ("success_rate", "fall_rate")}
            checkpoint.save_candidate(
                self.run_dir,
                step,
                payload,
                {"eval_return": result["mean_return"], "env_steps": self.state.env_steps, "eval": rates},
                keep=self.spec.selection.candidates,
            )
        if self.state.best_return is None or result["mean_return"] > self.state.best_return:
            self.state.best_return = result["mean_return"]
            checkpoint.save_best(
                self.run_dir,
                payload,
                {
                    "learner_step": step,
                    "env_steps": self.state.env_steps,
                    "eval_return": result["mean_return"],
                    "success_rate": result["success_rate"],
                    "target": self.target,
                },
            )

    def _learner_finished(self) -> bool:
        return self.state.env_steps >= self.total_steps and not self._may_learn()

    # -- the run ----------------------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        try:
            try:
                if self.state.env_steps < self.total_steps or self.state.learner_steps == 0:
                    self._run_in_process() if self.actors == 0 else self._run_pool(self._actor_pool())
            except KeyboardInterrupt:  # Ctrl-C or SIGTERM: keep the work done so far, then stop
                self._interrupted()
                raise
            if self.state.last_eval_step != self.state.learner_steps:
                self.evaluate()  # the final policy, always
            self.save_checkpoint()
            self._progress(force=True)
            if self.spec.selection.candidates:
                self._select()
            summary = {
                "learner_steps": self.state.learner_steps,
                "env_steps": self.state.env_steps,
                "episodes": self.state.episodes,
                "final_eval_return": self.state.last_eval,
                "best_eval_return": self.state.best_return,
                "time_s": round(self._elapsed(), 1),
            }
            self._record("end", **{k: v for k, v in summary.items() if k not in ("learner_steps", "env_steps")})
            return summary
        finally:
            self.metrics.close()
            self.eval_env.close()

    def _select(self) -> None:
        """best.pt := the candidate that scores highest on the selection episodes (`locoman.rl.selection`)."""
        from locoman.rl.selection import SELECT_SEED_OFFSET, select

        chosen = select(
            self.run_dir,
            self.target,
            self.spec.selection.episodes,
            self.spec.seed + SELECT_SEED_OFFSET,
            jobs=default_actors(),
            say=self.warn,
            ensemble=self.spec.selection.ensemble,
        )
        if chosen is None:
            return
        payload, info = chosen
        selection = {
            key: info["selection"][key] for key in ("episodes", "seed", "mean_return", "success_rate", "fall_rate")
        }
        best = {
            "learner_step": info["learner_step"],
            "env_steps": info.get("env_steps"),
            "eval_return": info["eval_return"],
            "success_rate": (info.get("eval") or {}).get("success_rate"),
            "target": self.target,
            "selection": selection,
        }
        if "ensemble" in info:  # the members' learner steps (the first is `learner_step`) and their own scores
            best.update(ensemble=info["ensemble"], members=info["members"])
        checkpoint.save_best(self.run_dir, payload, best)
        self._record(
            "selection",
            info["learner_step"],
            **selection,
            candidates=len(checkpoint.candidates(self.run_dir)),
            **({"ensemble": info["ensemble"]} if "ensemble" in info else {}),
        )
        success = "" if selection["success_rate"] is None else f", success {100 * selection['success_rate']:.0f}%"
        chosen_text = (
            f"the mean action of the policies of learner steps {info['ensemble']}"
            if "ensemble" in info
            else f"the policy of learner step {info['learner_step']}"
        )
        self.warn(
            f"selection: best.pt is {chosen_text} "
            f"(mean return {selection['mean_return']:.2f}{success} on {selection['episodes']} episodes)"
        )

    def _interrupted(self) -> None:
        """Checkpoint the learner at an interrupt, once (a checkpoint of this very step may exist)."""
        if self.state.learner_steps > 0 and self._saved_step != self.state.learner_steps:
            self.save_checkpoint()

    def _run_in_process(self) -> None:
        """`actors: 0`: one actor interleaved with the learner by the same rate limit (reproducible)."""
        policy = self._new_policy()
        policy.load_state_dict(self.learner.net.policy.state_dict())
        seed = actor_seed(self.spec, 0, self.state.generations[0])
        loop = ActorLoop(self.target, self.spec, 0, seed, policy)
        push = lambda: policy.load_state_dict(self.learner.net.policy.state_dict())  # noqa: E731
        try:
            while not self._learner_finished():
                if self._may_learn():
                    self._learn_step(push)
                elif self.state.env_steps < self.total_steps:
                    self.received(*loop.step(self.state.learner_steps))
                else:
                    break
                self._progress()
        finally:
            loop.close()

    def _actor_pool(self) -> ActorPool:
        if self.cluster is None:
            return LocalActorPool(self, self.target, self.spec, self.actors, self.total_steps, self.state.generations)
        from locoman.rl.ray_actors import RayActorPool

        return RayActorPool(
            self, self.cluster, self.target, self.spec, self.actors, self.total_steps, self.state.generations, self.warn
        )

    def _run_pool(self, pool: ActorPool) -> None:
        """The learner loop fed by K actors of `pool` (local processes or Ray actors)."""
        self._pool = pool
        push = lambda: pool.push(*self._policy_vectors(), self.state.learner_steps)  # noqa: E731
        try:
            pool.start(
                *self._policy_vectors(), self.state.learner_steps, self.state.env_steps, self.state.last_eval_step
            )
            while not self._learner_finished():
                acting = pool.exchange(self.state.learner_steps, timeout=0.0 if self._may_learn() else 0.01)
                if self._may_learn():
                    self._learn_step(push)
                elif not acting:
                    break
                self._progress()
        except KeyboardInterrupt:  # save before waiting for the actors, which can take seconds
            pool.stop()
            self._interrupted()
            raise
        except ClusterLostError as error:  # nothing more will arrive: keep what was learned
            self._interrupted()
            if self._saved_step > 0:
                raise ClusterLostError(
                    f"{error}; stopped at the checkpoint of learner step {self._saved_step}"
                ) from None
            raise ClusterLostError(f"{error}; stopped before the first learner step (nothing to checkpoint)") from None
        finally:
            self._pool = None  # the final evaluation runs here
            pool.close()

    def _policy_vectors(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The flat weights the actors explore with, and those the evaluator evaluates (the same
        tensor unless `policy_average` keeps an average)."""
        acting = torch.nn.utils.parameters_to_vector(self.learner.net.policy.parameters()).detach().cpu()
        if self.learner.average is None:
            return acting, acting
        return acting, torch.nn.utils.parameters_to_vector(self.learner.average.parameters()).detach().cpu()

    def _new_policy(self) -> Policy:
        """A policy network of this run's shape, on the CPU, with fresh weights."""
        return Policy(self.layout, self.action_space.shape[0], self.spec.network, self.aux_size, self.aux_stages)

    def _policy_meta(self) -> dict[str, Any]:
        network = self.spec.network
        return policy_meta(self.layout, self.action_space, network, self.target, self.aux_size, self.aux_stages)

    def _evaluated_policy(self) -> torch.nn.Module:
        """The policy evaluation runs on the CPU's observations: the learner's (or its average, with
        `policy_average`) itself, or a CPU copy of a GPU learner's."""
        evaluated = self.learner.evaluated_policy()
        if self.learner.device.type == "cpu":
            return evaluated
        policy = self._new_policy()
        policy.load_state_dict(evaluated.state_dict())
        return policy

    # -- what the actor pool reports (PoolHost) ---------------------------------------------------
    def received(self, transitions: list[Transition], episode: Episode | None) -> None:
        self.replay.add(transitions)
        self.state.env_steps += 1
        if episode is not None:
            self._on_episode(episode)

    def evaluated(self, step: int, result: dict[str, Any], weights: np.ndarray) -> None:
        policy = self._new_policy()
        torch.nn.utils.vector_to_parameters(torch.from_numpy(weights), policy.parameters())
        payload = {
            "policy_meta": self._policy_meta(),
            "policy": policy.state_dict(),
        }
        self._evaluated(step, result, payload)

    def restarting(self, actor: int | None, exitcode: int | None, error: str, restarts: int) -> None:
        if actor is None:
            self._record("evaluator_restart", exitcode=exitcode, error=error, restarts=restarts)
            self.warn(f"warning: the evaluator died ({error}); restarting it")
            if restarts > MAX_RESTARTS:
                raise TrainingError(f"the evaluator died {restarts} times; last error: {error}")
            return
        self._record("actor_restart", actor=actor, exitcode=exitcode, error=error, restarts=restarts)
        self.warn(f"warning: actor {actor} died ({error}); restarting it")
        if restarts > MAX_RESTARTS:
            raise TrainingError(f"actor {actor} died {restarts} times; last error: {error}")


def write_run_config(
    run_dir: Path,
    target: str,
    steps: int,
    actors: int,
    spec: TrainingSpec,
    backend: Backend = "local",
    address: str | None = None,
) -> None:
    """config.json: what the run is (`read_run_config`); `backend` and `address` are what --resume reuses."""
    config = {
        "target": target,
        "steps": steps,
        "actors": actors,
        "backend": backend,
        "address": address,
        "locoman": __version__,
        "training": spec.model_dump(mode="json"),
    }
    path = Path(run_dir) / "config.json"
    temporary = path.with_name("config.json.tmp")
    temporary.write_text(json.dumps(config, indent=1))
    os.replace(temporary, path)


def with_task_support(spec: TrainingSpec, target: str) -> TrainingSpec:
    """`spec` with v_min/v_max from the task's reward terms when neither they nor reward_bounds are set.

    The support covers the task's return range (`locoman.spec.rewards.return_bounds`, scaled by
    reward_scale) with a 10 % margin on each side, so its 51 atoms span what the critic can meet.
    """
    from locoman.rl.envs import is_task_file

    if spec.v_min is not None or spec.reward_bounds is not None or not is_task_file(target):
        return spec
    from locoman.spec.check import load_task
    from locoman.spec.rewards import return_bounds

    task = load_task(target)
    low, high = return_bounds([stage.reward for stage in task.stages.values()])
    margin = 0.1 * (high - low) if high > low else 1.0
    low, high = (low - margin) * spec.reward_scale, (high + margin) * spec.reward_scale
    return spec.model_copy(update={"v_min": round(low, 3), "v_max": round(high, 3)})


def ray_backend() -> ModuleType:
    """`locoman.rl.ray_actors` (which imports Ray), or a BackendError saying how to install Ray."""
    try:
        from locoman.rl import ray_actors
    except ModuleNotFoundError as error:
        if error.name is None or error.name.split(".")[0] != "ray":
            raise
        raise BackendError("--backend ray needs Ray, which is not installed: pip install 'locoman[ray]'") from None
    return ray_actors


def check_backend(backend: str, actors: int | None, address: str | None = None) -> None:
    """Refuse a backend that cannot run as asked (a usage error), before any run directory is touched.

    `actors`: K, None for the default (this machine's cores)."""
    if backend not in BACKENDS:
        raise BackendError(f"unknown backend {backend!r} (choose from {', '.join(BACKENDS)})")
    if backend == "local":
        if address is not None:
            raise BackendError("--address is the Ray cluster of --backend ray; the local backend takes none")
        return
    if actors == 0:
        raise BackendError("--actors 0 runs the actor inside the learner process; --backend ray needs --actors >= 1")
    ray_actors = ray_backend()
    if address is not None:
        ray_actors.check_address(address)


@contextmanager
def _cluster(backend: Backend, actors: int, spec: TrainingSpec, address: str | None) -> Iterator[RayCluster | None]:
    """The Ray cluster of `--backend ray` (connected, or started for the run), None for local actors."""
    if backend == "local" or actors == 0:
        yield None
        return
    evaluator = 1 if spec.eval_process else 0
    with ray_backend().connect(address, cpus=actors + evaluator) as cluster:
        yield cluster


def train(
    target: str,
    run_dir: Path,
    steps: int,
    spec: TrainingSpec,
    actors: int | None = None,
    resume: bool = False,
    report: Callable[[Progress], None] | None = None,
    warn: Callable[[str], None] | None = None,
    backend: Backend = "local",
    address: str | None = None,
) -> dict[str, Any]:
    """Train D4PG on `target` for `steps` environment steps in total; the run lives in `run_dir`.

    `backend`: where the actors run, "local" (processes here) or "ray" (Ray actors on the cluster at
    `address`, or on a Ray instance started for the run and shut down at its end when None).
    """
    spec = with_task_support(spec, target)
    actors = spec.actors if actors is None else actors
    actors = default_actors() if actors is None else actors
    check_backend(backend, actors, address)
    with open_run_dir(run_dir, resume) as run_dir, _cluster(backend, actors, spec, address) as cluster:
        trainer = Trainer(
            target, run_dir, steps, spec, actors, resume=resume, report=report, warn=warn, cluster=cluster
        )
        return trainer.run()
