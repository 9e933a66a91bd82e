"""Design-study throughput: a 200-case HEWL study (rigid model, realistic cycle, a grid of
supercapacitor size × Δ_T) serially and on 1 and 2 local worker processes.

Prints cases per second by executor, the ratio of 2 workers to 1, and the per-case
overhead of the study machinery (store, scheduling, pickling) as a share of a case's own
run time. Run: ``python benchmarks/bench_study.py [--cases N]``.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import tempfile
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / "models")]

from pog.study import Study, grid  # noqa: E402
from hewl.study import HewlCase  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", type=int, default=200)
    args = ap.parse_args()
    n_cs = 10
    n_dt = max(1, args.cases // n_cs)
    space = grid({"st.C_s": list(np.linspace(30.0, 70.0, n_cs)),
                  "Delta_T": list(np.linspace(20.0, 40.0, n_dt))})
    n = len(space.points)
    case = HewlCase("realistic", kind="rigid")
    case.setup()  # warm the on-disk cache of the compiled model once, outside the timings
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for label, executor, workers in (("serial", "serial", None),
                                         ("processes, 1 worker", "processes", 1),
                                         ("processes, 2 workers", "processes", 2)):
            store = pathlib.Path(tmp) / f"{label.replace(' ', '_').replace(',', '')}.csv"
            t0 = time.perf_counter()
            res = Study(case, space).run(store, executor=executor, workers=workers)
            wall = time.perf_counter() - t0
            per_case = np.asarray(res["wall_s"], dtype=float)
            rows.append((label, n, len(res.ok), wall, n / wall, float(np.median(per_case)),
                         float(np.mean(per_case))))
    print(f"HEWL study: {n} cases (rigid model, realistic cycle, C_s × Delta_T grid)")
    print(f"{'executor':24s} {'ok':>4s} {'wall [s]':>9s} {'cases/s':>8s} "
          f"{'case median [s]':>16s}")
    for label, _, ok, wall, rate, med, _mean in rows:
        print(f"{label:24s} {ok:4d} {wall:9.2f} {rate:8.2f} {med:16.4f}")
    serial = rows[0]
    overhead = (serial[3] / n - serial[6]) / serial[6]
    print(f"per-case overhead of the study (serial): {100 * overhead:.1f} % of a case's run "
          "time (target < 5 %)")
    print(f"2 workers / 1 worker throughput: {rows[2][4] / rows[1][4]:.2f}× (target ≥ 1.8×; "
          "worker start-up included)")


if __name__ == "__main__":
    main()
