"""D4PG on Pendulum-v1: 20 000 environment steps, then the deterministic return of the final policy.

    python benchmarks/d4pg_pendulum.py [--seeds 0 1 2] [--actors 2] [--steps 20000] [--out /tmp/d4pg-pendulum]
        [--backend local|ray]

Goal (issue 6): mean deterministic return >= -200 after 20 000 steps (published TD3/DDPG: ~-150).
Settings from DESIGN.md §6: rewards x0.1, support [-170, 5], n-step 5, lr 3e-4, soft tau 0.005, one
learner step per environment step at batch 256 (samples_per_insert 256). Networks 256-256 (as in
the TD3/DDPG figures) instead of Acme's 256-256-256 / 512-512-256, ~2x cheaper on this CPU.
With `--backend ray` the actors are Ray actors on a Ray started for each run (issue 15's goal:
>= -250, as the local backend; docs/scaling.md). Prints one line per seed and a summary; the
figures are recorded in docs/training.md and docs/scaling.md.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

SETTINGS = [
    "reward_scale=0.1",
    "v_min=-170",
    "v_max=5",
    "n_step=5",
    "policy_lr=3e-4",
    "critic_lr=3e-4",
    "target_update=soft",
    "tau=0.005",
    "samples_per_insert=256",
    "min_replay=1000",
    "network.policy_layers=[256,256]",
    "network.critic_layers=[256,256]",
    "eval_period=2000",
    "eval_episodes=5",
    "checkpoint_period=5000",
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--actors", type=int, default=2)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--episodes", type=int, default=10, help="final evaluation episodes")
    parser.add_argument("--out", type=Path, default=Path("/tmp/d4pg-pendulum"))
    parser.add_argument("--backend", choices=["local", "ray"], default="local")
    run(parser.parse_args())


def run(args: argparse.Namespace) -> None:
    """Train and evaluate each of `args.seeds` (also `benchmarks/ray_actors.py pendulum`)."""
    import gymnasium

    from locoman.rl.actor import evaluate
    from locoman.rl.policy import load_policy
    from locoman.rl.train import train
    from locoman.spec.training import TrainingSpec, apply_overrides

    finals = []
    for seed in args.seeds:
        run_dir = args.out / (f"seed-{seed}" if args.backend == "local" else f"{args.backend}-seed-{seed}")
        if (run_dir / "config.json").exists():
            raise SystemExit(f"{run_dir} exists; remove it or choose another --out")
        spec = apply_overrides(TrainingSpec(), [*SETTINGS, f"seed={seed}"])
        start = time.monotonic()
        summary = train("gym:Pendulum-v1", run_dir, args.steps, spec, actors=args.actors, backend=args.backend)
        wall = time.monotonic() - start
        policy = load_policy(run_dir, which="latest")  # the final policy, not the best evaluation
        env = gymnasium.make("Pendulum-v1")
        result = evaluate(policy.network, env, args.episodes, seed=10_000)
        finals.append(result["mean_return"])
        print(
            json.dumps(
                {
                    "backend": args.backend,
                    "seed": seed,
                    "actors": args.actors,
                    "env_steps": summary["env_steps"],
                    "learner_steps": summary["learner_steps"],
                    "final_mean_return": round(result["mean_return"], 1),
                    "best_eval_return": round(summary["best_eval_return"], 1),
                    "wall_s": round(wall, 1),
                }
            ),
            flush=True,
        )
    print(
        json.dumps(
            {
                "seeds": args.seeds,
                "mean_final_return": round(statistics.mean(finals), 1),
                "worst_final_return": round(min(finals), 1),
                "goal": -200,
                "passed": all(value >= -200 for value in finals),
            }
        )
    )


if __name__ == "__main__":
    main()
