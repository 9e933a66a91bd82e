"""``hewl optimize``: the optimal energy management of a cycle (DP bound, quasi-static ECMS),
against rule (7), with its trajectory, summary and figures.

:func:`optimize` runs :func:`hewl.optimal.dynamic_programming` on the quasi-static model
(:mod:`hewl.quasistatic`) and, for ``method="ecms"``, the ECMS whose constant equivalence
factor starts from the DP's co-state and is tuned to end the cycle where it started
(:func:`hewl.optimal.tune_ecms`). ``forward`` simulates the cycle with closed-loop
energy managements too (``hewl simulate --strategy``, the elastic model: rule (7), and the
real-time ECMS and A-ECMS at the DP's co-state, :mod:`hewl.ecms`; ``rule7=True`` is
``forward=("rule7",)``). The fuel of ECMS and of every forward run is made
charge-sustaining as ``hewl compare`` does (:func:`hewl.compare.charge_correction`: the
stored energy at the engine's efficiency at ``Q_opt``) and, too, at the DP's co-state (the
fuel a stored joule is worth to the optimum), so that the DP bound, ECMS and rule (7) are
compared on the same cycle and parameters.

Outputs (:func:`write_optimize`): ``trajectory.csv`` (units in the header), ``summary.json``
and the figures ``energy.png`` (stored energy and ``V_s`` over time), ``bsfc.png`` (engine
operating points on the BSFC map) and ``fuel.png`` (cumulative fuel).
"""

from __future__ import annotations

import json
import pathlib
from typing import Any, Mapping

import numpy as np

import pog
from pog.io import atomic_write

from .cycle import Cycle, load_cycle
from .engine import RPM
from .optimal import DPResult, check_grids, dynamic_programming, tune_ecms
from .params import defaults
from .quasistatic import QuasiStaticModel

__all__ = ["optimize", "write_optimize", "trajectory_csv", "summary_text", "METHODS",
           "TRAJECTORY_COLUMNS"]

METHODS = ("dp", "ecms")
#: the closed-loop strategies ``optimize`` may simulate beside the optimum: key of the
#: result and the summary, label in the table and the figures
FORWARD = {"rule7": ("rule7", "rule (7)"), "ecms": ("ecms_forward", "ECMS, closed loop"),
           "aecms": ("aecms_forward", "A-ECMS, closed loop")}
#: trajectory.csv: column → (unit, source column)
TRAJECTORY_COLUMNS = {
    "t": "s", "E": "J", "V_s": "V", "w_c": "rad/s", "T_c": "N m", "engine_off": "",
    "T_em2": "N m", "w_em2": "rad/s", "P_em2": "W", "T_em1": "N m", "w_em1": "rad/s",
    "P_em1": "W", "P_s": "W", "fuel_rate": "g/s", "fuel": "g", "costate": "g/J",
}


def optimize(cycle: str | Cycle = "paper", *, method: str = "dp",
             overrides: Mapping[str, float] | None = None, n_E: int = 201, n_w: int = 50,
             n_T: int = 20, dt: float = 0.1, engine_off: bool = False, s: float | None = None,
             rule7: bool = False, forward: tuple[str, ...] = ()) -> dict[str, Any]:
    """The optimum on ``cycle``: ``{"dp": DPResult, "ecms": DPResult or None, "rule7": {…}
    or None, "ecms_forward": …, "aecms_forward": …, "summary": {…}, "qs":
    QuasiStaticModel}``. ``s`` (g/J) fixes the ECMS's equivalence factor instead of tuning
    it from the DP (the quasi-static and the closed-loop ECMS alike); ``forward``: the
    closed-loop strategies to simulate too (``rule7``, ``ecms``, ``aecms``)."""
    if method not in METHODS:
        raise pog.ParameterError(f"unknown method {method!r}", where="--method",
                                 hint="use " + " or ".join(METHODS))
    check_grids(n_E, n_w, n_T)
    forward = tuple(dict.fromkeys((("rule7",) if rule7 else ()) + tuple(forward)))
    for name in forward:
        if name not in FORWARD:
            from pog.names import suggest
            raise pog.ParameterError(f"unknown closed-loop strategy {name!r}"
                                     f"{suggest(name, FORWARD)}", where="--forward",
                                     hint="use " + ", ".join(FORWARD))
    cyc = cycle if isinstance(cycle, Cycle) else load_cycle(cycle)
    values = defaults()
    values.update(overrides or {})
    if values.get("pump_offset"):
        cyc = cyc.with_pump_offset(values["pump_offset"])
        values["pump_offset"] = 0.0  # now part of the cycle
    qs = QuasiStaticModel(cyc, values, dt=dt)
    opts = dict(n_w=n_w, n_T=n_T, engine_off=engine_off)
    dp = dynamic_programming(qs, n_E=n_E, **opts)
    out: dict[str, Any] = {"dp": dp, "ecms": None, "qs": qs,
                           **{FORWARD[k][0]: None for k in FORWARD}}
    summary: dict[str, Any] = {"cycle": cyc.name, "duration_s": cyc.duration,
                               "method": method, "dp": _clean(dp.info)}
    if method == "ecms":
        from .optimal import ecms

        if s is None:
            e = tune_ecms(qs, dp.info["costate_g_per_J"]["median"], **opts)
        else:
            e = ecms(qs, s, **opts)
        e.info.update(_gaps(dp, e.fuel_g, e.E[-1] - e.E[0], values))
        out["ecms"] = e
        summary["ecms"] = _clean(e.info)
    lam = dp.info["costate_g_per_J"]["median"]
    for name in forward:
        key = FORWARD[name][0]
        out[key] = r = _forward(cyc, overrides or {}, name,
                                None if name == "rule7" else (s if s is not None else lam))
        C = values["st.C_s"]
        r.update(_gaps(dp, r["fuel_burnt_g"], 0.5 * C * (r["V_s_end_V"] ** 2
                                                         - values["V_s0"] ** 2), values))
        summary[key] = {k: v for k, v in r.items() if k != "columns"}
    summary["limits"] = qs.limits_report()
    out["summary"] = summary
    return out


def _gaps(dp: DPResult, burnt: float, dE: float, values: Mapping[str, float]) -> dict:
    """A run's fuel made charge-sustaining two ways, and each one's gap to the DP bound (%):
    as ``hewl compare`` does (the stored energy ``dE`` (J) at the engine's efficiency at
    ``Q_opt``, :func:`hewl.compare.charge_correction`) and at the DP's co-state (what a
    joule in the store is worth to the optimum)."""
    from .compare import charge_correction

    C = float(values["st.C_s"])
    V0 = float(values["V_s0"])
    V1 = float(np.sqrt(V0**2 + 2 * dE / C))
    hewl = burnt - charge_correction(C, V0, V1, values["w_opt"])["delta_fuel_g"]
    lam = dp.info["costate_g_per_J"]["median"]
    at_costate = burnt - lam * dE
    pct = lambda m: 100 * (m - dp.fuel_g) / dp.fuel_g  # noqa: E731
    return {"fuel_corrected_g": hewl, "gap_to_dp_pct": pct(hewl),
            "fuel_costate_corrected_g": at_costate, "gap_to_dp_costate_pct": pct(at_costate)}


def _forward(cyc: Cycle, overrides: Mapping[str, float], strategy: str,
             s: float | None) -> dict[str, Any]:
    """A closed-loop energy management on the same cycle (``hewl simulate --strategy``,
    elastic model; ``s`` the ECMS's equivalence factor, g/J): fuel burnt, end voltage and
    the run's columns for the figures."""
    from .simulation import simulate_hewl

    ov = {k: v for k, v in overrides.items() if k != "pump_offset"}
    run = simulate_hewl(cyc, overrides=ov, strategy=strategy, s=s)
    c = run.columns
    out = {"fuel_burnt_g": run.summary["fuel_g"], "V_s_end_V": float(c["V_s"][-1]),
           "model": "elastic", "strategy": strategy}
    if s is not None:
        out["s_g_per_J"] = s
    return {**out,
            "columns": {k: c[k] for k in ("t", "w_ice", "T_ice", "V_s", "fuel_rate")}}


def _clean(info: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in info.items() if k != "limits"}


def trajectory_csv(res: DPResult, C_s: float) -> str:
    """The trajectory as CSV text, one row per step start and the end state, units in the
    header (:data:`TRAJECTORY_COLUMNS`)."""
    n = len(res.t)
    cols = dict(res.columns)
    data = {"t": np.r_[res.t, res.t[-1] + (res.t[1] - res.t[0] if n > 1 else 0.0)],
            "E": res.E, "V_s": np.sqrt(2 * np.maximum(res.E, 0) / C_s),
            "fuel": np.r_[0.0, np.cumsum(cols["fuel_rate"]) * (res.t[1] - res.t[0])]}
    for name in TRAJECTORY_COLUMNS:
        if name not in data:
            col = cols.get(name)
            data[name] = np.r_[col, np.nan] if col is not None else np.full(n + 1, np.nan)
    head = ",".join(f"{k} [{u}]" if u else k for k, u in TRAJECTORY_COLUMNS.items())
    rows = np.column_stack([data[k] for k in TRAJECTORY_COLUMNS])
    lines = [head] + [",".join("" if not np.isfinite(x) else f"{x:.10g}" for x in r)
                      for r in rows]
    return "\n".join(lines) + "\n"


def summary_text(summary: Mapping[str, Any]) -> str:
    """A short table for the terminal."""
    d = summary["dp"]
    lines = [f"optimal energy management, cycle {summary['cycle']!r} "
             f"({summary['duration_s']:.1f} s, {d['steps']} steps of {d['dt_s']:g} s)",
             f"  DP fuel bound        {d['fuel_g']:10.1f} g   (V_s {d['V_s_start_V']:.1f} → "
             f"{d['V_s_end_V']:.1f} V; grid {d['grid_points']} × {d['engine_points']} "
             f"engine points, {d['wall_s']:.1f} s)",
             f"  DP co-state          {d['costate_g_per_J']['median'] * 3.6e6:10.1f} g/kWh "
             "(median of -dJ/dE)"]
    for key, label, burnt in (("ecms", "ECMS", "fuel_g"),
                              *((k, lab, "fuel_burnt_g") for k, lab in FORWARD.values())):
        r = summary.get(key)
        if r:
            factor = (f", s = {r['s_g_per_J'] * 3.6e6:.1f} g/kWh" if "s_g_per_J" in r else "")
            lines.append(f"  {label:<20} {r['fuel_corrected_g']:10.1f} g   "
                         f"(burnt {r[burnt]:.1f} g, V_s end {r['V_s_end_V']:.1f} V{factor}; "
                         f"{r['gap_to_dp_pct']:+.2f} % over DP; at the co-state "
                         f"{r['fuel_costate_corrected_g']:.1f} g, "
                         f"{r['gap_to_dp_costate_pct']:+.2f} %)")
    na = summary["limits"]["not_applied"]
    if na:
        lines.append("  limits not applied   " + ", ".join(na))
    return "\n".join(lines)


def write_optimize(result: Mapping[str, Any], out: str | pathlib.Path, *,
                   figures: bool = True) -> list[pathlib.Path]:
    """``trajectory.csv`` (of the method asked), ``summary.json`` and the figures."""
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    qs = result["qs"]
    main = result["ecms"] if result["summary"]["method"] == "ecms" else result["dp"]
    written = [atomic_write(out / "trajectory.csv", trajectory_csv(main, qs.C_s)),
               atomic_write(out / "summary.json",
                            json.dumps(result["summary"], indent=2, default=float) + "\n")]
    if figures:
        from .figures import save_figure
        for name, f in (("energy.png", _fig_energy), ("bsfc.png", _fig_bsfc),
                        ("fuel.png", _fig_fuel)):
            written.append(save_figure(f(result), out / name))
    return written


def _series(result):
    """(label, t, V_s, w, T, fuel rate) of each strategy in the result."""
    C = result["qs"].C_s
    for key, label in (("dp", "DP (bound)"), ("ecms", "ECMS")):
        r = result[key]
        if r is not None:
            yield (label, np.r_[r.t, r.t[-1] + result["qs"].demand.dt],
                   np.sqrt(2 * r.E / C), r.columns["w_c"], r.columns["T_c"],
                   r.columns["fuel_rate"], r.t)
    for key, label in FORWARD.values():
        if result.get(key) is not None:
            c = result[key]["columns"]
            yield (label, c["t"], c["V_s"], c["w_ice"], c["T_ice"], c["fuel_rate"], c["t"])


FORWARD_LABELS = {lab for _, lab in FORWARD.values()}


def _fig_energy(result):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4.5), layout="constrained")
    ax = fig.subplots()
    C = result["qs"].C_s
    for label, t, V, *_ in _series(result):
        ax.plot(t, V, label=label)
    ax2 = ax.secondary_yaxis("right", functions=(
        lambda V: 0.5 * C * V**2 / 1e6, lambda E: np.sqrt(2 * np.maximum(E, 0) * 1e6 / C)))
    ax2.set_ylabel("stored energy [MJ]")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("supercapacitor voltage $V_s$ [V]")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(f"Stored energy, cycle {result['summary']['cycle']!r}")
    return fig


def _fig_bsfc(result):
    from matplotlib.figure import Figure

    from .figures import draw_bsfc_map

    fig = Figure(figsize=(9, 6.5), layout="constrained")
    ax = fig.subplots()
    draw_bsfc_map(ax, result["qs"].engine)
    marks = {"DP (bound)": ("o", 4), "ECMS": ("x", 4), "rule (7)": (".", 3),
             "ECMS, closed loop": ("+", 3), "A-ECMS, closed loop": ("1", 3)}
    for label, _, _, w, T, *_ in _series(result):
        on = w > 0
        m, ms = marks[label]
        ax.plot(w[on] / RPM, T[on], m, ms=ms, alpha=0.5, zorder=5, label=label)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title("Engine operating points on the BSFC map (g/kWh)")
    return fig


def _fig_fuel(result):
    from matplotlib.figure import Figure
    from scipy.integrate import cumulative_trapezoid

    fig = Figure(figsize=(10, 4.5), layout="constrained")
    ax = fig.subplots()
    dt = result["qs"].demand.dt
    for label, *_, rate, tr in _series(result):
        if label in FORWARD_LABELS:
            ax.plot(tr, cumulative_trapezoid(rate, tr, initial=0.0), label=label + ", burnt")
        else:
            ax.plot(np.r_[tr, tr[-1] + dt], np.r_[0.0, np.cumsum(rate) * dt], label=label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("cumulative fuel [g]")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("Cumulative fuel (burnt; the summary gives the charge-sustaining figures)")
    return fig
