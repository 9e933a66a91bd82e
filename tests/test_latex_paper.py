"""LaTeX for papers: the reference paper's equations from the HEWL graphs, read back.

The reduced planetary set's LaTeX is parsed back with sympy's LaTeX parser and compared
with the paper's eqs. (3)-(5) and with the numbers of the notes (§4); symbols are mapped
as papers write them; every line fits a page; with a TeX engine the documents compile.
"""

from __future__ import annotations

import re
import shutil

import pytest
import sympy as sp
from texcompile import compile_tex, needs_tex

import pog
from pog.export import latex_expression

hewl = pytest.importorskip("hewl")
from hewl.equations import subsystem_latex  # noqa: E402
from hewl.subsystems import SUBSYSTEMS, subsystem_model  # noqa: E402


@pytest.fixture(scope="module")
def reduced():
    return subsystem_model("planetary", reduced=True)


@pytest.fixture(scope="module")
def reduced_tex():
    return subsystem_latex("planetary", reduced=True)


def _parse(tex: str) -> sp.Expr:
    parse_latex = pytest.importorskip("sympy.parsing.latex").parse_latex
    pytest.importorskip("antlr4")
    return parse_latex(tex)


def _names(model) -> dict[sp.Symbol, sp.Basic]:
    """The parser's symbol for each symbol of the model (parsed from its own LaTeX)."""
    out = {}
    for p in model.parameters.values():
        out[_parse(latex_expression(model, p.symbol))] = p.symbol
    for s in model.inputs:
        out[_parse(latex_expression(model, s))] = s
    return out


def _definitions(tex: str) -> dict[str, str]:
    """``name &= expression`` (with its ``&\\quad`` continuation lines) of the align blocks."""
    defs: dict[str, str] = {}
    for block in re.findall(r"\\begin\{align\*\}(.*?)\\end\{align\*\}", tex, re.S):
        last = None
        for line in block.replace("\n", " ").split(r"\\"):
            line = line.strip()
            m = re.match(r"^(\\ell_\{\d+\}|[a-z]_\{\d+\})\s*&=\s*(.*)$", line)
            if m:
                last = m.group(1)
                defs[last] = m.group(2)
            elif line.startswith(r"&\quad") and last:
                defs[last] += " " + line[len(r"&\quad"):]
    return defs


def _matrix(tex: str, symbol: str) -> list[list[str]]:
    start = re.search(re.escape(symbol) + r" = (\{\\[a-z]+\{\\[a-z]+\}\{[0-9.pt]+\}\s*)*"
                      r"\\left\[", tex).start()
    body = tex[start:tex.index(r"\end{array}", start)]
    body = body[body.index("}", body.index(r"\begin{array}") + 13) + 1:]
    rows = [r.replace(r"\hline", "").strip() for r in body.split(r"\\")]
    return [[c.strip() for c in r.split("&")] for r in rows if r]


def _read_back(tex: str, symbol: str, model) -> sp.Matrix:
    defs = _definitions(tex)
    names = _names(model)
    grid = _matrix(tex, symbol)
    return sp.Matrix([[_parse(defs.get(c, c)).xreplace(names) for c in row] for row in grid])


def test_reduced_planetary_latex_reads_back_as_L1_A1_B1(reduced, reduced_tex):
    for symbol, M in ((r"\mathbf{L}_{1}", reduced.L), (r"\mathbf{A}_{1}", reduced.A),
                      (r"\mathbf{B}_{1}", reduced.B)):
        back = _read_back(reduced_tex, symbol, reduced)
        assert back.shape == M.shape
        assert sp.simplify(back - sp.Matrix(M)) == sp.zeros(*M.shape), symbol
    # and, with Table I's values (r_c = 7.6 cm), the numbers of the notes (§4)
    L1 = _read_back(reduced_tex, r"\mathbf{L}_{1}", reduced).xreplace(reduced.values())
    expected = [[2.94037, -2.09617], [-2.09617, 4.06510]]
    for i in range(2):
        for j in range(2):
            assert float(L1[i, j]) == pytest.approx(expected[i][j], abs=2e-5)
    # eq. (4): L1, A1 as 2x2 matrices of named entries (the paper's J_1, J_3, J_2, b_1...)
    assert _matrix(reduced_tex, r"\mathbf{L}_{1}") == [[r"\ell_{11}", r"\ell_{12}"],
                                                        [r"\ell_{12}", r"\ell_{22}"]]


def test_reduced_planetary_shows_eq_3_with_Q1_and_eq_5(reduced, reduced_tex):
    tex = reduced_tex
    assert r"\mathbf{T}_{1} = \left[\begin{array}{c}" in tex and r"\mathbf{Q}_{1}" in tex
    assert r"\tag{3}" in tex and r"\tag{4}" in tex and r"\tag{5}" in tex
    # Q1 of eq. (3) (notes §1: the columns of w = Q1 [w_c; w_r])
    r = {n: reduced.parameters[n].symbol for n in ("r_c", "r_p", "r_s", "r_r1", "r_r2",
                                                    "r_a1", "r_a2", "r_m")}
    paper_Q1 = sp.Matrix([
        [1, 0], [-r["r_c"] / r["r_p"], r["r_r1"] / r["r_p"]],
        [2 * r["r_c"] / r["r_s"], -r["r_r1"] / r["r_s"]], [0, 1], [0, -r["r_r2"] / r["r_a1"]],
        [0, r["r_a2"] * r["r_r2"] / (r["r_a1"] * r["r_m"])]])
    Q1 = _read_back(tex, r"\mathbf{Q}_{1}", reduced)
    assert sp.simplify(Q1 - paper_Q1) == sp.zeros(6, 2)
    # no time-varying T1: no -T1^T L dT1/dt term
    assert r"\dot{\mathbf{T}}_{1}" not in tex
    # eq. (5): T_c + 2 r_c/r_s T_s = 0, -r_r1/r_s T_s + T_r + r_a2 r_r2/(r_a1 r_m) T_m = 0
    eq5 = tex[tex.rindex(r"\begin{equation}"):tex.index(r"\tag{5}")]
    eq5 = eq5[len(r"\begin{equation}"):].replace("\n", " ")
    sides = [s.strip() for s in eq5.split(r", \qquad")]
    assert len(sides) == 2
    names = _names(reduced)
    T = {n: reduced.inputs[[str(u) for u in reduced.inputs].index(n)]
         for n in ("T_c", "T_s", "T_r", "T_m")}
    paper = [T["T_c"] + 2 * r["r_c"] / r["r_s"] * T["T_s"],
             -r["r_r1"] / r["r_s"] * T["T_s"] + T["T_r"]
             + r["r_a2"] * r["r_r2"] / (r["r_a1"] * r["r_m"]) * T["T_m"]]
    for side, want in zip(sides, paper):
        lhs = _parse(side.replace("= 0", "").strip()).xreplace(names)
        assert sp.simplify(lhs - want) == 0


def test_symbols_as_papers_write_them(reduced_tex):
    assert r"\omega_{c}" in reduced_tex and r"\omega_{r}" in reduced_tex
    assert "w_{c}" not in reduced_tex
    # state meaning is the variable, with its unit; no "state of reduced_1"
    assert r"$\omega_{c}$ & angular velocity of body c" in reduced_tex
    assert "reduced\\_1" not in reduced_tex and r"$\mathrm{rad/s}$ & state" in reduced_tex


def test_time_varying_T1_shows_the_rate_term():
    tex = subsystem_latex("transmission", reduced=True)
    assert (r"\mathbf{A}_{1} = \mathbf{T}_{1}^{\top}\mathbf{A}\,\mathbf{T}_{1} -"
            in tex.replace("\n", " "))
    # w2 = r(t) w1: the rigid model has -J_2 r r' w1 (pog primer)
    assert r"- J_{t} R_{q}(t) \dot{R}_{q}(t)" in tex


def test_latex_override_in_python_and_model_file(tmp_path):
    g = pog.Graph("m")
    g.parameter("J_m", 1e-3, latex=r"J_{\mathrm{rot}}")
    g.add(pog.EffortSource("T", input="T_m"),
          pog.Inertia("J", "J_m", state="w", latex=r"\Omega"), pog.Damper("b", "b_m"))
    g.chain("T", "J", "b")
    tex = pog.derive(g).to_latex()
    assert r"J_{\mathrm{rot}} & 0" not in tex and r"J_{\mathrm{rot}}" in tex
    assert r"\Omega" in tex and r"\omega" not in tex.split("begin{tabular}")[0]
    with pytest.raises(pog.ModelError, match="one text per state"):
        pog.Inertia("J2", "J_m", state="w2", latex=["a", "b"])
    f = tmp_path / "m.toml"
    f.write_text('[model]\nname = "m"\n[parameters]\nJ_m = {value = 1e-3, latex = '
                 '"J_{\\\\mathrm{rot}}"}\nb_m = 1e-4\n[nodes]\n'
                 'T = {type = "effort_source", input = "T_m"}\n'
                 'J = {type = "inertia", J = "J_m", state = "w", latex = "\\\\Omega"}\n'
                 'b = {type = "damper", b = "b_m"}\n'
                 '[[sections]]\nfrom = "T"\nto = "J"\n[[sections]]\nfrom = "J"\nto = "b"\n',
                 encoding="utf-8")
    tex2 = pog.derive(pog.load_model(f)).to_latex()
    assert r"\Omega" in tex2 and r"J_{\mathrm{rot}}" in tex2


@pytest.mark.parametrize("name", SUBSYSTEMS)
def test_every_subsystem_fits_a_page(name):
    for reduced in (False, True):
        tex = subsystem_latex(name, reduced=reduced)
        long = [line for line in tex.splitlines() if len(line) > 100]
        assert not long, long[:1]


def test_report_tex_has_no_unicode_in_verbatim(hewl_report):
    """Regression: ``report.tex`` put "→" inside a verbatim block, which pdflatex rejects."""
    folder, _ = hewl_report
    tex = (folder / "report.tex").read_text(encoding="utf-8")
    for block in re.findall(r"\\begin\{verbatim\}(.*?)\\end\{verbatim\}", tex, re.S):
        assert block.isascii(), [c for c in block if not c.isascii()][:3]
    assert max(len(line) for line in tex.splitlines()) <= 100


def _compile(tmp_path, tex: str, name: str) -> None:
    compile_tex(tmp_path, tex, name)


@needs_tex
@pytest.mark.parametrize("name", SUBSYSTEMS)
def test_hewl_equations_compile(name, tmp_path):
    for reduced in (False, True):
        _compile(tmp_path, subsystem_latex(name, reduced=reduced, standalone=True),
                 f"{name}{'_reduced' if reduced else ''}")


@needs_tex
def test_hewl_report_compiles(tmp_path, hewl_report):
    # the session's report, copied: the LaTeX build writes beside it
    shutil.copytree(hewl_report[0], tmp_path, dirs_exist_ok=True)
    _compile(tmp_path, (tmp_path / "report.tex").read_text(encoding="utf-8"), "report")
    assert (tmp_path / "report.pdf").stat().st_size > 10_000


def test_draw_the_plant_by_subsystem(tmp_path):
    """The whole plant at subsystem depth: one box per subsystem, the sections between
    them as arrows; one subsystem in detail with what it joins outside as ports."""
    from hewl.plant import plant_graph
    from pog.export.draw import draw
    from pog.export.drawgroups import grouped_layout, summary_graph

    g = plant_graph()
    nodes, links, boxes = summary_graph(g)
    assert set(boxes) == {"em1", "em2", "pg", "st", "tr"}
    assert "ports: " in boxes["pg"]["label"] and "r" in boxes["pg"]["label"].split("ports: ")[1]
    crossing = [s for s in g.sections if s.src.split(".")[0] != s.dst.split(".")[0]]
    assert sum(len(ln.name.split(", ")) for ln in links) == len(crossing)
    fig = draw(g, tmp_path / "plant.png", depth=1)
    assert (tmp_path / "plant.png").stat().st_size > 10_000 and fig is not None
    # every subsystem framed, and no two frames overlap
    from pog.export.draw import layered

    pos, frames = grouped_layout(g, layered)
    assert {f[0] for f in frames} == set(boxes)
    for a in frames:
        for b in frames:
            if a is not b:
                apart = a[3] <= b[1] or b[3] <= a[1] or a[4] <= b[2] or b[4] <= a[2]
                assert apart, (a[0], b[0])
    for name, x0, y0, x1, y1 in frames:
        for block, (x, y) in pos.items():
            if block.startswith(name + "."):
                assert x0 < x < x1 and y0 < y < y1
    draw(g, tmp_path / "em2.svg", subsystem="em2")
    assert (tmp_path / "em2.svg").exists()
    with pytest.raises(pog.ModelError, match="no subsystem 'em3'"):
        draw(g, subsystem="em3")
    with pytest.raises(pog.ModelError, match="depth"):
        draw(g, depth=0)
