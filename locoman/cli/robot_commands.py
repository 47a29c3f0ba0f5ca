"""Commands on robot descriptions: `locoman robot info NAME [--json]`."""

from __future__ import annotations

import json

import click


@click.group()
def robot() -> None:
    """Inspect robot descriptions (robots/<name>/)."""


def robot_info(name: str) -> dict:
    """The facts `locoman robot info` prints (loads PlaCo and MuJoCo)."""
    from locoman.robot.description import load_robot_description
    from locoman.robot.models import build_mjspec, models_agree

    desc = load_robot_description(name)
    model = build_mjspec(desc).compile()
    agreement = models_agree(desc)
    return {
        "name": desc.name,
        "dof": desc.dof,
        "mass": round(float(model.body_subtreemass[0]), 6),
        "height": round(_standing_height(desc, model), 4),
        "joints": desc.joint_names,
        "chains": desc.chains,
        "sensors": {k: {"type": s.type, "site": s.site} for k, s in desc.sensors.items()},
        "camera": {
            "name": desc.camera.name,
            "site": desc.camera.site,
            "width": desc.camera.width,
            "height": desc.camera.height,
            **desc.camera.intrinsics,
        },
        "frames": desc.frame_names,
        "models_agree": agreement.ok,
        "agreement": {
            "mass_error": agreement.mass_error,
            "com_error": agreement.com_error,
            "frame_error": agreement.frame_error,
            "tolerance": agreement.tolerance,
        },
    }


def _standing_height(desc, model) -> float:
    """Top of the highest geom minus the lowest sole point at the zero posture."""
    import mujoco

    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    robot_geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] != 0]
    top = max(data.geom_xpos[g][2] + _vertical_half_extent(model, data, g) for g in robot_geoms)
    bottom = min(data.geom_xpos[g][2] - _vertical_half_extent(model, data, g) for g in robot_geoms)
    return float(top - bottom)


def _vertical_half_extent(model, data, g) -> float:
    import mujoco
    import numpy as np

    size, R = model.geom_size[g], data.geom_xmat[g].reshape(3, 3)
    kind = model.geom_type[g]
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return float(size[0])
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return float(abs(R[2, 2]) * size[1] + size[0])
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return float(np.abs(R[2, :]) @ size)
    return float(model.geom_rbound[g])


@robot.command("info")
@click.argument("name")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def info(name: str, as_json: bool) -> None:
    """Name, dof, mass, height, joints, chains, sensors, frames and whether PlaCo and MuJoCo agree."""
    from locoman.robot.description import RobotDescriptionError

    try:
        facts = robot_info(name)
    except RobotDescriptionError as exc:
        raise click.ClickException(str(exc)) from None
    if as_json:
        click.echo(json.dumps(facts, indent=2))
        return
    click.echo(f"robot   {facts['name']}: {facts['dof']} dof, {facts['mass']:.2f} kg, {facts['height']:.3f} m")
    for chain, joints in facts["chains"].items():
        click.echo(f"chain   {chain}: {', '.join(joints)}")
    for sensor, s in facts["sensors"].items():
        click.echo(f"sensor  {sensor}: {s['type']} at {s['site']}")
    cam = facts["camera"]
    click.echo(f"camera  {cam['name']}: {cam['width']}x{cam['height']}, fx=fy={cam['fx']:.2f} px at {cam['site']}")
    click.echo(f"frames  {', '.join(facts['frames'])}")
    a = facts["agreement"]
    click.echo(
        f"models_agree {str(facts['models_agree']).lower()} (mass {a['mass_error']:.1e} kg, "
        f"CoM {a['com_error']:.1e} m, frames {a['frame_error']:.1e}; tolerance {a['tolerance']:.0e})"
    )


COMMANDS = [robot]
