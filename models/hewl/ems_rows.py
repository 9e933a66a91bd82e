"""Rows of the energy-management comparison of one cycle: conventional, rule (7), ECMS,
A-ECMS, the DP optimum replayed and the DP bound, each one's fuel charge-sustaining and its
gap to the bound (``docs/ems.md``; ``hewl compare --ems`` shows them).

Every hybrid run is the forward elastic simulation (``hewl simulate``). The fuel of rule (7),
the ECMS and the A-ECMS is made charge-sustaining the way ``hewl compare``'s like for like
does (:func:`hewl.fair.charge_sustaining`): the start voltage ``V_s0`` searched so that the
run ends where it started (its ``method``: ``zero``, ``interpolated`` or ``slope``, and the
``V_s0`` it found); the rule (7) row is therefore ``hewl compare``'s like-for-like hybrid
fuel of the cycle. Beside it, the run from the default start (``V_s0`` = 700 V) booked at the
DP's median co-state ``λ`` (g/J, what a stored joule is worth to the optimum:
``m − λ ΔE``). The DP bound is charge-sustaining by its final-state constraint. The DP
replayed (the DP's set points, which start from the DP's own start) cannot be searched over
``V_s0``: its fuel is the co-state booking. The gap is that of the headline figure to the
DP bound.

``python -m hewl.ems_rows [CYCLE ...]`` prints the table of ``docs/ems.md`` (default: every
shipped cycle).
"""

from __future__ import annotations

import sys
from typing import Any, Iterable, Mapping

from .cycle import Cycle, load_cycle

__all__ = ["ems_rows", "ems_md", "ems_table", "STRATEGY_ROWS", "SEARCHED"]

#: the rows, in order: key → label
STRATEGY_ROWS = {"conventional": "conventional", "rule7": "rule (7)", "ecms": "ECMS",
                 "aecms": "A-ECMS", "replay": "DP replayed", "dp": "DP bound"}
#: the strategies whose fuel is the start-voltage search's (:func:`hewl.fair.charge_sustaining`)
SEARCHED = ("rule7", "ecms", "aecms")


def ems_rows(cycle: str | Cycle, overrides: Mapping[str, float] | None = None, *,
             conventional: bool = True, replay: bool = True,
             rule7: Mapping[str, Any] | None = None, strategies: Iterable[str] = SEARCHED,
             **dp_options: Any) -> list[dict[str, Any]]:
    """The rows of :data:`STRATEGY_ROWS` on ``cycle``, each ``{"key", "label", "fuel_g"``
    (the headline: charge-sustaining by the start-voltage search for :data:`SEARCHED`, at
    the co-state for the replay), ``"method"`` (the search's, ``"co-state"`` for the
    replay, ``"constraint"`` for the DP bound, ``None`` for the conventional machine),
    ``"V_s0_V"`` (the start the search found), ``"start_V"``, ``"fuel_burnt_g"`` and
    ``"V_s_end_V"`` (the run from the default start), ``"fuel_costate_g"`` (that run at
    the DP's co-state), ``"gap_pct"`` (of ``fuel_g`` to the DP bound), ``"wall_s"}``; the
    searched rows also ``"converged"``, ``"runs"``, ``"residual_g"`` and ``"starts_V"``
    (the starts of the runs the figure is made of).
    ``rule7``: :func:`hewl.fair.charge_sustaining` of rule (7) on the same cycle and
    ``overrides`` already at hand (``hewl compare``'s like for like), used instead of
    searching again. ``strategies``: which of :data:`SEARCHED` to run (each a closed loop
    of its own). ``dp_options`` go to :func:`hewl.optimal.dynamic_programming`
    (grids)."""
    import time

    from .fair import charge_sustaining
    from .optimal import solve_dp
    from .params import defaults
    from .replay import replay_dp

    unknown = sorted(set(strategies) - set(SEARCHED))
    if unknown:
        import pog
        from pog.names import suggest

        raise pog.ParameterError(f"unknown strategy {unknown[0]!r}: "
                                 f"{suggest(unknown[0], SEARCHED)}", where="ems_rows",
                                 hint="use " + ", ".join(SEARCHED))
    cyc = cycle if isinstance(cycle, Cycle) else load_cycle(cycle, empty_mass=14.4e3)
    ov = dict(overrides or {})
    vals = {**defaults(), **ov}
    if vals.get("pump_offset"):
        cyc = cyc.with_pump_offset(vals["pump_offset"])
        ov["pump_offset"] = vals["pump_offset"] = 0.0  # now part of the cycle
    t0 = time.perf_counter()
    dp = solve_dp(cyc, ov, **dp_options)
    lam = dp.info["costate_g_per_J"]["median"]
    bound = dp.fuel_g
    rows = []

    def row(key, fuel, method, V_s0, start, burnt, V_end, dE, wall):
        rows.append({"key": key, "label": STRATEGY_ROWS[key], "fuel_g": fuel,
                     "method": method, "V_s0_V": V_s0, "start_V": start,
                     "fuel_burnt_g": burnt, "V_s_end_V": V_end,
                     "fuel_costate_g": None if dE is None else burnt - lam * dE,
                     "gap_pct": 100 * (fuel - bound) / bound, "wall_s": wall})

    if conventional:
        from .conventional import simulate_conventional

        t = time.perf_counter()
        g = float(simulate_conventional(cyc, overrides=ov).summary["fuel_g"])
        row("conventional", g, None, None, None, g, None, None, time.perf_counter() - t)
    for key in (k for k in SEARCHED if k in set(strategies)):
        t = time.perf_counter()
        cs = (rule7 if key == "rule7" and rule7 is not None else
              charge_sustaining(cyc, overrides=ov, strategy=key,
                                s=None if key == "rule7" else lam))
        first = cs["runs"][0]      # from the default start (700 V, inside the window)
        row(key, cs["fuel_g"], cs["method"], cs["V_s0"], first["V_s0"], first["fuel_g"],
            first["V_s_end"], first["delta_E_sc_J"], time.perf_counter() - t)
        # the runs the figure is made of: the one that ends where it started, or the two
        # that bracket the jump (interpolated), or the nearest (slope)
        starts = ([b["V_s0"] for b in cs["bracket"]] if cs["method"] == "interpolated"
                  else [cs["V_s0"]])
        rows[-1].update(runs=len(cs["runs"]), converged=cs["converged"],
                        residual_g=cs["residual_g"], starts_V=starts)
    if replay:
        t = time.perf_counter()
        r = replay_dp(cyc, ov, dp=dp)
        V0 = vals["V_s0"]
        dE = 0.5 * vals["st.C_s"] * (r["V_s_end_V"] ** 2 - V0**2)
        row("replay", r["fuel_costate_g"], "co-state", None, V0, r["fuel_burnt_g"],
            r["V_s_end_V"], dE, time.perf_counter() - t)
    row("dp", bound, "constraint", None, vals["V_s0"], dp.info["fuel_burnt_g"],
        dp.info["V_s_end_V"], None, dp.info["wall_s"])
    rows[-1].update(fuel_costate_g=bound, costate_g_per_kWh=lam * 3.6e6)
    for r in rows:
        r["cycle"] = cyc.name
    rows[-1]["total_wall_s"] = time.perf_counter() - t0
    return rows


#: the table's header: which figure is which (module docstring)
_HEADER = ("| {first}strategy | charge-sustaining [g] | how (V_s0 found) | gap to DP | "
           "burnt from V_s0 [g] | V_s end [V] | at the DP co-state [g] |")


def _cells(r: Mapping[str, Any]) -> str:
    def f(x, fmt=".1f"):
        return "—" if x is None else format(x, fmt)

    how = {None: "—", "constraint": f"final-state constraint (co-state "
                                     f"{r.get('costate_g_per_kWh', 0):.1f} g/kWh)",
           "co-state": "co-state (not searched)"}.get(
        r["method"], f"{r['method']} ({f(r['V_s0_V'], '.2f')} V)")
    start = "" if r["start_V"] is None else f" ({r['start_V']:.0f} V)"
    return (f"{r['label']} | {r['fuel_g']:.1f} | {how} | {r['gap_pct']:+.2f} % | "
            f"{r['fuel_burnt_g']:.1f}{start} | {f(r['V_s_end_V'])} | "
            f"{f(r['fuel_costate_g'])} |")


_NOTE = ("charge-sustaining: rule (7), ECMS and A-ECMS by the start-voltage search of "
         "`hewl compare`'s like for like (the V_s0 at which the run ends where it started; "
         "method and V_s0 in brackets), the DP bound by its final-state constraint, the DP "
         "replayed at the DP's co-state (its set points start from the DP's start, so it "
         "is not searched over V_s0); the gap is of that figure. Beside it, the run from "
         "the default start booked at the DP's median co-state (m − λ ΔE)")


def ems_md(cycle: str, rows: list[dict[str, Any]]) -> str:
    """The rows of :func:`ems_rows` as a Markdown list item with a table."""
    lines = [f"- **{cycle}**, energy management against the DP bound ({_NOTE}):", "",
             "  " + _HEADER.format(first=""), "  |---|---|---|---|---|---|---|"]
    lines += [f"  | {_cells(r)}" for r in rows]
    return "\n".join(lines)


def ems_table(rows: Iterable[Mapping[str, Any]]) -> str:
    """The rows of several cycles (:func:`ems_rows`) as one Markdown table, by cycle."""
    lines = [_HEADER.format(first="cycle | "), "|---|---|---|---|---|---|---|---|"]
    last = None
    for r in rows:
        lines.append(f"| {r['cycle'] if r['cycle'] != last else ''} | {_cells(r)}")
        last = r["cycle"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``python -m hewl.ems_rows [CYCLE ...]``: :func:`ems_table` of the cycles (shipped
    names or CSV files; default the four shipped), and the wall time; a bad cycle is one
    line on stderr and exit code 2."""
    import time

    import pog

    from .compare import DEFAULT_CYCLES

    t = time.perf_counter()
    cycles = list(argv if argv is not None else sys.argv[1:]) or list(DEFAULT_CYCLES)
    try:
        rows = [r for c in cycles for r in ems_rows(c)]
    except pog.ModelError as exc:
        print(f"hewl.ems_rows: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    print(ems_table(rows))
    print(f"\n({_NOTE}; {time.perf_counter() - t:.0f} s wall)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
