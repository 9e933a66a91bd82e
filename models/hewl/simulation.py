"""``hewl simulate``: the HEWL on a work cycle, its results, summary and figures.

:func:`simulate_hewl` builds the reduced plant (:func:`hewl.plant.plant_model`), closes it
with the controllers and the cycle (:func:`hewl.control.closed_loop`), compiles it (cached:
a second run starts fast), integrates it, and post-processes the run into
:class:`HewlRun`: the result columns of ``results.csv`` (SI units, every 10 ms), the fuel
burnt (from the BSFC map at the engine's operating points), and the summary figures.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import tempfile
import time
from typing import Any, Mapping

import numpy as np
from scipy.integrate import trapezoid

import pog

from .control import closed_loop
from .cycle import Cycle, load_cycle
from .engine import RPM, EngineMaps
from .params import check_value, defaults
from .plant import KINDS, plant_model
from .strategy import MODES, Strategy

__all__ = ["HewlRun", "simulate_hewl", "parse_overrides", "strategy_from", "COLUMNS",
           "write_outputs"]

#: columns of results.csv, in order (SI units; mode as OPT/REQ/MAX/MIN, fuel_rate in g/s)
COLUMNS = ("t", "v_des", "v", "gear", "M_v", "F_l", "P_pp", "w_ice_des", "w_ice", "T_ice_des",
           "T_ice", "w_em1_des", "w_em1", "T_em1_des", "T_em1", "w_em2", "T_em2_des", "T_em2",
           "w_r", "T_r", "V_s", "V_dc", "mode", "fuel_rate")
DT_OUT = 0.01


def parse_overrides(pairs: list[str] | None) -> dict[str, float]:
    """``NAME=VALUE`` texts (a value may carry a unit, ``"40 F"``) → checked SI values.

    Raises :class:`pog.ParameterError` naming the parameter and what is valid."""
    from pog.units import to_si

    out: dict[str, float] = {}
    for item in pairs or []:
        if "=" not in item:
            raise pog.ParameterError(f"--set {item!r}: expected NAME=VALUE", where=item,
                                     hint="e.g. --set st.C_s=40 or --set Delta_T='20 s'")
        name, text = (s.strip() for s in item.split("=", 1))
        try:
            value = to_si(text, where=f"--set {name}")
            out[name] = check_value(name, value)
        except KeyError as exc:
            raise pog.ParameterError(str(exc).strip('"'), where=name,
                                     hint="hewl parameters are listed in docs/hewl.md") from None
        except ValueError as exc:
            raise pog.ParameterError(str(exc), where=name) from None
    return out


def strategy_from(values: Mapping[str, float], *, exact: bool = False) -> Strategy:
    """The energy-management data from the parameter values."""
    return Strategy(V_min=values["V_s_min"], V_low=values["V_s_low"], V_ref=values["V_s_ref"],
                    V_up=values["V_s_up"], Delta_T=values["Delta_T"], C_s=values["st.C_s"],
                    w_opt=values["w_opt"], w_min=values["w_min"], k1=values["k1"],
                    k2=values["k2"], exact=exact)


@dataclasses.dataclass
class HewlRun:
    """One simulated cycle: ``columns`` (name → array, SI), ``summary`` (the figures of
    ``summary.json``) and the raw :class:`pog.Result`."""

    columns: dict[str, np.ndarray]
    summary: dict[str, Any]
    result: pog.Result
    cycle: Cycle
    strategy: Strategy
    values: dict[str, float]


def simulate_hewl(cycle: str | Cycle = "paper", *, kind: str = "elastic",
                  overrides: Mapping[str, float] | None = None, exact_qreq: bool = False,
                  progress: bool | None = None, cache_dir: str | None = None,
                  method: str = "auto", rtol: float = 1e-6, atol: float = 1e-6) -> HewlRun:
    """Simulate the HEWL on ``cycle`` (a shipped name, a CSV path, or a :class:`Cycle`)."""
    if kind not in KINDS:
        raise pog.ModelError(f"unknown model variant {kind!r}", where="--model",
                             hint="use " + " or ".join(KINDS))
    values = defaults()
    values.update(overrides or {})
    strategy = strategy_from(values, exact=exact_qreq)
    cyc = cycle if isinstance(cycle, Cycle) else load_cycle(cycle, empty_mass=14.4e3)
    if values["pump_offset"]:
        cyc = cyc.with_pump_offset(values["pump_offset"])
    wall0 = time.perf_counter()
    plant = plant_model(kind, values)
    loop = closed_loop(plant, cyc, values, strategy)
    wall1 = time.perf_counter()
    compiled = pog.compile_model(loop, cache_dir=cache_dir)
    wall2 = time.perf_counter()
    x0 = initial_state(values, strategy)
    res = pog.simulate(compiled, (0.0, cyc.duration), x0, method=method, rtol=rtol,
                       atol=atol, dt_out=DT_OUT, progress=progress, params=_runtime(values))
    wall3 = time.perf_counter()
    wall = wall3 - wall0
    columns = _columns(res, cyc, values, strategy.engine)
    summary = _summary(columns, res, cyc, strategy, plant, kind, wall)
    # where the wall time goes (s): model building, compiling (or the cache hit),
    # integrating, post-processing into the columns and the summary
    summary["timing_s"] = {"model": wall1 - wall0, "compile": wall2 - wall1,
                           "simulate": wall3 - wall2,
                           "postprocess": time.perf_counter() - wall3,
                           "method": res.stats.get("method", method)}
    return HewlRun(columns, summary, res, cyc, strategy, values)


def initial_state(values: Mapping[str, float], strategy: Strategy) -> dict[str, float]:
    """Paper Sec. IV: at rest, the ICE at ``Q_opt``, ``V_s0``, ``V_dc0``; the controllers'
    integrators start at the steady state of ``Q_opt`` (ICE torque ``T_opt``, EM2 torque
    from eq. (5): ``T_s = −r_s T_c / (2 r_c)``) so that the run does not begin with a jump.
    A ``V_s0`` outside rule (7)'s ``OPT`` band starts in the mode it asks for
    (:meth:`Strategy.initial_mode`), at that mode's operating point."""
    q = strategy.point_of(strategy.initial_mode(values["V_s0"]))
    return {"pg.w_c": q.w, "st.V_s": values["V_s0"], "st.V_dc": values["V_dc0"],
            "ice_pi.I": q.T, "w_ice_des.y": q.w,
            "T_em2_des.I": -q.T * values["pg.r_s"] / (2 * values["pg.r_c"])}


def _runtime(values: Mapping[str, float]) -> dict[str, float]:
    """Overrides of the closed loop's own run-time parameters (controller gains)."""
    names = {"ice_pi.K_P": "K_P_ice", "ice_pi.K_I": "K_I_ice", "T_em2_des.K_P": "K_P2",
             "T_em2_des.K_I": "K_I2", "T_em1_des.K_P": "K_P1", "T_em1_des.K_I": "K_I1",
             "tau_s.value": "tau_s", "v_eps.value": "v_eps", "V_dc_ref.value": "V_dc_ref",
             "I_dc.K_I": "T_dc", "w_ice_des.rising": "ice_rate",
             "w_ice_des.falling": "ice_rate"}
    out = {k: values[v] for k, v in names.items()}
    out["C_rr_g.value"] = values["C_rr"] * 9.81
    out["I_dc.K_P"] = values["st.C_dc"] * values["w_dc"]
    return out


def _columns(res: pog.Result, cyc: Cycle, values, eng: EngineMaps) -> dict[str, np.ndarray]:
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
        "mode": mode_idx,
    }
    cols["fuel_rate"] = eng.fuel_rate_v(cols["w_ice"], cols["T_ice"])
    return cols


def _summary(c, res, cyc, strategy, plant, kind, wall) -> dict[str, Any]:
    t = c["t"]
    err = c["v"] - c["v_des"]
    fuel_g = float(trapezoid(c["fuel_rate"], t))
    modes, last = [], None
    for ti, m in zip(t, c["mode"]):
        if m != last:
            modes.append([round(float(ti), 4), MODES[m]])
            last = m
    # ICE on the path at steady state: samples where the mode has held for 2 s
    since = np.zeros_like(t)
    start = t[0]
    for i in range(len(t)):
        if i and c["mode"][i] != c["mode"][i - 1]:
            start = t[i]
        since[i] = t[i] - start
    steady = since >= 2.0
    dev = c["T_ice"] - strategy.engine.path_torque(c["w_ice"])
    eb = res.energy_balance
    lhv = strategy.engine.lhv_J_per_g
    return {
        "cycle": cyc.name, "model": kind, "duration_s": float(t[-1] - t[0]),
        "fuel_g": fuel_g, "fuel_L": fuel_g / strategy.engine.fuel_density_g_per_L,
        "fuel_energy_J": fuel_g * lhv,
        "energy_balance_error": _vehicle_balance(eb, fuel_g * lhv)["relative_error"],
        "energy_balance": _vehicle_balance(eb, fuel_g * lhv),
        "speed_rms_error": float(np.sqrt(np.mean(err**2))),
        "speed_max_error": float(np.max(np.abs(err))),
        "vdc_max_deviation": float(np.max(np.abs(c["V_dc"] - 750.0))),
        "vdc_max_deviation_pct": float(np.max(np.abs(c["V_dc"] - 750.0)) / 750.0 * 100),
        "vs_min": float(np.min(c["V_s"])), "vs_max": float(np.max(c["V_s"])),
        "vs_final": float(c["V_s"][-1]),
        "modes": modes,
        "ice_path_rms_deviation": float(np.sqrt(np.mean(dev[steady]**2))) if steady.any()
        else None,
        "ice_path_max_relative_deviation": float(np.max(np.abs(dev[steady]) /
                                                        strategy.engine.path_torque(
                                                            c["w_ice"][steady])))
        if steady.any() else None,
        "Q_req": {"w_rpm": strategy.Q_req()[0].w / RPM, "T_Nm": strategy.Q_req()[0].T},
        "wall_time_s": wall,
        "states": [plant.symbols.get(s, s.name) for s in plant.states],
    }


def _vehicle_balance(eb, fuel_J: float) -> dict[str, float]:
    """Energy of the whole vehicle over the run (J): fuel in; engine losses (fuel − shaft
    work: the engine is a map), stored, dissipated, load and pump energy out. Its closure is
    the plant's own (``eb``, the POG power balance integrated along the run)."""
    shaft = float(eb.supplied.get("ice", 0.0))
    pumps = -float(eb.supplied.get("st.pumps", 0.0))
    load = -float(eb.supplied.get("tr.load", 0.0))
    stored = float(sum(eb.stored_change.values()))
    dissipated = float(sum(eb.dissipated.values()))
    exchanged = float(sum(eb.exchanged.values()))
    engine_losses = fuel_J - shaft
    out = engine_losses + stored + dissipated + pumps + load - exchanged
    return {"fuel_J": fuel_J, "engine_shaft_J": shaft, "engine_losses_J": engine_losses,
            "stored_change_J": stored, "dissipated_J": dissipated, "pumps_J": pumps,
            "load_J": load, "exchanged_J": exchanged, "closure_J": fuel_J - out,
            "relative_error": (fuel_J - out) / fuel_J if fuel_J else float(eb.relative_error),
            "plant_relative_error": float(eb.relative_error)}


def write_outputs(run: HewlRun, out: str | os.PathLike, *, figures: bool = True) -> list[pathlib.Path]:
    """Write ``results.csv``, ``summary.json`` and the figures into ``out`` (created).
    Each file is written to a temporary name and renamed, so that none looks complete
    before it is."""
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    c = run.columns
    header = ",".join(COLUMNS)
    rows = [header]
    for i in range(len(c["t"])):
        cells = []
        for k in COLUMNS:
            v = c[k][i]
            cells.append(MODES[int(v)] if k == "mode" else f"{float(v):.9g}")
        rows.append(",".join(cells))
    written.append(_atomic_write(out / "results.csv", "\n".join(rows) + "\n"))
    written.append(_atomic_write(out / "summary.json", json.dumps(run.summary, indent=2) + "\n"))
    if figures:
        from .figures import fig7, fig8, fig9
        for name, f in (("fig7.png", fig7), ("fig8.png", fig8), ("fig9.png", fig9)):
            fig = f(run)
            tmp = out / f".{name}.partial.png"
            fig.savefig(tmp, dpi=110)
            os.replace(tmp, out / name)
            written.append(out / name)
    return written


def _atomic_write(path: pathlib.Path, text: str) -> pathlib.Path:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".partial")
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)
    os.replace(tmp, path)
    return path


def _timing(s: Mapping[str, Any]) -> str:
    t = s.get("timing_s")
    if not t:
        return ""
    sim = max(t.get("simulate", 0.0), 1e-9)
    return (f" (model {t.get('model', 0):.2f} s, compile {t.get('compile', 0):.2f} s, "
            f"simulation {sim:.3f} s = {s['duration_s'] / sim:.0f}× real time)")


def summary_table(summary: Mapping[str, Any]) -> str:
    """A short table of the run for the terminal."""
    s = summary
    lines = [
        f"HEWL, {s['model']} model, cycle {s['cycle']!r} ({s['duration_s']:.1f} s)",
        f"  fuel                 {s['fuel_g']:10.1f} g   ({s['fuel_L']:.3f} L)",
        f"  speed error          {s['speed_rms_error']:10.4f} m/s rms, "
        f"{s['speed_max_error']:.4f} m/s max",
        f"  V_dc deviation       {s['vdc_max_deviation']:10.3f} V max "
        f"({s['vdc_max_deviation_pct']:.3f} %)",
        f"  V_s                  {s['vs_min']:10.1f} … {s['vs_max']:.1f} V",
        "  modes                " + " → ".join(m for _, m in s["modes"]),
        f"  energy balance       {s['energy_balance_error']:10.2e} (relative closure)",
        f"  wall time            {s['wall_time_s']:10.2f} s" + _timing(s),
    ]
    if s.get("ice_path_rms_deviation") is not None:
        lines.insert(5, f"  ICE off the path     {s['ice_path_rms_deviation']:10.3f} N m rms "
                        "at steady state")
    return "\n".join(lines)



