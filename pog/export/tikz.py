r"""POG block diagrams as TikZ pictures, for papers.

The picture is drawn from the same layout as :func:`pog.export.draw.draw` (its
:func:`~pog.export.draw.scene`), with the same ``depth=`` and ``subsystem=`` options, in the
notation of the POG literature:

* a **dynamic elaboration block** (an energy store) is the integrator
  :math:`\frac{1}{L s}` of its energy coefficient (a spring of stiffness :math:`K`:
  :math:`\frac{K}{s}`); its output, the state :math:`x`, labels the line leaving it;
* a **static elaboration block** is its gain :math:`\beta` (or its function
  :math:`f(v)`);
* a **connection block** shows its gain :math:`K` on the upper line and :math:`K^{\top}`
  on the lower one;
* a **power section** is a pair of lines between two blocks: the upper one in the
  positive power direction, the lower one back, each labelled with the variable it carries
  when a store gives it;
* **sources** (inputs) are circles with their input's name, **ports** dashed boxes; the
  subsystems of a grouped graph are dashed frames, and with ``depth=1`` each subsystem is
  one box listing its ports.

Only the ``tikz`` package is needed; ``standalone=True``
gives a complete ``article`` document with a page the size of the picture.
"""

from __future__ import annotations

import math
from typing import cast

import sympy as sp

from ..graph import Connection, Graph, Node, NonlinearStatic, Source, Storage
from .draw import ROLE_STYLE, Scene, scene
from .latexnames import latex_name

__all__ = ["to_tikz", "UNIT_CM"]

#: centimetres per drawing unit of the layout
UNIT_CM = 1.05
_MAX_TEX = 40  # longest coefficient LaTeX put in a block; longer ones get a name
_GAP = 2.5  # points between each of a section's two lines and the line of centres

_TEX_SPECIAL = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#",
                "_": r"\_", "{": r"\{", "}": r"\}", "^": r"\^{}",
                "~": r"\textasciitilde{}",
                "<": r"\textless{}", ">": r"\textgreater{}", "→": r"$\to$", "−": "-",
                "×": r"$\times$"}


def _text(s: str) -> str:
    """``s`` as LaTeX text (names with ``_``, the depth summary's arrows)."""
    s = s.replace("->", "\x00")  # a section's default name: the arrow of its power
    return "".join(_TEX_SPECIAL.get(c, c if ord(c) < 128 else "?")
                   for c in s).replace("\x00", r"$\to$")


def _math(expr: sp.Basic, local: str = "") -> str:
    """An expression with its symbols as papers write them (:mod:`pog.export.latexnames`);
    scoped symbols (``em2__L_se``) carry their subsystem as a superscript, except in the
    picture of that subsystem."""
    names = {s: latex_name(_local(s.name.replace("__", "."), local)) for s in expr.free_symbols
             if isinstance(s, sp.Symbol)}
    return sp.latex(expr, symbol_names=names).replace(r"\operatorname{sign}", r"\mathrm{sgn}")


def _local(name: str, local: str) -> str:
    """``name`` without the scope ``local`` (``"pg."``) of the subsystem drawn."""
    return name[len(local):] if local and name.startswith(local) else name


def _colour(hex_colour: str) -> str:
    r, g, b = (int(hex_colour[i:i + 2], 16) for i in (1, 3, 5))
    return f"{{rgb,255:red,{r};green,{g};blue,{b}}}"


def _scalar(value: sp.Basic | sp.MatrixBase) -> sp.Basic | None:
    if isinstance(value, sp.MatrixBase):
        return value[0, 0] if value.shape == (1, 1) else None
    return value


def _short(tex: str, fallback: str) -> str:
    return tex if len(tex) <= _MAX_TEX else fallback


def _block_tex(block: Node, local: str) -> tuple[str, str | None]:
    """The block's content: the upper line and, for a connection block, the lower line."""
    name = latex_name(_local(block.name, local))
    if block.role == "storage":
        k = getattr(block, "stiffness", None)
        if k is not None:
            ks = _scalar(k)
            ktex = _short(_math(ks, local), "") if ks is not None else ""
            ktex = ktex or rf"\mathbf{{K}}_{{{name}}}"
            return rf"${{\displaystyle\frac{{{ktex}}}{{s}}}}$", None
        L = _scalar(cast(Storage, block).coefficient)
        ltex = _short(_math(L, local), "") if L is not None else ""
        ltex = ltex or rf"\mathbf{{L}}_{{{name}}}"
        return rf"${{\displaystyle\frac{{1}}{{{ltex}\,s}}}}$", None
    if block.role == "static":
        if isinstance(block, NonlinearStatic):
            v = latex_name(_local(block.input, local))
            ftex = _short(_math(block.function, local), f"f({v})")
            return f"${ftex}$", None
        beta = _scalar(block.coefficient)  # type: ignore[attr-defined]
        btex = _short(_math(beta, local), "") if beta is not None else ""
        btex = btex or rf"\mathbf{{B}}_{{{name}}}"
        return f"${btex}$", None
    if block.role == "connection":
        K = _scalar(cast(Connection, block).gain)
        ktex = _short(_math(K, local), "") if K is not None else ""
        if not ktex:  # a matrix gain: K one way, its transpose the other
            return rf"$\mathbf{{K}}_{{{name}}}$", rf"$\mathbf{{K}}_{{{name}}}^{{\top}}$"
        return f"${ktex}$", f"${ktex}$"  # a scalar is its own transpose
    if block.role == "source":
        ins = cast(Source, block).inputs
        tex = (", ".join(latex_name(_local(u, local)) for u in ins) if len(ins) <= 3
               else rf"\mathbf{{u}}_{{{name}}}")
        return f"${tex}$", None
    return _text(block.name.rsplit(".", 1)[-1]), None


def _state_tex(block: Node | None, local: str) -> str | None:
    """The variable a store puts on the line leaving it (its state), as LaTeX."""
    if block is None or block.role != "storage":
        return None
    store = cast(Storage, block)
    texts = [t or latex_name(_local(s, local)) for t, s in zip(store.latex, store.states)]
    if len(texts) > 2:
        return rf"\mathbf{{x}}_{{{latex_name(_local(block.name, local))}}}"
    return ", ".join(texts)


def _node_id(name: str, ids: dict[str, str]) -> str:
    return ids.setdefault(name, f"n{len(ids)}")


def _styles() -> list[str]:
    st = ROLE_STYLE
    out = [r"  every node/.style={font=\footnotesize},"]
    for role, shape in (("storage", "rectangle"), ("static", "rectangle, rounded corners=3pt"),
                        ("connection", "rectangle"), ("source", "circle"),
                        ("port", "rectangle, dashed")):
        out.append(f"  pog {role}/.style={{draw={_colour(st[role]['edge'])}, "
                   f"fill={_colour(st[role]['face'])}, {shape}, thick, align=center, "
                   "minimum width=1.2cm, minimum height=0.75cm, inner sep=2pt},")
    out += [r"  pog box/.style={draw={rgb,255:red,127;green,96;blue,0}, "
            r"fill={rgb,255:red,255;green,242;blue,204}, rectangle, rounded corners=2pt, thick, "
            r"align=center, inner sep=3pt, font=\scriptsize, "
            r"execute at begin node={\hyphenpenalty=10000}},",
            r"  pog line/.style={-latex, semithick},",
            r"  pog label/.style={font=\scriptsize, inner sep=1pt, fill=white, "
            r"fill opacity=0.85, text opacity=1},",
            r"  pog name/.style={font=\tiny, text=black!60},",
            r"  pog frame/.style={draw=black!45, dashed, rounded corners=4pt, "
            r"fill=black!3},"]
    return out


def to_tikz(graph: Graph, *, depth: int | None = None, subsystem: str | None = None,
            standalone: bool = False, layout: str = "layered") -> str:
    r"""The POG block diagram of ``graph`` as a ``tikzpicture`` (see the module docstring).

    Parameters
    ----------
    graph:
        The power-oriented graph.
    depth:
        ``1``: each included subsystem as one box with its ports (as :func:`draw`).
    subsystem:
        Only this included subsystem, in detail, with what it joins outside as ports.
    standalone:
        A complete LaTeX document (``article``, a page the size of the picture) instead of
        the picture alone, for ``\usepackage{tikz}`` documents.
    layout:
        ``"layered"`` or ``"spring"``, as :func:`draw`.
    """
    sc = scene(graph, layout=layout, depth=depth, subsystem=subsystem, what="to_tikz")
    body = _picture(sc)
    if not standalone:
        return body
    xs = [p[0] for p in sc.pos.values()] + [f[1] for f in sc.frames] + [f[3] for f in sc.frames]
    ys = [p[1] for p in sc.pos.values()] + [f[2] for f in sc.frames] + [f[4] for f in sc.frames]
    pad = 3.0 + max([0.0] + [b["width"] for b in sc.boxes.values()]) * UNIT_CM
    w = (max(xs) - min(xs)) * UNIT_CM + pad
    h = (max(ys) - min(ys)) * UNIT_CM + 2.2 + max([0.0] + [b["height"] for b in
                                                         sc.boxes.values()]) * UNIT_CM
    return "\n".join([
        r"\documentclass{article}",
        rf"\usepackage[paperwidth={w:.1f}cm,paperheight={h:.1f}cm,margin=0.5cm]{{geometry}}",
        r"\usepackage{amsmath,amssymb}", r"\usepackage{tikz}", r"\pagestyle{empty}",
        r"\begin{document}", r"\noindent\centering", body.rstrip(), r"\end{document}", ""])


def _picture(sc: Scene) -> str:
    ids: dict[str, str] = {}
    lines = [f"% POG block diagram: {_text(sc.title)}",
             rf"\begin{{tikzpicture}}[x={UNIT_CM}cm, y={UNIT_CM}cm,"]
    lines += _styles()
    lines.append("]")
    for name, x0, y0, x1, y1 in sc.frames:
        lines.append(rf"\draw[pog frame] ({x0:.3f},{y0:.3f}) rectangle ({x1:.3f},{y1:.3f});")
        lines.append(rf"\node[anchor=north west, font=\scriptsize\bfseries, text=black!65] "
                     rf"at ({x0 + 0.05:.3f},{y1 - 0.02:.3f}) {{{_text(name)}}};")
    blocks: dict[str, Node | None] = {}
    for n in sc.g.nodes:
        block = sc.g.nodes[n]["block"]
        blocks[n] = block
        x, y = sc.pos[n]
        nid = _node_id(n, ids)
        shown = n[len(sc.strip):] if sc.strip and n.startswith(sc.strip) else n
        if block is None:
            box = sc.boxes[n]
            label = r"\\".join(_text(line) for line in box["label"].split("\n"))
            first, _, rest = label.partition(r"\\")
            # narrower than the layout's box: its lines wrap, and the links between boxes
            # keep room for their labels
            width = 0.75 * box["width"] * UNIT_CM
            lines.append(rf"\node[pog box, text width={width:.2f}cm] ({nid}) at "
                         rf"({x:.3f},{y:.3f}) {{\textbf{{{first}}}\\{rest}}};")
            continue
        role = "port" if n in sc.ports else block.role
        if role == "port":
            content, lower = _text(shown), None
        else:
            content, lower = _block_tex(block, sc.strip)
        text = content if lower is None else rf"{content}\\[3pt]{lower}"
        lines.append(rf"\node[pog {role}] ({nid}) at ({x:.3f},{y:.3f}) {{{text}}};")
        if role != "port":
            lines.append(rf"\node[pog name, anchor=south] at ({nid}.north) {{{_text(shown)}}};")
    for s in sc.sections:
        lines += _section(s, sc, ids, blocks)
    lines.append(r"\end{tikzpicture}")
    return "\n".join(lines) + "\n"


def _section(s, sc: Scene, ids: dict[str, str], blocks: dict[str, Node | None]) -> list[str]:
    """A power section as its pair of lines: ``src → dst`` (positive power) and back, each
    beside the line of centres on its own left, labelled outside the pair."""
    a, b = sc.pos[s.src], sc.pos[s.dst]
    ia, ib = ids[s.src], ids[s.dst]
    theta = math.degrees(math.atan2(b[1] - a[1], b[0] - a[0]))
    same_column = abs(a[0] - b[0]) < 1e-9
    bend = ""
    if same_column and abs(a[1] - b[1]) > 1.6 * 1.5:  # not neighbours: around the blocks between
        bend = " to[bend left=28] "
    strip = sc.strip
    local = [e[len(strip):] if strip and e.startswith(strip) else e for e in (s.src, s.dst)]
    default = s.name in (f"{s.src}->{s.dst}", f"{strip}{local[0]}->{local[1]}")
    fwd = _state_tex(blocks.get(s.src), strip) if s.src not in sc.ports else None
    back = _state_tex(blocks.get(s.dst), strip) if s.dst not in sc.ports else None
    up = [f"${fwd}$"] if fwd else []
    to_port = s.src in sc.ports or s.dst in sc.ports  # the port's box says what it joins
    if sc.boxes or not (default or to_port):
        up.append(_text(s.name))
    seg = (bend or " -- ").rstrip()
    out = []
    for (i, j, angle), text in (((ia, ib, theta), "~".join(up)),
                                ((ib, ia, theta + 180), f"${back}$" if back else "")):
        # each line beside the line of centres, on its own left (a bent line bulges there)
        left = (-math.sin(math.radians(angle)), math.cos(math.radians(angle)))
        sx, sy = (round(v * _GAP, 2) + 0.0 for v in left)  # + 0.0: no "-0.00"
        shift = "" if bend else rf", transform canvas={{shift={{({sx:.2f}pt,{sy:.2f}pt)}}}}"
        label = ""
        if text:
            # the label outside the pair: above or below in the frame of the sloped text,
            # which is turned upright (angle in (-90, 90])
            up_angle = math.radians((angle + 90) % 180 - 90 + 90)
            side = "above" if left[0] * math.cos(up_angle) + left[1] * math.sin(up_angle) > 0 \
                else "below"
            label = rf" node[pog label, midway, {side}, sloped] {{{text}}}"
        out.append(rf"\draw[pog line{shift}] ({i}){seg}{label} ({j});")
    return out
