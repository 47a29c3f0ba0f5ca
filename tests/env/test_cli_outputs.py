"""Commands that write files, and `locoman run` stopped by a signal, as a careless user meets them.

Every failure is one line (`Error: PATH: ...`, no traceback) with the exit status of docs/cli.md;
nothing a command reads is ever written over; an interrupted run reports what finished.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from locoman.cli import main
from locoman.paths import PROJECT_ROOT

STAND = PROJECT_ROOT / "tasks" / "examples" / "stand.yaml"


def invoke(*args: str):
    return CliRunner().invoke(main, [str(a) for a in args])


def one_line_error(result, code: int) -> str:
    """The single `Error: ...` line of a command that failed with `code`."""
    assert result.exit_code == code, result.output
    assert "Traceback" not in result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: "), result.output
    return lines[0].removeprefix("Error: ")


# --- new, schema -o, graph -o: OS failures name the path and the reason -----------------------


def test_new_into_a_folder_that_cannot_hold_files_is_one_line_naming_it():
    assert (
        one_line_error(invoke("new", "x", "--dir", "/proc"), 1)
        == "/proc/x.yaml: cannot write it (No such file or directory)"
    )
    assert (
        one_line_error(invoke("new", "x", "--dir", "/proc/nope/deeper"), 1)
        == "/proc/nope/deeper/x.yaml: cannot write it (No such file or directory)"
    )


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs Linux's /dev/full (a full disk)")
def test_schema_to_a_full_disk_or_nowhere_is_one_line_naming_it():
    assert (
        one_line_error(invoke("schema", "-o", "/dev/full"), 1)
        == "-o /dev/full: cannot write it (No space left on device)"
    )
    assert (
        one_line_error(invoke("schema", "-o", "/proc/s.json"), 1)
        == "-o /proc/s.json: cannot write it (No such file or directory)"
    )


def test_graph_to_an_unwritable_place_leaves_nothing_behind(tmp_path):
    blocked = tmp_path / "file"
    blocked.write_text("")
    message = one_line_error(invoke("graph", STAND, "-o", blocked / "stand.svg"), 1)
    assert message == f"-o {blocked / 'stand.svg'}: cannot write it (Not a directory)"
    assert blocked.read_text() == ""


# --- nothing is written over an input, through a dangling symlink, or over a task without --force -


def _task_and_link_to_it(tmp_path, link_name: str):
    """A copy of the stand task and an output-looking symlink that points at it."""
    task = tmp_path / "t.yaml"
    task.write_text(STAND.read_text())
    link = tmp_path / link_name
    link.symlink_to(task)
    return task, link


def test_graph_never_writes_over_its_task_file(tmp_path):
    named_svg = tmp_path / "t.svg"  # a task file that happens to be called .svg
    named_svg.write_text(STAND.read_text())
    assert "an input of this command" in one_line_error(invoke("graph", named_svg, "-o", named_svg), 2)
    task, link = _task_and_link_to_it(tmp_path, "link.svg")
    assert (
        one_line_error(invoke("graph", task, "-o", link), 2)
        == f"-o {link}: that is {task}, an input of this command; write elsewhere"
    )
    assert named_svg.read_text() == task.read_text() == STAND.read_text()


def test_graph_and_schema_rewrite_their_own_earlier_output(tmp_path):
    # derived files are rebuilt like a compiler's -o (docs/cli.md); only `new`, which writes a file
    # you then edit by hand, asks for --force
    for command in (("graph", STAND, "-o", tmp_path / "stand.svg"), ("schema", "-o", tmp_path / "s.json")):
        output = command[-1]
        output.write_text("old")
        result = invoke(*command)
        assert result.exit_code == 0, result.output
        assert output.read_text() != "old"


def test_new_asks_for_force_and_never_writes_through_a_dangling_symlink(tmp_path):
    task = tmp_path / "mine.yaml"
    task.write_text("# my edits\n")
    assert one_line_error(invoke("new", "mine", "--dir", tmp_path), 2) == f"{task}: exists; use --force to overwrite it"
    assert task.read_text() == "# my edits\n"
    assert invoke("new", "mine", "--dir", tmp_path, "--force").exit_code == 0
    assert "task: mine" in task.read_text()

    target = tmp_path / "elsewhere" / "planted.yaml"
    (tmp_path / "x.yaml").symlink_to(target)
    for force in ((), ("--force",)):
        message = one_line_error(invoke("new", "x", "--dir", tmp_path, *force), 2)
        assert message.startswith(f"{tmp_path / 'x.yaml'}: a symlink to {target}, which does not exist")
    assert not target.exists() and not target.parent.exists()


def test_new_with_its_refusals_still_imports_neither_torch_nor_mujoco(tmp_path):
    code = (
        "import sys\n"
        "from click.testing import CliRunner\n"
        "from locoman.cli import main\n"
        f"assert CliRunner().invoke(main, ['new', 'a', '--dir', {str(tmp_path)!r}]).exit_code == 0\n"
        f"assert CliRunner().invoke(main, ['new', 'a', '--dir', {str(tmp_path)!r}]).exit_code == 2\n"
        f"assert CliRunner().invoke(main, ['graph', {str(tmp_path / 'a.yaml')!r}, '-o', "
        f"{str(tmp_path / 'a.yaml')!r} + '.svg']).exit_code == 0\n"
        "assert CliRunner().invoke(main, ['schema', '-o', '/proc/s.json']).exit_code == 1\n"
        "print(','.join(m for m in ('torch', 'mujoco', 'placo', 'gymnasium') if m in sys.modules))\n"
    )
    output = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert output.stdout.strip() == "", f"imported: {output.stdout}"


# --- run --video ---------------------------------------------------------------------------------


def test_a_video_never_writes_over_the_task_or_the_other_video(tmp_path):
    task, link = _task_and_link_to_it(tmp_path, "t.mp4")
    assert (
        one_line_error(invoke("run", task, "--video", link), 2)
        == f"--video {link}: that is {task}, an input of this command; write elsewhere"
    )
    assert task.read_text() == STAND.read_text()
    same = tmp_path / "v.mp4"
    assert (
        one_line_error(invoke("run", task, "--video", same, "--depth-video", same), 2)
        == f"--video and --depth-video are the same file, {same}"
    )


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs Linux's /dev/full (a full disk)")
def test_a_video_that_fails_while_recording_keeps_the_results_then_says_why(tmp_path, monkeypatch):
    import numpy as np

    from locoman.sim.video import VideoRecorder

    # frames without OpenGL: what fails here is the disk, as it would in a long episode
    monkeypatch.setattr(VideoRecorder, "_render", lambda self, sim: self.write(np.zeros((120, 160, 3), np.uint8)))
    video = tmp_path / "full.mp4"
    video.symlink_to("/dev/full")
    result = CliRunner().invoke(
        main, ["run", str(STAND), "--no-randomize", "--jobs", "1", "--json", "--video", str(video)]
    )
    assert result.exit_code == 1, result.output
    assert json.loads(result.stdout)["episodes_detail"][0]["success"]  # the results, on stdout
    last = result.stderr.strip().splitlines()[-1]  # then the failure, last, in one line
    assert last.startswith(f"--video {video}: recording stopped after ") and "ffmpeg: " in last, last
    assert last.endswith("No space left on device"), last
    assert "Traceback" not in result.output and "Broken pipe" not in result.output


# --- run stopped by a signal ----------------------------------------------------------------------


def _fake_episode(seed: int) -> dict:
    return {
        "seed": seed,
        "success": True,
        "return": 1.0,
        "stages_completed": 1,
        "terminated_reason": "success",
        "sim_time_s": 1.0,
        "wall_time_s": 0.1,
        "fell": False,
    }


@pytest.mark.parametrize("how, code", [("SIGTERM", 143), ("SIGINT", 130)])
def test_a_signalled_run_reports_the_finished_episodes_then_exits_128_plus_the_signal(monkeypatch, how, code):
    import locoman.cli.run_commands as run_commands

    def two_then_signal(task, seeds, *args, **kwargs):
        seeds = list(seeds)
        yield _fake_episode(seeds[1])
        yield _fake_episode(seeds[0])
        if how == "SIGTERM":
            os.kill(os.getpid(), signal.SIGTERM)
        else:
            raise KeyboardInterrupt  # what Python makes of SIGINT
        yield _fake_episode(seeds[2])  # never reached
        raise AssertionError("the run went on after the signal")

    monkeypatch.setattr(run_commands, "run_episodes", two_then_signal)
    handler = signal.getsignal(signal.SIGTERM)
    for as_json in (False, True):
        result = CliRunner().invoke(main, ["run", str(STAND), "--episodes", "5", "--seed", "7"] + ["--json"] * as_json)
        assert result.exit_code == code, result.output
        assert result.stderr.strip().splitlines()[-1] == f"stand: interrupted by {how} after 2 of 5 episode(s)"
        if as_json:
            report = json.loads(result.stdout)
            assert report["interrupted"] == how and report["episodes"] == 2
            assert [e["seed"] for e in report["episodes_detail"]] == [7, 8]
        else:
            assert "stand: success 100% over 2 episode(s)" in result.stdout
    assert signal.getsignal(signal.SIGTERM) is handler  # the run's SIGTERM handler is gone after it


def test_a_run_signalled_before_its_first_episode_says_so_and_exits_143(monkeypatch):
    import time

    import locoman.cli.task_commands as task_commands

    def slow_check(task, consequence):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)
        raise AssertionError("SIGTERM did not stop the run")

    monkeypatch.setattr(task_commands, "checked_task", slow_check)
    result = CliRunner().invoke(main, ["run", str(STAND)])
    assert result.exit_code == 143, result.output
    assert result.output.strip() == f"{STAND}: interrupted by SIGTERM before any episode ran"


DRIVER = '''
"""`locoman run ARGS`; 0.5 s after its first episode finishes, SIGNAL goes to TARGET (self, group)."""
import multiprocessing, os, signal, sys, threading

import locoman.cli.run_commands as run_commands
from locoman.cli import main

real = run_commands.run_episodes


def signalled(*args, **kwargs):
    how, target = signal.Signals[sys.argv[1]], sys.argv[2]
    episodes = real(*args, **kwargs)
    first = next(episodes)
    print("workers", *[p.pid for p in multiprocessing.active_children()], file=sys.stderr, flush=True)
    send = (lambda: os.killpg(os.getpgid(0), how)) if target == "group" else (lambda: os.kill(os.getpid(), how))
    threading.Timer(0.5, send).start()  # while this process waits for the next episode
    yield first
    yield from episodes


if __name__ == "__main__":  # spawned workers import this file too
    # Ctrl-C as in a terminal, also when the suite itself runs with SIGINT ignored (nohup, `&`),
    # which a Python started that way inherits and keeps.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    run_commands.run_episodes = signalled
    main(sys.argv[3:], prog_name="locoman")
'''


def _running(pid: int) -> bool:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return False
    return "\nState:\tZ" not in status


@pytest.mark.parametrize(
    "jobs, how, target, code",
    [
        ("1", "SIGTERM", "self", 143),
        ("2", "SIGINT", "group", 130),  # Ctrl-C: the terminal signals the whole process group
        ("2", "SIGTERM", "self", 143),
    ],
)
def test_an_interrupted_run_reports_what_finished_and_its_workers_are_gone(tmp_path, jobs, how, target, code):
    driver = tmp_path / "driver.py"
    driver.write_text(DRIVER)
    episodes = 12
    run = subprocess.run(
        [
            sys.executable,
            str(driver),
            how,
            target,
            "run",
            str(STAND),
            "--no-randomize",
            "--episodes",
            str(episodes),
            "--jobs",
            jobs,
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        start_new_session=True,
    )
    assert run.returncode == code, run.stderr[-3000:]
    assert "Traceback" not in run.stderr, run.stderr[-3000:]
    report = json.loads(run.stdout)
    finished = [e["seed"] for e in report["episodes_detail"]]
    assert report["interrupted"] == how and 1 <= len(finished) < episodes
    assert finished == sorted(finished) and all(e["success"] for e in report["episodes_detail"])
    last = run.stderr.strip().splitlines()[-1]
    assert last == f"stand: interrupted by {how} after {len(finished)} of {episodes} episode(s)"
    workers = [int(pid) for pid in run.stderr.split("workers", 1)[1].splitlines()[0].split()]
    assert len(workers) == (0 if jobs == "1" else 2)
    assert not [pid for pid in workers if _running(pid)], "a worker outlived the run"
