"""Dynamic-programming benchmark: the 89 s paper cycle at 0.1 s steps (890 steps), 201
stored-energy points, 50 × 20 engine operating points (the issue's minimum: 200 points and
50 × 20 engine points, under 30 s on the 2-core machine).

Timed separately, each the median of ``RUNS`` runs:

* the quasi-static model on the cycle (:class:`hewl.quasistatic.QuasiStaticModel`): the
  mechanics' numeric matrices at each step's gear ratio and mass, the machines' relations
  (its symbolic derivation is once per process and is timed once, before);
* the DP (:func:`hewl.optimal.dynamic_programming`): the evaluation of every engine point at
  every step, the backward recursion, the forward pass;
* ``engine_off=True`` adds one control.

Run: ``python benchmarks/bench_dp.py`` (``--runs N``, ``--grid N``, ``--cycle NAME``).
"""

from __future__ import annotations

import argparse
import pathlib
import platform
import statistics
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "models"))

from hewl.cycle import load_cycle  # noqa: E402
from hewl.optimal import dynamic_programming  # noqa: E402
from hewl.quasistatic import QuasiStaticModel, mechanical_model  # noqa: E402

RUNS = 3
TARGET_S = 30.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=RUNS)
    ap.add_argument("--grid", type=int, default=201)
    ap.add_argument("--engine-grid", default="50x20")
    ap.add_argument("--cycle", default="paper")
    args = ap.parse_args(argv)
    n_w, n_T = (int(x) for x in args.engine_grid.split("x"))
    cyc = load_cycle(args.cycle)
    t0 = time.perf_counter()
    mechanical_model()
    derive_s = time.perf_counter() - t0
    build, dp, dp_off, fuel = [], [], [], []
    for _ in range(args.runs):
        t0 = time.perf_counter()
        qs = QuasiStaticModel(cyc, dt=0.1)
        build.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        res = dynamic_programming(qs, n_E=args.grid, n_w=n_w, n_T=n_T)
        dp.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        dynamic_programming(qs, n_E=args.grid, n_w=n_w, n_T=n_T, engine_off=True)
        dp_off.append(time.perf_counter() - t0)
        fuel.append(res.fuel_g)
    med = statistics.median
    print(f"DP benchmark, cycle {args.cycle!r} ({cyc.duration:g} s, 890 steps of 0.1 s), "
          f"{res.info['grid_points']} stored-energy points, {res.info['engine_points']} engine "
          f"points ({n_w} x {n_T} within full load); {platform.processor() or platform.machine()}, "
          f"median of {args.runs}")
    print(f"  symbolic derivation of the mechanics (once)   {derive_s:8.2f} s")
    print(f"  quasi-static model on the cycle              {med(build):8.2f} s")
    print(f"  DP (evaluation, backward, forward)           {med(dp):8.2f} s   "
          f"(target < {TARGET_S:g} s: {'met' if med(dp) + med(build) < TARGET_S else 'MISSED'})")
    print(f"  DP with the engine off allowed               {med(dp_off):8.2f} s")
    print(f"  fuel bound                                   {fuel[-1]:8.2f} g")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
