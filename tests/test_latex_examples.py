"""Every shipped example's LaTeX, as ``pog derive EXAMPLE --format latex --standalone``
writes it, compiles with a real TeX engine and fits the page."""

from __future__ import annotations

import io
import re
import shutil
import subprocess

import pytest

from pog.cli import main
from pog.io import examples

PDFLATEX = shutil.which("pdflatex")
needs_tex = pytest.mark.skipif(PDFLATEX is None, reason="no TeX engine: pdflatex is not on "
                               "PATH (Debian: apt-get install texlive-latex-base "
                               "texlive-latex-recommended)")


@needs_tex
@pytest.mark.parametrize("name", sorted(examples()))
def test_derive_latex_standalone_compiles(name, tmp_path):
    out, err = io.StringIO(), io.StringIO()
    code = main(["derive", name, "--format", "latex", "--standalone"], stdout=out, stderr=err)
    assert code == 0, err.getvalue()
    tex = out.getvalue()
    assert tex.startswith(r"\documentclass") and max(map(len, tex.splitlines())) <= 100
    (tmp_path / f"{name}.tex").write_text(tex, encoding="utf-8")
    run = subprocess.run([PDFLATEX, "-interaction=nonstopmode", "-halt-on-error",
                          f"{name}.tex"], cwd=tmp_path, capture_output=True, text=True,
                         timeout=180)
    assert run.returncode == 0, run.stdout[-3000:]
    assert (tmp_path / f"{name}.pdf").stat().st_size > 1000
    log = (tmp_path / f"{name}.log").read_text(encoding="latin-1")
    over = [float(v) for v in re.findall(r"Overfull \\hbox \(([0-9.]+)pt too wide\)", log)]
    assert max(over, default=0.0) < 10.0, re.findall(r"Overfull \\hbox.*", log)[:3]
