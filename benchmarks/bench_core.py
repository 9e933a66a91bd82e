"""Benchmark: the per-call cost of pog's core around the compiled kernels.

``overhead``: ``pog.simulate`` of a 3-state model (two inertias joined by a stiff spring,
a torque step, 10 ms, rodas) called many times on one compiled model: CPU time per call,
and the time spent inside the compiled kernel (``pog_rodas``, timed by wrapping the
kernel's ctypes function); the difference is the Python work of one call. Target: under
0.2 ms above the kernel. ``call_and_read_ms``: the call and reading one channel (which
assembles the result's channels and energy balance).

``fixed``: the fixed-step trapezoidal rule on the elastic driveline with a speed PI loop
and a time-varying load ``F_l(t)`` given as an expression of t (compiled into the kernel)
against the same load as a Python function (tabulated by Python at every step) and a
constant load (no signal work at all), 20 s at dt = 1 ms. A baseline tree without
compiled input expressions fails this measurement.

Every figure is the median of ``--runs`` repeats, each in its own process per tree; with
``--baseline <checkout>`` the same measurement runs on an earlier pog in the same loop
(interleaved, so that the machine's load moves both alike) and the ratios are printed.

    python benchmarks/bench_core.py [--runs 5] [--baseline <checkout>] [--only overhead]
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
CALLS = 400  # simulate calls per measurement


def _three_states():
    import pog
    g = pog.Graph("three_states")
    g.parameter("J", 0.01); g.parameter("K", 1e3); g.parameter("d", 0.2); g.parameter("b", 0.1)
    g.add(pog.EffortSource("T", input="T_in"), pog.Inertia("J0", "J", state="w0"),
          pog.Damper("b0", "b"), pog.Spring("K0", "K", state="F0"), pog.Damper("d0", "d"),
          pog.Inertia("J1", "J", state="w1"), pog.Damper("b1", "b"))
    g.connect("T", "J0"); g.connect("J0", "b0"); g.connect("J0", "K0"); g.connect("J0", "d0")
    g.connect("K0", "J1"); g.connect("d0", "J1"); g.connect("J1", "b1")
    return pog.derive(g)


def _time_kernel(cm) -> list[float]:
    """Wrap the compiled model's ``pog_rodas`` so that the CPU time spent inside it adds up
    in the returned one-element list (reset it to 0 before a measurement)."""
    rodas = cm.kernel.rodas
    spent = [0.0]

    def timed(*args):
        t = time.process_time()
        status = rodas(*args)
        spent[0] += time.process_time() - t
        return status

    cm.kernel.rodas = timed
    return spent


def measure_overhead() -> dict:
    """CPU time per ``simulate`` call and inside the kernel (ms, median of batches)."""
    from pog.compile import compile_model
    from pog.simulation import simulate

    cm = compile_model(_three_states(), backend="c")
    spent = _time_kernel(cm)
    kw = dict(inputs={"T_in": 1.0}, method="rodas", rtol=1e-6, atol=1e-8)
    for _ in range(50):
        r = simulate(cm, (0.0, 0.01), None, **kw)
    totals, kernels = [], []
    for _ in range(5):
        spent[0] = 0.0
        t = time.process_time()
        for _ in range(CALLS):
            simulate(cm, (0.0, 0.01), None, **kw)
        totals.append((time.process_time() - t) / CALLS * 1e3)
        kernels.append(spent[0] / CALLS * 1e3)
    reads = []
    for _ in range(5):
        t = time.process_time()
        for _ in range(CALLS):
            simulate(cm, (0.0, 0.01), None, **kw)["w1"]
        reads.append((time.process_time() - t) / CALLS * 1e3)
    return dict(call_ms=statistics.median(totals), kernel_ms=statistics.median(kernels),
                call_and_read_ms=statistics.median(reads), steps=int(r.stats["nsteps"]))


def measure_fixed() -> dict:
    """CPU time (ms, median of 3) of the fixed-step trapezoidal rule, 20 s at dt = 1 ms, on
    the elastic driveline with a speed PI loop and the load ``F_l(t) = 100 + 50 sin t`` N:
    as a Python function, as an expression of t (compiled in), and constant (the floor)."""
    import math

    import numpy as np

    # pog first, from the tree measured (bench_simulate puts this file's tree on the path)
    from pog.compile import compile_model
    from pog.simulation import simulate

    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
    from bench_simulate import driveline_loop

    cm = compile_model(driveline_loop(), backend="c")
    cases = {"python_ms": {"F_l": lambda t: 100.0 + 50.0 * math.sin(t)},
             "expression_ms": {"F_l": "100 + 50*sin(t)"}, "constant_ms": {"F_l": 100.0}}
    out, v = {}, {}
    for name, inputs in cases.items():
        simulate(cm, (0.0, 20.0), None, inputs=inputs, method="fixed-trapezoidal", dt=1e-3)
        times = []
        for _ in range(3):
            t = time.process_time()
            r = simulate(cm, (0.0, 20.0), None, inputs=inputs, method="fixed-trapezoidal",
                         dt=1e-3, dt_out=0.01)
            v[name] = r["v"]
            times.append((time.process_time() - t) * 1e3)
        out[name] = statistics.median(times)
    out["max_dv_expression_python"] = float(np.max(np.abs(v["expression_ms"] - v["python_ms"])))
    return out


def measure_hewl() -> dict:
    """CPU time (s, median of 5) of ``pog.simulate`` of the wheel loader's closed loop over
    the paper cycle (rodas, rtol = atol = 1e-6, output every 10 ms), rigid and elastic
    plant, the real-time factors (cycle duration / CPU time), the share of the C kernel
    (``pog_rodas``) and the kernel's counts (steps, rejected steps, right-hand sides, LUs,
    LUs that fell back to the band LU with partial pivoting)."""
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "models"))
    import pog
    from hewl import simulation as hs
    from hewl.control import runtime_parameters
    from hewl.cycle import load_cycle

    values = hs.defaults()
    strategy = hs.strategy_from(values)
    cyc = load_cycle("paper", empty_mass=14.4e3)
    if values["pump_offset"]:
        cyc = cyc.with_pump_offset(values["pump_offset"])
    out = {}
    for kind in ("rigid", "elastic"):
        loop = hs.closed_loop(hs.plant_source(kind, values), cyc, values, strategy)
        cm = pog.compile_model(loop, backend="c")
        x0 = hs.initial_state(values, strategy, cyc)
        params = runtime_parameters(values, strategy)

        def run():
            return pog.simulate(cm, (0.0, cyc.duration), x0, method="rodas", rtol=1e-6,
                                atol=1e-6, dt_out=hs.DT_OUT, params=params)
        r = run()
        times, inside = [], []
        rodas = cm.kernel.rodas
        spent = _time_kernel(cm)  # the C kernel's share of each run
        for _ in range(5):
            spent[0] = 0.0
            t = time.process_time()
            r = run()
            times.append(time.process_time() - t)
            inside.append(spent[0])
        cm.kernel.rodas = rodas
        out[f"{kind}_s"] = statistics.median(times)
        out[f"{kind}_x_real_time"] = cyc.duration / out[f"{kind}_s"]
        out[f"{kind}_kernel_s"] = statistics.median(inside)
        for k in ("nsteps", "nrejected", "nfev", "nlu", "nlu_pivoting"):
            out[f"{kind}_{k}"] = r.stats[k]
        out[f"{kind}_V_s_end"] = float(r[cm.state_names[0]][-1])
    out["rigid_over_elastic"] = out["rigid_s"] / out["elastic_s"]
    return out


MEASURES = {"overhead": measure_overhead, "fixed": measure_fixed, "hewl": measure_hewl}


def _in_process(tree: pathlib.Path, what: str) -> dict | None:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tree), str(tree / "models")]))
    done = subprocess.run([sys.executable, __file__, "--measure", what], env=env,
                          capture_output=True, text=True, cwd=str(tree))
    if done.returncode:
        return None  # the tree cannot run this measurement (an older pog)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--baseline", type=pathlib.Path, default=None,
                    help="a checkout of an earlier pog to compare with")
    ap.add_argument("--only", choices=sorted(MEASURES), action="append")
    ap.add_argument("--measure", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.measure:
        print(json.dumps(MEASURES[args.measure]()))
        return
    trees = {"this": ROOT}
    if args.baseline is not None:
        trees["baseline"] = args.baseline.resolve()
    for what in args.only or sorted(MEASURES):
        runs: dict[str, list[dict]] = {name: [] for name in trees}
        for _ in range(args.runs):
            for name, tree in trees.items():
                got = _in_process(tree, what)
                if got is not None:
                    runs[name].append(got)
        med = {name: {k: statistics.median(r[k] for r in rs) for k in rs[0]}
               for name, rs in runs.items() if rs}
        print(f"{what} (medians of {args.runs} processes):")
        for name, m in med.items():
            print(f"  {name:9s} " + ", ".join(f"{k} {v:.4g}" for k, v in m.items()))
        if what == "overhead":
            for name, m in med.items():
                print(f"  {name:9s} Python per call above the kernel: "
                      f"{m['call_ms'] - m['kernel_ms']:.3f} ms (target < 0.2 ms)")
        if what == "fixed":
            for name, m in med.items():
                print(f"  {name:9s} expression / python {m['expression_ms'] / m['python_ms']:.2f}, "
                      f"expression / constant {m['expression_ms'] / m['constant_ms']:.2f}")
        if "baseline" in med:
            key = next(iter(med["this"]))
            print(f"  ratio this / baseline ({key}): "
                  f"{med['this'][key] / med['baseline'][key]:.2f}")


if __name__ == "__main__":
    main()
