"""``hewl compare``: the hybrid against the conventional wheel loader on the same cycles.

Both machines run the identical cycle (desired speed, gears, digging force, pump power,
mass; :mod:`hewl.cycle`) with the same engine maps. Per machine:

* ``fuel_g``, ``fuel_L``: fuel burnt (the BSFC map at the engine's operating points);
  for the hybrid, *charge-sustaining* fuel: the burnt fuel minus the fuel the net change of
  the supercapacitor's energy stands for, ``Δm_f = ΔE_sc/(η LHV)`` with
  ``ΔE_sc = C_s (V_s,end² − V_s0²)/2`` and ``η = 3.6e6/(BSFC(Q_opt) LHV)`` the engine's
  efficiency at ``Q_opt``; the burnt fuel and the correction are reported too;
* ``g_per_kWh_wheel``: fuel per kWh of positive work delivered to the load
  (``∫ max(F_l v, 0) dt``: digging and rolling resistance);
  ``g_per_kWh_pump``: fuel per kWh of pump work delivered (``∫ P_pp dt``, less what the
  conventional machine's anti-stall control cut: ``pump_shortfall_pct``);
* ``w_ice_std`` (rad/s), ``T_ice_std`` (N m): the spread of the engine's operating points;
* ``path_share``: share of time within 2 % of the minimum-consumption path's torque at the
  engine's speed, ``|T − T_path(w)| ≤ 0.02 T_path(w)``.

``savings_pct = 100 (m_conv − m_hyb)/m_conv`` with the charge-sustaining hybrid fuel.
A run is *comparable* (``follows_cycle``) when its speed stays within
:data:`SPEED_TOLERANCE` of the profile, its engine never stalls and it delivers the pump
work within :data:`PUMP_TOLERANCE_PCT`.

The correction is checked by repetition (``repeated=True``, default): the hybrid runs the
cycle :data:`REPEATS` times back to back, so that the correction, which rule (7) keeps
bounded, is shared by that many cycles' fuel (``hybrid.repeated``: fuel per cycle;
``savings_repeated_pct``; for the other electric path ``hybrid_lossless.repeated`` and
``savings_lossless_repeated_pct``, or the same with ``losses``).

The hybrid is the machine of ``overrides`` (by default with the electric loss model,
``loss_model = 1``, notes §5.5, :func:`hewl.plant.apply_loss_model`). With ``losses=True``
(default) each cycle also has the hybrid with the other electric path (:func:`variant_key`):
``hybrid_lossless`` (Table I's machines, ``loss_model = 0``) and ``savings_lossless_pct``
when the hybrid has the loss model, else ``hybrid_losses`` and ``savings_losses_pct``,
against the same conventional run (which has no electric path). ``electric_losses_J``
books what the machines' stators and rotors and the DC/DC dissipate.

With ``fair=True`` (default) each cycle has the like-for-like comparison of
:mod:`hewl.fair`: the charge-sustaining hybrid (``charge_sustaining``: its fuel, the
method that found it and the residual stored energy in kJ and g), the conventional
machine over the operator's work-speed band (``work_speed_band``), the saving's range
(``savings_fair``), what each machine did not follow of the cycle measured alike
(``following``, :func:`hewl.fair.cycle_following`) and the loss constants both share
(``loss_symmetry``); ``result["like_for_like"]`` gathers them by cycle.

:func:`sensitivity` varies the pump-load offset, ``C_s`` and ``Δ_T`` one at a time about the
defaults and tabulates the savings with and without the loss model.
"""

from __future__ import annotations

import json
import os
import pathlib
from typing import Any, Iterable, Mapping

import numpy as np
from scipy.integrate import cumulative_trapezoid, trapezoid

from pog.io import atomic_write
from pog.progress import bar as progress_bar

from .conventional import simulate_conventional
from .cycle import Cycle, load_cycle
from .engine import RPM, EngineMaps
from .params import defaults
from .simulation import simulate_hewl
from .strategy import MODES

__all__ = ["compare", "machine_metrics", "charge_correction", "write_comparison",
           "variant_key", "MACHINE_ROWS", "like_for_like_md", "like_for_like_summary",
           "sensitivity", "sensitivity_all", "write_sensitivity", "repeated_hybrid",
           "DEFAULT_CYCLES", "SENSITIVITY_GRID", "SPEED_TOLERANCE", "PUMP_TOLERANCE_PCT",
           "REPEATS"]

#: every shipped cycle (hewl.cycle.shipped_cycles)
DEFAULT_CYCLES = ("paper", "realistic", "short_loading", "load_carry")
#: the documented tolerance on the vehicle speed (m/s): the conventional machine's driver
#: lags the profile through the converter by up to about this much (see hewl.conventional)
SPEED_TOLERANCE = 0.6
#: the share of the cycle's pump work a comparable run may leave undelivered (%)
PUMP_TOLERANCE_PCT = 2.0
#: repetitions of the cycle in the charge-sustaining check (:func:`repeated_hybrid`)
REPEATS = 4


def machine_metrics(c: Mapping[str, np.ndarray], fuel_g: float,
                    eng: EngineMaps | None = None) -> dict[str, float]:
    """The comparison figures of one run's columns (module docstring)."""
    eng = eng or EngineMaps()
    t = c["t"]
    wheel_J = float(trapezoid(np.maximum(c["F_l"] * c["v"], 0.0), t))
    asked_J = float(trapezoid(c["P_pp"], t))
    pump_J = float(trapezoid(c.get("P_pp_delivered", c["P_pp"]), t))
    short = 100 * (asked_J - pump_J) / asked_J if asked_J > 0 else 0.0
    Tp = eng.path_torque(c["w_ice"])
    err = np.abs(c["v"] - c["v_des"])
    # where the wheels spin, and a second after (the machine comes back to the profile)
    spin = np.asarray(c.get("wheel_spin", np.zeros_like(t)), dtype=float) > 0.5
    spin_s = float(np.sum(np.gradient(t)[spin])) if len(t) > 1 else 0.0
    if spin.any():
        n = max(1, int(round(1.0 / max(float(np.median(np.diff(t))), 1e-9))))
        spin = np.convolve(spin.astype(float), np.ones(n + 1), mode="full")[:len(t)] > 0
    on_path = np.abs(c["T_ice"] - Tp) <= 0.02 * np.abs(Tp)
    return {"fuel_g": fuel_g, "fuel_L": fuel_g / eng.fuel_density_g_per_L,
            "g_per_kWh_wheel": fuel_g / (wheel_J / 3.6e6) if wheel_J > 0 else None,
            "g_per_kWh_pump": fuel_g / (pump_J / 3.6e6) if pump_J > 0 else None,
            "wheel_kWh": wheel_J / 3.6e6, "pump_kWh": pump_J / 3.6e6,
            "w_ice_std": float(np.std(c["w_ice"])), "T_ice_std": float(np.std(c["T_ice"])),
            "path_share": float(trapezoid(on_path.astype(float), t) / (t[-1] - t[0])),
            "speed_rms_error": float(np.sqrt(np.mean((c["v"] - c["v_des"]) ** 2))),
            "speed_max_error": float(np.max(np.abs(c["v"] - c["v_des"]))),
            "w_ice_min": float(np.min(c["w_ice"])), "pump_shortfall_pct": short,
            "wheel_spin_s": spin_s,
            # the cycle is followed: speed within SPEED_TOLERANCE (except where the wheels
            # spin: the ground, not the machine, limits there, the same for both), the
            # engine never stalled, the pump work delivered
            "follows_cycle": bool(np.max(err[~spin], initial=0.0) <= SPEED_TOLERANCE
                                  and np.min(c["w_ice"]) >= 0.5 * eng.idle_rpm * RPM
                                  and short <= PUMP_TOLERANCE_PCT)}


def charge_correction(C_s: float, V_s0: float, V_s_end: float, w_opt: float,
                      eng: EngineMaps | None = None) -> dict[str, float]:
    """``Δm_f = ΔE_sc/(η LHV)`` (g) for the supercapacitor's net energy change
    ``ΔE_sc = C_s (V_s,end² − V_s0²)/2`` (J), ``η`` the engine's efficiency at ``Q_opt``."""
    eng = eng or EngineMaps()
    dE = 0.5 * C_s * (V_s_end**2 - V_s0**2)
    bsfc = eng.bsfc(w_opt, float(eng.path_torque(w_opt)))
    eta = 3.6e6 / (bsfc * eng.lhv_J_per_g)
    return {"delta_E_sc_J": dE, "eta_Q_opt": eta, "delta_fuel_g": dE / (eta * eng.lhv_J_per_g)}


def _cycle_for(name: str) -> Cycle:
    return load_cycle(name, empty_mass=14.4e3)


def _hybrid_metrics(hyb, eng: EngineMaps) -> dict[str, Any]:
    v = hyb.values
    corr = charge_correction(v["st.C_s"], v["V_s0"], float(hyb.columns["V_s"][-1]),
                             v["w_opt"], eng)
    burnt = hyb.summary["fuel_g"]
    hm = machine_metrics(hyb.columns, burnt - corr["delta_fuel_g"], eng)
    diss = hyb.result.energy_balance.dissipated
    t, mode = hyb.columns["t"], hyb.columns["mode"]
    dt = np.diff(t, append=t[-1])
    hm.update({f"time_{m}_s": float(dt[mode == k].sum()) for k, m in enumerate(MODES)})
    hm["q_req_clamped"] = bool(hyb.strategy.Q_req()[1])
    hm.update({"fuel_burnt_g": burnt, "charge_correction_g": corr["delta_fuel_g"],
               "V_s0": float(v["V_s0"]), "V_s_end": float(hyb.columns["V_s"][-1]),
               "charge_correction_pct": 100 * corr["delta_fuel_g"] / burnt,
               "delta_E_sc_J": corr["delta_E_sc_J"], "eta_Q_opt": corr["eta_Q_opt"],
               "electric_losses_J": float(sum(x for k, x in diss.items()
                                              if k.split(".")[0] in ("em1", "em2", "st"))),
               "energy_balance": hyb.summary["energy_balance"]})
    return hm


def _savings(conv_g: float, hyb_g: float) -> float:
    return 100 * (conv_g - hyb_g) / conv_g


def repeated_hybrid(cyc: Cycle, *, n: int = REPEATS, kind: str = "elastic",
                    overrides: Mapping[str, float] | None = None,
                    eng: EngineMaps | None = None) -> dict[str, Any]:
    """The charge-sustaining check by repetition: the hybrid runs the cycle ``n`` times
    back to back (:meth:`hewl.cycle.Cycle.repeated`), the strategy carrying its state from
    one repetition to the next; rule (7) keeps the supercapacitor's voltage near its band
    (a few volts beyond ``V_s,up`` at most, where ``Q_min`` still charges at rest), so the
    correction per cycle shrinks as ``1/n``. Returns the fuel per
    cycle, burnt and charge-sustaining (g), the correction per cycle, and the end voltage."""
    eng = eng or EngineMaps()
    run = simulate_hewl(cyc.repeated(n), kind=kind, overrides=overrides)
    hm = _hybrid_metrics(run, eng)
    return {"repeats": n, "fuel_g": hm["fuel_g"] / n, "fuel_burnt_g": hm["fuel_burnt_g"] / n,
            "charge_correction_g": hm["charge_correction_g"] / n,
            "charge_correction_pct": hm["charge_correction_pct"], "V_s_end": hm["V_s_end"],
            "time_MIN_s": hm["time_MIN_s"] / n, "time_REQ_s": hm["time_REQ_s"] / n,
            "follows_cycle": hm["follows_cycle"]}


def compare_cycle(cycle: str | Cycle, *, overrides: Mapping[str, float] | None = None,
                  kind: str = "elastic", losses: bool = True, repeated: bool = True,
                  fair: bool = True) -> tuple[dict[str, Any], Any, Any]:
    """Both machines on one cycle: the comparison entry and the two runs (the hybrid's run
    is the one with ``overrides``' own ``loss_model``, default off). ``fair``: also the
    like-for-like comparison (:mod:`hewl.fair`): the charge-sustaining hybrid
    (``charge_sustaining``), the conventional machine's work-speed band
    (``work_speed_band``) and the savings over it (``savings_fair``). The runs are the
    tasks of :func:`hewl.compare_runs.cycle_tasks`, run here one after the other."""
    from .compare_runs import assemble, cycle_tasks, run_tasks

    cyc = cycle if isinstance(cycle, Cycle) else _cycle_for(cycle)
    tasks = cycle_tasks(cyc, overrides=overrides, kind=kind, losses=losses,
                        repeated=repeated, fair=fair)
    done = dict(zip(tasks, run_tasks(list(tasks.values()))))
    return assemble(cyc, done, overrides=overrides)


def variant_key(overrides: Mapping[str, float] | None) -> tuple[str, float]:
    """The entry key and ``loss_model`` value of the hybrid with the other electric path:
    ``("hybrid_lossless", 0.0)`` (Table I's machines) when ``overrides`` (over the
    defaults) has the loss model, else ``("hybrid_losses", 1.0)``."""
    on = bool({**defaults(), **(overrides or {})}["loss_model"])
    return ("hybrid_lossless", 0.0) if on else ("hybrid_losses", 1.0)


def like_for_like_summary(entry: Mapping[str, Any]) -> dict[str, Any]:
    """The summary line of a cycle's like-for-like comparison (``result["like_for_like"]``)."""
    cs, sv = entry["charge_sustaining"], entry["savings_fair"]
    return {"hybrid_g": cs["fuel_g"], "method": cs["method"], "V_s0": cs["V_s0"],
            "residual_kJ": cs["residual_kJ"], "residual_g": cs["residual_g"],
            "runs": len(cs["runs"]),
            "conventional_g": {k: b["fuel_g"] for k, b in entry["work_speed_band"].items()},
            "savings_pct": sv["each"], "savings_low_pct": sv["low"],
            "savings_high_pct": sv["high"], "following_notes": entry["following"]["notes"],
            "losses_same": entry["loss_symmetry"]["same"]}


def compare(cycles: Iterable[str] = DEFAULT_CYCLES, *, overrides: Mapping[str, float] | None = None,
            losses: bool = True, repeated: bool = True, fair: bool = True, ems: bool = False,
            jobs: int = 1) -> tuple[dict[str, Any], dict[str, tuple[Any, Any]]]:
    """``{"cycles": {name: entry}}`` and the runs by cycle name; ``ems`` adds each cycle's
    rows of rule (7), ECMS, A-ECMS, the DP replayed and the DP bound
    (:func:`hewl.ems_rows.ems_rows`) as ``entry["ems"]``, rule (7)'s being the like-for-like
    ``charge_sustaining`` (with ``fair``). ``jobs``: processes for the runs (the tasks of
    :mod:`hewl.compare_runs`, every cycle's at once; the same result as ``jobs=1``, digit
    for digit); with more than one the runs come back as
    :class:`hewl.compare_runs.RunView` (their columns, summary and parameters)."""
    from .postprocess import default_solver, hewl_provenance

    cycles = list(cycles)
    out: dict[str, Any] = {"cycles": {}}
    runs = {}
    with progress_bar(len(cycles), "compare", unit="cycle") as bar:
        entries = (_compare_pooled(cycles, overrides, losses, repeated, fair, jobs, bar)
                   if jobs > 1 else None)
        for i, name in enumerate(cycles):
            if entries is None:
                bar.set_postfix_str(name)
                entry, hyb, conv = compare_cycle(name, overrides=overrides, losses=losses,
                                                 repeated=repeated, fair=fair)
            else:
                entry, hyb, conv = entries[i]
            key = pathlib.Path(name).stem if os.sep in name or name.endswith(".csv") else name
            if ems:
                from .ems_rows import ems_rows
                entry["ems"] = ems_rows(name, overrides, conventional=False,
                                        rule7=entry.get("charge_sustaining"))
            out["cycles"][key] = entry
            runs[key] = (hyb, conv)
            if "charge_sustaining" in entry:
                out.setdefault("like_for_like", {})[key] = like_for_like_summary(entry)
            if entries is None:
                bar.update()
    out["provenance"] = hewl_provenance(cycles=cycles, model="elastic", overrides=overrides,
                                        solver=default_solver(), losses=losses,
                                        repeated=repeated)
    return out, runs


def _compare_pooled(cycles: list[str], overrides, losses: bool, repeated: bool, fair: bool,
                    jobs: int, bar) -> list[tuple[dict[str, Any], Any, Any]]:
    """:func:`compare_cycle` of every cycle, their tasks on ``jobs`` processes
    (:func:`hewl.compare_runs.schedule`); ``bar`` counts the cycles done."""
    from .compare_runs import assemble, cycle_tasks, run_tasks, schedule

    cycs = [_cycle_for(name) for name in cycles]
    per = [cycle_tasks(c, overrides=overrides, losses=losses, repeated=repeated, fair=fair,
                       view=True) for c in cycs]
    order, after = schedule(per)
    left = [len(t) for t in per]

    def done(j: int) -> None:
        i = order[j][0]
        left[i] -= 1
        if not left[i]:
            bar.set_postfix_str(cycles[i])
            bar.update()

    values = run_tasks([per[i][k] for i, k in order], jobs, done, after)
    got: list[dict[str, Any]] = [{} for _ in cycs]
    for (i, k), v in zip(order, values):
        got[i][k] = v
    return [assemble(c, {k: got[i][k] for k in per[i]}, overrides=overrides)
            for i, c in enumerate(cycs)]


#: the one-at-a-time sensitivity grid: parameter → values (SI); the middle ones are defaults
SENSITIVITY_GRID: dict[str, tuple[float, ...]] = {
    "pump_offset": (0.0, 10e3, 20e3),
    "st.C_s": (25.0, 50.0, 100.0),
    "Delta_T": (15.0, 30.0, 60.0),
}
#: Δ_T acts only in rule (7)'s REQ mode; where the first cycle never enters it, the
#: sensitivity also runs these values on the cycle that does (:func:`sensitivity_all`)
REQ_CYCLE, REQ_DELTA_T = "paper", (15.0, 30.0, 60.0, 120.0)
SENSITIVITY_COLUMNS = ("cycle", "parameter", "value", "fuel_conventional_g", "fuel_hybrid_g",
                       "savings_pct", "fuel_hybrid_losses_g", "savings_losses_pct",
                       "charge_correction_g", "hybrid_time_REQ_s", "hybrid_q_req_clamped",
                       "conventional_pump_shortfall_pct", "conventional_follows_cycle",
                       "hybrid_follows_cycle")


#: what the conventional machine does not read (the hybrid's electric path, planetary set,
#: strategy and controllers): a sensitivity point that changes only these reuses its run
_HYBRID_ONLY_PREFIXES = ("st.", "em1.", "em2.", "pg.", "loss.")
_HYBRID_ONLY = frozenset({"loss_model", "Delta_T", "V_s_min", "V_s_low", "V_s_ref", "V_s_up",
                          "w_opt", "w_min", "k1", "k2", "V_s0", "V_dc0", "V_dc_ref", "w_dc",
                          "T_dc", "K_P_ice", "K_I_ice", "K_P1", "K_I1", "K_P2", "K_I2",
                          "tau_s", "ice_rate"})


def _conventional_key(ov: Mapping[str, float]) -> tuple:
    vals = defaults()
    vals.update(ov)
    return tuple(sorted((k, float(x)) for k, x in vals.items()
                        if k not in _HYBRID_ONLY and not k.startswith(_HYBRID_ONLY_PREFIXES)))


def _conventional_point(cyc: Cycle, ov: Mapping[str, float]) -> tuple[float, float, bool]:
    eng = EngineMaps()
    cr = simulate_conventional(cyc, overrides=ov)
    cm = machine_metrics(cr.columns, cr.summary["fuel_g"], eng)
    return cr.summary["fuel_g"], cm["pump_shortfall_pct"], cm["follows_cycle"]


def _hybrid_point(cyc: Cycle, ov: Mapping[str, float]) -> dict[str, Any]:
    import warnings

    with warnings.catch_warnings():
        # a clamped Q_req is part of the grid being swept; the row says so
        warnings.filterwarnings("ignore", message="Q_req for Delta_T", category=UserWarning)
        return _hybrid_metrics(simulate_hewl(cyc, overrides=ov), EngineMaps())


def sensitivity(cycle: str | Cycle = "realistic", grid: Mapping[str, Iterable[float]] | None = None,
                *, overrides: Mapping[str, float] | None = None, losses: bool = True,
                workers: int = 1) -> list[dict[str, Any]]:
    """Savings with each parameter of ``grid`` (default :data:`SENSITIVITY_GRID`) varied
    alone, the others at ``overrides`` or their defaults: one row per (parameter, value)
    with the columns :data:`SENSITIVITY_COLUMNS` (``None`` for the loss model's columns
    when ``losses`` is false). The conventional machine is run once per distinct value of
    what it reads (the hybrid's own parameters, e.g. ``st.C_s`` and ``Delta_T``, reuse its
    run); the hybrid at every point. The runs are
    independent: ``workers > 1`` runs them on that many processes, same rows."""
    cyc = cycle if isinstance(cycle, Cycle) else _cycle_for(cycle)
    base = dict(overrides or {})
    points = [(name, float(val), {**base, name: float(val)})
              for name, vals in (grid or SENSITIVITY_GRID).items() for val in vals]
    ckeys = [_conventional_key(ov) for _, _, ov in points]
    first: dict[tuple, Mapping[str, float]] = {}  # one run per set of what it reads
    for key, (_, _, ov) in zip(ckeys, points):
        first.setdefault(key, ov)
    tasks: list[tuple] = [(_conventional_point, cyc, ov) for ov in first.values()]
    for _, _, ov in points:
        tasks.append((_hybrid_point, cyc, {**ov, "loss_model": 0.0}))
        if losses:
            tasks.append((_hybrid_point, cyc, {**ov, "loss_model": 1.0}))
    from .compare_runs import run_tasks

    out = iter(run_tasks(tasks, workers))
    conv = {k: next(out) for k in first}
    rows = []
    for (name, val, ov), key in zip(points, ckeys):
        m_conv, short, conv_ok = conv[key]
        hm = next(out)
        row = {"cycle": cyc.name, "parameter": name, "value": val,
               "fuel_conventional_g": m_conv,
               "fuel_hybrid_g": hm["fuel_g"], "savings_pct": _savings(m_conv, hm["fuel_g"]),
               "fuel_hybrid_losses_g": None, "savings_losses_pct": None,
               "charge_correction_g": hm["charge_correction_g"],
               "hybrid_time_REQ_s": hm["time_REQ_s"],
               "hybrid_q_req_clamped": hm["q_req_clamped"],
               "conventional_pump_shortfall_pct": short,
               "conventional_follows_cycle": conv_ok,
               "hybrid_follows_cycle": hm["follows_cycle"]}
        if losses:
            lm = next(out)
            row.update(fuel_hybrid_losses_g=lm["fuel_g"],
                       savings_losses_pct=_savings(m_conv, lm["fuel_g"]))
        rows.append(row)
    return rows


def _comparable(r: Mapping[str, Any]) -> str:
    bad = [m for m in ("conventional", "hybrid") if not r[f"{m}_follows_cycle"]]
    if not bad:
        return "yes"
    why = " and ".join(bad) + " off the cycle"
    if "conventional" in bad and r.get("conventional_pump_shortfall_pct", 0.0) > \
            PUMP_TOLERANCE_PCT:
        why += f" (pump work short by {r['conventional_pump_shortfall_pct']:.1f} %)"
    return "no: " + why


def sensitivity_all(cycle: str | Cycle = "realistic",
                    grid: Mapping[str, Iterable[float]] | None = None, *,
                    overrides: Mapping[str, float] | None = None, losses: bool = True,
                    workers: int = 1) -> list[dict[str, Any]]:
    """:func:`sensitivity` on ``cycle`` (over ``grid``); when its hybrid never entered the
    REQ mode at any ``Delta_T`` (so that ``Delta_T`` could change nothing), also
    ``Delta_T`` over :data:`REQ_DELTA_T` on :data:`REQ_CYCLE`, which enters it."""
    rows = sensitivity(cycle, grid, overrides=overrides, losses=losses, workers=workers)
    name = cycle.name if isinstance(cycle, Cycle) else str(cycle)
    if name != REQ_CYCLE and all(r["hybrid_time_REQ_s"] == 0.0 for r in rows
                                 if r["parameter"] == "Delta_T"):
        rows += sensitivity(REQ_CYCLE, {"Delta_T": REQ_DELTA_T}, overrides=overrides,
                            losses=losses, workers=workers)
    return rows


def sensitivity_md(rows: list[Mapping[str, Any]]) -> str:
    """The sensitivity rows as a Markdown table."""
    def f(x):
        return "—" if x is None else f"{x:.1f}"

    out = ["| cycle | parameter | value | conventional [g] | hybrid [g] | savings [%] | "
           "hybrid, losses [g] | savings, losses [%] | charge corr. [g] | REQ [s] | "
           "Q_req clamped | "
           "pump shortfall [%] | comparable |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['cycle']} | {r['parameter']} | {r['value']:g} | "
                   f"{r['fuel_conventional_g']:.1f} | "
                   f"{r['fuel_hybrid_g']:.1f} | {r['savings_pct']:.1f} | "
                   f"{f(r['fuel_hybrid_losses_g'])} | {f(r['savings_losses_pct'])} | "
                   f"{r['charge_correction_g']:+.1f} | {r['hybrid_time_REQ_s']:.1f} | "
                   f"{'yes' if r.get('hybrid_q_req_clamped') else 'no'} | "
                   f"{r['conventional_pump_shortfall_pct']:.1f} | {_comparable(r)} |")
    return "# Savings sensitivity (one parameter at a time)\n\n" + "\n".join(out) + "\n"


def _fig_sensitivity(rows):
    """One panel per (cycle, parameter): the savings where both machines are comparable,
    else the hybrid's own charge-sustaining fuel (its savings would be against a machine
    that did not do the cycle's work)."""
    from matplotlib.figure import Figure

    groups = list(dict.fromkeys((r["cycle"], r["parameter"]) for r in rows))
    units = {"pump_offset": ("pump-load offset [kW]", 1e-3), "st.C_s": ("C_s [F]", 1.0),
             "Delta_T": ("Δ_T [s]", 1.0)}
    fig = Figure(figsize=(3.6 * len(groups), 3.8), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(groups)))
    for ax, (cyc, n) in zip(axes, groups):
        rs = [r for r in rows if (r["cycle"], r["parameter"]) == (cyc, n)]
        lab, k = units.get(n, (n, 1.0))
        x = [r["value"] * k for r in rs]
        ok = all(_comparable(r) == "yes" for r in rs)
        key, lkey = (("savings_pct", "savings_losses_pct") if ok else
                     ("fuel_hybrid_g", "fuel_hybrid_losses_g"))
        ax.plot(x, [r[key] for r in rs], "o-", label="Table I machines")
        if all(r[lkey] is not None for r in rs):
            ax.plot(x, [r[lkey] for r in rs], "s--", label="with loss model")
        ax.set_xlabel(lab)
        ax.set_ylabel("fuel savings vs conventional [%]" if ok else
                      "hybrid fuel, charge-sustaining [g]")
        ax.set_title(cyc if ok else f"{cyc} (conventional not comparable)", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("Sensitivity (charge-sustaining, one parameter at a time)")
    return fig


def write_sensitivity(rows: list[Mapping[str, Any]], out: str | os.PathLike, *,
                      figures: bool = True) -> list[pathlib.Path]:
    """``sensitivity.csv``, ``sensitivity.md`` and ``sensitivity.png`` into ``out``."""
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    lines = [",".join(SENSITIVITY_COLUMNS)]
    for r in rows:
        lines.append(",".join("" if r[c] is None else (str(r[c]) if isinstance(r[c], (str, bool))
                                                       else repr(float(r[c])))
                              for c in SENSITIVITY_COLUMNS))
    files = [atomic_write(out / "sensitivity.csv", "\n".join(lines) + "\n"),
             atomic_write(out / "sensitivity.md", sensitivity_md(rows))]
    if figures:
        from .figures import save_figure
        files.append(save_figure(_fig_sensitivity(rows), out / "sensitivity.png"))
    return files


#: the machines' rows of comparison.md's table, in order: (entry key, label). A module
#: that adds a machine to an entry (its metrics by :func:`machine_metrics`) appends its
#: row here; an entry without the key has no such row.
MACHINE_ROWS: list[tuple[str, str]] = [
    ("hybrid", "hybrid"), ("conventional", "conventional (1800 rpm)"),
    ("hybrid_lossless", "hybrid, Table I electric path"),
    ("hybrid_losses", "hybrid, loss model"),
]


def _fair_md(cyc: str, e: Mapping[str, Any]) -> str:
    """The like-for-like note of a cycle (:func:`_fair`)."""
    cs, band, sv = e["charge_sustaining"], e["work_speed_band"], e["savings_fair"]
    slope = ("—" if cs["slope_g_per_MJ"] is None else
             f"{cs['slope_g_per_MJ']:.1f} g/MJ measured over {len(cs['runs'])} runs")
    if cs["method"] == "zero":
        how = (f"the run from V_s0 = {cs['V_s0']:.2f} V ends at {cs['V_s_end']:.2f} V "
               f"(within {cs['tolerance_V']:g} V)")
    elif cs["method"] == "interpolated":
        lo, hi = cs["span_kJ"]
        how = ("the end voltage jumps across the start voltage (rule (7)'s latch), so no "
               "run ends where it started: the fuel interpolated in the stored energy "
               "between the two runs that bracket the jump at V_s0 ≈ "
               f"{cs['V_s0']:.2f} V (ΔE_sc {lo:+.0f} and {hi:+.0f} kJ)")
    else:
        how = ("no start voltage in the window sustains the charge: the fuel at "
               "ΔE_sc = 0 on the runs' fuel/stored-energy line")
    convs = ", ".join(f"{k} rpm: {b['fuel_g']:.1f} g" for k, b in band.items())
    sym = e.get("loss_symmetry")
    symtxt = ""
    if sym:
        symtxt = (" Losses: gearbox/axle η {0[0]:g} / {0[1]:g}, fuel cut {1[0]:g} / {1[1]:g}, "
                  "engine inertia {2[0]:g} / {2[1]:g} kg m² (hybrid / conventional: "
                  "{3}); pump drive {4[0]:g} (electric) / {4[1]:g} (gears)."
                  ).format(sym["eta_gb"], sym["fuel_cut"], sym["J_engine"],
                           "the same" if sym["same"] else "NOT the same", sym["eta_pd"])
    fol = e.get("following", {})
    h = fol.get("hybrid", cs["following"])
    foltxt = (f" Cycle following, measured alike: the hybrid leaves the speed profile for "
              f"{h['speed_unmet_s']:.1f} s and {h['pump_unmet_pct']:.1f} % of the pump work "
              "undone; the conventional machine " +
              ", ".join(f"{k} rpm: {c['speed_unmet_s']:.1f} s, {c['pump_unmet_pct']:.1f} %"
                        for k, c in fol.get("conventional", {}).items()) +
              f"; distance driven against the profile's: hybrid {h['distance_pct']:+.1f} %, "
              "conventional " + " / ".join(f"{c['distance_pct']:+.1f}" for c in
                                           fol.get("conventional", {}).values()) +
              " %; wheels beyond the tyres' peak slip (the ground limits there, not the "
              f"machine): hybrid {h['wheel_slip_s']:.1f} s, conventional " +
              " / ".join(f"{c['wheel_slip_s']:.1f}" for c in
                         fol.get("conventional", {}).values()) + " s. ")
    notes = fol.get("notes", [])
    said = "; ".join(notes)
    foltxt += (said[0].upper() + said[1:] + "." if notes else
               "Neither machine fails to follow where the other does.")
    return (f"- **{cyc}**, like for like ({cs['method']}): {how}; the hybrid "
            f"charge-sustaining burns **{cs['fuel_g']:.1f} g** (residual "
            f"{cs['residual_kJ']:+.1f} kJ of stored energy, {cs['residual_g']:+.2f} g of fuel); "
            f"fuel per stored energy {slope}, against {cs['assumed_g_per_MJ']:.1f} g/MJ "
            f"assumed by the correction. Conventional at the operator's work speed {convs}: "
            f"saving **{sv['low']:.1f} … {sv['high']:.1f} %**.{symtxt}{foltxt}")


def like_for_like_md(result: Mapping[str, Any]) -> str:
    """The like-for-like comparison of every cycle as one Markdown table (empty without
    it)."""
    lfl = result.get("like_for_like")
    if not lfl:
        return ""
    speeds = sorted({k for r in lfl.values() for k in r["conventional_g"]}, key=float)
    rows = ["| cycle | hybrid, charge-sustaining [g] | method (runs) | residual [kJ] / [g] | "
            + " / ".join(speeds) + " rpm: conventional [g] | saving, like for like [%] | "
            "cycle following |",
            "|---|---|---|---|---|---|---|"]
    for cyc, r in lfl.items():
        conv = " / ".join(f"{r['conventional_g'][k]:.1f}" if k in r["conventional_g"]
                          else "—" for k in speeds)
        each = r["savings_pct"]
        mid = f" ({each['1800']:.1f} at 1800 rpm)" if "1800" in each else ""
        fol = "; ".join(r["following_notes"]) or "alike"
        rows.append(f"| {cyc} | {r['hybrid_g']:.1f} | {r['method']} ({r['runs']}) | "
                    f"{r['residual_kJ']:+.1f} / {r['residual_g']:+.2f} | {conv} | "
                    f"**{r['savings_low_pct']:.1f} … {r['savings_high_pct']:.1f}**{mid} | "
                    f"{fol} |")
    return "## Like for like\n\n" + "\n".join(rows) + "\n"


def table_md(result: Mapping[str, Any]) -> str:
    """The comparison as Markdown: the machines' table (:data:`MACHINE_ROWS`), the
    like-for-like table (:func:`like_for_like_md`) and a note per cycle."""
    rows = ["| cycle | machine | fuel [g] | fuel [L] | g/kWh wheel | g/kWh pump | "
            "w_ice std [rpm] | T_ice std [N m] | path share | speed rms err [m/s] |",
            "|---|---|---|---|---|---|---|---|---|---|"]

    def f(x, fmt):
        return "—" if x is None else format(x, fmt)

    notes = []
    for cyc, e in result["cycles"].items():
        for key, label in MACHINE_ROWS:
            if key not in e:
                continue
            d = e[key]
            rows.append(f"| {cyc} | {label} | {d['fuel_g']:.1f} | {d['fuel_L']:.3f} | "
                        f"{f(d['g_per_kWh_wheel'], '.0f')} | {f(d['g_per_kWh_pump'], '.0f')} | "
                        f"{d['w_ice_std'] / RPM:.0f} | {d['T_ice_std']:.0f} | "
                        f"{100 * d['path_share']:.0f} % | {d['speed_rms_error']:.3f} |")
        h = e["hybrid"]
        for m, _ in MACHINE_ROWS:
            if m in e and not e[m]["follows_cycle"]:
                notes.append(f"- **{cyc}**: the {m} machine does NOT follow the cycle (speed "
                             f"error up to {e[m]['speed_max_error']:.2f} m/s, engine down to "
                             f"{e[m]['w_ice_min'] / RPM:.0f} rpm, pump work short by "
                             f"{e[m]['pump_shortfall_pct']:.1f} %): its fuel is not "
                             "comparable.")
        notes.append(f"- **{cyc}**: savings {e['savings_pct']:.1f} % (corrected by "
                     "ΔE_sc/(η(Q_opt) LHV)); "
                     f"{e['savings_uncorrected_pct']:.1f} % on the fuel burnt. Hybrid "
                     f"charge correction {h['charge_correction_g']:+.1f} g "
                     f"({h['charge_correction_pct']:+.1f} % of {h['fuel_burnt_g']:.1f} g; "
                     f"ΔE_sc = {h['delta_E_sc_J'] / 1e3:+.0f} kJ, η(Q_opt) = "
                     f"{h['eta_Q_opt']:.3f}).")
        if "repeated" in h:
            pr = h["repeated"]
            notes.append(f"- **{cyc}**, the cycle {pr['repeats']} times in a row: the hybrid "
                         f"burns {pr['fuel_burnt_g']:.1f} g per cycle, charge correction "
                         f"{pr['charge_correction_g']:+.1f} g per cycle (V_s ends at "
                         f"{pr['V_s_end']:.1f} V), charge-sustaining {pr['fuel_g']:.1f} g: "
                         f"savings {e['savings_repeated_pct']:.1f} %.")
        if "savings_fair" in e:
            notes.append(_fair_md(cyc, e))
        if "ems" in e:
            from .ems_rows import ems_md
            notes.append(ems_md(cyc, e["ems"]))
        for key, what in (("hybrid_losses", "with the electric loss model"),
                          ("hybrid_lossless", "with Table I's electric path (lossless)")):
            if key not in e:
                continue
            tag, hl = key.removeprefix("hybrid_"), e[key]
            notes.append(f"- **{cyc}**, {what}: savings "
                         f"{e[f'savings_{tag}_pct']:.1f} % (corrected), "
                         f"{e[f'savings_{tag}_uncorrected_pct']:.1f} % on the fuel burnt; "
                         f"electric losses {hl['electric_losses_J'] / 1e3:.0f} kJ against "
                         f"{h['electric_losses_J'] / 1e3:.0f} kJ in the hybrid; charge "
                         f"correction {hl['charge_correction_g']:+.1f} g" +
                         (f"; {hl['repeated']['repeats']} cycles in a row: "
                          f"{hl['repeated']['fuel_g']:.1f} g per "
                          f"cycle, savings {e[f'savings_{tag}_repeated_pct']:.1f} %."
                          if "repeated" in hl else "."))
    from .postprocess import provenance_md

    tail = "\n" + provenance_md(result["provenance"]) if "provenance" in result else ""
    lfl = like_for_like_md(result)
    return ("# Hybrid vs conventional wheel loader\n\n" + "\n".join(rows) + "\n\n"
            + (lfl + "\n" if lfl else "") + "\n".join(notes) + "\n" + tail)


def _margins(width: float, height: float, *, left: float = 0.75, right: float = 0.2,
             bottom: float = 0.5, top: float = 0.35) -> dict[str, float]:
    """Fixed margins (inches → figure fractions) of a figure ``width`` × ``height``
    (inches): the labels are of known size, and matplotlib's constrained layout measured
    every text of a figure before drawing it (a third of the figures' time)."""
    return dict(left=left / width, right=1 - right / width, bottom=bottom / height,
                top=1 - top / height)


def _fig_bsfc(runs, eng: EngineMaps):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 6.5))
    ax = fig.subplots(gridspec_kw=_margins(9, 6.5))
    w = np.linspace(700, 2250, 100) * RPM
    T = np.linspace(0, 1250, 100)
    W, TT = np.meshgrid(w, T)
    full = eng.full_load_torque(W)
    bsfc = np.where((TT >= eng.low_torque_Nm) & (TT <= full),
                    eng.fuel_rate_v(W, np.maximum(TT, 1.0)) * 3.6e6 / np.maximum(W * TT, 1.0),
                    np.nan)
    cs = ax.contour(W / RPM, TT, bsfc, levels=[192, 194, 197, 200, 205, 210, 220, 235, 250,
                                               275, 300, 350], cmap="viridis", linewidths=0.8)
    ax.clabel(cs, fmt="%d", fontsize=7)
    ax.plot(w / RPM, eng.full_load_torque(w), "k", lw=1.5, label="full load")
    wp = np.linspace(eng.path_w_min, eng.path_meets_full_load(), 100)
    ax.plot(wp / RPM, eng.path_torque(wp), "m", lw=2, label="minimum-consumption path")
    for k, (name, (hyb, conv)) in enumerate(runs.items()):
        for run, mk, lab in ((hyb, "o", "hybrid"), (conv, "x", "conventional")):
            c = run.columns
            ax.plot(c["w_ice"][::5] / RPM, c["T_ice"][::5], mk, ms=2.5, alpha=0.5,
                    color=f"C{2 * k + (lab == 'conventional')}", label=f"{lab}, {name}")
    ax.set_xlabel("engine speed [rpm]")
    ax.set_ylabel("engine torque [N m]")
    ax.set_xlim(650, 2250)
    ax.set_ylim(0, 1300)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8, markerscale=3)
    ax.set_title("Engine operating points on the BSFC map (g/kWh)")
    return fig


def _fig_fuel(runs, result):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 3.2 * len(runs)))
    axes = np.atleast_1d(fig.subplots(len(runs), 1, gridspec_kw=dict(
        hspace=0.35, **_margins(10, 3.2 * len(runs), top=0.3))))
    for ax, (name, (hyb, conv)) in zip(axes, runs.items()):
        for run, lab in ((hyb, "hybrid (burnt)"), (conv, "conventional")):
            c = run.columns
            ax.plot(c["t"], cumulative_trapezoid(c["fuel_rate"], c["t"], initial=0), label=lab)
        h = result["cycles"][name]["hybrid"]
        ax.plot(hyb.columns["t"][-1], h["fuel_g"], "o", color="C0",
                label=f"hybrid, charge-sustaining (burnt − {h['charge_correction_g']:+.1f} g "
                      "of energy stored)")
        e = result["cycles"][name]
        title = f"{name}: savings {e['savings_pct']:.1f} %"
        if "savings_fair" in e:
            # like for like: the charge-sustaining hybrid, the conventional work-speed band
            T = hyb.columns["t"][-1]
            band = [b["fuel_g"] for b in e["work_speed_band"].values()] + \
                [e["conventional"]["fuel_g"]]
            ax.plot([T * 1.01] * 2, [min(band), max(band)], "-", color="C1", lw=4, alpha=0.5,
                    label="conventional, work speed " + " … ".join(
                        f"{k} rpm" for k in e["work_speed_band"]))
            ax.plot(T * 1.01, e["charge_sustaining"]["fuel_g"], "s", color="C2",
                    label=f"hybrid from V_s0 = {e['charge_sustaining']['V_s0']:.1f} V "
                          "(ends there)")
            sv = e["savings_fair"]
            title += f"; like for like {sv['low']:.1f} … {sv['high']:.1f} %"
        ax.set_ylabel("cumulative fuel [g]")
        ax.set_title(title)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[-1].set_xlabel("time [s]")
    return fig


def _fig_energy(result):
    from matplotlib.figure import Figure

    cycles = list(result["cycles"])
    fig = Figure(figsize=(10, 2.6 * len(cycles) + 0.8))
    axes = np.atleast_1d(fig.subplots(len(cycles), 1, gridspec_kw=dict(
        hspace=0.55, **_margins(10, 2.6 * len(cycles) + 0.8, left=1.25, right=1.45,
                                top=0.3))))
    for ax, name in zip(axes, cycles):
        e = result["cycles"][name]
        cb = e["conventional"]["energy_balance"]

        def hybrid_parts(m):
            hb = m["energy_balance"]
            return [("engine losses", hb["engine_losses_J"]),
                    ("electric losses", m["electric_losses_J"]),
                    ("driveline friction", hb["dissipated_J"] - m["electric_losses_J"]),
                    ("pumps", hb["pumps_J"]), ("load (wheels)", hb["load_J"]),
                    ("storage", hb["stored_change_J"])]

        rows = {
            "hybrid": hybrid_parts(e["hybrid"]),
            **{label: hybrid_parts(e[key]) for key, label in
               (("hybrid_losses", "hybrid, loss model"),
                ("hybrid_lossless", "hybrid, Table I")) if key in e},
            "conventional": [("engine losses", cb["engine_losses_J"]),
                             ("converter", cb["converter_loss_J"]),
                             ("clutch (inching)", cb.get("clutch_loss_J", 0.0)),
                             ("gearbox", cb["gearbox_loss_J"]), ("brake", cb["brake_J"]),
                             ("driveline friction", cb["driveline_friction_J"]),
                             ("pumps", cb["pumps_J"]), ("load (wheels)", cb["load_J"]),
                             ("storage", cb["stored_change_J"])],
        }
        colors = {}
        for y, (m, parts) in enumerate(rows.items()):
            left = 0.0
            for lab, val in parts:
                val = max(val, 0.0) / 1e6
                col = colors.setdefault(lab, f"C{len(colors)}")
                ax.barh(y, val, left=left, color=col, label=lab if lab not in
                        ax.get_legend_handles_labels()[1] else None)
                left += val
        ax.set_yticks(range(len(rows)), list(rows))
        ax.set_xlabel("energy over the cycle [MJ] (fuel = bar length)")
        ax.set_title(f"{name}: fuel → engine losses → converter/electric losses → wheels, "
                     "pumps, storage")
        ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    return fig


def write_comparison(result: Mapping[str, Any], runs, out: str | os.PathLike, *,
                     figures: bool = True) -> list[pathlib.Path]:
    """``comparison.json``, ``comparison.md`` and the figures into ``out``."""
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = [atomic_write(out / "comparison.json", json.dumps(result, indent=2) + "\n"),
             atomic_write(out / "comparison.md", table_md(result))]
    if figures:
        from .figures import save_figure
        eng = EngineMaps()
        for name, fig in (("operating_points.png", _fig_bsfc(runs, eng)),
                          ("cumulative_fuel.png", _fig_fuel(runs, result)),
                          ("energy_flow.png", _fig_energy(result))):
            files.append(save_figure(fig, out / name))
    return files
