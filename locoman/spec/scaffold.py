"""`locoman new NAME`: a small, commented, valid task file from a template."""

from __future__ import annotations

import re
from pathlib import Path

from jinja2 import Environment, PackageLoader, StrictUndefined


class ScaffoldError(ValueError):
    """The name is not usable, or the file exists."""


def render_new_task(name: str) -> str:
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]{0,63}", name):
        raise ScaffoldError(f"task name {name!r}: use letters, digits and '_' (not starting with a digit)")
    env = Environment(
        loader=PackageLoader("locoman.spec", "templates"), undefined=StrictUndefined, keep_trailing_newline=True
    )
    return env.get_template("new_task.yaml.j2").render(name=name)


def write_new_task(name: str, directory: Path, *, force: bool = False) -> Path:
    text = render_new_task(name.removesuffix(".yaml"))
    path = directory / f"{name.removesuffix('.yaml')}.yaml"
    if path.exists() and not force:
        raise ScaffoldError(f"{path} exists; use --force to overwrite it")
    directory.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path
