"""The ray-cast depth camera: geometry, range mask, noise, and agreement with OpenGL depth."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap

import mujoco
import numpy as np
import pytest

from locoman.paths import PROJECT_ROOT
from locoman.robot.description import load_robot_description
from locoman.sim.depth import DepthCamera, DepthNoise
from locoman.sim.scene import build_props_scene, look_at, make_simulation
from locoman.spec.check import load_task
from locoman.spec.scene import Box, Table

BOX = load_task(PROJECT_ROOT / "tasks" / "load_carrying.yaml")
DOOR = load_task(PROJECT_ROOT / "tasks" / "door_opening.yaml")


def box_in_front(distance: float = 0.4) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """A 0.2 m box on a table, and a camera at the box's height looking at its near face."""
    spec = build_props_scene(
        {
            "table": Table(type="table", position=[0.65, 0.0], height=0.6),
            "box": Box(type="box", position=[0.5, 0.0, 0.0], rests_on="table"),
        }
    )
    eye = np.array([0.4 - distance, 0.0, 0.7])
    spec.worldbody.add_camera(name="eye", pos=eye.tolist(), quat=look_at(eye, eye + [1.0, 0, 0]).tolist(), fovy=58.0)
    spec.worldbody.add_camera(name="sky", pos=eye.tolist(), quat=[0, 1, 0, 0], fovy=58.0)  # looking straight up
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def test_the_near_face_of_the_box_is_at_its_distance_and_size():
    model, data = box_in_front(0.4)
    camera = DepthCamera(model, "eye", max_range=2.0)
    image = camera.render(data)
    box = camera.hit_geoms() == mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "box")
    # a face square to the optical axis has one z-depth: the distance to it
    assert np.abs(image[box] - 0.4).max() < 1e-9
    # it spans 0.2 m at 0.4 m: f * 0.2 / 0.4 pixels across
    f = 64 / (2 * math.tan(math.radians(58.0) / 2))
    assert box.any(axis=0).sum() == pytest.approx(f * 0.5, abs=1.0)
    assert box[:32].any(axis=1).sum() == pytest.approx(f * 0.25, abs=1.0)  # the upper half, to the box's top
    assert image.shape == (64, 64) and image.dtype == np.float32


def test_head_camera_pixels_on_the_box_agree_with_the_geometry():
    sim = make_simulation(BOX)
    camera = DepthCamera(sim.model, "head")
    image = camera.render(sim.data)
    geoms = camera.hit_geoms()
    gid = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_GEOM, "box")
    rows, cols = np.nonzero(geoms == gid)
    assert rows.size > 20, "the box is in view from the start"
    origin, R = camera.pose(sim.data)
    half = 0.1
    for r, c in list(zip(rows, cols))[:: max(1, rows.size // 15)]:
        d_cam = np.array([(c + 0.5 - 32) / camera.focal_px, -(r + 0.5 - 32) / camera.focal_px, -1.0])
        d = R @ d_cam  # z-depth units: origin + t * d
        hits = []
        for axis, plane in ((2, 0.7 + half), (0, 0.5 - half), (1, -half), (1, half)):  # top, near face, sides
            if abs(d[axis]) > 1e-12:
                t = (plane - origin[axis]) / d[axis]
                p = origin + t * d
                inside = all(abs(p[k] - (0.5, 0.0, 0.7)[k]) <= half + 1e-9 for k in range(3) if k != axis)
                if t > 0 and inside:
                    hits.append(t)
        assert hits and image[r, c] == pytest.approx(min(hits), abs=1e-6)


def test_head_camera_sees_past_its_own_head_and_uses_the_robot_fov():
    sim = make_simulation(DOOR)
    camera = DepthCamera(sim.model, "head")
    assert camera.fovy_deg == pytest.approx(load_robot_description("bhr10").camera.fovy_deg)
    image = camera.render(sim.data)
    head = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, "head")
    seen = camera.hit_geoms()
    assert not np.isin(seen, np.nonzero(sim.model.geom_bodyid == head)[0]).any()
    assert (seen >= 0).all() and image.min() > 0.3  # the door fills the view, nothing at the lens
    by_site = DepthCamera(sim.model, "head_camera")  # the same frame through the description's site
    assert np.abs(by_site.render(sim.data) - image).max() < 1e-6


def test_range_mask_fill_and_size():
    model, data = box_in_front(0.4)
    camera = DepthCamera(model, "eye", width=48, height=32, max_range=0.45, fill=-1.0)
    image = camera.render(data)
    assert image.shape == (32, 48)
    box = camera.hit_geoms() == mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "box")
    raw = camera.ray_depth(data)
    assert np.allclose(image[box], 0.4) and box.sum() > 100
    far = (raw > 0.45) | (raw < 0)
    assert far.mean() > 0.5 and (image[far] == -1.0).all()  # the floor and most of the table: masked
    assert np.array_equal(image[~far], raw[~far].astype(np.float32))
    near = DepthCamera(model, "eye", min_range=0.5, max_range=2.0).render(data)
    assert (near[DepthCamera(model, "eye").render(data) < 0.5] == 0.0).all()  # nearer than min_range: fill
    assert (DepthCamera(model, "sky").render(data) == 0.0).all()  # nothing above: no hit, all fill


def test_noise_model_statistics_and_seed():
    sim = make_simulation(DOOR)  # every pixel sees the door
    clean = DepthCamera(sim.model, "head").render(sim.data)

    def noisy(seed: int, **kw) -> np.ndarray:
        return DepthCamera(sim.model, "head", noise=DepthNoise(**kw), rng=np.random.default_rng(seed)).render(sim.data)

    err = noisy(0, std=0.01) - clean
    assert err.std() == pytest.approx(0.01, rel=0.1) and abs(err.mean()) < 0.002
    rel = (noisy(1, relative_std=0.02) - clean) / clean
    assert rel.std() == pytest.approx(0.02, rel=0.1)
    dropped = noisy(2, dropout=0.1) == 0.0
    assert dropped.mean() == pytest.approx(0.1, abs=0.03)
    assert np.array_equal(noisy(3, std=0.005, dropout=0.01), noisy(3, std=0.005, dropout=0.01))
    assert not np.array_equal(noisy(3, std=0.005), noisy(4, std=0.005))
    capped = noisy(5, std=0.5)
    valid = capped != 0.0
    assert capped[valid].max() <= 2.0 and capped[valid].min() >= 0.0  # noise stays inside the range


def test_from_the_task_files_depth_settings():
    sim = make_simulation(BOX)
    depth = BOX.observation.depth
    camera = DepthCamera.from_spec(sim.model, depth, rng=np.random.default_rng(0))
    image = camera.render(sim.data)
    assert image.shape == tuple(depth.size)
    assert camera.noise == DepthNoise(depth.noise.std, depth.noise.relative_std, depth.noise.dropout)
    assert image.max() <= depth.max_range and (image == depth.fill).any()  # the far floor is masked


RENDER_CHECK = textwrap.dedent("""
    import json, sys
    import mujoco, numpy as np
    try:  # only a missing GL context is a reason to skip; anything else fails the test
        mujoco.Renderer(mujoco.MjModel.from_xml_string("<mujoco/>"), 8, 8)
    except Exception as exc:
        print(f"NOGL {type(exc).__name__}: {exc}")
        sys.exit(3)
    from locoman.paths import PROJECT_ROOT
    from locoman.sim.depth import DepthCamera
    from locoman.sim.scene import make_simulation
    from locoman.spec.check import load_task
    out = {}
    for name in ("load_carrying", "door_opening"):
        sim = make_simulation(load_task(PROJECT_ROOT / "tasks" / f"{name}.yaml"))
        renderer = mujoco.Renderer(sim.model, 64, 64)
        renderer.enable_depth_rendering()
        renderer.update_scene(sim.data, camera="head")
        gl = renderer.render()
        gl = np.where(gl <= 2.0, gl, 0.0)
        ray = DepthCamera(sim.model, "head", max_range=2.0).render(sim.data)
        both = (gl > 0) & (ray > 0)
        out[name] = {"mask_disagree": float(((gl > 0) != (ray > 0)).mean()),
                     "max_error": float(np.abs(gl - ray)[both].max()), "valid": float(both.mean())}
    print(json.dumps(out))
""")


def test_agrees_with_opengl_depth_where_rendering_works():
    failures = []
    for backend in ("egl", "osmesa"):
        env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
        run = subprocess.run([sys.executable, "-c", RENDER_CHECK], env=env, capture_output=True, text=True, timeout=120)
        if run.returncode == 0:
            break
        assert run.returncode == 3, f"MUJOCO_GL={backend}: {run.stderr[-2000:]}"
        failures.append(f"{backend}: {run.stdout.strip()[-200:]}")
    else:
        pytest.skip("no headless OpenGL (MUJOCO_GL=egl, osmesa): " + "; ".join(failures))
    result = json.loads(run.stdout.strip().splitlines()[-1])
    for name, r in result.items():
        assert r["valid"] > 0.25, name
        assert r["mask_disagree"] < 0.01, name  # a pixel or two on an edge at most
        assert r["max_error"] < 0.005, name  # the z-buffer's float precision
