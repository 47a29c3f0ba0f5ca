"""Learner updates per second at batch 256 for the paper's Fig. 4 networks, beside the raw cost.

    python benchmarks/learner_throughput.py [--threads 2] [--steps 10] [--strides 1 4] [--priority uniform]
                                            [--device cpu|cuda]

For each depth-conv stride (1: the paper's ~1.6 M encoder, 4: 0.1 M) and for glibc's default
allocator vs `tune_malloc()` (DESIGN.md §6), it times
- raw: forward of online encoder+policy+critic on s and of the target networks on s', one
  backward pass of a plain loss, no optimiser (the networks' own floor);
- learner step: what `locoman train` does per step: replay sample (2000 stored transitions),
  tensors, categorical projection, both losses, one backward, gradient clipping, Adam, soft
  target update, TD-error priorities;
and prints updates/s, the overhead ratio learner/raw (medians of interleaved steps), the
floating-point work of one learner step and one raw step (GFLOP, torch's FlopCounterMode: matrix
products and convolutions, forward and backward), the ATen operations one learner step dispatches
and the replay's part of it (sample + tensors, ms), from which docs/scaling.md estimates a GPU
learner. `--device cuda` runs the learner there (`training.device`). Each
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


def _measure(stride: int, tuned: bool, threads: int, steps: int, priority: str, device: str = "cpu") -> dict:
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
    from torch.utils.flop_counter import FlopCounterMode

    spec = TrainingSpec(network={"conv_stride": stride}, replay={"priority": priority}, device=device)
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
        _, td_error = learner.update(to_tensors(fields, learner.device), torch.from_numpy(weights))
        replay.update_td(index, td_error)

    _, fields, _ = replay.sample(spec.batch_size)
    batch = to_tensors(fields, learner.device)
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

    def synchronize() -> None:
        if learner.device.type == "cuda":
            torch.cuda.synchronize(learner.device)

    for _ in range(3):  # warm-up: allocator, kernels
        raw_step()
        learner_step()
    work = {}
    for name, step in (("raw", raw_step), ("learner", learner_step)):
        counter = FlopCounterMode(display=False)
        with counter:
            step()
        work[name] = counter.get_total_flops() / 1e9
    ops = _OpCount()
    with ops:
        learner.update(batch, torch.ones(spec.batch_size))
    sample_times = []
    for _ in range(steps):  # the replay's part of a learner step, on the CPU whatever the device
        start = time.perf_counter()
        to_tensors(replay.sample(spec.batch_size, learner.steps)[1])
        sample_times.append(time.perf_counter() - start)
    raw_times, full_times = [], []
    for _ in range(steps):  # interleaved, medians: robust to other load on a shared machine
        for step, times in ((raw_step, raw_times), (learner_step, full_times)):
            synchronize()
            start = time.perf_counter()
            step()
            synchronize()
            times.append(time.perf_counter() - start)
    raw, full = statistics.median(raw_times), statistics.median(full_times)
    return {
        "conv_stride": stride,
        "device": str(learner.device),
        "malloc_tuned": tuned,
        "threads": threads,
        "batch": spec.batch_size,
        "encoder_params": count_parameters(net.policy.encoder),
        "params": count_parameters(net),
        "raw_ms": round(1e3 * raw, 1),
        "learner_ms": round(1e3 * full, 1),
        "learner_updates_per_s": round(1 / full, 2),
        "overhead_ratio": round(full / raw, 2),
        "raw_gflop": round(work["raw"], 2),
        "learner_gflop": round(work["learner"], 2),
        "learner_aten_ops": ops.count,
        "sample_ms": round(1e3 * statistics.median(sample_times), 1),
    }


class _OpCount:
    """Counts the ATen operations dispatched inside it: on a GPU each is at most one kernel launch
    (views launch none), so this bounds what a GPU learner step pays in launch latency."""

    def __init__(self) -> None:
        from torch.utils._python_dispatch import TorchDispatchMode

        outer = self

        class Mode(TorchDispatchMode):
            def __torch_dispatch__(self, func, types, args=(), kwargs=None):
                outer.count += 1
                return func(*args, **(kwargs or {}))

        self.count, self._mode = 0, Mode()

    def __enter__(self) -> _OpCount:
        self._mode.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self._mode.__exit__(*exc)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--strides", type=int, nargs="+", default=[1, 4])
    parser.add_argument("--priority", choices=["uniform", "td", "fsm"], default="uniform")
    parser.add_argument("--device", default="cpu", help="the learner's torch device (training.device)")
    parser.add_argument("--one", nargs=2, type=int, metavar=("STRIDE", "TUNED"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(
            json.dumps(_measure(args.one[0], bool(args.one[1]), args.threads, args.steps, args.priority, args.device))
        )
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
                "--device",
                args.device,
            ]
            print(subprocess.run(command, capture_output=True, text=True, check=True).stdout.strip(), flush=True)


if __name__ == "__main__":
    main()
