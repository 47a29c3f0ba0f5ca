"""The trained policies shipped in policies/: complete, small, and loadable for their task."""

from __future__ import annotations

import json

import numpy as np
import pytest

from locoman.paths import PROJECT_ROOT

POLICIES = sorted(path for path in (PROJECT_ROOT / "policies").glob("*") if path.is_dir())


@pytest.mark.parametrize("folder", POLICIES, ids=[path.name for path in POLICIES])
def test_a_shipped_policy_is_complete_and_acts_on_its_task(folder):
    import locoman.env
    from locoman.rl.envs import observation_layout
    from locoman.rl.metrics import read_metrics
    from locoman.rl.policy import load_policy

    task = PROJECT_ROOT / "tasks" / f"{folder.name}.yaml"
    assert task.is_file(), f"{folder} has no task file {task}"
    size = sum(path.stat().st_size for path in folder.rglob("*") if path.is_file())
    assert size <= 25 * 2**20
    for name in ("config.json", "metrics.jsonl", "curve.png", "checkpoints/best.pt", "checkpoints/best.json"):
        assert (folder / name).is_file(), name
    config = json.loads((folder / "config.json").read_text())
    assert config["target"].endswith(f"{folder.name}.yaml")
    assert any(record["kind"] == "eval" for record in read_metrics(folder))

    policy = load_policy(folder)
    env = locoman.env.make_env(task)
    assert policy.layout == observation_layout(env.observation_space)
    obs, _ = env.reset(seed=0)
    action = policy(obs)
    assert action.shape == env.action_space.shape and np.all(np.abs(action) <= 1.0)


def _resettle(source: str, settings: dict[str, str]) -> str:
    """The task file with each named `training:` setting's line replaced (so a changed task stays valid)."""
    lines = source.splitlines(keepends=True)
    for setting, line in settings.items():
        lines = [line if old.startswith(f"  {setting}:") else old for old in lines]
    return "".join(lines)


@pytest.mark.parametrize(
    "old, new, reason, training",
    [
        (
            "com_position, com_velocity, trunk_orientation",
            "com_position, trunk_orientation",
            "observation.proprio: the task's 11 terms give 44 values, the policy reads 47",
            {},
        ),
        (
            "size: [64, 64]",
            "size: [32, 32]",
            "observation.depth.size: the task's is [32, 32], the policy reads 64x64",
            {},
        ),
        # a per-index sigma names five indices: the six-index task gets one sigma for all
        (
            "action_size: 5",
            "action_size: 6",
            "action_size: the task's is 6, the policy gives 5",
            {"sigma": "  sigma: 0.3\n"},
        ),
        # stage names in training settings need the one-hot: the task without it drops them
        (
            "stage_onehot: true",
            "stage_onehot: false",
            "observation.stage_onehot: false in the task, the policy reads a one-hot of 12 stages",
            {"aux_stages": "", "residual_alpha_stages": ""},
        ),
    ],
)
def test_a_task_the_policy_was_not_trained_for_is_refused_in_one_line_naming_the_field(
    tmp_path, old, new, reason, training
):
    import subprocess
    import sys

    source = (PROJECT_ROOT / "tasks" / "load_carrying.yaml").read_text()
    assert old in source
    task = tmp_path / "changed.yaml"
    task.write_text(_resettle(source.replace(old, new, 1), training))
    policy = PROJECT_ROOT / "policies" / "load_carrying"
    for command in (["run", task, "--policy", policy, "--jobs", "1"], ["eval", task, policy, "--episodes", "1"]):
        result = subprocess.run(
            [sys.executable, "-m", "locoman", *map(str, command)], capture_output=True, text=True, timeout=120
        )
        assert result.returncode == 2, result.stderr  # refused before any episode (docs/cli.md)
        assert result.stdout == "" and "Traceback" not in result.stderr
        (line,) = result.stderr.strip().splitlines()
        assert reason in line and str(policy) in line, line
