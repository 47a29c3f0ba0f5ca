"""The task as a Gymnasium environment (one step per FSM stage) and the FSM executor beneath it.

Importing this package registers `locoman/DoorOpening-v0`, `locoman/LoadCarrying-v0` and
`locoman/Task-v0` (`gymnasium.make("locoman/Task-v0", task=PATH)`). Heavy modules load lazily.
"""

from __future__ import annotations

from typing import Any


def make_env(task: Any, **overrides: Any):
    """The Gymnasium environment of a task file or a validated TaskSpec (see `TaskEnv`)."""
    from locoman.env.gym_env import make_env as _make_env

    return _make_env(task, **overrides)


def _register() -> None:
    import gymnasium

    from locoman.paths import shipped_dir

    entry = "locoman.env.gym_env:TaskEnv"
    tasks = shipped_dir("tasks")
    ids = {
        "locoman/DoorOpening-v0": {"task": str(tasks / "door_opening.yaml")},
        "locoman/LoadCarrying-v0": {"task": str(tasks / "load_carrying.yaml")},
        "locoman/Task-v0": {},
    }
    for env_id, kwargs in ids.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry, kwargs=kwargs, disable_env_checker=True)


_register()
