"""The energy-management rows of docs/ems.md and ``hewl compare --ems`` (hewl.ems_rows):
rule (7)'s fuel is ``hewl compare``'s like-for-like hybrid fuel of the same cycle (the
start-voltage search of hewl.fair), the co-state booking stands beside it, and the table
says which is which. The closed loops of ECMS and A-ECMS are the slow tier
(tests/test_hewl_ecms.py); here rule (7)'s loop only, and a coarse DP."""

import pytest

import pog
from hewl.cycle import load_cycle
from hewl.ems_rows import ems_md, ems_rows, ems_table

CYCLE = "realistic"
#: a coarse DP: these tests read its co-state and bound, not its precision
COARSE = {"n_E": 41, "n_w": 10, "n_T": 5}


@pytest.fixture(scope="module")
def like_for_like(hewl_run):
    """``hewl compare``'s like-for-like hybrid on the shipped cycle: the search as
    :func:`hewl.compare.compare_cycle` calls it, on its default run."""
    from hewl.fair import charge_sustaining

    cyc = load_cycle(CYCLE, empty_mass=14.4e3)
    return charge_sustaining(cyc, kind="elastic", overrides=None, run=hewl_run(CYCLE))


@pytest.fixture(scope="module")
def rows():
    return ems_rows(CYCLE, conventional=False, replay=False, strategies=("rule7",), **COARSE)


def test_rule7_row_is_the_like_for_like_hybrid_fuel(rows, like_for_like):
    """One rule (7) figure: the row's charge-sustaining fuel is the search's of hewl compare
    (same method, same start found), the co-state booking of the 700 V run beside it."""
    r7 = next(r for r in rows if r["key"] == "rule7")
    assert r7["fuel_g"] == pytest.approx(like_for_like["fuel_g"], rel=1e-9)
    assert r7["method"] == like_for_like["method"] and r7["converged"]
    assert r7["V_s0_V"] == pytest.approx(like_for_like["V_s0"], abs=1e-9)
    first = like_for_like["runs"][0]
    assert r7["start_V"] == 700.0 and r7["fuel_burnt_g"] == pytest.approx(first["fuel_g"])
    dp = rows[-1]
    lam = dp["costate_g_per_kWh"] / 3.6e6
    assert r7["fuel_costate_g"] == pytest.approx(first["fuel_g"] - lam * first["delta_E_sc_J"])
    # the store ends where it started: the two bookings differ by what the 700 V run's
    # stored energy is worth, the search's figure is not the co-state's
    assert abs(r7["V_s_end_V"] - 700.0) > 1.0 and r7["fuel_g"] != r7["fuel_costate_g"]
    assert r7["gap_pct"] == pytest.approx(100 * (r7["fuel_g"] - dp["fuel_g"]) / dp["fuel_g"])
    assert dp["method"] == "constraint" and dp["gap_pct"] == 0.0


def test_the_table_says_which_figure_is_which(rows, like_for_like):
    md = ems_md(CYCLE, rows)
    assert "start-voltage search" in md and "DP's median co-state" in md
    line = next(x for x in md.splitlines() if x.startswith("  | rule (7) |"))
    cells = [c.strip() for c in line.split("|")[1:-1]]
    assert cells[1] == f"{like_for_like['fuel_g']:.1f}"
    assert cells[2].startswith(like_for_like["method"])
    assert cells[6] == f"{rows[0]['fuel_costate_g']:.1f}"
    table = ems_table(rows)
    assert table.count("rule (7)") == 1 and f"| {CYCLE} | rule (7) |" in table


def test_compare_books_its_like_for_like_search_as_the_rule7_row(monkeypatch):
    """``hewl compare --ems`` hands its like-for-like search to the rows (one search,
    one figure)."""
    import hewl.compare as cmp
    import hewl.ems_rows as er

    cs = {"fuel_g": 283.2, "method": "zero"}
    seen = {}

    def entry(name, **kw):
        return {"charge_sustaining": cs}, None, None

    def rows_of(name, overrides, **kw):
        seen.update(kw)
        return []

    monkeypatch.setattr(cmp, "compare_cycle", entry)
    monkeypatch.setattr(cmp, "like_for_like_summary", lambda e: {})
    monkeypatch.setattr(er, "ems_rows", rows_of)
    cmp.compare([CYCLE], losses=False, repeated=False, ems=True)
    assert seen["rule7"] is cs and seen["conventional"] is False


def test_an_unknown_strategy_is_refused_before_any_run():
    with pytest.raises(pog.ParameterError, match="unknown strategy 'ecm': did you mean"):
        ems_rows(CYCLE, strategies=("rule7", "ecm"))


def test_the_table_command_refuses_an_unknown_cycle_in_one_line(capsys):
    from hewl.ems_rows import main

    assert main(["no_such_cycle"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("hewl.ems_rows: error:") and "no_such_cycle" in err
    assert err.count("\n") == 1
