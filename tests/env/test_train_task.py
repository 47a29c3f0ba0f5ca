"""The whole pipeline on a task file: train D4PG on its environment, then run the trained policy."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from locoman.cli import main
from locoman.paths import PROJECT_ROOT

REACH = str(PROJECT_ROOT / "tasks" / "examples" / "reach.yaml")


@pytest.mark.slow
def test_train_on_a_task_file_then_run_the_policy(tmp_path, monkeypatch):
    monkeypatch.setenv("LOCOMAN_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "run"
    trained = CliRunner().invoke(
        main,
        [
            "train",
            REACH,
            "--steps",
            "12",
            "--actors",
            "0",
            "--out",
            str(out),
            "--config",
            "min_replay=4",
            "--config",
            "batch_size=4",
            "--config",
            "samples_per_insert=1",
            "--config",
            "eval_episodes=1",
            "--config",
            "network.conv_stride=4",
        ],
    )
    assert trained.exit_code == 0, trained.output
    summary = json.loads(trained.output.strip().splitlines()[-1])
    assert summary["env_steps"] >= 12 and summary["learner_steps"] >= 1
    ran = CliRunner().invoke(main, ["run", REACH, "--policy", str(out), "--episodes", "1", "--json"])
    assert ran.exit_code == 0, ran.output
    report = json.loads(ran.output)
    assert report["episodes"] == 1 and report["episodes_detail"][0]["stages_completed"] == 2
