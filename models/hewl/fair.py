"""A like-for-like fuel comparison: the hybrid charge-sustaining by construction, the
conventional machine over its operator's work-speed range, both on the same losses and the
same cycle following.

* :func:`charge_sustaining` finds the hybrid's fuel for a cycle that leaves the store's
  energy where it found it, ``ΔE_sc = C_s (V_s,end² − V_s0²)/2 = 0``, from the residual
  ``r(V_s0) = V_s,end − V_s0`` (V) over start voltages ``V_s0`` in
  ``[V_s,low + 1 V, V_s,full − 1 V]`` (inside rule (7)'s band: a start in ``REQ`` or
  ``FULL`` would be another strategy's). The energy management is rule (7) by default,
  or the ECMS or A-ECMS (``strategy``, :mod:`hewl.ecms`, every run at the same
  equivalence factor ``s``), searched the same way over the same window, so that every
  strategy's fuel is charge-sustaining alike (``docs/ems.md``). The runs of one search
  share their compiled loop (:func:`loop_key`). Rule (7)'s latch makes ``r`` piecewise: where a
  run starts to reach another mode (``FULL``, ``MIN``, ``REQ``) its end voltage jumps, so
  a zero of ``r`` need not exist. The search (:func:`_bracket`, :func:`_refine`):

  1. the default start ``V_s0`` (``V_s,ref``); then the end voltage of that run, then the
     window's end in the direction of ``r``, until ``r`` changes sign: a bracket
     ``[a, b]``, ``r(a) r(b) < 0``;
  2. inside it, regula falsi (Illinois) while ``r`` behaves as one continuous branch,
     bisection once a step shows a jump (a slope ``|Δr/ΔV_s0|`` above
     :data:`JUMP_SLOPE`: on one branch the store's end voltage follows its start by
     at most about one volt per volt, so ``dr/dV_s0`` lies in about ``[−1, 0]``);
  3. it stops at a run with ``|r| ≤`` :data:`V_TOLERANCE` (method ``"zero"``: that run's
     burnt fuel, its residual ``ΔE_sc`` reported), or at a bracket narrower than
     :data:`JUMP_WIDTH_V` with ``|r| > tol`` at both ends: ``r`` jumps across zero there
     (method ``"interpolated"``): the fuel of the two bracketing runs interpolated
     linearly in ``ΔE_sc`` to ``ΔE_sc = 0``,
     ``m* = m_a + (m_b − m_a)(0 − ΔE_a)/(ΔE_b − ΔE_a)``, the fuel of the mix of the two
     runs whose stored energies cancel (residual 0 by construction; the two runs'
     ``ΔE`` are reported as the ``span``), or at ``max_runs`` with the bracket it has
     (also ``"interpolated"``);
  4. where the window holds no sign change (``r`` of one sign at both ends), method
     ``"slope"``: the fuel at ``ΔE_sc = 0`` on the least-squares line through every
     run's ``(ΔE_sc, m_f)``, the residual the ``ΔE_sc`` of the run nearest 0.

  Every run is kept (``runs``); their ``(ΔE_sc, m_f)`` give the measured slope
  ``dm_f/dΔE_sc`` (g/MJ), reported beside the one :func:`hewl.compare.charge_correction`
  assumes, ``1/(η(Q_opt) LHV)``; the residual is given in kJ and in grams of fuel
  (times the measured slope, or the assumed one if none was measured).
* :func:`work_speed_band` runs the conventional machine with its hydraulics' engine speed
  ``cv.w_work`` at each of :data:`WORK_SPEEDS_RPM` (an operator's 1500–2000 rpm).
* :func:`savings_range` is the hybrid's saving against that band, low to high.
* :func:`cycle_following` is :func:`hewl.feasibility.feasibility`'s measure of what a run
  did not do (the speed it did not follow, the pump work it did not give), the same for
  both machines; :func:`following_note` says where one machine fails and the other not.
* :func:`loss_symmetry` reads, from the two machines' runs, the constants both must share
  (gearbox/axle efficiency, fuel cut, engine inertia) and the pump drives of each.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from .conventional import simulate_conventional
from .cycle import Cycle
from .ecms import G_PER_KWH
from .engine import RPM
from .simulation import simulate_hewl

__all__ = ["charge_sustaining", "loop_key", "work_speed_band", "savings_range", "cycle_following",
           "following_note", "loss_symmetry", "WORK_SPEEDS_RPM", "V_TOLERANCE",
           "JUMP_WIDTH_V", "JUMP_SLOPE", "METHODS"]

#: the operator's work speed of the conventional machine's engine (rpm): the band's ends
WORK_SPEEDS_RPM = (1500.0, 2000.0)
#: a charge-sustaining run ends within this of its start voltage (V)
V_TOLERANCE = 0.5
#: a bracket this narrow with |r| > V_TOLERANCE at both ends is a jump of r across zero (V)
JUMP_WIDTH_V = 0.05
#: a secant slope |Δr/ΔV_s0| steeper than this (V/V) holds a jump: bisect, do not interpolate
JUMP_SLOPE = 5.0
#: how the charge-sustaining fuel was found (module docstring)
METHODS = ("zero", "interpolated", "slope")


def _run(cyc: Cycle, kind: str, overrides: Mapping[str, float], V0: float,
         reuse: dict | None = None, *, strategy: str = "rule7",
         s: float | None = None) -> dict[str, Any]:
    """One hybrid run from ``V0`` with the energy management ``strategy`` (``s`` its
    equivalence factor, g/J, :func:`hewl.simulation.simulate_hewl`); ``reuse`` keeps the
    compiled loops of one search by :func:`loop_key`."""
    reuse = {} if reuse is None else reuse
    ov = {**overrides, "V_s0": float(V0)}
    key = loop_key(strategy, ov)
    run = simulate_hewl(cyc, kind=kind, overrides=ov, compiled=reuse.get(key),
                        strategy=strategy, s=s)
    reuse[key] = run.compiled
    return _record(run, V0)


def _record(run, V0: float) -> dict[str, Any]:
    """What the search keeps of a run from ``V0`` (:func:`_run`)."""
    V_end = float(run.columns["V_s"][-1])
    C_s = run.values["st.C_s"]
    em = run.summary.get("energy_management", {})
    return {"V_s0": float(V0), "V_s_end": V_end, "residual_V": V_end - float(V0),
            "fuel_g": float(run.summary["fuel_g"]),
            "delta_E_sc_J": 0.5 * C_s * (V_end**2 - float(V0) ** 2),
            "modes": [m for _, m in run.summary["modes"]],
            "following": cycle_following(run.columns, run.values),
            "assumed_g_per_MJ": _assumed_slope(run),
            "s_g_per_J": (em["s0_g_per_kWh"] / G_PER_KWH if "s0_g_per_kWh" in em else None)}


def loop_key(strategy: str, overrides: Mapping[str, float]) -> tuple[str, ...]:
    """What a compiled closed loop depends on, of what a start-voltage search changes
    (``V_s0``): rule (7)'s loop by its initial mode (its state machine's initial value,
    :meth:`hewl.strategy.Strategy.initial_mode`), one loop per mode; the ECMS's and
    A-ECMS's loop not at all (:class:`hewl.ecms.EcmsControl`: its start, the table's
    engine point at ``s(V_s0)`` and the filters' states, is the initial state, and ``s_0``
    a run-time parameter), one loop for every start."""
    return ("rule7", _initial_mode(overrides)) if strategy == "rule7" else (strategy,)


def _run_key(run, overrides: Mapping[str, float]) -> tuple[str, ...]:
    """:func:`loop_key` of a run of :func:`hewl.simulation.simulate_hewl` (its energy
    management from its summary; rule (7) has none there)."""
    return loop_key(run.summary.get("energy_management", {}).get("strategy", "rule7"),
                    {**overrides, "V_s0": run.values["V_s0"]})


def _same_run(run, strategy: str, s: float | None, kind: str,
              values: Mapping[str, float]) -> bool:
    """Whether ``run`` is the run rule (7)'s search would make first: the model ``kind``,
    rule (7) (no energy management of another strategy) and ``values`` exactly."""
    return (run is not None and strategy == "rule7" and s is None
            and "energy_management" not in run.summary
            and run.summary.get("model") == kind and dict(run.values) == dict(values))


def _initial_mode(overrides: Mapping[str, float]) -> str:
    from .params import defaults
    from .simulation import strategy_from

    vals = {**defaults(), **overrides}
    return strategy_from(vals).initial_mode(vals["V_s0"])


def _assumed_slope(run) -> float:
    """``1/(η(Q_opt) LHV)`` (g/MJ) = BSFC(Q_opt) (g/kWh) / 3.6 (MJ/kWh)."""
    eng, w = run.strategy.engine, run.values["w_opt"]
    return float(eng.bsfc(w, float(eng.path_torque(w)))) / 3.6


def _bracket(evaluate, first: dict, lo: float, hi: float, tol: float, max_runs: int,
             runs: list) -> tuple[dict, dict] | None:
    """Step 1 of the search: from ``first``, its end voltage, then the window's end in
    the direction of ``r``, until ``r`` changes sign; ``None`` if the window holds none."""
    a = first
    for V in (min(max(first["V_s_end"], lo), hi), hi if first["residual_V"] > 0 else lo):
        if len(runs) >= max_runs or abs(a["residual_V"]) <= tol:
            return None
        if any(abs(r["V_s0"] - V) < 1e-9 for r in runs):
            continue
        b = evaluate(V)
        if np.sign(b["residual_V"]) != np.sign(first["residual_V"]) or \
                abs(b["residual_V"]) <= tol:
            return (a, b) if a["V_s0"] < b["V_s0"] else (b, a)
        a = b
    return None


def _refine(evaluate, a: dict, b: dict, tol: float, max_runs: int, runs: list
            ) -> tuple[dict | None, tuple[dict, dict], bool]:
    """Steps 2–3 on the bracket ``a.V_s0 < b.V_s0``: ``(zero run or None, last bracket,
    whether a jump was detected)``."""
    jump = False
    side = 0                     # Illinois: which end stayed twice in a row
    fa, fb = a["residual_V"], b["residual_V"]
    while True:
        for r in (a, b):
            if abs(r["residual_V"]) <= tol:
                return r, (a, b), jump
        width = b["V_s0"] - a["V_s0"]
        if abs(b["residual_V"] - a["residual_V"]) > JUMP_SLOPE * width:
            jump = True
        if width <= JUMP_WIDTH_V or len(runs) >= max_runs:
            return None, (a, b), jump
        V = 0.5 * (a["V_s0"] + b["V_s0"])
        if not jump and fb != fa:
            Vf = b["V_s0"] - fb * width / (fb - fa)
            # keep the false-position point off the ends (it may stall there)
            if a["V_s0"] + 0.1 * width < Vf < b["V_s0"] - 0.1 * width:
                V = Vf
        c = evaluate(V)
        if np.sign(c["residual_V"]) == np.sign(a["residual_V"]):
            a, fa = c, c["residual_V"]
            fb = fb / 2 if side == -1 else fb
            side = -1
        else:
            b, fb = c, c["residual_V"]
            fa = fa / 2 if side == 1 else fa
            side = 1


def charge_sustaining(cyc: Cycle, *, kind: str = "elastic",
                      overrides: Mapping[str, float] | None = None, tol: float = V_TOLERANCE,
                      max_runs: int = 14, run=None, strategy: str = "rule7",
                      s: float | None = None) -> dict[str, Any]:
    """The charge-sustaining hybrid on ``cyc`` (module docstring) with the energy
    management ``strategy`` (``"rule7"``, ``"ecms"`` or ``"aecms"``; ``s`` the ECMS's
    equivalence factor, g/J, by default the one the first run takes,
    :func:`hewl.simulation.simulate_hewl`; every run of the search uses the same):
    ``method`` (one of
    :data:`METHODS`), ``fuel_g``, its start ``V_s0`` and end ``V_s_end`` (V; for
    ``"interpolated"`` the bracketing runs' in ``bracket``), ``residual_V``,
    ``residual_kJ`` and ``residual_g`` (the stored energy the fuel still carries, kJ and
    g), ``converged`` (``"zero"`` or ``"interpolated"``), every run (``runs``), the
    measured slope ``slope_g_per_MJ`` and the assumed ``assumed_g_per_MJ``, and the
    fuel at the default start corrected by the measured slope
    (``fuel_slope_corrected_g``). ``run``: a hybrid run on ``cyc`` with ``overrides``
    (:func:`hewl.simulation.simulate_hewl`), whose compiled loop the runs with its
    :func:`loop_key` reuse (another strategy's run is not reused); a rule-(7) run whose
    parameters are the search's first start's is that first run (:func:`_same_run`), not
    simulated again. ``strategy`` and
    ``s_g_per_J`` (``None`` for rule (7)) say which energy management was searched."""
    from .params import defaults

    ov = dict(overrides or {})
    vals = {**defaults(), **ov}
    lo, hi = vals["V_s_low"] + 1.0, vals["V_s_full"] - 1.0
    runs: list[dict] = []
    reuse: dict = {} if run is None else {_run_key(run, ov): run.compiled}
    factor = s

    def evaluate(V):
        nonlocal factor
        runs.append(_run(cyc, kind, ov, V, reuse, strategy=strategy, s=factor))
        # the factor the first run resolved (the cycle's DP co-state) for every later run
        factor = runs[-1].get("s_g_per_J") if factor is None else factor
        return runs[-1]

    V_first = min(max(vals.get("V_s0", vals["V_s_ref"]), lo), hi)
    if _same_run(run, strategy, s, kind, {**vals, "V_s0": float(V_first)}):
        # the given run is the search's first: the same loop, start and parameters
        # (simulated again it gives the same numbers, bit for bit)
        runs.append(_record(run, V_first))
        first = runs[-1]
    else:
        first = evaluate(V_first)
    zero, bracket, jump = (first if abs(first["residual_V"]) <= tol else None), None, False
    if zero is None:
        bracket = _bracket(evaluate, first, lo, hi, tol, max_runs, runs)
        if bracket is not None:
            zero, bracket, jump = _refine(evaluate, *bracket, tol, max_runs, runs)

    dE = np.array([r["delta_E_sc_J"] for r in runs])
    m = np.array([r["fuel_g"] for r in runs])
    fit = np.polyfit(dE, m, 1) if len(runs) >= 2 and np.ptp(dE) > 1e3 else None
    slope = None if fit is None else float(fit[0] * 1e6)
    assumed = first["assumed_g_per_MJ"]
    per_J = (slope if slope is not None else assumed) * 1e-6
    out: dict[str, Any] = {"strategy": strategy, "s_g_per_J": factor,
                           "tolerance_V": tol, "runs": runs, "slope_g_per_MJ": slope,
                           "assumed_g_per_MJ": assumed, "jump_detected": jump,
                           "fuel_slope_corrected_g": None if fit is None else
                           float(first["fuel_g"] - fit[0] * first["delta_E_sc_J"])}
    if zero is not None:
        out.update(method="zero", fuel_g=zero["fuel_g"], V_s0=zero["V_s0"],
                   V_s_end=zero["V_s_end"], residual_V=zero["residual_V"],
                   residual_kJ=zero["delta_E_sc_J"] / 1e3, modes=zero["modes"],
                   following=zero["following"], bracket=None)
    elif bracket is not None:
        a, b = bracket
        w = (0.0 - a["delta_E_sc_J"]) / (b["delta_E_sc_J"] - a["delta_E_sc_J"])
        near = a if abs(a["delta_E_sc_J"]) <= abs(b["delta_E_sc_J"]) else b
        out.update(method="interpolated", fuel_g=float(a["fuel_g"] + w * (b["fuel_g"] -
                                                                          a["fuel_g"])),
                   V_s0=float(a["V_s0"] + w * (b["V_s0"] - a["V_s0"])),
                   V_s_end=None, residual_V=0.0, residual_kJ=0.0, weight_b=float(w),
                   span_kJ=(a["delta_E_sc_J"] / 1e3, b["delta_E_sc_J"] / 1e3),
                   modes=near["modes"], following=_worst(a["following"], b["following"]),
                   bracket=[{k: r[k] for k in ("V_s0", "V_s_end", "residual_V", "fuel_g",
                                               "delta_E_sc_J")} for r in (a, b)])
    else:
        near = min(runs, key=lambda r: abs(r["delta_E_sc_J"]))
        fuel = (float(fit[1]) if fit is not None else
                near["fuel_g"] - per_J * near["delta_E_sc_J"])
        out.update(method="slope", fuel_g=fuel, V_s0=near["V_s0"], V_s_end=near["V_s_end"],
                   residual_V=near["residual_V"], residual_kJ=near["delta_E_sc_J"] / 1e3,
                   modes=near["modes"], following=near["following"], bracket=None)
    out["residual_g"] = out["residual_kJ"] * 1e3 * per_J
    out["converged"] = out["method"] in ("zero", "interpolated")
    return out


def _worst(f1: Mapping[str, float], f2: Mapping[str, float]) -> dict[str, float]:
    """Of two runs' :func:`cycle_following`, the larger shortfall of each kind (for the
    signed ``distance_pct``, the one farther from the profile's)."""
    return {k: (max(f1[k], f2[k], key=abs) if k == "distance_pct" else max(f1[k], f2[k]))
            for k in f1}


def cycle_following(columns: Mapping[str, np.ndarray],
                    values: Mapping[str, float]) -> dict[str, float]:
    """What a run did not do, measured alike for both machines
    (:func:`hewl.feasibility.feasibility`): ``speed_unmet_s`` (time with
    ``|v − v_des| > 0.1 m/s``, s), ``pump_unmet_kJ`` (the pump work asked and not given)
    and ``pump_unmet_pct`` (of the cycle's ``∫ P_pp dt``), ``distance_pct`` (the distance
    driven, ``∫ |v| dt``, against the profile's ``∫ |v_des| dt``, %) and ``wheel_slip_s``
    (time beyond the tyres' peak slip, where the ground limits both machines alike)."""
    from .feasibility import feasibility

    f = feasibility(columns, values, limits=[])
    t = np.asarray(columns["t"], dtype=float)
    asked = float(np.sum(np.asarray(columns["P_pp"]) * np.gradient(t)))
    # the distance driven against the profile's: a machine that lags covers less
    dist = float(np.sum(np.abs(np.asarray(columns["v"])) * np.gradient(t)))
    dist_des = float(np.sum(np.abs(np.asarray(columns["v_des"])) * np.gradient(t)))
    return {"speed_unmet_s": float(f["speed_unmet_s"]),
            "distance_pct": 100 * (dist - dist_des) / dist_des if dist_des > 0 else 0.0,
            "pump_unmet_kJ": float(f["pump_unmet_J"]) / 1e3,
            "pump_unmet_pct": 100 * float(f["pump_unmet_J"]) / asked if asked > 0 else 0.0,
            "wheel_slip_s": float(f.get("wheel_slip_s", 0.0))}


#: a machine fails to follow a cycle the other follows when it leaves this much more
#: speed unmet (s) or pump work undone (% of the cycle's)
FOLLOWING_MARGIN = {"speed_unmet_s": 1.0, "pump_unmet_pct": 1.0}


def following_note(hybrid: Mapping[str, float],
                   conventional: Mapping[str, Mapping[str, float]]) -> list[str]:
    """Sentences for ``comparison.md``: where one machine does not follow the cycle
    (:func:`cycle_following`) and the other does, beyond :data:`FOLLOWING_MARGIN`; the
    conventional machine by work speed (label → its measure), its speeds in one sentence."""
    out = []
    for key, margin in FOLLOWING_MARGIN.items():
        unit = "s" if key.endswith("_s") else "% of the pump work"
        what = ("leaves the speed profile (|v − v_des| > 0.1 m/s) for" if key ==
                "speed_unmet_s" else "leaves undone")
        worse = {k: c[key] for k, c in conventional.items() if c[key] > hybrid[key] + margin}
        if worse:
            out.append(f"the conventional machine {what} "
                       f"{' / '.join(f'{x:.1f}' for x in worse.values())} {unit} at "
                       f"{' / '.join(worse)} rpm, the hybrid {hybrid[key]:.1f}")
        better = {k: c[key] for k, c in conventional.items() if hybrid[key] > c[key] + margin}
        if better:
            out.append(f"the hybrid {what} {hybrid[key]:.1f} {unit}, the conventional "
                       f"machine {' / '.join(f'{x:.1f}' for x in better.values())} at "
                       f"{' / '.join(better)} rpm")
    return out


def loss_symmetry(hybrid_run, conventional_run,
                  values: Mapping[str, float] | None = None) -> dict[str, Any]:
    """The constants both machines must share, ``(hybrid, conventional)`` each, read from
    their runs' signals (``eta_gb``: gearbox and axles; ``fuel_cut``) and from what their
    models are built with (``J_engine``, kg m²: the hybrid's carrier
    (:func:`hewl.plant.plant_values`) less Table I's own ``pg.J_c``, the conventional's
    crankshaft (:func:`hewl.conventional.crankshaft_inertia`) less its impeller
    ``cv.J_imp``); and the pump drives, which differ by design (an electric drive in the
    hybrid, gears in the conventional): ``eta_pd``. ``same``: whether the shared ones
    agree. ``values``: the parameters of both runs (default :func:`hewl.params.defaults`
    with the hybrid run's)."""
    from .conventional import crankshaft_inertia
    from .plant import plant_values

    h, c = hybrid_run.result, conventional_run.result
    v = dict(values or hybrid_run.values)
    out = {"eta_gb": (float(h["eta_gb"][0]), float(c["eta_gb"][0])),
           "fuel_cut": (float(h["fuel_cut"][0]), float(c["fuel_cut"][0])),
           "J_engine": (float(plant_values(v)["pg.J_c"] - v["pg.J_c"]),
                        float(crankshaft_inertia(v) - v["cv.J_imp"])),
           "eta_pd": (float(h["eta_pd"][0]), float(c["eta_pd"][0]))}
    out["same"] = all(abs(out[k][0] - out[k][1]) <= 1e-12 for k in
                      ("eta_gb", "fuel_cut", "J_engine"))
    return out


def work_speed_band(cyc: Cycle, *, overrides: Mapping[str, float] | None = None,
                    speeds_rpm=WORK_SPEEDS_RPM, compiled=None) -> dict[str, Any]:
    """The conventional machine's fuel (g) at each operator work speed (rpm) of
    ``speeds_rpm`` (``cv.w_work``), with whether each run follows the cycle and
    :func:`cycle_following`'s measure (``following``). ``compiled``: a conventional
    run's compiled loop on ``cyc`` with ``overrides``, reused."""
    from .params import defaults

    out = {}
    # the speeds differ in a run-time parameter: one compiled loop for all
    for rpm in speeds_rpm:
        ov = {**(overrides or {}), "cv.w_work": rpm * RPM}
        run = simulate_conventional(cyc, overrides=ov, compiled=compiled)
        compiled = run.compiled
        out[f"{rpm:.0f}"] = {"fuel_g": float(run.summary["fuel_g"]),
                             "speed_max_error": float(run.summary["speed_max_error"]),
                             "pump_shortfall_pct": float(run.summary["pump_shortfall_pct"]),
                             "following": cycle_following(run.columns, {**defaults(), **ov})}
    return out


def savings_range(hybrid_g: float, conventional_g: Mapping[str, float]) -> dict[str, float]:
    """The saving ``100 (m_conv − m_hyb)/m_conv`` (%) against each conventional fuel of
    the band (by label), and its ``low`` and ``high``."""
    each = {k: 100 * (c - hybrid_g) / c for k, c in conventional_g.items()}
    return {"each": each, "low": min(each.values()), "high": max(each.values())}
