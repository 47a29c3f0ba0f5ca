"""locoman: humanoid loco-manipulation tasks as declarative YAML finite-state machines.

The package is layered, imports flow one way (spec <- fsm <- robot/sim/wbc <- env <- rl <- cli);
`locoman.spec` and `locoman.fsm` import nothing heavy (no torch, mujoco or placo).
"""

__version__ = "0.1.0"


def usable_cores() -> int:
    """The CPU cores this process may run on (its affinity where the OS has one), at least 1."""
    import os

    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


def make_env(task, **overrides):
    """The Gymnasium environment of a task file or TaskSpec (`locoman.env.make_env`; loads lazily)."""
    from locoman.env import make_env as _make_env

    return _make_env(task, **overrides)
