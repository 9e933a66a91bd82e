"""A like-for-like fuel comparison: the hybrid charge-sustaining by construction, the
conventional machine over its operator's work-speed range.

* :func:`charge_sustaining` finds the start voltage ``V_s0*`` at which the hybrid's store
  ends the cycle where it started, ``V_s,end(V_s0) = V_s0``, by a secant search on
  ``r(V_s0) = V_s,end − V_s0`` (V) from ``V_s,ref`` and the end voltage of that first run;
  its burnt fuel needs no correction. From the same runs it measures the fuel's slope
  against the store's net energy change, ``dm_f/dΔE_sc`` (g/MJ, a least-squares line
  through ``(ΔE_sc, m_f)`` of every run), beside the one :func:`hewl.compare.charge_correction`
  assumes, ``1/(η(Q_opt) LHV)``. Rule (7)'s latch makes ``r`` piecewise (a run that starts
  in another mode takes another path): the search keeps the run of least ``|r|`` and says
  whether it met the tolerance.
* :func:`work_speed_band` runs the conventional machine with its hydraulics' engine speed
  ``cv.w_work`` at each of :data:`WORK_SPEEDS_RPM` (an operator's 1500–2000 rpm).
* :func:`savings_range` is the hybrid's saving against that band, low to high.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from .conventional import simulate_conventional
from .cycle import Cycle
from .engine import RPM
from .simulation import simulate_hewl

__all__ = ["charge_sustaining", "work_speed_band", "savings_range", "WORK_SPEEDS_RPM",
           "V_TOLERANCE"]

#: the operator's work speed of the conventional machine's engine (rpm): the band's ends
WORK_SPEEDS_RPM = (1500.0, 2000.0)
#: a charge-sustaining run ends within this of its start voltage (V)
V_TOLERANCE = 0.5


def _run(cyc: Cycle, kind: str, overrides: Mapping[str, float], V0: float):
    run = simulate_hewl(cyc, kind=kind, overrides={**overrides, "V_s0": float(V0)})
    V_end = float(run.columns["V_s"][-1])
    C_s = run.values["st.C_s"]
    return {"V_s0": float(V0), "V_s_end": V_end, "residual_V": V_end - float(V0),
            "fuel_g": float(run.summary["fuel_g"]),
            "delta_E_sc_J": 0.5 * C_s * (V_end**2 - float(V0) ** 2),
            "modes": [m for _, m in run.summary["modes"]]}, run


def charge_sustaining(cyc: Cycle, *, kind: str = "elastic",
                      overrides: Mapping[str, float] | None = None, tol: float = V_TOLERANCE,
                      max_runs: int = 6) -> dict[str, Any]:
    """The charge-sustaining hybrid on ``cyc`` (module docstring): ``V_s0`` (V), its
    ``fuel_g``, the ``residual_V``, ``converged``, every run (``runs``), and the measured
    slope ``slope_g_per_MJ`` with the fuel corrected by it to ``ΔE_sc = 0`` at the
    default start (``fuel_slope_corrected_g``)."""
    from .params import defaults

    ov = dict(overrides or {})
    vals = {**defaults(), **ov}
    lo, hi = vals["V_s_low"] + 1.0, vals["V_s_full"] - 1.0
    V0 = min(max(vals.get("V_s0", vals["V_s_ref"]), lo), hi)
    first, run0 = _run(cyc, kind, ov, V0)
    runs = [first]
    a = first
    if abs(a["residual_V"]) > tol and len(runs) < max_runs:
        b, _ = _run(cyc, kind, ov, min(max(a["V_s_end"], lo), hi))
        runs.append(b)
        while abs(b["residual_V"]) > tol and len(runs) < max_runs:
            dr = b["residual_V"] - a["residual_V"]
            if dr == 0 or b["V_s0"] == a["V_s0"]:
                break
            V = b["V_s0"] - b["residual_V"] * (b["V_s0"] - a["V_s0"]) / dr
            V = min(max(V, lo), hi)
            a, (b, _) = b, _run(cyc, kind, ov, V)
            runs.append(b)
    best = min(runs, key=lambda r: abs(r["residual_V"]))
    out = {"V_s0": best["V_s0"], "V_s_end": best["V_s_end"], "residual_V": best["residual_V"],
           "fuel_g": best["fuel_g"], "converged": abs(best["residual_V"]) <= tol,
           "tolerance_V": tol, "modes": best["modes"], "runs": runs}
    dE = np.array([r["delta_E_sc_J"] for r in runs])
    m = np.array([r["fuel_g"] for r in runs])
    if len(runs) >= 2 and np.ptp(dE) > 1e3:
        slope, icpt = np.polyfit(dE, m, 1)
        out["slope_g_per_MJ"] = float(slope * 1e6)
        out["fuel_slope_corrected_g"] = float(first["fuel_g"] - slope * first["delta_E_sc_J"])
    else:
        out["slope_g_per_MJ"] = None
        out["fuel_slope_corrected_g"] = None
    eng = run0.strategy.engine
    bsfc = eng.bsfc(vals["w_opt"], float(eng.path_torque(vals["w_opt"])))
    out["assumed_g_per_MJ"] = bsfc / 3.6    # 1/(η LHV) = BSFC (g/kWh) / 3.6 MJ/kWh
    return out


def work_speed_band(cyc: Cycle, *, overrides: Mapping[str, float] | None = None,
                    speeds_rpm=WORK_SPEEDS_RPM) -> dict[str, Any]:
    """The conventional machine's fuel (g) at each operator work speed (rpm) of
    ``speeds_rpm`` (``cv.w_work``), with whether each run follows the cycle."""
    out = {}
    for rpm in speeds_rpm:
        run = simulate_conventional(cyc, overrides={**(overrides or {}),
                                                    "cv.w_work": rpm * RPM})
        out[f"{rpm:.0f}"] = {"fuel_g": float(run.summary["fuel_g"]),
                             "speed_max_error": float(run.summary["speed_max_error"]),
                             "pump_shortfall_pct": float(run.summary["pump_shortfall_pct"])}
    return out


def savings_range(hybrid_g: float, conventional_g: Mapping[str, float]) -> dict[str, float]:
    """The saving ``100 (m_conv − m_hyb)/m_conv`` (%) against each conventional fuel of
    the band (by label), and its ``low`` and ``high``."""
    each = {k: 100 * (c - hybrid_g) / c for k, c in conventional_g.items()}
    return {"each": each, "low": min(each.values()), "high": max(each.values())}
