"""A work cycle is run-time data of the compiled HEWL loop: another cycle (shorter, scaled
in time, with other values) runs on the same compiled library, without a C build, and the
loop's signals follow that cycle's tables exactly (at the breakpoints and between them);
and what ``hewl simulate`` writes is what it wrote before its CSV writer was rewritten."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

import pog.compile.c_backend as c_backend
from hewl.cycle import load_cycle, loads_cycle
from hewl.postprocess import COLUMNS, results_csv
from hewl.simulation import simulate_hewl
from hewl.strategy import MODES


def _variant_text() -> str:
    """The paper cycle's first 30 rows, its times scaled by 0.9, its pump power by 1.1."""
    cyc = load_cycle("paper")
    lines = open(cyc.source, encoding="utf-8").read().splitlines()
    head = [ln for ln in lines if ln.startswith("#") or ln.startswith("t ")]
    rows = [ln.split(",") for ln in lines if ln and not ln.startswith(("#", "t "))][:30]
    col = head[-1].split(",").index("P_pp [kW]")
    out = []
    for r in rows:
        r = list(r)
        r[0] = f"{float(r[0]) * 0.9:g}"
        if r[col].strip():
            r[col] = f"{float(r[col]) * 1.1:g}"
        out.append(",".join(r))
    return "\n".join(head + out) + "\n"


@pytest.fixture(scope="module")
def paper():
    # the user's cache, shared with the other tests (built here if it is not there yet)
    return simulate_hewl("paper", kind="rigid")


@pytest.fixture(scope="module")
def variant(paper):
    builds = []
    real = c_backend.build_library
    c_backend.build_library = lambda *a, **k: (builds.append(a), real(*a, **k))[1]
    try:
        cyc = loads_cycle(_variant_text(), name="paper_cut")
        run = simulate_hewl(cyc, kind="rigid")
    finally:
        c_backend.build_library = real
    return cyc, run, builds


def test_another_cycle_builds_no_c(variant):
    cyc, run, builds = variant
    assert builds == []
    assert run.result.stats.get("method") == "rodas"  # the compiled library ran it
    assert run.columns["t"][-1] == pytest.approx(cyc.duration)
    assert cyc.duration < 0.9 * load_cycle("paper").duration


def test_the_loop_follows_the_new_cycles_tables(variant):
    cyc, run, _ = variant
    c = run.columns
    t = c["t"]
    ts, vs = cyc.breakpoints["v"]
    # between the breakpoints: the linear table; at them: the breakpoint's value
    assert np.max(np.abs(c["v_des"] - np.interp(t, ts, vs))) < 1e-9
    on = np.isin(np.round(t, 6), np.round(ts, 6))
    assert on.sum() >= 5
    assert np.allclose(c["v_des"][on], np.interp(t[on], ts, vs), rtol=0, atol=1e-9)
    tp, pp = cyc.breakpoints["P_pp"]
    assert np.max(np.abs(c["P_pp"] - np.interp(t, tp, pp))) < 1e-6 * np.max(pp)
    # the vehicle mass, a step table held to its next breakpoint
    assert np.array_equal(c["M_v"], cyc.value("M", t))
    # the run ran the variant, not the paper cycle: the pump power differs
    paper = load_cycle("paper")
    assert np.max(np.abs(c["P_pp"] - paper.value("P_pp", t))) > 1e3


def test_results_csv_is_the_per_cell_text(paper):
    c = paper.columns
    rows = [",".join(COLUMNS)]
    for i in range(len(c["t"])):  # the writer before it went column by column
        rows.append(",".join(MODES[int(c[k][i])] if k == "mode" else f"{float(c[k][i]):.9g}"
                             for k in COLUMNS))
    assert results_csv(c) == "\n".join(rows) + "\n"


@pytest.mark.xfail(strict=True, reason="pog imports sympy at import (pog.expr's TIME, the "
                   "graph's coefficients, the blocks' equations), and a hit builds the "
                   "plant graph and the blocks' source key with sympy objects")
def test_a_warm_run_imports_no_sympy(paper):
    code = textwrap.dedent("""
        import sys
        from hewl.simulation import simulate_hewl
        if "sympy" not in sys.modules:  # imported already: no need to run to know
            simulate_hewl("paper", kind="rigid")
        print("sympy" in sys.modules)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300, check=True)
    assert out.stdout.strip() == "False"


def test_a_warm_run_parses_no_formula(paper):
    """On a cache hit the closed loop's ``Expression`` blocks are found by their text's
    normal form: a new process running the paper cycle on the cached model parses none
    of their formulas with sympy (about a third of a second of every warm command)."""
    code = textwrap.dedent("""
        import pog.expr
        from hewl.simulation import simulate_hewl
        parsed = []
        parse = pog.expr.parse_expression
        def counting(text, **kw):
            if str(kw.get("where", "")).endswith("formula"):
                parsed.append(text)
            return parse(text, **kw)
        pog.expr.parse_expression = counting
        res = simulate_hewl("paper", kind="rigid")
        print(len(parsed), res.compiled.cache_hit, float(res.result.t[-1]) > 80.0)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300, check=True)
    assert out.stdout.strip().splitlines()[-1] == "0 True True"

def test_a_warm_command_imports_no_scipy(paper, tmp_path):
    """``hewl simulate`` on a cached model imports no scipy (its import was half a second
    of every command: the engine maps' PCHIP and roots, the fuel's trapezoidal sum and the
    kernels' band ordering are hewl's and pog's own; the figures, matplotlib's, need none
    either and are left out to keep the test short)."""
    code = textwrap.dedent("""
        import sys
        from hewl.cli import main
        code = main(["simulate", "--model", "rigid", "--out", sys.argv[1], "--quiet",
                     "--no-figures"])
        print(code, "scipy" in sys.modules)
    """)
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "run")],
                         capture_output=True, text=True, timeout=300, check=True)
    assert out.stdout.strip().splitlines()[-1] == "0 False"
    assert (tmp_path / "run" / "results.csv").stat().st_size > 0
