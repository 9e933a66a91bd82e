"""Compiling LaTeX in the tests with a real TeX engine (shared by the LaTeX and TikZ tests)."""

from __future__ import annotations

import pathlib
import re
import shutil
import subprocess

import pytest

PDFLATEX = shutil.which("pdflatex")
needs_tex = pytest.mark.skipif(PDFLATEX is None, reason="no TeX engine: pdflatex is not on "
                               "PATH (Debian: apt-get install texlive-latex-base "
                               "texlive-latex-recommended texlive-pictures)")


def compile_tex(tmp_path: pathlib.Path, tex: str, name: str, *,
                overfull: float | None = 10.0) -> str:
    """Compile ``tex`` as ``name.tex`` in ``tmp_path``; fail with the end of pdflatex's output
    if it does not compile, or if a line sticks out of the page by ``overfull`` points or
    more. Returns the log."""
    (tmp_path / f"{name}.tex").write_text(tex, encoding="utf-8")
    run = subprocess.run([PDFLATEX or "pdflatex", "-interaction=nonstopmode",
                          "-halt-on-error", f"{name}.tex"], cwd=tmp_path, capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 0, run.stdout[-3000:]
    assert (tmp_path / f"{name}.pdf").stat().st_size > 1000
    log = (tmp_path / f"{name}.log").read_text(encoding="latin-1")
    if overfull is not None:
        over = [float(v) for v in re.findall(r"Overfull \\hbox \(([0-9.]+)pt too wide\)", log)]
        assert max(over, default=0.0) < overfull, re.findall(r"Overfull \\hbox.*", log)[:3]
    return log
