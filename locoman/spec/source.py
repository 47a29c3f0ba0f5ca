"""Safe YAML loading that remembers where every node came from.

PyYAML's `SafeLoader` is safe but forgiving in ways a task author pays for: duplicate keys are
silently dropped and errors carry no position once data is built. Here the YAML is composed into
nodes and built by hand, so that:
- every mapping (`SourceMap`) and sequence (`SourceSeq`) knows the line/column of its keys and values;
- duplicate keys, non-standard tags (`!!python/...`, never constructed), merge keys, recursive
  aliases and alias bombs are reported as `Problem`s, never exceptions;
- bytes that are not UTF-8, an empty document or several documents are reported too.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import yaml

#: Upper bounds that keep a hostile file from using unbounded time or memory.
MAX_FILE_BYTES = 4 * 1024 * 1024
MAX_NODES = 200_000
MAX_DEPTH = 200

_STANDARD_SCALAR_TAGS = {
    "tag:yaml.org,2002:str",
    "tag:yaml.org,2002:int",
    "tag:yaml.org,2002:float",
    "tag:yaml.org,2002:bool",
    "tag:yaml.org,2002:null",
    "tag:yaml.org,2002:timestamp",
}
_MAP_TAG = "tag:yaml.org,2002:map"
_SEQ_TAG = "tag:yaml.org,2002:seq"
_MERGE_TAG = "tag:yaml.org,2002:merge"


@dataclass(frozen=True, order=True)
class Position:
    line: int  # 1-based
    column: int  # 1-based

    def __str__(self) -> str:
        return f"{self.line}:{self.column}"


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a task file, at a position."""

    file: str
    position: Position
    message: str
    severity: str = "error"

    def __str__(self) -> str:
        return f"{self.file}:{self.position}: {self.severity}: {self.message}"

    def to_dict(self) -> dict[str, Any]:
        return {
            "file": self.file,
            "line": self.position.line,
            "column": self.position.column,
            "severity": self.severity,
            "message": self.message,
        }


class SourceMap(dict):
    """A YAML mapping that remembers the position of itself, its keys and its values."""

    def __init__(self, position: Position) -> None:
        super().__init__()
        self.position = position
        self.key_positions: dict[Any, Position] = {}
        self.value_positions: dict[Any, Position] = {}

    def copy_with(self) -> SourceMap:
        clone = SourceMap(self.position)
        clone.update(self)
        clone.key_positions = dict(self.key_positions)
        clone.value_positions = dict(self.value_positions)
        return clone


class SourceSeq(list):
    """A YAML sequence that remembers the position of itself and its items."""

    def __init__(self, position: Position) -> None:
        super().__init__()
        self.position = position
        self.item_positions: list[Position] = []


class YamlProblem(Exception):
    """Raised inside the builder; turned into a Problem by `load_yaml`."""

    def __init__(self, position: Position, message: str) -> None:
        super().__init__(message)
        self.position = position
        self.message = message


def _position(mark: Any) -> Position:
    return Position(mark.line + 1, mark.column + 1)


class _Builder:
    def __init__(self) -> None:
        self.nodes = 0
        self._constructor = yaml.constructor.SafeConstructor()
        self._in_progress: set[int] = set()

    def build(self, node: yaml.Node, depth: int = 0) -> Any:
        position = _position(node.start_mark)
        self.nodes += 1
        if self.nodes > MAX_NODES:
            raise YamlProblem(position, f"the document expands to more than {MAX_NODES} nodes "
                              "(an alias bomb?); task files are far smaller")
        if depth > MAX_DEPTH:
            raise YamlProblem(position, f"nesting deeper than {MAX_DEPTH} levels")
        if id(node) in self._in_progress:
            raise YamlProblem(position, "recursive alias: a node contains itself")
        if isinstance(node, yaml.ScalarNode):
            return self._scalar(node, position)
        self._in_progress.add(id(node))
        try:
            if isinstance(node, yaml.SequenceNode):
                if node.tag != _SEQ_TAG:
                    raise YamlProblem(position, f"tag {node.tag!r} is not allowed in a task file")
                seq = SourceSeq(position)
                for item in node.value:
                    seq.append(self.build(item, depth + 1))
                    seq.item_positions.append(_position(item.start_mark))
                return seq
            if node.tag != _MAP_TAG:
                raise YamlProblem(position, f"tag {node.tag!r} is not allowed in a task file")
            mapping = SourceMap(position)
            for key_node, value_node in node.value:
                key_position = _position(key_node.start_mark)
                if key_node.tag == _MERGE_TAG:
                    raise YamlProblem(key_position, "YAML merge keys ('<<') are not supported; "
                                      "use 'base:' to inherit a stage definition")
                if not isinstance(key_node, yaml.ScalarNode):
                    raise YamlProblem(key_position, "mapping keys must be plain scalars")
                self._scalar(key_node, key_position)  # checks the tag
                # Keys are names: `on:` or `yes:` stay text (YAML 1.1 would read booleans).
                key = key_node.value
                if key in mapping:
                    first = mapping.key_positions[key]
                    raise YamlProblem(key_position, f"duplicate key {key!r} (first defined at line "
                                      f"{first.line}); YAML keeps only one, so this is an error")
                mapping[key] = self.build(value_node, depth + 1)
                mapping.key_positions[key] = key_position
                mapping.value_positions[key] = _position(value_node.start_mark)
            return mapping
        finally:
            self._in_progress.discard(id(node))

    def _scalar(self, node: yaml.ScalarNode, position: Position) -> Any:
        if node.tag not in _STANDARD_SCALAR_TAGS:
            raise YamlProblem(position, f"tag {node.tag!r} is not allowed in a task file "
                              "(task files hold data only; they never construct objects)")
        if node.tag == "tag:yaml.org,2002:timestamp":
            return node.value  # dates stay text: no task field is a date
        try:
            return self._constructor.yaml_constructors[node.tag](self._constructor, node)
        except (ValueError, yaml.YAMLError) as error:
            raise YamlProblem(position, f"cannot read scalar {node.value!r}: {error}") from None


def load_yaml(data: bytes, file: str) -> tuple[Any, list[Problem]]:
    """Parse one YAML document into SourceMap/SourceSeq/scalars, or report why not."""
    start = Position(1, 1)
    if len(data) > MAX_FILE_BYTES:
        return None, [Problem(file, start, f"file is {len(data)} bytes; task files are limited "
                              f"to {MAX_FILE_BYTES} bytes")]
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as error:
        line = data[: error.start].count(b"\n") + 1
        column = error.start - (data.rfind(b"\n", 0, error.start) + 1) + 1
        return None, [Problem(file, Position(line, column),
                              f"not UTF-8 text: byte 0x{data[error.start]:02x} cannot be decoded")]
    if text.startswith("\ufeff"):
        text = text[1:]
    try:
        documents = list(yaml.compose_all(text, Loader=yaml.SafeLoader))
    except yaml.MarkedYAMLError as error:
        mark = error.problem_mark or error.context_mark
        position = _position(mark) if mark is not None else start
        reason = " ".join(part for part in (error.context, error.problem) if part)
        return None, [Problem(file, position, f"YAML syntax error: {reason or error}")]
    except yaml.YAMLError as error:
        return None, [Problem(file, start, f"YAML error: {error}")]
    except RecursionError:
        return None, [Problem(file, start, "YAML nested too deeply to read")]
    documents = [d for d in documents if d is not None]
    if not documents:
        return None, [Problem(file, start, "the file is empty; a task file is a mapping with at "
                              "least 'task', 'robot' and 'stages'")]
    if len(documents) > 1:
        return None, [Problem(file, _position(documents[1].start_mark),
                              "more than one YAML document ('---'); a task file holds one")]
    try:
        return _Builder().build(documents[0]), []
    except YamlProblem as problem:
        return None, [Problem(file, problem.position, problem.message)]
    except RecursionError:
        return None, [Problem(file, start, "YAML nested too deeply to read")]
