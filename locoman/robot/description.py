"""Robot descriptions: `robots/<name>/robot.yaml` plus the model file it names.

Only pydantic, pyyaml and the standard library are imported here: the task checker
(`locoman validate`) uses this module to verify frame and joint names and must start without
mujoco or placo. Joint names (in file order) and position limits are read from the MJCF model with
`xml.etree`, so the model stays the one source of kinematics; robot.yaml adds what the model does
not say (which frames tasks may name, chains, contact surfaces, sensors, camera, posture, gains).
"""

from __future__ import annotations

import fnmatch
import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from locoman.paths import find_robot_dir, robot_search_path

CHAIN_NAMES = ("left_leg", "right_leg", "left_arm", "right_arm")


class RobotDescriptionError(Exception):
    """robot.yaml or its model file is missing or wrong; the message names the file and the problem."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Sides(_Strict):
    """A frame name per side."""

    left: str
    right: str


class PalmPad(_Strict):
    """Thin pad on two passive spring hinges at the palm (added in simulation only)."""

    thickness: float = Field(gt=0, description="m")
    mass: float = Field(gt=0, description="kg, taken out of the hand so the total mass is unchanged")
    stiffness: float = Field(gt=0, description="N·m/rad of each hinge")
    damping: float = Field(ge=0, description="N·m·s/rad of each hinge")
    range: float = Field(gt=0, description="rad, symmetric hinge range")


class ContactSurface(_Strict):
    """A surface the robot makes contact with: a foot sole or a palm."""

    frame: str
    size: tuple[float, float] = Field(description="length along frame x, width along frame y (m)")
    friction: float = Field(gt=0)
    geom: str | None = Field(default=None, description="model geom of the surface, if any")
    pad: PalmPad | None = None


class Sensor(_Strict):
    """A sensor mounted at a model site."""

    type: Literal["force_torque", "imu"]
    site: str


class Camera(_Strict):
    """The head depth camera: pinhole intrinsics from resolution and vertical field of view."""

    name: str
    site: str
    width: int = Field(gt=0)
    height: int = Field(gt=0)
    fovy_deg: float = Field(gt=0, lt=180)
    depth_range: tuple[float, float]

    @property
    def focal_px(self) -> float:
        """fx = fy in pixels (square pixels, principal point at the image centre)."""
        return self.height / (2.0 * math.tan(math.radians(self.fovy_deg) / 2.0))

    @property
    def intrinsics(self) -> dict[str, float]:
        f = self.focal_px
        return {"fx": f, "fy": f, "cx": self.width / 2.0, "cy": self.height / 2.0}


class GainRule(_Strict):
    joints: str = Field(description="glob pattern over joint names")
    kp: float = Field(gt=0, description="N·m/rad")
    kv: float = Field(ge=0, description="N·m·s/rad")


class LimitRule(_Strict):
    joints: str = Field(description="glob pattern over joint names")
    velocity: float = Field(gt=0, description="rad/s")
    torque: float = Field(gt=0, description="N·m")


class RobotFile(_Strict):
    """The schema of robot.yaml."""

    name: str
    model: str = Field(description="MJCF file, relative to robot.yaml")
    summary: str = ""
    frames: dict[str, str] = Field(description="frame name -> what it is")
    feet: Sides
    hands: Sides
    palms: Sides
    chains: dict[str, list[str]]
    contact_surfaces: dict[str, ContactSurface]
    sensors: dict[str, Sensor]
    camera: Camera
    default_posture: dict[str, float] = {}
    gains: list[GainRule]
    limits: list[LimitRule]

    @model_validator(mode="after")
    def _required_chains(self) -> RobotFile:
        missing = [c for c in CHAIN_NAMES if c not in self.chains]
        if missing:
            raise ValueError(f"chains must include {', '.join(missing)}")
        return self


class JointInfo(_Strict):
    name: str
    lower: float
    upper: float
    kp: float
    kv: float
    velocity_limit: float
    torque_limit: float


class RobotDescription(_Strict):
    """Everything known about a robot without loading a physics engine."""

    name: str
    directory: Path
    model_path: Path
    spec: RobotFile
    joints: list[JointInfo] = Field(description="in model-file order")
    model_bodies: list[str]
    model_sites: list[str]
    mass_below_site: dict[str, float] = Field(
        description="kg carried below each sensor site (the subtree of the site's body): a foot F/T "
        "sensor does not feel its sole plate's weight"
    )

    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.joints]

    @property
    def frame_names(self) -> list[str]:
        return list(self.spec.frames)

    @property
    def chains(self) -> dict[str, list[str]]:
        return {k: list(v) for k, v in self.spec.chains.items()}

    @property
    def hands(self) -> Sides:
        return self.spec.hands

    @property
    def feet(self) -> Sides:
        return self.spec.feet

    @property
    def palms(self) -> Sides:
        return self.spec.palms

    @property
    def sensors(self) -> dict[str, Sensor]:
        return dict(self.spec.sensors)

    @property
    def camera(self) -> Camera:
        return self.spec.camera

    @property
    def dof(self) -> int:
        return len(self.joints)

    def joint(self, name: str) -> JointInfo:
        for j in self.joints:
            if j.name == name:
                return j
        raise KeyError(name)

    def default_posture(self) -> dict[str, float]:
        """Every joint's standing angle (rad)."""
        return {j.name: float(self.spec.default_posture.get(j.name, 0.0)) for j in self.joints}


def _subtree_mass(body: ET.Element) -> float:
    inertial = body.find("inertial")
    own = float(inertial.get("mass", 0.0)) if inertial is not None else 0.0
    return own + sum(_subtree_mass(child) for child in body.findall("body"))


def _parse_mjcf(path: Path) -> tuple[list[tuple[str, float, float]], list[str], list[str], dict[str, float]]:
    """(joints as (name, lower, upper) in file order, body names, site names, subtree mass of each
    site's body) of an MJCF file."""
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise RobotDescriptionError(f"{path}: cannot read the model: {exc}") from None
    compiler = root.find("compiler")
    degrees = compiler is None or compiler.get("angle", "degree") == "degree"
    world = root.find("worldbody")
    if world is None:
        raise RobotDescriptionError(f"{path}: no <worldbody>")
    joints = []
    for j in world.iter("joint"):
        name = j.get("name")
        if name is None:
            raise RobotDescriptionError(f"{path}: every joint needs a name")
        if j.get("type", "hinge") != "hinge":
            raise RobotDescriptionError(f"{path}: joint '{name}' must be a hinge (the free joint is added by locoman)")
        rng = j.get("range")
        if rng is None:
            raise RobotDescriptionError(f"{path}: joint '{name}' has no range")
        lo, hi = (float(v) for v in rng.split())
        if degrees:
            lo, hi = math.radians(lo), math.radians(hi)
        joints.append((name, lo, hi))
    bodies = [name for b in world.iter("body") if (name := b.get("name"))]
    sites = [name for s in world.iter("site") if (name := s.get("name"))]
    below = {
        name: _subtree_mass(body)
        for body in world.iter("body")
        for site in body.findall("site")
        if (name := site.get("name"))
    }
    return joints, bodies, sites, below


def _first_match(rules, joint: str):
    for rule in rules:
        if fnmatch.fnmatchcase(joint, rule.joints):
            return rule
    return None


def _cross_check(where: Path, spec: RobotFile, joint_names: list[str], bodies: list[str], sites: list[str]) -> None:
    frames = set(bodies) | set(sites)
    problems: list[str] = []
    for f in spec.frames:
        if f not in frames:
            problems.append(f"frame '{f}' is neither a body nor a site of {spec.model}")
    for field, sides in (("feet", spec.feet), ("hands", spec.hands), ("palms", spec.palms)):
        for side in ("left", "right"):
            if getattr(sides, side) not in spec.frames:
                problems.append(f"{field}.{side} '{getattr(sides, side)}' is not listed under frames")
    known = set(joint_names)
    for chain, joints in spec.chains.items():
        for j in joints:
            if j not in known:
                problems.append(f"chain '{chain}' names unknown joint '{j}'")
    for j in spec.default_posture:
        if j not in known:
            problems.append(f"default_posture names unknown joint '{j}'")
    for name, surface in spec.contact_surfaces.items():
        if surface.frame not in spec.frames:
            problems.append(f"contact surface '{name}': frame '{surface.frame}' is not listed under frames")
    for name, sensor in spec.sensors.items():
        if sensor.site not in sites:
            problems.append(f"sensor '{name}': '{sensor.site}' is not a site of {spec.model}")
    if spec.camera.site not in sites:
        problems.append(f"camera: '{spec.camera.site}' is not a site of {spec.model}")
    for field, rules in (("gains", spec.gains), ("limits", spec.limits)):
        for rule in rules:
            if not any(fnmatch.fnmatchcase(j, rule.joints) for j in joint_names):
                problems.append(f"{field}: pattern '{rule.joints}' matches no joint")
        for j in joint_names:
            if _first_match(rules, j) is None:
                problems.append(f"{field}: no pattern matches joint '{j}'")
    if problems:
        raise RobotDescriptionError(f"{where}: " + "; ".join(problems))


def load_robot_description(name_or_path: str | Path) -> RobotDescription:
    """Load a robot by name (searched with `locoman.paths.find_robot_dir`) or by a folder/robot.yaml path."""
    candidate = Path(name_or_path)
    if candidate.is_file():
        yaml_path = candidate
    elif (candidate / "robot.yaml").is_file():
        yaml_path = candidate / "robot.yaml"
    else:
        found = find_robot_dir(str(name_or_path))
        if found is None:
            searched = ", ".join(str(p) for p in robot_search_path())
            raise RobotDescriptionError(f"robot '{name_or_path}' not found (searched {searched})")
        yaml_path = found / "robot.yaml"
    try:
        raw = yaml.safe_load(yaml_path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise RobotDescriptionError(f"{yaml_path}: cannot read: {exc}") from None
    try:
        spec = RobotFile.model_validate(raw)
    except ValidationError as exc:
        lines = [f"{'.'.join(str(p) for p in e['loc']) or '(top)'}: {e['msg']}" for e in exc.errors()]
        raise RobotDescriptionError(f"{yaml_path}: " + "; ".join(lines)) from None
    model_path = (yaml_path.parent / spec.model).resolve()
    if not model_path.is_file():
        raise RobotDescriptionError(f"{yaml_path}: model file '{spec.model}' not found")
    joints, bodies, sites, below = _parse_mjcf(model_path)
    joint_names = [j[0] for j in joints]
    _cross_check(yaml_path, spec, joint_names, bodies, sites)
    infos = []
    for name, lo, hi in joints:
        gain, limit = _first_match(spec.gains, name), _first_match(spec.limits, name)
        infos.append(
            JointInfo(
                name=name,
                lower=lo,
                upper=hi,
                kp=gain.kp,
                kv=gain.kv,
                velocity_limit=limit.velocity,
                torque_limit=limit.torque,
            )
        )
    return RobotDescription(
        name=spec.name,
        directory=yaml_path.parent.resolve(),
        model_path=model_path,
        spec=spec,
        joints=infos,
        model_bodies=bodies,
        model_sites=sites,
        mass_below_site=below,
    )
