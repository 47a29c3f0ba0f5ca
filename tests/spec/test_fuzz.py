"""Property: whatever a task file holds, checking it gives problems, never a traceback."""

from __future__ import annotations

import copy

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from locoman.spec.check import CheckResult, check_bytes
from tests.spec.conftest import SHIPPED

SOURCES = {path.name: path.read_bytes() for path in SHIPPED}
DATA = {name: yaml.safe_load(text) for name, text in SOURCES.items()}

junk = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**6), 10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.lists(st.integers(-3, 3), max_size=4),
    st.dictionaries(st.text(max_size=6), st.integers(), max_size=3),
)


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _paths(value, prefix + (key,))
    elif isinstance(node, list):
        for index, value in enumerate(node):
            yield from _paths(value, prefix + (index,))


def _mutate(data, path, operation, value, text):
    if not path:
        return value
    parent = data
    for element in path[:-1]:
        parent = parent[element]
    last = path[-1]
    if operation == "replace":
        parent[last] = value
    elif operation == "delete":
        del parent[last]
    elif operation == "rename" and isinstance(parent, dict):
        parent[f"{last}{text}" if text else f"_{last}"] = parent.pop(last)
    return data


def assert_no_crash(data: bytes) -> None:
    result = check_bytes(data, "fuzz.yaml")
    assert isinstance(result, CheckResult)
    assert result.ok or result.problems
    for problem in result.problems:
        assert problem.position.line >= 1 and problem.message


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    name=st.sampled_from(sorted(DATA)),
    seed=st.integers(0, 10**9),
    operation=st.sampled_from(["replace", "delete", "rename"]),
    value=junk,
    text=st.text(max_size=3),
)
def test_structural_mutations_never_crash(name, seed, operation, value, text):
    data = copy.deepcopy(DATA[name])
    paths = list(_paths(data))
    path = paths[seed % len(paths)]
    mutated = _mutate(data, path, operation, value, text)
    assert_no_crash(yaml.safe_dump(mutated, allow_unicode=True).encode())


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    name=st.sampled_from(sorted(SOURCES)),
    position=st.integers(0, 10**9),
    insert=st.binary(max_size=8),
    delete=st.integers(0, 8),
)
def test_byte_mutations_never_crash(name, position, insert, delete):
    source = SOURCES[name]
    at = position % len(source)
    assert_no_crash(source[:at] + insert + source[at + delete :])
