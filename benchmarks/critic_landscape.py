"""What a trained critic thinks one action component is worth, against what the policy does.

For the last `--frames` frames of one stage in a run's replay (a step checkpoint and its
`.replay.pt`), sweep action component `--dim` from -1 to 1 (the other components at the policy's
deterministic action) through the critic (with `twin_critic`, the smaller of the two means, as
the learner's actor loss reads them), and print, per bin of one value of `info["privileged"]`
(`--by`, default 4: the box's size across the palms), the policy's median action, the critic's
median best action and its mean Q at a few points of the sweep; then the slope of both against
that value. A policy that follows its critic's argmax (the two medians agree) but not the task's
needs (the slope) has a critic that values the correction too little: more data on the case, or
a reward that tells the critic sooner (docs/results.md, box22 and box27).

    python benchmarks/critic_landscape.py runs/box27/checkpoints/step-000003500.pt --stage squeeze
    python benchmarks/critic_landscape.py runs/box22/checkpoints/step-000007401.pt --stage squeeze \\
        --dim 3 --by 4 --bins 0.10 0.13 0.16 0.20 0.24 0.31
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from locoman.paths import PROJECT_ROOT
from locoman.rl import checkpoint
from locoman.rl.learner import D4PGLearner
from locoman.spec.check import load_task
from locoman.spec.training import TrainingSpec


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "checkpoint", type=Path, help="a step checkpoint RUN/checkpoints/step-*.pt (its replay beside it)"
    )
    parser.add_argument("--task", type=Path, default=PROJECT_ROOT / "tasks" / "load_carrying.yaml")
    parser.add_argument("--stage", default="squeeze", help="the stage whose frames are swept")
    parser.add_argument("--dim", type=int, default=3, help="the action component swept (3: the palms' width)")
    parser.add_argument("--by", type=int, default=4, help="the privileged value the frames are binned by")
    parser.add_argument("--bins", type=float, nargs="+", default=[0.10, 0.13, 0.16, 0.20, 0.24, 0.31])
    parser.add_argument("--frames", type=int, default=300, help="the stage's newest frames in the replay")
    args = parser.parse_args()

    try:
        payload, replay, _ = checkpoint.load_step(args.checkpoint)
    except checkpoint.CheckpointError as error:  # one line naming the file, no traceback
        raise SystemExit(str(error)) from None
    if replay is None or "learner" not in payload:
        raise SystemExit(f"{args.checkpoint}: needs a step checkpoint with its critic and its replay beside it")
    stages = list(load_task(args.task).stages)
    if args.stage not in stages:
        raise SystemExit(f"--stage {args.stage!r}: the task's stages are {', '.join(stages)}")
    meta = payload["policy_meta"]
    layout = {key: tuple(shape) for key, shape in meta["layout"].items()}
    learner = D4PGLearner(
        layout,
        len(meta["action_low"]),
        TrainingSpec.model_validate_json(payload["spec"]),
        int(meta.get("aux_size", 0)),
        [int(index) for index in meta.get("aux_stages", [])],
    )
    learner.net.load_state_dict(payload["learner"]["net"])
    learner.net.eval()

    onehot = replay["data/obs/stage"]
    frames = torch.nonzero((onehot.sum(1) > 0) & (onehot.argmax(1) == stages.index(args.stage))).flatten()
    frames = frames[-args.frames :]
    if not len(frames):
        raise SystemExit(f"no {args.stage!r} frames in the replay of {args.checkpoint}")
    obs = {key: replay[f"data/obs/{key}"][frames] for key in layout}
    obs["privileged"] = replay["data/obs/privileged"][frames]
    value = obs["privileged"][:, args.by].numpy()
    grid = torch.linspace(-1.0, 1.0, 21)
    with torch.no_grad():
        features, _ = learner.net.policy.features(obs)
        seen = learner.critic_features(features, obs)
        action = learner.net.policy.head(features)
        q = []
        for point in grid:
            swept = action.clone()
            swept[:, args.dim] = point
            q.append(learner.expected_q(seen, swept))
    table = torch.stack(q, dim=1).numpy()
    best = grid.numpy()[table.argmax(axis=1)]
    taken = action[:, args.dim].numpy()
    shown = (0, 4, 8, 12, 16, 20)
    print(
        f"{args.checkpoint}: {len(frames)} {args.stage!r} frames, action [{args.dim}] swept, binned by "
        f"privileged [{args.by}]; Q at a = {', '.join(f'{grid[i]:+.1f}' for i in shown)}"
    )
    for low, high in zip(args.bins, args.bins[1:]):
        inside = (value >= low) & (value < high)
        if not inside.any():
            continue
        mean_q = table[inside].mean(axis=0)
        print(
            f"  {low:.2f}-{high:.2f}: {int(inside.sum()):3d} frames, policy {np.median(taken[inside]):+.2f}, "
            f"critic's best {np.median(best[inside]):+.2f}, Q " + " ".join(f"{mean_q[i]:.2f}" for i in shown)
        )
    if np.ptp(value) > 0:
        print(
            f"  slope per unit of privileged [{args.by}]: policy {np.polyfit(value, taken, 1)[0]:+.2f}, "
            f"critic's best {np.polyfit(value, best, 1)[0]:+.2f}"
        )


if __name__ == "__main__":
    main()
