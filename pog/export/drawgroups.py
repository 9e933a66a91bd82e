"""Drawing a large power-oriented graph by subsystem.

A graph built with ``Graph.include`` names its blocks ``scope.block`` (``em2.J``): each
scope is a subsystem. :func:`grouped_layout` lays out each subsystem on its own (the
layered layout from the blocks that join it to the subsystems before it, else from its
sources) and places the subsystems in columns of their own layered order, each in a frame, so
that a subsystem reads the same in the whole picture as alone. :func:`summary_graph`
folds every subsystem into one box that lists its ports (the blocks its sections to the
rest join); :func:`subsystem_view` keeps one subsystem and shows what it joins outside as
ports.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import networkx as nx

from ..errors import ModelError
from ..graph import Graph, Node
from ..names import suggest

__all__ = ["scope_of", "grouped_layout", "summary_graph", "subsystem_view"]

Layout = Callable[..., dict]


@dataclasses.dataclass(frozen=True)
class _Link:
    """A drawn arrow: one section, or the sections between two subsystems."""
    name: str
    src: str
    dst: str


def scope_of(name: str) -> str:
    """The subsystem of a block: the first part of its scoped name (``""``: top level)."""
    return name.split(".", 1)[0] if "." in name else ""


def _groups(graph: Graph) -> dict[str, list[str]]:
    groups: dict[str, list[str]] = {}
    for b in graph.blocks:
        groups.setdefault(scope_of(b.name), []).append(b.name)
    return groups


def _quotient(graph: Graph) -> nx.Graph:
    q = nx.Graph()
    for g in _groups(graph):
        q.add_node(g)
    for s in graph.sections:
        a, b = scope_of(s.src), scope_of(s.dst)
        if a != b:
            q.add_edge(a, b)
    return q


def grouped_layout(graph: Graph, layered: Layout
                   ) -> tuple[dict[str, tuple[float, float]], list[tuple]]:
    """Positions of every block and one frame ``(name, x0, y0, x1, y1)`` per subsystem
    (see the module docstring); a graph without subsystems is laid out as a whole."""
    groups = _groups(graph)
    if len(groups) == 1:
        roots = [b.name for b in graph.blocks if b.role == "source"] or \
            [b.name for b in graph.blocks if b.role == "port"]
        return layered(graph.nx, roots), []
    q = _quotient(graph)
    sources = [g for g in groups if any(graph.block(n).role == "source" for n in groups[g])]
    if "" in sources:  # the top level drives the subsystems (the engine of the plant)
        sources = [""]
    order = layered(q, sources or [next(iter(groups))], dx=1.0, dy=1.0)
    column = {g: round(order[g][0]) for g in groups}
    local: dict[str, dict[str, tuple[float, float]]] = {}
    for g, members in groups.items():
        sub = graph.nx.subgraph(members)
        before = {h for h in groups if column[h] < column[g]}
        # from where the power comes in: the blocks joined to the subsystems before it
        roots = [n for n in members for m in graph.nx.to_undirected(as_view=True)
                 .neighbors(n) if scope_of(m) in before]
        if not roots:
            roots = [n for n in members if graph.block(n).role == "source"]
        if not roots:
            roots = [n for n in members for m in graph.nx.to_undirected(as_view=True)
                     .neighbors(n) if scope_of(m) != g]
        local[g] = layered(sub, roots or members[:1])
    pos: dict[str, tuple[float, float]] = {}
    frames = []
    x = 0.0
    for c in sorted(set(column.values())):
        col = sorted((g for g in groups if column[g] == c), key=lambda g: -order[g][1])
        sizes = {g: _extent(local[g]) for g in col}
        width = max(w for (w, _h) in sizes.values())
        total = sum(h for (_w, h) in sizes.values()) + 2.0 * (len(col) - 1)
        y = total / 2
        for g in col:
            w, h = sizes[g]
            xs = [p[0] for p in local[g].values()]
            ys = [p[1] for p in local[g].values()]
            dx, dy = x + (width - w) / 2 - min(xs), y - max(ys)
            for n, (px, py) in local[g].items():
                pos[n] = (px + dx, py + dy)
            if g:
                frames.append((g, x + (width - w) / 2 - 1.0, y - h - 0.6,
                               x + (width + w) / 2 + 1.0, y + 0.8))
            y -= h + 2.0
        x += width + 3.2
    return pos, frames


def _extent(pos: dict[str, tuple[float, float]]) -> tuple[float, float]:
    xs = [p[0] for p in pos.values()]
    ys = [p[1] for p in pos.values()]
    return max(xs) - min(xs), max(ys) - min(ys)


def summary_graph(graph: Graph) -> tuple[nx.DiGraph, list[_Link], dict[str, dict]]:
    """The graph with every subsystem folded into one node (attribute ``block`` None):
    the nodes, the arrows between them (sections between two subsystems joined into one,
    named by their sections) and, per subsystem, its box (label, width, height)."""
    groups = _groups(graph)
    out = nx.DiGraph()
    for b in graph.blocks:
        g = scope_of(b.name)
        if not g:
            out.add_node(b.name, block=b)
        elif g not in out:
            out.add_node(g, block=None)
    ports: dict[str, list[str]] = {g: [] for g in groups if g}
    names: dict[tuple[str, str], list[str]] = {}
    for s in graph.sections:
        sa, sb = scope_of(s.src), scope_of(s.dst)
        if sa and sa == sb:
            continue
        src, dst = sa or s.src, sb or s.dst
        for end, g in ((s.src, sa), (s.dst, sb)):
            if g and end.split(".", 1)[1] not in ports[g]:
                ports[g].append(end.split(".", 1)[1])
        names.setdefault((src, dst), []).append(s.name)
    links = []
    for (src, dst), secs in names.items():
        out.add_edge(src, dst)
        links.append(_Link(", ".join(secs) if len(secs) <= 2 else f"{len(secs)} sections",
                           src, dst))
    boxes = {}
    for g in ports:
        kinds: dict[str, int] = {}
        for n in groups[g]:
            kinds[graph.block(n).role] = kinds.get(graph.block(n).role, 0) + 1
        lines = [g, f"{len(groups[g])} blocks: " + ", ".join(f"{v} {k}" for k, v in
                                                              sorted(kinds.items()))[:44],
                 "ports: " + ", ".join(ports[g])]
        width = max(2.2, 0.085 * max(len(line) for line in lines))
        boxes[g] = {"label": "\n".join(lines), "width": width, "height": 1.3}
    return out, links, boxes


def subsystem_view(graph: Graph, name: str) -> tuple[list[Node], list, set[str]]:
    """The blocks and sections of subsystem ``name`` and the blocks outside it that its
    sections join (drawn as ports)."""
    groups = _groups(graph)
    if name not in groups or not name:
        raise ModelError(f"draw: graph {graph.name!r} has no subsystem {name!r}", where=name,
                         hint=suggest(name, [g for g in groups if g], what="subsystems",
                                      empty="the graph includes no subsystem"))
    members = set(groups[name])
    sections = [s for s in graph.sections if s.src in members or s.dst in members]
    outside = {e for s in sections for e in (s.src, s.dst) if e not in members}
    blocks = [b for b in graph.blocks if b.name in members or b.name in outside]
    return blocks, sections, outside
