#!/usr/bin/env bash
# Set up locoman and run its main job with the embedded defaults (11 minutes on 2 cores once installed):
# check and draw both paper tasks, describe the robot, run each paper task on its default FSM and
# with the policy shipped in policies/ over the same randomised seeds and print the comparison,
# record one trained episode of each as an MP4, and train D4PG briefly on a task file that only a
# policy reading the depth image can solve. Results in out/ (see README.md).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. .venv/bin/activate
export MUJOCO_GL=${MUJOCO_GL:-egl}
mkdir -p out
# randomised episodes per policy (seeds 9000, 9001, ...): the box policy gains ~11 points over its
# default FSM (docs/results.md), which 20 episodes (±7 points) cannot show; 50 give ±4
BOX_EPISODES=${QUICKSTART_BOX_EPISODES:-50}
DOOR_EPISODES=${QUICKSTART_DOOR_EPISODES:-20}  # door: 96 % against 13 %, plain in 20
SEED=9000                                       # never used by the training runs or their evaluations

locoman validate tasks/door_opening.yaml tasks/load_carrying.yaml
locoman graph tasks/door_opening.yaml -o out/door_opening.html
locoman graph tasks/load_carrying.yaml -o out/load_carrying.html
locoman robot info bhr10

for task in load_carrying door_opening; do
  episodes=$BOX_EPISODES
  [ "$task" = door_opening ] && episodes=$DOOR_EPISODES
  policies=(zero)
  [ -d "policies/$task" ] && policies+=("policies/$task")
  for policy in "${policies[@]}"; do
    name=$(basename "$policy")
    echo "== $task, policy $policy: $episodes randomised episodes =="
    locoman run "tasks/$task.yaml" --policy "$policy" --episodes "$episodes" --seed "$SEED" --json \
      > "out/$task-$name.json"
  done
  if [ -d "policies/$task" ]; then
    locoman run "tasks/$task.yaml" --policy "policies/$task" --seed "$SEED" --video "out/$task-trained.mp4" \
      --video-size 480x360 --video-fps 15 \
      > /dev/null
  fi
done

python - <<'EOF'
import json
import math
from pathlib import Path

print("\nDefault FSM (every action 0) against the shipped policy, on the same randomised seeds")
print("(success with its 95 % Wilson interval; the 100-seed figures are in docs/results.md):")
print(f"{'task':<15} {'policy':<24} {'episodes':>8} {'success':>16} {'falls':>6} {'mean return':>12}")
for task in ("load_carrying", "door_opening"):
    for path in sorted(Path("out").glob(f"{task}-*.json")):
        report = json.loads(path.read_text())
        policy = path.stem[len(task) + 1:]
        policy = "default FSM" if policy == "zero" else f"policies/{policy}"
        n, p, z = report["episodes"], report["success_rate"], 1.96
        centre, half = (p + z * z / (2 * n)), z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
        low, high = ((centre + sign * half) / (1 + z * z / n) for sign in (-1, 1))
        success = f"{100 * p:.0f}% [{100 * low:.0f}-{100 * high:.0f}]"
        print(f"{task:<15} {policy:<24} {n:>8} {success:>16} {100 * report['fall_rate']:>5.0f}%"
              f" {report['mean_return']:>12.2f}")
EOF

# D4PG on a task file: walk up to a table whose distance only the depth image shows (its default
# FSM succeeds ~30 % of the time); ~500 stages, a few minutes, with the progress line.
rm -rf out/approach_table
locoman train tasks/examples/approach_table.yaml --out out/approach_table
locoman eval tasks/examples/approach_table.yaml out/approach_table --episodes 20 --seed "$SEED"
locoman run tasks/examples/approach_table.yaml --policy zero --episodes 20 --seed "$SEED"
locoman plot "D4PG=out/approach_table" -o out/approach_table.png
echo "Done: diagrams out/*.html, videos out/*-trained.mp4, reports out/*.json, learning curve out/approach_table.png."
