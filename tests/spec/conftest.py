from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from locoman.paths import PROJECT_ROOT
from locoman.spec.check import check_text

TASKS = PROJECT_ROOT / "tasks"
SHIPPED = sorted(TASKS.glob("*.yaml")) + sorted((TASKS / "examples").glob("*.yaml"))

MINIMAL = """\
task: mini
scene:
  box: {type: box}
  door: {type: door}
action_size: 3
stages:
  reach:
    type: reach
    effector: right_hand
    position: [0.3, -0.2, 1.0]
    action: {position: {dims: [0, 1, 2], scale: 0.05}}
  walk:
    type: walk
    dx: 0.2
    terminal: true
success: {lifted: {prop: box}}
"""


def problems_of(text: str) -> list[tuple[int, int, str]]:
    result = check_text(textwrap.dedent(text), "t.yaml")
    return [(p.position.line, p.position.column, p.message) for p in result.problems]


@pytest.fixture
def check():
    return problems_of


@pytest.fixture
def minimal() -> str:
    return MINIMAL


def line_of(text: str, needle: str) -> int:
    """1-based line of the first line containing `needle`."""
    for number, line in enumerate(textwrap.dedent(text).splitlines(), start=1):
        if needle in line:
            return number
    raise AssertionError(f"{needle!r} not in text")


@pytest.fixture
def line():
    return line_of


@pytest.fixture
def shipped() -> list[Path]:
    return SHIPPED
