"""Per-episode randomisation: a copy of a task with its `randomize:` ranges sampled.

Pure Python (no numpy needed): `rng` is anything with `uniform(low, high)` — `random.Random` or
`numpy.random.Generator` — so the same seed gives the same episode.
"""

from __future__ import annotations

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
