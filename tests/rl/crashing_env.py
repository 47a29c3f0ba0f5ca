"""A Pendulum whose process dies once (os._exit) at its 150th step: for the actor-restart test.

Imported by gymnasium in each actor process through the id `crashing_env:CrashOncePendulum-v0`.
The marker file in $LOCOMAN_TEST_CRASH_DIR makes it crash only once over all actors.
"""

import os
from pathlib import Path

import gymnasium


class CrashOnce(gymnasium.Wrapper):
    def __init__(self, env):
        super().__init__(env)
        self.steps = 0

    def step(self, action):
        self.steps += 1
        marker = Path(os.environ["LOCOMAN_TEST_CRASH_DIR"]) / "crashed"
        if self.steps == 150 and not marker.exists():
            marker.write_text(str(os.getpid()))
            os._exit(3)  # like a segfault in a simulator: no exception, no goodbye
        return self.env.step(action)


gymnasium.register("CrashOncePendulum-v0", entry_point=lambda **kw: CrashOnce(gymnasium.make("Pendulum-v1", **kw)))
