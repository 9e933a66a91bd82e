"""Batches against one simulation per case: throughput (cases per second) of

(a) one ``pog.simulate`` call per case, in one process (the baseline);
(b) one ``pog.simulate_batch`` call for all the cases, in one process;
(c) a ``pog.study.Study`` of the same cases on 2 local worker processes, unbatched and
    batched (``ModelCase(..., batch=64)``), store and worker start-up included;

for three models compiled to C: the mass-spring-damper of ``tests/canned.py`` (2 states,
4 s: per-call overhead dominates), a chain of 10 stiff stages (19 states) and a chain of
100 (199 states, the integration dominates). Every figure is the median of ``--runs`` runs;
ratios are against (a) measured in the same run. Run: ``python benchmarks/bench_batch.py``.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys
import tempfile
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

import pog  # noqa: E402
from pog.study import ModelCase, Study, grid  # noqa: E402

import canned  # noqa: E402


def models(cache: str):
    """(label, compiled model, span, x0, inputs, parameter name, values, dt_out)."""
    msd = pog.compile_model(pog.derive(canned.msd_graph()), backend="c", cache_dir=cache)
    c10 = pog.compile_model(pog.derive(canned.chain_graph(10)), backend="c", cache_dir=cache)
    c100 = pog.compile_model(pog.derive(canned.chain_graph(100)), backend="c", cache_dir=cache)
    return [
        ("msd (2 states, 4 s)", msd, (0.0, 4.0), {"v": 1.0}, {"F_in": 0.5}, "b",
         np.linspace(0.1, 3.0, 400), "v", 0.02),
        ("chain 10 (19 states, 0.2 s)", c10, (0.0, 0.2), None, {"T_in": 1.0}, "K",
         np.linspace(2e4, 1e5, 200), "w9", 0.001),
        ("chain 100 (199 states, 0.2 s)", c100, (0.0, 0.2), None, {"T_in": 1.0}, "K",
         np.linspace(2e4, 1e5, 48), "w99", 0.001),
    ]


def median_rate(fn, n_cases: int, runs: int) -> tuple[float, list[float]]:
    rates = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        rates.append(n_cases / (time.perf_counter() - t0))
    return float(np.median(rates)), rates


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--batch", type=int, default=64)
    args = ap.parse_args()
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        rows = []
        counter = iter(range(10**6))
        for label, cm, span, x0, inputs, pname, values, ch, dt_out in models(tmp + "/cache"):
            K = len(values)
            opts = dict(inputs=inputs, dt_out=dt_out, rtol=1e-6, atol=1e-9)
            P = np.array([cm.parameter_vector({pname: v}) for v in values])

            def per_case():
                for k in range(K):
                    pog.simulate(cm, span, x0, p=P[k], progress=False, **opts)

            def batched():
                br = pog.simulate_batch(cm, span, P, x0, **opts)
                assert not br.failed

            # the same figures both ways (checked once, outside the timings)
            br = pog.simulate_batch(cm, span, P, x0, **opts)
            ref = pog.simulate(cm, span, x0, p=P[K // 2], progress=False, **opts)
            assert np.array_equal(br[ch][K // 2], ref[ch])

            space = grid({pname: [float(v) for v in values]})
            plain = ModelCase(cm, span, {"end": f"final:{ch}", "peak": f"absmax:{ch}"},
                              x0=x0, **opts)
            bcase = ModelCase(cm, span, {"end": f"final:{ch}", "peak": f"absmax:{ch}"},
                              x0=x0, batch=args.batch, **opts)

            def study(case):
                def run():
                    store = pathlib.Path(tmp) / f"s{next(counter)}.csv"
                    res = Study(case, space).run(store, executor="processes", workers=2)
                    assert len(res.ok) == K
                return run

            r_a, ra = median_rate(per_case, K, args.runs)
            r_b, rb = median_rate(batched, K, args.runs)
            r_c1, rc1 = median_rate(study(plain), K, args.runs)
            r_c2, rc2 = median_rate(study(bcase), K, args.runs)
            rows.append((label, K, r_a, r_b, r_c1, r_c2, ra, rb, rc1, rc2))
    print(f"Batches: cases/s, median of {args.runs} runs (ratio to (a) in brackets); "
          f"studies on 2 worker processes, batch = {args.batch}; {os.cpu_count()} cores, "
          f"load average {load0:.2f} before, {os.getloadavg()[0]:.2f} after")
    print(f"{'model':30s} {'cases':>5s} {'(a) simulate/case':>18s} {'(b) simulate_batch':>22s} "
          f"{'(c) study 2 proc':>20s} {'(c) study 2 proc, batched':>26s}")
    for label, K, a, b, c1, c2, *_ in rows:
        print(f"{label:30s} {K:5d} {a:18.1f} {b:12.1f} ({b / a:5.2f}×) {c1:10.1f} "
              f"({c1 / a:5.2f}×) {c2:16.1f} ({c2 / a:5.2f}×)")
    print("batched / unbatched study on 2 processes: " +
          ", ".join(f"{label.split(' (')[0]} {c2 / c1:.2f}×" for label, _, _, _, c1, c2, *_
                    in rows))
    print("all runs (cases/s):")
    for label, _, _, _, _, _, ra, rb, rc1, rc2 in rows:
        fmt = ", ".join
        print(f"  {label}: (a) {fmt(f'{r:.1f}' for r in ra)}; (b) {fmt(f'{r:.1f}' for r in rb)}; "
              f"(c) {fmt(f'{r:.1f}' for r in rc1)}; (c, batched) {fmt(f'{r:.1f}' for r in rc2)}")


if __name__ == "__main__":
    main()
