"""Choosing the policy a run ships: re-evaluate the top candidates on fresh seeds (`selection:`).

During the run each evaluation's policy is kept when its return is among the `candidates` highest
(`checkpoint.save_candidate`). At the end, `select` evaluates every kept candidate on the same
`episodes` seeds (seed + SELECT_SEED_OFFSET, ...), which neither exploration nor the periodic
evaluations use, in `jobs` spawned processes; best.pt becomes the candidate with the highest success
rate there (then the highest mean return). Each candidate's result goes into its sidecar as soon as
it is known, so a selection interrupted and resumed (`--resume`) does not repeat it.

With `ensemble` > 0, best.pt is the `ensemble` highest candidates together (`PolicyEnsemble`: the
mean of their deterministic actions), evaluated on the same seeds for its own figures
(checkpoints/ensemble.pt and .json hold it meanwhile, so a resumed selection does not repeat that
either). The members' scores on those seeds chose them, so the ensemble's score there is not a
fresh estimate; nor is the single best's.
"""

from __future__ import annotations

import functools
import multiprocessing
import signal
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from locoman.processes import children_ignore_interrupts
from locoman.rl import checkpoint
from locoman.rl.actor import evaluate
from locoman.rl.envs import make_env

SELECT_SEED_OFFSET = 2_000_000  # selection episodes share seeds with neither exploration nor evaluation


def score(result: dict[str, Any]) -> tuple[float, float]:
    """What ranks candidates: the success rate (when the task has one), then the mean return."""
    success = result.get("success_rate")
    return (-1.0 if success is None else float(success), float(result["mean_return"]))


def select(
    run_dir: Path,
    target: str,
    episodes: int,
    seed: int,
    jobs: int,
    say: Callable[[str], None] = lambda message: None,
    ensemble: int = 0,
) -> tuple[dict, dict] | None:
    """(payload, info) of the chosen candidate of `run_dir` (or of the ensemble of the `ensemble`
    highest), or None when it holds none."""
    kept = [sidecar for _, sidecar in checkpoint.candidates(run_dir)]
    results: dict[Path, dict] = {}
    for sidecar in kept:
        try:
            _, info = checkpoint.load_candidate(sidecar)
        except checkpoint.CheckpointError as error:
            say(f"warning: skipping candidate {sidecar.stem}: {error}")
            continue
        done = info.get("selection")
        if isinstance(done, dict) and done.get("episodes") == episodes and done.get("seed") == seed:
            results[sidecar] = done
    todo = [sidecar for sidecar in kept if sidecar not in results]
    if todo:
        say(
            f"selection: evaluating {len(todo)} candidate policies on {episodes} episodes each "
            f"(seeds {seed}-{seed + episodes - 1}, {min(jobs, len(todo) * episodes)} processes)"
        )
    for sidecar, result in _evaluate_all(target, todo, episodes, seed, jobs):
        result = {**result, "episodes": episodes, "seed": seed}
        checkpoint.note_selection(sidecar, result)
        results[sidecar] = result
        success = "" if result["success_rate"] is None else f", success {100 * result['success_rate']:.0f}%"
        say(f"selection: {sidecar.stem}: mean return {result['mean_return']:.2f}{success}")
    if not results:
        return None
    ranked = sorted(results, key=lambda sidecar: score(results[sidecar]), reverse=True)
    if ensemble > 0:
        return _ensemble(run_dir, target, ranked[:ensemble], results, episodes, seed, jobs, say)
    payload, info = checkpoint.load_candidate(ranked[0])
    payload = {key: value for key, value in payload.items() if key != "format"}
    return payload, {**info, "selection": results[ranked[0]]}


def _ensemble(
    run_dir: Path,
    target: str,
    members: list[Path],
    results: dict[Path, dict],
    episodes: int,
    seed: int,
    jobs: int,
    say: Callable[[str], None],
) -> tuple[dict, dict]:
    """(payload, info) of the ensemble of `members` (sidecars, the best first), evaluated once."""
    loaded = [checkpoint.load_candidate(sidecar) for sidecar in members]
    meta = loaded[0][0]["policy_meta"]
    if any(payload["policy_meta"] != meta for payload, _ in loaded):
        raise checkpoint.CheckpointError(
            f"{run_dir}: the candidates {[sidecar.stem for sidecar in members]} differ in observation layout, "
            "action bounds or network: no ensemble of them"
        )
    payload = {"policy_meta": meta, "policy": loaded[0][0]["policy"], "ensemble": [p["policy"] for p, _ in loaded]}
    steps = [int(info["learner_step"]) for _, info in loaded]
    info = {
        **loaded[0][1],
        "ensemble": steps,
        "members": {
            str(step): {key: results[sidecar][key] for key in ("mean_return", "success_rate", "fall_rate")}
            for step, sidecar in zip(steps, members)
        },
    }
    known = checkpoint.ensemble_selection(run_dir, steps)
    if known is not None and known.get("episodes") == episodes and known.get("seed") == seed:
        return payload, {**info, "selection": known}
    path = checkpoint.save_ensemble(run_dir, payload, steps)
    say(f"selection: evaluating the ensemble of learner steps {steps} on the same {episodes} episodes")
    for _, result in _evaluate_all(target, [path.with_suffix(".json")], episodes, seed, jobs):
        known = {**result, "episodes": episodes, "seed": seed}
        checkpoint.note_selection(path.with_suffix(".json"), known)
    assert known is not None
    return payload, {**info, "selection": known}


def _evaluate_all(target: str, sidecars: list[Path], episodes: int, seed: int, jobs: int):
    """(sidecar, evaluate()-like result) of each candidate as its last episode finishes."""
    if not sidecars:
        return
    tasks = [
        (target, str(sidecar.with_suffix(".pt")), seed + index) for sidecar in sidecars for index in range(episodes)
    ]
    workers = max(1, min(jobs, len(tasks)))
    if workers == 1:
        try:
            yield from _collected(map(_episode, tasks), sidecars, episodes)
        finally:
            _close_env()
            _policy.cache_clear()
        return
    # spawn: a fresh interpreter per worker (fork would copy MuJoCo/PlaCo and torch threads); SIGINT
    # is the learner's to handle (it checkpoints, then stops them).
    with children_ignore_interrupts():
        pool = multiprocessing.get_context("spawn").Pool(workers, _start_worker)
    with pool:  # leaving it terminates the workers, also on an interrupt
        yield from _collected(pool.imap_unordered(_episode, tasks), sidecars, episodes)


def _collected(finished, sidecars: list[Path], episodes: int):
    by_path = {str(sidecar.with_suffix(".pt")): sidecar for sidecar in sidecars}
    episodes_of: dict[str, dict[int, dict]] = {path: {} for path in by_path}
    for path, episode_seed, result in finished:
        episodes_of[path][episode_seed] = result
        if len(episodes_of[path]) == episodes:
            ordered = [episodes_of[path][key] for key in sorted(episodes_of[path])]
            known = [item["success"] for item in ordered if item["success"] is not None]
            yield (
                by_path[path],
                {
                    "mean_return": float(np.mean([item["return"] for item in ordered])),
                    "success_rate": float(np.mean(known)) if known else None,
                    "fall_rate": float(np.mean([item["fell"] for item in ordered])),
                    "returns": [item["return"] for item in ordered],
                },
            )


_worker: dict[str, Any] = {}  # this process's environment and the target it was built for


def _start_worker() -> None:
    import torch

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    torch.set_num_threads(1)  # one core per worker


def _env(target: str):
    if _worker.get("target") != target:
        _close_env()
        _worker["env"], _worker["target"] = make_env(target), target
    return _worker["env"]


def _close_env() -> None:
    env = _worker.pop("env", None)
    _worker.pop("target", None)
    if env is not None:
        env.close()


def _episode(task: tuple[str, str, int]) -> tuple[str, int, dict]:
    target, path, episode_seed = task
    result = evaluate(_policy(path).network, _env(target), 1, episode_seed)
    assert result is not None  # only a stop event ends an evaluation early
    success = result["success_rate"]
    return (
        path,
        episode_seed,
        {
            "return": result["returns"][0],
            "success": None if success is None else bool(success),
            "fell": bool(result["fall_rate"]),
        },
    )


@functools.lru_cache(maxsize=2)  # a worker mostly takes one candidate's episodes after another
def _policy(path: str):
    from locoman.rl.policy import load_policy

    policy = load_policy(path)
    policy.network.eval()
    return policy
