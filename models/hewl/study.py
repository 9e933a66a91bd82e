"""HEWL design studies: one work cycle per case, over a space of parameter values.

:class:`HewlCase` is the case function of a :class:`pog.study.Study`: ``params`` (HEWL
parameter names of :mod:`hewl.params`, SI) → the scalars of the run's summary
(:data:`METRICS`). It gives the same figures as :func:`hewl.simulation.simulate_hewl`, but
builds the heavy part once per worker process and per *structure*: the symbolic plant, the
closed loop and its compiled model are kept in a module-level cache, and a case only makes
a new parameter vector.

Which parameters are cheap (a new parameter vector of the same compiled model):

* every plant parameter (``st.C_s``, ``em2.R_s``, ``tr.J_w``…): the plant's parameters are
  run-time parameters of the compiled model;
* the controller gains and constants (``K_P_ice``, ``tau_s``, ``w_dc``, ``ice_rate``…);
* the initial values ``V_s0``, ``V_dc0``;
* rule (7)'s thresholds ``V_s_*`` and the strategy's set points (``Delta_T``, ``st.C_s``,
  ``w_opt``, ``w_min``, ``k1``, ``k2``): run-time parameters of the loop
  (:func:`hewl.control.runtime_parameters`).

The others (the cycle, ``pump_offset``, the gear ratios ``r_*``, the loss model) change the
loop's tables or the plant's derived values: the first case of each rebuilds the symbolic
loop (about a second) and finds its compiled code in the cache, since the tables of a cycle
are run-time data, not code.
"""

from __future__ import annotations

import math
import time
import warnings
from typing import Any, Mapping


import pog
from pog.io import atomic_write

from .control import closed_loop, runtime_parameters
from .cycle import load_cycle
from .params import check_value, defaults
from .plant import KINDS, plant_model, plant_values
from .postprocess import result_columns, run_summary
from .simulation import DT_OUT, initial_state, strategy_from

__all__ = ["HewlCase", "METRICS", "FAST", "run_case", "run_sweep", "parse_axis",
           "BEST"]

#: the summary scalars a case returns; ``fuel_corrected_g`` is the charge-sustaining fuel
#: of ``hewl compare`` (:func:`hewl.compare.charge_correction`): the burnt ``fuel_g`` less
#: ``charge_correction_g``, the fuel that the supercapacitor's net energy change stands for
METRICS = ("fuel_g", "fuel_corrected_g", "charge_correction_g", "speed_rms_error",
           "speed_max_error", "vs_min", "vs_max", "vs_final", "vdc_max_deviation",
           "energy_balance_error", "n_mode_switches")
#: the metric designs are ranked by (best.json's ``ranking``, the plots)
RANK_BY = "fuel_corrected_g"

#: parameters that runtime_parameters() maps to the closed loop's run-time parameters
_RUNTIME_FROM = ("K_P_ice", "K_I_ice", "K_P2", "K_I2", "K_P1", "K_I1", "tau_s", "v_eps",
                 "V_dc_ref", "T_dc", "ice_rate", "C_rr", "st.C_dc", "w_dc",
                 # the electric envelopes and the DC/DC control (hewl.control)
                 "lim.T_em1", "lim.P_em1", "lim.w_em1", "lim.T_em2", "lim.P_em2", "lim.w_em2",
                 "lim.I_inv", "lim.P_dcdc", "lim.I_dcdc", "lim.I_s", "lim.margin",
                 "lim.V_dc_derate", "lim.V_dc_cut", "lim.bus_share", "brk.F_max",
                 "brk.tau_blend",
                 "dcdc.tau_i", "dcdc.tau_m", "loss.R_esr")
#: parameters read only by rule (7)'s thresholds and set points, or by the initial state
_POINTS_FROM = ("Delta_T", "st.C_s", "w_opt", "w_min", "k1", "k2", "V_s0", "V_dc0",
                "V_s_min", "V_s_low", "V_s_ref", "V_s_up")

#: (cycle, kind, exact, structural values, cache dir) → _Entry, in this process
_LOOPS: dict[tuple, "_Entry"] = {}


class _Entry:
    def __init__(self, compiled, plant, cycle, plant_names):
        self.compiled, self.plant, self.cycle = compiled, plant, cycle
        self.plant_names = plant_names


FAST: frozenset[str] = frozenset()  # filled on first use: plant names ∪ the lists above


def _fast_names(plant) -> frozenset[str]:
    global FAST
    if not FAST:
        names = {k for k, p in plant.parameters.items() if not p.time_varying}
        FAST = frozenset(names | set(_RUNTIME_FROM) | set(_POINTS_FROM))
    return FAST


def _entry(cycle: str, kind: str, values: Mapping[str, float], exact: bool,
           cache_dir: str | None) -> _Entry:
    """The compiled closed loop of this structure, built once per process."""
    strategy = strategy_from(values, exact=exact)
    # the latch's initial mode (chosen by V_s0) is the loop's start value: one loop per mode
    mode0 = strategy.initial_mode(values["V_s0"])
    structural = tuple(sorted((k, float(v)) for k, v in values.items()
                              if k not in FAST)) if FAST else None
    key = (cycle, kind, exact, structural, mode0, cache_dir)
    got = _LOOPS.get(key) if structural is not None else None
    if got is not None:
        return got
    plant = plant_model(kind, dict(values))
    _fast_names(plant)
    structural = tuple(sorted((k, float(v)) for k, v in values.items() if k not in FAST))
    key = (cycle, kind, exact, structural, mode0, cache_dir)
    if key in _LOOPS:
        return _LOOPS[key]
    cyc = load_cycle(cycle, empty_mass=14.4e3)
    if values["pump_offset"]:
        cyc = cyc.with_pump_offset(values["pump_offset"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        loop = closed_loop(plant, cyc, dict(values), strategy)
    compiled = pog.compile_model(loop, cache_dir=cache_dir)
    names = [k for k in compiled.parameter_names if k in values]
    _LOOPS[key] = entry = _Entry(compiled, plant, cyc, names)
    return entry


def run_case(values: Mapping[str, float], *, cycle: str = "paper", kind: str = "rigid",
             exact_qreq: bool = False, cache_dir: str | None = None, method: str = "auto",
             rtol: float = 1e-6, atol: float = 1e-6) -> dict[str, Any]:
    """The summary (:func:`hewl.simulation.simulate_hewl`'s) of one run with the complete
    parameter ``values`` (SI), through the per-process cache of compiled loops."""
    wall0 = time.perf_counter()
    entry = _entry(cycle, kind, values, exact_qreq, cache_dir)
    strategy = strategy_from(values, exact=exact_qreq)
    cm = entry.compiled
    pv = plant_values(values)  # the plant's numbers as plant_source() sets them
    over = {k: pv[k] for k in entry.plant_names}
    with warnings.catch_warnings():
        # a clamped Q_req is part of the design space being swept, not news per case
        warnings.simplefilter("ignore", UserWarning)
        over.update(runtime_parameters(values, strategy))
    p = cm.parameter_vector(over)
    res = pog.simulate(cm, (0.0, entry.cycle.duration), initial_state(values, strategy, entry.cycle),
                       method=method, rtol=rtol, atol=atol, dt_out=DT_OUT, progress=False,
                       p=p)
    columns = result_columns(res, entry.cycle, values, strategy.engine)
    return run_summary(columns, res, entry.cycle, strategy, entry.plant, kind,
                       time.perf_counter() - wall0)


class HewlCase:
    """The HEWL on one cycle as a study case: ``params`` (HEWL parameter names, SI) →
    :data:`METRICS`. ``base``: fixed overrides of every case. Picklable; :meth:`setup`
    (called once per worker by :meth:`pog.study.Study.run`) builds the default structure.
    """

    metric_names = list(METRICS)

    def __init__(self, cycle: str = "paper", kind: str = "rigid", *,
                 base: Mapping[str, float] | None = None, exact_qreq: bool = False,
                 cache_dir: str | None = None, rtol: float = 1e-6, atol: float = 1e-6):
        if kind not in KINDS:
            raise pog.ModelError(f"unknown model variant {kind!r}", where="--model",
                                 hint="use " + " or ".join(KINDS))
        if not isinstance(cycle, str):
            raise pog.StudyError("a HEWL study takes a cycle by name or CSV path",
                                 where="cycle", hint="e.g. 'paper' or 'realistic'")
        self.cycle, self.kind, self.exact_qreq = cycle, kind, exact_qreq
        self.base = {k: _checked(k, v) for k, v in (base or {}).items()}
        self.cache_dir, self.rtol, self.atol = cache_dir, rtol, atol
        self.__name__ = f"hewl_{kind}_{cycle}"

    def values(self, params: Mapping[str, Any]) -> dict[str, float]:
        v = defaults()
        v.update(self.base)
        v.update({k: _checked(k, x) for k, x in params.items()})
        return v

    def setup(self) -> None:
        _entry(self.cycle, self.kind, self.values({}), self.exact_qreq, self.cache_dir)

    def definition(self) -> dict[str, Any]:
        """What defines every case of this study besides its swept values (recorded in the
        store, :attr:`pog.study.Study.definition`: a resume with another one is refused):
        the cycle by name and content hash, the model variant, the fixed overrides, the
        Q_req rule and the solver's tolerances."""
        from .postprocess import cycle_record

        return {"cycle": cycle_record(self.cycle), "model": self.kind,
                "overrides": dict(sorted(self.base.items())), "exact_qreq": self.exact_qreq,
                "solver": {"method": "auto", "rtol": self.rtol, "atol": self.atol}}

    def __call__(self, params: Mapping[str, Any]) -> dict[str, float]:
        from .compare import charge_correction

        values = self.values(params)
        s = run_case(values, cycle=self.cycle, kind=self.kind,
                     exact_qreq=self.exact_qreq, cache_dir=self.cache_dir, rtol=self.rtol,
                     atol=self.atol)
        corr = charge_correction(values["st.C_s"], values["V_s0"], float(s["vs_final"]),
                                 values["w_opt"])
        s = {**s, "charge_correction_g": corr["delta_fuel_g"],
             "fuel_corrected_g": s["fuel_g"] - corr["delta_fuel_g"]}
        out = {k: float(s[k]) for k in METRICS if k != "n_mode_switches"}
        out["n_mode_switches"] = float(len(s["modes"]) - 1)
        return out


def _checked(name: str, value: Any) -> float:
    try:
        v = check_value(name, float(value))
    except KeyError as exc:
        raise pog.ParameterError(str(exc).strip('"'), where=name,
                                 hint="hewl parameters are listed in docs/hewl.md") from None
    except (TypeError, ValueError) as exc:
        raise pog.ParameterError(str(exc), where=name) from None
    if not math.isfinite(v):
        raise pog.ParameterError(f"parameter {name!r}: value {value!r} is not finite",
                                 where=name)
    return v


# ----------------------------------------------------------------------------------------
# hewl sweep
# ----------------------------------------------------------------------------------------

#: how "best" reads for each metric: the smallest, or the largest (vs_min: most headroom)
BEST = {"fuel_corrected_g": "min", "fuel_g": "min", "speed_rms_error": "min",
        "speed_max_error": "min", "vs_min": "max", "vs_max": "min",
        "vdc_max_deviation": "min", "energy_balance_error": "absmin",
        "n_mode_switches": "min"}
#: cases listed in best.md's ranking
RANKED = 10


def parse_axis(text: str) -> tuple[str, float, float, int]:
    """``NAME=LO:HI:N`` → ``(name, lo, hi, n)`` (SI values; ``N ≥ 1``, ``LO ≤ HI``)."""
    hint = "e.g. --param st.C_s=30:70:5 (N values from LO to HI)"
    name, eq, rng = text.partition("=")
    parts = rng.split(":")
    if not eq or len(parts) != 3 or not name.strip():
        raise pog.StudyError(f"--param {text!r}: expected NAME=LO:HI:N", where=text, hint=hint)
    name = name.strip()
    try:
        lo, hi, n = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise pog.StudyError(f"--param {text!r}: LO and HI must be numbers, N an integer",
                             where=name, hint=hint) from None
    if n < 1 or hi < lo:
        raise pog.StudyError(f"--param {text!r}: needs N ≥ 1 and LO ≤ HI", where=name,
                             hint=hint)
    for v in (lo, hi):
        _checked(name, v)
    return name, lo, hi, n


def run_sweep(params: list[str], *, out, samples: int | None = None, seed: int = 0,
              cycle: str = "paper", kind: str = "rigid",
              base: Mapping[str, float] | None = None, workers: int | None = None,
              scheduler: str | None = None, figures: bool = True, progress: bool | None = True,
              cache_dir: str | None = None):
    """``hewl sweep``: run the study into ``out/cases.csv`` (resumable), then write
    ``table.csv`` (in the space's order), ``best.json`` / ``best.md`` (the best case per
    metric, :data:`BEST`, and the cases ranked by the charge-sustaining fuel
    :data:`RANK_BY`, with the burnt fuel and the correction; best.json also records the
    provenance) and the plots ``heatmap_fuel_g.png`` (two swept grid parameters) and
    ``fuel_vs_tracking.png``, both of the charge-sustaining fuel. Returns the files
    written."""
    import json
    import pathlib

    import numpy as np

    from pog.study import Study, grid, samples as sample_space

    axes = [parse_axis(t) for t in params]
    names = [a[0] for a in axes]
    if len(set(names)) != len(names):
        raise pog.StudyError("a parameter is swept twice", where=", ".join(names))
    if samples is not None:
        if samples < 1:
            raise pog.StudyError("--samples must be ≥ 1", where="--samples")
        flat = [a for a in axes if a[1] == a[2]]
        if flat:
            raise pog.StudyError(f"--samples needs LO < HI for {flat[0][0]}", where=flat[0][0])
        space = sample_space({n: (lo, hi) for n, lo, hi, _ in axes}, samples, seed=seed)
    else:
        space = grid({n: np.linspace(lo, hi, k) for n, lo, hi, k in axes})
    case = HewlCase(cycle, kind, base=base, cache_dir=cache_dir)
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if scheduler is not None:
        executor = "dask"
    elif workers == 1:
        executor = "serial"
    else:
        executor = "processes"
    try:
        res = Study(case, space).run(out / "cases.csv", executor=executor, workers=workers,
                                     scheduler=scheduler, progress=progress)
    except pog.StudyError as exc:
        if not getattr(exc, "differences", None):
            raise
        # the folder holds an unfinished study of other settings: never mix the two
        raise pog.StudyError(exc.message, where=str(out),
                             hint=f"start the new study in another folder (--out "
                                  f"{out}-2), or resume this one with the --cycle, --model "
                                  f"and --set it was begun with") from None
    files = [res.to_csv(out / "table.csv")]
    best = {}
    for m, how in BEST.items():
        ok = [r for r in res.ok if math.isfinite(r[m])]
        if not ok:
            continue
        key = (lambda r: abs(r[m])) if how == "absmin" else (lambda r: r[m])
        r = (max if how == "max" else min)(ok, key=key)
        best[m] = {"best": how, "value": r[m], "case_id": r["case_id"],
                   "params": {n: r[n] for n in space.names}}
    ranking = _ranking(res, space.names)
    summary = {"cycle": cycle, "model": kind, "cases": len(res), "failed": len(res.failed),
               "parameters": list(space.names), "space": space.kind,
               "seed": seed if samples is not None else None, "best": best,
               "ranked_by": RANK_BY, "ranking": ranking,
               "failures": [{"case_id": r["case_id"], "error": r["error"],
                             "params": {n: r[n] for n in space.names}}
                            for r in res.failed],
               "provenance": _provenance(case, params, samples, seed)}
    # best.json marks a finished study (hewl sweep will not write into its folder again):
    # it must never look complete before it is
    files.append(atomic_write(out / "best.json", json.dumps(summary, indent=2) + "\n"))
    lines = [f"# HEWL sweep: {kind} model, cycle {cycle!r}", "",
             f"{len(res)} cases ({space.kind}), {len(res.failed)} failed.", "",
             "| metric | best | value | " + " | ".join(space.names) + " |",
             "|---|---|---|" + "---|" * len(space.names)]
    for m, b in best.items():
        lines.append(f"| {m} | {b['best']} | {b['value']:.6g} | " +
                     " | ".join(f"{b['params'][n]:.6g}" for n in space.names) + " |")
    lines += _ranking_md(ranking, space.names)
    files.append(atomic_write(out / "best.md", "\n".join(lines) + "\n"))
    if figures and res.ok:
        files += _plots(res, space, out, grid_axes=samples is None)
    return files


def _ranking(res, names) -> list[dict[str, Any]]:
    """The successful cases by charge-sustaining fuel (:data:`RANK_BY`), least first:
    corrected fuel, burnt fuel and the correction (g), and the swept values."""
    ok = [r for r in res.ok if math.isfinite(r[RANK_BY])]
    return [{"rank": k + 1, "case_id": r["case_id"], "fuel_corrected_g": r[RANK_BY],
             "fuel_g": r["fuel_g"], "charge_correction_g": r["charge_correction_g"],
             "params": {n: r[n] for n in names}}
            for k, r in enumerate(sorted(ok, key=lambda r: r[RANK_BY]))]


def _ranking_md(ranking, names) -> list[str]:
    if not ranking:
        return []
    out = ["", f"## Ranking by charge-sustaining fuel (the first {min(RANKED, len(ranking))})",
           "", "fuel = burnt fuel − charge correction (the fuel the supercapacitor's net "
           "energy change stands for, as in `hewl compare`).", "",
           "| rank | fuel [g] | burnt [g] | charge correction [g] | " +
           " | ".join(names) + " |", "|---|---|---|---|" + "---|" * len(names)]
    for r in ranking[:RANKED]:
        out.append(f"| {r['rank']} | {r['fuel_corrected_g']:.2f} | {r['fuel_g']:.2f} | "
                   f"{r['charge_correction_g']:+.2f} | " +
                   " | ".join(f"{r['params'][n]:.6g}" for n in names) + " |")
    return out


def _provenance(case: HewlCase, params: list[str], samples, seed) -> dict[str, Any]:
    from .postprocess import hewl_provenance

    d = case.definition()
    return hewl_provenance(cycle=case.cycle, model=case.kind, overrides=case.base,
                           exact_qreq=case.exact_qreq, solver=d["solver"],
                           swept=list(params), samples=samples,
                           seed=seed if samples is not None else None)


def _plots(res, space, out, *, grid_axes: bool):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from .figures import save_figure

    files = []
    fuel, err = res[RANK_BY], res["speed_rms_error"]
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    ok = np.isfinite(fuel) & np.isfinite(err)
    ax.scatter(err[ok], fuel[ok], s=18, color="tab:blue", label="cases")
    # the Pareto front: no other case has both less fuel and less tracking error
    order = np.argsort(err[ok])
    front, best = [], np.inf
    for i in order:
        if fuel[ok][i] < best:
            best = fuel[ok][i]
            front.append(i)
    ax.plot(err[ok][front], fuel[ok][front], "-o", color="tab:red", ms=4, label="Pareto front")
    ax.set_xlabel("speed tracking error, rms (m/s)")
    ax.set_ylabel("fuel, charge-sustaining (g)")
    ax.legend()
    fig.tight_layout()
    files.append(save_figure(fig, out / "fuel_vs_tracking.png"))
    if grid_axes and len(space.names) == 2:
        a, b = space.names
        xa = sorted({p[a] for p in space.points})
        xb = sorted({p[b] for p in space.points})
        Z = np.full((len(xb), len(xa)), np.nan)
        for r in res.rows:
            Z[xb.index(r[b]), xa.index(r[a])] = r[RANK_BY]
        fig, ax = plt.subplots(figsize=(5.5, 4.2))
        im = ax.pcolormesh(_edges(xa), _edges(xb), Z, shading="flat", cmap="viridis")
        fig.colorbar(im, ax=ax, label="fuel, charge-sustaining (g)")
        ax.set_xlabel(a)
        ax.set_ylabel(b)
        fig.tight_layout()
        files.append(save_figure(fig, out / "heatmap_fuel_g.png"))
    return files


def _edges(xs):
    import numpy as np

    xs = np.asarray(xs, dtype=float)
    if len(xs) == 1:
        return np.array([xs[0] - 0.5, xs[0] + 0.5])
    mid = (xs[1:] + xs[:-1]) / 2
    return np.concatenate([[2 * xs[0] - mid[0]], mid, [2 * xs[-1] - mid[-1]]])
