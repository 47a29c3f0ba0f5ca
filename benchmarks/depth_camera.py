"""Depth camera timings on this machine (one core): ray-cast image vs OpenGL depth, per scene.

    python benchmarks/depth_camera.py [--images 500] [--size 64]
    MUJOCO_GL=egl python benchmarks/depth_camera.py      # adds mujoco.Renderer depth for comparison

Prints the median and p90 of one `DepthCamera.render` (rays, range mask, the task file's noise) from
the robot's head at its start pose, and how far it is from OpenGL depth when rendering works.
Budget (issue 4): 2 ms per 64x64 image.
"""

from __future__ import annotations

import argparse
import os
import time

import mujoco
import numpy as np

from locoman.paths import PROJECT_ROOT
from locoman.sim.depth import DepthCamera, DepthNoise
from locoman.sim.scene import build_scene, robot_start
from locoman.sim.simulation import Simulation
from locoman.spec.check import load_task


def _ms(xs) -> str:
    xs = np.asarray(xs) * 1e3
    return f"median {np.median(xs):6.3f} ms   p90 {np.percentile(xs, 90):6.3f} ms"


def timed(fn, n: int) -> list[float]:
    fn()
    out = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", type=int, default=500)
    parser.add_argument("--size", type=int, default=64)
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    for name in ("load_carrying", "door_opening"):
        task = load_task(PROJECT_ROOT / "tasks" / f"{name}.yaml")
        sim = Simulation(task.robot.name, spec=build_scene(task))
        sim.reset(**robot_start(task))
        depth = task.observation.depth
        noise = DepthNoise(depth.noise.std, depth.noise.relative_std, depth.noise.dropout)
        cam = DepthCamera(
            sim.model,
            "head",
            width=args.size,
            height=args.size,
            max_range=depth.max_range,
            fill=depth.fill,
            noise=noise,
            rng=np.random.default_rng(0),
        )
        image = cam.render(sim.data)
        print(
            f"{name}: {args.size}x{args.size}, {sim.model.ngeom} geoms, {np.mean(image != depth.fill):.0%} pixels in range"
        )
        print(f"  rays only         {_ms(timed(lambda cam=cam, sim=sim: cam.ray_depth(sim.data), args.images))}")
        print(f"  image (+ noise)   {_ms(timed(lambda cam=cam, sim=sim: cam.render(sim.data), args.images))}")
        if os.environ.get("MUJOCO_GL"):
            try:
                renderer = mujoco.Renderer(sim.model, args.size, args.size)
            except Exception as exc:  # noqa: BLE001 - no GL context (whatever MuJoCo raises): report it and go on
                print(f"  mujoco.Renderer   unavailable ({exc})")
                continue
            renderer.enable_depth_rendering()

            def gl(renderer=renderer, sim=sim):
                renderer.update_scene(sim.data, camera="head")
                return renderer.render()

            ref = gl()
            ref = np.where(ref <= depth.max_range, ref, 0.0)
            clean = DepthCamera(sim.model, "head", width=args.size, height=args.size, max_range=depth.max_range).render(
                sim.data
            )
            both = (ref > 0) & (clean > 0)
            print(f"  Renderer depth    {_ms(timed(gl, max(20, args.images // 5)))}   ({os.environ['MUJOCO_GL']})")
            print(
                f"  vs Renderer       max |diff| {np.abs(ref - clean)[both].max() * 1e3:.3f} mm, "
                f"mask differs on {np.mean((ref > 0) != (clean > 0)):.2%} of pixels"
            )


if __name__ == "__main__":
    main()
