"""`locoman train --backend ray` (issue 15) on a local Ray (loopback only, no dashboard): Pendulum
learns as with local actors, a killed Ray actor is replaced and its steps redone, a lost cluster
stops the run with a checkpoint, SIGTERM checkpoints and exits 1, and --resume continues on the
run's backend. Without Ray, `--backend ray` is a one-line usage error (that test needs no Ray).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from locoman.rl.metrics import read_metrics

RAY_MISSING = "--backend ray needs Ray: pip install 'locoman[ray]'"
SMALL = ["network.policy_layers=[32]", "network.critic_layers=[32]"]
# The local backend's Pendulum settings of tests/rl/test_d4pg_cli.py (its threshold too).
SHORT = [
    "min_replay=300",
    "eval_period=400",
    "eval_episodes=2",
    "checkpoint_period=300",
    "log_period=100",
    "reward_scale=0.1",
    "v_min=-170",
    "v_max=5",
    "network.policy_layers=[256,256]",
    "network.critic_layers=[256,256]",
]


def configs(settings: list[str]) -> list[str]:
    return [argument for setting in settings for argument in ("--config", setting)]


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "locoman", *args]


@pytest.fixture(scope="module")
def ray_address() -> Iterator[str]:
    """A Ray of 2 CPUs started in this process, on loopback, for the module: its GCS address."""
    ray = pytest.importorskip("ray", reason=RAY_MISSING)
    from locoman.rl.ray_actors import loopback_only

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    with loopback_only():
        ray.init(num_cpus=2, include_dashboard=False, logging_level="WARNING")
    try:
        address = ray.get_runtime_context().gcs_address
        assert address.startswith("127.0.0.1:"), address
        yield address
    finally:
        ray.shutdown()


def _descendants(pid: int) -> list[int]:
    found = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split()
    return [each for child in map(int, found) for each in (child, *_descendants(child))]


def _command(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_text().replace("\0", " ")
    except OSError:  # gone
        return ""


def _wait_for(path: Path, process: subprocess.Popen, seconds: float) -> None:
    deadline = time.monotonic() + seconds
    while not path.exists():
        assert process.poll() is None, process.communicate()[1]
        assert time.monotonic() < deadline, f"no {path.name} within {seconds} s"
        time.sleep(0.05)


def test_pendulum_learns_with_ray_actors_and_survives_losing_its_cluster(ray_address, tmp_path):
    """The local backend's CLI test with one Ray actor: the same counts and threshold. Its Ray, the
    one started for the run, loses its GCS after learner step 900; the run stops with a checkpoint,
    its Ray processes are gone, and --resume continues on another cluster (the run's backend)."""
    run = tmp_path / "run"
    process = subprocess.Popen(
        cli("train", "gym:Pendulum-v1", "--backend", "ray", "--actors", "1", "--steps", "2600", "--seed", "1")
        + ["--out", str(run), *configs(SHORT)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    _wait_for(run / "checkpoints" / "step-000000900.json", process, 300)
    ray_processes = _descendants(process.pid)  # the Ray instance the run started: GCS, raylet, agents, workers
    gcs = [pid for pid in ray_processes if "gcs_server" in _command(pid)]
    assert len(gcs) == 1, ray_processes
    os.kill(gcs[0], signal.SIGKILL)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 1 and "Traceback" not in stderr, stderr
    error = [line for line in stderr.splitlines() if line.startswith("error:")]
    assert len(error) == 1 and "lost the connection to the Ray cluster" in error[0], stderr
    assert f"continue with: locoman train gym:Pendulum-v1 --out {run} --resume" in error[0]
    # Ray's two agents of a node whose raylet died end themselves later (they first try to tell the GCS).
    agents = {pid for pid in ray_processes if "Agent" in _command(pid)}
    deadline = time.monotonic() + 10
    while left := [pid for pid in ray_processes if pid not in agents and Path(f"/proc/{pid}").exists()]:
        assert time.monotonic() < deadline, f"Ray processes outlived their run: {[_command(p) for p in left]}"
        time.sleep(0.2)
    records = read_metrics(run)
    newest = json.loads(max((run / "checkpoints").glob("step-*.json")).read_text())
    assert records[-1]["kind"] == "checkpoint" and newest["learner_step"] == records[-1]["learner_step"] >= 900
    config = json.loads((run / "config.json").read_text())
    assert config["backend"] == "ray" and config["address"] is None

    resumed = subprocess.run(
        cli("train", "gym:Pendulum-v1", "--out", str(run), "--resume", "--address", ray_address),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert resumed.returncode == 0, resumed.stderr
    final = json.loads(resumed.stdout.strip().splitlines()[-1])
    # Samples per insert 256 at batch 256: one learner step per environment step after min_replay.
    assert final["env_steps"] == 2600 and final["learner_steps"] == 2600 - 300 + 1
    records = read_metrics(run)
    assert {r["actor"] for r in records if r["kind"] == "episode"} == {0}
    assert all(r["length"] == 200 for r in records if r["kind"] == "episode")
    steps = [r["learner_step"] for r in records if r["kind"] == "train"]
    assert steps == sorted(steps) and len(steps) == len(set(steps))
    # A random policy scores about -1200 on Pendulum; within 2300 learner steps it learns to swing up.
    evals = [r["mean_return"] for r in records if r["kind"] == "eval"]
    assert max(evals) > -700, evals
    assert json.loads((run / "config.json").read_text())["address"] == ray_address


def test_a_killed_ray_actor_is_replaced_and_its_steps_are_redone(ray_address, tmp_path):
    import ray

    from locoman.rl.train import train
    from locoman.spec.training import TrainingSpec, apply_overrides

    spec = apply_overrides(TrainingSpec(), ["min_replay=200", "eval_process=false", "eval_period=1000", *SMALL])
    killed: list[int] = []

    def kill_actor_1(progress) -> None:  # the status line's callback: once a third of the steps arrived
        if not killed and progress.env_steps >= 250:
            ray.kill(ray.get_actor("locoman-actor-1.0"), no_restart=True)
            killed.append(progress.env_steps)

    warnings: list[str] = []
    summary = train(
        "gym:Pendulum-v1",
        tmp_path / "run",
        700,
        spec,
        actors=2,
        report=kill_actor_1,
        warn=warnings.append,
        backend="ray",
    )
    assert killed and killed[0] < 700
    restarts = [r for r in read_metrics(tmp_path / "run") if r["kind"] == "actor_restart"]
    assert [r["actor"] for r in restarts] == [1] and "died" in restarts[0]["error"], restarts
    assert any("actor 1 died" in w and "restarting" in w for w in warnings), warnings
    assert summary["env_steps"] == 700 and summary["learner_steps"] == 700 - 200 + 1  # its lost steps were redone
    deadline = time.monotonic() + 10  # the run stops its actors (ray.kill takes effect at once, asynchronously)
    while left := [name for name in ray.util.list_named_actors() if name.startswith("locoman-")]:
        assert time.monotonic() < deadline, left
        time.sleep(0.1)


def test_sigterm_checkpoints_exits_1_and_resume_keeps_the_backend(ray_address, tmp_path):
    run = tmp_path / "run"
    process = subprocess.Popen(
        cli("train", "gym:Pendulum-v1", "--backend", "ray", "--address", ray_address, "--actors", "1")
        + ["--steps", "5000", "--out", str(run)]
        + configs(["min_replay=200", "checkpoint_period=100", "eval_period=100", "eval_episodes=1", *SMALL]),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    _wait_for(run / "checkpoints" / "step-000000100.json", process, 180)
    process.send_signal(signal.SIGTERM)  # ray.init installs a SIGTERM handler of its own: the run's must win
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 1 and "Traceback" not in stderr, stderr
    assert f"interrupted; continue with: locoman train gym:Pendulum-v1 --out {run} --resume" in stderr
    records = read_metrics(run)
    assert records[-1]["kind"] == "checkpoint"  # the interrupt wrote its own checkpoint last: nothing lost
    interrupted_at = records[-1]["env_steps"]

    resumed = subprocess.run(  # no --backend, no --address: the run's own
        cli("train", "gym:Pendulum-v1", "--out", str(run), "--resume", "--steps", str(interrupted_at + 100)),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert resumed.returncode == 0, resumed.stderr
    assert json.loads(resumed.stdout.strip().splitlines()[-1])["env_steps"] == interrupted_at + 100
    config = json.loads((run / "config.json").read_text())
    assert config["backend"] == "ray" and config["address"] == ray_address


def test_without_ray_the_ray_backend_is_a_one_line_usage_error(tmp_path):
    fake = tmp_path / "site" / "ray"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("raise ModuleNotFoundError(\"No module named 'ray'\", name='ray')\n")
    environment = {**os.environ, "PYTHONPATH": str(tmp_path / "site")}
    out = tmp_path / "run"
    result = subprocess.run(
        cli("train", "gym:Pendulum-v1", "--backend", "ray", "--out", str(out)),
        capture_output=True,
        text=True,
        env=environment,
        timeout=120,
    )
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "pip install 'locoman[ray]'" in errors[0], result.stderr
    assert not out.exists()  # refused before the run directory was made
    local = subprocess.run(  # the default backend never imports Ray
        cli("train", "gym:Pendulum-v1", "--actors", "0", "--steps", "60", "--out", str(out))
        + configs(["min_replay=50", "batch_size=16", "samples_per_insert=16", "eval_episodes=1", *SMALL]),
        capture_output=True,
        text=True,
        env=environment,
        timeout=120,
    )
    assert local.returncode == 0, local.stderr
