"""Run directories under hostile or careless use (issue 13): nothing a run wrote is lost, every
refusal is one line with exit code 2, and damaged checkpoints fall back to the one before."""

from __future__ import annotations

import json
import multiprocessing
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from locoman.paths import PROJECT_ROOT
from locoman.processes import children_ignore_interrupts
from locoman.rl import checkpoint
from locoman.rl.metrics import read_metrics
from locoman.rl.train import RunDirError, open_run_dir, train
from locoman.spec.training import TrainingSpec

# One learner step per environment step, checkpoints at learner steps 50, 100, 150 and the final 151.
TINY = TrainingSpec(
    min_replay=50,
    batch_size=16,
    samples_per_insert=16,
    eval_period=50,
    eval_episodes=1,
    checkpoint_period=50,
    log_period=50,
    network={"policy_layers": [16], "critic_layers": [16]},
)
TASK = str(PROJECT_ROOT / "tasks" / "examples" / "approach_table.yaml")


def run_cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "locoman", *map(str, args)], capture_output=True, text=True, timeout=timeout
    )


def assert_one_line_error(result: subprocess.CompletedProcess, code: int, *texts: str) -> str:
    assert result.returncode == code, result.stderr
    assert "Traceback" not in result.stderr and "weights_only" not in result.stderr, result.stderr
    errors = [line for line in result.stderr.splitlines() if line.lower().startswith("error:")]
    assert len(errors) == 1, result.stderr
    for text in texts:
        assert text in errors[0], result.stderr
    return errors[0]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    """A finished 200-step Pendulum run (the test's copy of it is `run`)."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        run = tmp_path_factory.mktemp("tiny") / "run"
        train("gym:Pendulum-v1", run, 200, TINY, actors=0)
    finally:
        torch.set_num_threads(previous)
    return run


@pytest.fixture
def run(tiny_run, tmp_path) -> Path:
    copy = tmp_path / "run"
    shutil.copytree(tiny_run, copy)
    return copy


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {
        str(path.relative_to(folder)): path.read_bytes()
        for path in sorted(folder.rglob("*"))
        if path.is_file() and path.name != "lock" and "tensorboard" not in path.parts
    }


def _sidecars(run: Path) -> list[str]:
    return [path.stem for path in checkpoint.complete_checkpoints(run)]


# -- data loss ----------------------------------------------------------------------------------------------------


def test_resume_without_a_usable_checkpoint_refuses_and_changes_nothing(run):
    for sidecar in (run / "checkpoints").glob("step-*.json"):
        sidecar.unlink()
    before = _snapshot(run)
    result = run_cli("train", "gym:Pendulum-v1", "--out", run, "--resume", "--steps", "300")
    assert_one_line_error(
        result, 2, "no usable checkpoint", "records up to learner step 151", "best.pt (eval", "nothing was changed"
    )
    assert _snapshot(run) == before  # metrics.jsonl, best.pt and config.json as they were


def test_resume_when_every_checkpoint_is_damaged_refuses_too(run):
    for path in (run / "checkpoints").glob("step-*.pt"):
        path.write_bytes(path.read_bytes()[:100])
    before = _snapshot(run)
    warnings = []
    with pytest.raises(RunDirError, match="no usable checkpoint"):
        train("gym:Pendulum-v1", run, 300, TINY, actors=0, resume=True, warn=warnings.append)
    assert len([w for w in warnings if "skipping checkpoint" in w]) == 2
    assert _snapshot(run) == before


@pytest.mark.parametrize(
    "left, text",
    [(["best.pt", "best.json"], "holds best.pt (eval"), (["best.json"], "holds 1 file(s) in checkpoints/")],
)
def test_resume_with_only_a_best_policy_left_refuses(run, left, text):
    (run / "metrics.jsonl").unlink()
    for path in (run / "checkpoints").iterdir():
        if path.name not in left:
            path.unlink()
    with pytest.raises(RunDirError, match=re.escape(text)):
        train("gym:Pendulum-v1", run, 300, TINY, actors=0, resume=True)
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == sorted(left)


_HOLDER = """
import sys, time
from locoman.rl.train import open_run_dir
with open_run_dir(sys.argv[1], resume=True):
    print("locked", flush=True)
    time.sleep(120)
"""


def test_a_live_run_locks_its_directory_and_a_killed_ones_lock_is_taken_over(run):
    holder = subprocess.Popen([sys.executable, "-c", _HOLDER, str(run)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        before = _snapshot(run)
        resumed = run_cli("train", "gym:Pendulum-v1", "--out", run, "--resume")
        assert_one_line_error(resumed, 2, "in use by another run", f"pid {holder.pid} on ")
        fresh = run_cli("train", "gym:Pendulum-v1", "--out", run)
        assert_one_line_error(fresh, 2, "in use by another run", f"pid {holder.pid} on ")
        with pytest.raises(RunDirError, match=f"pid {holder.pid}"):  # the API takes the same lock
            train("gym:Pendulum-v1", run, 300, TINY, actors=0, resume=True)
        assert _snapshot(run) == before
    finally:
        holder.kill()  # kill -9: the kernel releases its lock
        holder.wait()
    assert json.loads((run / "lock").read_text())["pid"] == holder.pid  # a stale lock file stays behind
    summary = train("gym:Pendulum-v1", run, 230, TINY, actors=0, resume=True)
    assert summary["env_steps"] == 230
    assert json.loads((run / "lock").read_text())["pid"] == os.getpid()


def test_nested_use_of_the_lock_in_one_process_is_allowed(tmp_path):
    with open_run_dir(tmp_path / "new", resume=False) as folder:
        with open_run_dir(folder, resume=False):
            pass
        assert sorted(p.name for p in folder.iterdir()) == ["lock"]


def test_a_foreign_non_empty_out_is_refused_and_left_untouched(tmp_path):
    foreign = tmp_path / "mine"
    (foreign / "checkpoints").mkdir(parents=True)
    (foreign / "notes.txt").write_text("my notes\n")
    (foreign / "metrics.jsonl").write_text('{"kind": "eval", "learner_step": 5, "mean_return": 3.0}\n')
    (foreign / "checkpoints" / "best.pt").write_bytes(b"someone else's weights")
    before = _snapshot(foreign)
    fresh = run_cli("train", "gym:Pendulum-v1", "--out", foreign, "--steps", "200")
    assert_one_line_error(fresh, 2, "is not empty", "not a locoman run", "notes.txt")
    resumed = run_cli("train", "gym:Pendulum-v1", "--out", foreign, "--resume")
    assert_one_line_error(resumed, 2, "not a locoman run directory")
    assert _snapshot(foreign) == before and not (foreign / "lock").exists()


@pytest.mark.parametrize(
    "config, text",
    [
        ({"foo": 1}, "not a locoman run directory"),
        ([], "not a locoman run directory"),
        ({"target": 5, "steps": 10, "actors": 0, "training": {}}, "not a locoman run directory"),
        (
            {"target": "gym:Pendulum-v1", "steps": 10, "actors": 0, "training": {"atoms": "many"}},
            "invalid training settings",
        ),
    ],
)
def test_resume_of_a_foreign_config_json_is_one_line(tmp_path, config, text):
    (tmp_path / "config.json").write_text(json.dumps(config))
    assert_one_line_error(run_cli("train", "gym:Pendulum-v1", "--out", tmp_path, "--resume"), 2, text)


def test_a_fallback_resume_sets_the_damaged_checkpoint_aside_and_never_prunes_the_good_one(run):
    newest = run / "checkpoints" / "step-000000151.pt"
    data = bytearray(newest.read_bytes())
    data[len(data) // 2] ^= 0xFF
    newest.write_bytes(bytes(data))
    warnings = []
    train("gym:Pendulum-v1", run, 260, TINY, actors=0, resume=True, warn=warnings.append)
    assert any("set aside the damaged checkpoint step-000000151" in w for w in warnings)
    names = {path.name for path in (run / "checkpoints").iterdir()}
    assert {"step-000000151.pt.damaged", "step-000000151.json.damaged"} <= names  # kept, never loaded again
    kept = _sidecars(run)
    assert len(kept) == 2 and "step-000000151" not in kept
    for stem in kept:  # both kept checkpoints are good ones
        checkpoint._verified(run / "checkpoints" / f"{stem}.json", with_replay=True)
    steps = [r["learner_step"] for r in read_metrics(run) if r["kind"] == "checkpoint"]
    assert steps == sorted(steps) and 151 not in steps  # the lost checkpoint's records were dropped


def test_pruning_keeps_the_checkpoint_a_resume_restored(tmp_path):
    for step in (100, 200):
        checkpoint.save(tmp_path, step, {"w": torch.full((2,), float(step))}, None, {})
    (tmp_path / "checkpoints" / "step-000000200.pt").write_bytes(b"torn")
    skipped = []
    _, _, info = checkpoint.load_latest(tmp_path, warn=lambda m: None, skipped=skipped)
    assert info["learner_step"] == 100
    for sidecar in skipped:
        checkpoint.set_aside(sidecar)
    checkpoint.save(tmp_path, 150, {"w": torch.zeros(2)}, None, {})
    assert _sidecars(tmp_path) == ["step-000000150", "step-000000100"]


def test_a_resume_after_lost_work_does_not_replace_a_better_best_pt(run):
    # The newest checkpoint knows no evaluation yet; best.pt was evaluated after it, in the lost work.
    folder = run / "checkpoints"
    payload, replay, info = checkpoint.load_latest(run)
    payload["counters"]["best_return"] = None
    checkpoint.save(
        run,
        info["learner_step"],
        {k: v for k, v in payload.items() if k != "format"},
        replay,
        {k: v for k, v in info.items() if k not in ("format", "learner_step", "sha256")},
    )
    best = folder / "best.json"
    info = json.loads(best.read_text())
    info["eval_return"] = 1e9
    best.write_text(json.dumps(info))
    policy = (run / "checkpoints" / "best.pt").read_bytes()
    train("gym:Pendulum-v1", run, 260, TINY, actors=0, resume=True)
    assert (run / "checkpoints" / "best.pt").read_bytes() == policy
    assert json.loads(best.read_text())["eval_return"] == 1e9


@pytest.mark.parametrize(
    "sidecar",
    [
        '{"sha256": 5}',
        "[]",
        '{"sha256": {"pt": 3}, "learner_step": 151}',
        '{"sha256": {"pt": "00"}}',
        '"text"',
        "\x00\xff binary",
    ],
)
def test_a_sidecar_of_the_wrong_shape_falls_back_to_the_checkpoint_before(run, sidecar):
    (run / "checkpoints" / "step-000000151.json").write_text(sidecar)
    warnings = []
    _, _, info = checkpoint.load_latest(run, with_replay=False, warn=warnings.append)
    assert info["learner_step"] == 150 and len(warnings) == 1 and "step-000000151" in warnings[0]
    assert "not a checkpoint sidecar" in warnings[0] or "not valid JSON" in warnings[0]
    train("gym:Pendulum-v1", run, 200, TINY, actors=0, resume=True, warn=warnings.append)  # no TypeError
    assert (run / "checkpoints" / "step-000000151.json.damaged").exists()  # resumed from the one before


def test_eval_falls_back_past_a_wrong_shaped_sidecar_and_a_wrong_shaped_best(run):
    (run / "checkpoints" / "step-000000151.json").write_text('{"sha256": 5}')
    (run / "checkpoints" / "best.json").write_text("[]")
    result = run_cli("eval", "gym:Pendulum-v1", run, "--episodes", "1", "--json")
    assert result.returncode == 0, result.stderr
    assert "best checkpoint unusable" in result.stderr and "skipping checkpoint step-000000151" in result.stderr
    assert len(json.loads(result.stdout)["returns"]) == 1


# -- one-line errors ----------------------------------------------------------------------------------------------


class _Exploit:
    def __reduce__(self):
        return (os.system, ("true",))


def _bad_policy_files(folder: Path, run: Path) -> dict[str, Path]:
    files = {
        "garbage": random.Random(0).randbytes(3000),
        # past the zip check into torch's reader: random bytes there failed with IndexError, ...
        "zip_garbage": b"PK\x03\x04" + random.Random(1).randbytes(3000),
        "truncated": (run / "checkpoints" / "best.pt").read_bytes()[:2000],
        "empty": b"",
    }
    paths = {}
    for name, data in files.items():
        paths[name] = folder / f"{name}.pt"
        paths[name].write_bytes(data)
    paths["code"] = folder / "code.pt"
    torch.save({"policy_meta": {}, "x": _Exploit()}, paths["code"])
    paths["foreign"] = folder / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, paths["foreign"])
    paths["edited"] = folder / "edited.pt"
    torch.save({"policy_meta": {"layout": {"obs": [3]}}, "policy": {}}, paths["edited"])
    return paths


def test_a_damaged_or_foreign_policy_file_is_one_line_naming_it(run, tmp_path):
    from locoman.rl.policy import load_policy

    reasons = {
        "garbage": "not a PyTorch checkpoint",
        "truncated": "truncated or damaged",
        "zip_garbage": "truncated or damaged",
        "empty": "truncated",
        "code": "other than tensors",
        "foreign": "not a locoman policy checkpoint",
        "edited": "not a usable locoman policy checkpoint",
    }
    for name, path in _bad_policy_files(tmp_path, run).items():
        with pytest.raises(checkpoint.CheckpointError) as error:
            load_policy(path)
        message = str(error.value)
        assert "\n" not in message and str(path) in message and reasons[name] in message, message
        assert "weights_only" not in message and "arbitrary code" not in message


def test_eval_and_run_on_a_damaged_policy_file_are_one_line(run, tmp_path):
    paths = _bad_policy_files(tmp_path, run)
    assert_one_line_error(
        run_cli("eval", "gym:Pendulum-v1", paths["garbage"]), 2, str(paths["garbage"]), "not a PyTorch checkpoint"
    )
    assert_one_line_error(
        run_cli("eval", "gym:Pendulum-v1", paths["truncated"]), 2, str(paths["truncated"]), "truncated or damaged"
    )
    damaged = run / "checkpoints" / "step-000000151.pt"
    damaged.write_bytes(damaged.read_bytes()[:-64])
    assert_one_line_error(run_cli("eval", "gym:Pendulum-v1", damaged), 2, str(damaged), "checksum mismatch")
    result = run_cli("run", TASK, "--policy", paths["code"], "--jobs", "1")
    assert_one_line_error(result, 2, str(paths["code"]), "other than tensors")


def test_a_policy_of_another_environment_names_the_keys_that_differ(run):
    from locoman.rl.policy import ObservationMismatch, load_policy

    policy = load_policy(run)
    with pytest.raises(ObservationMismatch) as error:
        policy({"depth": torch.zeros(32, 32).numpy(), "proprio": torch.zeros(3).numpy()})
    message = str(error.value)
    assert "\n" not in message and "only the policy has ['obs']" in message
    assert "only the environment has ['depth', 'proprio']" in message
    with pytest.raises(ObservationMismatch, match=r"other shapes: obs \(3,\) vs \(2,\)"):
        policy.check_layout({"obs": (2,)})

    result = run_cli("run", TASK, "--policy", run, "--jobs", "1")  # a Pendulum policy on a task file
    assert_one_line_error(
        result, 2, "obs: the task's observation has no such entry (it has depth, proprio, stage, clock)"
    )
    evaluated = run_cli("eval", "gym:MountainCarContinuous-v0", run)
    assert_one_line_error(evaluated, 2, "other shapes: obs (3,) vs (2,)")


def test_an_invalid_task_file_is_one_line_for_train_and_eval(tmp_path, tiny_run):
    bad = tmp_path / "badtask.yaml"
    bad.write_text("task: x\nstages: 3\n")
    passwd = tmp_path / "passwd"
    passwd.write_text("root:x:0:0:root:/root:/bin/bash\ndaemon:x:1:1:daemon:/usr/sbin:/usr/sbin/nologin\n")
    assert_one_line_error(run_cli("train", bad, "--out", tmp_path / "r"), 2, str(bad))
    assert_one_line_error(run_cli("train", passwd, "--out", tmp_path / "r"), 2, str(passwd))
    assert_one_line_error(run_cli("eval", bad, tiny_run), 2, str(bad))
    assert not (tmp_path / "r").exists()


_SHORT = [
    "--config",
    "min_replay=100",
    "--config",
    "eval_period=100",
    "--config",
    "eval_episodes=1",
    "--config",
    "checkpoint_period=50",
    "--config",
    "network.policy_layers=[32]",
    "--config",
    "network.critic_layers=[32]",
]


def test_children_started_in_the_block_are_born_ignoring_ctrl_c():
    """A child interrupted while it still imports torch would print a traceback: it must be born
    ignoring SIGINT, before any of its own code runs. Without the block it is not."""
    context = multiprocessing.get_context("spawn")
    outer = signal.signal(signal.SIGINT, signal.default_int_handler)  # whatever an earlier test left
    try:
        with children_ignore_interrupts():
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            born_ignoring = context.Pool(1)
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the caller's handler again
        born_plain = context.Pool(1)
    finally:
        signal.signal(signal.SIGINT, outer)
    with born_ignoring, born_plain:
        assert born_ignoring.apply(signal.getsignal, (signal.SIGINT,)) is signal.SIG_IGN
        assert born_plain.apply(signal.getsignal, (signal.SIGINT,)) is signal.default_int_handler


@pytest.mark.parametrize("gap", [0.02, 0.6])
def test_repeated_interrupts_exit_1_and_leave_a_resumable_run(tmp_path, gap):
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
            *_SHORT,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    deadline = time.monotonic() + 120
    while not (run / "checkpoints" / "step-000000050.json").exists():
        assert process.poll() is None and time.monotonic() < deadline, process.stderr.read()
        time.sleep(0.05)
    for _ in range(3):  # as a terminal's Ctrl-C does: to the whole process group
        os.killpg(process.pid, signal.SIGINT)
        time.sleep(gap)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 1, stderr  # not 130 (-2): no interrupt escapes while it stops
    assert "Traceback" not in stderr
    errors = [line for line in stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and f"locoman train gym:Pendulum-v1 --out {run} --resume" in errors[0], stderr
    _, _, info = checkpoint.load_latest(run, with_replay=True, warn=lambda m: None)
    assert info["learner_step"] >= 50
