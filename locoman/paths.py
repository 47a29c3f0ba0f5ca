"""Where locoman finds robots and shipped tasks (no heavy imports)."""

from __future__ import annotations

import os
from pathlib import Path

#: The repository (or source tree) root: `robots/` and `tasks/` live here in an editable install.
PROJECT_ROOT = Path(__file__).resolve().parent.parent


def robot_search_path() -> list[Path]:
    """Folders searched for `robots/<name>/`: $LOCOMAN_ROBOT_PATH (os.pathsep-separated), then the project's."""
    extra = [Path(p) for p in os.environ.get("LOCOMAN_ROBOT_PATH", "").split(os.pathsep) if p]
    return [*extra, PROJECT_ROOT / "robots"]


def find_robot_dir(name: str) -> Path | None:
    """The folder of robot `name`, or None when no search-path folder holds it."""
    for root in robot_search_path():
        candidate = root / name
        if (candidate / "robot.yaml").is_file():
            return candidate
    return None
