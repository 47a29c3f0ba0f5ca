"""Headless videos of a simulation: a camera that follows the robot, streamed to an MP4 or GIF.

Each frame goes to an ffmpeg process (imageio-ffmpeg's binary) as soon as it is rendered, so memory
does not grow with the episode; `close()` finishes the file, and a recorder closed early (an error, Ctrl-C)
leaves a valid, shorter video. The simulation's thread only copies the scene (`mjv_updateScene`, ~0.1 ms
a frame); a thread of the recorder's own draws it and feeds ffmpeg while the physics runs on (MuJoCo's
bindings release the GIL in `mjr_render` and `mjr_readPixels`, and so does a pipe's write). MuJoCo is
imported only when the first frame is rendered: set `MUJOCO_GL` (egl, osmesa) before that
(docs/scenes.md).
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import IO, Any

import numpy as np

from locoman import usable_cores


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

    `pretty=False` (the default) renders without shadows, reflections, skybox and multisampling, and
    draws a plain floor as one flat box: with software OpenGL a frame is ~30x cheaper (docs/scenes.md).
    Frames are drawn and encoded on a thread of their own, at most two behind the simulation.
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
        self._drawing: _DrawingThread | None = None  # made at the first frame, again for a new model
        self._next: float | None = None  # simulated time of the next frame

    def capture(self, runner: Any) -> None:
        """Called after every control tick (TaskRunner.on_tick)."""
        if self._due(runner.sim.time):
            self._render(runner.sim)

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

    def _render(self, sim: Any) -> None:
        """Copy the scene now; the drawing thread draws it and `write`s the frame."""
        if self._drawing is None or self._drawing.model is not sim.model:
            if self._drawing is not None:
                self._drawing.close()  # the old model's frames go first
                self._drawing = None
            camera = self._camera(sim.model)
            self._drawing = _DrawingThread(sim.model, *self.size, camera, self.write, pretty=self.pretty)
        self._drawing.draw(sim.data)

    def _camera(self, model: Any) -> Any:
        import mujoco

        camera = mujoco.MjvCamera()
        follow = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "follow")
        if follow >= 0:  # the scene's camera that follows the robot (locoman.sim.scene)
            camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
            camera.fixedcamid = follow
        else:
            camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
            camera.trackbodyid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "trunk")
            camera.distance, camera.azimuth, camera.elevation = self.camera_pose
        return camera

    def write(self, frame: np.ndarray) -> None:
        """Send one frame (H x W x 3 RGB or H x W gray, uint8) to the encoder."""
        if self._writer is None:
            self._writer = _Ffmpeg(self.path, frame, self.fps)
        self._writer.send(np.ascontiguousarray(frame))
        self.frames_written += 1

    def close(self) -> None:
        """Finish the file (ffmpeg writes the MP4 index); without a frame, remove the empty file.

        Raises the drawing thread's error (ffmpeg's `No space left on device`) if `capture` has not.
        """
        drawing, self._drawing = self._drawing, None
        try:
            if drawing is not None:
                drawing.close()  # the frames in flight first
        finally:
            writer, self._writer = self._writer, None
            if writer is not None:
                writer.close()
            elif self.frames_written == 0 and self.path.is_file() and self.path.stat().st_size == 0:
                self.path.unlink()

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


class _DrawingThread:
    """Draws the scenes `draw(data)` copies and hands each frame to `on_frame`, on a thread owning the GL context.

    Two scenes take turns: the simulation fills one while the other is drawn, and `draw` waits while
    both are taken, so at most two frames are in flight. A failure on the thread (ffmpeg gone) is
    raised once, by the next `draw` or by `close`; the frames after it are dropped. A context that
    cannot be made (no OpenGL) fails the constructor.
    """

    def __init__(self, model: Any, width: int, height: int, camera: Any, on_frame: Any, *, pretty: bool) -> None:
        import queue
        import threading

        import mujoco

        self.model = model
        self._camera = camera
        self._on_frame = on_frame
        self._option = mujoco.MjvOption()
        self._flat_floor = not pretty and _directional_lights_only(model)
        self._free: queue.Queue = queue.Queue()
        self._drawn: queue.Queue = queue.Queue()
        for _ in range(2):
            scene = mujoco.MjvScene(model, maxgeom=10000)
            if not pretty:  # the shadow map (4096² by default) is most of a software-rendered frame
                for flag in (
                    mujoco.mjtRndFlag.mjRND_SHADOW,
                    mujoco.mjtRndFlag.mjRND_REFLECTION,
                    mujoco.mjtRndFlag.mjRND_SKYBOX,
                ):
                    scene.flags[flag] = 0
            self._free.put(scene)
        self._failure: BaseException | None = None
        self._failed = False  # the failure was raised
        ready = threading.Event()
        self._thread = threading.Thread(
            target=self._run, args=(width, height, pretty, ready), name="video-drawing", daemon=True
        )
        self._thread.start()
        ready.wait()  # the context is made, or failed, before the simulation moves on
        self._raise()

    def draw(self, data: Any) -> None:
        import mujoco

        self._raise()
        if self._failed:
            return
        scene = self._free.get()  # the thread gives every scene back, also after a failure
        mujoco.mjv_updateScene(self.model, data, self._option, None, self._camera, mujoco.mjtCatBit.mjCAT_ALL, scene)
        if self._flat_floor:
            _planes_as_boxes(self.model, scene)
        self._drawn.put(scene)

    def close(self) -> None:
        if self._thread.is_alive():
            self._drawn.put(None)
            self._thread.join()
        self._raise()

    def _raise(self) -> None:
        if self._failure is not None and not self._failed:
            self._failed = True
            raise self._failure

    def _run(self, width: int, height: int, pretty: bool, ready: Any) -> None:
        import mujoco

        try:
            gl, context = _video_context(self.model, width, height, pretty=pretty)
        except BaseException as error:  # noqa: BLE001 - raised in the simulation's thread
            self._failure = error
            return
        finally:
            ready.set()
        rect = mujoco.MjrRect(0, 0, width, height)
        pixels = np.empty((height, width, 3), np.uint8)
        try:
            while (scene := self._drawn.get()) is not None:
                try:
                    if self._failure is None:
                        mujoco.mjr_render(rect, scene, context)
                        mujoco.mjr_readPixels(pixels, None, rect, context)
                        self._on_frame(pixels[::-1])  # OpenGL's rows run bottom to top
                except BaseException as error:  # noqa: BLE001 - raised in the simulation's thread
                    self._failure = error
                finally:
                    self._free.put(scene)
        finally:
            context.free()
            gl.free()


def _video_context(model: Any, width: int, height: int, *, pretty: bool) -> tuple[Any, Any]:
    """A GL context, current on this thread, and MuJoCo's offscreen context of at least width x height.

    The model is left as it was.
    """
    import os

    import mujoco

    # Mesa's software renderer (llvmpipe) spreads a frame over as many threads as there are cores,
    # read when the first context is made; with the physics on one core and the encoder beside it,
    # fewer threads fight less (docs/scenes.md). A setting of the user's own is kept.
    os.environ.setdefault("LP_NUM_THREADS", str(max(1, usable_cores() - 2)))
    gl = mujoco.GLContext(width, height)
    gl.make_current()
    vis = model.vis
    quality = vis.quality
    saved = vis.global_.offwidth, vis.global_.offheight, quality.offsamples, quality.numslices, quality.numstacks
    # the offscreen buffer is sized from the model when the context is made: make room for the size asked
    vis.global_.offwidth, vis.global_.offheight = max(width, saved[0]), max(height, saved[1])
    if not pretty:
        quality.offsamples = 0  # 4x multisampling doubles a software-rendered frame
        # spheres and capsules of 16 x 8 facets, not 28 x 16: a third of the triangles, a third less of a frame
        quality.numslices, quality.numstacks = min(saved[3], 16), min(saved[4], 8)
    try:
        context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
    except BaseException:
        gl.free()
        raise
    finally:
        vis.global_.offwidth, vis.global_.offheight = saved[:2]
        quality.offsamples, quality.numslices, quality.numstacks = saved[2:]
    mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, context)
    return gl, context


def _directional_lights_only(model: Any) -> bool:
    import mujoco

    if hasattr(model, "light_type"):  # MuJoCo >= 3.3
        return all(int(kind) == int(mujoco.mjtLightType.mjLIGHT_DIRECTIONAL) for kind in model.light_type)
    return bool(np.all(model.light_directional))


def _planes_as_boxes(model: Any, scene: Any) -> None:
    """Draw each plane of `scene` without a material as the top face of a thin box, as large as the plane.

    MuJoCo draws a plane as a 200 x 200 grid (80 000 triangles, for per-vertex lighting): with software
    OpenGL that is half a frame. Lit by directional lights only, an untextured box face looks the same.
    """
    import mujoco

    far = model.vis.map.zfar * model.stat.extent  # how far MuJoCo draws an infinite plane
    depth = 0.01
    for i in range(scene.ngeom):
        geom = scene.geoms[i]
        if geom.type == mujoco.mjtGeom.mjGEOM_PLANE and geom.matid < 0:
            width, length = (size if size > 0 else far for size in geom.size[:2])
            normal = geom.mat.reshape(3, 3)[:, 2]
            geom.type = mujoco.mjtGeom.mjGEOM_BOX
            geom.size[:] = (width, length, depth)
            geom.pos[:] = geom.pos - depth * normal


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
        else:  # H.264 (even sizes: yuv420p). ultrafast: the encoder shares a core with the drawing, and
            # against veryfast it took a door video from 3.2-3.5x to 2.6-2.9x the plain run's wall time
            # (docs/scenes.md) for a file ~4x larger (3.4 MB for 48 s); one thread: a quarter less CPU
            # than x264's frame threads, the same file (the frames come one by one)
            encode = [
                "-vcodec",
                "libx264",
                "-pix_fmt",
                "yuv420p",
                "-crf",
                "25",
                "-preset",
                "ultrafast",
                "-threads",
                "1",
            ]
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
