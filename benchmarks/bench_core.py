"""Benchmark: the per-call cost of pog's core around the compiled kernels.

``overhead``: ``pog.simulate`` of a 3-state model (two inertias joined by a stiff spring,
a torque step, 10 ms, rodas) called many times on one compiled model: CPU time per call,
and the time spent inside the compiled kernel (``pog_rodas``, timed by wrapping the
kernel's ctypes function); the difference is the Python work of one call. Target: under
0.2 ms above the kernel. ``call_and_read_ms``: the call and reading one channel (which
assembles the result's channels and energy balance).

``fixed``: the fixed-step trapezoidal rule on the elastic driveline with a speed PI loop
(closed loop: the PI block's state and its clamp are discrete blocks) and a time-varying
load ``F_l(t)`` given as an expression of t (compiled into the kernel) against the same
load as a Python function (called back at every step), 20 s at dt = 1 ms.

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


def measure_overhead() -> dict:
    """CPU time per ``simulate`` call and inside the kernel (ms, median of batches)."""
    from pog.compile import compile_model
    from pog.simulation import simulate

    cm = compile_model(_three_states(), backend="c")
    rodas = cm.kernel.rodas
    spent = [0.0]

    def timed(*args):
        t = time.process_time()
        status = rodas(*args)
        spent[0] += time.process_time() - t
        return status

    cm.kernel.rodas = timed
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


MEASURES = {"overhead": measure_overhead}


def _in_process(tree: pathlib.Path, what: str) -> dict:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tree), str(tree / "models")]))
    out = subprocess.run([sys.executable, __file__, "--measure", what], env=env, check=True,
                         capture_output=True, text=True, cwd=str(tree)).stdout
    return json.loads(out.strip().splitlines()[-1])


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
                runs[name].append(_in_process(tree, what))
        med = {name: {k: statistics.median(r[k] for r in rs) for k in rs[0]}
               for name, rs in runs.items()}
        print(f"{what} (medians of {args.runs} processes):")
        for name, m in med.items():
            print(f"  {name:9s} " + ", ".join(f"{k} {v:.4g}" for k, v in m.items()))
        if what == "overhead":
            for name, m in med.items():
                print(f"  {name:9s} Python per call above the kernel: "
                      f"{m['call_ms'] - m['kernel_ms']:.3f} ms (target < 0.2 ms)")
        if "baseline" in med:
            key = next(iter(med["this"]))
            print(f"  ratio this / baseline ({key}): "
                  f"{med['this'][key] / med['baseline'][key]:.2f}")


if __name__ == "__main__":
    main()
