"""`locoman run --video`: frames stream to a valid MP4 as they are rendered; bad paths fail first."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from click.testing import CliRunner

from locoman.cli import main
from locoman.paths import PROJECT_ROOT

APPROACH = PROJECT_ROOT / "tasks" / "examples" / "approach_table.yaml"

# An episode recorded at 160x120 with a VideoRecorder, in a fresh process (MUJOCO_GL is read when
# MuJoCo is imported); after every tick, the bytes of image data the recorder holds.
RECORD = r"""
import json, sys
import numpy as np
from pathlib import Path
from locoman.env.gym_env import make_env
from locoman.sim.video import VideoRecorder

def held_bytes(obj):
    if isinstance(obj, np.ndarray):
        return obj.nbytes
    if isinstance(obj, (list, tuple, set)):
        return sum(held_bytes(x) for x in obj)
    if isinstance(obj, dict):
        return sum(held_bytes(x) for x in obj.values())
    return 0

env = make_env(Path(sys.argv[1]), randomize=False)
recorder = VideoRecorder(Path(sys.argv[2]), fps=30, width=160, height=120)
held = []
def tick(runner):
    recorder.capture(runner)
    held.append(held_bytes(vars(recorder)))
env.runner.on_tick = tick
env.reset(seed=0)
try:
    done = False
    while not done:
        _, _, terminated, truncated, info = env.step(np.zeros(env.action_space.shape, np.float32))
        done = terminated or truncated
except Exception as error:
    if "OpenGL" in str(error) or "gl" in type(error).__name__.lower():
        sys.exit(3)  # no GL context: the caller skips
    raise
finally:
    recorder.close()
print(json.dumps({"frames": recorder.frames_written, "sim_time_s": info["sim_time_s"], "held": max(held)}))
"""


def _record(tmp_path):
    """Run RECORD with MUJOCO_GL=egl, then osmesa; skip when neither opens a context."""
    failures = []
    for backend in ("egl", "osmesa"):
        video = tmp_path / f"{backend}.mp4"
        env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
        run = subprocess.run(
            [sys.executable, "-c", RECORD, str(APPROACH), str(video)],
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        if run.returncode == 0:
            return json.loads(run.stdout.strip().splitlines()[-1]), video
        assert run.returncode == 3, f"MUJOCO_GL={backend}: {run.stderr[-2000:]}"
        failures.append(f"{backend}: {run.stderr.strip().splitlines()[-1] if run.stderr.strip() else 'no context'}")
    pytest.skip("no headless OpenGL (MUJOCO_GL=egl, osmesa): " + "; ".join(failures))


def test_an_episode_streams_to_a_valid_mp4_with_a_frame_per_30th_of_a_second(tmp_path):
    import imageio.v2 as imageio

    result, video = _record(tmp_path)
    reader = imageio.get_reader(video)
    frames = list(reader.iter_data())
    assert reader.get_meta_data()["fps"] == 30
    assert frames[0].shape == (120, 160, 3)
    assert len(frames) == result["frames"]
    # the video lasts as long as the episode (2.6 s of simulated time)
    assert abs(len(frames) - result["sim_time_s"] * 30) <= 1.5
    # not a black picture: the scene is in it
    assert frames[len(frames) // 2].std() > 5
    # memory flat in episode length: at no tick does the recorder hold two frames' worth of image
    # data (a frame list would hold all 80 by the end)
    assert result["held"] < 2 * 160 * 120 * 3, result


def test_an_unwritable_video_path_fails_in_one_line_before_the_episode(tmp_path, monkeypatch):
    import locoman.cli.run_commands as run_commands

    def no_episodes(*args, **kwargs):
        raise AssertionError("an episode ran before the path was checked")

    monkeypatch.setattr(run_commands, "run_episodes", no_episodes)
    blocked = tmp_path / "file"
    blocked.write_text("")
    for path in ("/proc/x.mp4", str(blocked / "x.mp4")):  # no such place; a folder that is a file
        result = CliRunner().invoke(main, ["run", str(APPROACH), "--video", path, "--json"])
        assert result.exit_code == 1, result.output
        lines = result.output.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"Error: --video {path}: cannot write it"), result.output


def test_video_size_is_checked():
    result = CliRunner().invoke(main, ["run", str(APPROACH), "--video-size", "320"])
    assert result.exit_code == 2 and "WxH" in result.output


def test_a_failing_recording_does_not_cost_the_results(monkeypatch, tmp_path):
    from locoman.sim.video import VideoRecorder

    def broken(self, runner):
        raise RuntimeError("no OpenGL context\nmore detail")

    monkeypatch.setattr(VideoRecorder, "capture", broken)
    video = tmp_path / "out.mp4"
    result = CliRunner().invoke(
        main, ["run", str(APPROACH), "--no-randomize", "--jobs", "1", "--json", "--video", str(video)]
    )
    assert result.exit_code == 1, result.output  # the results first, then the failure
    assert json.loads(result.stdout)["episodes_detail"][0]["success"]
    last = result.stderr.strip().splitlines()[-1]
    assert last == f"--video {video}: recording stopped after 0 frame(s): no OpenGL context"
    assert not video.exists()  # no empty, unplayable file left behind
