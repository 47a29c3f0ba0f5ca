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
