"""Checking a task file completely before anything runs.

`check_file(path)` reads, parses and validates a task file and reports *every* problem as a
`Problem` (file, line, column, message with a hint), never raising for anything the file holds.
The checks, in order:
1. bytes → YAML (`locoman.spec.source`): syntax, encoding, duplicate keys, tags, alias bombs;
2. `base:` inheritance of stage definitions, resolved (missing bases, cycles);
3. the models (`locoman.spec.task`): unknown keys, types, ranges, non-finite numbers;
4. cross-references: stages, props and their parts, robot frames, joints and cameras, predicates
   in the right place, action components and indices, randomised parameter paths and ranges;
5. the stage graph (`locoman.fsm.graph`): reachability, dead ends, a reachable terminal stage.
"""

from __future__ import annotations

import contextlib
import difflib
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from types import UnionType
from typing import Annotated, Any, Union, get_args, get_origin

from pydantic import BaseModel, TypeAdapter, ValidationError
from pydantic.fields import FieldInfo
from pydantic_core import ErrorDetails

from locoman.spec.base import FRAME_KINDS, IDENTIFIER_PATTERN, VECTOR_COMPONENTS, Accepts, reference_of
from locoman.spec.conditions import predicates
from locoman.spec.observation import proprio_terms
from locoman.spec.scene import prop_types, prop_union
from locoman.spec.source import (
    MAX_FILE_BYTES,
    Position,
    Problem,
    SourceMap,
    SourceSeq,
    load_yaml,
    printable,
)
from locoman.spec.stages import stage_types
from locoman.spec.task import stage_model_map, stage_union, task_model

Path_ = tuple[str | int, ...]


@dataclass
class CheckResult:
    """What checking one file found: the validated spec (when valid) and every problem."""

    file: str
    spec: Any = None
    problems: list[Problem] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.spec is not None and not any(p.severity == "error" for p in self.problems)

    def summary(self) -> dict[str, Any]:
        if self.spec is None:
            return {}
        graph = self.spec.stage_graph()
        return {
            "task": self.spec.task,
            "stages": len(graph.stages),
            "transitions": len(graph.transitions),
            "action_size": self.spec.action_size,
            "proprio_size": self.spec.observation.proprio_size(),
            "midway_init_stages": [s.name for s in graph.stages if s.midway_init],
        }


class TaskFileError(ValueError):
    """Raised by `load_task` for an invalid file; `.problems` holds every problem found."""

    def __init__(self, result: CheckResult) -> None:
        self.problems = result.problems
        lines = "\n".join(str(p) for p in result.problems)
        super().__init__(f"{printable(result.file)}: invalid task file\n{lines}")


def load_task(path: str | Path, *, robot_check: bool = True) -> Any:
    """The validated TaskSpec of a file, or TaskFileError listing every problem."""
    result = check_file(path, robot_check=robot_check)
    if not result.ok:
        raise TaskFileError(result)
    return result.spec


def check_file(path: str | Path, *, robot_check: bool = True) -> CheckResult:
    """Check a task file; a path that does not exist may name a shipped task (`door_opening`)."""
    from locoman.paths import resolve_task

    path = resolve_task(path)
    name = str(path)
    try:
        with path.open("rb") as stream:
            # One byte over the limit is enough to refuse it (`/dev/zero` never ends).
            data = stream.read(MAX_FILE_BYTES + 1)
    except IsADirectoryError:
        return _fail(name, "is a directory, not a task file")
    except FileNotFoundError:
        return _fail(name, "no such file")
    except OSError as error:
        return _fail(name, f"cannot read: {error.strerror or error}")
    return check_bytes(data, name, robot_check=robot_check)


def _fail(name: str, message: str) -> CheckResult:
    return CheckResult(name, None, [Problem(name, Position(1, 1), message)])


def check_text(text: str, file: str = "<text>", *, robot_check: bool = True) -> CheckResult:
    return check_bytes(text.encode("utf-8"), file, robot_check=robot_check)


def check_bytes(data: bytes, file: str, *, robot_check: bool = True) -> CheckResult:
    raw, problems = load_yaml(data, file)
    if problems:
        return CheckResult(file, None, problems)
    checker = _Checker(file, raw, robot_check=robot_check)
    try:
        return checker.run()
    except RecursionError:
        return _fail(file, "the file is nested too deeply to check")


# --- positions ---------------------------------------------------------------------------------


def locate(raw: Any, path: Iterable[str | int], *, key: bool = False) -> Position:
    """The position of the node at `path` in the raw YAML (its key's position when `key`).

    Path elements absent from the data (a union tag, a defaulted field) are skipped, so an error
    inside a missing part points at the nearest enclosing node that exists.
    """
    node = raw
    position = getattr(raw, "position", Position(1, 1))
    path = list(path)
    for index, element in enumerate(path):
        last = index == len(path) - 1
        if isinstance(node, SourceMap) and element in node:
            position = node.key_positions[element] if (key and last) else node.value_positions[element]
            node = node[element]
        elif isinstance(node, SourceSeq) and isinstance(element, int) and 0 <= element < len(node):
            position = node.item_positions[element]
            node = node[element]
        elif isinstance(node, (SourceMap, SourceSeq)):
            continue
        else:
            break
    return position


def dotted(path: Iterable[str | int]) -> str:
    out = ""
    for element in path:
        if isinstance(element, int):
            out += f"[{element}]"
        else:
            out += ("." if out else "") + str(element)
    return out or "(top level)"


def did_you_mean(word: Any, choices: Iterable[str]) -> str:
    choices = [c for c in choices if isinstance(c, str)]
    if not isinstance(word, str):
        return ""
    close = difflib.get_close_matches(word, choices, n=1, cutoff=0.6)
    if not close:
        lowered = {c.lower(): c for c in choices}
        if word.lower() in lowered:
            close = [lowered[word.lower()]]
    return f"; did you mean {close[0]!r}?" if close else ""


# --- pydantic errors -> problems ---------------------------------------------------------------


def _model_fields_at(annotation: Any, loc: Path_) -> list[str] | None:
    """The field names (aliases) of the model reached by following `loc` from `annotation`."""
    current = annotation
    for element in loc:
        current = _unwrap(current, element)
        if current is None:
            return None
    current = _strip_optional(current)
    if isinstance(current, type) and issubclass(current, BaseModel):
        return [info.alias or name for name, info in current.model_fields.items()]
    return None


def _strip_optional(annotation: Any) -> Any:
    origin = get_origin(annotation)
    if origin in (Union, UnionType):  # `Reward | None` is a UnionType, `Optional[Reward]` a Union
        members = [a for a in get_args(annotation) if a is not type(None)]
        models = [m for m in members if isinstance(m, type) and issubclass(m, BaseModel)]
        if len(models) == 1:
            return models[0]
    if str(origin) == "typing.Annotated" or hasattr(annotation, "__metadata__"):
        return _strip_optional(get_args(annotation)[0])
    return annotation


def _unwrap(annotation: Any, element: str | int) -> Any:
    annotation = _strip_annotated(annotation)
    origin = get_origin(annotation)
    if origin in (Union, UnionType):
        members = [_strip_annotated(a) for a in get_args(annotation) if a is not type(None)]
        tagged = [
            m
            for m in members
            if isinstance(m, type)
            and issubclass(m, BaseModel)
            and "type" in m.model_fields
            and element in getattr(m.model_fields["type"].annotation, "__args__", ())
        ]
        if tagged:
            return tagged[0]  # a discriminated union's tag: the member it names
        if isinstance(element, str) and element.startswith("list["):
            # a smart union's member label (`list[Transition]`): the list member it names
            lists = [m for m in members if get_origin(m) is list]
            if lists:
                return lists[0]
        for member in members:
            found = _unwrap(member, element)
            if found is not None:
                return found
        return None
    if origin is dict:
        return get_args(annotation)[1]
    if origin is list:
        return get_args(annotation)[0] if isinstance(element, int) else None
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        for name, info in annotation.model_fields.items():
            if element in (name, info.alias):
                return info.annotation
    return None


def _strip_annotated(annotation: Any) -> Any:
    while hasattr(annotation, "__metadata__"):
        annotation = get_args(annotation)[0]
    return annotation


def _describe_input(value: Any) -> str:
    if isinstance(value, (SourceMap, dict)):
        return "a mapping"
    if isinstance(value, (SourceSeq, list)):
        return f"a list of {len(value)}"
    if isinstance(value, bool):
        return f"{str(value).lower()} (a boolean)"
    if isinstance(value, str):
        shown = value if len(value) <= 40 else value[:37] + "..."
        return f"{shown!r} (text)"
    if value is None:
        return "null"
    return repr(value)


def _data_path(raw: Any, loc: Path_) -> Path_:
    """Drop loc elements that are not in the data (union tags, shorthand parameter names)."""
    node = raw
    kept: list[str | int] = []
    for element in loc:
        in_mapping = isinstance(node, dict) and element in node
        in_list = isinstance(node, list) and isinstance(element, int) and 0 <= element < len(node)
        if in_mapping or in_list:
            node = node[element]
            kept.append(element)
    return tuple(kept)


def _tried_as_scalar(item: ErrorDetails, errors: list[ErrorDetails], raw: Any, prefix: Path_) -> bool:
    """Whether `item` is a union's scalar member rejecting a mapping that another member (a model)
    reports on in detail: `timeout: x` is read as `{seconds: x}`, which also fails as a number."""
    loc = tuple(item["loc"])
    if not loc or not item["type"].endswith("_type") or not isinstance(item.get("input"), (dict, list)):
        return False
    node = raw
    for element in _data_path(raw, prefix + loc[:-1]):
        node = node[element]
    if isinstance(node, dict) and loc[-1] in node:
        return False  # a key the user wrote, not a union member's name
    return any(
        len(other["loc"]) > len(loc)
        and tuple(other["loc"][: len(loc) - 1]) == loc[:-1]
        and other["loc"][len(loc) - 1] != loc[-1]
        for other in errors
    )


def pydantic_problems(
    file: str, raw: Any, error: ValidationError, prefix: Path_, annotation: Any, skip: Iterable[Path_] = ()
) -> list[Problem]:
    """Turn a ValidationError for the data at `prefix` into positioned, hinted problems
    (none for data under a `skip` prefix: already reported another way)."""
    problems: list[Problem] = []
    seen: set[tuple[Position, str]] = set()
    # Union members that each reject the same value, by (position, path, ", got ..."): one line.
    alternatives: dict[tuple[Position, str, str], tuple[int, list[str]]] = {}
    skip = list(skip)
    errors = error.errors(include_url=False)
    # A misspelt required key gives "unknown key" and "missing key": report only the first.
    misspelt: set[tuple] = set()
    for item in errors:
        if item["type"] == "extra_forbidden":
            loc = tuple(item["loc"])
            fields = _model_fields_at(annotation, loc[:-1]) or []
            for close in difflib.get_close_matches(str(loc[-1]), fields, n=1, cutoff=0.6):
                misspelt.add(loc[:-1] + (close,))
    for item in errors:
        loc = tuple(item["loc"])
        if any((prefix + loc)[: len(s)] == s for s in skip):
            continue
        if item["type"] == "missing" and loc in misspelt:
            continue
        if _tried_as_scalar(item, errors, raw, prefix):
            continue
        kind = item["type"]
        full = prefix + loc
        if loc and loc[-1] == "[key]":
            full = full[:-1]
        shown_path = dotted(_data_path(raw, full) if kind != "extra_forbidden" else full)
        ctx = item.get("ctx") or {}
        if kind == "extra_forbidden":
            fields = _model_fields_at(annotation, loc[:-1]) or []
            key = loc[-1]
            where = dotted(_data_path(raw, prefix + loc[:-1]))
            text = f"unknown key {key!r} in {where}" + did_you_mean(key, fields)
            if not did_you_mean(key, fields) and fields:
                text += f" (expected one of: {', '.join(fields)})"
            position = locate(raw, full, key=True)
        elif kind == "missing":
            text = f"{shown_path}: missing required key {loc[-1]!r}"
            position = locate(raw, full[:-1])
        elif kind == "union_tag_invalid":
            tag = ctx.get("tag")
            expected = ctx.get("expected_tags", "")
            choices = [t.strip(" '") for t in str(expected).split(",")]
            text = f"{shown_path}: unknown type {tag!r}" + did_you_mean(tag, choices)
            text += f" (registered: {', '.join(choices)})"
            position = locate(raw, full + ("type",))
        elif kind == "union_tag_not_found":
            registry = prop_types if full[:1] == ("scene",) else stage_types
            text = f"{shown_path}: missing 'type' (one of: {', '.join(registry.names())})"
            position = locate(raw, full)
        else:
            expected, detail, got_text, hint = _worded(item)
            text = f"{shown_path}: {detail}{got_text}{hint}"
            position = locate(raw, full)
            if expected is not None:
                # union members that each reject the value: one line, "should be A or B"
                earlier = alternatives.get((position, shown_path, got_text))
                if earlier is not None:
                    index, expectations = earlier
                    if expected not in expectations:
                        expectations.append(expected)
                        problems[index] = Problem(
                            file, position, f"{shown_path}: should be {' or '.join(expectations)}{got_text}{hint}"
                        )
                    continue
                alternatives[(position, shown_path, got_text)] = (len(problems), [expected])
        dedup = (position, text)
        if dedup in seen:
            continue
        seen.add(dedup)
        problems.append(Problem(file, position, text))
    return problems


#: What a type error's value should have been, in an author's words (pydantic: "Input should be
#: a valid integer, unable to parse string as an integer").
_EXPECTED = {
    "float_type": "a number",
    "float_parsing": "a number",
    "int_type": "a whole number",
    "int_parsing": "a whole number",
    "int_parsing_size": "a whole number",
    "int_from_float": "a whole number",
    "bool_type": "true or false",
    "bool_parsing": "true or false",
    "string_type": "text",
    "list_type": "a list (`- item` lines or `[a, b]`)",
    "tuple_type": "a list (`- item` lines or `[a, b]`)",
    "model_type": "a mapping (`key: value` lines or `{key: value}`)",
    "model_attributes_type": "a mapping (`key: value` lines or `{key: value}`)",
    "dict_type": "a mapping (`key: value` lines or `{key: value}`)",
}


def _literal_choices(ctx: dict[str, Any]) -> list[str]:
    """The allowed values of a literal or enum error (`'robot' or 'world'`), as text."""
    return re.findall(r"'([^']*)'", str(ctx.get("expected", "")))


def _expected(kind: str, ctx: dict[str, Any]) -> str | None:
    """What a value of the wrong kind should have been ("a whole number", "'robot' or 'world'"),
    or None for errors that are not about the kind of value (ranges, lengths, validators)."""
    if kind in _EXPECTED:
        return _EXPECTED[kind]
    if kind in ("literal_error", "enum"):
        choices = [repr(c) for c in _literal_choices(ctx)]
        return ", ".join(choices[:-1]) + f" or {choices[-1]}" if len(choices) > 1 else "".join(choices)
    pattern = str(ctx.get("pattern", ""))
    if kind == "string_pattern_mismatch" and re.fullmatch(r"\^\w+\$", pattern):
        return repr(pattern[1:-1])  # a one-word pattern (`^default$`): that word
    return None


def _plain_detail(kind: str, detail: str, ctx: dict[str, Any]) -> str:
    """pydantic's wording where it is a library's ("List should have at least 3 items after
    validation, not 2", "Input should be greater than or equal to 0"), in an author's words."""

    def count(n: object) -> str:
        entry = ("entry", "entries") if ctx.get("field_type") == "Dictionary" else ("value", "values")
        return f"{n} {entry[0] if n == 1 else entry[1]}"

    if kind == "too_short":
        return f"needs at least {count(ctx.get('min_length'))}, got {ctx.get('actual_length')}"
    if kind == "too_long":
        return f"takes at most {count(ctx.get('max_length'))}, got {ctx.get('actual_length')}"
    bounds = {"greater_than": ("gt", "greater than"), "greater_than_equal": ("ge", "at least")}
    bounds |= {"less_than": ("lt", "less than"), "less_than_equal": ("le", "at most")}
    if kind in bounds:
        key, words = bounds[kind]
        bound = ctx.get(key)
        return f"should be {words} {bound:g}" if isinstance(bound, float) else f"should be {words} {bound}"
    if kind == "string_pattern_mismatch" and ctx.get("pattern") == IDENTIFIER_PATTERN:
        return "must be a name: letters, digits and '_', not starting with a digit"
    if kind == "finite_number":
        return "must be a finite number (NaN and infinity are not allowed)"
    if kind.startswith("value_error") or kind == "assertion_error":
        return detail.removeprefix("Value error, ").removeprefix("Assertion failed, ")
    return detail


def _worded(item: ErrorDetails) -> tuple[str | None, str, str, str]:
    """One pydantic error in an author's words: (what the value should have been, if the error is
    about its kind; the detail; `, got ...`; a did-you-mean)."""
    kind, ctx, value = item["type"], item.get("ctx") or {}, item.get("input")
    expected = _expected(kind, ctx)
    detail = _plain_detail(kind, item["msg"], ctx) if expected is None else f"should be {expected}"
    got_text = ""
    about_value = kind not in ("value_error", "assertion_error", "too_short", "too_long")
    if "input" in item and about_value and (expected is not None or not isinstance(value, (SourceMap, dict))):
        got_text = f", got {_describe_input(value)}"
    hint = ""
    if kind in ("literal_error", "enum") and isinstance(value, str):
        hint = did_you_mean(value, _literal_choices(ctx))
    return expected, detail, got_text, hint


def plain_message(item: ErrorDetails) -> str:
    """One pydantic error as the checker words it, without its position: `should be a whole
    number, got 2.5` (for messages that report one error, such as `--config`)."""
    _, detail, got_text, hint = _worded(item)
    return f"{detail}{got_text}{hint}"


# --- the checker -------------------------------------------------------------------------------


class _Checker:
    def __init__(self, file: str, raw: Any, *, robot_check: bool) -> None:
        self.file = file
        self.raw = raw
        self.robot_check = robot_check
        self.problems: list[Problem] = []
        self.broken_bases: set[str] = set()
        #: stages that inherit from each template (directly or through other templates)
        self.template_users: dict[str, set[str]] = {}
        #: each template merged with its own bases
        self.resolved_templates: dict[str, SourceMap] = {}

    def error(self, path: Path_, message: str, *, key: bool = False) -> None:
        self.problems.append(Problem(self.file, locate(self.raw, path, key=key), message))

    def run(self) -> CheckResult:
        if not isinstance(self.raw, SourceMap):
            kind = "a list" if isinstance(self.raw, SourceSeq) else _describe_input(self.raw)
            self.error((), f"a task file is a mapping of keys (task, robot, stages, ...), not {kind}")
            return self._result(None)
        self._resolve_bases()
        model = task_model()
        spec = None
        try:
            spec = model.model_validate(self.raw)
        except ValidationError as error:
            self.problems += pydantic_problems(
                self.file, self.raw, error, (), model, skip=[("stages", n) for n in self.broken_bases]
            )
        except RecursionError:
            self.error((), "the file is nested too deeply to check")
            return self._result(None)
        self._check_templates()
        if spec is not None:
            self._check_semantics(spec, complete=True)
        else:
            partial = self._partial_spec(model)
            if partial is not None:
                self._check_semantics(partial, complete=False)
            self._check_graph_raw()
        return self._result(spec)

    def _partial_spec(self, model: type[BaseModel]) -> Any:
        """The parts of an invalid file that are valid on their own, so their references are
        still checked; None when a part the checks need (robot, action size) is itself invalid."""
        values: dict[str, Any] = {}
        items = {"stages": stage_union(), "scene": prop_union()}
        for key, info in model.model_fields.items():
            if key in items:
                valid = {}
                node = self.raw.get(key)
                if isinstance(node, SourceMap):
                    adapter = TypeAdapter(items[key])
                    for name, value in node.items():
                        with contextlib.suppress(ValidationError, RecursionError):  # invalid: left out
                            valid[name] = adapter.validate_python(value)
                values[key] = valid
                continue
            if key in self.raw:
                try:
                    values[key] = TypeAdapter(_annotated(info)).validate_python(self.raw[key])
                except (ValidationError, RecursionError):
                    if key in ("robot", "action_size"):
                        return None
                    continue
            elif info.is_required():
                continue
            else:
                default = info.get_default(call_default_factory=True)
                values[key] = (
                    TypeAdapter(_annotated(info)).validate_python(default) if info.validate_default else default
                )
        for key in ("success", "failure", "randomize", "observation"):
            values.setdefault(key, None)
        return model.model_construct(**values)

    def _result(self, spec: Any) -> CheckResult:
        self.problems = sorted(set(self.problems), key=lambda p: (p.position, p.message))
        if any(p.severity == "error" for p in self.problems):
            return CheckResult(self.file, None, self.problems)
        return CheckResult(self.file, spec, self.problems)

    # -- base: inheritance ----------------------------------------------------------------------

    def _resolve_bases(self) -> None:
        stages = self.raw.get("stages")
        templates = self.raw.get("templates")
        templates = templates if isinstance(templates, SourceMap) else SourceMap(Position(1, 1))
        if not isinstance(stages, SourceMap):
            return
        resolved: dict[str, SourceMap] = {}

        def resolve(kind: str, name: str, node: SourceMap, chain: tuple[str, ...]) -> SourceMap:
            base = node.get("base")
            if base is None:
                return node
            path = (kind, name, "base")
            if not isinstance(base, str):
                return node  # the model reports the type error
            if base in chain:
                cycle = " -> ".join(chain + (base,))
                self.error(path, f"'base' inheritance cycle: {cycle}")
                self.broken_bases.add(name if kind == "stages" else chain[0])
                return node
            if base in templates and isinstance(templates[base], SourceMap):
                self.template_users.setdefault(base, set()).add(chain[0])
                parent = resolve("templates", base, templates[base], chain + (base,))
            elif base in stages and isinstance(stages[base], SourceMap) and base != name:
                parent = resolved.get(base) or resolve("stages", base, stages[base], chain + (base,))
            else:
                choices = list(templates) + [s for s in stages if s != name]
                self.error(path, f"unknown base {base!r}: not a template or stage" + did_you_mean(base, choices))
                self.broken_bases.add(chain[0])
                return node
            return _merge(parent, node)

        for name in list(stages):
            node = stages[name]
            if isinstance(node, SourceMap) and "base" in node:
                resolved[name] = resolve("stages", name, node, (name,))
        for name, node in resolved.items():
            stages[name] = node
        for name, node in templates.items():
            if isinstance(node, SourceMap):
                self.resolved_templates[name] = resolve("templates", name, node, (name,))

    def _check_templates(self) -> None:
        """Type-check what each template says, also where every stage using it overrides it: a
        stage type's field with a wrong value is wrong in the template, whoever uses it."""
        templates = self.raw.get("templates")
        stages = self.raw.get("stages")
        if not isinstance(templates, SourceMap) or not isinstance(stages, SourceMap):
            return
        models = stage_model_map()
        taken = {p.position for p in self.problems}
        for name, resolved in self.resolved_templates.items():
            own = templates[name]
            kind = resolved.get("type")
            kinds = (
                {kind}
                if isinstance(kind, str)
                else {
                    stages[user].get("type")
                    for user in self.template_users.get(name, ())
                    if isinstance(stages.get(user), SourceMap) and isinstance(stages[user].get("type"), str)
                }  # only strings: a type that is a list or a map is its own problem, reported elsewhere
            )
            for stage_type in sorted(k for k in kinds if k in models):
                model = models[stage_type]
                data = dict(resolved)
                data["type"] = stage_type
                try:
                    model.model_validate(data)
                except ValidationError as error:
                    prefix: Path_ = ("templates", name)
                    fields = {info.alias or f for f, info in model.model_fields.items()}
                    skip = [prefix + (k,) for k in fields | set(data) if k not in own or k == "type"]
                    for problem in pydantic_problems(self.file, self.raw, error, prefix, model, skip=skip):
                        if problem.position not in taken:
                            taken.add(problem.position)
                            self.problems.append(problem)

    # -- cross-references -----------------------------------------------------------------------

    def _check_semantics(self, spec: Any, *, complete: bool) -> None:
        """Cross-reference checks; on a partial spec (complete=False) only those its parts allow."""
        self.spec = spec
        self.complete = complete
        self.robot = self._robot_description(spec)
        self._check_scene_names(spec)
        for name, stage in spec.stages.items():
            path = ("stages", name)
            self._check_refs(stage, path, stage.type)
            if stage.done is not None:
                self._check_condition(stage.done, path + ("done",), "stage")
            if isinstance(stage.next, list):
                for index, transition in enumerate(stage.next):
                    if transition.when is not None:
                        self._check_condition(transition.when, path + ("next", index, "when"), "stage")
                if stage.next[-1].when is not None:
                    self.error(
                        path + ("next", len(stage.next) - 1),
                        f"stage {name!r}: when no 'when' holds there is no way out; end the "
                        "transition list with an entry without 'when' (the otherwise branch)",
                    )
            self._check_action(name, stage, path)
        for section in ("success", "failure"):
            if getattr(spec, section) is not None:
                self._check_condition(getattr(spec, section), (section,), "task")
        if spec.observation is not None:
            self._check_observation(spec)
        self._check_training(spec)
        if complete:
            self._check_randomize(spec)
            self._check_graph(spec)

    def _robot_description(self, spec: Any) -> Any:
        if not self.robot_check:
            return None
        from locoman.paths import find_robot_dir, robot_search_path

        try:
            from locoman.robot.description import RobotDescriptionError, load_robot_description
        except ImportError:  # the robot layer is not installed: names are not checked
            return None
        name = spec.robot.name
        if find_robot_dir(name) is None:
            known = sorted(
                {
                    p.name
                    for root in robot_search_path()
                    if root.is_dir()
                    for p in root.iterdir()
                    if (p / "robot.yaml").is_file()
                }
            )
            self.error(
                ("robot", "name"),
                f"unknown robot {name!r}"
                + did_you_mean(name, known)
                + (f" (available: {', '.join(known)})" if known else ""),
            )
            return None
        try:
            return load_robot_description(name)
        except RobotDescriptionError as error:
            self.error(("robot", "name"), f"robot {name!r} has an invalid description: {error}")
            return None

    def _check_scene_names(self, spec: Any) -> None:
        for name, prop in spec.scene.items():
            if name in ("robot", "world", "floor"):
                self.error(("scene", name), f"prop name {name!r} is reserved", key=True)
            self._check_refs(prop, ("scene", name))
            chain = [name]
            below = getattr(prop, "rests_on", None)
            while isinstance(below, str) and below in spec.scene:
                if below in chain:
                    self.error(("scene", name, "rests_on"), "'rests_on' cycle: " + " -> ".join([*chain, below]))
                    break
                chain.append(below)
                below = getattr(spec.scene[below], "rests_on", None)

    def _check_refs(self, model: BaseModel, path: Path_, label: str | None = None) -> None:
        """Check every field typed as a reference (`Reference`, narrowed by `Accepts`) in a model,
        recursively; `label` names the model in messages (`door_angle needs a door`)."""
        for name, info in type(model).model_fields.items():
            if name in ("done", "next"):
                continue  # conditions are walked by _check_condition, which knows their scope
            value = getattr(model, name)
            key = info.alias or name
            field_path = path + (key,)
            ref = reference_of(info.annotation, info.metadata)
            if ref is not None:
                reference, accepts, many = ref
                if value is None:
                    continue
                items = list(enumerate(value)) if many else [(None, value)]
                for index, item in items:
                    where = field_path if index is None else field_path + (index,)
                    self._check_ref(reference.kind, item, where, accepts, label or key)
            elif isinstance(value, BaseModel):
                self._check_refs(value, field_path, key if label is None or path[-1:] == ("reward",) else label)
            elif isinstance(value, list):
                for index, item in enumerate(value):
                    if isinstance(item, BaseModel):
                        self._check_refs(item, field_path + (index,), label)

    def _check_ref(self, kind: str, value: Any, path: Path_, accepts: Accepts | None, label: str) -> None:
        if kind == "prop":
            self._check_prop_ref(value, path, accepts, label)
        elif kind == "stage":
            if value not in self.spec.stages:
                self.error(path, f"unknown stage {value!r}" + did_you_mean(value, self.spec.stages))
        elif kind == "frame":
            if self.robot is None:
                return
            if value not in self.robot.frame_names:
                self.error(
                    path,
                    f"robot {self.robot.name!r} has no frame {value!r}" + did_you_mean(value, self.robot.frame_names),
                )
                return
            if accepts is None:
                return
            kinds = self._frame_kinds()
            if kinds.get(value) not in accepts.kinds:
                actual = kinds.get(value)
                fitting = [f for f, k in kinds.items() if k in accepts.kinds]
                self.error(
                    path,
                    f"frame {value!r} is {'a ' + actual if actual else 'not a hand or a foot'}; "
                    f"{label} needs {accepts.phrase()} ({', '.join(fitting)})",
                )
        elif kind == "camera":
            camera = getattr(self.robot, "camera", None)
            cameras = [camera.name] if camera is not None else []
            if self.robot is not None and cameras and value not in cameras:
                self.error(path, f"robot {self.robot.name!r} has no camera {value!r}" + did_you_mean(value, cameras))
        elif kind == "joint-keys" and isinstance(value, dict):
            if self.robot is None:
                return
            for joint in value:
                if joint not in self.robot.joint_names:
                    self.error(
                        path + (joint,),
                        f"robot {self.robot.name!r} has no joint {joint!r}"
                        + did_you_mean(joint, self.robot.joint_names),
                        key=True,
                    )

    def _frame_kinds(self) -> dict[str, str]:
        """{frame: 'hand' or 'foot'} for the robot's hands, palms and feet (`FRAME_KINDS`)."""
        kinds: dict[str, str] = {}
        for kind, lists in FRAME_KINDS.items():
            for attribute in lists:
                sides = getattr(self.robot, attribute)
                kinds[sides.left] = kinds[sides.right] = kind
        return kinds

    def _check_prop_ref(self, value: str, path: Path_, accepts: Accepts | None = None, label: str = "") -> None:
        prop_name, _, part = value.partition(".")
        scene = self.spec.scene
        raw_scene = self.raw.get("scene")
        if prop_name not in scene and isinstance(raw_scene, SourceMap) and prop_name in raw_scene:
            return  # the prop itself is invalid, and reported as such
        if prop_name not in scene:
            hint = did_you_mean(prop_name, scene)
            listed = f" (scene props: {', '.join(scene)})" if scene else " (the scene has no props)"
            self.error(path, f"unknown prop {prop_name!r}" + hint + ("" if hint else listed))
            return
        prop = scene[prop_name]
        if accepts is not None and prop.type not in accepts.kinds:
            fitting = [n for n, p in scene.items() if p.type in accepts.kinds]
            self.error(
                path,
                f"prop {prop_name!r} is a {prop.type}; {label} needs {accepts.phrase()}"
                + (f" (scene: {', '.join(fitting)})" if fitting else " (the scene has none)"),
            )
            return
        if part:
            parts = type(prop).parts
            if part not in parts:
                self.error(
                    path,
                    f"{prop.type} {prop_name!r} has no part {part!r}"
                    + did_you_mean(part, parts)
                    + (f" (parts: {', '.join(parts)})" if parts else ""),
                )
            elif accepts is not None and not accepts.parts:
                self.error(path, f"{label} needs a whole {prop.type}, not its part {value!r}: write {prop_name!r}")

    def _check_condition(self, condition: Any, path: Path_, scope: str) -> None:
        self._walk_condition(condition, path, scope)

    def _walk_condition(self, condition: Any, path: Path_, scope: str) -> None:
        (field_name,) = condition.model_fields_set
        key = type(condition).model_fields[field_name].alias or field_name
        value = getattr(condition, field_name)
        if key in ("all", "any"):
            for index, child in enumerate(value):
                self._walk_condition(child, path + (key, index), scope)
            return
        if key == "not":
            self._walk_condition(value, path + ("not",), scope)
            return
        predicate = predicates.get(key)
        if scope not in predicate.scopes:
            where = "a stage's 'done' or transitions" if scope == "stage" else "'success' or 'failure'"
            allowed = [n for n, p in predicates.items() if scope in p.scopes]
            self.error(
                path + (key,),
                f"predicate {key!r} cannot be used in {where} "
                f"(it needs the {'stage' if 'stage' in predicate.scopes else 'whole episode'}); "
                f"allowed there: {', '.join(allowed)}",
                key=True,
            )
        self._check_refs(value, path + (key,), key)

    def _check_action(self, name: str, stage: Any, path: Path_) -> None:
        components = target_components(stage)
        size = self.spec.action_size
        for key, term in stage.action.items():
            term_path = path + ("action", key)
            if key not in components:
                fields, _, _ = key.partition(".")
                if fields in stage.targets and getattr(stage, fields) is None:
                    self.error(
                        term_path,
                        f"stage {name!r}: target {fields!r} has no default value, so "
                        "the action cannot move it; give it a value",
                        key=True,
                    )
                    continue
                choices = list(components)
                self.error(
                    term_path,
                    f"stage {name!r} ({stage.type}) has no target component {key!r}"
                    + did_you_mean(key, choices)
                    + f" (targets: {', '.join(choices) or 'none'})",
                    key=True,
                )
                continue
            width = components[key]
            dims = term.dim_list()
            if len(dims) != width:
                self.error(
                    term_path + ("dims",),
                    f"{key!r} has {width} component(s) but 'dims' lists {len(dims)} action index(es)",
                )
            if isinstance(term.scale, list) and len(term.scale) not in (1, width):
                self.error(
                    term_path + ("scale",),
                    f"'scale' lists {len(term.scale)} values for {width} component(s) of {key!r}",
                )
            for index, dim in enumerate(dims):
                if dim >= size:
                    where = term_path + ("dims",) + ((index,) if isinstance(term.dims, list) else ())
                    self.error(
                        where,
                        f"action index {dim} is outside the action vector (action_size: {size}, indices 0..{size - 1})"
                        if size
                        else f"action index {dim} is outside the action vector (action_size is 0: "
                        "set 'action_size' at the top level)",
                    )

    def _check_training(self, spec: Any) -> None:
        from locoman.spec.sampling import focus_problems

        for where, case in spec.training.focus.active():
            for key, message in focus_problems(spec, case.randomize):
                self.error(("training", "focus", *where, "randomize", key), message, key=True)
        sigma = spec.training.sigma
        if isinstance(sigma, list) and len(sigma) != spec.action_size:
            self.error(
                ("training", "sigma"),
                f"'sigma' lists {len(sigma)} values for an action of {spec.action_size} (action_size); "
                "give one std per action index, or one number for all",
            )
        self._check_stage_names(
            spec,
            "aux_stages",
            list(enumerate(spec.training.aux_stages)),
            "the policy reads the stage from its one-hot",
        )
        self._check_stage_names(
            spec,
            "residual_alpha_stages",
            [(name, name) for name in spec.training.residual_alpha_stages],
            "the learner reads each frame's stage from its one-hot",
            key=True,
        )
        if spec.training.network.estimator == "separate" and spec.observation.depth is None:
            self.error(
                ("training", "network", "estimator"),
                "network.estimator 'separate' is a depth encoder of its own: the task's observation has no depth",
            )

    def _check_stage_names(
        self, spec: Any, setting: str, entries: list[tuple[int | str, str]], reads: str, *, key: bool = False
    ) -> None:
        """Each (place in `training.<setting>`, stage name) of a setting that names stages: a stage of
        the task; and the stage one-hot the setting needs (`reads`: why)."""
        for where, name in entries:
            if name not in spec.stages:
                self.error(
                    ("training", setting, where),
                    f"{setting}: no stage {name!r}"
                    + did_you_mean(name, spec.stages)
                    + f" (stages: {', '.join(spec.stages)})",
                    key=key,
                )
        if entries and not spec.observation.stage_onehot:
            self.error(("training", setting), f"{setting} needs observation.stage_onehot: true ({reads})")

    def _check_observation(self, spec: Any) -> None:
        for index, term in enumerate(spec.observation.proprio):
            if term not in proprio_terms:
                self.error(
                    ("observation", "proprio", index),
                    f"unknown proprioceptive term {term!r}"
                    + did_you_mean(term, proprio_terms.names())
                    + f" (registered: {', '.join(proprio_terms.names())})",
                )
        depth = spec.observation.depth
        if depth is not None:
            self._check_refs(depth, ("observation", "depth"))

    def _check_randomize(self, spec: Any) -> None:
        data = spec.model_dump(by_alias=True)
        given = spec.model_dump(by_alias=True, exclude_unset=True)
        for key, distribution in spec.randomize.items():
            path = ("randomize", key)
            target, problem = _resolve_parameter(data, key)
            if problem:
                self.error(path, f"randomize {key!r}: {problem}", key=True)
                continue
            width = len(target) if isinstance(target, list) else 1
            if (isinstance(target, list) and not all(_is_number(v) for v in target)) or (
                not isinstance(target, list) and not _is_number(target)
            ):
                self.error(path, f"randomize {key!r}: the parameter is not a number or a vector of numbers", key=True)
                continue
            bounds = distribution.bounds
            ok = True
            for index, bound in enumerate(bounds):
                if isinstance(bound, list) and len(bound) != width:
                    self.error(
                        path + (("uniform" if distribution.uniform else "offset"), index),
                        f"randomize {key!r}: bound has {len(bound)} values, the parameter {width}",
                    )
                    ok = False
            if not ok:
                continue
            low = _broadcast(bounds[0], width)
            high = _broadcast(bounds[1], width)
            if any(lo > hi for lo, hi in zip(low, high)):
                self.error(path, f"randomize {key!r}: low bound above high bound", key=True)
                continue
            base = target if isinstance(target, list) else [target]
            for label, extreme in (("low", low), ("high", high)):
                value = [b + e for b, e in zip(base, extreme)] if distribution.offset is not None else extreme
                message = self._revalidate(given, key, value if isinstance(target, list) else value[0])
                if message:
                    self.error(path, f"randomize {key!r}: its {label} end gives an invalid task: {message}", key=True)
                    break

    def _revalidate(self, data: dict[str, Any], key: str, value: Any) -> str | None:
        import copy

        trial = copy.deepcopy(data)
        node = trial
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
        try:
            task_model().model_validate(trial)
        except ValidationError as error:
            first = error.errors(include_url=False)[0]
            return f"{dotted(_data_path(trial, tuple(first['loc'])))}: {plain_message(first)}"
        return None

    # -- the graph --------------------------------------------------------------------------------

    def _check_graph(self, spec: Any) -> None:
        names = list(spec.stages)
        initial = spec.initial_stage()
        if spec.initial is not None and spec.initial not in spec.stages:
            self.error(("initial",), f"unknown initial stage {spec.initial!r}" + did_you_mean(spec.initial, names))
            return
        for name, stage in spec.stages.items():
            if not stage.midway_init:
                continue
            where = ("stages", name, "midway_init")
            if not type(stage).midway_ok:
                self.error(
                    where,
                    f"stage type {stage.type!r} does not start from a stable state, so it "
                    "cannot be a mid-way init stage",
                    key=True,
                )
        broken = False
        for name, stage in spec.stages.items():
            if stage.terminal and stage.next is not None:
                self.error(
                    ("stages", name, "next"),
                    f"stage {name!r} is terminal, so 'next' is never taken; remove one of them",
                    key=True,
                )
            for index, (target, _) in enumerate(spec.transitions(name)):
                if target not in spec.stages:
                    broken = True
                    at: Path_ = ("stages", name, "next") + ((index, "to") if isinstance(stage.next, list) else ())
                    self.error(
                        at, f"stage {name!r}: next stage {target!r} does not exist" + did_you_mean(target, names)
                    )
        graph = spec.stage_graph()
        if not graph.terminal_stages:
            # one error, not one per stage that cannot reach a terminal stage
            ends = [n for n in graph.dead_ends() if n in spec.stages]
            hint = f"; {', '.join(map(repr, ends))} {'has' if len(ends) == 1 else 'have'} no way out: mark it terminal?"
            self.error(
                ("stages",),
                "no stage is terminal ('terminal: true'): the FSM never ends" + (hint if ends else ""),
                key=True,
            )
            broken = True
        if broken:
            return  # reachability is unknown past a transition to a stage that does not exist
        for name in graph.dead_ends():
            self.error(
                ("stages", name),
                f"stage {name!r} has no way out and is not terminal: add 'next' or 'terminal: true'",
                key=True,
            )
        if not any(t in graph.reachable() for t in graph.terminal_stages):
            self.error(
                ("stages", initial), f"no terminal stage can be reached from the initial stage {initial!r}", key=True
            )
        for name in graph.unreachable():
            self.error(
                ("stages", name), f"stage {name!r} can never be reached from the initial stage {initial!r}", key=True
            )
        dead_ends = set(graph.dead_ends())
        for name in graph.stranded():
            if name not in dead_ends and spec.stages[name].terminal is False:
                self.error(
                    ("stages", name),
                    f"stage {name!r}: no terminal stage can be reached from it (it only leads into a loop)",
                    key=True,
                )

    def _check_graph_raw(self) -> None:
        """When the models fail, still report transitions to stages that do not exist."""
        stages = self.raw.get("stages")
        if not isinstance(stages, SourceMap):
            return
        names = [n for n in stages if isinstance(n, str)]
        for name in names:
            node = stages[name]
            if not isinstance(node, SourceMap):
                continue
            target = node.get("next")
            targets: list[tuple[Path_, Any]] = []
            if isinstance(target, str):
                targets.append((("stages", name, "next"), target))
            elif isinstance(target, SourceSeq):
                for index, entry in enumerate(target):
                    if isinstance(entry, SourceMap) and isinstance(entry.get("to"), str):
                        targets.append((("stages", name, "next", index, "to"), entry["to"]))
            for path, value in targets:
                if value not in stages:
                    self.error(
                        path, f"stage {name!r}: next stage {value!r} does not exist" + did_you_mean(value, names)
                    )


def _annotated(info: FieldInfo) -> Any:
    return Annotated[info.annotation, *info.metadata] if info.metadata else info.annotation


def _merge(base: SourceMap, override: SourceMap) -> SourceMap:
    """Deep-merge two raw mappings (override wins), keeping every value's source position."""
    merged = base.copy_with()
    merged.position = override.position
    for key, value in override.items():
        if key == "base":
            continue
        if isinstance(value, SourceMap) and isinstance(merged.get(key), SourceMap):
            merged[key] = _merge(merged[key], value)
        else:
            merged[key] = value
        merged.key_positions[key] = override.key_positions[key]
        merged.value_positions[key] = override.value_positions[key]
    merged.pop("base", None)
    return merged


def target_components(stage: Any) -> dict[str, int]:
    """Addressable target components of a stage and their sizes: `position` (3), `position.z` (1)."""
    components: dict[str, int] = {}
    for name in stage.targets:
        value = getattr(stage, name)
        if value is None:
            continue
        if isinstance(value, list):
            components[name] = len(value)
            if len(value) == 3:
                for axis in VECTOR_COMPONENTS:
                    components[f"{name}.{axis}"] = 1
        elif isinstance(value, dict):
            components[name] = len(value)
            for key in value:
                components[f"{name}.{key}"] = 1
        else:
            components[name] = 1
    return components


def _resolve_parameter(data: dict[str, Any], key: str) -> tuple[Any, str]:
    node: Any = data
    walked: list[str] = []
    for part in key.split("."):
        if not isinstance(node, dict):
            return None, f"{'.'.join(walked)} has no parameters"
        if part not in node:
            hint = did_you_mean(part, node)
            return None, f"no parameter {part!r} in {'.'.join(walked) or 'the task'}" + hint
        node = node[part]
        walked.append(part)
    if walked and walked[0] not in ("scene", "robot"):
        return None, "only 'scene.*' and 'robot.*' parameters can be randomised"
    return node, ""


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _broadcast(bound: Any, width: int) -> list[float]:
    return list(bound) if isinstance(bound, list) else [bound] * width
