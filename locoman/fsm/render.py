"""Diagrams of a task's FSM: SVG (drawn by our own layout), HTML, Mermaid and Graphviz DOT.

The SVG needs nothing outside this file: no Graphviz, no fonts, no scripts. Its layout reads
like the task file: stages in file order, left to right, wrapping into rows like text, so that a
40-stage task stays a landscape picture. A transition to the next stage in the file is a short
straight arrow ("flow"); every other transition (a branch, a skip, a retry back edge, a self
loop) leaves a box from its top or bottom, runs along a channel between two rows and, to change
rows, along a gutter outside the grid, so it never crosses a box. Each channel and gutter gives
its edges separate tracks, and a label reserves its width on its track.
"""

from __future__ import annotations

import functools
import math
import pathlib
import re
from dataclasses import dataclass, field

import jinja2
from markupsafe import Markup

from locoman.fsm.graph import StageGraph, StageNode, Transition

SUPPORTED_FORMATS: tuple[str, ...] = ("svg", "html", "mmd", "dot")

#: File extension -> format, for `write_diagram`.
EXTENSIONS: dict[str, str] = {
    ".svg": "svg",
    ".html": "html",
    ".htm": "html",
    ".mmd": "mmd",
    ".mermaid": "mmd",
    ".dot": "dot",
    ".gv": "dot",
}


def render(graph: StageGraph, fmt: str, *, columns: int | None = None) -> str:
    """The diagram of `graph` as text in format `fmt` (one of `SUPPORTED_FORMATS`).

    `columns` sets how many stages the SVG/HTML layout puts in a row (default: from the count).
    """
    if fmt not in SUPPORTED_FORMATS:
        raise ValueError(f"unknown diagram format {fmt!r}; supported: {', '.join(SUPPORTED_FORMATS)}")
    known = set(graph.names)
    for t in graph.transitions:
        if t.source not in known or t.target not in known:
            raise ValueError(f"transition {t.source!r} -> {t.target!r} names an unknown stage")
    if fmt == "svg":
        text = _svg(compute_layout(graph, columns=columns))
    elif fmt == "html":
        text = _html(graph, compute_layout(graph, columns=columns))
    elif fmt == "mmd":
        text = _template("diagram.mmd.j2").render(**_text_context(graph, _mermaid_text))
    else:
        text = _template("diagram.dot.j2").render(**_text_context(graph, _dot_string))
    return text.rstrip("\n") + "\n"


def write_diagram(graph: StageGraph, path: pathlib.Path, *, columns: int | None = None) -> str:
    """Write the diagram of `graph` to `path` in the format its extension names; return the format."""
    path = pathlib.Path(path)
    fmt = EXTENSIONS.get(path.suffix.lower())
    if fmt is None:
        supported = ", ".join(EXTENSIONS)
        raise ValueError(f"cannot tell the diagram format of {path.name!r}; use one of: {supported}")
    path.write_text(render(graph, fmt, columns=columns), encoding="utf-8")
    return fmt


def action_label(dims: tuple[int, ...]) -> str:
    """Action components as slices: (0, 1, 2, 5) -> 'a[0:3], a[5]'; () -> ''."""
    runs: list[list[int]] = []
    for dim in sorted(set(dims)):
        if runs and dim == runs[-1][-1] + 1:
            runs[-1].append(dim)
        else:
            runs.append([dim])
    return ", ".join(f"a[{r[0]}]" if len(r) == 1 else f"a[{r[0]}:{r[-1] + 1}]" for r in runs)


def stage_detail(stage: StageNode) -> str:
    """The second line of a stage's box: its task type and the action components it consumes."""
    dims = action_label(stage.action_dims)
    return f"{stage.task_type} · {dims}" if dims else stage.task_type


# --------------------------------------------------------------------------------------------
# Text measurement. Advance widths of DejaVu Sans (the first font the SVG asks for; Verdana is as
# wide, Arial narrower) in 1/1000 em for ASCII 32..126, so text can be fitted to boxes.

_SANS = (
    318,
    401,
    460,
    838,
    636,
    950,
    780,
    275,
    390,
    390,
    500,
    838,
    318,
    361,
    318,
    337,
    636,
    636,
    636,
    636,
    636,
    636,
    636,
    636,
    636,
    636,
    337,
    337,
    838,
    838,
    838,
    531,
    1000,
    684,
    686,
    698,
    770,
    632,
    575,
    775,
    752,
    295,
    295,
    656,
    557,
    863,
    748,
    787,
    603,
    787,
    695,
    635,
    611,
    732,
    684,
    989,
    685,
    611,
    685,
    390,
    337,
    390,
    838,
    500,
    500,
    613,
    635,
    550,
    635,
    615,
    352,
    635,
    634,
    278,
    278,
    579,
    278,
    974,
    634,
    612,
    635,
    635,
    411,
    521,
    392,
    634,
    592,
    818,
    592,
    592,
    525,
    636,
    337,
    636,
    838,
)
_SANS_BOLD = (
    348,
    456,
    521,
    838,
    696,
    1002,
    872,
    306,
    457,
    457,
    523,
    838,
    380,
    415,
    380,
    365,
    696,
    696,
    696,
    696,
    696,
    696,
    696,
    696,
    696,
    696,
    400,
    400,
    838,
    838,
    838,
    580,
    1000,
    774,
    762,
    734,
    830,
    683,
    683,
    821,
    837,
    372,
    372,
    775,
    637,
    995,
    837,
    850,
    733,
    850,
    770,
    720,
    682,
    812,
    774,
    1103,
    771,
    724,
    725,
    457,
    365,
    457,
    838,
    500,
    500,
    675,
    716,
    593,
    716,
    678,
    435,
    716,
    712,
    343,
    343,
    665,
    343,
    1042,
    712,
    687,
    716,
    716,
    493,
    595,
    478,
    712,
    652,
    924,
    645,
    652,
    582,
    712,
    365,
    712,
    838,
)


def text_width(text: str, size: float, *, bold: bool = False) -> float:
    """Estimated width in px of `text` set in DejaVu Sans at `size` px (5 % spare for other fonts)."""
    table = _SANS_BOLD if bold else _SANS
    units = 0
    for char in text:
        code = ord(char)
        if 32 <= code < 127:
            units += table[code - 32]
        elif code >= 0x1100 and (0x1100 <= code <= 0x115F or 0x2E80 <= code <= 0xFFDC):
            units += 1000  # CJK and other full-width characters
        else:
            units += 760 if bold else 700
    return 1.05 * units * size / 1000


def wrap_text(text: str, width: float, size: float, *, bold: bool = False) -> list[str]:
    """Break `text` into lines no wider than `width`: at a space, after '_', '-', '/', ',' or a
    '.' that is not a decimal point, or, for a word longer than a line, anywhere."""
    text = " ".join(text.split())
    tokens = re.findall(r" |[^ ]+?(?:[_\-/,]|\.(?!\d)|(?= )|$)", text)
    lines: list[str] = []
    line = ""
    for token in tokens:
        if not line and token == " ":
            continue
        if text_width((line + token).rstrip(), size, bold=bold) <= width:
            line += token
            continue
        if line.strip():
            lines.append(line.rstrip())
        line = "" if token == " " else token
        while text_width(line, size, bold=bold) > width and len(line) > 1:
            fits = [k for k in range(2, len(line)) if text_width(line[:k], size, bold=bold) <= width]
            cut = max(fits, default=1)
            lines.append(line[:cut])
            line = line[cut:]
    if line.strip() or not lines:
        lines.append(line.rstrip())
    return lines


# --------------------------------------------------------------------------------------------
# Layout geometry (px). Public so that tests and other front ends can check what is drawn.

NAME_SIZE = 13.0
DETAIL_SIZE = 11.0
LABEL_SIZE = 10.5
TITLE_SIZE = 15.0
SUBTITLE_SIZE = 11.0
NODE_PAD_X = 10.0
NODE_PAD_Y = 7.0
NODE_MIN_WIDTH = 150.0
NODE_MAX_WIDTH = 230.0
MARGIN = 16.0
TITLE_HEIGHT = 30.0
START_ZONE = 34.0  # room left of the grid for the initial stage's start dot
TRACK_STEP = 9.0  # between two unlabelled tracks of a channel or gutter
CHANNEL_MIN = 30.0  # the least gap between two rows
LABEL_MAX_WIDTH = 240.0

EDGE_STYLE = {
    # kind: (colour, dash, legend text)
    "flow": ("#37474f", "", "next stage in file order"),
    "branch": ("#1565c0", "", "branch / skip ahead"),
    "back": ("#e65100", "6 3", "back edge (retry, loop)"),
}
MIDWAY_FILL = "#d7efe9"
MIDWAY_STROKE = "#00796b"


@dataclass(frozen=True)
class Box:
    x: float
    y: float
    w: float
    h: float

    @property
    def right(self) -> float:
        return self.x + self.w

    @property
    def bottom(self) -> float:
        return self.y + self.h

    @property
    def cx(self) -> float:
        return self.x + self.w / 2

    @property
    def cy(self) -> float:
        return self.y + self.h / 2

    def overlaps(self, other: Box, gap: float = 0.0) -> bool:
        return (
            self.x < other.right + gap
            and other.x < self.right + gap
            and self.y < other.bottom + gap
            and other.y < self.bottom + gap
        )

    def crossed_by(self, a: tuple[float, float], b: tuple[float, float]) -> bool:
        """Whether the axis-parallel segment a-b passes through the inside of this box."""
        (x1, y1), (x2, y2) = a, b
        lo_x, hi_x, lo_y, hi_y = min(x1, x2), max(x1, x2), min(y1, y2), max(y1, y2)
        eps = 0.5
        return lo_x < self.right - eps and hi_x > self.x + eps and lo_y < self.bottom - eps and hi_y > self.y + eps


@dataclass
class TextLine:
    text: str
    x: float
    y: float  # baseline
    size: float
    bold: bool = False
    fill: str = "#212121"
    anchor: str = "middle"


@dataclass
class NodeLayout:
    stage: StageNode
    order: int
    row: int
    col: int
    box: Box
    lines: list[TextLine] = field(default_factory=list)
    initial: bool = False
    #: Stage's distance to goal `l` (None: cannot reach a terminal stage).
    distance: int | None = None


@dataclass
class EdgeLabel:
    box: Box
    lines: list[TextLine]
    #: Whether a white patch behind the text hides lines (not for flow labels: their arrow runs
    #: between the lines above and below it).
    background: bool = True


@dataclass
class EdgeLayout:
    transition: Transition
    kind: str  # "flow", "branch" or "back"
    points: list[tuple[float, float]]
    label: EdgeLabel | None = None

    @property
    def arrow(self) -> list[tuple[float, float]]:
        """The arrowhead triangle at the last point."""
        (x1, y1), (x2, y2) = self.points[-2], self.points[-1]
        length = math.hypot(x2 - x1, y2 - y1) or 1.0
        ux, uy = (x2 - x1) / length, (y2 - y1) / length
        size, half = 8.0, 4.0
        bx, by = x2 - ux * size, y2 - uy * size
        return [(x2, y2), (bx - uy * half, by + ux * half), (bx + uy * half, by - ux * half)]

    def segments(self) -> list[tuple[tuple[float, float], tuple[float, float]]]:
        return list(zip(self.points, self.points[1:]))


@dataclass
class Layout:
    task: str
    subtitle: str
    width: float
    height: float
    columns: int
    nodes: dict[str, NodeLayout]
    edges: list[EdgeLayout]
    start: tuple[tuple[float, float], tuple[float, float]] | None  # dot centre, arrow tip
    legend: list[dict]


@dataclass
class _Route:
    """A non-flow edge's plan: it leaves `source` by `exit_side` into channel `exit_channel`,
    maybe climbs a gutter, and enters `target`'s top from channel `entry_channel`."""

    index: int
    exit_side: str  # "top" or "bottom"
    exit_channel: int
    entry_channel: int
    gutter: str | None = None  # "left", "right" or None
    gutter_track: int = 0
    exit_x: float = 0.0
    entry_x: float = 0.0
    tracks: dict[int, int] = field(default_factory=dict)  # channel -> track
    label_segment: int = -1  # which channel carries the label
    label_x: float = 0.0


def _default_columns(count: int) -> int:
    # A box with its gap is about 2.5 times as wide as a row is high: sqrt(0.7 n) columns give
    # a picture about 1.6 times as wide as high (4 columns for 20 stages, 6 for 40).
    return max(1, min(count, 6, max(3, math.ceil(math.sqrt(0.7 * count)))))


def compute_layout(graph: StageGraph, *, columns: int | None = None) -> Layout:
    """Place every stage box and route every transition (see the module docstring)."""
    grid = _Grid.of(graph, columns)
    grid.size_boxes()
    grid.plan_routes()
    grid.choose_gutters()
    grid.place_ports()
    grid.stack_channels()
    grid.place_rows()
    return grid.layout()


@dataclass
class _Grid:
    """A layout in the making; its methods run in the order `compute_layout` calls them."""

    graph: StageGraph
    ncols: int
    nrows: int
    row_of: dict[str, int]
    col_of: dict[str, int]
    #: Per transition: "flow" (the first one to the next stage in the file), "branch", "back".
    kinds: list[str]
    start_on_left: bool  # the initial stage is first in its row: its start dot sits left of it
    node_w: float = 0.0
    gap: float = 0.0  # between two boxes of a row
    texts: dict[str, tuple[list[str], list[str]]] = field(default_factory=dict)
    row_height: list[float] = field(default_factory=list)
    routes: list[_Route] = field(default_factory=list)
    gutter_width: dict[str, float] = field(default_factory=dict)
    ports: dict[tuple[str, str], list[tuple[float, _Route, str]]] = field(default_factory=dict)
    label_lines: dict[int, list[str]] = field(default_factory=dict)
    channel_tracks: dict[int, list[float]] = field(default_factory=dict)  # heights of its tracks
    channel_top: list[float] = field(default_factory=list)
    row_top: list[float] = field(default_factory=list)
    bottom: float = 0.0

    @classmethod
    def of(cls, graph: StageGraph, columns: int | None) -> _Grid:
        count = len(graph.stages)
        ncols = max(1, min(columns or _default_columns(count), max(count, 1)))
        order = {stage.name: i for i, stage in enumerate(graph.stages)}
        kinds: list[str] = []
        has_flow: set[str] = set()
        for t in graph.transitions:
            if t.source not in order or t.target not in order:
                raise ValueError(f"transition {t.source!r} -> {t.target!r} names an unknown stage")
            i, j = order[t.source], order[t.target]
            if j == i + 1 and t.source not in has_flow:
                has_flow.add(t.source)
                kinds.append("flow")
            else:
                kinds.append("back" if j <= i else "branch")
        col_of = {name: i % ncols for name, i in order.items()}
        return cls(
            graph,
            ncols,
            max(1, math.ceil(count / ncols)),
            {name: i // ncols for name, i in order.items()},
            col_of,
            kinds,
            start_on_left=col_of.get(graph.initial) == 0,
        )

    # ---- the phases

    def size_boxes(self) -> None:
        """One box width for all, wide enough for the longest line within limits; row heights
        for the wrapped text; a gap between boxes that fits the widest flow label."""
        stages = self.graph.stages
        natural = [NODE_MIN_WIDTH - 2 * NODE_PAD_X]
        for stage in stages:
            natural.append(text_width(stage.name, NAME_SIZE, bold=True))
            natural.append(text_width(stage_detail(stage), DETAIL_SIZE))
        inner = min(NODE_MAX_WIDTH - 2 * NODE_PAD_X, max(natural))
        self.node_w = inner + 2 * NODE_PAD_X
        self.texts = {
            s.name: (wrap_text(s.name, inner, NAME_SIZE, bold=True), wrap_text(stage_detail(s), inner, DETAIL_SIZE))
            for s in stages
        }
        self.row_height = [46.0] * self.nrows
        for name, (names, details) in self.texts.items():
            height = 2 * NODE_PAD_Y + len(names) * (NAME_SIZE + 3) + len(details) * (DETAIL_SIZE + 3) + 2
            row = self.row_of[name]
            self.row_height[row] = max(self.row_height[row], height)
        flow_labels = [
            t.condition
            for t, kind in zip(self.graph.transitions, self.kinds)
            if kind == "flow" and t.condition and self.col_of[t.source] != self.ncols - 1
        ]
        widest = max((text_width(c, LABEL_SIZE) for c in flow_labels), default=0.0)
        self.gap = min(130.0, max(44.0, widest + 16))

    def plan_routes(self) -> None:
        """Every transition but a flow inside a row goes around: channel k runs above row k."""
        for index, (t, kind) in enumerate(zip(self.graph.transitions, self.kinds)):
            ra, rb = self.row_of[t.source], self.row_of[t.target]
            if kind == "flow" and rb == ra:
                continue
            if rb > ra:
                self.routes.append(_Route(index, "bottom", ra + 1, rb))
            else:
                self.routes.append(_Route(index, "top", ra, rb))

    def choose_gutters(self) -> None:
        """Edges that change channels run down a side of the grid: the nearer side, but never
        across the initial stage's start arrow; on tracks by the channels they span."""
        start_row = self.row_of[self.graph.initial] if self.start_on_left else -1
        for route in self.routes:
            if route.exit_channel == route.entry_channel:
                continue
            t = self.transition(route)
            ca, cb = self.col_of[t.source], self.col_of[t.target]
            left_cost, right_cost = ca + cb + 0.5, 2 * (self.ncols - 1) - ca - cb
            lo, hi = sorted((route.exit_channel, route.entry_channel))
            if lo <= start_row < hi:
                left_cost = math.inf
            route.gutter = "left" if left_cost < right_cost else "right"
        for side in ("left", "right"):
            taken: list[list[tuple[float, float]]] = []
            for route in sorted(
                (r for r in self.routes if r.gutter == side), key=lambda r: abs(r.exit_channel - r.entry_channel)
            ):
                span = sorted((route.exit_channel, route.entry_channel))
                route.gutter_track = _free_track(taken, (span[0], span[1]))
            self.gutter_width[side] = 10.0 + len(taken) * TRACK_STEP if taken else 0.0

    def place_ports(self) -> None:
        """Spread the edges leaving or entering each box side along it, ordered by where their
        other end goes, then keep them clear of the ports of the box above."""
        for route in self.routes:
            t = self.transition(route)
            if route.gutter:
                # Nest the edges bound for one gutter so that they do not cross: the one on the
                # outer gutter track takes the port nearest the gutter where the box's and the
                # gutter's vertical lines leave the channel on opposite sides, else the farthest.
                sign = 1 if route.gutter == "right" else -1
                down = route.entry_channel > route.exit_channel
                exit_same = (route.exit_side == "top") == down
                out_key = sign * (1e6 + (-1 if exit_same else 1) * route.gutter_track)
                in_key = sign * (1e6 + (1 if down else -1) * route.gutter_track)
            else:
                out_key, in_key = self.centre_x(t.target), self.centre_x(t.source)
                if t.source == t.target:
                    out_key, in_key = out_key + 1, in_key - 1
            self.ports.setdefault((t.source, route.exit_side), []).append((out_key, route, "out"))
            self.ports.setdefault((t.target, "top"), []).append((in_key, route, "in"))
        for (name, _side), items in self.ports.items():
            items.sort(key=lambda item: (item[0], item[2] == "in"))
            x0 = self.col_x(self.col_of[name])
            for k, (_key, route, end) in enumerate(items):
                _set_port(route, end, x0 + self.node_w * (k + 1) / (len(items) + 1))
        # A port at the bottom of one box and one at the top of the box below must not share
        # an x, or their two edges would read as one line: move the lower one half a spacing.
        by_place = {(self.row_of[n], self.col_of[n]): n for n in self.graph.names}
        for (name, side), items in self.ports.items():
            above = by_place.get((self.row_of[name] - 1, self.col_of[name]))
            if side != "top" or above is None:
                continue
            taken = [_port(route, end) for _k, route, end in self.ports.get((above, "bottom"), [])]
            step = self.node_w / (len(items) + 1)
            for _key, route, end in items:
                x = _port(route, end)
                if all(abs(x - other) >= 8 for other in taken):
                    continue
                own = [_port(r, e) for _k, r, e in items if (r, e) != (route, end)]
                for shift in (0.5, -0.5, 0.25, -0.25, 0.75, -0.75):
                    if all(abs(x + shift * step - other) >= 8 for other in taken + own):
                        _set_port(route, end, x + shift * step)
                        break

    def stack_channels(self) -> None:
        """Give each edge's run along a channel a track, with room for its label above it."""
        segments: dict[int, list[tuple[_Route, float, float]]] = {}
        runs: dict[int, list[tuple[int, float, float, list[float]]]] = {}  # route -> its runs
        for route in self.routes:
            # Each run with the x of its own ends that come from above (and so cut its label).
            if route.gutter is None:
                own = [route.exit_x] if route.exit_side == "bottom" else []
                runs[route.index] = [(route.exit_channel, route.exit_x, route.entry_x, own)]
            else:
                gx, up = self.gutter_x(route), route.entry_channel < route.exit_channel
                own = [route.exit_x] if route.exit_side == "bottom" else []
                runs[route.index] = [
                    (route.exit_channel, route.exit_x, gx, own + [gx] * up),
                    (route.entry_channel, gx, route.entry_x, [gx] * (not up)),
                ]
            for channel, a, b, _own in runs[route.index]:
                segments.setdefault(channel, []).append((route, a, b))
        self.place_labels(segments, runs)
        for channel, items in segments.items():
            heights: list[float] = []
            placed: list[tuple[float, float, int]] = []
            for route, a, b in _stack_order(items, channel):
                lo, hi = min(a, b), max(a, b)
                lines = self.label_lines.get(route.index, [])
                labelled = bool(lines) and route.label_segment == channel
                if labelled:
                    half = max(text_width(line, LABEL_SIZE) for line in lines) / 2 + 3
                    lo, hi = min(lo, route.label_x - half), max(hi, route.label_x + half)
                # Below every overlapping segment stacked before it, so the stacking order holds.
                lo, hi = lo - 5, hi + 5
                track = 1 + max((t for plo, phi, t in placed if not (hi < plo or phi < lo)), default=-1)
                placed.append((lo, hi, track))
                route.tracks[channel] = track
                while track >= len(heights):
                    heights.append(TRACK_STEP)
                if labelled:
                    heights[track] = max(heights[track], len(lines) * (LABEL_SIZE + 2) + 5)
            self.channel_tracks[channel] = heights

    def place_labels(
        self,
        segments: dict[int, list[tuple[_Route, float, float]]],
        runs: dict[int, list[tuple[int, float, float, list[float]]]],
    ) -> None:
        """Put each condition on the first run of its edge where no other line cuts it (the run
        that leaves the source, else the one that enters the target), next to the source."""
        bounds = (MARGIN, self.grid_right + self.gutter_width["right"])
        for route in self.routes:
            condition = self.transition(route).condition
            if not condition:
                continue
            best: tuple[int, int, float, list[str]] | None = None
            # Narrower, taller labels where a wide one finds no room between the lines.
            for wrap_width in (LABEL_MAX_WIDTH, 110.0, 60.0):
                lines = wrap_text(condition, wrap_width, LABEL_SIZE)
                width = max(text_width(line, LABEL_SIZE) for line in lines) + 6
                for channel, a, b, own in runs[route.index]:
                    # Lines dropping through this channel: the other runs' ends and the gutter
                    # lines that pass it on their way to a farther channel.
                    verticals = own + [x for other, c, d in segments[channel] if other is not route for x in (c, d)]
                    verticals += [
                        self.gutter_x(r)
                        for r in self.routes
                        if r.gutter
                        and min(r.exit_channel, r.entry_channel) < channel < max(r.exit_channel, r.entry_channel)
                    ]
                    centre, cuts = _label_centre(min(a, b), max(a, b), a, width, verticals, bounds)
                    if best is None or cuts < best[0]:
                        best = (cuts, channel, centre, lines)
                    if cuts == 0:
                        break
                if best is not None and best[0] == 0:
                    break
            assert best is not None
            _cuts, route.label_segment, route.label_x, self.label_lines[route.index] = best

    def place_rows(self) -> None:
        """The y of every channel and row: a channel is as tall as its tracks need."""
        # An initial stage that is not first in its row gets its start dot just above its box,
        # below the tracks of the channel there.
        start_above = None if self.start_on_left else self.row_of.get(self.graph.initial)
        y = MARGIN + TITLE_HEIGHT
        for channel in range(self.nrows + 1):
            self.channel_top.append(y)
            tracks = self.channel_tracks.get(channel)
            height = sum(tracks) + 14.0 if tracks else 0.0
            if channel == start_above:
                height += 22.0
            if 0 < channel < self.nrows:
                height = max(CHANNEL_MIN, height)
            y += height
            if channel < self.nrows:
                self.row_top.append(y)
                y += self.row_height[channel]
        self.bottom = y

    def layout(self) -> Layout:
        """Boxes, edge polylines, labels, the start marker and the legend, in coordinates."""
        graph = self.graph
        distance = graph.distance_to_goal()
        nodes = {stage.name: self.node(i, stage, distance.get(stage.name)) for i, stage in enumerate(graph.stages)}
        by_index = {route.index: route for route in self.routes}
        edges = [self.edge(index, nodes, by_index.get(index)) for index in range(len(graph.transitions))]
        start = None
        if graph.initial in nodes:
            box = nodes[graph.initial].box
            if self.start_on_left:
                dot_x = self.grid_x - self.gutter_width["left"] - START_ZONE + 8
                start = ((dot_x, box.cy), (box.x, box.cy))
            else:
                start = ((box.x + 12, box.y - 20), (box.x + 12, box.y))
        subtitle = f"{_count(len(nodes), 'stage')} · {_count(len(edges), 'transition')}"
        kinds = sorted(set(self.kinds), key=list(EDGE_STYLE).index)
        entries = _legend_entries(kinds)
        inner = max(
            self.grid_right + self.gutter_width["right"] - MARGIN,
            text_width(graph.task, TITLE_SIZE, bold=True) + 10 + text_width(subtitle, SUBTITLE_SIZE),
            max(width for *_entry, width in entries),
        )
        legend, legend_h = _legend(entries, MARGIN, self.bottom + 8, inner)
        height = self.bottom + 8 + legend_h + MARGIN
        return Layout(graph.task, subtitle, inner + 2 * MARGIN, height, self.ncols, nodes, edges, start, legend)

    # ---- drawing one stage or transition

    def node(self, order: int, stage: StageNode, distance: int | None) -> NodeLayout:
        row, col = self.row_of[stage.name], self.col_of[stage.name]
        box = Box(self.col_x(col), self.row_top[row], self.node_w, self.row_height[row])
        names, details = self.texts[stage.name]
        block = len(names) * (NAME_SIZE + 3) + len(details) * (DETAIL_SIZE + 3)
        baseline = box.y + (box.h - block) / 2 - 3
        lines: list[TextLine] = []
        for text in names:
            baseline += NAME_SIZE + 3
            lines.append(TextLine(text, box.cx, baseline, NAME_SIZE, bold=True))
        for text in details:
            baseline += DETAIL_SIZE + 3
            lines.append(TextLine(text, box.cx, baseline, DETAIL_SIZE, fill="#546e7a"))
        return NodeLayout(stage, order, row, col, box, lines, stage.name == self.graph.initial, distance)

    def edge(self, index: int, nodes: dict[str, NodeLayout], route: _Route | None) -> EdgeLayout:
        t, kind = self.graph.transitions[index], self.kinds[index]
        src, dst = nodes[t.source].box, nodes[t.target].box
        colour = EDGE_STYLE[kind][0]
        label: EdgeLabel | None = None
        if route is None:  # a flow inside a row: straight across the gap, label split around it
            mid = src.cy
            points = [(src.right, mid), (dst.x, mid)]
            if t.condition:
                lines = wrap_text(t.condition, self.gap - 10, LABEL_SIZE)
                above = (len(lines) + 1) // 2
                cx = (src.right + dst.x) / 2
                texts = [
                    TextLine(line, cx, mid - 4 - (above - 1 - k) * (LABEL_SIZE + 2), LABEL_SIZE, fill=colour)
                    for k, line in enumerate(lines[:above])
                ]
                texts += [
                    TextLine(line, cx, mid + LABEL_SIZE + 3 + k * (LABEL_SIZE + 2), LABEL_SIZE, fill=colour)
                    for k, line in enumerate(lines[above:])
                ]
                label = _label_box(texts, background=False)
            return EdgeLayout(t, kind, points, label)
        exit_y = src.bottom if route.exit_side == "bottom" else src.y
        y1 = self.track_y(route.exit_channel, route)
        points = [(route.exit_x, exit_y), (route.exit_x, y1)]
        if route.gutter:
            gx, y2 = self.gutter_x(route), self.track_y(route.entry_channel, route)
            points += [(gx, y1), (gx, y2), (route.entry_x, y2)]
        else:
            points.append((route.entry_x, y1))
        points.append((route.entry_x, dst.y))
        if index in self.label_lines:
            line_y = self.track_y(route.label_segment, route)
            lines = self.label_lines[index]
            texts = [
                TextLine(
                    line, route.label_x, line_y - 4 - (len(lines) - 1 - k) * (LABEL_SIZE + 2), LABEL_SIZE, fill=colour
                )
                for k, line in enumerate(lines)
            ]
            label = _label_box(texts)
        return EdgeLayout(t, kind, _simplify(points), label)

    # ---- coordinates

    def transition(self, route: _Route) -> Transition:
        return self.graph.transitions[route.index]

    @property
    def grid_x(self) -> float:
        return MARGIN + (START_ZONE if self.start_on_left else 0.0) + self.gutter_width["left"]

    @property
    def grid_right(self) -> float:
        return self.grid_x + self.ncols * self.node_w + (self.ncols - 1) * self.gap

    def col_x(self, col: int) -> float:
        return self.grid_x + col * (self.node_w + self.gap)

    def centre_x(self, name: str) -> float:
        return self.col_x(self.col_of[name]) + self.node_w / 2

    def gutter_x(self, route: _Route) -> float:
        if route.gutter == "left":
            return self.grid_x - 10.0 - route.gutter_track * TRACK_STEP
        return self.grid_right + 10.0 + route.gutter_track * TRACK_STEP

    def track_y(self, channel: int, route: _Route) -> float:
        """The y of `route`'s line in `channel` (its label, if any, sits just above)."""
        heights = self.channel_tracks[channel]
        return self.channel_top[channel] + 4.0 + sum(heights[: route.tracks[channel] + 1])


def _count(number: int, noun: str) -> str:
    return f"{number} {noun}" if number == 1 else f"{number} {noun}s"


def _port(route: _Route, end: str) -> float:
    return route.exit_x if end == "out" else route.entry_x


def _set_port(route: _Route, end: str, x: float) -> None:
    if end == "out":
        route.exit_x = x
    else:
        route.entry_x = x


def _stack_order(items: list[tuple[_Route, float, float]], channel: int) -> list:
    """The segments of one channel from top track to bottom, ordered so that few vertical
    lines cross another segment: a line leaving a track downwards should not have a segment
    below it that spans its x, nor one leaving upwards a segment above it."""

    def ends(item) -> list[tuple[float, bool]]:  # (x, whether its vertical goes down)
        route, a, b = item
        if route.gutter is None:
            return [(a, route.exit_side == "top"), (b, True)]
        if channel == route.exit_channel:
            return [(a, route.exit_side == "top"), (b, route.entry_channel > route.exit_channel)]
        return [(a, route.exit_channel > route.entry_channel), (b, True)]

    def crossings(upper, lower) -> int:
        (ulo, uhi), (llo, lhi) = sorted(upper[1:]), sorted(lower[1:])
        return sum(1 for x, down in ends(upper) if down and llo < x < lhi) + sum(
            1 for x, down in ends(lower) if not down and ulo < x < uhi
        )

    def compare(p, q) -> int:
        difference = crossings(p, q) - crossings(q, p)
        if difference:
            return difference
        return (min(p[1], p[2]) > min(q[1], q[2])) - (min(p[1], p[2]) < min(q[1], q[2]))

    return sorted(items, key=functools.cmp_to_key(compare))


def _free_track(taken: list[list[tuple[float, float]]], span: tuple[float, float]) -> int:
    """The first track whose intervals do not overlap `span` (closed intervals); claim it."""
    for track, intervals in enumerate(taken):
        if all(span[1] < lo or hi < span[0] for lo, hi in intervals):
            intervals.append(span)
            return track
    taken.append([span])
    return len(taken) - 1


def _label_centre(
    lo: float, hi: float, near: float, width: float, verticals: list[float], bounds: tuple[float, float]
) -> tuple[float, int]:
    """Where to centre a label on the segment lo..hi, and how many vertical lines cut it there:
    clear of them if it can be, next to `near` (the end the edge comes from) or, on a short
    segment, over its middle; at worst beside an end of the segment, within `bounds`."""
    half = width / 2 + 4
    ideal = (lo + hi) / 2 if hi - lo < 2 * half else min(max(near, lo + half), hi - half)
    allowed_lo, allowed_hi = max(lo - half, bounds[0] + half), min(hi + half, bounds[1] - half)
    free: list[tuple[float, float]] = []
    start = allowed_lo
    for b0, b1 in sorted((x - half, x + half) for x in verticals):
        if b1 <= start:
            continue
        if b0 >= allowed_hi:
            break
        if b0 > start:
            free.append((start, b0))
        start = max(start, b1)
    if start <= allowed_hi:
        free.append((start, allowed_hi))
    if free:
        return min((min(max(ideal, a), b) for a, b in free), key=lambda c: abs(c - ideal)), 0
    # No room anywhere: the place, among those just clear of one line, that fewest lines cut.
    candidates = [
        min(max(c, allowed_lo), allowed_hi) for c in [ideal] + [x + s * half for x in verticals for s in (-1, 1)]
    ]

    def cut(c: float) -> int:
        return sum(1 for x in verticals if c - half < x < c + half)

    centre = min(candidates, key=lambda c: (cut(c), abs(c - ideal)))
    return centre, cut(centre)


def _label_box(lines: list[TextLine], *, background: bool = True) -> EdgeLabel:
    width = max(text_width(line.text, line.size) for line in lines) + 4
    top = min(line.y for line in lines) - LABEL_SIZE
    bottom = max(line.y for line in lines) + 3
    cx = lines[0].x
    return EdgeLabel(Box(cx - width / 2, top, width, bottom - top), lines, background)


def _simplify(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Drop repeated points and the middle one of three in line."""
    out: list[tuple[float, float]] = []
    for p in points:
        if out and abs(p[0] - out[-1][0]) < 1e-6 and abs(p[1] - out[-1][1]) < 1e-6:
            continue
        if len(out) >= 2:
            (ax, ay), (bx, by) = out[-2], out[-1]
            if (abs(ax - bx) < 1e-6 and abs(bx - p[0]) < 1e-6) or (abs(ay - by) < 1e-6 and abs(by - p[1]) < 1e-6):
                out[-1] = p
                continue
        out.append(p)
    return out


def _legend_entries(kinds: list[str]) -> list[tuple[str, str, str, float]]:
    """(symbol, edge kind, text, width) of each legend entry: the stage markers, then the
    styles of the edge kinds drawn."""
    entries = [("start", "", "initial stage"), ("terminal", "", "terminal stage"), ("midway", "", "mid-way init stage")]
    entries += [("edge", kind, EDGE_STYLE[kind][2]) for kind in kinds]
    return [(symbol, kind, text, 34 + text_width(text, LABEL_SIZE) + 16) for symbol, kind, text in entries]


def _legend(entries: list[tuple[str, str, str, float]], x: float, y: float, width: float) -> tuple[list[dict], float]:
    """The legend's items, placed in one line or, where that would be wider than `width`, the
    stage markers and the edge styles each from a new line, wrapped; and its height."""
    groups = (
        [entries]
        if sum(e[3] for e in entries) <= width
        else [[e for e in entries if e[0] != "edge"], [e for e in entries if e[0] == "edge"]]
    )
    items: list[dict] = []
    step, line = 20.0, 0
    for group in filter(None, groups):
        cx = x
        for symbol, kind, text, item_width in group:
            if cx > x and cx + item_width > x + width:
                cx, line = x, line + 1
            colour, dash = (EDGE_STYLE[kind][0], EDGE_STYLE[kind][1]) if kind else ("", "")
            items.append(
                {"symbol": symbol, "text": text, "x": cx, "y": y + 10 + line * step, "colour": colour, "dash": dash}
            )
            cx += item_width
        line += 1
    return items, line * step


# --------------------------------------------------------------------------------------------
# Output.


@functools.lru_cache(maxsize=1)
def _environment() -> jinja2.Environment:
    env = jinja2.Environment(
        loader=jinja2.PackageLoader("locoman.fsm", "templates"),
        autoescape=lambda name: name is not None and name.endswith((".svg.j2", ".html.j2")),
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=False,
        undefined=jinja2.StrictUndefined,
        finalize=_printable,
    )
    env.filters["n"] = lambda value: f"{value:.1f}".rstrip("0").rstrip(".")
    env.filters["points"] = lambda pts: " ".join(f"{x:.1f},{y:.1f}" for x, y in pts)
    return env


_NOT_IN_XML = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\x7f\ud800-\udfff\ufffe\uffff]")


def _printable(value):
    """Every value a template prints, with characters that XML (and so SVG) forbids, or that
    only confuse a reader, shown as U+FFFD."""
    if isinstance(value, str) and not isinstance(value, Markup):
        return _NOT_IN_XML.sub("\ufffd", value)
    return value


def _template(name: str) -> jinja2.Template:
    return _environment().get_template(name)


def _svg(layout: Layout, *, links: bool = False) -> str:
    return _template("diagram.svg.j2").render(
        layout=layout,
        styles=EDGE_STYLE,
        midway_fill=MIDWAY_FILL,
        midway_stroke=MIDWAY_STROKE,
        links=links,
        anchor=_anchor,
        describe=_describe,
        title_size=TITLE_SIZE,
        subtitle_size=SUBTITLE_SIZE,
    )


def _html(graph: StageGraph, layout: Layout) -> str:
    svg = _svg(layout, links=True)
    svg = svg[svg.index("<svg") :]  # drop the XML declaration inside HTML
    rows = []
    for order, stage in enumerate(graph.stages):
        rows.append(
            {
                "order": order,
                "stage": stage,
                "anchor": _anchor(stage.name),
                "initial": stage.name == graph.initial,
                "dims": action_label(stage.action_dims),
                "distance": layout.nodes[stage.name].distance,
                "next": [(t.target, _anchor(t.target), t.condition) for t in graph.successors(stage.name)],
            }
        )
    return _template("diagram.html.j2").render(
        graph=graph,
        rows=rows,
        svg=Markup(svg),
        midway_fill=MIDWAY_FILL,
        facts=layout.subtitle,
    )


def _anchor(name: str) -> str:
    """A distinct HTML id for a stage row: 'stage-' + the name, any character but letters,
    digits, '_' and '-' written as '.hex.' (a '.' never stands for itself, so no two collide)."""
    return "stage-" + re.sub(r"[^A-Za-z0-9_-]", lambda m: f".{ord(m.group()):x}.", name)


def _describe(stage: StageNode) -> str:
    """The hover text of a stage box."""
    parts = [f"{stage.name} ({stage.task_type})"]
    if stage.action_dims:
        parts.append(f"action: {action_label(stage.action_dims)}")
    if stage.summary:
        parts.append(f"targets: {stage.summary}")
    if stage.done:
        parts.append(f"done: {stage.done}")
    if stage.midway_init:
        parts.append("mid-way init")
    if stage.terminal:
        parts.append("terminal")
    return "\n".join(parts)


def _text_context(graph: StageGraph, quote) -> dict:
    """What the Mermaid and DOT templates draw, with every user string escaped by `quote`."""
    ids = {stage.name: f"s{i}" for i, stage in enumerate(graph.stages)}
    stages = [
        {
            "id": ids[s.name],
            "name": quote(s.name),
            "detail": quote(stage_detail(s)),
            "terminal": s.terminal,
            "midway": s.midway_init,
        }
        for s in graph.stages
    ]
    transitions = [
        {
            "source": ids[t.source],
            "target": ids[t.target],
            "condition": quote(t.condition) if t.condition else "",
        }
        for t in graph.transitions
    ]
    return {
        "task": quote(graph.task),
        "stages": stages,
        "transitions": transitions,
        "initial": ids.get(graph.initial),
        "midway_fill": MIDWAY_FILL,
        "midway_stroke": MIDWAY_STROKE,
    }


def _mermaid_text(text: str) -> str:
    """Text safe inside a Mermaid label: one line, markup characters as Mermaid entity codes."""
    text = " ".join(text.split())
    return re.sub(r"""[#"<>&;:`|{}\[\]\\%]""", lambda m: f"#{ord(m.group())};", text)


def _dot_string(text: str) -> str:
    """The body of a DOT double-quoted string: one line, backslashes and quotes escaped."""
    text = " ".join(text.split())
    return text.replace("\\", "\\\\").replace('"', '\\"')
