"""Where locoman finds robots, shipped tasks and shipped policies (no heavy imports).

The repository keeps `robots/`, `tasks/` and `policies/` at its top level. A wheel carries copies
of them inside the package, in `locoman/shipped/` (see setup.py); an editable install or a source
checkout reads the top-level folders.
"""

from __future__ import annotations

import os
from pathlib import Path

#: The repository (or source tree) root: `robots/` and `tasks/` live here in an editable install.
PROJECT_ROOT = Path(__file__).resolve().parent.parent

#: Inside an installed wheel: the copies of the repository's robots/, tasks/ and policies/.
SHIPPED_IN_PACKAGE = Path(__file__).resolve().parent / "shipped"

SHIPPED_KINDS = ("robots", "tasks", "policies")


def shipped_dir(kind: str) -> Path:
    """The folder of shipped `robots`, `tasks` or `policies`: inside the package when installed
    from a wheel, else the repository's top-level folder."""
    if kind not in SHIPPED_KINDS:
        raise ValueError(f"no shipped folder {kind!r}; there are {', '.join(SHIPPED_KINDS)}")
    inside = SHIPPED_IN_PACKAGE / kind
    return inside if inside.is_dir() else PROJECT_ROOT / kind


def robot_search_path() -> list[Path]:
    """Folders searched for `<name>/robot.yaml`, in order: $LOCOMAN_ROBOT_PATH (os.pathsep-separated),
    the folders of installed plugins (entry-point group `locoman.robots`), then the shipped robots."""
    from locoman.plugins import plugin_robot_dirs

    extra = [Path(p) for p in os.environ.get("LOCOMAN_ROBOT_PATH", "").split(os.pathsep) if p]
    return [*extra, *plugin_robot_dirs(), shipped_dir("robots")]


def find_robot_dir(name: str) -> Path | None:
    """The folder of robot `name`, or None when no search-path folder holds it."""
    for root in robot_search_path():
        candidate = root / name
        if (candidate / "robot.yaml").is_file():
            return candidate
    return None


def shipped_tasks() -> dict[str, Path]:
    """Every shipped task file by its name: its path below the tasks folder without `.yaml`
    (`door_opening`, `examples/reach`)."""
    root = shipped_dir("tasks")
    found = sorted(root.rglob("*.yaml")) if root.is_dir() else []
    return {path.relative_to(root).with_suffix("").as_posix(): path for path in found}


def shipped_policies() -> dict[str, Path]:
    """Every shipped policy (a run folder with its `config.json`) by its name (`door_opening`)."""
    root = shipped_dir("policies")
    found = sorted(p.parent for p in root.glob("*/config.json")) if root.is_dir() else []
    return {path.name: path for path in found}


def resolve_task(task: str | Path) -> Path:
    """A task argument as a file: the path itself when it exists, else the shipped task of that
    name (`door_opening`, `examples/reach.yaml`), else the path unchanged (for the caller's 'no such
    file')."""
    path = Path(task)
    if path.exists():
        return path
    return shipped_tasks().get(_name(task), path)


def resolve_policy(policy: str | Path) -> Path:
    """A policy argument: the path itself when it exists, else the shipped policy of that name,
    else the path unchanged."""
    path = Path(policy)
    if path.exists():
        return path
    return shipped_policies().get(_name(policy), path)


def _name(argument: str | Path) -> str:
    text = str(argument).replace(os.sep, "/").strip("/")
    return text.removesuffix(".yaml")
