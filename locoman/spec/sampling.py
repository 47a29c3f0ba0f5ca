"""Per-episode randomisation: a copy of a task with its `randomize:` ranges sampled.

Pure Python (no numpy needed): `rng` is anything with `uniform(low, high)` — `random.Random` or
`numpy.random.Generator` — so the same seed gives the same episode.
"""

from __future__ import annotations

import difflib
from typing import Any, Protocol


class UniformSource(Protocol):
    def uniform(self, low: float, high: float) -> float: ...


def sample_parameters(spec: Any, rng: UniformSource) -> dict[str, Any]:
    """The sampled value of every randomised parameter, by its dotted path (file order)."""
    full = spec.model_dump(by_alias=True)
    values: dict[str, Any] = {}
    for key, distribution in spec.randomize.items():
        current = _get(full, key)
        vector = isinstance(current, list)
        width = len(current) if vector else 1
        low = _broadcast(distribution.bounds[0], width)
        high = _broadcast(distribution.bounds[1], width)
        if distribution.shared:
            u = rng.uniform(0.0, 1.0)
            draw = [lo + u * (hi - lo) for lo, hi in zip(low, high)]
        else:
            draw = [float(rng.uniform(lo, hi)) for lo, hi in zip(low, high)]
        if distribution.offset is not None:
            base = current if vector else [current]
            draw = [b + d for b, d in zip(base, draw)]
        values[key] = draw if vector else draw[0]
    return values


def sample_focused(spec: Any, ranges: dict[str, Any], rng: UniformSource) -> dict[str, Any]:
    """`sample_parameters` with the parameters in `ranges` (dotted path -> Distribution, see
    `focus_problems`) drawn from those ranges instead; the draws come in the same order, so the other
    parameters are those of `sample_parameters` with the same `rng` state."""
    if not ranges:
        return sample_parameters(spec, rng)
    return sample_parameters(spec.model_copy(update={"randomize": {**spec.randomize, **ranges}}), rng)


def focus_problems(spec: Any, ranges: dict[str, Any]) -> list[tuple[str, str]]:
    """(parameter, message) for each focus range that is not a sub-range of the task's own
    randomisation of that parameter: an unknown or unrandomised path, another kind (offset/uniform),
    another number of components, or bounds outside the task's."""
    full = spec.model_dump(by_alias=True)
    randomize = spec.randomize or {}  # a partial task (checked while incomplete) may have none
    problems: list[tuple[str, str]] = []
    for key, focus in ranges.items():
        task = randomize.get(key)
        if task is None:
            listed = ", ".join(randomize) or "none"
            close = difflib.get_close_matches(key, list(randomize), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            problems.append((key, f"{key!r} is not randomised by the task (randomize: lists {listed}){hint}"))
            continue
        if (focus.offset is None) != (task.offset is None):
            kind, other = ("offset", "uniform") if task.offset is not None else ("uniform", "offset")
            problems.append(
                (key, f"{key!r}: the task draws it as {kind!r}; give the focus range as {kind!r}, not {other!r}")
            )
            continue
        try:
            current = _get(full, key)
        except (KeyError, IndexError, TypeError):
            continue  # the task's own randomize entry names no parameter: the checker reports it there
        width = len(current) if isinstance(current, list) else 1
        bounds = []
        for bound in focus.bounds:
            if isinstance(bound, list) and len(bound) != width:
                problems.append((key, f"{key!r} has {width} component(s) but a focus bound lists {len(bound)}"))
                break
            bounds.append(_broadcast(bound, width))
        else:
            low, high = bounds
            task_low, task_high = (_broadcast(bound, width) for bound in task.bounds)
            for index in range(width):
                where = f"{key!r}" + (f" component {index}" if width > 1 else "")
                if low[index] > high[index]:
                    problems.append((key, f"{where}: focus range [{low[index]:g}, {high[index]:g}] is empty"))
                elif low[index] < task_low[index] - 1e-12 or high[index] > task_high[index] + 1e-12:
                    problems.append(
                        (
                            key,
                            f"{where}: focus range [{low[index]:g}, {high[index]:g}] is not inside the task's "
                            f"[{task_low[index]:g}, {task_high[index]:g}] (a focus only changes how often a case "
                            "is trained on)",
                        )
                    )
    return problems


def with_parameters(spec: Any, values: dict[str, Any]) -> Any:
    """A validated copy of `spec` with parameters replaced (dotted paths), randomisation kept."""
    data = spec.model_dump(by_alias=True, exclude_unset=True)
    for key, value in values.items():
        node = data
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return type(spec).model_validate(data)


def sample_task(spec: Any, rng: UniformSource) -> Any:
    """A copy of the task with every `randomize:` range sampled once."""
    if not spec.randomize:
        return spec
    return with_parameters(spec, sample_parameters(spec, rng))


def _get(data: dict[str, Any], key: str) -> Any:
    node: Any = data
    for part in key.split("."):
        node = node[part]
    return node


def _broadcast(bound: Any, width: int) -> list[float]:
    return [float(b) for b in bound] if isinstance(bound, list) else [float(bound)] * width
