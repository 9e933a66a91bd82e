"""The controllers as equations: each control block writes its own law in LaTeX, and the
HEWL's rule (7) and controllers (8)-(11), written from the closed loop's blocks, read back
(sympy's LaTeX parser) as the paper writes them and as the blocks simulate them."""

from __future__ import annotations

import re

import pytest
import sympy as sp
from texcompile import compile_tex, needs_tex

from pog.blocks import (PI, Constant, Expression, FirstOrderLag, Gain, Lookup1D, Saturation,
                        StateMachine, Sum)
from pog.errors import SignalError

hewl = pytest.importorskip("hewl")
from hewl.equations import CONTROL_NAMES, controllers_latex  # noqa: E402

S = sp.Symbol("s")


def parse(tex: str) -> sp.Expr:
    parse_latex = pytest.importorskip("sympy.parsing.latex").parse_latex
    pytest.importorskip("antlr4")
    expr = parse_latex(tex)
    # the parser reads max(...) as an unknown function and R_q(t) as a function of t
    return expr.replace(lambda e: isinstance(e, sp.Function) and e.func.__name__ == "max",
                        lambda e: sp.Max(*e.args))


def equations(tex: str) -> dict[str, tuple[str, str]]:
    """tag → (left, right) of the numbered equations."""
    out = {}
    for body in re.findall(r"\\begin\{equation\}\n(.*?)\n\\end\{equation\}", tex, re.S):
        body = body.replace("\n", " ")
        tag = re.search(r"\\tag\{(\d+)\}", body)[1]
        lhs, rhs = body.split(" = ", 1)
        out[tag] = (lhs.strip(), re.sub(r"\\tag\{\d+\}", "", rhs).strip())
    return out


@pytest.fixture(scope="module")
def tex():
    return controllers_latex()


class _Ctx:
    """What a block's equations ask of the loop, with symbols for its parameters."""

    def __init__(self):
        self.derivatives = {}

    def param(self, arg, value):
        return sp.Symbol(arg)

    def state_symbol(self, local):
        return sp.Symbol(local)

    def state(self, local, derivative):
        self.derivatives[local] = derivative


def pi_transfer(block: PI) -> sp.Expr:
    """The unsaturated PI's law in Laplace form, from its own equations: I = İ/s."""
    e = sp.Symbol("e")
    ctx = _Ctx()
    u, _ = block.equations([e, sp.Integer(0)], ctx)
    integral = sp.Symbol("I")
    law = sp.solve(sp.Eq(integral, ctx.derivatives["I"] / S), integral)[0]
    return sp.simplify(u.xreplace({integral: law}) / e)


# the paper's (8), (9), (11) as it prints them (speeds written w, as in the paper)
PAPER = {
    "8": r"\left(\frac{K_{P_{ice}} + K_{P_{ice}} K_{I_{ice}} s}{K_{I_{ice}} s}\right) "
         r"\left(w_{ice_{des}} - w_{ice}\right)",
    "9": r"\left(\frac{K_{P_{2}} + K_{P_{2}} K_{I_{2}} s}{K_{I_{2}} s}\right) "
         r"\left(T_{ice} - T_{ice_{des}}\right)",
    "11": r"\left(\frac{K_{P_{1}} + K_{P_{1}} K_{I_{1}} s}{K_{I_{1}} s}\right) "
          r"\left(w_{EM1_{des}} - w_{EM1}\right)",
}


@pytest.mark.parametrize("tag", ["8", "9", "11"])
def test_the_pi_controllers_read_back_as_the_paper_writes_them(tex, tag):
    lhs, rhs = equations(tex)[tag]
    ours = parse(rhs.replace(r"\omega", "w"))
    assert sp.simplify(ours - parse(PAPER[tag])) == 0
    assert lhs == {"8": "T_{ice}", "9": "T_{EM2_{des}}", "11": "T_{EM1_{des}}"}[tag]


def test_the_pi_law_printed_is_the_law_simulated():
    """The transfer form printed equals the Laplace transform of the PI block's equations."""
    block = PI("c", "r", "y", K_P=2.0, K_I=0.5)
    (lhs, rhs), = block.latex({"c.K_P": "K_{P}", "c.K_I": "K_{I}", "r": "r", "y": "y"})
    printed = parse(rhs).xreplace({sp.Symbol("r"): sp.Symbol("e"), sp.Symbol("y"): 0})
    KP, KI = sp.Symbol("K_{P}"), sp.Symbol("K_{I}")
    law = pi_transfer(block).xreplace({sp.Symbol("K_P"): KP, sp.Symbol("K_I"): KI})
    assert sp.simplify(printed - law * sp.Symbol("e")) == 0


def test_a_clamped_pi_shows_its_clamp_and_anti_windup(tex):
    block = PI("ice", "r", "y", K_P=1.0, K_I=2.0, u_min=0.0, u_max_signal="T_max")
    lines = block.latex()
    assert len(lines) == 4
    assert lines[-1][1] == (r"\min\left\{\max\left\{v_{ice},\, 0\right\},\, "
                            r"T_{\mathrm{max}}\right\}")
    assert r"\dot{I}_{ice}" == lines[2][0] and r"\frac{ice - v_{ice}}" in lines[2][1]
    # (8) carries its full-load clamp, (9) EM2's envelope, (11) the range of EM1 and the
    # service brake together (the brake takes what EM1's envelope and budget refuse)
    assert r"T_{ice_{max}}(\omega_{ice})" in tex
    assert r"-T_{EM2_{lim}}(\omega_{EM2})" in tex
    assert r"T_{drv_{min}}(\omega_{EM1})" in tex and r"T_{drv_{max}}(\omega_{EM1})" in tex
    assert tex.count(r"\begin{align*}") == 3


def test_the_em1_speed_reference_is_eq_10(tex):
    lhs, rhs = equations(tex)["10"]
    assert lhs == r"\omega_{EM1_{des}}"
    ours = parse(rhs)
    Rq = sp.Symbol("R_{q}")
    ours = ours.replace(lambda e: isinstance(e, sp.Function) and e.func.__name__ == "R_{q}",
                        lambda e: Rq)
    sym = {n: parse(n) for n in ("v_{des}", "R_{d}", "R_{r}", "r_{a1}", "r_{a2}", "r_{r2}",
                                 "r_{m}")}
    w_r_des = sym["v_{des}"] * sym["R_{d}"] / (sym["R_{r}"] * Rq)
    paper = w_r_des * sym["r_{a2}"] * sym["r_{r2}"] / (sym["r_{a1}"] * sym["r_{m}"])
    values = dict(zip(sym.values(), (3.0, 16.3, 0.75, 0.11, 0.29, 0.37, 0.13)))
    for rq in (0.3, -0.45, 1.2, 0.05):  # every gear ratio |R_q| >= 0.05
        a, b = (float(x.subs(values).subs(Rq, rq)) for x in (ours, paper))
        assert a == pytest.approx(b, rel=1e-12)
    # through R_q = 0 it stays finite (linear in R_q)
    assert ours.subs(Rq, 0) == 0


def test_rule_7_has_the_papers_transitions(tex):
    lhs, rhs = equations(tex)["7"]
    assert lhs == "Q^{+}"
    rows = re.findall(r"(Q_\{\w+\}) & \\text\{if \} Q = (Q_\{\w+\}) \\text\{ and \} V_\{s\} "
                      r"(\\le|\\ge) (V_\{s_\{\w+\}\})", rhs)
    got = {(fr, to, rel, lvl) for to, fr, rel, lvl in rows}
    q = {m: f"Q_{{{m}}}" for m in ("opt", "req", "max", "min")}
    v = {m: f"V_{{s_{{{m}}}}}" for m in ("min", "low", "ref", "up")}
    paper = {(q["opt"], q["req"], r"\le", v["low"]), (q["opt"], q["max"], r"\le", v["min"]),
             (q["req"], q["max"], r"\le", v["min"]), (q["opt"], q["min"], r"\ge", v["up"]),
             (q["req"], q["opt"], r"\ge", v["ref"]), (q["max"], q["opt"], r"\ge", v["ref"]),
             (q["min"], q["opt"], r"\le", v["ref"])}
    # and the full store's state (not the paper's: rule (7) alone charges without bound)
    full, v_full = "Q_{full}", "V_{s_{full}}"
    store_full = {(q["opt"], full, r"\ge", v_full), (q["min"], full, r"\ge", v_full),
                  (full, q["opt"], r"\le", v["ref"])}
    assert got == paper | store_full
    # Q_max has priority over Q_req when V_s falls through both thresholds at once
    assert rhs.index(r"Q_{max} & \text{if } Q = Q_{opt}") < rhs.index(
        r"Q_{req} & \text{if } Q = Q_{opt}")
    assert r"Q & \text{otherwise}" in rhs


def test_a_state_machine_without_names_prints_its_numbers():
    sm = StateMachine("m", "x", ["off", "on"], [("off", "on", 2.5, 1), ("on", "off", 1.0, -1)])
    (lhs, rhs), = sm.latex()
    assert lhs == "m^{+}"
    assert r"\mathrm{on} & \text{if } m = \mathrm{off} \text{ and } x \ge 2.5" in rhs
    assert r"\mathrm{off} & \text{if } m = \mathrm{on} \text{ and } x \le 1" in rhs


def test_the_other_blocks_write_their_laws():
    assert Gain("g", "a", "k_g").latex() == [("g", r"k_{g}\, a")]
    assert Sum("s", ["a", "b", "c"], "+-+").latex() == [("s", "a - b + c")]
    assert Constant("c", 3.5).latex() == [("c", "3.5")]
    assert FirstOrderLag("y", "u", "tau_s").latex() == [(r"\tau_{s}\, \dot{y}",
                                                         r"k^{(\mathrm{y})}\, u - y")]
    assert Saturation("y", "u", -1.0, 2.0).latex({"y.lower": "-1", "y.upper": "2"}) == [
        ("y", r"\min\left\{\max\left\{u,\, -1\right\},\, 2\right\}")]
    (lhs, rhs), = Expression("P", {"a": "I_q", "b": "w_m"}, "a*b*em.K_q").latex()
    assert (lhs, rhs) == ("P", r"I_{q} \omega_{m} K_{q}^{(\mathrm{em})}")
    with pytest.raises(SignalError, match="'tab' .*Lookup1D.* has no LaTeX form"):
        Lookup1D("tab", "x", [0.0, 1.0], [0.0, 2.0]).latex()


def test_every_name_of_the_papers_symbols_is_used(tex):
    """A symbol table entry that no block uses would be a symbol typed by hand."""
    for key, value in CONTROL_NAMES.items():
        if key.startswith(("V_", "OPT", "REQ", "MAX", "MIN")):
            continue  # rule (7)'s levels and modes, checked above
        assert value in tex, key


@needs_tex
def test_the_controllers_compile(tmp_path):
    log = compile_tex(tmp_path, controllers_latex(standalone=True), "c")
    assert "Overfull \\hbox" not in log


def test_hewl_equations_control_command(capsys):
    from hewl.cli import main

    assert main(["equations", "control", "--format", "latex", "--standalone"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(r"\documentclass") and out == controllers_latex(standalone=True)
    for argv, message in ((["--format", "json"], "'control' has no JSON form"),
                          (["--reduced"], "--reduced does not apply to 'control'"),
                          (["--set", "K_P1=2"], "--set does not apply to 'control'")):
        assert main(["equations", "control", *argv]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1


def test_hewl_report_has_the_controllers(hewl_report):
    folder, _ = hewl_report
    tex = (folder / "report.tex").read_text(encoding="utf-8")
    assert controllers_latex().strip() in tex
    assert tex.count(r"\begin{tikzpicture}") == 3
    md = (folder / "report.md").read_text(encoding="utf-8")
    assert "`hewl equations control`" in md and (folder / "transmission.png").exists()
