"""End to end through the CLI: a shortened Pendulum run with 2 actor processes, eval, kill -9, resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from locoman.rl.metrics import read_metrics

SHORT = [
    "--config",
    "min_replay=300",
    "--config",
    "eval_period=400",
    "--config",
    "eval_episodes=2",
    "--config",
    "checkpoint_period=300",
    "--config",
    "log_period=100",
    "--config",
    "reward_scale=0.1",
    "--config",
    "v_min=-170",
    "--config",
    "v_max=5",
    "--config",
    "network.policy_layers=[256,256]",
    "--config",
    "network.critic_layers=[256,256]",
]


def run_cli(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "locoman", *args], capture_output=True, text=True, timeout=timeout)


def _assert_one_line_error(result: subprocess.CompletedProcess, code: int, text: str) -> None:
    assert result.returncode == code, result.stderr
    assert "Traceback" not in result.stderr
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and text in errors[0], result.stderr


@pytest.mark.slow
def test_train_eval_kill_and_resume_pendulum_with_two_actors(tmp_path):
    run = tmp_path / "run"
    result = run_cli(
        "train", "gym:Pendulum-v1", "--steps", "1400", "--actors", "2", "--seed", "1", "--out", str(run), *SHORT
    )
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    # Samples per insert 256 at batch 256: one learner step per environment step after min_replay.
    assert summary["env_steps"] == 1400 and summary["learner_steps"] == 1400 - 300 + 1

    records = read_metrics(run)
    kinds = {record["kind"] for record in records}
    assert {"episode", "train", "eval", "checkpoint", "end"} <= kinds
    episodes = [r for r in records if r["kind"] == "episode"]
    assert {r["actor"] for r in episodes} == {0, 1} and all(r["length"] == 200 for r in episodes)
    evals = [r for r in records if r["kind"] == "eval"]
    assert [r["learner_step"] for r in evals] == [400, 800, 1101]
    assert list((run / "tensorboard").glob("events.out.tfevents.*"))
    names = {p.name for p in (run / "checkpoints").iterdir()}
    assert {"best.pt", "best.json", "step-000001101.pt", "step-000001101.replay.pt", "step-000000900.json"} <= names

    # `locoman eval` on the same episodes (the run evaluates on seeds seed + 1e6, ...) reproduces the best figure.
    evaluation = run_cli("eval", "gym:Pendulum-v1", str(run), "--episodes", "2", "--seed", "1000001", "--json")
    assert evaluation.returncode == 0, evaluation.stderr
    scores = json.loads(evaluation.stdout)
    assert len(scores["returns"]) == 2 and scores["success_rate"] is None
    best = json.loads((run / "checkpoints" / "best.json").read_text())
    assert best["eval_return"] == max(r["mean_return"] for r in evals)
    assert scores["mean_return"] == pytest.approx(best["eval_return"], abs=1e-3)

    # Continue to 2600 steps, kill -9 the learner after its first new checkpoint, corrupt that checkpoint.
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "locoman",
            "train",
            "gym:Pendulum-v1",
            "--steps",
            "2600",
            "--out",
            str(run),
            "--resume",
            *SHORT[:8],
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    sidecar = run / "checkpoints" / "step-000001500.json"
    deadline = time.monotonic() + 300
    while not sidecar.exists() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert sidecar.exists(), process.stderr.read() if process.poll() is not None else "no checkpoint in time"
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    deadline = time.monotonic() + 15  # its actors notice the dead learner and exit
    while subprocess.run(["pgrep", "-s", str(process.pid)], capture_output=True).stdout.split():
        assert time.monotonic() < deadline, "actor processes outlived their learner"
        time.sleep(0.2)
    newest = max((run / "checkpoints").glob("step-*.json")).with_suffix(".pt")
    newest.write_bytes(newest.read_bytes()[:-64])  # torn file: its checksum no longer matches

    resumed = run_cli("train", "gym:Pendulum-v1", "--steps", "2600", "--out", str(run), "--resume", *SHORT[:8])
    assert resumed.returncode == 0, resumed.stderr
    assert f"skipping checkpoint {newest.stem}" in resumed.stderr
    final = json.loads(resumed.stdout.strip().splitlines()[-1])
    assert final["env_steps"] == 2600 and final["learner_steps"] == 2600 - 300 + 1  # nothing restarted from 0
    records = read_metrics(run)
    steps = [r["learner_step"] for r in records if r["kind"] == "train"]
    assert steps == sorted(steps) and len(steps) == len(set(steps))  # the killed session's tail was dropped
    # A random policy scores about -1200 on Pendulum; within 2300 learner steps it learns to swing up.
    evals = [r["mean_return"] for r in records if r["kind"] == "eval"]
    assert max(evals) > -700, evals


def test_bad_config_key_is_a_usage_error_with_a_suggestion(tmp_path):
    result = run_cli("train", "gym:Pendulum-v1", "--out", str(tmp_path / "r"), "--config", "replay.prority=td")
    _assert_one_line_error(result, 2, "did you mean 'replay.priority'?")


def test_a_learner_device_this_machine_lacks_is_a_usage_error_before_anything_is_written(tmp_path):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA: device=cuda is valid here")
    result = run_cli("train", "gym:Pendulum-v1", "--out", str(tmp_path / "r"), "--config", "device=cuda")
    _assert_one_line_error(result, 2, "training.device 'cuda': no CUDA device is available")
    assert not (tmp_path / "r").exists()
    bad = run_cli("train", "gym:Pendulum-v1", "--out", str(tmp_path / "r"), "--config", "device=gpu")
    _assert_one_line_error(bad, 2, "device")
    assert not (tmp_path / "r").exists()


def test_task_file_target_without_the_task_environment_is_a_clear_error(tmp_path, monkeypatch):
    import locoman.env
    from locoman.rl.envs import TargetError, make_env

    task = tmp_path / "door.yaml"
    task.write_text("task: door_opening\n")
    monkeypatch.delattr(locoman.env, "make_env", raising=False)  # as before issue 5 landed
    with pytest.raises(TargetError, match=r"locoman\.env\.make_env") as error:
        make_env(str(task))
    assert "\n" not in str(error.value)
    missing = run_cli("train", str(tmp_path / "nope.yaml"), "--out", str(tmp_path / "r"))
    _assert_one_line_error(missing, 2, "no such task file")


@pytest.mark.parametrize(
    "args, code, text",
    [
        (["train", "gym:NoSuchEnv-v9", "--out", "{tmp}/r"], 2, "gym:NoSuchEnv-v9"),
        (["train", "gym:Pendulum-v1", "--out", "{tmp}/none", "--resume"], 2, "not a locoman run directory"),
        (["eval", "gym:Pendulum-v1", "{tmp}/none"], 2, "no such run directory"),
        (["eval", "gym:Pendulum-v1", "{tmp}"], 2, "no complete checkpoint"),
        (
            ["train", "gym:Pendulum-v1", "--out", "{tmp}/r", "--config", "sigma=[0.3,0.6]"],
            2,
            "sigma lists 2 values for gym:Pendulum-v1's action of 1",
        ),
        (
            [
                "train",
                "gym:Pendulum-v1",
                "--out",
                "{tmp}/r",
                "--config",
                "focus.probability=0.5",
                "--config",
                "focus.randomize={x: {offset: [0, 1]}}",
            ],
            2,
            "focus: gym:Pendulum-v1 has no randomised parameters to focus",
        ),
    ],
)
def test_usage_errors_are_one_line(tmp_path, args, code, text):
    result = run_cli(*[a.replace("{tmp}", str(tmp_path)) for a in args])
    _assert_one_line_error(result, code, text)


def test_resume_refuses_to_change_the_networks(tmp_path):
    (tmp_path / "config.json").write_text(
        json.dumps({"target": "gym:Pendulum-v1", "steps": 10, "actors": 1, "training": {}})
    )
    result = run_cli("train", "gym:Pendulum-v1", "--out", str(tmp_path), "--resume", "--config", "atoms=11")
    _assert_one_line_error(result, 2, "cannot change")


def test_an_existing_run_is_not_overwritten_without_resume(tmp_path):
    (tmp_path / "config.json").write_text("{}")
    result = run_cli("train", "gym:Pendulum-v1", "--out", str(tmp_path))
    _assert_one_line_error(result, 2, "--resume")
    assert (tmp_path / "config.json").read_text() == "{}"


def test_a_dead_actor_is_restarted_and_training_goes_on(tmp_path, monkeypatch):
    from locoman.rl.train import train
    from locoman.spec.training import TrainingSpec

    monkeypatch.setenv("LOCOMAN_TEST_CRASH_DIR", str(tmp_path))
    monkeypatch.syspath_prepend(str(Path(__file__).parent))  # the spawned actors import crashing_env
    spec = TrainingSpec(
        min_replay=200, eval_period=1000, eval_episodes=1, network={"policy_layers": [32], "critic_layers": [32]}
    )
    warnings = []
    summary = train(
        "gym:crashing_env:CrashOncePendulum-v0", tmp_path / "run", 700, spec, actors=2, warn=warnings.append
    )
    assert (tmp_path / "crashed").exists()
    restarts = [r for r in read_metrics(tmp_path / "run") if r["kind"] == "actor_restart"]
    assert len(restarts) == 1 and restarts[0]["exitcode"] == 3
    assert any("restarting" in w for w in warnings)
    assert summary["env_steps"] == 700 and summary["learner_steps"] == 700 - 200 + 1  # its lost steps were redone


def test_in_process_actor_runs_are_reproducible_and_resume_without_a_checkpoint_starts_over(tmp_path):
    from locoman.rl.train import train
    from locoman.spec.training import TrainingSpec

    spec = TrainingSpec(
        min_replay=100, eval_period=150, eval_episodes=1, seed=5, network={"policy_layers": [32], "critic_layers": [32]}
    )
    first = train("gym:Pendulum-v1", tmp_path / "a", 400, spec, actors=0)
    second = train("gym:Pendulum-v1", tmp_path / "b", 400, spec, actors=0)
    assert first["final_eval_return"] == second["final_eval_return"]

    def evals(run):
        return [r["mean_return"] for r in read_metrics(tmp_path / run) if r["kind"] == "eval"]

    assert evals("a") == evals("b") and len(evals("a")) == 3

    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "config.json").write_text((tmp_path / "a" / "config.json").read_text())
    warnings = []
    resumed = train("gym:Pendulum-v1", tmp_path / "c", 400, spec, actors=0, resume=True, warn=warnings.append)
    assert any("no checkpoint yet" in w for w in warnings)
    assert resumed["final_eval_return"] == first["final_eval_return"]


def test_sigterm_checkpoints_and_exits_1_with_the_resume_command(tmp_path):
    run = tmp_path / "run"
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "locoman",
            "train",
            "gym:Pendulum-v1",
            "--steps",
            "5000",
            "--actors",
            "1",
            "--out",
            str(run),
            "--config",
            "min_replay=200",
            "--config",
            "checkpoint_period=100",
            "--config",
            "network.policy_layers=[32]",
            "--config",
            "network.critic_layers=[32]",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 120
    while not (run / "checkpoints" / "step-000000100.json").exists() and time.monotonic() < deadline:
        assert process.poll() is None, process.stderr.read()
        time.sleep(0.05)
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 1 and "Traceback" not in stderr
    assert f"interrupted; continue with: locoman train gym:Pendulum-v1 --out {run} --resume" in stderr
    newest = json.loads(max((run / "checkpoints").glob("step-*.json")).read_text())
    records = read_metrics(run)
    assert records[-1]["kind"] == "checkpoint"  # the interrupt wrote its own checkpoint last: nothing lost
    assert newest["learner_step"] == max(r["learner_step"] for r in records) >= 100


def test_a_task_file_trains_with_the_fig4_network_and_fsm_priorities(tmp_path):
    import locoman.env

    if not hasattr(locoman.env, "make_env"):
        pytest.skip("locoman.env.make_env (issue 5) is not available")
    import numpy as np
    import torch

    from locoman.paths import PROJECT_ROOT
    from locoman.rl.policy import load_policy
    from locoman.rl.train import train
    from locoman.spec.training import TrainingSpec

    task = str(PROJECT_ROOT / "tasks" / "door_opening.yaml")
    spec = TrainingSpec(
        min_replay=4,
        batch_size=4,
        samples_per_insert=4,
        eval_period=1000,
        eval_episodes=1,
        network={"conv_stride": 4},
        replay={"priority": "fsm"},
    )
    summary = train(task, tmp_path / "run", 10, spec, actors=0)
    assert summary["env_steps"] == 10 and summary["learner_steps"] == 10 - 4 + 1
    replay = torch.load(max((tmp_path / "run" / "checkpoints").glob("step-*.replay.pt")), weights_only=True)
    assert replay["data/obs/depth"].shape[1:] == (64, 64) and replay["data/obs/proprio"].shape[1:] == (47,)
    distance = replay["data/distance_to_goal"].numpy()
    expected = [spec.replay.fsm.priority(float(d)) for d in distance]
    assert np.allclose(replay["priorities"].numpy(), expected)  # eq. 6 from info["distance_to_goal"]
    evals = [r for r in read_metrics(tmp_path / "run") if r["kind"] == "eval"]
    assert evals and evals[-1]["success_rate"] is not None  # the task reports success

    policy = load_policy(tmp_path / "run")
    env = locoman.env.make_env(task)
    obs, _ = env.reset(seed=0)
    action = policy(obs)
    assert action.shape == env.action_space.shape and np.all(np.abs(action) <= 1)


def test_td_priorities_follow_the_learners_td_errors_in_a_run(tmp_path):
    import numpy as np
    import torch

    from locoman.rl.train import train
    from locoman.spec.training import TrainingSpec

    spec = TrainingSpec(
        min_replay=100,
        eval_period=1000,
        eval_episodes=1,
        checkpoint_period=1000,
        replay={"priority": "td"},
        network={"policy_layers": [32], "critic_layers": [32]},
    )
    train("gym:Pendulum-v1", tmp_path / "run", 300, spec, actors=0)
    replay = torch.load(max((tmp_path / "run" / "checkpoints").glob("step-*.replay.pt")), weights_only=True)
    priorities = replay["priorities"].numpy()
    assert len(priorities) == 300 - 4  # n-step windows still open at the end are not stored
    assert len(np.unique(np.round(priorities, 6))) > 100  # sampled items carry (|delta| + eps)^alpha
    assert json.loads(replay["meta"])["priority"] == "td"
