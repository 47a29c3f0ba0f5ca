"""The stage graph of a task: the FSM as networkx sees it, independent of YAML.

`StageGraph` is what the checker analyses (reachability, terminal stages, dead ends), what the
replay priority reads (`distance_to_goal`, the paper's `l` in eq. 6) and what the diagrams draw.
It is built from a validated `TaskSpec` by `locoman.spec` (see `TaskSpec.stage_graph()`), so this
module knows nothing about the task language itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import networkx as nx


@dataclass(frozen=True)
class StageNode:
    """One FSM stage as the graph sees it."""

    name: str
    task_type: str
    terminal: bool = False
    midway_init: bool = False
    #: Indices of the policy's action vector this stage's targets consume.
    action_dims: tuple[int, ...] = ()
    #: One-line summary of the default targets (for diagrams and tables).
    summary: str = ""
    #: Human-readable completion condition ("converged < 0.01 m or timeout 2 s").
    done: str = ""


@dataclass(frozen=True)
class Transition:
    """An edge `source -> target`, taken when `condition` holds ('' = unconditional / otherwise)."""

    source: str
    target: str
    condition: str = ""


@dataclass
class StageGraph:
    """The FSM of one task: stages in file order, the initial stage, and the transitions."""

    task: str
    initial: str
    stages: list[StageNode]
    transitions: list[Transition] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._by_name = {stage.name: stage for stage in self.stages}

    def stage(self, name: str) -> StageNode:
        return self._by_name[name]

    @property
    def names(self) -> list[str]:
        return [stage.name for stage in self.stages]

    def to_networkx(self) -> nx.MultiDiGraph[str]:
        graph: nx.MultiDiGraph[str] = nx.MultiDiGraph(task=self.task, initial=self.initial)
        for order, stage in enumerate(self.stages):
            graph.add_node(stage.name, order=order, stage=stage)
        for transition in self.transitions:
            graph.add_edge(transition.source, transition.target, condition=transition.condition)
        return graph

    @property
    def terminal_stages(self) -> list[str]:
        return [stage.name for stage in self.stages if stage.terminal]

    def reachable(self) -> set[str]:
        """Stages reachable from the initial stage (the initial stage included)."""
        if self.initial not in self._by_name:
            return set()
        return {self.initial} | nx.descendants(self.to_networkx(), self.initial)

    def unreachable(self) -> list[str]:
        reachable = self.reachable()
        return [name for name in self.names if name not in reachable]

    def dead_ends(self) -> list[str]:
        """Non-terminal stages with no outgoing transition."""
        graph = self.to_networkx()
        return [s.name for s in self.stages if not s.terminal and graph.out_degree(s.name) == 0]

    def stranded(self) -> list[str]:
        """Reachable non-terminal stages from which no terminal stage can be reached."""
        graph = self.to_networkx()
        can_finish = self._can_reach_terminal(graph)
        return [name for name in self.names if name in self.reachable() and name not in can_finish]

    def _can_reach_terminal(self, graph: nx.MultiDiGraph) -> set[str]:
        finish: set[str] = set()
        for terminal in self.terminal_stages:
            finish |= {terminal} | nx.ancestors(graph, terminal)
        return finish

    def distance_to_goal(self) -> dict[str, int]:
        """The paper's `l` for every stage: the fewest transitions to a terminal stage.

        Stages that cannot reach a terminal stage are absent from the result.
        """
        reverse = self.to_networkx().reverse(copy=False)
        distance: dict[str, int] = {}
        for terminal in self.terminal_stages:
            for name, hops in nx.single_source_shortest_path_length(reverse, terminal).items():
                distance[name] = min(hops, distance.get(name, hops))
        return distance

    def successors(self, name: str) -> list[Transition]:
        return [t for t in self.transitions if t.source == name]
