"""Registries: the extension points of the task language.

Stage task types, predicates (completion, success and failure conditions), reward terms,
proprioceptive observation terms and scene props are each registered by name with a pydantic
parameter model. The JSON Schema, the checker and the error messages all come from these models,
so a newly registered entry appears everywhere with no extra work. Execution layers (wbc, sim,
env) bind their implementations to the same names; the task language never imports them.
Other installed packages add entries through entry points (`locoman.plugins`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

T = TypeVar("T")


class RegistryError(ValueError):
    """A name registered twice, or looked up and absent."""


@dataclass
class Registry(Generic[T]):
    """Named entries of one kind, kept in registration order."""

    kind: str
    _entries: dict[str, T] = field(default_factory=dict)
    version: int = 0

    def add(self, name: str, entry: T) -> T:
        if name in self._entries:
            raise RegistryError(f"{self.kind} {name!r} is already registered")
        self._entries[name] = entry
        self.version += 1
        _bump()
        return entry

    def remove(self, name: str) -> None:
        del self._entries[name]
        self.version += 1
        _bump()

    def get(self, name: str) -> T:
        try:
            return self._entries[name]
        except KeyError:
            raise RegistryError(f"unknown {self.kind} {name!r}") from None

    def names(self) -> list[str]:
        return list(self._entries)

    def items(self) -> Iterator[tuple[str, T]]:
        return iter(list(self._entries.items()))

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __len__(self) -> int:
        return len(self._entries)


_generation = [0]


def _bump() -> None:
    _generation[0] += 1


def generation() -> int:
    """Changes whenever any registry changes: models built from registries are cached on it."""
    return _generation[0]


def cached_on_registries(build: Callable[[], Any]) -> Callable[[], Any]:
    """Cache `build()` until a registry changes (so user registrations rebuild the models)."""
    cache: dict[int, Any] = {}

    def wrapper() -> Any:
        from locoman.plugins import load

        load("language")  # installed plugins register their names before the first model is built
        key = generation()
        if key not in cache:
            cache.clear()
            cache[key] = build()
        return cache[key]

    wrapper.__name__ = build.__name__
    wrapper.__doc__ = build.__doc__
    return wrapper


def implementation_binder(registry: Registry[Any], table: dict[str, Any]) -> Callable[[str], Callable[[T], T]]:
    """A decorator factory for execution layers: `@bind(name)` stores a function in `table` under
    a name the language registry knows (an unknown name is a programming error, said at import)."""

    def bind(name: str) -> Callable[[T], T]:
        def decorate(function: T) -> T:
            if name not in registry:
                raise RegistryError(f"no {registry.kind} {name!r} is registered in the task language")
            table[name] = function
            return function

        return decorate

    return bind


def add_by_type_literal(registry: Registry[Any], model: Any) -> Any:
    """Register a discriminated-union member under the value of its `type: Literal[...]` field."""
    (name,) = model.model_fields["type"].annotation.__args__
    registry.add(name, model)
    return model
