"""Rows of the energy-management comparison of one cycle: conventional, rule (7), ECMS,
A-ECMS, the DP optimum replayed and the DP bound, each one's fuel made charge-sustaining
and its gap to the bound (``docs/ems.md``; ``hewl compare`` shows them).

Every hybrid run is the forward elastic simulation (``hewl simulate``) from ``V_s0``; its
burnt fuel is made charge-sustaining two ways: at the DP's median co-state ``λ`` (g/J, what
a stored joule is worth to the optimum: ``m − λ ΔE``), and as ``hewl compare`` does
(:func:`hewl.compare.charge_correction`, the stored energy at the engine's efficiency at
``Q_opt``). The gap is that of the co-state figure to the DP bound.
"""

from __future__ import annotations

from typing import Any, Mapping

from .cycle import Cycle, load_cycle

__all__ = ["ems_rows", "ems_md", "STRATEGY_ROWS"]

#: the rows, in order: key → label
STRATEGY_ROWS = {"conventional": "conventional", "rule7": "rule (7)", "ecms": "ECMS",
                 "aecms": "A-ECMS", "replay": "DP replayed", "dp": "DP bound"}


def ems_rows(cycle: str | Cycle, overrides: Mapping[str, float] | None = None, *,
             conventional: bool = True, replay: bool = True,
             **dp_options: Any) -> list[dict[str, Any]]:
    """The rows of :data:`STRATEGY_ROWS` on ``cycle``: ``{"key", "label", "fuel_burnt_g",
    "V_s_end_V", "fuel_g"`` (charge-sustaining at the co-state), ``"fuel_qopt_g"`` (at
    ``Q_opt``'s efficiency), ``"gap_pct"}`` (to the DP bound), plus the run's ``wall_s``.
    ``dp_options`` go to :func:`hewl.optimal.dynamic_programming` (grids)."""
    import time

    from .compare import charge_correction
    from .optimal import solve_dp
    from .params import defaults
    from .replay import replay_dp
    from .simulation import simulate_hewl

    cyc = cycle if isinstance(cycle, Cycle) else load_cycle(cycle, empty_mass=14.4e3)
    ov = dict(overrides or {})
    vals = {**defaults(), **ov}
    if vals.get("pump_offset"):
        cyc = cyc.with_pump_offset(vals["pump_offset"])
        ov["pump_offset"] = vals["pump_offset"] = 0.0  # now part of the cycle
    t0 = time.perf_counter()
    dp = solve_dp(cyc, ov, **dp_options)
    lam = dp.info["costate_g_per_J"]["median"]
    C, V0 = vals["st.C_s"], vals["V_s0"]
    bound = dp.fuel_g
    rows = []

    def row(key, burnt, V_end, wall):
        dE = 0.5 * C * (V_end**2 - V0**2)
        fuel = burnt - lam * dE
        q = burnt - charge_correction(C, V0, V_end, vals["w_opt"])["delta_fuel_g"]
        rows.append({"key": key, "label": STRATEGY_ROWS[key], "fuel_burnt_g": burnt,
                     "V_s_end_V": V_end, "fuel_g": fuel, "fuel_qopt_g": q,
                     "gap_pct": 100 * (fuel - bound) / bound, "wall_s": wall})

    if conventional:
        from .conventional import simulate_conventional

        t = time.perf_counter()
        conv = simulate_conventional(cyc, overrides=ov)
        g = float(conv.summary["fuel_g"])
        rows.append({"key": "conventional", "label": "conventional", "fuel_burnt_g": g,
                     "V_s_end_V": None, "fuel_g": g, "fuel_qopt_g": g,
                     "gap_pct": 100 * (g - bound) / bound, "wall_s": time.perf_counter() - t})
    for key in ("rule7", "ecms", "aecms"):
        t = time.perf_counter()
        run = simulate_hewl(cyc, overrides=ov, strategy=key,
                            s=None if key == "rule7" else lam)
        row(key, float(run.summary["fuel_g"]), float(run.columns["V_s"][-1]),
            time.perf_counter() - t)
    if replay:
        t = time.perf_counter()
        r = replay_dp(cyc, ov, dp=dp)
        row("replay", r["fuel_burnt_g"], r["V_s_end_V"], time.perf_counter() - t)
    rows.append({"key": "dp", "label": "DP bound", "fuel_burnt_g": dp.info["fuel_burnt_g"],
                 "V_s_end_V": dp.info["V_s_end_V"], "fuel_g": bound, "fuel_qopt_g": bound,
                 "gap_pct": 0.0, "wall_s": dp.info["wall_s"],
                 "costate_g_per_kWh": lam * 3.6e6})
    for r in rows:
        r["cycle"] = cyc.name
    rows[-1]["total_wall_s"] = time.perf_counter() - t0
    return rows


def ems_md(cycle: str, rows: list[dict[str, Any]]) -> str:
    """The rows of :func:`ems_rows` as a Markdown list item with a table."""
    lines = [f"- **{cycle}**, energy management against the DP bound (fuel charge-sustaining "
             "at the DP co-state; in brackets at the engine's efficiency at Q_opt):", "",
             "  | strategy | burnt [g] | V_s end [V] | fuel [g] | gap to DP |",
             "  |---|---|---|---|---|"]
    for r in rows:
        V = "—" if r["V_s_end_V"] is None else f"{r['V_s_end_V']:.1f}"
        lines.append(f"  | {r['label']} | {r['fuel_burnt_g']:.1f} | {V} | {r['fuel_g']:.1f} "
                     f"({r['fuel_qopt_g']:.1f}) | {r['gap_pct']:+.2f} % |")
    return "\n".join(lines)
