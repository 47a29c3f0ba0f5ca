"""What stage corrections can reach: the paper tasks played by an oracle that reads the true state.

A trained policy can do no better than the best residual its task's action ranges allow. This
benchmark measures that ceiling with hand-written corrections computed from the ground truth (the
environment's `info["privileged"]` and the robot's true stance), on randomised episodes:

- load carrying, `width`: `pre_grasp` opens the palms 14 cm wider than the box's true width and
  `squeeze` closes them `--margin` m inside it (the default FSM uses 0.34 m and 0.20 m for every box);
- load carrying, `grasp`: every grasp stage (`pre_grasp`, `squeeze`, `regrasp`) puts the palms
  where the true box is: centred on it 3 cm behind its centre, at its centre's height but with the
  palm pads (0.12 m high) `--clearance` m above the table top, turned to its yaw, the width as in
  `width`; what perception could add to the grasp at best, within the action ranges;
- door opening, `approach`: the approach step undoes the spawn pose (turns by minus the spawn yaw
  and walks to where the unrandomised robot stands), everything after it as the default FSM;
- either task, `fixed`: not an oracle but one action per stage for every episode, whatever the
  state (`--fixed STAGE=a0,a1,...`, repeated; the stages not named get the zero action): what a
  state-independent correction, the simplest thing a policy can learn, reaches.

    python benchmarks/stage_corrections.py --task load_carrying --oracle width --episodes 30
    python benchmarks/stage_corrections.py --task load_carrying --oracle grasp --margin 0.04 \
        --episodes 100 --seed 5000000
    python benchmarks/stage_corrections.py --task door_opening --oracle approach --episodes 30
    python benchmarks/stage_corrections.py --task door_opening --oracle zero --episodes 30
    python benchmarks/stage_corrections.py --task load_carrying --oracle fixed \
        --fixed pre_grasp=0,0,0,0.5,0 --fixed squeeze=0,0,0,-0.8,0 --fixed regrasp=0,0,0,-0.5,0

`--perceived CHECKPOINT` (with `width` or `grasp`): the oracle reads the box from a trained policy's
state estimate (its depth network's estimate of `info["privileged"]`, the paper's Table 1) in place
of the true state: what the grasp reaches with that perception, to tell a perception limit from a
policy that does not learn the correction. CHECKPOINT is a step checkpoint of a run trained with
`aux_weight` (`RUN/checkpoints/step-*.pt`, or the run directory for its newest), which holds the
statistics that turn the estimate back into metres.

    python benchmarks/stage_corrections.py --task load_carrying --oracle grasp --margin 0.04 \
        --episodes 100 --seed 3000000 --perceived runs/box20/checkpoints/step-000007401.pt

Prints how the episodes ended and the success and fall rates. Seeds start at --seed (default
9000, the seeds of docs/results.md's 100-episode comparison).

    python benchmarks/stage_corrections.py --task door_opening --compare policies/door_opening

`--compare POLICY`: no episodes; on --episodes fresh spawns, the policy's deterministic action at
the first stage the oracle corrects (`pre_grasp` for the box, `approach` for the door) against the
oracle's, per action component (correlation and
RMS distance, the zero action's RMS distance for scale): does the policy learn the correction?
"""

from __future__ import annotations

import argparse
import collections
import math
from pathlib import Path

import numpy as np

from locoman.env.gym_env import make_env
from locoman.paths import PROJECT_ROOT
from locoman.wbc.stages import stance_frame

ORACLES = {"load_carrying": ("zero", "width", "grasp", "fixed"), "door_opening": ("zero", "approach", "fixed")}


def _stance(env) -> tuple[float, float, float]:
    """The robot's stance (x, y, yaw) in the world: the frame of the next stage."""
    signals, feet = env.runner.signals, env.runner.controller.description.feet
    frame = stance_frame(signals.frame_pose(feet.left), signals.frame_pose(feet.right))
    return float(frame[0, 3]), float(frame[1, 3]), math.atan2(frame[1, 0], frame[0, 0])


class BoxWidth:
    """Palm separation from the box's true width (its size across the palms, privileged[4])."""

    first_stage = "pre_grasp"

    def __init__(self, env, margin: float):
        stages = env.spec_task.stages
        self.margin = margin
        self.pre_grasp = (stages["pre_grasp"].width, stages["pre_grasp"].action["width"])
        self.squeeze = (stages["squeeze"].width, stages["squeeze"].action["width"])
        self.open = stages["pre_grasp"].width - stages["squeeze"].width  # 0.14 m wider than the squeeze

    def wanted_width(self, stage: str, box_width: float) -> float:
        """`pre_grasp` opens `open` wider than the box; the grasps after it close `margin` inside it."""
        return box_width + self.open if stage == "pre_grasp" else box_width - self.margin

    def __call__(self, env, info) -> np.ndarray:
        action = np.zeros(env.action_space.shape)
        targets = {"pre_grasp": self.pre_grasp, "squeeze": self.squeeze}
        if info["stage"] in targets:
            nominal, term = targets[info["stage"]]
            wanted = self.wanted_width(info["stage"], float(info["privileged"][4]))
            action[term.dims] = (wanted - nominal) / term.scale
        return np.clip(action, -1.0, 1.0)


class BoxGrasp(BoxWidth):
    """Every grasp stage's targets from the true box: position, height over the table, yaw, width.

    `info["privileged"]` holds the box (position in the stance frame, size, sin and cos of 4 x its
    relative yaw) and then the table's top centre, in the frame the next stage starts in.
    """

    PAD_HALF_HEIGHT = 0.06  # the palm pad is 0.12 m along the vertical (docs/robot.md)

    def __init__(self, env, margin: float, clearance: float):
        super().__init__(env, margin)
        self.stages = {name: env.spec_task.stages[name] for name in ("pre_grasp", "squeeze", "regrasp")}
        self.clearance = clearance

    def __call__(self, env, info) -> np.ndarray:
        action = np.zeros(env.action_space.shape)
        stage = self.stages.get(info["stage"])
        if stage is None:
            return action
        p = np.asarray(info["privileged"], float)
        box, size, table_top = p[0:3], p[3:6], p[10]
        height = max(box[2], table_top + self.PAD_HALF_HEIGHT + self.clearance)
        wanted = {
            "center": np.array([box[0] - 0.03, box[1], height]),
            "width": self.wanted_width(info["stage"], size[1]),
            "yaw_deg": math.degrees(math.atan2(p[6], p[7]) / 4),
        }
        nominal = {"center": np.asarray(stage.center, float), "width": stage.width, "yaw_deg": stage.yaw_deg}
        for name, term in stage.action.items():
            action[term.dims] = (wanted[name] - nominal[name]) / term.scale
        return np.clip(action, -1.0, 1.0)


class DoorApproach:
    """The approach step turns and walks the robot to the unrandomised start stance (the door is fixed)."""

    def __init__(self, env):
        nominal = make_env(env.spec_task, randomize=False)
        nominal.reset(seed=0)
        self.home = _stance(nominal)
        self.terms = env.spec_task.stages["approach"].action
        self.dx = env.spec_task.stages["approach"].dx

    def __call__(self, env, info) -> np.ndarray:
        action = np.zeros(env.action_space.shape)
        if info["stage"] != "approach":
            return action
        x, y, yaw = _stance(env)
        world = np.array([self.home[0] + self.dx - x, self.home[1] - y])
        c, s = math.cos(yaw), math.sin(yaw)
        local = np.array([c * world[0] + s * world[1], -s * world[0] + c * world[1]])
        wanted = {"dx": local[0] - self.dx, "dy": local[1], "dtheta_deg": math.degrees(self.home[2] - yaw)}
        for name, term in self.terms.items():
            action[term.dims] = wanted[name] / term.scale
        return np.clip(action, -1.0, 1.0)


class Fixed:
    """The same action at a stage in every episode, whatever the state."""

    def __init__(self, env, fixed: list[str]):
        self.actions: dict[str, np.ndarray] = {}
        for item in fixed:
            stage, _, values = item.partition("=")
            if stage not in env.spec_task.stages:
                raise SystemExit(f"--fixed {item}: no stage {stage!r} (stages: {', '.join(env.spec_task.stages)})")
            try:
                action = np.array([float(v) for v in values.split(",")])
            except ValueError:
                raise SystemExit(f"--fixed {item}: the action is comma-separated numbers") from None
            if action.shape != env.action_space.shape or np.abs(action).max() > 1.0:
                raise SystemExit(f"--fixed {item}: the action is {env.action_space.shape[0]} numbers in [-1, 1]")
            self.actions[stage] = action
        self.zero = np.zeros(env.action_space.shape)

    def __call__(self, env, info) -> np.ndarray:
        return self.actions.get(info["stage"], self.zero)


class Perception:
    """A trained policy's estimate of `info["privileged"]` from its observation, in the state's units."""

    def __init__(self, path: str):
        from locoman.rl import checkpoint
        from locoman.rl.policy import LoadedPolicy

        try:
            payload = (
                checkpoint.load_latest(Path(path), with_replay=False)[0]
                if Path(path).is_dir()
                else checkpoint.load_policy_payload(Path(path))[0]
            )
        except checkpoint.CheckpointError as error:  # one line naming the file, no traceback
            raise SystemExit(f"--perceived: {error}") from None
        net = payload.get("learner", {}).get("net", {})
        if "aux_target.mean" not in net:
            raise SystemExit(
                f"--perceived {path}: needs a step checkpoint (RUN/checkpoints/step-*.pt) of a run trained with "
                "aux_weight > 0: it holds the statistics of the state estimate"
            )
        self.policy = LoadedPolicy(payload, source=path)
        self.mean, self.std = net["aux_target.mean"].numpy(), net["aux_target.std"].numpy()

    def __call__(self, obs) -> np.ndarray:
        return self.policy.estimate(obs) * self.std + self.mean


def compare(env, oracle, policy_path: str, episodes: int, seed: int) -> None:
    from locoman.rl.policy import load_policy

    policy = load_policy(policy_path)
    first = getattr(oracle, "first_stage", "approach")  # the first stage the oracle corrects
    stage = env.spec_task.stages[first]
    policy_actions, oracle_actions = [], []
    for episode in range(episodes):
        obs, info = env.reset(seed=seed + episode)
        while info["stage"] != first:  # the default FSM up to the stage
            obs, _, _, _, info = env.step(np.zeros(env.action_space.shape))
        policy_actions.append(np.asarray(policy(obs)))
        oracle_actions.append(oracle(env, info))
    p, o = np.array(policy_actions), np.array(oracle_actions)
    print(f"{first}: the policy's action against the oracle's on {episodes} spawns (seeds {seed}...)")
    for name, term in stage.action.items():
        for d in np.atleast_1d(term.dims):
            if np.std(o[:, d]) < 1e-9:
                continue
            corr = np.corrcoef(p[:, d], o[:, d])[0, 1]
            print(
                f"  {name}[{d}]: correlation {corr:.2f}, RMS policy - oracle {np.sqrt(np.mean((p[:, d] - o[:, d]) ** 2)):.2f}, "
                f"RMS zero - oracle {np.sqrt(np.mean(o[:, d] ** 2)):.2f}"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", choices=sorted(ORACLES), default="load_carrying")
    parser.add_argument(
        "--oracle", default=None, help="zero, width or grasp (load carrying), approach (door opening) or fixed (either)"
    )
    parser.add_argument(
        "--fixed", action="append", default=[], metavar="STAGE=a0,a1,...", help="--oracle fixed: a stage's action"
    )
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--seed", type=int, default=9000)
    parser.add_argument("--margin", type=float, default=0.03, help="squeeze: palms this far inside the box (m)")
    parser.add_argument(
        "--clearance", type=float, default=0.015, help="grasp: the palm pads' lower edge over the table top (m)"
    )
    parser.add_argument("--compare", default=None, metavar="POLICY", help="a run directory or checkpoint")
    parser.add_argument(
        "--perceived", default=None, metavar="CHECKPOINT", help="width/grasp: the box from this policy's state estimate"
    )
    args = parser.parse_args()
    oracle_name = args.oracle or ORACLES[args.task][1]
    if oracle_name not in ORACLES[args.task]:
        parser.error(f"--oracle for {args.task}: one of {', '.join(ORACLES[args.task])}")
    if (oracle_name == "fixed") != bool(args.fixed):
        parser.error("--oracle fixed takes its actions from --fixed STAGE=a0,a1,... (and only it does)")
    if args.perceived and oracle_name not in ("width", "grasp"):
        parser.error("--perceived replaces the true box of the width and grasp oracles")
    env = make_env(PROJECT_ROOT / "tasks" / f"{args.task}.yaml")
    oracle = {  # only the chosen one is built: DoorApproach steps an environment of its own
        "zero": lambda: lambda env, info: np.zeros(env.action_space.shape),
        "width": lambda: BoxWidth(env, args.margin),
        "grasp": lambda: BoxGrasp(env, args.margin, args.clearance),
        "approach": lambda: DoorApproach(env),
        "fixed": lambda: Fixed(env, args.fixed),
    }[oracle_name]()
    if args.compare:
        compare(env, oracle, args.compare, args.episodes, args.seed)
        return
    perceive = Perception(args.perceived) if args.perceived else None
    ends: collections.Counter[str] = collections.Counter()
    for episode in range(args.episodes):
        obs, info = env.reset(seed=args.seed + episode)
        done = False
        while not done:
            seen = info if perceive is None else {**info, "privileged": perceive(obs)}
            obs, _, done, _, info = env.step(oracle(env, seen))
        reason = info["failure_reason"] or "success condition not met"
        end = (
            "success"
            if info["success"]
            else ("fell" if "fall" in reason or "fell" in reason else reason.split(" in ")[0])
        )
        ends[end] += 1
        print(
            f"seed {args.seed + episode}: {end} (in {info['completed_stage']}, {info['sim_time_s']:.1f} s)", flush=True
        )
    total = args.episodes
    print(
        f"{args.task}, oracle {oracle_name}{' (perceived)' if perceive else ''}: success {ends['success']}/{total} ({100 * ends['success'] / total:.0f} %), "
        f"falls {ends['fell']}/{total}; " + ", ".join(f"{k} {v}" for k, v in ends.most_common())
    )


if __name__ == "__main__":
    main()
