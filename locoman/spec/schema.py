"""The JSON Schema of task files, generated from the models and the registries (never by hand)."""

from __future__ import annotations

import copy
from typing import Any

from locoman.spec.conditions import predicates
from locoman.spec.task import task_model

SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"


def bare_predicate_names() -> list[str]:
    """Predicates whose parameters all have defaults, so they may be written bare (`fallen`)."""
    return [name for name, p in predicates.items() if not any(f.is_required() for f in p.params.model_fields.values())]


def task_json_schema() -> dict[str, Any]:
    """JSON Schema (2020-12) of a task file over the registries as they are now."""
    schema = copy.deepcopy(task_model().model_json_schema(by_alias=True))
    schema["$schema"] = SCHEMA_DIALECT
    schema["title"] = "locoman task file"
    definitions = schema.get("$defs", {})
    condition = definitions.get("Condition")
    if condition is not None:
        # A condition is one key (all/any/not/predicate), or a bare predicate name.
        condition["minProperties"] = 1
        condition["maxProperties"] = 1
        definitions["Condition"] = {
            "anyOf": [{"type": "string", "enum": bare_predicate_names()}, condition],
            "description": condition.get("description", ""),
        }
        for name, predicate in predicates.items():
            field = condition["properties"].get(name)
            if field is not None and not any(f.is_required() for f in predicate.params.model_fields.values()):
                # `fallen:` / `fallen: true` / `fallen: {}` all mean the default parameters
                field.setdefault("anyOf", [])
                field["anyOf"].append({"const": True})
    stages = schema["properties"]["stages"]
    for key in ("patternProperties", "additionalProperties"):
        node = stages.get(key)
        if isinstance(node, dict):
            targets = node.items() if key == "patternProperties" else [(None, node)]
            for pattern, stage_schema in list(targets):
                # A stage with `base:` is completed by its base before validation, so on its own
                # it may lack `type` and required targets.
                derived = {
                    "anyOf": [
                        {"type": "object", "required": ["base"], "properties": {"base": {"type": "string"}}},
                        stage_schema,
                    ]
                }
                if pattern is None:
                    stages[key] = derived
                else:
                    node[pattern] = derived
    return schema
