"""Commands on task files: validate, schema, graph, new (no torch, mujoco or placo)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click


@click.command()
@click.argument("paths", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object for machines.")
@click.option("--no-robot-check", is_flag=True, help="Do not check frame and joint names against the robot.")
def validate(paths: tuple[Path, ...], as_json: bool, no_robot_check: bool) -> None:
    """Check task files completely; print every problem as FILE:LINE:COL: error: MESSAGE.

    A folder stands for every *.yaml file below it. Exit status: 0 when every file is valid,
    1 when any is invalid, 2 for usage errors.
    """
    from locoman.paths import resolve_task
    from locoman.spec.check import check_file
    from locoman.spec.source import printable

    paths = tuple(resolve_task(p) for p in paths)  # a shipped task's name stands for its file
    missing = [p for p in paths if not p.exists()]
    if missing:
        raise click.UsageError(f"no such file or shipped task: {printable(str(missing[0]))} (see `locoman tasks`)")
    files: list[Path] = []
    for path in paths:
        found = sorted(path.rglob("*.yaml")) if path.is_dir() else [path]
        if not found:
            raise click.UsageError(f"{path}: a folder with no .yaml task files")
        files += found
    results = [check_file(path, robot_check=not no_robot_check) for path in files]
    if as_json:
        report = {
            "valid": all(r.ok for r in results),
            "files": [
                {"file": r.file, "valid": r.ok, **r.summary(), "problems": [p.to_dict() for p in r.problems]}
                for r in results
            ],
        }
        click.echo(json.dumps(report, indent=2))
    else:
        for result in results:
            for problem in result.problems:
                click.echo(str(problem))
            if result.ok:
                s = result.summary()
                midway = len(s["midway_init_stages"])
                click.echo(
                    f"{printable(str(result.file))}: ok: task {s['task']!r}, {_count(s['stages'], 'stage')}, "
                    f"{_count(s['transitions'], 'transition')}, action size {s['action_size']}, "
                    f"proprio {s['proprio_size']}, {_count(midway, 'mid-way init stage')}"
                )
            else:
                errors = sum(p.severity == "error" for p in result.problems)
                click.echo(f"{printable(str(result.file))}: invalid: {errors} error{'s' if errors != 1 else ''}")
    sys.exit(0 if all(r.ok for r in results) else 1)


def checked_task(task: Path, consequence: str):
    """The validated spec of TASK, or every problem on stderr and exit 1 (2: no such file)."""
    from locoman.paths import resolve_task
    from locoman.spec.check import check_file
    from locoman.spec.source import printable

    task = resolve_task(task)
    if not task.exists():
        raise click.UsageError(f"no such file or shipped task: {printable(str(task))} (see `locoman tasks`)")
    result = check_file(task)
    if not result.ok:
        for problem in result.problems:
            click.echo(str(problem), err=True)
        click.echo(f"{printable(str(task))}: invalid; {consequence}", err=True)
        sys.exit(1)
    return result.spec


def _count(number: int, noun: str) -> str:
    return f"{number} {noun}{'' if number == 1 else 's'}"


class Refused(click.ClickException):
    """An output the command will not write (exit 2, like a usage error, but one line: nothing ran)."""

    exit_code = 2


def check_output(path: Path, *, option: str = "", inputs: tuple[Path, ...] = (), force: bool = True) -> None:
    """Refuse, before anything runs, to write `path` over an input, through a dangling symlink, or
    (without `force`) over an existing file. The rules of every command that writes: docs/cli.md."""
    import os

    where = f"{option} {path}".lstrip()
    for source in inputs:
        if path.exists() and source.exists() and os.path.samefile(path, source):
            raise Refused(f"{where}: that is {source}, an input of this command; write elsewhere")
    if path.is_symlink() and not path.exists():
        raise Refused(
            f"{where}: a symlink to {os.readlink(path)}, which does not exist; remove the link or write elsewhere"
        )
    if not force and path.exists():
        raise Refused(f"{where}: exists; use --force to overwrite it")


def write_output(path: Path, text: str, *, option: str = "") -> None:
    """Write `text` to `path`, creating its folder; an OS failure is one line naming the path and the
    reason (exit 1), and leaves no partial file where there was none."""
    existed = path.exists()
    try:
        if not path.parent.exists():  # (a folder that is a file: "Not a directory" from open)
            path.parent.mkdir(parents=True)
        with path.open("w", encoding="utf-8") as file:
            file.write(text)
    except OSError as error:
        if not existed and path.is_file():
            path.unlink(missing_ok=True)
        where = f"{option} {path}".lstrip()
        raise click.ClickException(f"{where}: cannot write it ({error.strerror or error})") from None


@click.command()
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Write the schema to this file instead of standard output.",
)
def schema(output: Path | None) -> None:
    """Print the JSON Schema of task files (for editors: see docs/editor.md)."""
    from locoman.spec.schema import task_json_schema

    if output is not None:
        check_output(output, option="-o")
    text = json.dumps(task_json_schema(), indent=2) + "\n"
    if output is None:
        click.echo(text, nl=False)
    else:
        write_output(output, text, option="-o")
        click.echo(f"wrote {output}")


@click.command()
@click.argument("task", type=click.Path(path_type=Path))
@click.option(
    "-o",
    "--output",
    required=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="Diagram file: .svg, .html, .mmd (Mermaid) or .dot (Graphviz).",
)
@click.option("--columns", type=click.IntRange(min=1, max=20), help="Stages per row (default: from the size).")
def graph(task: Path, output: Path, columns: int | None) -> None:
    """Draw a task's state machine; the format follows the output's extension."""
    from locoman.fsm.render import EXTENSIONS, render
    from locoman.paths import resolve_task

    task = resolve_task(task)
    fmt = EXTENSIONS.get(output.suffix.lower())
    if fmt is None:  # refused before anything is checked
        raise click.UsageError(
            f"cannot tell the diagram format of {output.name!r}; use one of: " + ", ".join(EXTENSIONS)
        )
    check_output(output, option="-o", inputs=(task,))
    spec = checked_task(task, "nothing drawn")
    try:
        text = render(spec.stage_graph(), fmt, columns=columns)
    except ValueError as error:
        raise click.UsageError(str(error)) from None
    write_output(output, text, option="-o")
    click.echo(f"wrote {output} ({fmt}, {len(spec.stages)} stages)")


@click.command()
@click.argument("name")
@click.option(
    "--dir",
    "directory",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("."),
    show_default=True,
    help="Folder to write NAME.yaml into.",
)
@click.option("--force", is_flag=True, help="Overwrite an existing file.")
def new(name: str, directory: Path, force: bool) -> None:
    """Write NAME.yaml: a small, commented, valid task to start from."""
    from locoman.spec.scaffold import ScaffoldError, render_new_task

    name = name.removesuffix(".yaml")
    try:
        text = render_new_task(name)
    except ScaffoldError as error:
        raise click.UsageError(str(error)) from None
    path = directory / f"{name}.yaml"
    check_output(path, force=force)
    write_output(path, text)
    click.echo(
        f"wrote {path}: check it with `locoman validate {path}`, draw it with "
        f"`locoman graph {path} -o {path.with_suffix('.svg')}`"
    )


@click.command()
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object for machines.")
def tasks(as_json: bool) -> None:
    """List the shipped tasks and policies; any command taking a TASK (or --policy) accepts their names."""
    from locoman.paths import shipped_dir, shipped_policies, shipped_tasks

    found = shipped_tasks()
    policies = shipped_policies()
    rows: list[dict[str, str | None]] = [
        {
            "name": name,
            "file": str(path),
            "description": _description(path),
            "policy": str(policies[name]) if name in policies else None,
        }
        for name, path in found.items()
    ]
    if as_json:
        click.echo(json.dumps({"tasks_folder": str(shipped_dir("tasks")), "tasks": rows}, indent=2))
        return
    click.echo(f"shipped tasks ({shipped_dir('tasks')}):")
    width = max((len(name) for name in found), default=0)
    for row in rows:
        trained = f"  [trained policy: --policy {row['name']}]" if row["policy"] else ""
        click.echo(f"  {row['name']:<{width}}  {row['description']}{trained}")
    click.echo("e.g. `locoman validate door_opening`, `locoman run examples/reach --episodes 3`")


def _description(path: Path, width: int = 72) -> str:
    """The first sentence of a task file's `description:`, else of its first comment (shortened to
    `width`), or ''."""
    from locoman.spec.source import load_yaml, printable

    raw = path.read_bytes()
    data, _ = load_yaml(raw, str(path))
    text = data.get("description") if isinstance(data, dict) else None
    if not isinstance(text, str):
        first = raw.decode("utf-8", "replace").splitlines()[:1]
        text = first[0].lstrip("# ") if first and first[0].startswith("#") else ""
    line = " ".join(text.split()).split(". ")[0].rstrip(".")
    return printable(line if len(line) <= width else line[: width - 1] + "…")


COMMANDS = [validate, schema, graph, new, tasks]
