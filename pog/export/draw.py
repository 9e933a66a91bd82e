"""Pictures of a power-oriented graph: a matplotlib figure (PNG, SVG) and Graphviz DOT text.

Blocks are drawn by role, each with its own shape and colour:

=========== ============== ==========================================================
role        shape          blocks
=========== ============== ==========================================================
store       rectangle      inertia, mass, inductor, capacitor, spring, storage
static      rounded box    damper, resistor, static, nonlinear, coulomb, quadratic
connection  diamond        transformer, gyrator, connection (gyrators drawn darker)
source      circle         effort_source, flow_source
port        triangle       port (an open section, for composition)
=========== ============== ==========================================================

The label is the block's name and, when it is short, its coefficient (``L``, ``β``, gain
``K``, stiffness ``K`` of a spring, ``f(v)``) in matplotlib mathtext; sections are arrows
in the positive power direction, labelled with the section's name.

The layered layout puts the sources in the first column and every other block in the
column of its distance (in sections) from the nearest source, a breadth-first search on
the undirected graph; blocks in a column are ordered by the mean height of their
neighbours in the previous column, then by the order they were added, so the picture is
the same on every run.
"""

from __future__ import annotations

import math
import pathlib
from typing import TYPE_CHECKING, Any, Mapping, cast

import networkx as nx
import sympy as sp

from ..errors import ModelError
from ..graph import Connection, Graph, Node, NonlinearStatic, Source, Storage

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["draw", "to_dot", "layered_layout", "ROLE_STYLE"]

#: Face colour, edge colour and shape of each block role.
ROLE_STYLE: dict[str, dict[str, str]] = {
    "storage": {"face": "#cfe2f3", "edge": "#1f4e79", "shape": "box", "label": "store"},
    "static": {"face": "#fce5cd", "edge": "#b45f06", "shape": "round", "label": "static"},
    "connection": {"face": "#d9ead3", "edge": "#38761d", "shape": "diamond",
                   "label": "connection"},
    "source": {"face": "#f4cccc", "edge": "#990000", "shape": "circle", "label": "source"},
    "port": {"face": "#eeeeee", "edge": "#666666", "shape": "triangle", "label": "port"},
}
_GYRATOR_FACE = "#b6d7a8"
_DOT_SHAPES = {"box": "box", "round": "box", "diamond": "diamond", "circle": "circle",
               "triangle": "triangle"}
_MAX_LABEL = 28  # longest plain coefficient text put in a label
_MAX_TEX = 60  # the same, in LaTeX source (which is longer than what it shows)


# ----------------------------------------------------------------------------------------
# Layout
# ----------------------------------------------------------------------------------------

def layered_layout(graph: Graph) -> dict[str, tuple[float, float]]:
    """Column = distance from the nearest source (BFS), row = barycentre order; see the
    module docstring. Returns ``{block name: (x, y)}`` in drawing units."""
    roots = [b.name for b in graph.blocks if b.role == "source"]
    if not roots:
        roots = [b.name for b in graph.blocks if b.role == "port"]
    return layered(graph.nx, roots)


def layered(g: nx.Graph, roots: list[str], dx: float = 2.4,
            dy: float = 1.5) -> dict[str, tuple[float, float]]:
    """The layered layout of any networkx graph ``g`` from the nodes ``roots``: column =
    distance from the nearest root, row = barycentre order (nodes not reached start from
    their first node in ``g``'s order)."""
    order = {n: i for i, n in enumerate(g.nodes)}
    und = g.to_undirected(as_view=True) if g.is_directed() else g
    roots = list(roots)
    layer: dict[str, int] = {}
    pending = sorted(g.nodes, key=order.__getitem__)
    while len(layer) < len(order):
        if not roots:
            roots = [next(n for n in pending if n not in layer)]
        dist = nx.multi_source_dijkstra_path_length(und, set(roots))
        base = 0
        for n, d in dist.items():
            if n not in layer:
                layer[n] = base + int(d)
        roots = []
    columns: dict[int, list[str]] = {}
    for n in sorted(layer, key=lambda n: (layer[n], order[n])):
        columns.setdefault(layer[n], []).append(n)
    pos: dict[str, tuple[float, float]] = {}
    for k in sorted(columns):
        names = columns[k]
        if k > 0:
            def bary(n: str) -> tuple[float, int]:
                ys = [pos[m][1] for m in und.neighbors(n) if m in pos]
                return (-(sum(ys) / len(ys)) if ys else 0.0, order[n])
            names = sorted(names, key=bary)
        for i, n in enumerate(names):
            pos[n] = (k * dx, -(i - (len(names) - 1) / 2) * dy)
    return pos


def _spring_layout(graph: Graph) -> dict[str, tuple[float, float]]:
    raw = nx.spring_layout(graph.nx.to_undirected(as_view=True), seed=1, k=1.5)
    scale = 1.6 * max(2.0, math.sqrt(len(graph)))
    return {n: (float(x) * scale, float(y) * scale) for n, (x, y) in raw.items()}


# ----------------------------------------------------------------------------------------
# Labels
# ----------------------------------------------------------------------------------------

def _coefficient(block: Node) -> sp.Basic | sp.MatrixBase | None:
    if block.role == "storage":
        k = getattr(block, "stiffness", None)
        return k if k is not None else cast(Storage, block).coefficient
    if block.role == "static":
        return (block.coefficient if hasattr(block, "coefficient")
                else cast(NonlinearStatic, block).function)
    if block.role == "connection":
        return cast(Connection, block).gain
    return None


def _scalar(value: Any) -> sp.Basic | None:
    if isinstance(value, sp.MatrixBase):
        if value.shape == (1, 1):
            return value[0, 0]
        return None
    return value


def _display_names(expr: sp.Basic) -> dict[sp.Symbol, str]:
    """LaTeX names for scoped symbols (``em2__L_se`` → ``L_{se}^{(em2)}``)."""
    out = {}
    for s in expr.free_symbols:
        if isinstance(s, sp.Symbol) and "__" in s.name:
            *scope, last = s.name.split("__")
            out[s] = sp.latex(sp.Symbol(last)) + r"^{(" + ".".join(scope) + ")}"
    return out


def _mathtext_ok(text: str) -> bool:
    from matplotlib.mathtext import MathTextParser
    try:
        MathTextParser("path").parse(text)
    except Exception:  # the parser raises ValueError, and others for odd input
        return False
    return True


def _coefficient_text(block: Node, values: Mapping[sp.Basic, float],
                      show_values: bool) -> str | None:
    coef = _coefficient(block)
    if coef is None:
        if block.role == "source":
            inputs = cast(Source, block).inputs
            if len(inputs) > 3:
                return f"{len(inputs)} inputs"
            syms = [sp.Symbol(u.replace(".", "__")) for u in inputs]
            tex = ", ".join(sp.latex(u, symbol_names=_display_names(u)) for u in syms)
            return f"${tex}$" if _mathtext_ok(f"${tex}$") else ", ".join(inputs)
        return None
    scalar = _scalar(coef)
    if scalar is None:
        rows, cols = coef.shape
        return f"{rows}×{cols}"
    prefix = ("K = " if block.role == "storage" and getattr(block, "stiffness", None)
              is not None else "")
    tex = sp.latex(scalar, symbol_names=_display_names(scalar))
    tex = tex.replace(r"\operatorname{sign}", r"\mathrm{sgn}")
    text = None
    if len(tex) <= _MAX_TEX and _mathtext_ok(f"${tex}$"):
        text = f"{prefix}${tex}$"
    elif len(str(scalar)) <= _MAX_LABEL:
        text = prefix + str(scalar)
    if show_values and values:
        num = sp.sympify(scalar).xreplace(dict(values))
        if num.is_number:
            try:
                v = float(num)
                text = (text + " = " if text else "") + f"{v:.4g}"
            except (TypeError, ValueError):
                pass
    return text


def _values(graph: Graph) -> dict[sp.Basic, float]:
    return {p.symbol: sp.Float(p.value) for p in graph.parameters.values()
            if p.value is not None and not p.time_varying}


# ----------------------------------------------------------------------------------------
# Drawing
# ----------------------------------------------------------------------------------------

def _patch(shape: str, xy: tuple[float, float], face: str, edge: str):
    from matplotlib.patches import Circle, FancyBboxPatch, Polygon
    x, y = xy
    w, h = 1.5, 0.8
    if shape == "box":
        return FancyBboxPatch((x - w / 2, y - h / 2), w, h, boxstyle="square,pad=0",
                              fc=face, ec=edge, lw=1.4, zorder=3)
    if shape == "round":
        return FancyBboxPatch((x - w / 2, y - h / 2), w, h, boxstyle="round,pad=0,rounding_size=0.3",
                              fc=face, ec=edge, lw=1.4, zorder=3)
    if shape == "diamond":
        return Polygon([(x - w / 2 - 0.1, y), (x, y + h / 2 + 0.12), (x + w / 2 + 0.1, y),
                        (x, y - h / 2 - 0.12)], closed=True, fc=face, ec=edge, lw=1.4, zorder=3)
    if shape == "circle":
        return Circle((x, y), 0.5, fc=face, ec=edge, lw=1.4, zorder=3)
    return Polygon([(x - 0.55, y - 0.4), (x + 0.55, y - 0.4), (x, y + 0.5)], closed=True,
                   fc=face, ec=edge, lw=1.4, zorder=3)


def draw(graph: Graph, path: str | pathlib.Path | None = None, *, layout: str = "layered",
         show_values: bool = False, depth: int | None = None,
         subsystem: str | None = None) -> Figure:
    """Draw ``graph``: typed blocks, sections as arrows in the positive power direction.

    Parameters
    ----------
    graph:
        The power-oriented graph.
    path:
        Where to write the picture: a ``.png`` or ``.svg`` file (by extension); ``None``
        only returns the figure.
    layout:
        ``"layered"`` (columns by distance from the sources, deterministic; each included
        subsystem laid out on its own and framed) or ``"spring"`` (networkx force layout
        with a fixed seed).
    show_values:
        Append the numeric value of scalar coefficients whose parameters all have values.
    depth:
        ``1``: each included subsystem (``em2.*``) as one box listing its ports (the
        blocks its sections to the rest join), the sections between subsystems as arrows;
        ``None``: every block.
    subsystem:
        Draw only this subsystem's blocks in detail, with the blocks it joins outside it as
        grey ports.

    Returns
    -------
    matplotlib.figure.Figure
        Built without pyplot, so no GUI backend is ever chosen or needed (the PNG is
        rendered by Agg).
    """
    from .drawgroups import grouped_layout, subsystem_view, summary_graph

    if not isinstance(graph, Graph):
        raise ModelError(f"draw() takes a pog.Graph, not {type(graph).__name__}",
                         hint="pog.load_model(path) gives one")
    suffix = ""
    if path is not None:
        suffix = pathlib.Path(path).suffix.lower()
        if suffix not in (".png", ".svg"):
            raise ModelError(f"draw: cannot write {str(path)!r}: use a .png or .svg file name",
                             where=str(path))
    if layout not in ("layered", "spring"):
        raise ModelError(f"draw: unknown layout {layout!r}", hint="use 'layered' or 'spring'")
    if depth is not None and (isinstance(depth, bool) or not isinstance(depth, int)
                              or depth < 1):
        raise ModelError(f"draw: depth must be a positive integer, not {depth!r}",
                         where="depth", hint="depth=1 draws each subsystem as one box")
    if depth is not None and subsystem is not None:
        raise ModelError("draw: give depth or subsystem, not both", where="subsystem")
    if depth is not None:
        nodes, links, boxes = summary_graph(graph)
        widest = max([1.5] + [b["width"] for b in boxes.values()])
        pos = layered(nodes, [n for n in nodes if nodes.nodes[n]["block"] is not None
                              and nodes.nodes[n]["block"].role == "source"],
                      dx=widest + 1.8, dy=2.4)
        fig = _render(graph.name + " (subsystems)", nodes, links, pos, path, suffix,
                      show_values=show_values, values={}, boxes=boxes)
        return fig
    blocks, sections, ports = (subsystem_view(graph, subsystem) if subsystem is not None
                               else (list(graph.blocks), list(graph.sections), set()))
    sub = nx.DiGraph()
    for b in blocks:
        sub.add_node(b.name, block=b)
    for sec in sections:
        sub.add_edge(sec.src, sec.dst, section=sec)
    frames: list = []
    if layout == "spring":
        pos = _spring_layout(graph) if subsystem is None else {
            n: xy for n, xy in _spring_layout(graph).items() if n in sub}
    elif subsystem is None:
        pos, frames = grouped_layout(graph, layered)
    else:
        roots = [b.name for b in blocks if b.role == "source" or b.name in ports]
        pos = layered(sub, roots)
    title = graph.name if subsystem is None else f"{graph.name}: subsystem {subsystem}"
    fig = _render(title, sub, sections, pos, path, suffix, show_values=show_values,
                  values=_values(graph) if show_values else {}, ports=ports, frames=frames,
                  curved=layout == "layered", strip=f"{subsystem}." if subsystem else "")
    return fig


def _render(title: str, g: nx.DiGraph, sections, pos, path, suffix: str, *,
            show_values: bool, values, ports=frozenset(), frames=(), boxes=None,
            curved: bool = True, strip: str = "") -> Figure:
    """Blocks of ``g`` (node attribute ``block``; ``None`` for a subsystem box described in
    ``boxes``) at ``pos``, ``sections`` as arrows, ``frames`` (name, x0, y0, x1, y1) behind.
    With ``strip`` (a subsystem's ``"scope."``) its blocks are labelled by their local names
    and only sections with a name of their own are labelled."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import FancyArrowPatch, FancyBboxPatch

    boxes = boxes or {}
    pad_x = max([1.2] + [b["width"] / 2 + 0.3 for b in boxes.values()])
    pad_y = max([1.1] + [b["height"] / 2 + 0.3 for b in boxes.values()])
    xs = [p[0] for p in pos.values()] + [f[1] for f in frames] + [f[3] for f in frames] or [0.0]
    ys = [p[1] for p in pos.values()] + [f[2] for f in frames] + [f[4] for f in frames] or [0.0]
    width = max(xs) - min(xs) + 2 * pad_x
    height = max(ys) - min(ys) + 2 * pad_y
    scale = 1.25
    fig = Figure(figsize=(max(4.0, width * scale), max(3.0, height * scale)))
    ax = fig.add_subplot()
    ax.set_xlim(min(xs) - pad_x, max(xs) + pad_x)
    ax.set_ylim(min(ys) - pad_y, max(ys) + pad_y)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title(title)
    for name, x0, y0, x1, y1 in frames:
        ax.add_patch(FancyBboxPatch((x0, y0), x1 - x0, y1 - y0, boxstyle="round,pad=0.1",
                                    fc="#f7f7f7", ec="#999999", lw=1.0, ls="--", zorder=1))
        ax.text(x0 + 0.1, y1 - 0.05, name, ha="left", va="top", fontsize=9, weight="bold",
                color="#555555", zorder=1)

    patches = {}
    used_roles = set()
    for n in g.nodes:
        block = g.nodes[n]["block"]
        if block is None:  # a subsystem drawn as one box
            box = boxes[n]
            x, y = pos[n]
            patch = FancyBboxPatch((x - box["width"] / 2, y - box["height"] / 2), box["width"],
                                   box["height"], boxstyle="round,pad=0.05", fc="#fff2cc",
                                   ec="#7f6000", lw=1.6, zorder=3)
            ax.add_patch(patch)
            patches[n] = patch
            ax.text(x, y, box["label"], ha="center", va="center", fontsize=9, zorder=4)
            continue
        role = "port" if n in ports else block.role
        used_roles.add(role)
        style = ROLE_STYLE.get(role, ROLE_STYLE["port"])
        face = _GYRATOR_FACE if getattr(block, "gyrator", False) else style["face"]
        patch = _patch(style["shape"], pos[n], face, style["edge"])
        ax.add_patch(patch)
        patches[n] = patch
        coef = None if n in ports else _coefficient_text(block, values, show_values)
        shown = n.split(".", 1)[1] if strip and n.startswith(strip) else n
        label = shown if coef is None else f"{shown}\n{coef}"
        ax.text(pos[n][0], pos[n][1], label, ha="center", va="center", fontsize=7.5, zorder=4)

    for s in sections:
        a, b = pos[s.src], pos[s.dst]
        local = [e.split(".", 1)[1] if strip and e.startswith(strip) else e for e in (s.src, s.dst)]
        # a default name ("a->b", scoped "em2.a->b") says nothing the arrow does not
        named = s.name not in (f"{s.src}->{s.dst}", f"{strip}{local[0]}->{local[1]}")
        rad = 0.25 if curved and abs(a[0] - b[0]) < 1e-9 else 0.0
        arrow = FancyArrowPatch(a, b, patchA=patches[s.src], patchB=patches[s.dst],
                                arrowstyle="-|>", mutation_scale=12, lw=1.2, color="#333333",
                                connectionstyle=f"arc3,rad={rad}", zorder=2)
        ax.add_patch(arrow)
        mx, my = (a[0] + b[0]) / 2, (a[1] + b[1]) / 2
        if rad:
            dxs, dys = b[0] - a[0], b[1] - a[1]
            mx, my = mx + rad * dys / 2, my - rad * dxs / 2
        if named or not strip:
            ax.text(mx, my + 0.12, s.name, ha="center", va="bottom", fontsize=6.5,
                    color="#333333", zorder=5,
                    bbox=dict(boxstyle="round,pad=0.1", fc="white", ec="none", alpha=0.8))

    roles = [r for r in ROLE_STYLE if r in used_roles]
    markers = {"box": "s", "round": "o", "diamond": "D", "circle": "o", "triangle": "^"}
    handles = [Line2D([], [], ls="", marker=markers[ROLE_STYLE[r]["shape"]], ms=8,
                      mfc=ROLE_STYLE[r]["face"], mec=ROLE_STYLE[r]["edge"],
                      label=ROLE_STYLE[r]["label"]) for r in roles]
    if boxes:
        handles.append(Line2D([], [], ls="", marker="s", ms=10, mfc="#fff2cc", mec="#7f6000",
                              label="subsystem"))
    if handles:
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(0.0, -0.02),
                  ncol=len(handles), fontsize=7, frameon=False)
    if path is not None:
        fig.savefig(path, format=suffix[1:], dpi=150, bbox_inches="tight")
    return fig


# ----------------------------------------------------------------------------------------
# Graphviz
# ----------------------------------------------------------------------------------------

def _dot_quote(text: str) -> str:
    return '"' + str(text).replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'


def to_dot(graph: Graph) -> str:
    """The graph as Graphviz DOT text (``dot -Tsvg``): blocks shaped and coloured by role,
    labelled with name and coefficient; sections as edges in the positive power direction,
    labelled with their names. Needs no Graphviz installed to produce."""
    lines = [f"digraph {_dot_quote(graph.name)} {{",
             "  rankdir=LR;",
             '  node [fontname="Helvetica", fontsize=10, style=filled];',
             '  edge [fontname="Helvetica", fontsize=8];']
    for block in graph.blocks:
        style = ROLE_STYLE.get(block.role, ROLE_STYLE["port"])
        coef = _coefficient(block)
        scalar = _scalar(coef) if coef is not None else None
        label = block.name
        if scalar is not None:
            label += "\n" + str(scalar)
        elif coef is not None:
            label += f"\n{coef.shape[0]}x{coef.shape[1]}"
        elif block.role == "source":
            label += "\n" + ", ".join(cast(Source, block).inputs)
        face = _GYRATOR_FACE if getattr(block, "gyrator", False) else style["face"]
        extra = ', style="rounded,filled"' if style["shape"] == "round" else ""
        lines.append(f"  {_dot_quote(block.name)} [shape={_DOT_SHAPES[style['shape']]}, "
                     f"fillcolor={_dot_quote(face)}, color={_dot_quote(style['edge'])}, "
                     f"label={_dot_quote(label)}{extra}];")
    for s in graph.sections:
        lines.append(f"  {_dot_quote(s.src)} -> {_dot_quote(s.dst)} "
                     f"[label={_dot_quote(s.name)}];")
    lines.append("}")
    return "\n".join(lines) + "\n"
