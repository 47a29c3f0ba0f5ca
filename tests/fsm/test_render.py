"""The FSM diagrams: every stage and transition drawn, markers, escaping, and a layout in which
nothing overlaps."""

from __future__ import annotations

import html.parser
import itertools
import pathlib
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest
from stage_graphs import (
    NASTY,
    back_to_start,
    branching,
    door_opening,
    linear3,
    long_chain,
    odd_cases,
    random_graph,
    special_names,
)

from locoman.fsm.graph import StageGraph, StageNode, Transition
from locoman.fsm.render import (
    NODE_PAD_X,
    SUPPORTED_FORMATS,
    action_label,
    compute_layout,
    render,
    stage_detail,
    text_width,
    wrap_text,
    write_diagram,
)
from locoman.paths import PROJECT_ROOT

SVG = "{http://www.w3.org/2000/svg}"
GRAPHS = {
    "linear3": linear3,
    "branching": branching,
    "door_opening": door_opening,
    "chain30": long_chain,
    "chain40": lambda: long_chain(40),
    "special": special_names,
    "odd": odd_cases,
    "back_to_start": back_to_start,
}


@pytest.fixture(params=list(GRAPHS))
def graph(request):
    return GRAPHS[request.param]()


def _svg_tree(graph):
    return ET.fromstring(render(graph, "svg"))


def _stage_groups(root):
    return {g.get("data-stage"): g for g in root.iter(f"{SVG}g") if "stage" in g.get("class", "").split()}


def _node_text(group) -> list[str]:
    return ["".join(t.itertext()) for t in group.iter(f"{SVG}text")]


# ---- formats and files ---------------------------------------------------------------------


def test_supported_formats_and_unknown_format():
    assert SUPPORTED_FORMATS == ("svg", "html", "mmd", "dot")
    with pytest.raises(ValueError, match="svg, html, mmd, dot"):
        render(linear3(), "png")


@pytest.mark.parametrize(
    "suffix, fmt",
    [(".svg", "svg"), (".html", "html"), (".mmd", "mmd"), (".dot", "dot"), (".gv", "dot"), (".SVG", "svg")],
)
def test_write_diagram_picks_format_from_extension(tmp_path, suffix, fmt):
    path = tmp_path / f"fsm{suffix}"
    assert write_diagram(linear3(), path) == fmt
    assert path.read_text(encoding="utf-8") == render(linear3(), fmt)


def test_write_diagram_names_supported_extensions(tmp_path):
    with pytest.raises(ValueError) as error:
        write_diagram(linear3(), tmp_path / "fsm.png")
    for suffix in (".svg", ".html", ".mmd", ".dot"):
        assert suffix in str(error.value)
    assert not (tmp_path / "fsm.png").exists()


def test_action_label_compresses_runs():
    assert action_label((0, 1, 2)) == "a[0:3]"
    assert action_label((5, 0, 1, 2, 7, 8)) == "a[0:3], a[5], a[7:9]"
    assert action_label(()) == ""


DEJAVU = pathlib.Path("/usr/share/fonts/truetype/dejavu")


@pytest.mark.skipif(not (DEJAVU / "DejaVuSans.ttf").exists(), reason="DejaVu fonts not installed")
def test_width_estimate_is_at_least_the_fonts():
    image_font = pytest.importorskip("PIL.ImageFont")
    texts = [
        NASTY,
        "push_left_door_3",
        "WWWWW",
        "schön größe °C",
        "reach · a[0:3], a[5]",
        "iiiilll",
        "converged < 0.01 m or timeout 2 s",
    ]
    for file, bold in (("DejaVuSans.ttf", False), ("DejaVuSans-Bold.ttf", True)):
        font = image_font.truetype(str(DEJAVU / file), 100)
        for text in texts:
            assert text_width(text, 100, bold=bold) >= font.getlength(text), text


def test_wrap_text_fits_width_and_keeps_every_character():
    text = "push_left_door_with_the_right_hand_then_step_forward_number_12"
    lines = wrap_text(text, 120, 13, bold=True)
    assert len(lines) > 1
    assert all(text_width(line, 13, bold=True) <= 120 for line in lines)
    assert "".join(lines) == text


# ---- SVG -----------------------------------------------------------------------------------


def test_svg_draws_every_stage_with_name_type_and_action(graph):
    root = _svg_tree(graph)
    groups = _stage_groups(root)
    assert list(groups) == graph.names
    for stage in graph.stages:
        text = "".join(_node_text(groups[stage.name])).replace(" ", "")
        shown = " ".join(stage.name.split()).replace(" ", "")
        assert shown in text
        assert stage.task_type in text
        assert action_label(stage.action_dims).replace(" ", "") in text


def test_svg_draws_every_transition_with_its_condition(graph):
    root = _svg_tree(graph)
    drawn = [
        (g.get("data-source"), g.get("data-target"))
        for g in root.iter(f"{SVG}g")
        if "transition" in g.get("class", "").split()
    ]
    assert sorted(drawn) == sorted((t.source, t.target) for t in graph.transitions)
    label_text = " ".join("".join(g.itertext()) for g in root.iter(f"{SVG}g") if "label" in g.get("class", "").split())
    for t in graph.transitions:
        for word in t.condition.split():
            assert word in label_text
    labels = [g for g in root.iter(f"{SVG}g") if "label" in g.get("class", "").split()]
    assert len(labels) == sum(1 for t in graph.transitions if t.condition)


def test_svg_marks_initial_terminal_and_midway_stages(graph):
    root = _svg_tree(graph)
    groups = _stage_groups(root)
    initial = [name for name, g in groups.items() if "initial" in g.get("class").split()]
    assert initial == [graph.initial]
    assert any(g.get("class") == "start-marker" for g in root.iter(f"{SVG}g"))
    for stage in graph.stages:
        classes = {r.get("class") for r in groups[stage.name].iter(f"{SVG}rect")}
        assert ("terminal-border" in classes) == stage.terminal
        assert ("midway-badge" in classes) == stage.midway_init
    legend = " ".join("".join(g.itertext()) for g in root.iter(f"{SVG}g") if g.get("class") == "legend")
    for text in ("initial stage", "terminal stage", "mid-way init stage"):
        assert text in legend


def test_svg_is_self_contained(graph):
    svg = render(graph, "svg")
    for needle in ("<script", "<image", "<foreignObject", "@import", "url(", 'href="http', "<style"):
        assert needle not in svg


def test_svg_escapes_user_text():
    graph = special_names()
    svg = render(graph, "svg")
    root = ET.fromstring(svg)  # well-formed despite <, &, quotes and ]]> in names
    groups = _stage_groups(root)
    assert NASTY in groups and "graph -> node; [x]" in groups
    assert "<b &" not in svg and "<done>" not in svg
    assert root.find(f"{SVG}title").text.startswith('task <"&">')
    tooltip = groups[NASTY].find(f"{SVG}title").text
    assert "<script>alert(1)</script>" in tooltip  # as text, not markup


def test_control_characters_do_not_break_the_xml():
    graph = StageGraph(
        task="t\x01",
        initial="bad\x01name\x7f",
        stages=[StageNode("bad\x01name\x7f", "reach\x02", terminal=True, summary="\x00")],
        transitions=[Transition("bad\x01name\x7f", "bad\x01name\x7f", "x\x1b[0m")],
    )
    root = ET.fromstring(render(graph, "svg"))
    assert list(_stage_groups(root)) == ["bad\ufffdname\ufffd"]
    for fmt in ("html", "mmd", "dot"):
        assert "\x01" not in render(graph, fmt) and "\x1b" not in render(graph, fmt)


def test_transitions_to_unknown_stages_are_refused():
    graph = StageGraph(task="t", initial="a", stages=[StageNode("a", "walk")], transitions=[Transition("a", "nowhere")])
    for fmt in SUPPORTED_FORMATS:
        with pytest.raises(ValueError, match="nowhere"):
            render(graph, fmt)


# ---- layout --------------------------------------------------------------------------------


def test_layout_follows_file_order_in_rows(graph):
    layout = compute_layout(graph)
    places = [(layout.nodes[name].row, layout.nodes[name].col) for name in graph.names]
    assert places == sorted(places)
    assert all(col < layout.columns for _, col in places)
    for a, b in zip(graph.names, graph.names[1:]):
        na, nb = layout.nodes[a], layout.nodes[b]
        if na.row == nb.row:
            assert na.box.right < nb.box.x
        else:
            assert na.box.bottom < nb.box.y


def test_layout_has_no_overlaps(graph):
    layout = compute_layout(graph)
    boxes = [node.box for node in layout.nodes.values()]
    for a, b in itertools.combinations(boxes, 2):
        assert not a.overlaps(b, gap=20)
    labels = [edge.label.box for edge in layout.edges if edge.label]
    for label in labels:
        assert not any(label.overlaps(box) for box in boxes)
        assert label.x >= 0 and label.right <= layout.width and label.y >= 0
    for a, b in itertools.combinations(labels, 2):
        assert not a.overlaps(b)
    for box in boxes:
        assert box.x > 0 and box.right < layout.width and box.y > 0 and box.bottom < layout.height
    title = text_width(layout.task, 15, bold=True) + 10 + text_width(layout.subtitle, 11)
    assert 16 + title <= layout.width
    for item in layout.legend:
        assert item["x"] + 34 + text_width(item["text"], 10.5) <= layout.width
        assert item["y"] < layout.height


def test_no_line_runs_through_a_label(graph):
    layout = compute_layout(graph)
    for edge in layout.edges:
        if edge.label is None:
            continue
        for other in layout.edges:
            if other is edge and not edge.label.background:
                continue  # a flow label's own arrow runs between its lines
            for a, b in other.segments():
                assert not edge.label.box.crossed_by(a, b), (edge.transition, other.transition)


def test_edges_go_around_boxes_not_through_them(graph):
    layout = compute_layout(graph)
    for edge in layout.edges:
        assert len(edge.points) >= 2
        for a, b in edge.segments():
            assert a[0] == b[0] or a[1] == b[1]  # orthogonal
            for node in layout.nodes.values():
                assert not node.box.crossed_by(a, b), (edge.transition, node.stage.name)
        source = layout.nodes[edge.transition.source].box
        target = layout.nodes[edge.transition.target].box
        assert _on_border(edge.points[0], source) and _on_border(edge.points[-1], target)


def _on_border(point, box, eps=0.01):
    x, y = point
    inside = box.x - eps <= x <= box.right + eps and box.y - eps <= y <= box.bottom + eps
    return inside and min(abs(x - box.x), abs(x - box.right), abs(y - box.y), abs(y - box.bottom)) < eps


def test_edges_do_not_share_vertical_lines(graph):
    """Two edges running down the same x at overlapping heights would read as one."""
    layout = compute_layout(graph)
    verticals = []
    for index, edge in enumerate(layout.edges):
        for (x1, y1), (x2, y2) in edge.segments():
            if x1 == x2:
                verticals.append((index, x1, min(y1, y2), max(y1, y2)))
    for (i, xa, a0, a1), (j, xb, b0, b1) in itertools.combinations(verticals, 2):
        if i != j and abs(xa - xb) < 3:
            assert a1 <= b0 or b1 <= a0, (layout.edges[i].transition, layout.edges[j].transition)


def test_start_marker_enters_the_initial_stage_clear_of_edges(graph):
    layout = compute_layout(graph)
    (dx, dy), (tx, ty) = layout.start
    box = layout.nodes[graph.initial].box
    assert _on_border((tx, ty), box)
    assert not any(node.box.crossed_by((dx, dy), (tx, ty)) for node in layout.nodes.values())
    for edge in layout.edges:
        for (x1, y1), (x2, y2) in edge.segments():
            if y1 == y2 and dy == ty:  # both horizontal: must not lie on one another
                assert abs(y1 - dy) > 2 or max(x1, x2) < min(dx, tx) or min(x1, x2) > max(dx, tx)
            elif dy == ty:  # the marker is horizontal: no vertical may cross it
                crosses = min(y1, y2) <= dy <= max(y1, y2) and min(dx, tx) <= x1 <= max(dx, tx)
                assert not crosses, edge.transition
            elif y1 == y2:  # the marker is vertical: no edge may cross it
                crosses = min(x1, x2) <= dx <= max(x1, x2) and min(dy, ty) - 8 <= y1 <= max(dy, ty)
                assert not crosses, edge.transition


@pytest.mark.parametrize("seed", range(40))
def test_dense_random_graphs_keep_the_layout_rules(seed):
    graph = random_graph(seed)
    test_layout_has_no_overlaps(graph)
    test_edges_go_around_boxes_not_through_them(graph)
    test_edges_do_not_share_vertical_lines(graph)
    test_start_marker_enters_the_initial_stage_clear_of_edges(graph)
    layout = compute_layout(graph)
    horizontals = [
        (i, y1, min(x1, x2), max(x1, x2))
        for i, e in enumerate(layout.edges)
        for (x1, y1), (x2, y2) in e.segments()
        if y1 == y2
    ]
    for (i, ya, a0, a1), (j, yb, b0, b1) in itertools.combinations(horizontals, 2):
        if i != j and abs(ya - yb) < 3:
            assert a1 <= b0 or b1 <= a0, (layout.edges[i].transition, layout.edges[j].transition)
    ET.fromstring(render(graph, "svg"))


def test_text_fits_its_box(graph):
    layout = compute_layout(graph)
    for node in layout.nodes.values():
        for line in node.lines:
            assert text_width(line.text, line.size, bold=line.bold) <= node.box.w - 2 * NODE_PAD_X + 0.5
            assert node.box.y < line.y < node.box.bottom


def test_columns_can_be_chosen():
    layout = compute_layout(long_chain(30), columns=3)
    assert layout.columns == 3
    assert max(node.row for node in layout.nodes.values()) == 9
    assert compute_layout(linear3(), columns=10).columns == 3


def test_diagram_modules_import_nothing_heavy():
    code = "import sys, locoman.fsm.render; print(sorted(m for m in ('torch', 'mujoco', 'placo') if m in sys.modules))"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.stdout.strip() == "[]", result.stderr


def test_flow_edges_are_short_straight_arrows():
    layout = compute_layout(linear3())
    for edge in layout.edges:
        assert edge.kind == "flow"
        (x1, y1), (x2, y2) = edge.points
        assert y1 == y2 and x1 < x2


def test_edge_kinds():
    kinds = {(e.transition.source, e.transition.target): e.kind for e in compute_layout(branching()).edges}
    assert kinds[("reach", "grasp")] == "flow"
    assert kinds[("grasp", "reach")] == "back"
    assert kinds[("reach", "reach")] == "back"
    assert kinds[("lift", "dropped")] == "branch"


def test_thirty_stages_stay_a_landscape_picture():
    layout = compute_layout(long_chain(30))
    assert 1.0 < layout.width / layout.height < 3.0
    assert layout.width < 1400


# ---- HTML ----------------------------------------------------------------------------------


class _Tags(html.parser.HTMLParser):
    def __init__(self):
        super().__init__()
        self.tags: list[str] = []
        self.rows: list[list[str]] = []
        self._cell: list[str] | None = None
        self.text: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        if tag == "tr":
            self.rows.append([])
        if tag == "td":
            self._cell = []

    def handle_endtag(self, tag):
        if tag == "td" and self._cell is not None:
            self.rows[-1].append("".join(self._cell).strip())
            self._cell = None

    def handle_data(self, data):
        self.text.append(data)
        if self._cell is not None:
            self._cell.append(data)


def test_html_embeds_svg_and_stage_table(graph):
    page = render(graph, "html")
    parser = _Tags()
    parser.feed(page)
    assert "svg" in parser.tags and "table" in parser.tags
    for needle in ("<script", "<link", "src=", "https://", "@import"):
        assert needle not in page
    rows = [row for row in parser.rows if row]  # body rows (the header row has no <td>)
    assert len(rows) == len(graph.stages)
    distance = graph.distance_to_goal()
    for row, stage in zip(rows, graph.stages):
        order, name, task_type, dims, done, summary, midway, to_goal, nexts = row
        assert int(order) == graph.names.index(stage.name)
        assert name.startswith((" ".join(stage.name.split()), stage.name))
        assert task_type == stage.task_type
        assert dims == action_label(stage.action_dims)
        assert done == stage.done and summary == stage.summary
        assert (midway == "yes") == stage.midway_init
        assert to_goal == (str(distance[stage.name]) if stage.name in distance else "—")
        for t in graph.successors(stage.name):
            assert t.target in nexts


def test_narrow_pictures_widen_for_title_and_legend():
    graph = StageGraph(
        task="a task with a long name, wider than its one box",
        initial="only",
        stages=[StageNode("only", "posture", terminal=True)],
    )
    layout = compute_layout(graph)
    assert layout.subtitle == "1 stage · 0 transitions"
    test_layout_has_no_overlaps(graph)


def test_html_row_ids_are_distinct_and_linked():
    graph = StageGraph(
        task="ids",
        initial="a b",
        stages=[StageNode("a b", "walk"), StageNode("a_20_b", "walk"), StageNode("a.20.b", "walk", terminal=True)],
        transitions=[Transition("a b", "a_20_b"), Transition("a_20_b", "a.20.b")],
    )
    page = render(graph, "html")
    ids = re.findall(r'<tr id="([^"]+)"', page)
    assert len(set(ids)) == 3
    for target in re.findall(r'href="#([^"]+)"', page):
        assert target in ids


def test_html_escapes_user_text():
    page = render(special_names(), "html")
    parser = _Tags()
    parser.feed(page)
    assert "script" not in parser.tags
    assert "<script>alert(1)</script>" in "".join(parser.text)


# ---- Mermaid -------------------------------------------------------------------------------


def _mermaid_decode(text: str) -> str:
    return re.sub(r"#(\d+);", lambda m: chr(int(m.group(1))), text)


def test_mermaid_structure(graph):
    _check_mermaid(graph)


def _check_mermaid(graph):
    text = render(graph, "mmd")
    lines = [line.strip() for line in text.splitlines() if line.strip() and not line.strip().startswith("%%")]
    assert lines[0] == "stateDiagram-v2"
    states = [re.fullmatch(r'state "([^"]*)" as (s\d+)', line) for line in lines]
    states = [m for m in states if m]
    assert [_mermaid_decode(m.group(1)) for m in states] == [" ".join(n.split()) for n in graph.names]
    ids = {m.group(2) for m in states}
    edges = [re.fullmatch(r"(\S+) --> (\S+)(?: : (.*))?", line) for line in lines]
    edges = [m for m in edges if m]
    inner = [
        (m.group(1), m.group(2), _mermaid_decode(m.group(3) or ""))
        for m in edges
        if "[*]" not in (m.group(1), m.group(2))
    ]
    assert len(inner) == len(graph.transitions)
    index = {name: f"s{i}" for i, name in enumerate(graph.names)}
    assert sorted(inner) == sorted((index[t.source], index[t.target], t.condition) for t in graph.transitions)
    assert ("[*]", index[graph.initial]) in [(m.group(1), m.group(2)) for m in edges]
    ends = {m.group(1) for m in edges if m.group(2) == "[*]"}
    assert ends == {index[n] for n in graph.terminal_stages}
    assert all(
        src in ids | {"[*]"} and dst in ids | {"[*]"} for src, dst, *_ in ((m.group(1), m.group(2)) for m in edges)
    )
    midway = [index[s.name] for s in graph.stages if s.midway_init]
    if midway:
        assert f"class {','.join(midway)} midway" in lines
    for line in lines:
        if line.startswith("state "):
            assert line.count('"') == 2 and "<" not in line and "&" not in line


# ---- DOT -----------------------------------------------------------------------------------


def _dot_strings(text: str) -> list[str]:
    """The DOT strings in `text`, unescaped (backslash-n is a line break of a label)."""

    def unescape(m):
        return "\n" if m.group(1) == "n" else m.group(1)

    return [re.sub(r"\\(.)", unescape, s) for s in re.findall(r'"((?:[^"\\]|\\.)*)"', text)]


def test_dot_structure(graph):
    _check_dot(graph)


def _check_dot(graph):
    text = render(graph, "dot")
    body = "\n".join(line for line in text.splitlines() if not line.lstrip().startswith("//"))
    assert body.lstrip().startswith("digraph ")
    unquoted = re.sub(r'"(?:[^"\\]|\\.)*"', '""', body)
    assert unquoted.count("{") == unquoted.count("}") == 1 and '"' not in unquoted.replace('""', "")
    index = {name: f"s{i}" for i, name in enumerate(graph.names)}
    strings = _dot_strings(body)
    for stage in graph.stages:
        assert f"{' '.join(stage.name.split())}\n{stage_detail(stage)}" in strings
        node_line = next(line for line in body.splitlines() if line.strip().startswith(f"{index[stage.name]} ["))
        assert ("peripheries=2" in node_line) == stage.terminal
        assert ("penwidth=2" in node_line) == stage.midway_init
    edges = re.findall(r"^\s*(\w+) -> (\w+)", body, flags=re.M)
    assert sorted(edges) == sorted(
        [("__start", index[graph.initial])] + [(index[t.source], index[t.target]) for t in graph.transitions]
    )
    for t in graph.transitions:
        if t.condition:
            assert " ".join(t.condition.split()) in strings


@pytest.mark.skipif(shutil.which("dot") is None, reason="Graphviz is not installed")
def test_dot_parses_with_graphviz(graph):
    result = subprocess.run(["dot", "-Tsvg"], input=render(graph, "dot"), text=True, capture_output=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert "Warning" not in result.stderr and "Error" not in result.stderr


# ---- the shipped tasks ---------------------------------------------------------------------

SHIPPED = sorted((PROJECT_ROOT / "tasks").glob("*.yaml"))


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_shipped_tasks_draw_cleanly(path):
    from locoman.spec.check import check_file

    result = check_file(path, robot_check=False)
    assert result.ok, [str(p) for p in result.problems]
    graph = result.spec.stage_graph()
    groups = _stage_groups(ET.fromstring(render(graph, "svg")))
    assert list(groups) == graph.names
    layout = compute_layout(graph)
    for a, b in itertools.combinations([n.box for n in layout.nodes.values()], 2):
        assert not a.overlaps(b, gap=20)
    for edge in layout.edges:
        for a, b in edge.segments():
            assert not any(node.box.crossed_by(a, b) for node in layout.nodes.values())
    _check_mermaid(graph)
    _check_dot(graph)
