"""Extensions from other installed packages, found through entry points (docs/extending.md).

Three entry-point groups, one per layer, so that `validate`, `graph` and `schema` load only the
language half of a plugin and stay free of torch and mujoco:

- `locoman.language`: modules that register task-language entries with the `locoman.spec`
  decorators: stage types, props, predicates, reward terms, proprioceptive terms. Loaded before
  the first model is built from the registries (every command).
- `locoman.execution`: modules that bind the implementations of those names: stage programs
  (`locoman.wbc.stages.stage_program`), prop builders (`locoman.sim.props.register_prop_builder`),
  predicate and reward functions (`locoman.env.signals.predicate` / `reward`) and proprio
  functions (`locoman.env.proprio.proprio`). Loaded when a task is executed.
- `locoman.robots`: a folder holding `<robot>/robot.yaml` folders, or a function returning one.

A plugin that fails to load is a `PluginError` naming the plugin, its entry point and the cause
(one line at the command line, exit 2). `LOCOMAN_NO_PLUGINS=1` loads none.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Literal

Layer = Literal["language", "execution"]
GROUPS: dict[str, str] = {
    "language": "locoman.language",
    "execution": "locoman.execution",
    "robots": "locoman.robots",
}


class PluginError(RuntimeError):
    """An installed plugin that cannot be loaded; the message is one line."""


@dataclass
class LoadedPlugin:
    """One entry point that was loaded, and what it added to locoman's registries."""

    group: str
    name: str
    value: str
    distribution: str
    added: dict[str, list[str]] = field(default_factory=dict)


_loaded: dict[str, list[LoadedPlugin]] = {}
_loading: set[str] = set()


def disabled() -> bool:
    return os.environ.get("LOCOMAN_NO_PLUGINS", "") not in ("", "0")


def entry_points(group: str) -> list[metadata.EntryPoint]:
    """The installed entry points of `group`, sorted by name (a stable load order)."""
    if disabled():
        return []
    return sorted(metadata.entry_points(group=group), key=lambda point: (point.name, point.value))


def load(layer: Layer) -> list[LoadedPlugin]:
    """Import every plugin module of `layer` once (later calls return the same list)."""
    if layer in _loaded:
        return _loaded[layer]
    if layer in _loading:  # a plugin module that builds models while it is being imported
        return []
    _loading.add(layer)
    try:
        loaded = []
        for point in entry_points(GROUPS[layer]):
            before = _registered(layer)
            _load_one(point)
            after = _registered(layer)
            added = {kind: [n for n in names if n not in before[kind]] for kind, names in after.items()}
            loaded.append(
                LoadedPlugin(
                    point.group,
                    point.name,
                    point.value,
                    _distribution(point),
                    {kind: names for kind, names in added.items() if names},
                )
            )
        _loaded[layer] = loaded
        return loaded
    finally:
        _loading.discard(layer)


def plugin_robot_dirs() -> list[Path]:
    """The robot folders that installed plugins provide (group `locoman.robots`)."""
    folders = []
    for point in entry_points(GROUPS["robots"]):
        value = _load_one(point)
        if callable(value):
            value = _call(point, value)
        if not isinstance(value, str | os.PathLike):
            raise PluginError(
                f"{_describe(point)}: must name a folder (a str or Path, or a function returning one), "
                f"got {type(value).__name__}"
            )
        folder = Path(value)
        if not folder.is_dir():
            raise PluginError(f"{_describe(point)}: robot folder {folder} does not exist")
        folders.append(folder)
    return folders


def _load_one(point: metadata.EntryPoint) -> object:
    try:
        return point.load()
    except PluginError:
        raise
    except Exception as error:
        reason = str(error).splitlines()[0] if str(error) else ""
        raise PluginError(
            f"{_describe(point)} failed to load: {type(error).__name__}{': ' + reason if reason else ''}"
            " (set LOCOMAN_NO_PLUGINS=1 to run without plugins)"
        ) from error


def _call(point: metadata.EntryPoint, function: Callable[[], object]) -> object:
    try:
        return function()
    except Exception as error:
        raise PluginError(f"{_describe(point)} failed: {type(error).__name__}: {error}") from error


def _describe(point: metadata.EntryPoint) -> str:
    return f"plugin {point.name!r} ({point.group} = {point.value}, from {_distribution(point)})"


def _distribution(point: metadata.EntryPoint) -> str:
    dist = getattr(point, "dist", None)
    return f"{dist.name} {dist.version}" if dist is not None else "an unknown distribution"


def _registered(layer: Layer) -> dict[str, list[str]]:
    """The names in every registry of `layer` now (to tell what a plugin added)."""
    from locoman.spec.conditions import predicates
    from locoman.spec.observation import proprio_terms
    from locoman.spec.rewards import reward_terms
    from locoman.spec.scene import prop_types
    from locoman.spec.stages import stage_types

    if layer == "language":
        return {
            "stage types": stage_types.names(),
            "props": prop_types.names(),
            "predicates": predicates.names(),
            "reward terms": reward_terms.names(),
            "proprio terms": proprio_terms.names(),
        }
    from locoman.env.proprio import proprio_functions
    from locoman.env.signals import predicate_functions, reward_functions
    from locoman.sim.props import prop_builders
    from locoman.wbc.stages import stage_programs

    return {
        "stage programs": list(stage_programs),
        "prop builders": prop_builders.names(),
        "predicate functions": list(predicate_functions),
        "reward functions": list(reward_functions),
        "proprio functions": list(proprio_functions),
    }
