"""``hewl simulate``: the HEWL on a work cycle, its results, summary and figures.

:func:`simulate_hewl` builds the reduced plant (:func:`hewl.plant.plant_model`), closes it
with the controllers and the cycle (:func:`hewl.control.closed_loop`), compiles it (cached:
a second run starts fast), integrates it, and post-processes the run
(:mod:`hewl.postprocess`) into :class:`HewlRun`: the result columns of ``results.csv`` (SI
units, every 10 ms), the fuel burnt (from the BSFC map at the engine's operating points),
and the summary figures.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import time
from typing import Any, Mapping

import numpy as np

import pog
from pog.io import atomic_write

from .control import closed_loop, runtime_parameters
from .cycle import Cycle, load_cycle
from .limits import envelope_check
from .params import check_value, defaults
from .plant import KINDS, plant_source
from .postprocess import result_columns, results_csv, run_summary
from .ecms import STRATEGIES, EcmsControl, dp_costate
from .strategy import Strategy

__all__ = ["HewlRun", "simulate_hewl", "parse_overrides", "strategy_from", "initial_state",
           "write_outputs", "summary_table", "check_set_points", "DT_OUT", "SET_POINTS"]

#: the output interval of a run (s): the rows of results.csv
DT_OUT = 0.01


def parse_overrides(pairs: list[str] | None) -> dict[str, float]:
    """``NAME=VALUE`` texts (a value may carry a unit, ``"40 F"``) → checked SI values.

    A unit must have the dimension of the parameter's unit in :data:`hewl.params.PARAMETERS`
    (``""``: dimensionless, so ``"92 %"`` is 0.92; ``"1306 rpm"`` for a rad/s parameter).
    Raises :class:`pog.ParameterError` naming the parameter and what is valid, or
    :class:`pog.UnitError` naming both dimensions."""
    from pog.units import to_si

    from .params import PARAMETERS

    out: dict[str, float] = {}
    for item in pairs or []:
        if "=" not in item:
            raise pog.ParameterError(f"--set {item!r}: expected NAME=VALUE", where=item,
                                     hint="e.g. --set st.C_s=40 or --set Delta_T='20 s'")
        name, text = (s.strip() for s in item.split("=", 1))
        try:
            declared = PARAMETERS[name].unit if name in PARAMETERS else None
            value = to_si(text, where=f"--set {name}", expect=declared, name=name)
            out[name] = check_value(name, value)
        except KeyError as exc:
            raise pog.ParameterError(str(exc).strip('"'), where=name,
                                     hint="hewl parameters are listed in docs/hewl.md") from None
        except ValueError as exc:
            raise pog.ParameterError(str(exc), where=name) from None
    return out


#: the supercapacitor voltage set points of rule (7), in the order they must increase
SET_POINTS = ("V_s_min", "V_s_low", "V_s_ref", "V_s_up", "V_s_full", "st.V_max")


def check_set_points(values: Mapping[str, float]) -> None:
    """Rule (7) needs ``V_s_min < V_s_low < V_s_ref < V_s_up``; else a
    :class:`pog.ParameterError` naming the two set points out of order and their values."""
    for lo, hi in zip(SET_POINTS, SET_POINTS[1:]):
        if not values[lo] < values[hi]:
            raise pog.ParameterError(
                f"the supercapacitor set points must increase ({' < '.join(SET_POINTS)}): "
                f"{lo} = {values[lo]:g} V is not below {hi} = {values[hi]:g} V",
                where=f"{lo}, {hi}",
                hint="the set points are " + ", ".join(f"{k} = {values[k]:g}"
                                                       for k in SET_POINTS) +
                     " V; change one of the two with --set")


def strategy_from(values: Mapping[str, float], *, exact: bool = False) -> Strategy:
    """The energy-management data from the parameter values (set points checked by
    :func:`check_set_points`)."""
    check_set_points(values)
    return Strategy(V_min=values["V_s_min"], V_low=values["V_s_low"], V_ref=values["V_s_ref"],
                    V_up=values["V_s_up"], V_full=values["V_s_full"], Delta_T=values["Delta_T"], C_s=values["st.C_s"],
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
    #: the compiled closed loop, for another run of the same cycle and structure
    #: (:func:`simulate_hewl`'s ``compiled``)
    compiled: pog.CompiledModel | None = None

    def _repr_html_(self) -> str:
        """Jupyter's view: the terminal's summary table (fuel, tracking, voltages, modes,
        energy balance, timing), then the run's own view."""
        import html

        return (f"<div><pre>{html.escape(summary_table(self.summary))}</pre>"
                f"{self.result._repr_html_()}</div>")


def simulate_hewl(cycle: str | Cycle = "paper", *, kind: str = "elastic",
                  overrides: Mapping[str, float] | None = None, exact_qreq: bool = False,
                  progress: bool | None = None, cache_dir: str | None = None,
                  method: str = "auto", rtol: float = 1e-6, atol: float = 1e-6,
                  compiled: pog.CompiledModel | None = None,
                  strategy: str = "rule7", s: float | None = None, energy=None) -> HewlRun:
    """Simulate the HEWL on ``cycle`` (a shipped name, a CSV path, or a :class:`Cycle`).

    ``strategy`` is the energy management: ``"rule7"`` (the paper's), ``"ecms"`` or
    ``"aecms"`` (:mod:`hewl.ecms`; ``s`` the equivalence factor in g/J, by default the
    median DP co-state of the cycle, :func:`hewl.ecms.dp_costate`); ``energy`` an
    energy-management object for :func:`hewl.control.closed_loop` instead (the DP replay,
    :mod:`hewl.replay`).

    ``compiled``: the closed loop of an earlier run (its ``run.compiled``) on the same
    cycle, ``kind``, energy management and parameters but for run-time ones
    (:func:`hewl.control.runtime_parameters`) and the initial state (a ``V_s0`` in the
    same mode of rule (7), :meth:`Strategy.initial_mode`: the state machine's initial
    mode is the loop's): it is simulated again, without building and compiling the loop
    (a start-voltage search, :mod:`hewl.fair`).

    On Ctrl-C the :class:`pog.SimulationInterruptedError` propagates with ``hewl_run``, the
    partial run post-processed (its summary marked ``partial``; ``None`` when nothing was
    computed), and ``hewl_cycle``, the cycle."""
    if kind not in KINDS:
        raise pog.ModelError(f"unknown model variant {kind!r}", where="--model",
                             hint="use " + " or ".join(KINDS))
    if strategy not in STRATEGIES:
        from pog.names import suggest
        raise pog.ParameterError(f"unknown strategy {strategy!r}{suggest(strategy, STRATEGIES)}",
                                 where="--strategy", hint="use " + ", ".join(STRATEGIES))
    if s is not None and strategy == "rule7":
        raise pog.ParameterError("an equivalence factor --s is for --strategy ecms or aecms",
                                 where="--s", hint="add --strategy ecms")
    strategy_name = strategy
    values = defaults()
    values.update(overrides or {})
    strategy = strategy_from(values, exact=exact_qreq)
    cyc = cycle if isinstance(cycle, Cycle) else load_cycle(cycle, empty_mass=14.4e3)
    if values["pump_offset"]:
        cyc = cyc.with_pump_offset(values["pump_offset"])
    wall0 = time.perf_counter()
    energy = energy_management(strategy_name, cyc, values, s) if energy is None else energy
    wall_em = time.perf_counter() - wall0
    # the plant before its derivation: a compiled model found by its source needs none
    if compiled is None:
        loop = closed_loop(plant_source(kind, values), cyc, values, strategy, energy=energy)
        wall1 = time.perf_counter()
        compiled = pog.compile_model(loop, cache_dir=cache_dir)
    else:
        wall1 = time.perf_counter()
    plant = _plant_states(compiled)
    wall2 = time.perf_counter()
    if energy is None:
        x0 = initial_state(values, strategy, cyc)
        params = runtime_parameters(values, strategy)
    else:
        x0 = initial_state(values, strategy, cyc, point=energy.initial_point(values, strategy))
        if hasattr(energy, "initial_states"):
            x0.update(energy.initial_states(values, strategy, cyc))
        params = {**runtime_parameters(values), **energy.runtime_parameters()}
    try:
        res = pog.simulate(compiled, (0.0, cyc.duration), x0, method=method, rtol=rtol,
                           atol=atol, dt_out=DT_OUT, progress=progress, params=params)
    except pog.SimulationInterruptedError as exc:
        # post-processed here, where the cycle, values and plant of the run are at hand
        exc.hewl_cycle = cyc
        exc.hewl_run = _partial_run(exc, cyc, values, strategy, plant, kind)
        raise
    wall3 = time.perf_counter()
    wall = wall3 - wall0
    columns = result_columns(res, cyc, values, strategy.engine)
    summary = run_summary(columns, res, cyc, strategy, plant, kind, wall, values)
    summary["electric_limits"] = envelope_check(columns, values)
    if energy is not None:
        summary["energy_management"] = energy.describe()
        summary["modes"] = [[0.0, summary["energy_management"]["strategy"].upper()]]
        if "s_ecms" in res:
            # the equivalence factor the run used (g/kWh): its spread is the adaptation
            sv = np.asarray(res["s_ecms"], dtype=float)
            summary["energy_management"]["s_g_per_kWh"] = {
                "min": float(sv.min()), "median": float(np.median(sv)), "max": float(sv.max())}
    # where the wall time goes (s): model building, compiling (or the cache hit),
    # integrating, post-processing into the columns and the summary
    summary["timing_s"] = {"energy_management": wall_em, "model": wall1 - wall0 - wall_em, "compile": wall2 - wall1,
                           "simulate": wall3 - wall2,
                           "postprocess": time.perf_counter() - wall3,
                           "method": res.stats.get("method", method)}
    return HewlRun(columns, summary, res, cyc, strategy, values, compiled)


@dataclasses.dataclass(frozen=True)
class _PlantStates:
    """The plant's states as :func:`hewl.postprocess.run_summary` lists them, read from
    the compiled loop (its plant's energy stores, :attr:`pog.CompiledModel.block_states`),
    so that a cache hit needs no derived plant."""

    states: tuple
    symbols: Mapping = dataclasses.field(default_factory=dict)


def _plant_states(compiled: pog.CompiledModel) -> _PlantStates:
    import sympy as sp

    n = max((stop for _, stop in compiled.block_states.values()), default=0)
    return _PlantStates(tuple(sp.Symbol(nm) for nm in compiled.state_names[:n]))


def _partial_run(exc: pog.SimulationInterruptedError, cyc: Cycle, values: dict[str, float],
                 strategy: Strategy, plant: _PlantStates, kind: str) -> HewlRun | None:
    """The run up to a Ctrl-C (``exc.partial``) post-processed like a whole one, its summary
    marked ``partial`` with where it stopped; ``None`` when nothing was computed."""
    res = exc.partial
    if res is None or len(res.t) < 2:
        return None
    columns = result_columns(res, cyc, values, strategy.engine)
    try:
        summary = run_summary(columns, res, cyc, strategy, plant, kind,
                              float(res.stats.get("wall_time", float("nan"))), values)
    except Exception:  # noqa: BLE001 - the columns are kept even if a figure needs the end
        summary = {"cycle": cyc.name, "model": kind}
    where = f"t = {exc.time if exc.time is not None else 0.0:.2f} s of {cyc.duration:.2f} s"
    summary["partial"] = {"interrupted": True, "stopped_at_s": float(res.t[-1]),
                          "cycle_duration_s": cyc.duration,
                          "note": f"interrupted (Ctrl-C) at {where}: the figures cover "
                                  "the run up to there"}
    return HewlRun(columns, summary, res, cyc, strategy, values)


def energy_management(name: str, cycle: Cycle, values: Mapping[str, float],
                      s: float | None = None) -> EcmsControl | None:
    """The energy management ``name`` of :data:`hewl.ecms.STRATEGIES` for the closed loop:
    ``None`` for rule (7), else the (A-)ECMS with the factor ``s`` (g/J; by default the
    cycle's median DP co-state)."""
    if name == "rule7":
        return None
    s0 = dp_costate(cycle, values) if s is None else s
    return EcmsControl(s0=s0, adaptive=name == "aecms")


def initial_state(values: Mapping[str, float], strategy: Strategy,
                  cycle: Cycle | None = None,
                  point: tuple[float, float] | None = None) -> dict[str, float]:
    """Paper Sec. IV: at rest, the ICE at ``Q_opt``, ``V_s0``, ``V_dc0``; the controllers'
    integrators start at the steady state of ``Q_opt`` (ICE torque ``T_opt``, EM2 torque
    from eq. (5): ``T_s = −r_s T_c / (2 r_c)``) so that the run does not begin with a jump.
    A ``V_s0`` outside rule (7)'s ``OPT`` band starts in the mode it asks for
    (:meth:`Strategy.initial_mode`), at that mode's operating point. EM2's current starts
    at that torque, ``I_q = T_s/K_q``; the DC/DC control's filters and current loop at the
    measured ``V_dc0`` and the bus load, EM2's power and the pumps' at ``t = 0`` of
    ``cycle`` (:func:`hewl.control.dcdc_initial_state`; no pumps without it). ``point``
    ``(w, T)`` (rad/s, N m) is the engine's start instead of rule (7)'s (another energy
    management's). Rule (7)'s start is capped by what the bus can absorb at rest
    (:func:`hewl.buscap.cap_at_rest`), as the loop caps it: the cap's filter starts there."""
    from .buscap import cap_at_rest, capped_speed, em2_bus_power, path_power
    from .control import dcdc_initial_state
    from .strategy import OperatingPoint

    cap = {}
    if point is None:
        # rule (7)'s mode, capped as the loop caps it (hewl.buscap): at a low V_s0 the
        # DC/DC cannot take all of Q_max's power
        P_cap = cap_at_rest(values, cycle, values["lim.bus_share"] * values["lim.margin"])
        w_path, _, P_path = path_power(values, strategy)
        q = strategy.point_of(strategy.initial_mode(values["V_s0"]))
        w_cap = capped_speed(q.w, P_cap, w_path, P_path)
        q = q if w_cap >= q.w else strategy.point(w_cap)
        cap = {"P_g_cap_m.y": P_cap}
    else:
        q = OperatingPoint(*point)
    T_s = -q.T * values["pg.r_s"] / (2 * values["pg.r_c"])
    x0 = {"pg.w_c": q.w, "st.V_s": values["V_s0"], "st.V_dc": values["V_dc0"],
          "ice_pi.I": q.T, "w_ice_des.y": q.w, "T_em2_des.I": T_s,
          "em2.I_q": T_s / values["em2.K_q"]}
    # at rest (w_r = 0) EM2 turns at w_s = 2 r_c w_c/r_s and takes T_s w_s and its losses
    # from the bus
    P_em2 = float(em2_bus_power(values, q.w, q.T))
    x0.update(dcdc_initial_state(values, cycle, P_em2))
    x0.update(cap)
    return x0


def write_outputs(run: HewlRun, out: str | os.PathLike, *, figures: bool = True) -> list[pathlib.Path]:
    """Write ``results.csv``, ``summary.json`` and the figures into ``out`` (created).
    Each file is written to a temporary name and renamed, so that none looks complete
    before it is."""
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = [atomic_write(out / "results.csv", results_csv(run.columns)),
               atomic_write(out / "summary.json", json.dumps(run.summary, indent=2) + "\n")]
    if figures:
        from pog.symbolic.collector import collector_paused

        from .figures import fig7, fig8, fig9, fig10, fig_electric, save_figure
        # without the garbage collector's passes over every object of the run while
        # matplotlib makes its tens of thousands (a tenth of the figures' time); what the
        # figures leave is collected after
        with collector_paused():
            for name, f in (("fig7.png", fig7), ("fig8.png", fig8), ("fig9.png", fig9),
                            ("fig10.png", fig10), ("fig_electric.png", fig_electric)):
                written.append(save_figure(f(run), out / name))
    return written


def _timing(s: Mapping[str, Any]) -> str:
    t = s.get("timing_s")
    if not t:
        return ""
    sim = max(t.get("simulate", 0.0), 1e-9)
    parts = (f"model {t.get('model', 0):.2f} s, compile {t.get('compile', 0):.2f} s, "
             f"simulation {sim:.3f} s = {s['duration_s'] / sim:.0f}× real time")
    if "command" in t:  # the whole command, imports, figures and files included
        return f"; whole command {t['command']:.2f} s ({parts})"
    return f" ({parts})"


def summary_table(summary: Mapping[str, Any]) -> str:
    """A short table of the run for the terminal."""
    s = summary
    lines = [
        f"HEWL, {s['model']} model, cycle {s['cycle']!r} ({s['duration_s']:.1f} s)",
        f"  fuel                 {s['fuel_g']:10.1f} g   ({s['fuel_L']:.3f} L)",
        f"  speed error          {s['speed_rms_error']:10.4f} m/s rms, "
        f"{s['speed_max_error']:.4f} m/s max",
        f"  V_dc deviation       {s.get('dc_bus_deviation_V', s['vdc_max_deviation']):10.3f}"
        f" V max from V_dc_ref ({s['vdc_max_deviation_pct']:.3f} % of 750 V)",
        f"  V_s                  {s['vs_min']:10.1f} … {s['vs_max']:.1f} V",
        "  modes                " + " → ".join(m for _, m in s["modes"]),
        f"  energy balance       {s['energy_balance_error']:10.2e} (relative closure)",
        f"  wall time            {s['wall_time_s']:10.2f} s" + _timing(s),
    ]
    lim = s.get("electric_limits")
    if lim:
        worst = max(lim, key=lambda k: lim[k]["ratio"])
        lines.insert(4, f"  electric limits      {lim[worst]['ratio']:10.3f} of the envelope at "
                        f"most ({worst})")
    if s.get("feasibility"):
        from .feasibility import feasibility_lines
        lines[-2:-2] = feasibility_lines(s["feasibility"])
    em = s.get("energy_management")
    if em and "s0_g_per_kWh" in em:
        spread = em.get("s_g_per_kWh")
        lines.insert(6, f"  equivalence factor   {em['s0_g_per_kWh']:10.1f} g/kWh s0"
                        + (f" (s {spread['min']:.1f} … {spread['max']:.1f} g/kWh over the run)"
                           if spread else ""))
    if s.get("ice_path_rms_deviation") is not None:
        lines.insert(5, f"  ICE off the path     {s['ice_path_rms_deviation']:10.3f} N m rms "
                        "at steady state")
    return "\n".join(lines)



