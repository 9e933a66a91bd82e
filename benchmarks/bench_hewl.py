"""HEWL closed-loop benchmark: the paper's 89 s work cycle, compiled engine against the
pure-numpy fallback, for the elastic and the rigid plant.

For each plant variant (``kind="elastic"`` and ``"rigid"``, :func:`hewl.plant.plant_model`,
closed by :func:`hewl.control.closed_loop`):

* cold compile: ``pog.compile_model(loop, backend="c")`` into a fresh, empty cache
  directory (code generation plus the C build), once;
* cached compile: the same call again (a cache hit: the closed loop's assembly and hashing);
* compiled engine: ``pog.simulate(..., method="rodas")`` (Rodas4 in generated C; or
  ``--method rodas5p``) with the results every 10 ms (8901 samples), median of ``RUNS``
  runs (wall and CPU time); and the same plus the post-processing of
  :mod:`hewl.postprocess` (result columns, fuel from the BSFC map);
* numpy fallback: the model compiled with ``backend="numpy"`` and integrated by scipy's
  Radau on the generated numpy code, same tolerances; one run when it takes longer than
  ``SLOW_S`` (said in the table), else ``RUNS``.

Prints wall times, real-time factors (cycle duration / wall time), the ratio
fallback / compiled, and the largest differences of speed, V_s, ICE speed and torque and
fuel between the two engines. Targets of the issue: compiled >= 20x faster than the
fallback, elastic >= 500x and rigid >= 2000x real time after a cached compile, first
compile < 30 s. Run: ``python benchmarks/bench_hewl.py`` (``--runs N``, ``--kinds rigid``,
``--method rodas5p``, ``--tree <checkout>`` to measure another checkout's pog and hewl,
``--cache-dir D`` to compile into ``D`` instead of a fresh directory: the "cold" compile
is then a cache hit after the first run, ``--no-fallback`` to skip the numpy runs).
The loop is built as ``hewl simulate`` builds it (:func:`hewl.simulation.simulate_hewl`:
the plant's source, rule (7), the initial state and run-time values of the cycle).
"""

from __future__ import annotations

import argparse
import pathlib
import platform
import statistics
import sys
import tempfile
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parent.parent
if "--tree" in sys.argv[:-1]:  # another checkout's pog and hewl, before they are imported
    ROOT = pathlib.Path(sys.argv[sys.argv.index("--tree") + 1]).resolve()
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "models"))

import pog  # noqa: E402
from hewl import simulation as hs  # noqa: E402
from hewl.control import runtime_parameters  # noqa: E402
from hewl.postprocess import result_columns  # noqa: E402
from hewl.cycle import load_cycle  # noqa: E402
from hewl.plant import plant_source  # noqa: E402

RUNS = 5
SLOW_S = 5.0  # a fallback run longer than this is done once
RTOL, ATOL = 1e-6, 1e-6  # those of hewl.simulation.simulate_hewl
TARGET_RT = {"elastic": 500.0, "rigid": 2000.0}
TARGET_RATIO = 20.0
TARGET_COLD_S = 30.0


def _cycle(values):
    name = "paper" if (ROOT / "models" / "hewl" / "data" / "cycle_paper.csv").exists() \
        else "realistic"
    cyc = load_cycle(name, empty_mass=14.4e3)
    if values["pump_offset"]:
        cyc = cyc.with_pump_offset(values["pump_offset"])
    return cyc


def _timed(f):
    t = time.perf_counter()
    out = f()
    return time.perf_counter() - t, out


def bench_kind(kind: str, runs: int, method: str = "rodas", cache_dir: str | None = None,
               fallback: bool = True) -> dict:
    values = hs.defaults()
    strategy = hs.strategy_from(values)
    cyc = _cycle(values)
    t_plant, plant = _timed(lambda: plant_source(kind, values))
    loop = hs.closed_loop(plant, cyc, values, strategy)
    x0 = hs.initial_state(values, strategy, cyc)
    params = runtime_parameters(values, strategy)
    out = {"kind": kind, "cycle": cyc.name, "duration": cyc.duration, "plant_s": t_plant,
           "method": method}
    with tempfile.TemporaryDirectory(prefix="pog_bench_hewl_") as tmp:
        cache = cache_dir or tmp
        out["cold_compile_s"], cm = _timed(
            lambda: pog.compile_model(loop, backend="c", cache_dir=cache))
        out["cached_compile_s"], cm = _timed(
            lambda: pog.compile_model(loop, backend="c", cache_dir=cache))

        def run(model, method):
            return pog.simulate(model, (0.0, cyc.duration), x0, method=method, rtol=RTOL,
                                atol=ATOL, dt_out=hs.DT_OUT, params=params)

        def post(res):
            return result_columns(res, cyc, values, strategy.engine)

        run(cm, method)  # warm-up: load the library, first-touch the buffers
        sim, cpu, tot = [], [], []
        for _ in range(runs):
            c0 = time.process_time()
            t_sim, res = _timed(lambda: run(cm, method))
            cpu.append(time.process_time() - c0)
            t_post, cols = _timed(lambda: post(res))
            sim.append(t_sim)
            tot.append(t_sim + t_post)
        out["compiled_s"] = statistics.median(sim)
        out["compiled_cpu_s"] = statistics.median(cpu)
        out["compiled_post_s"] = statistics.median(tot)
        out["kernel_s"] = res.stats["wall_time"]
        out["steps"] = res.stats["nsteps"]
        out["events"] = len(res.events)
        out["fuel_c"] = float(np.trapezoid(cols["fuel_rate"], cols["t"]))
        out["balance"] = res.energy_balance.relative_error
        if not fallback:
            return out
        cm_np = pog.compile_model(loop, backend="numpy", cache_dir=cache)
        fb = []
        t_fb, res_fb = _timed(lambda: run(cm_np, "Radau"))
        fb.append(t_fb)
        if t_fb < SLOW_S:
            for _ in range(runs - 1):
                fb.append(_timed(lambda: run(cm_np, "Radau"))[0])
        out["fallback_runs"] = len(fb)
        out["fallback_s"] = statistics.median(fb)
        cols_fb = post(res_fb)
    diffs = {}
    for k in ("v", "V_s", "w_ice", "T_ice", "fuel_rate"):
        diffs[k] = float(np.max(np.abs(cols[k] - cols_fb[k])))
    out["diff"] = diffs
    out["fuel_g"] = (float(np.trapezoid(cols["fuel_rate"], cols["t"])),
                     float(np.trapezoid(cols_fb["fuel_rate"], cols_fb["t"])))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=RUNS)
    ap.add_argument("--kinds", nargs="+", default=["elastic", "rigid"])
    ap.add_argument("--method", default="rodas", help="the compiled method: rodas, rodas5p")
    ap.add_argument("--tree", help="the checkout whose pog and hewl are measured")
    ap.add_argument("--cache-dir", help="compile into this cache (default: a fresh one)")
    ap.add_argument("--no-fallback", action="store_true", help="skip the numpy fallback")
    a = ap.parse_args(argv)
    print(f"python {platform.python_version()}, numpy {np.__version__}, "
          f"{platform.machine()}, runs = {a.runs} (medians), pog of {ROOT}, "
          f"method {a.method}")
    rows = [bench_kind(k, a.runs, a.method, a.cache_dir, not a.no_fallback) for k in a.kinds]
    for r in rows:
        D = r["duration"]
        rt = D / r["compiled_s"]
        rt_post = D / r["compiled_post_s"]
        print(f"\n{r['kind']} plant, cycle {r['cycle']!r} ({D:g} s), {r['steps']} steps, "
              f"{r['events']} events, output every {hs.DT_OUT * 1e3:g} ms")
        print(f"  plant model (symbolic)         {r['plant_s']:8.3f} s")
        print(f"  first (cold) compile           {r['cold_compile_s']:8.3f} s   "
              f"target < {TARGET_COLD_S:g} s  "
              f"{'met' if r['cold_compile_s'] < TARGET_COLD_S else 'MISSED'}")
        print(f"  cached compile                 {r['cached_compile_s']:8.3f} s")
        print(f"  compiled {r['method']:8s}, simulate {r['compiled_s']:8.4f} s   "
              f"{rt:7.0f}x real time  target >= {TARGET_RT[r['kind']]:g}x  "
              f"{'met' if rt >= TARGET_RT[r['kind']] else 'MISSED'}")
        print(f"    CPU time                     {r['compiled_cpu_s']:8.4f} s   "
              f"{D / r['compiled_cpu_s']:7.0f}x real time")
        print(f"    wall time of the last run    {r['kernel_s']:8.4f} s")
        print(f"  compiled + post-processing     {r['compiled_post_s']:8.4f} s   "
              f"{rt_post:7.0f}x real time")
        print(f"  fuel {r['fuel_c']:.6f} g, energy balance {r['balance']:.2e} (relative)")
        if "fallback_s" not in r:
            continue
        ratio = r["fallback_s"] / r["compiled_s"]
        fb_note = "" if r["fallback_runs"] > 1 else " (1 run: slow)"
        print(f"  numpy fallback, Radau          {r['fallback_s']:8.3f} s   "
              f"{D / r['fallback_s']:7.1f}x real time{fb_note}")
        print(f"  fallback / compiled            {ratio:8.1f}x    target >= {TARGET_RATIO:g}x  "
              f"{'met' if ratio >= TARGET_RATIO else 'MISSED'}")
        d = r["diff"]
        print(f"  max |compiled - fallback|: v {d['v']:.2e} m/s, V_s {d['V_s']:.2e} V, "
              f"w_ice {d['w_ice']:.2e} rad/s, T_ice {d['T_ice']:.2e} N m, "
              f"fuel rate {d['fuel_rate']:.2e} g/s; fuel {r['fuel_g'][0]:.3f} g vs "
              f"{r['fuel_g'][1]:.3f} g")
    return 0


if __name__ == "__main__":
    sys.exit(main())
