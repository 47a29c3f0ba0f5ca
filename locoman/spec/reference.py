"""The task-language reference, generated from the models and registries.

`python -m locoman.spec.reference > docs/task-language-reference.md` regenerates the page; a test
fails when the committed page and the registries drift apart.
"""

from __future__ import annotations

from types import UnionType
from typing import Any, Literal, Union, get_args, get_origin

from pydantic import BaseModel
from pydantic_core import PydanticUndefined

from locoman.spec.base import reference_of
from locoman.spec.conditions import predicates
from locoman.spec.observation import Depth, DepthNoise, Observation, proprio_terms
from locoman.spec.rewards import RewardTerm, reward_terms
from locoman.spec.scene import prop_types
from locoman.spec.stages import GripControl, stage_types
from locoman.spec.task import Distribution, Disturbance, Episode, RobotSpec, RobotStart, task_model


def _type_name(annotation: Any, metadata: tuple = ()) -> str:
    """A short reader's name for a field type: `3 numbers`, `'left' or 'right'`, `Leaf`."""
    while hasattr(annotation, "__metadata__"):
        metadata = tuple(annotation.__metadata__) + tuple(metadata)
        annotation = get_args(annotation)[0]
    constraints = [*metadata, *(inner for m in metadata for inner in getattr(m, "metadata", []))]
    mins = {n for m in constraints if (n := getattr(m, "min_length", None)) is not None}
    maxs = {n for m in constraints if (n := getattr(m, "max_length", None)) is not None}
    origin = get_origin(annotation)
    if origin is Literal:
        return " or ".join(repr(a) for a in get_args(annotation))
    if origin in (Union, UnionType):
        return " or ".join(_type_name(a) for a in get_args(annotation))
    if origin is list:
        (item,) = get_args(annotation)
        low, high = max(mins, default=None), min(maxs, default=None)
        if low is not None and low == high:
            count = f"{low} "
        else:  # a bound alone is no length: `effectors` (at least 1) takes both hands
            count = " ".join(filter(None, [f"at least {low}" if low else "", f"at most {high}" if high else ""]))
            count = f"{count} " if count else ""
        name = _type_name(item)
        if name in ("number", "integer") and count != "1 ":
            name += "s"
        elif " or " in name:
            name = f"({name})"
        return f"list of {count}{name}"
    if origin is dict:
        return f"mapping of {_type_name(get_args(annotation)[1])}"
    names = {float: "number", int: "integer", str: "text", bool: "boolean", type(None): "null"}
    if annotation in names:
        return names[annotation]
    return getattr(annotation, "__name__", str(annotation)).replace("|", "\\|")


def _default(info: Any) -> str:
    if info.is_required():
        return "**required**"
    if info.default_factory is not None:
        value = info.default_factory()
    else:
        value = info.default
    if value is PydanticUndefined:
        return ""
    if isinstance(value, BaseModel):
        return "(defaults)"
    return f"`{value!r}`".replace("|", "\\|")


def _fields_table(model: type[BaseModel], skip: tuple[str, ...] = (), types: dict[str, str] | None = None) -> list[str]:
    rows = ["| key | type | default | meaning |", "| --- | --- | --- | --- |"]
    for name, info in model.model_fields.items():
        if name in skip:
            continue
        shown = (types or {}).get(name) or _type_name(info.annotation, tuple(info.metadata))
        key = info.alias or name
        description = info.description or ""
        reference = reference_of(info.annotation, info.metadata)
        if reference is not None and reference[1] is not None:
            description += f" ({reference[1].phrase()})"
        description = description.replace("|", "\\|")
        rows.append(f"| `{key}` | {shown} | {_default(info)} | {description} |")
    return rows


def _file_sections() -> list[str]:
    """The top-level keys and the fixed models under them (the registries' entries follow)."""
    out = ["## The file", "", "Top-level keys:", ""]
    types = {
        "scene": "mapping of props ([below](#scene-props))",
        "stages": "mapping of stages ([below](#stage-types))",
        "templates": "mapping of partial stages",
        "success": "condition ([predicates](#predicates))",
        "failure": "condition",
        "training": "mapping",
        "robot": "mapping ([below](#robot))",
        "randomize": "mapping of distributions ([below](#randomize))",
        "observation": "mapping ([below](#observation))",
        "disturbances": "list of pushes ([below](#disturbances))",
        "episode": "mapping ([below](#episode))",
    }
    out += _fields_table(task_model(), types=types) + [""]
    nested: list[tuple[str, type[BaseModel], str]] = [
        ("robot", RobotSpec, ""),
        ("robot.start", RobotStart, ""),
        ("randomize", Distribution, "Each entry, keyed by a dotted parameter path (`scene.box.mass`):"),
        ("observation", Observation, ""),
        ("observation.depth", Depth, ""),
        ("observation.depth.noise", DepthNoise, ""),
        ("disturbances", Disturbance, "Each item of the list:"),
        ("episode", Episode, ""),
    ]
    links = {
        "start": "mapping ([below](#robotstart))",
        "depth": "mapping or null ([below](#observationdepth))",
        "noise": "mapping ([below](#observationdepthnoise))",
    }
    for key, model, intro in nested:
        doc = (model.__doc__ or "").strip() if model.__doc__ != BaseModel.__doc__ else ""
        out += [f"### `{key}`", ""]
        out += [" ".join(filter(None, [doc, intro])), ""] if doc or intro else []
        out += _fields_table(model, types=links) + [""]
    out += ["`training` (D4PG settings): [training.md](training.md).", ""]
    return out


def render_reference() -> str:
    out = [
        "# Task-language reference",
        "",
        "Generated from the registries by `python -m locoman.spec.reference`; do not edit by hand.",
        "The guide is [task-language.md](task-language.md).",
        "",
        *_file_sections(),
        "## Stage types",
        "",
        "Every stage also has the FSM keys `base`, `description`, `action`, `done`, `next`, "
        "`terminal`, `reward` and `midway_init` (see the guide).",
        "",
    ]
    for name, model in stage_types.items():
        out += [
            f"### `{name}`",
            "",
            (model.__doc__ or "").strip(),
            "",
            f"Targets the action may move: {', '.join(f'`{t}`' for t in model.targets) or 'none'}.",
            "",
        ]
        out += _fields_table(model, skip=("type",), types={"grip": "mapping or null ([below](#the-grasps-grip))"}) + [
            ""
        ]
    out += [
        "### The grasp's `grip`",
        "",
        f"The `grip` of a `grasp` stage. {' '.join((GripControl.__doc__ or '').split())}",
        "",
    ]
    out += _fields_table(GripControl) + [""]
    out += [
        "## Predicates",
        "",
        "Scopes: `stage` (a stage's `done` and transitions), `task` (`success`, `failure`).",
        "",
    ]
    for name, predicate in predicates.items():
        scopes = ", ".join(sorted(predicate.scopes))
        shorthand = f" Shorthand: `{name}: <{predicate.shorthand}>`." if predicate.shorthand else ""
        out += [f"### `{name}` ({scopes})", "", predicate.description + shorthand, ""]
        if predicate.params.model_fields:
            out += _fields_table(predicate.params) + [""]
    out += ["## Reward terms", "", "Every term has `weight` (default 1.0).", ""]
    for name, term in reward_terms.items():
        out += [f"### `{name}` [{term.unit}]", "", term.description, ""]
        extra = [n for n in term.params.model_fields if n not in RewardTerm.model_fields]
        if extra:
            out += _fields_table(term.params, skip=tuple(RewardTerm.model_fields)) + [""]
    out += ["## Proprioceptive terms", "", "| term | size | unit | meaning |", "| --- | --- | --- | --- |"]
    for name, proprio in proprio_terms.items():
        out.append(f"| `{name}` | {proprio.size} | {proprio.unit} | {proprio.description} |")
    out += ["", "## Scene props", ""]
    for name, prop in prop_types.items():
        parts = f" Parts: {', '.join(f'`{p}`' for p in prop.parts)}." if prop.parts else ""
        out += [f"### `{name}`", "", (prop.__doc__ or "").strip() + parts, ""]
        out += _fields_table(prop, skip=("type",)) + [""]
    return "\n".join(out).rstrip() + "\n"


if __name__ == "__main__":
    print(render_reference(), end="")
