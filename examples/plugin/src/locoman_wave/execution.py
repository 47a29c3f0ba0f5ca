"""The execution half: the controller program of `wave` and the function of `hand_above`.

Each is bound to the name the language half registered; locoman refuses a binding for a name the
language does not know, and refuses to run a task whose stage types or predicates have none.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

import numpy as np

from locoman.env.signals import Signals, measure, predicate
from locoman.wbc.controller import Side
from locoman.wbc.stages import StageContext, StageProgram, stage_program
from locoman_wave.language import HandAbove, Wave


@stage_program("wave")
def wave(stage: Wave, ctx: StageContext) -> StageProgram:
    """Raise the hand to (reach, side, height) in the stage's frame, then sweep it sideways."""
    ctl = ctx.controller
    robot = ctl.description
    side: Side = "left" if stage.effector in (robot.hands.left, robot.palms.left) else "right"
    outward = 1.0 if side == "left" else -1.0
    lateral = outward * 0.22

    def at(dy: float) -> np.ndarray:
        return ctx.to_world([stage.reach, lateral + outward * dy, stage.height])

    ctl.set_hand_target(side, at(0.0), stage.duration, orientation=False)
    schedule: list[tuple[float, Callable[[], None]]] = []  # later phases, at their times
    quarter = stage.period / 4
    t = stage.duration
    for _ in range(stage.waves):  # out, back through the middle to the inside, back to the middle
        for dy, seconds in ((stage.amplitude, quarter), (-stage.amplitude, 2 * quarter), (0.0, quarter)):
            schedule.append((t, partial(ctl.set_hand_target, side, at(dy), seconds, orientation=False)))
            t += seconds
    return StageProgram(t, tracked=[(stage.effector, at(0.0))], schedule=schedule)


@predicate("hand_above")
def hand_above(params: HandAbove, signals: Signals) -> bool:
    return float(signals.frame_pose(params.effector)[2, 3]) >= params.height


@measure("hand_above")  # optional: what a failed condition and `locoman run --trace` show
def hand_height(params: HandAbove, signals: Signals) -> str:
    return f"{params.effector} {float(signals.frame_pose(params.effector)[2, 3]):.2f} m high"
