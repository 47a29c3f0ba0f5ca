"""Learner updates per second at batch 256 for the paper's Fig. 4 networks, beside the raw cost.

    python benchmarks/learner_throughput.py [--threads 2] [--steps 10] [--strides 1 4] [--priority uniform]

For each depth-conv stride (1: the paper's ~1.6 M encoder, 4: 0.1 M) and for glibc's default
allocator vs `tune_malloc()` (DESIGN.md §6), it times
- raw: forward of online encoder+policy+critic on s and of the target networks on s', one
  backward pass of a plain loss, no optimiser (the networks' own floor);
- learner step: what `locoman train` does per step: replay sample (2000 stored transitions),
  tensors, categorical projection, both losses, one backward, gradient clipping, Adam, soft
  target update, TD-error priorities;
and prints updates/s and the overhead ratio learner/raw (medians of interleaved steps). Each
configuration runs in a fresh process (the allocator setting cannot be undone). Observation: depth (64, 64), proprio (47,),
stage one-hot (10,); action 9.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time

LAYOUT = {"depth": (64, 64), "proprio": (47,), "stage": (10,)}
ACTION_DIM = 9


def _measure(stride: int, tuned: bool, threads: int, steps: int, priority: str) -> dict:
    import numpy as np
    import torch
    from torch.nn import functional as F

    from locoman.rl.learner import D4PGLearner, to_tensors, tune_malloc
    from locoman.rl.networks import count_parameters
    from locoman.rl.replay import Replay, Transition
    from locoman.spec.training import TrainingSpec

    if tuned:
        tune_malloc()
    torch.set_num_threads(threads)
    spec = TrainingSpec(network={"conv_stride": stride}, replay={"priority": priority})
    learner = D4PGLearner(LAYOUT, ACTION_DIM, spec)
    replay = Replay(spec.replay, seed=0)
    rng = np.random.default_rng(0)
    for _ in range(2000):
        obs = {key: rng.random(shape, dtype=np.float32) for key, shape in LAYOUT.items()}
        replay.add(
            [
                Transition(
                    obs,
                    rng.uniform(-1, 1, ACTION_DIM).astype(np.float32),
                    float(rng.normal()),
                    0.95,
                    obs,
                    float(rng.integers(0, 5)),
                )
            ]
        )

    def learner_step() -> None:
        index, fields, weights = replay.sample(spec.batch_size, learner.steps)
        _, td_error = learner.update(to_tensors(fields), torch.from_numpy(weights))
        replay.update_td(index, td_error)

    _, fields, _ = replay.sample(spec.batch_size)
    batch = to_tensors(fields)
    net, target = learner.net, learner.target

    def raw_step() -> None:
        with torch.no_grad():
            next_features = target.policy.encoder(batch["next_obs"])
            target.critic(next_features, target.policy.head(next_features))
        features = net.policy.encoder(batch["obs"])
        loss = F.log_softmax(net.critic(features, batch["action"]), 1).mean()
        loss = loss + net.critic(features.detach(), net.policy.head(features)).mean()
        net.zero_grad(set_to_none=True)
        loss.backward()

    for _ in range(3):  # warm-up: allocator, kernels
        raw_step()
        learner_step()
    raw_times, full_times = [], []
    for _ in range(steps):  # interleaved, medians: robust to other load on a shared machine
        for step, times in ((raw_step, raw_times), (learner_step, full_times)):
            start = time.perf_counter()
            step()
            times.append(time.perf_counter() - start)
    raw, full = statistics.median(raw_times), statistics.median(full_times)
    return {
        "conv_stride": stride,
        "malloc_tuned": tuned,
        "threads": threads,
        "batch": spec.batch_size,
        "encoder_params": count_parameters(net.policy.encoder),
        "params": count_parameters(net),
        "raw_ms": round(1e3 * raw, 1),
        "learner_ms": round(1e3 * full, 1),
        "learner_updates_per_s": round(1 / full, 2),
        "overhead_ratio": round(full / raw, 2),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--strides", type=int, nargs="+", default=[1, 4])
    parser.add_argument("--priority", choices=["uniform", "td", "fsm"], default="uniform")
    parser.add_argument("--one", nargs=2, type=int, metavar=("STRIDE", "TUNED"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(_measure(args.one[0], bool(args.one[1]), args.threads, args.steps, args.priority)))
        return
    for stride in args.strides:
        for tuned in (0, 1):
            command = [
                sys.executable,
                __file__,
                "--one",
                str(stride),
                str(tuned),
                "--threads",
                str(args.threads),
                "--steps",
                str(args.steps),
                "--priority",
                args.priority,
            ]
            print(subprocess.run(command, capture_output=True, text=True, check=True).stdout.strip(), flush=True)


if __name__ == "__main__":
    main()
