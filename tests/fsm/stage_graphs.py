"""Stage graphs for the rendering tests, built directly (no task file needed)."""

from __future__ import annotations

import itertools
import random

from locoman.fsm.graph import StageGraph, StageNode, Transition


def linear3() -> StageGraph:
    return StageGraph(
        task="lift_box",
        initial="reach",
        stages=[
            StageNode(
                "reach",
                "reach",
                action_dims=(0, 1, 2),
                summary="hands to box sides",
                done="converged < 0.01 m or timeout 2 s",
            ),
            StageNode("grasp", "grasp", action_dims=(3,), done="contact force > 20 N"),
            StageNode("lift", "lift", terminal=True, action_dims=(4, 5), midway_init=True, summary="box up 0.2 m"),
        ],
        transitions=[Transition("reach", "grasp", "converged"), Transition("grasp", "lift")],
    )


def branching() -> StageGraph:
    """A fork with a skip ahead, a retry back edge, a self loop and two terminal stages."""
    return StageGraph(
        task="branching",
        initial="approach",
        stages=[
            StageNode("approach", "walk", action_dims=(0, 1)),
            StageNode("reach", "reach", action_dims=(0, 1, 2)),
            StageNode("grasp", "grasp", action_dims=(3,)),
            StageNode("lift", "lift", action_dims=(4,), midway_init=True),
            StageNode("carry", "walk", action_dims=(0, 1), midway_init=True),
            StageNode("place", "release", terminal=True),
            StageNode("dropped", "posture", terminal=True),
        ],
        transitions=[
            Transition("approach", "reach"),
            Transition("reach", "grasp", "converged < 1 cm"),
            Transition("reach", "reach", "timeout 2 s"),
            Transition("grasp", "lift", "force > 20 N"),
            Transition("grasp", "reach", "slipped"),
            Transition("lift", "carry"),
            Transition("lift", "dropped", "box below 0.3 m"),
            Transition("carry", "place"),
            Transition("approach", "carry", "already holding"),
        ],
    )


def long_chain(count: int = 30) -> StageGraph:
    """`count` stages in a line, every fifth a mid-way init stage, one back edge from the end."""
    stages = [
        StageNode(
            f"stage_{i:02d}",
            "walk" if i % 2 else "push",
            action_dims=(i % 4,),
            midway_init=i % 5 == 4,
            terminal=i == count - 1,
        )
        for i in range(count)
    ]
    transitions = [Transition(f"stage_{i:02d}", f"stage_{i + 1:02d}") for i in range(count - 1)]
    transitions.append(Transition(f"stage_{count - 2:02d}", "stage_03", "lost balance"))
    return StageGraph(task=f"chain_{count}", initial="stage_00", stages=stages, transitions=transitions)


NASTY = "a<b & \"c\" 'd' ]]> {x} #1; |pipe| \\back"


def special_names() -> StageGraph:
    """Names and conditions with markup characters of SVG, HTML, Mermaid and DOT."""
    return StageGraph(
        task='task <"&">',
        initial=NASTY,
        stages=[
            StageNode(NASTY, "reach", action_dims=(0,), summary="<script>alert(1)</script>", done='x < 1 & y > "2"'),
            StageNode("end", "posture", terminal=True),
            StageNode("graph -> node; [x]", "walk", midway_init=True),
        ],
        transitions=[
            Transition(NASTY, "graph -> node; [x]", 'd < 0.1 & "ok" -> <done>'),
            Transition("graph -> node; [x]", "end"),
            Transition("graph -> node; [x]", NASTY, "retry #2; 50%"),
        ],
    )


def door_opening() -> StageGraph:
    """A 20-stage door opening: reach and press the handle, pull, then push left and right
    alternately with walk steps in between, walk through; one failure branch, one retry."""
    names: list[StageNode] = [
        StageNode(
            "reach_handle",
            "reach",
            action_dims=(0, 1, 2),
            summary="right hand to lever",
            done="converged < 0.01 m or timeout 2 s",
        ),
        StageNode("press_handle", "turn_handle", action_dims=(3,), done="lever > 25 deg"),
        StageNode("pull_door", "pull", action_dims=(0, 1, 2), done="door > 10 deg"),
        StageNode("release_handle", "release", midway_init=True),
    ]
    for k in range(1, 7):
        side = "left" if k % 2 else "right"
        names.append(
            StageNode(
                f"push_{side}_{(k + 1) // 2}",
                "push",
                action_dims=(0, 1, 2),
                summary=f"{side} hand on the leaf",
                midway_init=k == 1,
            )
        )
        names.append(
            StageNode(f"step_forward_{k}", "walk", action_dims=(3, 4), midway_init=True, summary="one step of 0.15 m")
        )
    names += [
        StageNode("walk_through", "walk", action_dims=(3, 4), summary="3 steps"),
        StageNode("stand_still", "posture", terminal=True),
        StageNode("regrasp_handle", "reach", action_dims=(0, 1, 2)),
        StageNode("door_stuck", "posture", terminal=True),
    ]
    order = [s.name for s in names]
    chain = order[: order.index("stand_still") + 1]
    conditions = {
        "reach_handle": "converged",
        "press_handle": "lever > 25°",
        "pull_door": "door > 10°",
        "walk_through": "past door",
    }
    transitions = [Transition(a, b, conditions.get(a, "")) for a, b in itertools.pairwise(chain)]
    transitions += [
        Transition("press_handle", "regrasp_handle", "hand slipped"),
        Transition("regrasp_handle", "reach_handle", "retry"),
        Transition("pull_door", "door_stuck", "door < 5° after 3 s"),
    ]
    return StageGraph(task="door_opening", initial="reach_handle", stages=names, transitions=transitions)


def odd_cases() -> StageGraph:
    """An initial stage in mid-row, two transitions between one pair, a self loop, a long flow
    label, non-ASCII and over-long names."""
    squat, wide, warm = "squat_down_to_reach_the_box_on_the_floor", "W" * 32, "schön größe °C"
    return StageGraph(
        task="odd cases",
        initial=squat,
        stages=[
            StageNode("stand", "posture"),
            StageNode(squat, "com_shift", action_dims=(0, 1, 2, 3, 4, 5, 6, 7, 9, 11, 12, 13)),
            StageNode(wide, "reach", action_dims=(0,)),
            StageNode("x", "release", terminal=True),
            StageNode(warm, "walk", midway_init=True),
            StageNode("lonely", "posture", terminal=True, midway_init=True),
        ],
        transitions=[
            Transition("stand", squat),
            Transition(squat, wide, "com within the support polygon by 2 cm and speed < 0.05 m/s"),
            Transition(squat, wide, "timeout 5 s"),
            Transition(wide, "x"),
            Transition(wide, "stand", "fell"),
            Transition("x", warm, "again"),
            Transition(warm, "lonely"),
            Transition(warm, warm, "loop"),
        ],
    )


def back_to_start() -> StageGraph:
    """Back edges from every row to the initial stage (they must not cross its entry arrow)."""
    stages = [StageNode(f"s{i}", "walk") for i in range(12)]
    transitions = [Transition(f"s{i}", f"s{i + 1}") for i in range(11)]
    transitions += [Transition(f"s{i}", "s0", f"fall {i}") for i in (4, 8, 11)]
    return StageGraph(
        task="back_to_start",
        initial="s0",
        stages=stages[:-1] + [StageNode("s11", "walk", terminal=True)],
        transitions=transitions,
    )


def random_graph(seed: int) -> StageGraph:
    """2 to 40 stages, most linked to the next, and up to n/2 random branches, back edges and
    self loops: denser than real tasks, to shake the router."""
    rng = random.Random(seed)
    count = rng.randint(2, 40)
    names = [f"st{i}_" + "x" * rng.randint(0, 20) for i in range(count)]
    stages = [
        StageNode(
            name,
            rng.choice(["walk", "reach", "push"]),
            terminal=i == count - 1 or rng.random() < 0.05,
            midway_init=rng.random() < 0.3,
            action_dims=tuple(sorted(rng.sample(range(8), rng.randint(0, 3)))),
        )
        for i, name in enumerate(names)
    ]
    transitions = [
        Transition(a, b, rng.choice(["", "", "done", "converged < 1 cm"]))
        for a, b in itertools.pairwise(names)
        if rng.random() < 0.9
    ]
    for _ in range(rng.randint(0, count // 2)):
        transitions.append(
            Transition(rng.choice(names), rng.choice(names), rng.choice(["", "fail", "retry after 3 s", "slipped"]))
        )
    initial = rng.choice(names) if rng.random() < 0.2 else names[0]
    return StageGraph(f"random_{seed}", initial, stages, transitions)
