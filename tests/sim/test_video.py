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


def _in_fresh_process(script: str, *args: str) -> dict:
    """Run `script` with MUJOCO_GL=egl, then osmesa, and read the JSON on its last line.

    Skips when neither opens a context (the script exits 3).
    """
    failures = []
    for backend in ("egl", "osmesa"):
        env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
        run = subprocess.run(
            [sys.executable, "-c", script, *args], env=env, capture_output=True, text=True, timeout=300
        )
        if run.returncode == 0:
            return json.loads(run.stdout.strip().splitlines()[-1])
        assert run.returncode == 3, f"MUJOCO_GL={backend}: {run.stderr[-2000:]}"
        failures.append(f"{backend}: {run.stderr.strip().splitlines()[-1] if run.stderr.strip() else 'no context'}")
    pytest.skip("no headless OpenGL (MUJOCO_GL=egl, osmesa): " + "; ".join(failures))


def _record(tmp_path):
    video = tmp_path / "episode.mp4"
    return _in_fresh_process(RECORD, str(APPROACH), str(video)), video


# Six states of the approach scene (the robot 0.15 m further each time), each captured by one
# recorder whose drawing thread runs behind the simulation, and each drawn alone by a recorder closed
# straight after it; also a frame with the floor drawn as MuJoCo draws planes (pretty=True is that
# and shadows too, so the flat floor is compared within one context), and a write that fails.
FRAMES = r"""
import json, sys
import numpy as np
from pathlib import Path
import mujoco
from locoman.sim import video
from locoman.sim.scene import make_simulation
from locoman.spec.check import load_task

class Runner:
    def __init__(self, sim):
        self.sim = sim

def recorder(name, frames):
    rec = video.VideoRecorder(Path(sys.argv[2]) / name, fps=30, width=160, height=120)
    rec.write = lambda frame: frames.append(frame.copy())  # what the encoder would get, losslessly
    return rec

sim = make_simulation(load_task(Path(sys.argv[1])))
runner = Runner(sim)
start = sim.data.qpos.copy()

def state(k):
    sim.data.qpos[:] = start
    sim.data.qpos[0] += 0.15 * k
    sim.data.time = k / 30
    mujoco.mj_forward(sim.model, sim.data)

try:
    behind = []
    rec = recorder("behind.mp4", behind)
    for k in range(6):
        state(k)
        rec.capture(runner)  # the state changes straight after: a late drawing would show the next one
    rec.close()
    alone = []
    for k in range(6):
        state(k)
        with recorder(f"alone{k}.mp4", alone) as one:
            one.capture(runner)

    # the same frame with MuJoCo's plane and with the flat box that stands for it
    gl, context = video._video_context(sim.model, 160, 120, pretty=False)
    scene = mujoco.MjvScene(sim.model, maxgeom=1000)
    camera = video.VideoRecorder._camera(rec, sim.model)
    rect = mujoco.MjrRect(0, 0, 160, 120)
    pixels = {}
    for flat in (False, True):
        mujoco.mjv_updateScene(sim.model, sim.data, mujoco.MjvOption(), None, camera, mujoco.mjtCatBit.mjCAT_ALL, scene)
        if flat:
            video._planes_as_boxes(sim.model, scene)
        mujoco.mjr_render(rect, scene, context)
        image = np.empty((120, 160, 3), np.uint8)
        mujoco.mjr_readPixels(image, None, rect, context)
        pixels[flat] = image.astype(int)
    planes_left = sum(scene.geoms[i].type == mujoco.mjtGeom.mjGEOM_PLANE for i in range(scene.ngeom))
    context.free()
    gl.free()

    failing = video.VideoRecorder(Path(sys.argv[2]) / "failing.mp4", fps=30, width=160, height=120)
    def full_disk(frame):
        raise OSError("No space left on device")
    failing.write = full_disk
    raised = []
    for k in range(6):
        state(k)
        try:
            failing.capture(runner)
        except OSError as error:
            raised.append(f"capture {k}: {error}")
    try:
        failing.close()
    except OSError as error:
        raised.append(f"close: {error}")
except Exception as error:
    if "OpenGL" in str(error) or "gl" in type(error).__name__.lower():
        sys.exit(3)  # no GL context: the caller skips
    raise
print(json.dumps({
    "behind": [f.tolist() for f in behind],
    "alone": [f.tolist() for f in alone],
    "floor_difference": np.abs(pixels[True] - pixels[False]).max(axis=-1).tolist(),
    "planes_left": int(planes_left),
    "raised": raised,
}))
"""


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    return _in_fresh_process(FRAMES, str(APPROACH), str(tmp_path_factory.mktemp("frames")))


def test_each_frame_shows_the_state_at_its_capture_though_drawn_on_another_thread(frames):
    import numpy as np

    behind, alone = np.array(frames["behind"]), np.array(frames["alone"])
    assert behind.shape == (6, 120, 160, 3)
    assert (behind == alone).all()  # frame k is state k, not a later one
    assert all((alone[k] != alone[k + 1]).any() for k in range(5))  # (the states look different)
    assert behind[:, 60:].std() > 5  # not a black picture


def test_the_floor_drawn_as_a_box_looks_like_mujocos_plane(frames):
    import numpy as np

    difference = np.array(frames["floor_difference"])
    assert frames["planes_left"] == 0
    # the same picture but for a few pixels where the far edge meets the background
    assert (difference > 10).mean() < 0.01, (difference > 10).sum()


def test_a_failing_encoder_is_raised_once_and_the_recording_does_not_hang(frames):
    assert frames["raised"] and len(frames["raised"]) == 1, frames["raised"]
    assert frames["raised"][0].endswith("No space left on device")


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
