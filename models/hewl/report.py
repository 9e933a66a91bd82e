"""``hewl report``: one document with every subsystem's equations, the reductions, the
parameter table (Table I and the notes' values) and, if given, the figures of a run.

It writes ``report.tex`` (a standard ``article``: compile with ``pdflatex report.tex``) and
``report.md`` (Markdown with the same equations as LaTeX blocks).
"""

from __future__ import annotations

import json
import os
import pathlib
import shutil

from pog.io import atomic_write, provenance

from .params import table
from .postprocess import provenance_md
from .subsystems import subsystem_model

__all__ = ["write_report", "SECTIONS"]

#: (title, subsystem, reduced)
SECTIONS = (
    ("PMSM (EM1, EM2), Sec. II-A", "pmsm", False),
    ("Supercapacitor, DC/DC converter and DC bus, eq. (1)", "storage", False),
    ("Planetary gear set, elastic: eq. (2)", "planetary", False),
    ("Planetary gear set, rigid: eqs. (3)-(4)", "planetary", True),
    ("Transmission and vehicle, Fig. 5", "transmission", False),
    ("Transmission with a rigid gearbox", "transmission", True),
)


def _tex_escape(text: str) -> str:
    for a, b in (("\\", r"\textbackslash{}"), ("&", r"\&"), ("%", r"\%"), ("$", r"\$"),
                 ("#", r"\#"), ("_", r"\_"), ("{", r"\{"), ("}", r"\}"), ("^", r"\^{}"),
                 ("~", r"\~{}"), ("µ", r"$\mu$"), ("→", r"$\to$"), ("≥", r"$\ge$"),
                 ("≤", r"$\le$"), ("∥", r"$\parallel$"), ("−", "-"), ("·", r"$\cdot$")):
        text = text.replace(a, b)
    return text


def write_report(out: str | os.PathLike, *, figures: str | os.PathLike | None = None
                 ) -> list[pathlib.Path]:
    """Write ``report.tex`` and ``report.md`` (and copy ``fig7-9.png`` from ``figures``),
    each ending with the provenance of the report (:func:`pog.io.provenance`)."""
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tex = [r"\documentclass{article}", r"\usepackage[margin=2cm,landscape]{geometry}",
           r"\usepackage{graphicx}", r"\begin{document}",
           r"\title{The power-split hybrid electric wheel loader: POG models}",
           r"\date{}", r"\maketitle"]
    md = ["# The power-split hybrid electric wheel loader: POG models", ""]
    for title, name, reduced in SECTIONS:
        model = subsystem_model(name, reduced=reduced)
        body = model.to_latex()
        tex += [rf"\section{{{_tex_escape(title)}}}", body]
        md += [f"## {title}", "", f"`hewl equations {name}{' --reduced' if reduced else ''}`",
               ""]
        report = getattr(model, "report", None)
        if report is not None:
            tex += [r"\begin{verbatim}", str(report), r"\end{verbatim}"]
            md += ["```", str(report), "```", ""]
        md += ["```latex", body.strip(), "```", ""]
    tex.append(r"\section{Parameters}")
    tex.append(r"{\small\begin{tabular}{lllll}\hline")
    tex.append(r"name & value & unit & source & meaning \\ \hline")
    md += ["## Parameters", "", "| name | value | unit | source | meaning |",
           "|---|---|---|---|---|"]
    for row in table():
        tex.append(" & ".join(_tex_escape(c) for c in row) + r" \\")
        md.append("| " + " | ".join(row) + " |")
    tex.append(r"\hline\end{tabular}}")
    written = []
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
    for name, lines in (("report.tex", tex), ("report.md", md)):
        written.append(atomic_write(out / name, "\n".join(lines) + "\n"))
    return written
