"""Every shipped example's LaTeX, as ``pog derive EXAMPLE --format latex --standalone``
writes it, compiles with a real TeX engine and fits the page."""

from __future__ import annotations

import io

import pytest
from texcompile import compile_tex, needs_tex

from pog.cli import main
from pog.io import examples


@needs_tex
@pytest.mark.parametrize("name", sorted(examples()))
def test_derive_latex_standalone_compiles(name, tmp_path):
    out, err = io.StringIO(), io.StringIO()
    code = main(["derive", name, "--format", "latex", "--standalone"], stdout=out, stderr=err)
    assert code == 0, err.getvalue()
    tex = out.getvalue()
    assert tex.startswith(r"\documentclass") and max(map(len, tex.splitlines())) <= 100
    compile_tex(tmp_path, tex, name)
