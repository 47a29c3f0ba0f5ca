"""A trained policy with one action component replaced at some stages: what that correction is worth.

Runs `--episodes` randomised episodes from `--seed` (the seeds `locoman run --seed S --episodes N`
plays), optionally only those whose sampled scene parameter `--param` (component `--index`) lies
below `--below`, with the policy's own actions except component `--dim` at the `--stages`, which is
set to `--value` (-1..1, as the policy's output; `none`: the policy's own, which reproduces
`locoman run` on the same seeds). Prints each episode's outcome and the count. If the count with a
value beats the policy's own by more than the noise, the critic values that correction too
little (docs/results.md, box22, box27 and box29).

    python benchmarks/action_override.py policies/load_carrying --dim 3 --value -1 \\
        --stages squeeze regrasp --param scene.box.size --index 1 --below 0.13
"""

from __future__ import annotations

import argparse
import random
from pathlib import Path

import numpy as np

from locoman.env import make_env
from locoman.paths import PROJECT_ROOT
from locoman.rl.checkpoint import CheckpointError
from locoman.rl.policy import load_policy
from locoman.spec.check import load_task
from locoman.spec.sampling import sample_parameters


def _value(text: str) -> float | None:
    """`--value`: a number in -1..1, as the policy outputs, or `none`."""
    if text == "none":
        return None
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number or 'none'") from None
    if not -1.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"{value} is outside -1..1, the policy's outputs")
    return value


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("policy", type=Path, help="a run or policy folder, or a checkpoint")
    parser.add_argument("--task", type=Path, default=PROJECT_ROOT / "tasks" / "load_carrying.yaml")
    parser.add_argument("--dim", type=int, required=True, help="the action component replaced")
    parser.add_argument("--value", type=_value, default=None, help="its value, -1..1 (none: the policy's own)")
    parser.add_argument("--stages", nargs="+", required=True, help="the stages where it is replaced")
    parser.add_argument("--seed", type=int, default=3000000, help="the first seed (3000000: the validation seeds)")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--param", help="keep the seeds whose sampled parameter (e.g. scene.box.size) ...")
    parser.add_argument("--index", type=int, default=None, help="... component (for a vector) ...")
    parser.add_argument("--below", type=float, default=None, help="... lies below this")
    args = parser.parse_args()

    task = load_task(args.task)
    unknown = sorted(set(args.stages) - set(task.stages))
    if unknown:
        raise SystemExit(f"--stages {', '.join(unknown)}: the task's stages are {', '.join(task.stages)}")
    value = args.value
    if (args.param is None) != (args.below is None):
        raise SystemExit("--param and --below go together")
    if args.param is not None:
        if args.param not in task.randomize:
            raise SystemExit(f"--param {args.param}: the task randomises {', '.join(task.randomize)}")
        shape = sample_parameters(task, random.Random(0))[args.param]  # a number or a vector, whatever the seed
        if isinstance(shape, list) != (args.index is not None) or (
            args.index is not None and not 0 <= args.index < len(shape)
        ):
            kind = f"a vector of {len(shape)}" if isinstance(shape, list) else "a number"
            raise SystemExit(f"--param {args.param} is {kind}: --index picks a component of a vector")

    try:
        policy = load_policy(args.policy)
    except CheckpointError as error:  # one line naming the file
        raise SystemExit(str(error)) from None
    env = make_env(args.task)
    if not 0 <= args.dim < env.action_space.shape[0]:
        raise SystemExit(f"--dim {args.dim}: the task's action has {env.action_space.shape[0]} components")
    low, high = env.action_space.low[args.dim], env.action_space.high[args.dim]
    played = succeeded = 0
    for seed in range(args.seed, args.seed + args.episodes):
        obs, info = env.reset(seed=seed)
        if args.param is not None:  # the episode's own draw, from the seed its runner was given
            sampled = sample_parameters(task, random.Random(env.unwrapped.runner.seed))[args.param]
            if float(sampled[args.index] if args.index is not None else sampled) >= args.below:
                continue
        played += 1
        done = False
        while not done:
            action = np.array(policy(obs), dtype=float)
            if value is not None and info["stage"] in args.stages:
                action[args.dim] = low + (value + 1.0) / 2.0 * (high - low)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        succeeded += bool(info["success"])
        print(seed, "success" if info["success"] else info["failure_reason"], flush=True)
    what = "the policy's own" if value is None else f"{value:+.2f} at {', '.join(args.stages)}"
    print(f"action [{args.dim}] {what}: {succeeded}/{played} succeeded")


if __name__ == "__main__":
    main()
