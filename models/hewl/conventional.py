"""The conventional wheel loader: the HEWL's engine, gearbox, driveline, vehicle and cycle,
with a torque converter instead of the power-split transmission (notes §5.4).

Power-oriented graph (positive power from left to right)::

    ice (T_ice) → J_e (w_e) → pumps (T_pp ≈ P_pp/w_e)
                          └→ tc_p (T_p)          torque converter, pump side
    tc_t (T_t) → J_tu (w_tu) ← cl_a (−T_cl)      turbine, clutch (turbine side)
    cl_b (T_cl) → J_tb (w_tb) → gb_loss (T_gl)   clutch (gearbox side), gearbox/axle loss
                          └→ ring → transmission() (R_q(t), K_t, J_t, 1/R_d, K_w, J_w, R_r,
                                                    K_v, M_v(t)) → load (F_l); brake (T_b) on J_w

* Engine: the brake torque ``T_ice`` of the same maps as the hybrid
  (:class:`hewl.engine.EngineMaps`) on the crankshaft inertia ``J_e = ice.J_e + cv.J_imp``
  (the engine's 2.5 kg m², the same as the hybrid's, and the converter's impeller, 0.2:
  a real 8.5 L diesel with its impeller, ~2.7 kg m², notes §5.1). The governor is a PI on
  the engine speed whose output is limited to ``[−T_f(w_e), T_full(w_e)]``: driven by the
  vehicle (overrun), the engine cuts its fuel and drags with its friction ``T_f``
  (:func:`hewl.control.ice_torque_floor`; ``[0, T_full]`` when ``mech_losses`` is 0).
* Three-element torque converter, from the notes' table of the speed ratio
  ``SR = w_tu/w_e``: pump torque ``T_p = c(SR) w_e |w_e|`` with ``c = 1/K(SR)²`` (``K`` the
  capacity factor, rad/s/√(N m)), turbine torque ``T_t = TR(SR) T_p``. It takes
  ``T_p w_e`` from the engine shaft and gives ``T_t w_tu`` to the turbine: it dissipates
  ``T_p w_e (1 − SR·TR) ≥ 0``. Two choices keep it passive beyond the table (**design**):
  ``c(1.0) = 0`` (the table's ``K(1.0) = 40`` would leave ``w_e²/1600`` of torque at the
  coupling point, where ``T_t = T_p`` and ``w_tu = w_e``, and power would flow backwards
  for ``SR`` just above 1), and in overrun (``SR > 1``, the vehicle drives the engine)
  ``c(1 + δ) = −c(1 − δ)``, ``TR = 1``: the converter then brakes the turbine as a fluid
  coupling, ``T_p (w_e − w_tu) ≥ 0``. Below ``SR = 0`` (the turbine turned backwards,
  during a shuttle shift) the stall values hold.
  The two torques are computed by :mod:`pog.blocks` (``Lookup1D``, ``Expression``) from
  the states and drive two effort sources; the converter's loss is then
  ``−(P_tc_p + P_tc_t)``, the sum of the two sources' powers, which the energy balance reports.
* Pumps: the cycle's ``P_pp`` (the pumps' shaft power, as in the hybrid) through a geared
  drive of efficiency ``η_pd`` (``eta_pd_mech``), ``T_pp = P_pp/(η_pd w_e)`` (above
  30 rad/s; below, linear in ``w_e``, so that a stalling engine is braked, not reversed),
  with an anti-stall cut (engine-speed-sensing pump control, **design**): below
  ``w_as,hi`` = 1200 rpm, the full-load torque peak (below it the engine's torque falls
  with its speed and a constant-power load would stall it), the pump power above idle is
  scaled by ``s = clip((w_e − w_as,lo)/(w_as,hi − w_as,lo), 0, 1)``, ``w_as,lo`` = 1000 rpm:
  ``P_pumps = min(P_pp, P_pp,idle) + max(P_pp − P_pp,idle, 0) s``. The hydraulic work the
  engine could not deliver is the run's ``pump_shortfall_J`` (``∫ (P_pp − P_pumps) dt``).
* Transmission clutch between the turbine ``J_tu`` and the gearbox input ``J_tb``:
  ``T_cl = c T_cl,max tanh((w_tu − w_tb)/w_ε,cl)`` (a smoothed dry clutch, engaged
  capacity 6 kN m, twice the converter's stall torque at 1800 rpm; ``c`` its engagement),
  as two effort sources whose powers sum to ``−T_cl (w_tu − w_tb) ≤ 0``: its loss.
* Gearbox and axles: ``transmission()`` of the hybrid (same ratios, shafts, wheels, tyre,
  mass), joined at its ``ring`` port to the gearbox input, plus an efficiency ``η_gb``
  (0.92, notes §5.4: 0.9–0.93) as a friction torque on that shaft,
  ``T_gl = (1 − η_gb)|T_cl| tanh(w_tb/w_ε)``: it takes ``(1 − η_gb)`` of the power through
  the gearbox whatever its direction, ``T_gl w_tb ≥ 0``.
* Driver: a PI on the vehicle speed error in the direction of travel,
  ``e = sgn(R_q)(v_des − v)``, output ``u ∈ [−1, 1]``. ``u > 0`` is throttle: the
  governor's set point ``w_set = w_idle + u (w_hi − w_idle)`` (idle 700 rpm,
  ``w_hi`` = 2100 rpm). ``u < 0`` is the left pedal: its first part ``u_inch`` = 0.2
  opens the clutch (inching, ``c = 1 − min(−u/u_inch, 1)``), the rest is the service brake,
  a force ``F_b = max(−u − u_inch, 0)/(1 − u_inch) F_b,max tanh(R_r w_w/v_ε)`` at the
  ground, applied by the wheels' brakes as the torque ``F_b R_r`` against the wheels'
  rotation (as the hybrid's, :func:`hewl.control.service_brake`), an effort source that
  only takes power (``T_b w_w ≥ 0``): a dissipative element. ``cv.inching = 0`` keeps the clutch engaged (``c = 1``) and makes
  the whole pedal brake. The operator
  raises the engine to the work-cycle speed for the hydraulics: ``w_set`` is at least
  ``w_idle + h (w_work − w_idle)``, ``h = clip((P_pp − P_pp,idle)/(P_h − P_pp,idle), 0, 1)``
  (``w_work`` = 1800 rpm, ``P_pp,idle`` = 8 kW, ``P_h`` = 30 kW): so the engine is governed
  at 1800–2100 rpm in the work cycle (notes §5.4) and idles at rest.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Mapping

import numpy as np
from scipy.integrate import trapezoid

import pog
import pog.compile
from pog.blocks import PI, ClosedLoop, Constant, Expression, Lookup1D

from .control import GRAVITY, add_cycle_signals, ice_torque_floor, mechanical_constants
from .cycle import Cycle, load_cycle
from .engine import RPM, EngineMaps
from .params import defaults
from .postprocess import wheel_columns
from .transmission import drive_tyre, transmission

__all__ = ["TC_SR", "TC_TR", "TC_K", "converter_tables", "converter_torques",
           "conventional_graph", "conventional_model", "conventional_source",
           "crankshaft_inertia",
           "conventional_loop",
           "simulate_conventional", "ConventionalRun", "RUNTIME"]

#: the torque converter of notes §5.4: speed ratio, torque ratio, capacity factor
#: K = w_pump/√T_pump (rad/s/√(N m))
TC_SR = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.85, 0.9, 0.95, 1.0)
TC_TR = (2.90, 2.66, 2.42, 2.17, 1.93, 1.70, 1.43, 1.20, 1.04, 1.00, 1.00, 1.00, 1.00)
TC_K = (5.8, 5.8, 5.8, 5.8, 5.8, 5.8, 5.9, 6.2, 6.9, 7.6, 9.0, 13.0, 40.0)


#: the loop's run-time parameters (block → parameter): passed on every run, so that a
#: compiled loop runs with the run's own values
RUNTIME = {"w_work.value": "cv.w_work"}


def converter_tables() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Breakpoints ``SR``, ``c = T_p/w_p²`` (N m s²/rad²) and ``TR`` used by the model:
    the table for ``0 ≤ SR < 1``, ``c(1) = 0`` and the mirrored overrun
    ``c(1 + δ) = −c(1 − δ)`` up to ``SR = 2`` (see the module docstring)."""
    sr = np.array(TC_SR[:-1])
    c = 1.0 / np.array(TC_K[:-1]) ** 2
    tr = np.array(TC_TR[:-1])
    over_sr = 2.0 - sr[::-1]
    over_c = -c[::-1]
    SR = np.concatenate([sr, [1.0], over_sr])
    C = np.concatenate([c, [0.0], over_c])
    TR = np.concatenate([tr, [1.0], np.ones_like(over_sr)])
    return SR, C, TR


def converter_torques(w_p, w_t) -> tuple[np.ndarray, np.ndarray]:
    """``(T_p, T_t)`` (N m) at pump and turbine speeds (rad/s): the same rule as the
    compiled model's blocks (linear between breakpoints, clamped outside)."""
    SR, C, TR = converter_tables()
    w_p = np.asarray(w_p, dtype=float)
    sr = np.asarray(w_t, dtype=float) / np.maximum(w_p, 1.0)
    Tp = np.interp(sr, SR, C) * w_p * np.abs(w_p)
    return Tp, np.interp(sr, SR, TR) * Tp


def conventional_graph(tyre: str = "linear") -> pog.Graph:
    """The conventional loader's graph (module docstring). States ``w_e`` (engine),
    ``w_tu`` (turbine), ``w_tb`` (gearbox input) and the transmission's ``tr.T_t, tr.w_t,
    tr.T_w, tr.w_w, (tr.F_v,) tr.v``; inputs ``T_ice, T_pp, T_p, T_t, T_cla, T_clb, T_gl,
    T_b`` (N m; ``T_b`` the service brake on the wheels) and ``tr.F_l`` (N)."""
    g = pog.Graph("conventional", description="conventional wheel loader with a torque "
                                              "converter (notes §5.4)")
    g.parameter("J_e", None, unit="kg m^2", description="engine and impeller inertia")
    g.parameter("J_tu", None, unit="kg m^2", description="converter turbine inertia")
    g.parameter("J_tb", None, unit="kg m^2", description="gearbox input inertia")
    g.add(pog.EffortSource("ice", input="T_ice", description="engine brake torque"),
          pog.Inertia("Je", "J_e", state="w_e", description="crankshaft"),
          pog.EffortSource("pumps", input="T_pp", description="hydraulic pumps P_pp/w_e"),
          pog.EffortSource("tc_p", input="T_p", description="converter pump (impeller)"),
          pog.EffortSource("tc_t", input="T_t", description="converter turbine"),
          pog.Inertia("Jtu", "J_tu", state="w_tu", description="turbine"),
          pog.EffortSource("cl_a", input="T_cla", description="clutch, turbine side"),
          pog.EffortSource("cl_b", input="T_clb", description="clutch, gearbox side"),
          pog.Inertia("Jtb", "J_tb", state="w_tb", description="gearbox input shaft"),
          pog.EffortSource("gb_loss", input="T_gl", description="gearbox and axle losses"),
          pog.Port("turbine"))
    g.connect("ice", "Je")
    g.connect("Je", "pumps")
    g.connect("Je", "tc_p")
    g.connect("tc_t", "Jtu")
    g.connect("cl_a", "Jtu")
    g.connect("cl_b", "Jtb")
    g.connect("Jtb", "gb_loss")
    g.connect("Jtb", "turbine")
    g.include(transmission(tyre=tyre), "tr")
    g.join("turbine", "tr.ring")
    g.add(pog.EffortSource("brake", input="T_b", description="service brake (wheels)"))
    g.connect("tr.Jw", "brake")
    return g


def conventional_model(values: Mapping[str, float] | None = None) -> pog.Model:
    """The derived graph with parameter values (by name, SI; default
    :func:`hewl.params.defaults`)."""
    return conventional_source(values).model()


def conventional_source(values: Mapping[str, float] | None = None) -> pog.compile.ModelSource:
    """The machine of :func:`conventional_model` before its derivation (its graph with the
    values set), so that a compiled loop of it is found in the cache by its source, with
    no symbolic work (as the hybrid's :func:`hewl.plant.plant_source`)."""
    vals = defaults()
    vals.update(values or {})
    from .plant import tyre_of

    g = conventional_graph(tyre_of(vals))
    vals["cv.J_e"] = crankshaft_inertia(vals)
    names = {"J_e": "cv.J_e", "J_tu": "cv.J_tu", "J_tb": "cv.J_tb"}
    for name, p in g.parameters.items():
        if p.time_varying:
            continue
        g.set_value(name, vals[names.get(name, name)])
    return pog.compile.ModelSource(g)


def crankshaft_inertia(values: Mapping[str, float]) -> float:
    """``J_e = ice.J_e + cv.J_imp`` (kg m²): the engine's crankshaft and flywheel, the same
    ``ice.J_e`` as the hybrid's carrier carries (:func:`hewl.plant.plant_values`), and the
    converter's impeller."""
    return float(values["ice.J_e"] + values["cv.J_imp"])


def conventional_loop(model: pog.Model | pog.compile.ModelSource, cycle: Cycle,
                      values: Mapping[str, float]) -> ClosedLoop:
    """The plant with governor, driver, converter, pumps, brake and the cycle's signals."""
    v = values
    eng = EngineMaps()
    inching = float(v["cv.inching"]) == 1.0
    ui = float(v["cv.u_inch"]) if inching else 0.0
    loop = ClosedLoop(model, name="conventional_loop")
    add_cycle_signals(loop, cycle, v)

    # torque converter: T_p = c(SR) w_e², T_t = TR(SR) T_p
    SR, C, TR = converter_tables()
    loop.add(Expression("SR", {"we": "w_e", "wt": "w_tu"}, "wt/max(we, 1.0)"),
             Lookup1D("tc_c", "SR", SR, C), Lookup1D("TR", "SR", SR, TR),
             Expression("T_pump", {"c": "tc_c", "we": "w_e"}, "c*we*abs(we)"),
             Expression("T_turb", {"r": "TR", "Tp": "T_pump"}, "r*Tp"))
    loop.drive("T_p", "T_pump")
    loop.drive("T_t", "T_turb")

    # gearbox and axle efficiency as a friction torque on the turbine shaft
    mech = mechanical_constants(v)
    loop.add(Constant("eta_gb", mech["eta_gb"]), Constant("w_eps", v["cv.w_eps"]),
             Expression("T_gb_loss", {"Tt": "T_cl", "w": "w_tb", "eta": "eta_gb",
                                      "eps": "w_eps"}, "(1 - eta)*abs(Tt)*tanh(w/eps)"))
    loop.drive("T_gl", "T_gb_loss")

    # pumps at the engine shaft, with the anti-stall cut of the work above idle
    # (linear in w_e below 30 rad/s, so that a stalling engine is braked, not driven back)
    lo, hi = v["cv.w_as_lo"], v["cv.w_as_hi"]
    if not hi > lo:
        raise pog.ParameterError(f"anti-stall band: cv.w_as_hi = {hi!r} rad/s must be "
                                 f"above cv.w_as_lo = {lo!r} rad/s", where="cv.w_as_hi",
                                 hint="e.g. --set cv.w_as_hi=125.7 --set cv.w_as_lo=104.7 "
                                      "(1200 and 1000 rpm)")
    # numbers as Constants: run-time parameters, so that a new value compiles nothing
    loop.add(Constant("w_as_lo", lo), Constant("w_as_band", hi - lo),
             Constant("P_pp_idle", v["cv.P_pp_idle"]), Constant("P_h", v["cv.P_h"]),
             Expression("as_cut", {"we": "w_e", "lo": "w_as_lo", "band": "w_as_band"},
                        "min(max((we - lo)/band, 0), 1)"),
             Expression("P_pumps", {"P": "P_pp", "s": "as_cut", "Pi": "P_pp_idle"},
                        "min(P, Pi) + max(P - Pi, 0)*s"),
             Constant("eta_pd", mech["eta_pd_mech"]),
             Expression("T_pumps", {"P": "P_pumps", "we": "w_e", "eta": "eta_pd"},
                        "P/eta*we/max(we**2, 900.0)"))
    loop.drive("T_pp", "T_pumps")

    # driver: PI on the speed error in the direction of travel → throttle or brake
    loop.add(Expression("e_v", {"vd": "v_des", "vv": "tr.v", "Rq": "R_q"},
                        "sign(Rq)*(vd - vv)"),
             PI("driver", "e_v", K_P=v["cv.K_P_drv"], K_I=v["cv.K_I_drv"], u_min=-1.0,
                u_max=1.0),
             Constant("w_idle", eng.idle_rpm * RPM), Constant("w_hi", v["cv.w_hi"]),
             Constant("w_work", v["cv.w_work"]),
             Expression("w_set", {"u": "driver", "P": "P_pp", "wi": "w_idle", "wh": "w_hi",
                                  "ww": "w_work", "Pi": "P_pp_idle", "Ph": "P_h"},
                        "max(wi + max(u, 0)*(wh - wi), "
                        "wi + min(max((P - Pi)/(Ph - Pi), 0), 1)*(ww - wi))"),
             Constant("F_b_max", v["cv.F_b_max"]), Constant("v_eps_b", v["cv.v_eps_b"]),
             Constant("u_inch", ui),
             Expression("F_brake", {"u": "driver", "F": "F_b_max", "ww": "tr.w_w",
                                    "eps": "v_eps_b", "ui": "u_inch"},
                        "max(-u - ui, 0)/(1 - ui)*F*tanh(ww*tr.R_r/eps)"))
    # the wheels' brakes: the force at the ground times the wheel radius
    loop.add(Expression("T_brake", {"F": "F_brake"}, "F*tr.R_r"))
    loop.drive("T_b", "T_brake")

    # transmission clutch with inching: the brake pedal's first part opens it
    loop.add(Constant("T_cl_max", v["cv.T_cl_max"]), Constant("w_eps_cl", v["cv.w_eps_cl"]),
             Expression("clutch", {"u": "driver", "ui": "u_inch"},
                        "1 - min(max(-u, 0)/ui, 1)")
             if inching else Constant("clutch", 1.0),
             Expression("T_cl", {"c": "clutch", "T": "T_cl_max", "a": "w_tu", "b": "w_tb",
                                 "eps": "w_eps_cl"}, "c*T*tanh((a - b)/eps)"),
             Expression("T_cl_neg", {"T": "T_cl"}, "-T"))
    loop.drive("T_cla", "T_cl_neg")
    loop.drive("T_clb", "T_cl")

    # governor: PI on the engine speed, limited by the full-load curve
    wf = np.asarray(eng.full_load_rpm, dtype=float) * RPM
    loop.add(Lookup1D("T_ice_max", "w_e", wf, eng.full_load_Nm))
    ice_torque_floor(loop, eng, v, "w_e")
    loop.add(PI("governor", "w_set", "w_e", K_P=v["cv.K_P_gov"], K_I=v["cv.K_I_gov"],
                u_min_signal="T_ice_min", u_max_signal="T_ice_max"))
    loop.drive("T_ice", "governor")

    # load: digging force (resisting penetration only) plus rolling resistance (as in
    # the hybrid)
    loop.add(Constant("C_rr_g", v["C_rr"] * GRAVITY), Constant("v_eps", v["v_eps"]),
             Expression("F_l", {"Fd": "F_dig", "M": "M_v", "vv": "tr.v", "k": "C_rr_g",
                                "eps": "v_eps"}, "Fd*max(tanh(vv/eps), 0) + k*M*tanh(vv/eps)"))
    loop.drive("tr.F_l", "F_l")
    drive_tyre(loop, v)
    return loop


@dataclasses.dataclass
class ConventionalRun:
    """One cycle of the conventional loader: columns (SI; the hybrid's names where they
    mean the same), summary, and the raw :class:`pog.Result`."""

    columns: dict[str, np.ndarray]
    summary: dict[str, Any]
    result: pog.Result
    cycle: Cycle
    #: the compiled loop, for another run on the same cycle (``compiled`` of
    #: :func:`simulate_conventional`)
    compiled: pog.CompiledModel | None = None


def simulate_conventional(cycle: str | Cycle = "realistic", *,
                          overrides: Mapping[str, float] | None = None,
                          cache_dir: str | None = None, rtol: float = 1e-6,
                          atol: float = 1e-6, dt_out: float = 0.01,
                          compiled: pog.CompiledModel | None = None) -> ConventionalRun:
    """Simulate the conventional loader on ``cycle`` (a shipped name, a CSV path or a
    :class:`Cycle`); the cycle's pump offset (``pump_offset``) is applied as for the
    hybrid. Starts at rest, the engine at idle. ``compiled``: the loop of an earlier run
    (its ``run.compiled``) on the same cycle with the same parameters but the operator's
    work speed ``cv.w_work`` (a run-time parameter: :data:`RUNTIME`), simulated again
    without deriving and compiling the machine (the work-speed band, :mod:`hewl.fair`)."""
    values = defaults()
    values.update(overrides or {})
    cyc = cycle if isinstance(cycle, Cycle) else load_cycle(cycle, empty_mass=14.4e3)
    if values["pump_offset"]:
        cyc = cyc.with_pump_offset(values["pump_offset"])
    wall0 = time.perf_counter()
    if compiled is None:
        loop = conventional_loop(conventional_source(values), cyc, values)
        compiled = pog.compile_model(loop, cache_dir=cache_dir)
    eng = EngineMaps()
    # at rest, the engine at the set point of the cycle's first pump load (module docstring)
    P0 = float(cyc.value("P_pp", 0.0))
    idle = eng.idle_rpm * RPM
    h = min(max((P0 - values["cv.P_pp_idle"]) / (values["cv.P_h"] - values["cv.P_pp_idle"]),
                0.0), 1.0)
    w0 = idle + h * (values["cv.w_work"] - idle)
    Tp0, _ = converter_torques(w0, 0.0)
    x0 = {"w_e": w0, "governor.I": min(float(Tp0) + P0 / w0, float(eng.full_load_torque(w0)))}
    res = pog.simulate(compiled, (0.0, cyc.duration), x0, rtol=rtol, atol=atol,
                       dt_out=dt_out, params={k: values[v] for k, v in RUNTIME.items()})
    t = res.t
    cols = {"t": t, "v_des": res["v_des"], "v": res["tr.v"], "M_v": res["M_v"],
            "F_l": res["F_l"], "P_pp": res["P_pp"], "w_ice_des": res["w_set"],
            "w_ice": res["w_e"], "T_ice": res["T_ice"], "w_tb": res["w_tb"],
            "w_tu": res["w_tu"], "T_cl": res["T_cl"], "clutch": res["clutch"],
            "T_p": res["T_pump"], "T_t": res["T_turb"], "SR": res["SR"],
            "F_b": res["F_brake"], "driver": res["driver"],
            "P_pp_delivered": res["T_pumps"] * res["w_e"] * res["eta_pd"]}
    cols["fuel_rate"] = eng.fuel_rate_v(cols["w_ice"], cols["T_ice"])
    cols["w_w"] = res["tr.w_w"]
    cols.update(wheel_columns(values, cols["w_w"], cols["v"], "tr.F_v" not in res))
    cols["P_wheel"] = cols["F_l"] * cols["v"]  # power into the load (W)
    fuel_g = float(trapezoid(cols["fuel_rate"], t))
    pump_asked = float(trapezoid(cols["P_pp"], t))
    pump_short = float(trapezoid(cols["P_pp"] - cols["P_pp_delivered"], t))
    eb = res.energy_balance
    err = cols["v"] - cols["v_des"]
    summary = {"cycle": cyc.name, "model": "conventional", "duration_s": float(t[-1] - t[0]),
               "fuel_g": fuel_g, "fuel_L": fuel_g / eng.fuel_density_g_per_L,
               "speed_rms_error": float(np.sqrt(np.mean(err**2))),
               "speed_max_error": float(np.max(np.abs(err))),
               "pump_shortfall_J": pump_short,
               "pump_shortfall_pct": 100 * pump_short / pump_asked if pump_asked else 0.0,
               "energy_balance": energy_flows(eb, fuel_g * eng.lhv_J_per_g),
               "wall_time_s": time.perf_counter() - wall0}
    return ConventionalRun(cols, summary, res, cyc, compiled)


def energy_flows(eb, fuel_J: float) -> dict[str, float]:
    """The run's energy flows (J) from the POG power balance ``eb``: fuel, engine losses
    (fuel − shaft work), converter loss ``−(W_tc_p + W_tc_t)``, gearbox loss, brake,
    driveline friction (the transmission's dampers), pumps, load, stored change, the energy
    events added; and the closure of ``Σ supplied + Σ at events = ΔE + Σ dissipated``
    relative to the shaft work."""
    s = eb.supplied
    shaft = float(s["ice"])
    out = {"fuel_J": fuel_J, "engine_shaft_J": shaft, "engine_losses_J": fuel_J - shaft,
           "pumps_J": -float(s["pumps"]),
           "converter_loss_J": -float(s["tc_p"]) - float(s["tc_t"]),
           "clutch_loss_J": -float(s["cl_a"]) - float(s["cl_b"]),
           "gearbox_loss_J": -float(s["gb_loss"]), "brake_J": -float(s["brake"]),
           "load_J": -float(s["tr.load"]),
           "driveline_friction_J": float(sum(eb.dissipated.values())),
           "stored_change_J": float(sum(eb.stored_change.values())),
           # a step of the mass at speed adds ½ ΔM v² to the store with no power flowing
           "at_events_J": float(sum(eb.at_events.values()))}
    closure = shaft + out["at_events_J"] - (out["pumps_J"] + out["converter_loss_J"] + out["clutch_loss_J"]
                       + out["gearbox_loss_J"]
                       + out["brake_J"] + out["load_J"] + out["driveline_friction_J"]
                       + out["stored_change_J"])
    out["closure_J"] = closure
    out["relative_error"] = closure / shaft if shaft else 0.0
    out["plant_relative_error"] = float(eb.relative_error)
    return out
