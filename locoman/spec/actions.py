"""The policy's action applied to a stage's targets: `w = w0 + δw(a)` (paper Fig. 2)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol, SupportsFloat

from locoman.spec.base import VECTOR_COMPONENTS

if TYPE_CHECKING:
    from locoman.spec.task import ActionTerm


class Action(Protocol):
    """A policy's action vector: a list of floats or a 1-D array (no numpy needed here)."""

    def __len__(self) -> int: ...
    def __getitem__(self, index: int, /) -> SupportsFloat: ...


def target_change(term: ActionTerm, action: Action, size: int) -> list[float]:
    """δw of one action term: `clip(scale * a[dims], clip)` per component."""
    dims = term.dim_list()
    scales = term.scale_list(size)
    if len(scales) == 1:
        scales = scales * size
    change = []
    for dim, scale in zip(dims, scales):
        a = float(action[dim]) if dim < len(action) else 0.0
        a = max(-1.0, min(1.0, a))  # the action space is Box(-1, 1)
        delta = scale * a
        if term.clip is not None:
            delta = max(term.clip[0], min(term.clip[1], delta))
        change.append(delta)
    return change


def adjust_targets(stage: Any, action: Action | None) -> Any:
    """A copy of `stage` with its targets moved by the action (the stage itself when no action)."""
    if action is None or not stage.action:
        return stage
    updates: dict[str, Any] = {}
    for key, term in stage.action.items():
        field, _, component = key.partition(".")
        value = updates.get(field, getattr(stage, field))
        if isinstance(value, list):
            value = list(value)
            if component:
                index = VECTOR_COMPONENTS.index(component)
                value[index] += target_change(term, action, 1)[0]
            else:
                value = [v + d for v, d in zip(value, target_change(term, action, len(value)))]
        elif isinstance(value, dict):
            value = dict(value)
            keys = [component] if component else list(value)
            for name, delta in zip(keys, target_change(term, action, len(keys))):
                value[name] += delta
        else:
            value = value + target_change(term, action, 1)[0]
        updates[field] = value
    return stage.model_copy(update=updates)
