"""The post-processing of one HEWL run: the result columns, the fuel and the summary.

:func:`result_columns` turns a :class:`pog.Result` of the closed loop into the columns of
``results.csv`` (:data:`COLUMNS`, SI units; the machines' torques ``T = K_q I_q`` (N m);
the fuel rate (g/s) read from the BSFC map at the engine's operating points).
:func:`run_summary` reduces them to the figures of ``summary.json``: fuel burnt
``m_f = ∫ ṁ_f dt`` (g), speed tracking errors (m/s), the ``V_dc`` deviation (V), the range
of ``V_s`` (V), the mode sequence, the ICE's distance from the minimum-consumption path at
steady state (N m) and the vehicle's energy balance (:func:`vehicle_balance`, J).
:func:`results_csv` writes the columns as the text of ``results.csv``.
"""

from __future__ import annotations

import pathlib
from typing import Any, Mapping

import numpy as np

import pog
from pog.io import content_hash, provenance

from .cycle import Cycle
from .engine import RPM, EngineMaps
from .feasibility import feasibility
from .transmission import tyre_force
from .strategy import MODES, Strategy

__all__ = ["COLUMNS", "V_DC_NOMINAL", "STEADY_AFTER_S", "result_columns", "run_summary",
           "vehicle_balance", "mode_sequence", "results_csv", "cycle_record",
           "hewl_provenance", "default_solver", "provenance_md"]

#: columns of results.csv, in order (SI units; mode as OPT/REQ/MAX/MIN, fuel_rate in g/s;
#: I_em1, I_em2 the inverters' phase-current amplitudes √(I_d² + I_q²), I_L the DC/DC's
#: current into the bus, I_s the supercapacitor's (A, positive discharging); w_ice_cap the
#: ICE speed the bus can absorb, which caps the set point (rad/s, hewl.buscap; nan where the
#: energy management has no cap, the DP replay))
COLUMNS = ("t", "v_des", "v", "gear", "M_v", "F_l", "P_pp", "w_ice_des", "w_ice", "T_ice_des",
           "T_ice", "w_em1_des", "w_em1", "T_em1_des", "T_em1", "w_em2", "T_em2_des", "T_em2",
           "w_r", "T_r", "V_s", "V_dc", "mode", "fuel_rate", "I_em1", "I_em2", "I_L", "I_s",
           "F_b", "T_gl", "w_w", "F_tyre", "slip", "wheel_spin", "w_ice_cap")
#: the DC bus's nominal voltage (V; the paper's ``V_dc_ref``), from which the summary's
#: ``V_dc`` deviation is measured
V_DC_NOMINAL = 750.0
#: how long a mode must have held for the ICE to count as at steady state (s)
STEADY_AFTER_S = 2.0


def result_columns(res: pog.Result, cyc: Cycle, values: Mapping[str, float],
                   eng: EngineMaps) -> dict[str, np.ndarray]:
    """The columns :data:`COLUMNS` of a run ``res`` of the HEWL closed loop on ``cyc``
    (name → array on the run's output grid, SI; ``mode`` as the integer index of
    :data:`hewl.strategy.MODES`)."""
    t = res.t
    mode_idx = np.rint(res["mode"]).astype(int)
    Kq1, Kq2 = values["em1.K_q"], values["em2.K_q"]
    cols = {
        "t": t, "v_des": res["v_des"], "v": res["tr.v"],
        "gear": np.asarray(cyc.value("gear", t), dtype=float), "M_v": res["M_v"],
        "F_l": res["F_l"], "P_pp": res["P_pp"],
        "w_ice_des": res["w_ice_des"], "w_ice": res["w_ice"],
        "T_ice_des": res["T_ice_des"], "T_ice": res["T_ice"],
        "w_em1_des": res["w_em1_des"], "w_em1": res["w_em1"],
        "T_em1_des": res["T_em1_des"], "T_em1": Kq1 * res["em1.I_q"],
        "w_em2": res["w_em2"], "T_em2_des": res["T_em2_des"], "T_em2": Kq2 * res["em2.I_q"],
        "w_r": res["w_r"], "T_r": res["T_r"], "V_s": res["st.V_s"], "V_dc": res["st.V_dc"],
        "mode": mode_idx, "F_b": res["F_brake"], "T_gl": res["T_gb_loss"], "w_w": res["tr.w_w"],
        # the tyres' force: the slip curve, or Table I's spring and damper K_v ∥ d_v
        "F_tyre": tyre_force(values, res["tr.w_w"], res["tr.v"], res["M_v"],
                             slip="tr.F_v" not in res,
                             F_v=res["tr.F_v"] if "tr.F_v" in res else None),
    }
    cols["fuel_rate"] = eng.fuel_rate_v(cols["w_ice"], cols["T_ice"])
    for em in ("em1", "em2"):
        cols[f"I_{em}"] = np.hypot(res[f"{em}.I_d"], res[f"{em}.I_q"])
    cols["I_L"], cols["I_s"] = res["I_L"], res["I_s"]
    cols["w_ice_cap"] = res["w_cap"] if "w_cap" in res else np.full(len(t), np.nan)
    cols.update(wheel_columns(values, cols["w_w"], cols["v"], "tr.F_v" not in res))
    return cols


def wheel_columns(values: Mapping[str, float], w_w, v, slip_tyre: bool) -> dict[str, Any]:
    """``slip`` (the wheels' slip ratio, :func:`hewl.transmission.slip_ratio`) and
    ``wheel_spin`` (1 where it lies beyond the slip curve's peak: the wheels spin or lock,
    the ground gives no more; always 0 with the linear tyre, which has no such limit)."""
    from .transmission import peak_slip, slip_ratio

    s = slip_ratio(values, w_w, v)
    spin = (np.abs(s) > peak_slip(values)) if slip_tyre else np.zeros(s.shape, dtype=bool)
    return {"slip": s, "wheel_spin": spin.astype(float)}


def mode_sequence(t: np.ndarray, mode: np.ndarray) -> list[list]:
    """``[[time (s), mode name], ...]``: each mode of the run from the time it is entered."""
    modes, last = [], None
    for ti, m in zip(t, mode):
        if m != last:
            modes.append([round(float(ti), 4), MODES[m]])
            last = m
    return modes


def _steady(t: np.ndarray, mode: np.ndarray) -> np.ndarray:
    """The samples where the mode has held for :data:`STEADY_AFTER_S` seconds."""
    since = np.zeros_like(t)
    start = t[0]
    for i in range(len(t)):
        if i and mode[i] != mode[i - 1]:
            start = t[i]
        since[i] = t[i] - start
    return since >= STEADY_AFTER_S


def run_summary(c: Mapping[str, np.ndarray], res: pog.Result, cyc: Cycle,
                strategy: Strategy, plant: pog.Model, kind: str,
                wall: float, values: Mapping[str, float] | None = None) -> dict[str, Any]:
    """The figures of ``summary.json`` from the columns ``c`` of the run ``res`` of the
    ``kind`` plant ``plant`` on ``cyc`` (module docstring); ``wall`` is the run's wall
    time (s)."""
    t = c["t"]
    err = c["v"] - c["v_des"]
    # the trapezoidal rule as scipy.integrate.trapezoid forms it (scipy.integrate is not
    # imported for one sum: a tenth of a second of every command)
    rate = c["fuel_rate"]
    fuel_g = float((np.diff(t) * (rate[1:] + rate[:-1]) / 2.0).sum())
    # ICE on the path at steady state
    steady = _steady(t, c["mode"])
    dev = c["T_ice"] - strategy.engine.path_torque(c["w_ice"])
    lhv = strategy.engine.lhv_J_per_g
    balance = vehicle_balance(res.energy_balance, fuel_g * lhv)
    vdc_dev = float(np.max(np.abs(c["V_dc"] - V_DC_NOMINAL)))
    # the deviation the DC/DC's control really achieves, from its own reference
    bus_dev = float(np.max(np.abs(c["V_dc"] - res["V_dc_ref"])))
    return {
        "cycle": cyc.name, "model": kind, "duration_s": float(t[-1] - t[0]),
        "fuel_g": fuel_g, "fuel_L": fuel_g / strategy.engine.fuel_density_g_per_L,
        "fuel_energy_J": fuel_g * lhv,
        "energy_balance_error": balance["relative_error"],
        "energy_balance": balance,
        "speed_rms_error": float(np.sqrt(np.mean(err**2))),
        "speed_max_error": float(np.max(np.abs(err))),
        "vdc_max_deviation": vdc_dev,
        "vdc_max_deviation_pct": vdc_dev / V_DC_NOMINAL * 100,
        "dc_bus_deviation_V": bus_dev,
        "vs_min": float(np.min(c["V_s"])), "vs_max": float(np.max(c["V_s"])),
        "vs_final": float(c["V_s"][-1]),
        "modes": mode_sequence(t, c["mode"]),
        "ice_path_rms_deviation": float(np.sqrt(np.mean(dev[steady]**2))) if steady.any()
        else None,
        "ice_path_max_relative_deviation": float(np.max(np.abs(dev[steady]) /
                                                        strategy.engine.path_torque(
                                                            c["w_ice"][steady])))
        if steady.any() else None,
        "Q_req": {"w_rpm": strategy.Q_req()[0].w / RPM, "T_Nm": strategy.Q_req()[0].T},
        "wall_time_s": wall,
        "feasibility": feasibility(c, values) if values is not None else None,
        "states": [plant.symbols.get(s, s.name) for s in plant.states],
    }


def vehicle_balance(eb: pog.EnergyBalance, fuel_J: float) -> dict[str, float]:
    """Energy of the whole vehicle over the run (J): fuel in, and the stored energy events
    added (a step of the vehicle mass at speed: ``½ ΔM v²`` with no power flowing); engine
    losses (fuel − shaft work: the engine is a map), stored, dissipated, load and pump
    energy out. Its closure is the plant's own (``eb``, the POG power balance integrated
    along the run)."""
    shaft = float(eb.supplied.get("ice", 0.0))
    pumps = -float(eb.supplied.get("st.pumps", 0.0))
    load = -float(eb.supplied.get("tr.load", 0.0))
    # the service brake's and the gearbox/axle loss's work (effort sources the control
    # drives: dissipation outside the graph's own elements)
    brake = -float(eb.supplied.get("brake", 0.0))
    axle = -float(eb.supplied.get("gb_loss", 0.0))
    stored = float(sum(eb.stored_change.values()))
    dissipated = float(sum(eb.dissipated.values()))
    exchanged = float(sum(eb.exchanged.values()))
    events = float(sum(eb.at_events.values()))
    engine_losses = fuel_J - shaft
    out = (engine_losses + stored + dissipated + pumps + load + brake + axle - exchanged
           - events)
    return {"fuel_J": fuel_J, "engine_shaft_J": shaft, "engine_losses_J": engine_losses,
            "stored_change_J": stored, "dissipated_J": dissipated, "pumps_J": pumps,
            "load_J": load, "brake_J": brake, "gearbox_loss_J": axle,
            "exchanged_J": exchanged, "at_events_J": events,
            "closure_J": fuel_J - out,
            "relative_error": (fuel_J - out) / fuel_J if fuel_J else float(eb.relative_error),
            "plant_relative_error": float(eb.relative_error)}


def results_csv(c: Mapping[str, np.ndarray]) -> str:
    """The text of ``results.csv``: a header of :data:`COLUMNS`, then one line per sample
    (9 significant digits; ``mode`` by name)."""
    # column by column over Python floats, then the rows joined: a cell per ``c[k][i]``
    # (a numpy scalar each) cost 1.7 times as much; what is left is float formatting
    cols = [[MODES[m] for m in np.asarray(c[k]).astype(int).tolist()] if k == "mode" else
            ["%.9g" % v for v in np.asarray(c[k], dtype=float).tolist()] for k in COLUMNS]
    return "\n".join([",".join(COLUMNS), *map(",".join, zip(*cols))]) + "\n"


def cycle_record(cycle: str | Cycle) -> dict[str, Any]:
    """``{"name", "source", "sha256"}`` of a cycle (a shipped name, a CSV path or a
    :class:`Cycle`): the content hash of its file's bytes (what ``sha256sum`` prints), or,
    for a cycle made in Python, of its breakpoints."""
    from .cycle import load_cycle

    cyc = cycle if isinstance(cycle, Cycle) else load_cycle(cycle)
    src = pathlib.Path(cyc.source) if cyc.source else None
    if src is not None and src.is_file():
        digest = content_hash(src)
    else:
        digest = content_hash({k: [np.asarray(t).tolist(), np.asarray(v).tolist()]
                               for k, (t, v) in cyc.breakpoints.items()})
    return {"name": cyc.name, "source": cyc.source or None, "sha256": digest}


def hewl_provenance(*, cycle: str | Cycle | None = None, cycles=None, model: str | None = None,
                    overrides: Mapping[str, float] | None = None, exact_qreq: bool = False,
                    solver: Mapping[str, Any] | None = None, **fields: Any) -> dict[str, Any]:
    """The provenance record (:func:`pog.io.provenance`) of a hewl output: the versions,
    commit and command line, and ``cycle`` (or ``cycles``: :func:`cycle_record` each),
    ``model`` (the variant), every override (SI), ``exact_qreq`` and ``solver`` (method
    and tolerances), plus ``fields``."""
    rec: dict[str, Any] = {}
    if cycle is not None:
        rec["cycle"] = cycle_record(cycle)
    if cycles is not None:
        rec["cycles"] = [cycle_record(c) for c in cycles]
    rec.update(model=model, overrides={k: float(v) for k, v in (overrides or {}).items()},
               exact_qreq=bool(exact_qreq), solver=dict(solver or {}))
    rec.update(fields)
    return provenance(**rec)


def default_solver() -> dict[str, Any]:
    """The solver of :func:`hewl.simulation.simulate_hewl` when none is given: its
    ``method``, ``rtol`` and ``atol`` defaults (read from its signature, so that they
    stay right when they change)."""
    import inspect

    from .simulation import simulate_hewl

    ps = inspect.signature(simulate_hewl).parameters
    return {k: ps[k].default for k in ("method", "rtol", "atol") if k in ps}


def provenance_md(rec: Mapping[str, Any]) -> str:
    """A provenance record as a short Markdown paragraph for a report's end."""
    v = rec.get("versions", {})
    libs = ", ".join(f"{k} {x}" for k, x in v.items() if x)
    commit = rec.get("git_commit") or "no git checkout"
    cmd = " ".join(rec.get("command", []))
    return (f"*Produced by pog {rec.get('pog')} ({commit}; {libs}) on "
            f"{rec.get('created_utc')}: `{cmd}`.*\n")
