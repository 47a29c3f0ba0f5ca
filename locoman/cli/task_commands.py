"""Commands on task files: validate, schema, graph, new (no torch, mujoco or placo)."""

COMMANDS: list = []
