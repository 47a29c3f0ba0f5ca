"""The RL layer learns a stage correction at all: a short D4PG run on a task whose default FSM
fails unless the policy reads the scene from depth (tasks/examples/approach_table.yaml)."""

from __future__ import annotations

import numpy as np
import pytest

from locoman.paths import PROJECT_ROOT

TASK = PROJECT_ROOT / "tasks" / "examples" / "approach_table.yaml"
FRESH_SEEDS = range(5000, 5030)  # never used by the run (exploration: 1, 2, ...; evaluation: 10^6 + i)


def _success(env, act) -> tuple[float, list[float]]:
    wins, actions = [], []
    for seed in FRESH_SEEDS:
        obs, _ = env.reset(seed=seed)
        action = act(obs)
        actions.append(float(action[0]))
        _, _, terminated, truncated, info = env.step(action)
        assert terminated and not truncated
        wins.append(info["success"])
    return float(np.mean(wins)), actions


@pytest.mark.slow
def test_a_short_run_learns_the_correction_the_default_fsm_lacks(tmp_path, monkeypatch):
    import locoman.env
    from locoman.cli.train_commands import _base_spec
    from locoman.rl.policy import load_policy
    from locoman.rl.train import train

    monkeypatch.setenv("LOCOMAN_CACHE", str(tmp_path / "cache"))
    spec = _base_spec(str(TASK))
    summary = train(str(TASK), tmp_path / "run", spec.steps, spec)
    assert summary["env_steps"] == 500 and summary["learner_steps"] >= 700

    env = locoman.env.make_env(TASK)
    zero, _ = _success(env, lambda obs: np.zeros(1, np.float32))
    policy = load_policy(tmp_path / "run")
    trained, actions = _success(env, policy)
    # the default FSM wins when the table happens to stand near its nominal place; the policy moves
    # the walk's end by the table's offset (the oracle wins every time)
    assert zero <= 0.5 and trained >= 0.75 and trained >= zero + 0.3, (zero, trained)
    assert np.std(actions) > 0.2  # a correction that depends on what the camera sees, not a constant
