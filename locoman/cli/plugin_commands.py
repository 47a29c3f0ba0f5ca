"""`locoman plugins`: the installed plugins and what each one adds (docs/extending.md)."""

from __future__ import annotations

import json

import click


@click.command()
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object for machines.")
def plugins(as_json: bool) -> None:
    """List installed plugins (entry points locoman.language, locoman.execution, locoman.robots)
    and the names each adds. Exit status: 0, or 2 when a plugin cannot be loaded."""
    from locoman.paths import robot_search_path
    from locoman.plugins import GROUPS, disabled, entry_points, load

    loaded = [*load("language"), *load("execution")]
    robots = [{"name": p.name, "value": p.value, "group": p.group} for p in entry_points(GROUPS["robots"])]
    if as_json:
        report = {
            "disabled": disabled(),
            "plugins": [
                {"group": p.group, "name": p.name, "value": p.value, "distribution": p.distribution, "added": p.added}
                for p in loaded
            ],
            "robots": robots,
            "robot_search_path": [str(path) for path in robot_search_path()],
        }
        click.echo(json.dumps(report, indent=2))
        return
    if disabled():
        click.echo("plugins are disabled (LOCOMAN_NO_PLUGINS is set)")
        return
    if not loaded and not robots:
        click.echo("no plugins installed (docs/extending.md says how to write one)")
        return
    for plugin in loaded:
        added = "; ".join(f"{kind}: {', '.join(names)}" for kind, names in plugin.added.items()) or "nothing"
        click.echo(f"{plugin.group}  {plugin.name} = {plugin.value}  ({plugin.distribution})")
        click.echo(f"    adds {added}")
    for robot in robots:
        click.echo(f"{robot['group']}  {robot['name']} = {robot['value']}")
    if robots:
        click.echo("robot search path: " + ", ".join(str(path) for path in robot_search_path()))


COMMANDS = [plugins]
