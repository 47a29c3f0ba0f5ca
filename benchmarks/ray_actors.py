"""`--backend ray` against local actor processes: learning, throughput and what crosses the network.

    python benchmarks/ray_actors.py pendulum [--seeds 0 1 2] [--actors 2] [--steps 20000]
    python benchmarks/ray_actors.py throughput [--target tasks/load_carrying.yaml] [--steps 60] [--actors 1 2]
        [--acting-only] [--config KEY=VALUE ...]
    python benchmarks/ray_actors.py bytes [--target tasks/load_carrying.yaml]

- `pendulum`: benchmarks/d4pg_pendulum.py's 20 000-step Pendulum-v1 (its settings) with Ray actors on a
  Ray instance started for each run; the final policy's deterministic return on 10 episodes (seeds
  10 000 ...). Issue 15's goal: >= -250, as the local backend (docs/training.md, "Measured").
- `throughput`: a short run of a paper task with K local, then K Ray actors; environment steps/s
  from the first step received to the last, learner steps/s over the learning phase (the status
  line's counters, sampled every second: start-up and the final evaluation are left out).
- `bytes`: the serialized size (pickle protocol 5, what Ray's serializer uses) of one environment
  step's transitions as an actor returns them, and of the policy weights pushed per update, for the
  stride-1 and stride-4 networks.
Prints one JSON line per measurement; the figures are recorded in docs/scaling.md.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import d4pg_pendulum  # the benchmark beside this one (python puts its folder on the path)

DEFAULT_TASK = "tasks/load_carrying.yaml"


def task_spec(target: str):
    """The task file's `training:` section (what `locoman train TASK` starts from)."""
    from locoman.rl.envs import is_task_file
    from locoman.spec.check import load_task
    from locoman.spec.training import TrainingSpec

    return (load_task(target).training if is_task_file(target) else None) or TrainingSpec()


def pendulum(args: argparse.Namespace) -> None:
    """benchmarks/d4pg_pendulum.py with Ray actors."""
    args.backend = "ray"
    d4pg_pendulum.run(args)


def throughput(args: argparse.Namespace) -> None:
    from locoman.rl.train import train
    from locoman.spec.training import apply_overrides

    # Learning starts after 20 stages so that both phases fit a short run (--acting-only: it never
    # starts, the actors' and the transport's rate alone); one final evaluation episode.
    warm_up = args.steps if args.acting_only else 20
    overrides = [f"min_replay={warm_up}", "eval_episodes=1", f"eval_period={10 * args.steps}"]
    overrides += ["checkpoint_replay=false", *args.config]
    spec = apply_overrides(task_spec(args.target), overrides)
    for actors in args.actors:
        for backend in args.backends:
            samples: list[tuple[float, int, int]] = []
            run_dir = Path(tempfile.mkdtemp(prefix="locoman-throughput-")) / "run"
            load = os.getloadavg()[0]
            start = time.monotonic()
            summary = train(
                args.target,
                run_dir,
                args.steps,
                spec,
                actors=actors,
                backend=backend,
                report=_sampler(samples),
            )
            wall = time.monotonic() - start
            shutil.rmtree(run_dir.parent)
            acting = [s for s in samples if s[1] > 0]
            first, full = acting[0], next(s for s in acting if s[1] >= args.steps)
            learning = [s for s in samples if s[2] > 0] or [full]
            last = next((s for s in learning if s[2] == summary["learner_steps"]), full)
            print(
                json.dumps(
                    {
                        "target": args.target,
                        "backend": backend,
                        "actors": actors,
                        "env_steps": summary["env_steps"],
                        "learner_steps": summary["learner_steps"],
                        "env_steps_per_s": round((full[1] - first[1]) / max(full[0] - first[0], 1e-9), 2),
                        "learner_steps_per_s": round(
                            (last[2] - learning[0][2]) / max(last[0] - learning[0][0], 1e-9), 2
                        ),
                        "start_up_s": round(first[0] - start, 1),
                        "wall_s": round(wall, 1),
                        "load_average_before": round(load, 2),
                    }
                ),
                flush=True,
            )


def _sampler(samples: list[tuple[float, int, int]]):
    """A status-line callback that keeps (time, environment steps, learner steps)."""
    return lambda progress: samples.append((time.monotonic(), progress.env_steps, progress.learner_steps))


def sizes(args: argparse.Namespace) -> None:
    import numpy as np
    import torch

    from locoman.rl.actor import ActorLoop, aux_size, aux_stages
    from locoman.rl.envs import make_env, observation_layout
    from locoman.rl.networks import Policy

    spec = task_spec(args.target)
    env = make_env(args.target)
    layout = observation_layout(env.observation_space)
    policy = Policy(layout, env.action_space.shape[0], spec.network, aux_size(env, spec), aux_stages(env, spec))
    loop = ActorLoop(args.target, spec, 0, 0, policy, env=env)
    steps = [loop.step(0) for _ in range(4 * spec.n_step)]
    # Mid-episode a step carries one N-step transition (at an episode's end, the shorter tails too).
    single = [step for step in steps if len(step[0]) == 1][: spec.n_step]
    per_step = [len(pickle.dumps(step, protocol=5)) for step in single]
    transition = single[0][0][0]
    print(
        json.dumps(
            {
                "target": args.target,
                "observation": {key: list(value.shape) for key, value in transition.obs.items()},
                "array_bytes_per_observation": sum(value.nbytes for value in transition.obs.values()),
                "bytes_per_step_alone": int(statistics.median(per_step)),
                f"bytes_per_step_in_a_call_of_{len(single)}": int(len(pickle.dumps(single, protocol=5)) / len(single)),
                "transitions_per_step": [len(step[0]) for step in steps],
            }
        )
    )
    for stride in (1, 4):
        network = spec.network.model_copy(update={"conv_stride": stride})
        net = Policy(layout, env.action_space.shape[0], network, aux_size(env, spec), aux_stages(env, spec))
        vector = torch.nn.utils.parameters_to_vector(net.parameters()).detach().numpy()
        print(
            json.dumps(
                {
                    "conv_stride": stride,
                    "policy_parameters": int(vector.size),
                    "weight_update_bytes": len(pickle.dumps(np.ascontiguousarray(vector), protocol=5)),
                }
            )
        )
    env.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("pendulum")
    run.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    run.add_argument("--actors", type=int, default=2)
    run.add_argument("--steps", type=int, default=20_000)
    run.add_argument("--episodes", type=int, default=10, help="final evaluation episodes")
    run.add_argument("--out", type=Path, default=Path("/tmp/d4pg-pendulum"))
    speed = commands.add_parser("throughput")
    speed.add_argument("--target", default=DEFAULT_TASK)
    speed.add_argument("--steps", type=int, default=60)
    speed.add_argument("--actors", type=int, nargs="+", default=[1, 2])
    speed.add_argument("--backends", nargs="+", default=["local", "ray"], choices=["local", "ray"])
    speed.add_argument("--acting-only", action="store_true", help="no learner steps (min_replay = --steps)")
    speed.add_argument("--config", action="append", default=[], metavar="KEY=VALUE", help="another setting")
    size = commands.add_parser("bytes")
    size.add_argument("--target", default=DEFAULT_TASK)
    args = parser.parse_args()
    {"pendulum": pendulum, "throughput": throughput, "bytes": sizes}[args.command](args)


if __name__ == "__main__":
    main()
