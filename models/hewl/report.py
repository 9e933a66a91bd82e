"""``hewl report``: one document with every subsystem's equations, the reductions, the
energy management and controllers (eqs. (7)-(11)), the parameter table (Table I and the notes' values) and, if given, the figures of a run.

It writes ``report.tex`` (a standard ``article``: compile with ``pdflatex report.tex``) and
``report.md`` (Markdown with the same equations as LaTeX blocks).
"""

from __future__ import annotations

import json
import os
import pathlib
import shutil

from pog.export.latex import wrap
from pog.io import atomic_path, atomic_write, provenance
from pog.progress import new_bar

from .equations import TITLES, controllers_latex, subsystem_latex
from .params import table
from .postprocess import provenance_md
from .subsystems import subsystem_model

__all__ = ["write_report", "SECTIONS"]

#: (title, subsystem, reduced)
SECTIONS = tuple((TITLES[(name, reduced)], name, reduced) for name, reduced in (
    ("pmsm", False), ("storage", False), ("planetary", False), ("planetary", True),
    ("transmission", False), ("transmission", True)))

#: rows of one parameter table
_TABLE_ROWS = 40

#: what a verbatim block may not hold (pdflatex's default fonts have no such glyph)
_ASCII = {"→": "->", "≥": ">=", "≤": "<=", "−": "-", "×": "x", "µ": "u", "ᵀ": "^T",
          "∥": "||", "·": "*", "½": "1/2", "ω": "w", "θ": "theta", "≈": "~"}


def _ascii(text: str) -> str:
    """``text`` for a ``verbatim`` block: the report's arrows and signs in ASCII, and any
    other character outside ASCII as ``?``."""
    for a, b in _ASCII.items():
        text = text.replace(a, b)
    return text.encode("ascii", "replace").decode()


def _tex_escape(text: str) -> str:
    for a, b in (("\\", r"\textbackslash{}"), ("&", r"\&"), ("%", r"\%"), ("$", r"\$"),
                 ("#", r"\#"), ("_", r"\_"), ("{", r"\{"), ("}", r"\}"), ("^", r"\^{}"),
                 ("~", r"\~{}"), ("µ", r"$\mu$"), ("→", r"$\to$"), ("≥", r"$\ge$"),
                 ("≤", r"$\le$"), ("∥", r"$\parallel$"), ("−", "-"), ("·", r"$\cdot$")):
        text = text.replace(a, b)
    return text


def _diagrams(out: pathlib.Path, tex: list[str], md: list[str]) -> list[pathlib.Path]:
    """The plant's POG diagram at subsystem depth, the planetary set and the transmission
    (Fig. 5) in detail: TikZ pictures in ``report.tex`` (:func:`pog.export.to_tikz`), PNG
    files (``plant.png``, ``planetary.png``, ``transmission.png``) for ``report.md``."""
    from pog.export import to_tikz
    from pog.export.draw import draw

    from .plant import plant_graph

    g = plant_graph()
    files = []
    tex.append(r"\section{POG diagrams}")
    md += ["## POG diagrams", ""]
    for name, options, caption in (
            ("plant.png", {"depth": 1}, "the plant, one box per subsystem with its ports"),
            ("planetary.png", {"subsystem": "pg"}, "the planetary gear set in detail"),
            ("transmission.png", {"subsystem": "tr"},
             "the transmission and vehicle in detail (Fig. 5)")):
        with atomic_path(out / name, suffix=".png") as tmp:
            draw(g, tmp, **options)
        files.append(out / name)
        tex.append(r"\begin{center}\resizebox{\linewidth}{!}{%")
        tex.append(to_tikz(g, **options).rstrip() + "}\\")
        tex.append(rf"{_tex_escape(caption)}\end{{center}}")
        md.append(f"![{caption}]({name})")
    return files


def write_report(out: str | os.PathLike, *, figures: str | os.PathLike | None = None
                 ) -> list[pathlib.Path]:
    """Write ``report.tex`` and ``report.md`` (and copy ``fig7-9.png`` from ``figures``),
    each ending with the provenance of the report (:func:`pog.io.provenance`)."""
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tex = [r"\documentclass{article}", r"\usepackage[margin=2cm]{geometry}",
           r"\usepackage{amsmath,amssymb}", r"\usepackage{graphicx}", r"\usepackage{tikz}",
           r"\begin{document}",
           r"\title{The power-split hybrid electric wheel loader: POG models}",
           r"\date{}", r"\maketitle"]
    md = ["# The power-split hybrid electric wheel loader: POG models", ""]
    bar = new_bar(len(SECTIONS) + 2, "report", unit="section")
    for title, name, reduced in SECTIONS:
        bar.set_postfix_str(name)
        model = subsystem_model(name, reduced=reduced)
        body = subsystem_latex(name, reduced=reduced)
        tex += [rf"\section{{{_tex_escape(title)}}}", body]
        md += [f"## {title}", "", f"`hewl equations {name}{' --reduced' if reduced else ''}`",
               ""]
        report = getattr(model, "report", None)
        if report is not None:
            tex += [r"\begin{verbatim}", _ascii(str(report)), r"\end{verbatim}"]
            md += ["```", str(report), "```", ""]
        md += ["```latex", body.strip(), "```", ""]
        bar.update()
    bar.set_postfix_str("control")
    title = TITLES[("control", False)]
    body = controllers_latex()
    tex += [rf"\section{{{_tex_escape(title)}}}", body]
    md += [f"## {title}", "", "`hewl equations control`", "", "```latex", body.strip(), "```",
           ""]
    bar.update()
    bar.set_postfix_str("diagrams")
    written = [*_diagrams(out, tex, md)]
    bar.update()
    bar.close()
    tex.append(r"\section{Parameters}")
    md += ["## Parameters", "", "| name | value | unit | source | meaning |",
           "|---|---|---|---|---|"]
    rows = table()
    for start in range(0, len(rows), _TABLE_ROWS):  # a tabular does not break across pages
        tex.append(r"{\small\begin{tabular}{lllp{0.16\linewidth}p{0.42\linewidth}}\hline")
        tex.append(r"name & value & unit & source & meaning \\ \hline")
        tex += [" & ".join(_tex_escape(c) for c in row) + r" \\"
                for row in rows[start:start + _TABLE_ROWS]]
        tex.append(r"\hline\end{tabular}}\par\medskip")
    md += ["| " + " | ".join(row) + " |" for row in rows]
    if figures is not None:
        src = pathlib.Path(figures)
        tex.append(r"\section{Simulation}")
        md += ["", "## Simulation", ""]
        for fig in ("fig7.png", "fig8.png", "fig9.png"):
            if (src / fig).exists():
                shutil.copyfile(src / fig, out / fig)
                written.append(out / fig)
                tex.append(rf"\includegraphics[width=0.9\linewidth]{{{fig}}}\par")
                md.append(f"![{fig}]({fig})")
    rec = provenance(figures=str(figures) if figures is not None else None)
    md += ["", "## Provenance", "", provenance_md(rec)]
    tex += [r"\section*{Provenance}", r"\begin{verbatim}",
            json.dumps(rec, indent=1), r"\end{verbatim}"]
    tex.append(r"\end{document}")
    for name, lines in (("report.tex", [wrap("\n".join(tex))]), ("report.md", md)):
        written.append(atomic_write(out / name, "\n".join(lines) + "\n"))
    return written
