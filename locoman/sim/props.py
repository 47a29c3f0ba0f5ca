"""MuJoCo builders and state readouts for the task language's props (`locoman.spec.scene`).

Each prop type registered in the language (`table`, `box`, `door`, `shelf`, `wall`) has a builder here, under the
same name, that adds the prop's bodies, geoms, joints, sites and sensors to an `MjSpec`, every name
prefixed by the prop's name (`door/leaf`, `door/handle`, ...), and a readout that reports the prop's
state from a compiled model and its data (`props_state`). The model records which prop has which
type (a custom text `locoman/prop/<name>`), so a readout needs only the model, the data and a name.

Conventions: lengths in metres, the spec's angles in radians (a fresh `MjSpec` reads degrees:
builders refuse a spec whose compiler is not set to radians), task-file angles in degrees.

Collision bits (MuJoCo collides two geoms when `contype` of one meets `conaffinity` of the other):
- static world (floor, table, shelf, wall, door frame) and the box: contype 1, conaffinity 1 (MuJoCo's default);
  the box also answers bit 8, so the door leaf can push it;
- the robot (`locoman.robot.models`): contype 2, conaffinity 1 — it touches the world, not itself;
- door leaf and handle: contype 8, conaffinity 2 — touched by the robot (and the box), never by the
  frame or the floor, so the hinge's joint limit is the door stop and nothing rubs;
- latch: tongue contype 4 / conaffinity 0, strike contype 0 / conaffinity 4 — they meet only each
  other, frictionless (condim 1), so turning the handle costs the same loaded or not (DESIGN 5b).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, TypeVar, get_type_hints

import mujoco
import numpy as np

from locoman.spec.registry import Registry
from locoman.spec.scene import Box, Door, Prop, Shelf, Table, Wall, prop_types

BOX_CONTYPE, BOX_CONAFFINITY = 1, 1 | 8
DOOR_CONTYPE, DOOR_CONAFFINITY = 8, 2
TONGUE_CONTYPE, TONGUE_CONAFFINITY = 4, 0
STRIKE_CONTYPE, STRIKE_CONAFFINITY = 0, 4
#: Geom group of parts that only the physics needs (the latch): hidden from renders and depth.
HIDDEN_GROUP = 3

PROP_TEXT = "locoman/prop/"

PropT = TypeVar("PropT", bound=Prop)
#: `build(spec, name, prop, scene)` adds prop `name` (its validated model) to `spec`; `scene`: every prop by name.
Builder = Callable[[mujoco.MjSpec, str, PropT, Mapping[str, Prop]], None]


@dataclass(frozen=True)
class PropState:
    """Base of every prop readout: a frozen dataclass of plain floats and lists, one per prop type.

    Predicates and reward terms read fields (`state.rise`); `state["rise"]` still works for
    scripts written against the mapping readouts of earlier versions."""

    def __getitem__(self, key: str) -> object:
        if key not in self.fields():
            raise KeyError(f"a {type(self).__name__} has no {key!r} (it has: {', '.join(self.fields())})")
        return getattr(self, key)

    @classmethod
    def fields(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    def as_dict(self) -> dict[str, object]:
        return dataclasses.asdict(self)


StateT = TypeVar("StateT", bound=PropState)
#: `state(model, data, name)`: the readout of prop `name` after `mj_forward` or a step.
Readout = Callable[[mujoco.MjModel, mujoco.MjData, str], StateT]


@dataclass(frozen=True)
class PropBuilder:
    """How one prop type becomes MuJoCo elements, how its state is read back, and as what."""

    build: Builder[Any]  # the model of the type it is registered under: `add_prop` looks it up by `prop.type`
    state: Readout[PropState]
    #: the readout's type (the return annotation of `state`)
    state_type: type[PropState]


prop_builders: Registry[PropBuilder] = Registry("prop builder")


def register_prop_builder(type_name: str, state: Readout[StateT]) -> Callable[[Builder[PropT]], Builder[PropT]]:
    """Decorator: register `build` (and its readout) under the language's prop type `type_name`.

    `state` must be annotated to return a `PropState` dataclass: that is what predicates declaring
    the prop type (`Accepts("door")`) read."""
    returns = get_type_hints(state).get("return")
    if not (isinstance(returns, type) and issubclass(returns, PropState)):
        raise TypeError(
            f"prop builder {type_name!r}: its readout {getattr(state, '__name__', state)!r} must be annotated "
            f"to return a PropState dataclass, not {returns!r}"
        )

    def decorate(build: Builder[PropT]) -> Builder[PropT]:
        prop_builders.add(type_name, PropBuilder(build, state, returns))
        return build

    return decorate


def missing_builders() -> list[str]:
    """Prop types the language knows but the simulator cannot build."""
    return [name for name in prop_types.names() if name not in prop_builders]


def add_prop(spec: mujoco.MjSpec, name: str, prop: Prop, scene: Mapping[str, Prop]) -> None:
    """Add prop `name` (any registered type) to `spec`; `scene` holds every prop by name."""
    if spec.compiler.degree:
        raise ValueError("the spec reads angles in degrees: set spec.compiler.degree = False first")
    prop_builders.get(prop.type).build(spec, name, prop, scene)
    spec.add_text(name=PROP_TEXT + name, data=prop.type)


def prop_names(model: mujoco.MjModel) -> dict[str, str]:
    """{prop name: prop type} of every prop in a model built here, in build order."""
    known = _resolved(model)
    if "props" not in known:
        known["props"] = _prop_names(model)
    return dict(known["props"])


def _prop_names(model: mujoco.MjModel) -> dict[str, str]:
    out = {}
    for i in range(model.ntext):
        key = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_TEXT, i) or ""
        if key.startswith(PROP_TEXT):
            adr, size = model.text_adr[i], model.text_size[i]
            out[key[len(PROP_TEXT) :]] = bytes(model.text_data[adr : adr + size - 1]).decode()
    return out


def props_state(model: mujoco.MjModel, data: mujoco.MjData, name: str) -> PropState:
    """The state of prop `name` (after `mj_forward` or a step): its type's `PropState`."""
    known = _resolved(model)
    types = known.get("props") or prop_names(model)
    if name not in types:
        raise KeyError(f"no prop {name!r} in the model (props: {', '.join(types) or 'none'})")
    return prop_builders.get(types[name]).state(model, data, name)


def prop_site(model: mujoco.MjModel, ref: str) -> int:
    """Site id of a task file's prop reference: `box` (its centre site) or `door.handle` (a part)."""
    name, _, part = ref.partition(".")
    return _id(model, mujoco.mjtObj.mjOBJ_SITE, f"{name}/{part or 'center'}")


def prop_geoms(model: mujoco.MjModel, name: str) -> np.ndarray:
    """Ids of the geoms of prop `name` (named `name` or `name/...`), for contact tests."""
    prefix = name + "/"
    ids = [
        i
        for i in range(model.ngeom)
        if (g := mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, i)) == name or (g or "").startswith(prefix)
    ]
    return np.array(ids, dtype=int)


def top_height(scene: Mapping[str, Prop], name: str) -> float:
    """Height of the surface on top of prop `name` (what a box `rests_on`)."""
    prop = scene[name]
    if isinstance(prop, (Table, Shelf)):
        return float(prop.height)
    if isinstance(prop, Box):
        return box_center_z(scene, prop) + prop.size[2] / 2
    raise ValueError(f"nothing can rest on {name!r}: a {prop.type} has no top")


def box_center_z(scene: Mapping[str, Prop], box: Box) -> float:
    return top_height(scene, box.rests_on) + box.size[2] / 2 if box.rests_on else float(box.position[2])


@dataclass(frozen=True)
class TopSurface:
    """The top of a support (a table's or shelf's board, a box), world frame, as the physics has it now."""

    #: its highest point, m
    height: float
    #: the top geom's centre and rotation, and its half extents along its own x and y
    center: np.ndarray
    rotation: np.ndarray
    half_size: np.ndarray

    def covers(self, point: np.ndarray, margin: float = 0.0) -> bool:
        """Whether `point` lies over the top (its projection along the top's normal is inside)."""
        local = self.rotation.T @ (np.asarray(point, float)[:3] - self.center)
        return bool(np.all(np.abs(local[:2]) <= self.half_size + margin))


def top_surface(model: mujoco.MjModel, data: mujoco.MjData, name: str) -> TopSurface:
    """The top of prop `name`: the geom `name/top` (a table's or shelf's board) or the box `name`."""
    known = _resolved(model)
    gid = known.get(("top", name))
    if gid is None:
        gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{name}/top")
        if gid < 0:
            gid = _id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
        known[("top", name)] = gid
    size = model.geom_size[gid]
    R = data.geom_xmat[gid].reshape(3, 3)
    center = data.geom_xpos[gid].copy()
    return TopSurface(float(center[2] + np.abs(R[2]) @ size), center, R.copy(), size[:2].copy())


# ---------------------------------------------------------------- helpers


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3-vector cross product (np.cross is ~20 µs: a tenth of building a door)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _yaw_quat(yaw_rad: float) -> list[float]:
    return [math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2)]


#: Names resolved in the model last asked about ({(kind, name): id}, and "props"): the readouts
#: run every control tick, and a compiled model's names never change.
_last_model: list = [None, {}]


def _resolved(model: mujoco.MjModel) -> dict:
    if _last_model[0] is not model:
        _last_model[:] = [model, {}]
    return _last_model[1]


def _id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    known = _resolved(model)
    i = known.get((kind, name))
    if i is None:
        i = mujoco.mj_name2id(model, kind, name)
        if i < 0:
            raise KeyError(f"no {kind.name[6:].lower()} {name!r} in the model")
        known[(kind, name)] = i
    return i


def _joint_qpos(model: mujoco.MjModel, data: mujoco.MjData, name: str) -> float:
    return float(data.qpos[model.jnt_qposadr[_id(model, mujoco.mjtObj.mjOBJ_JOINT, name)]])


def _numeric(model: mujoco.MjModel, name: str) -> np.ndarray:
    i = _id(model, mujoco.mjtObj.mjOBJ_NUMERIC, name)
    adr, size = model.numeric_adr[i], model.numeric_size[i]
    return model.numeric_data[adr : adr + size]


def _friction(mu: float) -> list[float]:
    return [mu, 0.005, 0.0001]  # sliding, torsional, rolling (MuJoCo's defaults for the last two)


# ---------------------------------------------------------------- table


TABLE_TOP_THICKNESS = 0.04
TABLE_LEG = 0.05  # square leg, m; legs sit this far in from the top's corners


@dataclass(frozen=True)
class TableState(PropState):
    #: centre of the top surface, world, m
    top_center: list[float]
    #: height of the top surface, m
    height: float


def table_state(model: mujoco.MjModel, data: mujoco.MjData, name: str) -> TableState:
    sid = _id(model, mujoco.mjtObj.mjOBJ_SITE, f"{name}/top")
    return TableState(top_center=data.site_xpos[sid].tolist(), height=float(data.site_xpos[sid][2]))


@register_prop_builder("table", table_state)
def build_table(spec: mujoco.MjSpec, name: str, table: Table, scene: Mapping[str, Prop]) -> None:
    """A static top on four legs; the top surface is at `height`."""
    body = spec.worldbody.add_body(name=name, pos=[*table.position, 0.0], quat=_yaw_quat(math.radians(table.yaw_deg)))
    depth, width = table.size
    h, t = table.height, TABLE_TOP_THICKNESS
    wood = [0.62, 0.45, 0.3, 1]
    _add_board(body, name, table.size, h, t, table.friction, wood)
    leg_h = h - t
    dx, dy = depth / 2 - TABLE_LEG, width / 2 - TABLE_LEG
    for i, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
        body.add_geom(
            name=f"{name}/leg_{i}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[TABLE_LEG / 2, TABLE_LEG / 2, leg_h / 2],
            pos=[sx * dx, sy * dy, leg_h / 2],
            rgba=wood,
        )


def _add_board(
    body: mujoco.MjsBody, name: str, size: list[float], height: float, thickness: float, mu: float, rgba: list[float]
) -> None:
    """The top board `name/top` of a table or shelf, its surface at `height`, with the `top` and `center` sites there."""
    depth, width = size
    body.add_geom(
        name=f"{name}/top",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[depth / 2, width / 2, thickness / 2],
        pos=[0, 0, height - thickness / 2],
        friction=_friction(mu),
        rgba=rgba,
    )
    body.add_site(name=f"{name}/top", pos=[0, 0, height])
    body.add_site(name=f"{name}/center", pos=[0, 0, height])


# ---------------------------------------------------------------- box


@dataclass(frozen=True)
class BoxState(PropState):
    #: centre, world, m
    position: list[float]
    quat_wxyz: list[float]
    yaw_deg: float
    #: angle of the face nearest to level from level, degrees
    tilt_deg: float
    #: linear velocity of the centre, world, m/s
    velocity: list[float]
    #: height of the centre, m
    height: float
    #: height of the lowest corner, m
    bottom: float
    #: height of the centre above where it was at the reset, m
    rise: float
    #: the centre's displacement from where it was at the reset, world, m
    displacement: list[float]


def _box_where(model: mujoco.MjModel, name: str) -> tuple:
    """(qpos address, dof address, geom id, half sizes, centre at the reset) of box `name`."""
    known = _resolved(model)
    where = known.get(("box", name))
    if where is None:
        jid = _id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{name}/free")
        adr = int(model.jnt_qposadr[jid])
        gid = _id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
        where = known[("box", name)] = (
            adr,
            int(model.jnt_dofadr[jid]),
            gid,
            model.geom_size[gid],
            model.qpos0[adr : adr + 3].tolist(),
        )
    return where


def box_rise(model: mujoco.MjModel, data: mujoco.MjData, name: str) -> float:
    """`box_state(...).rise` alone: what the `dropped` watch reads every control tick."""
    adr, _, _, _, start = _box_where(model, name)
    return float(data.qpos[adr + 2]) - start[2]


def box_state(model: mujoco.MjModel, data: mujoco.MjData, name: str) -> BoxState:
    """Pose, velocity, height of the centre and of the lowest corner, and rise since the reset."""
    adr, dof, gid, size, start = _box_where(model, name)
    pose = data.qpos[adr : adr + 7].tolist()  # plain floats: this runs every control tick
    up = np.abs(data.geom_xmat[gid, 6:9])  # |R[2]|: the world z of the box's axes
    bottom = float(data.geom_xpos[gid, 2] - up @ size)
    w, x, y, z = pose[3:]
    rise = pose[2] - start[2]
    return BoxState(
        position=pose[:3],
        quat_wxyz=pose[3:],
        yaw_deg=math.degrees(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))),
        tilt_deg=math.degrees(math.acos(min(1.0, float(up.max())))),  # nearest face to level
        velocity=data.qvel[dof : dof + 3].tolist(),
        height=pose[2],
        bottom=bottom,
        rise=rise,
        displacement=[pose[0] - start[0], pose[1] - start[1], rise],
    )


@register_prop_builder("box", box_state)
def build_box(spec: mujoco.MjSpec, name: str, box: Box, scene: Mapping[str, Prop]) -> None:
    """A free box held only by contact; it starts resting on `rests_on`'s top when that is set."""
    x, y = box.position[0], box.position[1]
    body = spec.worldbody.add_body(
        name=name, pos=[x, y, box_center_z(scene, box)], quat=_yaw_quat(math.radians(box.yaw_deg))
    )
    body.add_freejoint(name=f"{name}/free")
    body.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[s / 2 for s in box.size],
        mass=box.mass,
        friction=_friction(box.friction),
        condim=3,
        contype=BOX_CONTYPE,
        conaffinity=BOX_CONAFFINITY,
        rgba=[0.85, 0.65, 0.35, 1],
    )
    body.add_site(name=f"{name}/center")


# ---------------------------------------------------------------- door
#
# The door body's frame: x = the door's normal, away from the robot's side; y = left seen from the
# robot; z up; origin at the doorway centre on the floor. `u` runs along the leaf from the hinge to
# the latch edge. The hinge axis sits at the leaf's edge on the face that leads when the door opens,
# so no part of the leaf swings into the hinge post. The lever handle is on the robot's side; it
# points from its pivot towards the hinge, and pressing it down (positive angle) lifts the tongue
# (fixed to the handle, beyond the leaf's latch edge) out of the strike's way.

DOOR_GAP = 0.005  # leaf edge to frame post, m
FLOOR_GAP = 0.01  # leaf bottom above the floor, m
POST_WIDTH, FRAME_DEPTH, HEADER = 0.08, 0.12, 0.10
SPINDLE, LEVER_RADIUS = 0.06, 0.012  # lever stands off the leaf face by SPINDLE, m
TONGUE_HALF = (0.008, 0.010)  # half thickness (along the normal), half height, m
TONGUE_REACH = 0.02  # how far the tongue reaches past the leaf edge, m
STRIKE_DEPTH, STRIKE_PLAY = 0.02, 0.001  # strike thickness along the normal; tongue-strike gap, m
HANDLE_MASS, HANDLE_PRELOAD_DEG = 0.3, 5.0  # the return spring holds the lever on its stop
HANDLE_DAMPING = 0.1  # N·m·s/rad: about critical for the lever (an underdamped lever overshoots past release)
#: Joint stops stiffer than MuJoCo's default (0.02 s): a palm pushing a lever up with 7 N·m bent it
#: 3.7° past its stop. 5 ms is stable for physics steps up to 2.5 ms.
STOP_SOLREF = [0.005, 1.0]


@dataclass(frozen=True)
class DoorState(PropState):
    #: leaf angle, opening positive, degrees
    angle_deg: float
    #: lever angle, pressed positive, degrees
    handle_deg: float
    #: the latch would hold the leaf (from the angles)
    latched: bool
    #: the lever's grip point, world, m
    handle_position: list[float]
    #: the doorway centre on the floor, world, m
    plane_point: list[float]
    #: the door plane's normal, away from the robot's side
    plane_normal: list[float]


def door_state(model: mujoco.MjModel, data: mujoco.MjData, name: str) -> DoorState:
    """Leaf angle (opening positive) and handle angle in degrees; latched from the angles.

    Latched means the latch would hold the leaf: the handle is below its release angle and the
    leaf is within the angle where the tongue still catches the strike (the latch contact flickers,
    DESIGN 5b, so contacts are not used).
    """
    angle = math.degrees(_joint_qpos(model, data, f"{name}/hinge"))
    handle = math.degrees(_joint_qpos(model, data, f"{name}/handle"))
    release_deg, catch_deg, has_latch = _numeric(model, f"{name}/latch")
    bid = _id(model, mujoco.mjtObj.mjOBJ_BODY, name)
    R = data.xmat[bid].reshape(3, 3)
    return DoorState(
        angle_deg=angle,
        handle_deg=handle,
        latched=bool(has_latch and handle < release_deg and angle < catch_deg),
        handle_position=data.site_xpos[_id(model, mujoco.mjtObj.mjOBJ_SITE, f"{name}/handle")].tolist(),
        plane_point=data.xpos[bid].tolist(),
        plane_normal=R[:, 0].tolist(),
    )


def door_angles(model: mujoco.MjModel, data: mujoco.MjData, name: str) -> tuple[float, float]:
    """`door_state(...)`'s (angle_deg, handle_deg) alone: what `door_angle` and `handle_angle` read
    every control tick (through the whole readout they took ~34 µs a call in the default door
    episode), from joint addresses found once per model."""
    known = _resolved(model)
    key = ("door angles", name)
    adr = known.get(key)
    if adr is None:
        joint = mujoco.mjtObj.mjOBJ_JOINT
        adr = known[key] = tuple(int(model.jnt_qposadr[_id(model, joint, f"{name}/{j}")]) for j in ("hinge", "handle"))
    qpos = data.qpos
    return math.degrees(float(qpos[adr[0]])), math.degrees(float(qpos[adr[1]]))


def strike_top(release_rad: float, u_strike: float) -> float:
    """Height (above the pivot) of the strike's top at which the tongue clears it at `release_rad`.

    The tongue's lower edge, turned by phi about the pivot, passes over horizontal distance u at
    height (u - h sin phi) tan phi - h cos phi (h: the tongue's half height); the strike starts at u_strike.
    """
    h = TONGUE_HALF[1]
    return (u_strike - h * math.sin(release_rad)) * math.tan(release_rad) - h * math.cos(release_rad)


@register_prop_builder("door", door_state)
def build_door(spec: mujoco.MjSpec, name: str, door: Door, scene: Mapping[str, Prop]) -> None:
    """Frame, leaf on a damped dry-friction hinge, lever handle on a spring joint, tongue-and-strike latch."""
    W, H, t = door.leaf.width, door.leaf.height, door.leaf.thickness
    hinge, handle = door.hinge, door.handle
    side = 1.0 if hinge.side == "left" else -1.0  # hinge at +y (left) or -y
    opens = 1.0 if hinge.opens == "push" else -1.0  # along +x (away from the robot) or towards it
    u = np.array([0.0, -side, 0.0])  # hinge -> latch edge
    n_open = np.array([opens, 0.0, 0.0])
    z = np.array([0.0, 0.0, 1.0])
    frame = [0.45, 0.42, 0.4, 1]
    body = spec.worldbody.add_body(name=name, pos=[*door.position, 0.0], quat=_yaw_quat(math.radians(door.yaw_deg)))

    # frame: two posts and a header, FRAME_DEPTH deep, centred on the door plane
    post_h = FLOOR_GAP + H + DOOR_GAP + HEADER
    for tag, s in (("post_hinge", side), ("post_latch", -side)):
        body.add_geom(
            name=f"{name}/{tag}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[FRAME_DEPTH / 2, POST_WIDTH / 2, post_h / 2],
            pos=[0, s * (W / 2 + DOOR_GAP + POST_WIDTH / 2), post_h / 2],
            rgba=frame,
        )
    body.add_geom(
        name=f"{name}/header",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[FRAME_DEPTH / 2, W / 2 + DOOR_GAP + POST_WIDTH, HEADER / 2],
        pos=[0, 0, post_h - HEADER / 2],
        rgba=frame,
    )

    # leaf on the hinge: positive joint angle opens the door, whichever side and direction
    axis_point = n_open * t / 2 + side * np.array([0.0, W / 2 + DOOR_GAP, 0.0])
    leaf = body.add_body(name=f"{name}/leaf", pos=axis_point.tolist())
    leaf.add_joint(
        name=f"{name}/hinge",
        type=mujoco.mjtJoint.mjJNT_HINGE,
        axis=_cross(u, n_open).tolist(),
        damping=hinge.damping,
        frictionloss=hinge.frictionloss,
        armature=0.1,
        solref_limit=STOP_SOLREF,
        range=[0.0, math.radians(hinge.max_angle_deg)],
        limited=mujoco.mjtLimited.mjLIMITED_TRUE,
    )
    mid = -n_open * t / 2  # the leaf's mid-plane, from the axis
    leaf_center = mid + u * (DOOR_GAP + W / 2) + z * (FLOOR_GAP + H / 2)
    leaf.add_geom(
        name=f"{name}/leaf",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[t / 2, W / 2, H / 2],
        pos=leaf_center.tolist(),
        mass=door.leaf.mass,
        contype=DOOR_CONTYPE,
        conaffinity=DOOR_CONAFFINITY,
        friction=_friction(0.6),
        rgba=[0.75, 0.62, 0.45, 1],
    )
    robot_face = mid + np.array([-t / 2, 0.0, 0.0])  # the leaf face on the robot's side (-x)
    leaf.add_site(name=f"{name}/leaf", pos=(robot_face + u * (DOOR_GAP + W / 2) + z * (FLOOR_GAP + H / 2)).tolist())

    # lever handle on its own spring joint; its centre of mass on the axis, so gravity does not turn it
    pivot = robot_face + u * (DOOR_GAP + W - handle.inset) + z * handle.height
    lever = leaf.add_body(name=f"{name}/handle", pos=pivot.tolist())
    lever.explicitinertial = True
    lever.mass = HANDLE_MASS
    lever.ipos = [0.0, 0.0, 0.0]  # an unset ipos (NaN) is not the body origin
    lever.inertia = [1e-3, 1e-3, 1e-3]
    axis = _cross(u, z)  # +angle: the lever's end (towards the hinge) goes down, the tongue up
    lever.add_joint(
        name=f"{name}/handle",
        type=mujoco.mjtJoint.mjJNT_HINGE,
        axis=axis.tolist(),
        stiffness=handle.stiffness,
        springref=-math.radians(HANDLE_PRELOAD_DEG),
        damping=HANDLE_DAMPING,
        armature=1e-3,
        solref_limit=STOP_SOLREF,
        range=[0.0, math.radians(handle.max_deg)],
        limited=mujoco.mjtLimited.mjLIMITED_TRUE,
    )
    out = np.array([-SPINDLE, 0.0, 0.0])  # the lever stands off the face, towards the robot
    metal = [0.78, 0.78, 0.8, 1]
    lever.add_geom(
        name=f"{name}/spindle",
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        size=[0.01, 0, 0],
        fromto=[0, 0, 0, *out],
        contype=DOOR_CONTYPE,
        conaffinity=DOOR_CONAFFINITY,
        rgba=metal,
    )
    lever.add_geom(
        name=f"{name}/handle",
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        size=[LEVER_RADIUS, 0, 0],
        fromto=[*out, *(out - u * handle.length)],
        contype=DOOR_CONTYPE,
        conaffinity=DOOR_CONAFFINITY,
        friction=_friction(1.0),
        rgba=metal,
    )
    lever.add_site(name=f"{name}/handle", pos=(out - u * handle.length * 0.6).tolist())

    # latch: the tongue (on the handle) reaches past the leaf edge behind a strike in the latch post
    release = math.radians(handle.release_deg)
    u_edge = handle.inset  # pivot -> leaf's latch edge, along u
    u_strike = u_edge + DOOR_GAP  # the strike starts at the post's face
    tongue_in = (t / 2) * np.array([1.0, 0.0, 0.0])  # the leaf's mid-plane, from the robot face
    tongue_u0, tongue_u1 = u_edge - 0.02, u_edge + TONGUE_REACH
    # beyond this leaf angle the tongue has passed the strike (tongue radius ~ the leaf's width)
    catch_deg = math.degrees((2 * TONGUE_HALF[0] + STRIKE_PLAY + STRIKE_DEPTH) / (W + DOOR_GAP))
    spec.add_numeric(name=f"{name}/latch", data=[handle.release_deg, catch_deg, 1.0 if door.latch else 0.0])
    if door.latch:
        lever.add_geom(
            name=f"{name}/tongue",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[TONGUE_HALF[0], (tongue_u1 - tongue_u0) / 2, TONGUE_HALF[1]],
            pos=(tongue_in + u * (tongue_u0 + tongue_u1) / 2).tolist(),
            condim=1,
            contype=TONGUE_CONTYPE,
            conaffinity=TONGUE_CONAFFINITY,
            group=HIDDEN_GROUP,
            rgba=metal,
        )
        top = strike_top(release, u_strike)
        bottom = -0.04
        # the strike, in the door body's frame: in front of the tongue in the opening direction
        strike_n = opens * (TONGUE_HALF[0] + STRIKE_PLAY + STRIKE_DEPTH / 2)
        pivot_door = axis_point + pivot + tongue_in  # tongue centre line at the pivot, door frame
        strike_c = pivot_door + np.array([strike_n, 0.0, 0.0]) + u * (u_strike + 0.015) + z * (top + bottom) / 2
        body.add_geom(
            name=f"{name}/strike",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[STRIKE_DEPTH / 2, 0.015, (top - bottom) / 2],
            pos=strike_c.tolist(),
            condim=1,
            contype=STRIKE_CONTYPE,
            conaffinity=STRIKE_CONAFFINITY,
            group=HIDDEN_GROUP,
            rgba=[0.3, 0.3, 0.3, 1],
        )
    body.add_site(name=f"{name}/hinge", pos=(axis_point + z * handle.height).tolist())
    body.add_site(name=f"{name}/center", pos=[0.0, 0.0, FLOOR_GAP + H / 2])  # the doorway's centre
    for joint in ("hinge", "handle"):
        spec.add_sensor(
            name=f"{name}/{joint}_angle",
            type=mujoco.mjtSensor.mjSENS_JOINTPOS,
            objtype=mujoco.mjtObj.mjOBJ_JOINT,
            objname=f"{name}/{joint}",
        )


# ---------------------------------------------------------------- shelf

SHELF_PANEL = 0.02  # side panel thickness, m
SHELF_LIP = 0.015  # lip thickness, m


@dataclass(frozen=True)
class ShelfState(TableState):
    """A shelf reads as a table (`top_center`, `height`) and its lip."""

    #: height of the lip above the board, m (0: none)
    lip_height: float


def shelf_state(model: mujoco.MjModel, data: mujoco.MjData, name: str) -> ShelfState:
    (lip,) = _numeric(model, f"{name}/lip")
    table = table_state(model, data, name)
    return ShelfState(top_center=table.top_center, height=table.height, lip_height=float(lip))


@register_prop_builder("shelf", shelf_state)
def build_shelf(spec: mujoco.MjSpec, name: str, shelf: Shelf, scene: Mapping[str, Prop]) -> None:
    """A static board at `height` between two side panels standing on the floor; a lip of
    `lip_height` along the back edge, the panels as high at the sides; the front (-x) is open."""
    body = spec.worldbody.add_body(name=name, pos=[*shelf.position, 0.0], quat=_yaw_quat(math.radians(shelf.yaw_deg)))
    depth, width = shelf.size
    h, t, lip = shelf.height, shelf.thickness, shelf.lip_height
    wood = [0.55, 0.5, 0.42, 1]
    _add_board(body, name, shelf.size, h, t, shelf.friction, wood)
    for i, sy in enumerate((1, -1)):
        body.add_geom(
            name=f"{name}/panel_{i}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[depth / 2, SHELF_PANEL / 2, (h + lip) / 2],
            pos=[0, sy * (width + SHELF_PANEL) / 2, (h + lip) / 2],
            rgba=wood,
        )
    if lip > 0:  # the side panels rise as high as the lip: they are its sides
        body.add_geom(
            name=f"{name}/lip",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[SHELF_LIP / 2, width / 2, lip / 2],
            pos=[depth / 2 - SHELF_LIP / 2, 0, h + lip / 2],
            friction=_friction(shelf.friction),
            rgba=wood,
        )
    spec.add_numeric(name=f"{name}/lip", data=[lip])


# ---------------------------------------------------------------- wall


@dataclass(frozen=True)
class WallState(PropState):
    #: the centre of the face on the robot's side, at the floor, world, m
    plane_point: list[float]
    #: the face's normal, away from the robot's side (into the wall)
    plane_normal: list[float]
    #: height of the top, m
    height: float


def wall_state(model: mujoco.MjModel, data: mujoco.MjData, name: str) -> WallState:
    bid = _id(model, mujoco.mjtObj.mjOBJ_BODY, name)
    gid = _id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
    R = data.xmat[bid].reshape(3, 3)
    half = model.geom_size[gid]
    return WallState(
        plane_point=(data.xpos[bid] - R[:, 0] * half[0]).tolist(),
        plane_normal=R[:, 0].tolist(),
        height=float(data.geom_xpos[gid][2] + half[2]),
    )


@register_prop_builder("wall", wall_state)
def build_wall(spec: mujoco.MjSpec, name: str, wall: Wall, scene: Mapping[str, Prop]) -> None:
    """A static slab on the floor, `thickness` deep along its normal (body x), `width` along y."""
    body = spec.worldbody.add_body(name=name, pos=[*wall.position, 0.0], quat=_yaw_quat(math.radians(wall.yaw_deg)))
    body.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[wall.thickness / 2, wall.width / 2, wall.height / 2],
        pos=[0, 0, wall.height / 2],
        friction=_friction(wall.friction),
        rgba=[0.8, 0.78, 0.72, 1],
    )
    body.add_site(name=f"{name}/center", pos=[-wall.thickness / 2, 0, wall.height / 2])  # the face's centre
