#!/usr/bin/env bash
# Set up locoman and run its main job with the embedded defaults: check both paper tasks, draw
# their state machines, describe the robot, run the box task in physics, and train the built-in
# D4PG on Pendulum (see README.md).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. .venv/bin/activate
mkdir -p out
locoman validate tasks/door_opening.yaml tasks/load_carrying.yaml
locoman graph tasks/door_opening.yaml -o out/door_opening.html
locoman graph tasks/load_carrying.yaml -o out/load_carrying.html
locoman robot info bhr10
locoman run tasks/load_carrying.yaml --policy zero --no-randomize
# D4PG on Pendulum-v1 with the measured settings of docs/training.md (about 5 minutes)
python benchmarks/d4pg_pendulum.py --seeds 0 --out out/pendulum
echo "Done: diagrams in out/*.html, the trained policy in out/pendulum/seed-0/."
