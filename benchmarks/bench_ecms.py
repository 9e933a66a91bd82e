"""ECMS benchmark: ``hewl simulate`` with ``--strategy ecms`` and ``aecms`` against rule (7)
on the same cycle (the issue's target: an ECMS run adds less than 2× to a rule-(7) run).

Each strategy is simulated ``RUNS`` times in this process after one warm-up run (the
compiled loop then comes from the cache; a first compile of the ECMS loop is a one-off of
several minutes); timed are the integration alone (``summary.timing_s.simulate``) and the
whole :func:`hewl.simulation.simulate_hewl` call, with the equivalence factor given
(``s``), so that the DP that tunes it by default is not in the ECMS's time (it is timed
once, separately). Medians.

Run: ``python benchmarks/bench_ecms.py`` (``--runs N``, ``--cycle NAME``).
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
from hewl.ecms import dp_costate  # noqa: E402
from hewl.params import defaults  # noqa: E402
from hewl.simulation import simulate_hewl  # noqa: E402

RUNS = 5
TARGET_RATIO = 2.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=RUNS)
    ap.add_argument("--cycle", default="paper")
    args = ap.parse_args(argv)
    cyc = load_cycle(args.cycle, empty_mass=14.4e3)
    t0 = time.perf_counter()
    s = dp_costate(cyc, defaults())
    dp_s = time.perf_counter() - t0
    med = statistics.median
    out = {}
    for name in ("rule7", "ecms", "aecms"):
        kw = {} if name == "rule7" else {"strategy": name, "s": s}
        simulate_hewl(cyc, **kw)  # warm-up: compile or cache hit
        sim, whole = [], []
        for _ in range(args.runs):
            t0 = time.perf_counter()
            run = simulate_hewl(cyc, **kw)
            whole.append(time.perf_counter() - t0)
            sim.append(run.summary["timing_s"]["simulate"])
        out[name] = (med(sim), med(whole), run.summary["fuel_g"])
    print(f"ECMS benchmark, cycle {args.cycle!r} ({cyc.duration:g} s); "
          f"{platform.processor() or platform.machine()}, median of {args.runs}")
    print(f"  DP co-state for s (once, coarse grids)   {dp_s:8.2f} s "
          f"(s = {s * 3.6e6:.1f} g/kWh)")
    base_sim, base_whole = out["rule7"][:2]
    for name, (sim, whole, fuel) in out.items():
        print(f"  {name:<6} integration {sim:7.3f} s ({sim / base_sim:4.2f}×), "
              f"simulate_hewl {whole:7.3f} s ({whole / base_whole:4.2f}×), fuel {fuel:.1f} g")
    worst = max(out[n][1] / base_whole for n in ("ecms", "aecms"))
    print(f"  target: ECMS adds less than {TARGET_RATIO:g}× to rule (7): "
          f"{'met' if worst < TARGET_RATIO else 'MISSED'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
