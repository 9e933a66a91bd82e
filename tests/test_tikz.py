"""POG block diagrams as TikZ: the picture holds every block at the layout's place and every
section as a pair of lines; it compiles with pdflatex for every shipped example and for the
HEWL plant, whole at subsystem depth and one subsystem in detail."""

from __future__ import annotations

import io
import re

import pytest
from texcompile import compile_tex, needs_tex

import pog
from pog.cli import main
from pog.export import to_tikz
from pog.export.draw import scene
from pog.export.tikz import UNIT_CM
from pog.io import example_path, examples

EXAMPLES = sorted(examples())
_NODE = re.compile(r"\\node\[pog (\w+)\] \((n\d+)\) at \((-?[\d.]+),(-?[\d.]+)\)")


def cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = main(list(argv), stdout=out, stderr=err)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def plant():
    hewl_plant = pytest.importorskip("hewl.plant")
    return hewl_plant.plant_graph()


@pytest.mark.parametrize("name", EXAMPLES)
def test_every_block_at_the_drawings_place_and_every_section_two_lines(name):
    g = pog.load_model(example_path(name))
    tex = to_tikz(g)
    nodes = _NODE.findall(tex)
    assert sorted(r for r, *_ in nodes) == sorted(b.role for b in g.blocks)
    # the same layout as the PNG/SVG drawing, in the same order
    pos = scene(g).pos
    for (_, _, x, y), b in zip(nodes, g.blocks):
        assert (float(x), float(y)) == pytest.approx(pos[b.name], abs=1e-3)
    # a power section is a pair of lines: one each way
    assert tex.count(r"\draw[pog line") == 2 * len(g.sections)
    ids = {b.name: nid for (_, nid, _, _), b in zip(nodes, g.blocks)}
    for s in g.sections:
        a, b = ids[s.src], ids[s.dst]
        for one, other in ((a, b), (b, a)):
            assert re.search(rf"\\draw\[pog line[^]]*\] \({one}\) "
                             rf"(--|to\[bend left=\d+\])( node[^;]*)? \({other}\);", tex)


def test_stores_are_integrators_and_connections_carry_their_gain_both_ways():
    g = pog.load_model(example_path("dc_motor"))
    tex = to_tikz(g)
    # L_a di/dt: the integrator 1/(L_a s); J_m: 1/(J_m s); the gyrator K_t on both lines
    assert r"\frac{1}{L_{a}\,s}" in tex
    assert r"\frac{1}{J_{m}\,s}" in tex
    assert re.search(r"\{\$K_\{t\}\$\\\\\[3pt\]\$K_\{t\}\$\}", tex)
    # the current I_a labels the lines leaving the inductor
    assert tex.count("$I_{a}$") >= 2


def test_a_spring_is_its_stiffness_over_s():
    """Regression: a spring's stiffness (a 1x1 matrix) was too long as a matrix and fell
    back to a made-up name ``K_{shaft}``."""
    tex = to_tikz(pog.load_model(example_path("two_inertia_shaft")))
    assert r"{\displaystyle\frac{K_{s}}{s}}" in tex
    assert r"\mathbf{K}" not in tex


@needs_tex
@pytest.mark.parametrize("name", EXAMPLES)
def test_every_example_compiles_with_only_tikz(tmp_path, name):
    g = pog.load_model(example_path(name))
    doc = ("\\documentclass{article}\n\\usepackage{tikz}\n\\begin{document}\n"
           + to_tikz(g) + "\\end{document}\n")
    compile_tex(tmp_path, doc, name)
    compile_tex(tmp_path, to_tikz(g, standalone=True), name + "_standalone")


@needs_tex
def test_the_plant_by_subsystem_compiles(plant, tmp_path):
    tex = to_tikz(plant, depth=1, standalone=True)
    boxes = [n for n in _NODE.findall(tex)]
    assert len(boxes) < len(plant.blocks) / 4
    assert tex.count(r"\node[pog box,") == 5  # em2, em1, st, pg, tr
    compile_tex(tmp_path, tex, "plant")
    detail = to_tikz(plant, subsystem="pg", standalone=True)
    # the subsystem's own symbols without their scope; what it joins outside as ports
    assert "^{(pg)}" not in detail and r"\node[pog port]" in detail
    compile_tex(tmp_path, detail, "pg")


def test_the_standalone_page_holds_the_picture():
    g = pog.load_model(example_path("planetary_elastic"))
    tex = to_tikz(g, standalone=True)
    m = re.search(r"paperwidth=([\d.]+)cm,paperheight=([\d.]+)cm", tex)
    xs = [float(x) for *_, x, _ in _NODE.findall(tex)]
    ys = [float(y) for *_, y in _NODE.findall(tex)]
    assert float(m[1]) > (max(xs) - min(xs)) * UNIT_CM + 2.4
    assert float(m[2]) > (max(ys) - min(ys)) * UNIT_CM + 1.4
    assert tex.startswith(r"\documentclass") and tex.rstrip().endswith(r"\end{document}")


def test_options_are_checked_as_draw_checks_them(plant):
    with pytest.raises(pog.ModelError, match="no subsystem 'pgg'.*pg"):
        to_tikz(plant, subsystem="pgg")
    with pytest.raises(pog.ModelError, match="depth must be a positive integer"):
        to_tikz(plant, depth=0)
    with pytest.raises(pog.ModelError, match="to_tikz\\(\\) takes a pog.Graph"):
        to_tikz("dc_motor")


def test_draw_command_writes_tikz(tmp_path):
    code, out, err = cli("draw", "dc_motor", "--format", "tikz")
    assert code == 0, err
    assert out.startswith("% POG block diagram") and r"\begin{tikzpicture}" in out
    target = tmp_path / "dc.tex"
    code, out, err = cli("draw", "dc_motor", "--format", "tikz", "--standalone", "-o",
                         str(target))
    assert code == 0, err
    assert target.read_text().startswith(r"\documentclass")
    code, _, err = cli("draw", "dc_motor", "--format", "tikz", "-o", str(target))
    assert code == 2 and "exists" in err and err.count("\n") == 1


@pytest.mark.parametrize("argv, message", [
    (("draw", "dc_motor", "--standalone", "-o", "x.png"), "--standalone applies to --format tikz"),
    (("draw", "dc_motor"), "draw needs --out"),
    (("draw", "dc_motor", "--format", "png", "-o", "x.svg"), "--format png writes a .png"),
    (("draw", "dc_motor", "--format", "tikz", "--show-values"), "--show-values applies"),
])
def test_draw_command_refuses_mixed_options(argv, message, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = cli(*argv)
    assert code == 2 and message in err and err.count("\n") == 1
    assert not list(tmp_path.iterdir())
