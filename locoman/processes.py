"""Child processes that are born ignoring Ctrl-C.

A terminal's Ctrl-C reaches the whole process group. The main process handles it (the learner
checkpoints, `locoman run` prints what it has); a child must not. Setting SIG_IGN in the child's own
code is too late: a `spawn`ed child spends its first seconds importing torch and MuJoCo, and an
interrupt then prints a KeyboardInterrupt traceback. A child started while SIGINT is ignored is born
ignoring it (Python installs its KeyboardInterrupt handler only where SIGINT has its default action).
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def children_ignore_interrupts() -> Iterator[None]:
    """SIGINT ignored while the block starts child processes, then the caller's handler again.

    Outside the main thread (where signal handlers cannot be set) it changes nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
