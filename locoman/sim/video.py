"""Headless videos of a simulation: a camera that follows the robot, streamed to an MP4 or GIF.

Each frame goes to an ffmpeg process (imageio-ffmpeg's binary) as soon as it is rendered, so memory
does not grow with the episode; `close()` finishes the file, and a recorder closed early (an error, Ctrl-C)
leaves a valid, shorter video. MuJoCo is imported only when the first frame is rendered: set
`MUJOCO_GL` (egl, osmesa) before that (docs/scenes.md).
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import IO, Any

import numpy as np


def check_writable(path: Path) -> None:
    """Create `path` (and its folder) now, so an unwritable path fails before the episode, not after.

    Raises OSError. The file is left empty until the first frame.
    """
    if not path.parent.exists():  # (a folder that is a file: "Not a directory" from open)
        path.parent.mkdir(parents=True)
    with path.open("ab"):
        pass


class VideoRecorder:
    """Streams frames at `fps` of simulated time to `path` (.mp4 or .gif); `close()` finishes the file.

    `pretty=False` (the default) renders without shadows, reflections, skybox and multisampling:
    with software OpenGL that is ~10x cheaper per frame (docs/scenes.md).
    """

    def __init__(
        self,
        path: Path,
        *,
        fps: int = 30,
        width: int = 640,
        height: int = 480,
        distance: float = 3.2,
        azimuth: float = 150.0,
        elevation: float = -15.0,
        pretty: bool = False,
    ) -> None:
        self.path = Path(path)
        check_writable(self.path)
        self.fps = fps
        self.size = (width, height)
        self.camera_pose = (distance, azimuth, elevation)
        self.pretty = pretty
        self.frames_written = 0
        self._writer: _Ffmpeg | None = None  # the ffmpeg process, started at the first frame
        self._renderer: Any = None  # a mujoco.Renderer, made at the first frame
        self._renderer_model: Any = None
        self._next: float | None = None  # simulated time of the next frame

    def capture(self, runner: Any) -> None:
        """Called after every control tick (TaskRunner.on_tick)."""
        if self._due(runner.sim.time):
            self.write(self._render(runner.sim))

    def _due(self, time: float) -> bool:
        # frame k at start + k/fps: a frame every 1/fps s of simulated time, not every 1/fps + a tick
        if self._next is None:
            self._next = time
        if time + 1e-9 < self._next:
            return False
        self._next += 1.0 / self.fps
        if self._next <= time:  # the clock jumped (a restored mid-way state): start again from here
            self._next = time + 1.0 / self.fps
        return True

    def _render(self, sim: Any) -> np.ndarray:
        import mujoco

        if self._renderer is None or self._renderer_model is not sim.model:
            if self._renderer is not None:
                self._renderer.close()
            self._renderer = _video_renderer(sim.model, *self.size, pretty=self.pretty)
            self._renderer_model = sim.model
            self._camera = mujoco.MjvCamera()
            follow = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_CAMERA, "follow")
            if follow >= 0:  # the scene's camera that follows the robot (locoman.sim.scene)
                self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
                self._camera.fixedcamid = follow
            else:
                self._camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
                self._camera.trackbodyid = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, "trunk")
                self._camera.distance, self._camera.azimuth, self._camera.elevation = self.camera_pose
        self._renderer.update_scene(sim.data, self._camera)
        return self._renderer.render()

    def write(self, frame: np.ndarray) -> None:
        """Send one frame (H x W x 3 RGB or H x W gray, uint8) to the encoder."""
        if self._writer is None:
            self._writer = _Ffmpeg(self.path, frame, self.fps)
        self._writer.send(np.ascontiguousarray(frame))
        self.frames_written += 1

    def close(self) -> None:
        """Finish the file (ffmpeg writes the MP4 index); without a frame, remove the empty file."""
        writer, self._writer = self._writer, None
        try:
            if writer is not None:
                writer.close()
            elif self.frames_written == 0 and self.path.is_file() and self.path.stat().st_size == 0:
                self.path.unlink()
        finally:
            if self._renderer is not None:
                self._renderer.close()
                self._renderer = None

    def __enter__(self) -> VideoRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class DepthVideoRecorder(VideoRecorder):
    """What the policy sees: the environment's depth camera at `fps`, near bright, far dark."""

    def __init__(self, path: Path, env: Any, *, fps: int = 10, scale: int = 4) -> None:
        super().__init__(path, fps=fps)
        self.env = env
        self.scale = scale

    def capture(self, runner: Any) -> None:
        from locoman.sim.depth import depth_to_gray

        camera = self.env._camera
        if camera is None or not self._due(runner.sim.time):
            return
        image = camera.render(runner.sim.data)
        gray = depth_to_gray(image, camera.max_range, camera.fill)
        self.write(np.kron(gray, np.ones((self.scale, self.scale), dtype=gray.dtype)))


def _video_renderer(model: Any, width: int, height: int, *, pretty: bool) -> Any:
    """A `mujoco.Renderer` of width x height; cheap unless `pretty`. The model is left as it was."""
    import mujoco

    vis = model.vis
    saved = vis.global_.offwidth, vis.global_.offheight, vis.quality.offsamples
    # the offscreen buffer is sized from the model when the context is made: make room for the size asked
    vis.global_.offwidth, vis.global_.offheight = max(width, saved[0]), max(height, saved[1])
    if not pretty:
        vis.quality.offsamples = 0  # 4x multisampling doubles a software-rendered frame
    try:
        renderer = mujoco.Renderer(model, height, width)
    finally:
        vis.global_.offwidth, vis.global_.offheight, vis.quality.offsamples = saved
    if not pretty:  # the shadow map (4096² by default) is most of a software-rendered frame
        for flag in (
            mujoco.mjtRndFlag.mjRND_SHADOW,
            mujoco.mjtRndFlag.mjRND_REFLECTION,
            mujoco.mjtRndFlag.mjRND_SKYBOX,
        ):
            renderer.scene.flags[flag] = 0
    return renderer


class _Ffmpeg:
    """An ffmpeg process encoding raw frames from its stdin into `path`: `.send(frame)`, `.close()`.

    Both raise OSError with ffmpeg's own first error line (e.g. `No space left on device`), not the
    broken pipe that is all a writer sees when ffmpeg has stopped. ffmpeg runs in its own session,
    so a Ctrl-C (or SIGTERM) to the terminal's process group stops the episode, not the encoder that
    then finishes the file.
    """

    def __init__(self, path: Path, frame: np.ndarray, fps: int) -> None:
        import subprocess
        import tempfile

        import imageio_ffmpeg

        height, width = frame.shape[:2]
        if path.suffix.lower() == ".gif":
            # one palette per frame: streams (a palette of the whole video would hold every frame first)
            encode = [
                "-vcodec",
                "gif",
                "-pix_fmt",
                "pal8",
                "-vf",
                "split[a][b];[a]palettegen=stats_mode=single[p];[b][p]paletteuse=new=1",
                "-loop",
                "0",
            ]
        else:  # H.264 (even sizes: yuv420p); veryfast: ~2x cheaper than the default preset, as small here
            encode = ["-vcodec", "libx264", "-pix_fmt", "yuv420p", "-crf", "25", "-preset", "veryfast"]
            if width % 2 or height % 2:
                encode += ["-vf", f"scale={width + width % 2}:{height + height % 2}"]
        command = [
            imageio_ffmpeg.get_ffmpeg_exe(),
            "-y",
            "-v",
            "error",
            "-f",
            "rawvideo",
            "-vcodec",
            "rawvideo",
            "-s",
            f"{width}x{height}",
            "-pix_fmt",
            "gray" if frame.ndim == 2 else "rgb24",
            "-r",
            str(fps),
            "-i",
            "-",
            "-an",
            *encode,
            str(path),
        ]
        # not a pipe: nobody reads it while frames are written; close() closes it
        self._log = tempfile.TemporaryFile()  # noqa: SIM115 - open as long as ffmpeg runs
        self._process = subprocess.Popen(
            command, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=self._log, start_new_session=True
        )
        stdin = self._process.stdin
        assert stdin is not None  # opened with stdin=PIPE
        self._stdin: IO[bytes] = stdin

    def send(self, frame: np.ndarray) -> None:
        try:
            self._stdin.write(frame.data.cast("B"))
        except BrokenPipeError:
            raise OSError(self._failure()) from None

    def close(self) -> None:
        with contextlib.suppress(BrokenPipeError):
            self._stdin.close()
        if self._process.wait() != 0:
            raise OSError(self._failure())
        self._log.close()

    def _failure(self) -> str:
        code = self._process.wait()
        self._log.seek(0)
        for line in self._log.read().decode(errors="replace").splitlines():
            line = line.split("] ", 1)[-1].strip() if line.startswith("[") else line.strip()  # "[mp4 @ 0x..] "
            if line:
                return f"ffmpeg: {line}"
        return f"ffmpeg stopped (exit code {code})"
