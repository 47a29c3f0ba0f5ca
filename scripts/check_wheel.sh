#!/usr/bin/env bash
# The wheel as a user gets it: build it, install it in a fresh venv (not editable), and from a
# folder outside the clone run the shipped robot, tasks, policies and Gymnasium ids, then install
# the example plugin (examples/plugin) and run its task. Run by .ci/run; exit 1 on any failure.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
PYTHON=${PYTHON:-python3.11}
command -v "$PYTHON" >/dev/null 2>&1 || PYTHON=python3
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
quiet=(-q --disable-pip-version-check)
fail() { echo "check_wheel: $*" >&2; exit 1; }

echo "check_wheel: building the wheel"
"$PYTHON" -m venv "$WORK/venv"
PIP="$WORK/venv/bin/python -m pip"
$PIP install "${quiet[@]}" --upgrade pip
$PIP wheel --disable-pip-version-check --no-deps -w "$WORK/dist" "$ROOT" >"$WORK/build.log" 2>&1 \
  || { cat "$WORK/build.log" >&2; fail "the wheel does not build"; }
# The build backend must not warn (pip's own notes about this machine's package index are not
# the backend's: "WARNING: Location 'file:///...' is ignored").
if grep -iE "warning|deprecat" "$WORK/build.log" | grep -vE "^WARNING: Location '" >&2; then
  fail "the build printed the warnings above"
fi
wheel=$(ls "$WORK"/dist/locoman-*.whl)

echo "check_wheel: installing $(basename "$wheel") into a fresh venv"
$PIP install "${quiet[@]}" torch==2.13.0  # the CPU build on this machine's disk (README)
$PIP install "${quiet[@]}" "$wheel"
BIN="$WORK/venv/bin"
mkdir "$WORK/elsewhere" && cd "$WORK/elsewhere"  # nothing of the clone is on the path from here

"$BIN/python" - "$ROOT" <<'PY'
import sys
from pathlib import Path

import locoman
from locoman.paths import shipped_dir, shipped_policies, shipped_tasks

root = Path(sys.argv[1]).resolve()
package = Path(locoman.__file__).resolve().parent
assert root not in package.parents, f"locoman imported from the clone: {package}"
for kind in ("robots", "tasks", "policies"):
    assert shipped_dir(kind).is_relative_to(package), f"{kind} read from {shipped_dir(kind)}, not the wheel"
assert {"door_opening", "load_carrying", "examples/reach"} <= set(shipped_tasks()), shipped_tasks()
assert set(shipped_policies()) == {"door_opening", "load_carrying"}, shipped_policies()
print(f"check_wheel: locoman {locoman.__version__} from {package}")
PY
"$BIN/locoman" robot info bhr10 --json | "$BIN/python" -c '
import json, sys
info = json.load(sys.stdin)
assert info["name"] == "bhr10" and info["models_agree"], info
print("check_wheel: robot bhr10 found,", len(info["joints"]), "joints")'
"$BIN/locoman" tasks
"$BIN/locoman" validate door_opening load_carrying examples/reach examples/walk
"$BIN/locoman" graph door_opening -o door.svg
"$BIN/python" -c '
import gymnasium as gym
import locoman.env  # registers the ids
env = gym.make("locoman/DoorOpening-v0")
obs, info = env.reset(seed=0)
assert obs["depth"].shape == (64, 64), obs["depth"].shape
print("check_wheel: gym.make(\"locoman/DoorOpening-v0\") reset:", {k: v.shape for k, v in obs.items()})'
"$BIN/locoman" run examples/reach --episodes 1 --json | "$BIN/python" -c '
import json, sys
report = json.load(sys.stdin)
assert report["success_rate"] == 1.0, report
print("check_wheel: examples/reach ran and succeeded")'
"$BIN/locoman" run door_opening --policy door_opening --episodes 1 --no-randomize --json | "$BIN/python" -c '
import json, sys
report = json.load(sys.stdin)
assert report["success_rate"] == 1.0, report
print("check_wheel: the shipped door policy opened the door and walked through")'

echo "check_wheel: installing the example plugin"
$PIP install "${quiet[@]}" "$ROOT/examples/plugin"
"$BIN/locoman" plugins
"$BIN/locoman" validate "$ROOT/examples/plugin/tasks/wave.yaml"
"$BIN/locoman" run "$ROOT/examples/plugin/tasks/wave.yaml" --episodes 2 --json | "$BIN/python" -c '
import json, sys
report = json.load(sys.stdin)
assert report["success_rate"] == 1.0, report
print("check_wheel: the plugin task wave ran and succeeded")'
echo "check_wheel: ok"
