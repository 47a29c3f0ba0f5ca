"""Safe YAML loading that remembers where every node came from.

PyYAML's `SafeLoader` is safe but forgiving in ways a task author pays for: duplicate keys are
silently dropped and errors carry no position once data is built. Here the YAML is composed into
nodes and built by hand, so that:
- every mapping (`SourceMap`) and sequence (`SourceSeq`) knows the line/column of its keys and values;
- duplicate keys, non-standard tags (`!!python/...`, never constructed), merge keys, recursive
  aliases and alias bombs are reported as `Problem`s, never exceptions;
- bytes that are not UTF-8, an empty document or several documents are reported too;
- numbers are read as YAML 1.2 reads them (`2e-2` is a number), and the YAML 1.1 readings that
  silently change a value (`1:30` is 90, `010` is 8) are errors with a hint;
- size, node and depth limits hold while the file is read and composed, not after, so a hostile
  file is refused before it costs time or memory.
Every problem's text is one printable line: characters that could drive a terminal (`\x1b[2J`)
are shown as escapes.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import yaml
from yaml.composer import Composer
from yaml.events import AliasEvent
from yaml.parser import Parser
from yaml.reader import Reader
from yaml.resolver import BaseResolver, Resolver
from yaml.scanner import Scanner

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
_INT_TAG = "tag:yaml.org,2002:int"
_FLOAT_TAG = "tag:yaml.org,2002:float"
#: Not a YAML tag: the resolver's mark for a plain scalar that YAML 1.1 and 1.2 read differently.
_AMBIGUOUS_TAG = "tag:locoman,2024:ambiguous-number"
_MAP_TAG = "tag:yaml.org,2002:map"
_SEQ_TAG = "tag:yaml.org,2002:seq"
_MERGE_TAG = "tag:yaml.org,2002:merge"


def printable(text: str) -> str:
    """`text` with every non-printable character (control characters, ESC, NUL, newlines, bidi
    overrides) written as its Python escape (`\\x1b`), so echoing it cannot drive a terminal."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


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

    def __post_init__(self) -> None:
        # The file name and the message echo the user's text: escape it once, here.
        object.__setattr__(self, "file", printable(self.file))
        object.__setattr__(self, "message", printable(self.message))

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
    """Raised while composing or building; turned into a Problem by `load_yaml`."""

    def __init__(self, position: Position, message: str) -> None:
        super().__init__(message)
        self.position = position
        self.message = message


def _position(mark: Any) -> Position:
    return Position(mark.line + 1, mark.column + 1)


# --- numbers: YAML 1.2 --------------------------------------------------------------------------
# PyYAML implements YAML 1.1, where `1:30` is 90 (base 60), `010` is 8 (octal) and `2e-2` is text
# (an exponent needs a dot and a sign). Task files use YAML 1.2's core schema for numbers; `_`
# digit separators (`1_000_000`) stay accepted as YAML 1.1 read them. The YAML 1.1 readings that
# would silently change a value are errors with a hint.

_INT = r"[-+]?(?:0|[1-9][0-9_]*)|0o[0-7]+|0x[0-9a-fA-F]+"
_FLOAT = r"""[-+]?(?:[0-9][0-9_]*\.[0-9_]*|\.[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)?
    |[-+]?[0-9][0-9_]*[eE][-+]?[0-9]+
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN)"""
_AMBIGUOUS = r"""[-+]?0[0-9_]+
    |[-+]?[1-9][0-9_]*(?::[0-5]?[0-9])+
    |[-+]?[0-9][0-9_]*(?::[0-5]?[0-9])+\.[0-9_]*"""
_INT_RE, _FLOAT_RE, _AMBIGUOUS_RE = (re.compile(f"^(?:{pattern})$", re.X) for pattern in (_INT, _FLOAT, _AMBIGUOUS))


class _Resolver(BaseResolver):
    """YAML 1.2 numbers; YAML 1.1's booleans, nulls, timestamps and merge keys as PyYAML reads them."""


for _first, _entries in Resolver.yaml_implicit_resolvers.items():
    for _tag, _regexp in _entries:
        if _tag not in (_INT_TAG, _FLOAT_TAG, "tag:yaml.org,2002:value", "tag:yaml.org,2002:yaml"):
            _Resolver.add_implicit_resolver(_tag, _regexp, [_first])
_Resolver.add_implicit_resolver(_AMBIGUOUS_TAG, _AMBIGUOUS_RE, list("-+0123456789"))
_Resolver.add_implicit_resolver(_INT_TAG, _INT_RE, list("-+0123456789"))
_Resolver.add_implicit_resolver(_FLOAT_TAG, _FLOAT_RE, list("-+0123456789."))


def _ambiguity(text: str) -> str:
    """Why a YAML 1.1 number is refused, with what to write instead."""
    digits = text.replace("_", "")
    sign = "-" if digits.startswith("-") else ""
    body = digits.lstrip("+-")
    if ":" in body:
        value: float = 0
        for part in body.split(":"):
            value = value * 60 + (float(part) if "." in part else int(part))
        return (
            f"{text!r} is a YAML 1.1 base-60 number (read as {sign}{value}); write "
            f"{sign}{value} for the number, or '{text}' (quoted) for text"
        )
    decimal = f"{sign}{int(body)}"
    if set(body) <= set("01234567"):
        octal = f"{sign}{int(body, 8)}"
        return (
            f"{text!r} has a leading zero: YAML 1.1 reads it as octal {octal}, YAML 1.2 as "
            f"{decimal}; write {decimal} (or {sign}0o{body.lstrip('0') or '0'} for octal), "
            f"or '{text}' (quoted) for text"
        )
    return f"{text!r} has a leading zero; write {decimal}, or '{text}' (quoted) for text"


def _number(text: str, tag: str) -> int | float:
    """The value of a YAML 1.2 number (`tag` is int or float); ValueError when it is not one."""
    if _AMBIGUOUS_RE.match(text):
        raise ValueError(_ambiguity(text))
    digits = text.replace("_", "")
    if _INT_RE.match(text):
        base = {"0o": 8, "0x": 16}.get(digits[:2], 10)
        try:
            value = int(digits[2:] if base != 10 else digits, base)
        except ValueError:  # Python's limit on the digits of an int
            raise ValueError(f"an integer of {len(digits)} digits is too long to read") from None
        return value if tag == _INT_TAG else float(value)
    if tag == _FLOAT_TAG and _FLOAT_RE.match(text):
        return float(digits.lower().replace(".inf", "inf").replace(".nan", "nan"))
    if tag == _INT_TAG:
        raise ValueError(f"{text!r} is not an integer (YAML 1.2: 12, -3, 0x1f, 0o17)")
    raise ValueError(f"{text!r} is not a number (YAML 1.2: 12, 0.5, 2e-2, .inf)")


# --- composing with limits -----------------------------------------------------------------------


class _Loader(Reader, Scanner, Parser, Composer, _Resolver):
    """PyYAML's reading, parsing and composing with the task-file resolver. It counts nodes and
    depth as they are composed, so a huge or deep file stops at the limit, not after it is read."""

    def __init__(self, text: str) -> None:
        Reader.__init__(self, text)
        Scanner.__init__(self)
        Parser.__init__(self)
        Composer.__init__(self)
        _Resolver.__init__(self)
        self.nodes = 0
        self.depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(AliasEvent):
            return super().compose_node(parent, index)  # no new node; the builder counts expansions
        position = _position(self.peek_event().start_mark)
        self.nodes += 1
        if self.nodes > MAX_NODES:
            raise YamlProblem(
                position,
                f"the file has more than {MAX_NODES} YAML nodes (values, "
                "lists and mappings); task files are far smaller",
            )
        if self.depth > MAX_DEPTH:
            raise YamlProblem(position, f"nesting deeper than {MAX_DEPTH} levels")
        self.depth += 1
        try:
            return super().compose_node(parent, index)
        finally:
            self.depth -= 1


class _Builder:
    def __init__(self) -> None:
        self.nodes = 0
        self._constructor = yaml.constructor.SafeConstructor()
        self._in_progress: set[int] = set()

    def build(self, node: yaml.Node, depth: int = 0) -> Any:
        position = _position(node.start_mark)
        self.nodes += 1
        if self.nodes > MAX_NODES:
            # The composer allows MAX_NODES nodes, so only aliases (`*name`) get here.
            raise YamlProblem(
                position,
                f"aliases (*name) expand the document to more than {MAX_NODES} "
                "nodes (an alias bomb?); task files are far smaller",
            )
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
                    raise YamlProblem(
                        key_position,
                        "YAML merge keys ('<<') are not supported; use 'base:' to inherit a stage definition",
                    )
                if not isinstance(key_node, yaml.ScalarNode):
                    raise YamlProblem(key_position, "mapping keys must be plain scalars")
                self._check_tag(key_node, key_position)
                # Keys are names: `on:`, `yes:` or `010:` stay text (YAML 1.1 would read a
                # boolean or a number).
                key = key_node.value
                if key in mapping:
                    first = mapping.key_positions[key]
                    raise YamlProblem(
                        key_position,
                        f"duplicate key {key!r} (first defined at line "
                        f"{first.line}); YAML keeps only one, so this is an error",
                    )
                mapping[key] = self.build(value_node, depth + 1)
                mapping.key_positions[key] = key_position
                mapping.value_positions[key] = _position(value_node.start_mark)
            return mapping
        finally:
            self._in_progress.discard(id(node))

    def _check_tag(self, node: yaml.ScalarNode, position: Position) -> None:
        if node.tag not in _STANDARD_SCALAR_TAGS and node.tag != _AMBIGUOUS_TAG:
            raise YamlProblem(
                position,
                f"tag {node.tag!r} is not allowed in a task file "
                "(task files hold data only; they never construct objects)",
            )

    def _scalar(self, node: yaml.ScalarNode, position: Position) -> Any:
        self._check_tag(node, position)
        if node.tag == "tag:yaml.org,2002:timestamp":
            return node.value  # dates stay text: no task field is a date
        if node.tag in (_INT_TAG, _FLOAT_TAG, _AMBIGUOUS_TAG):
            try:
                return _number(node.value, _FLOAT_TAG if node.tag == _FLOAT_TAG else _INT_TAG)
            except ValueError as error:
                raise YamlProblem(position, str(error)) from None
        try:
            return self._constructor.yaml_constructors[node.tag](self._constructor, node)
        except (ValueError, yaml.YAMLError) as error:
            raise YamlProblem(position, f"cannot read scalar {node.value!r}: {error}") from None


#: PyYAML's token names, in words.
_TOKENS = {
    "<block end>": "the end of the indented block",
    "<block mapping start>": "a key indented differently",
    "<block sequence start>": "a list indented differently",
    "<block entry>": "a list item ('- ')",
    "<stream end>": "the end of the file",
    "<document start>": "'---'",
    "<document end>": "'...'",
    "<scalar>": "a value",
    "'?'": "a key",
    "<flow mapping start>": "'{'",
    "<flow mapping end>": "'}'",
    "<flow sequence start>": "'['",
    "<flow sequence end>": "']'",
    "<alias>": "an alias",
    "<anchor>": "an anchor",
    "<tag>": "a tag",
}


def yaml_reason(error: yaml.MarkedYAMLError) -> str:
    """PyYAML's reason for a syntax error, in an author's words (no `<block end>` tokens)."""
    context, problem = error.context or "", error.problem or ""
    opened = f" (opened at line {error.context_mark.line + 1})" if error.context_mark is not None else ""
    if problem == "mapping values are not allowed here":
        return "a ':' where no key can start: the indentation is off, or a value holding ': ' needs quotes"
    if "found character '\\t'" in problem:
        return "a tab cannot indent YAML: indent with spaces"
    if "flow mapping" in context and "<stream end>" in problem:
        return f"a '{{' is never closed with '}}'{opened}"
    if "flow sequence" in context and "<stream end>" in problem:
        return f"a '[' is never closed with ']'{opened}"
    if "quoted scalar" in context and "end of stream" in problem:
        return f"a quoted text is never closed{opened}"
    flow = re.fullmatch(r"expected ',' or '([}\]])', but got (.+)", problem)
    if flow and "flow" in context:
        close = flow.group(1)
        what = _TOKENS.get(flow.group(2).strip("'"), _TOKENS.get(flow.group(2), flow.group(2)))
        opening = "{" if close == "}" else "["
        return (
            f"found {what} inside a '{opening}'{opened} that is not closed: separate its entries "
            f"with ',' and close it with '{close}'"
        )
    if "simple key" in context and "could not find expected ':'" in problem:
        return "a key without ':' (write `key: value`; a list item starts with '- ')"
    if problem.endswith("that cannot start any token"):
        character = re.search(r"found character (.+) that", problem)
        shown = character.group(1) if character else "this character"
        return f"{shown} cannot start a value: put the value in quotes"
    if ("anchor" in context or "alias" in context) and "expected alphabetic or numeric character" in problem:
        return "'&' (an anchor) or '*' (an alias) needs a name right after it: quote a value starting with them"
    alias = re.fullmatch(r"found undefined alias '(.+)'", problem)
    if alias:
        return f"the alias '*{alias.group(1)}' names no anchor ('&{alias.group(1)}') above it"
    escape = re.search(r"found unknown escape character (.+)$", problem)
    if escape:
        return (
            f"unknown escape \\{escape.group(1).strip(chr(39))} in double-quoted text: "
            "double the backslash, or use single quotes"
        )
    found = re.search(r"but found (.+)$", problem)
    if "block" in context and problem.startswith("expected <block end>") and found:
        token = found.group(1)
        what = _TOKENS.get(token.strip("'"), _TOKENS.get(token, token))
        return (
            f"found {what} where the indented block above ends: the indentation is off "
            "(keys of one mapping, and items of one list, line up)"
        )
    reason = " ".join(part for part in (context, problem) if part) or str(error)
    reason = re.sub(r"^while (parsing|scanning) ", "in ", reason)
    for token, words in _TOKENS.items():
        reason = reason.replace(f"'{token}'", words).replace(token, words)
    return reason


def _text_position(text: str, index: int) -> Position:
    line_start = text.rfind("\n", 0, index) + 1
    return Position(text.count("\n", 0, index) + 1, index - line_start + 1)


def load_yaml(data: bytes, file: str) -> tuple[Any, list[Problem]]:
    """Parse one YAML document into SourceMap/SourceSeq/scalars, or report why not."""
    start = Position(1, 1)
    if len(data) > MAX_FILE_BYTES:
        return None, [
            Problem(file, start, f"the file is larger than {MAX_FILE_BYTES} bytes, the limit for a task file")
        ]
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as error:
        line = data[: error.start].count(b"\n") + 1
        column = error.start - (data.rfind(b"\n", 0, error.start) + 1) + 1
        return None, [
            Problem(file, Position(line, column), f"not UTF-8 text: byte 0x{data[error.start]:02x} cannot be decoded")
        ]
    if text.startswith("\ufeff"):
        text = text[1:]
    document: yaml.Node | None = None
    try:
        loader = _Loader(text)
        try:
            document = loader.get_node() if loader.check_node() else None
            if document is not None and loader.check_node():
                return None, [
                    Problem(
                        file,
                        _position(loader.peek_event().start_mark),
                        "more than one YAML document ('---'); a task file holds one",
                    )
                ]
        finally:
            loader.dispose()
    except YamlProblem as problem:
        return None, [Problem(file, problem.position, problem.message)]
    except yaml.reader.ReaderError as error:  # raised before parsing: no mark, a character index
        code = error.character if isinstance(error.character, int) else ord(error.character)
        return None, [
            Problem(
                file,
                _text_position(text, error.position),
                f"character {chr(code)!r} (U+{code:04X}) is not allowed in a YAML file",
            )
        ]
    except yaml.MarkedYAMLError as error:
        mark = error.problem_mark or error.context_mark
        if "simple key" in (error.context or "") and error.context_mark is not None:
            mark = error.context_mark  # the key missing its ':', not the line after it
        position = _position(mark) if mark is not None else start
        return None, [Problem(file, position, f"YAML syntax error: {yaml_reason(error)}")]
    except yaml.YAMLError as error:
        return None, [Problem(file, start, f"YAML error: {error}")]
    except RecursionError:
        return None, [Problem(file, start, "YAML nested too deeply to read")]
    if document is None:
        return None, [
            Problem(
                file, start, "the file is empty; a task file is a mapping with at least 'task', 'robot' and 'stages'"
            )
        ]
    try:
        return _Builder().build(document), []
    except YamlProblem as problem:
        return None, [Problem(file, problem.position, problem.message)]
    except RecursionError:
        return None, [Problem(file, start, "YAML nested too deeply to read")]


def read_value(text: str) -> Any:
    """One YAML value written outside a file (a `--config key=value` value), read as task files
    read values: `3e-4` is a number, `1:30` a YamlProblem. Text that is not YAML stays text."""
    try:
        loader = _Loader(text)
        try:
            node = loader.get_single_node()
        finally:
            loader.dispose()
    except yaml.YAMLError:
        return text
    return None if node is None else _Builder().build(node)
