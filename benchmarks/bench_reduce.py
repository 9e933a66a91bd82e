"""Benchmark: derive and rigidly reduce a chain of N inertia–stiff-spring–gear stages.

Stage ``i``: inertia ``J_i`` (state ``w_i``, bearing ``b_i``) → gear ratio ``n_i`` → stiff mesh
spring ``K_i`` with damping ``d_i`` in parallel → gear body ``G_i`` (state ``v_i``, bearing
``c_i``) → soft shaft ``k_i`` (state ``S_i``) → the next stage's inertia. A torque drives
``J_0``. All parameters are symbolic. ``reduce_rigid`` makes every ``K_i`` rigid: each stage's
``J_i`` and ``G_i`` merge into one body (``L1 = J_i + G_i n_i²``), the soft shafts stay, so the
model goes from ``4N − 1`` to ``2N − 1`` states.

For each N the script prints the medians (of ``--repeat`` runs, default 5) of: the symbolic
derivation (``pog.derive``), the reduction (``reduce_rigid``) and, as the baseline measured in
the same run, the plain congruence ``T1ᵀ L T1``, ``T1ᵀ A T1`` with sympy sparse matrices on the
same ``T1`` (up to ``--baseline-max`` stages). Building the graph is timed once. Then the
growth exponents ``log(t2/t1)/log(N2/N1)`` between successive N. Target: the reduction of
N = 1000 under 20 s with growth no worse than about N^1.5.

    python benchmarks/bench_reduce.py [--sizes 10 100 1000] [--repeat 5] [--baseline-max 200]

With ``--tree <checkout>`` (of an earlier pog) it measures instead, for each N, the CPU time
of derive and of derive + reduce in a fresh process per tree and repeat (the trees
interleaved, so that the machine's load moves both alike), prints the medians, the cost per
stage, the ratio this / baseline, the growth exponents, and checks that both trees give the
same derived and reduced models (a hash of the ``srepr`` of every matrix). Target: derive +
reduce of N = 1000 under 5 s CPU, growth about linear (exponent ≤ 1.15).

    python benchmarks/bench_reduce.py --tree <checkout> [--sizes 100 200 500 1000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import pathlib
import statistics
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
if "--measure" not in sys.argv:  # a measurement imports pog from the tree it measures
    sys.path.insert(0, str(ROOT))

import sympy as sp  # noqa: E402

import pog  # noqa: E402
from pog.reduce import reduce_rigid  # noqa: E402


def chain(n: int) -> pog.Graph:
    g = pog.Graph(f"chain_{n}")
    g.add(pog.EffortSource("T", input="T_in"))
    prev = "T"
    for i in range(n):
        g.add(pog.Inertia(f"J{i}", f"J_{i}", state=f"w_{i}"), pog.Damper(f"b{i}", f"b_{i}"),
              pog.Transformer(f"n{i}", f"n_{i}"), pog.Spring(f"K{i}", f"K_{i}", state=f"F_{i}"),
              pog.Damper(f"d{i}", f"d_{i}"), pog.Inertia(f"G{i}", f"G_{i}", state=f"v_{i}"),
              pog.Damper(f"c{i}", f"c_{i}"))
        g.connect(prev, f"J{i}")
        g.connect(f"J{i}", f"b{i}")
        g.chain(f"J{i}", f"n{i}", f"K{i}", f"G{i}")
        g.connect(f"n{i}", f"d{i}")
        g.connect(f"d{i}", f"G{i}")
        g.connect(f"G{i}", f"c{i}")
        if i < n - 1:
            g.add(pog.Spring(f"k{i}", f"k_{i}", state=f"S_{i}"))
            g.connect(f"G{i}", f"k{i}")
            prev = f"k{i}"
    return g


def timed(f, repeat: int):
    times, result = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = f()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), result


def plain_congruence(model: pog.Model, T1: sp.ImmutableSparseMatrix):
    """The baseline: sympy sparse matrix products, nothing else."""
    T = sp.SparseMatrix(T1)
    return T.T * sp.SparseMatrix(model.L) * T, T.T * sp.SparseMatrix(model.A) * T


def _model_hash(m) -> str:
    # a matrix by its shape and its nonzero entries in (row, column) order: ``srepr`` of a
    # sparse matrix spells out every entry, zeros included (quadratic: about a minute per
    # matrix of the 1000-stage chain); ``args`` keeps the order the entries were stored in
    h = hashlib.sha256()
    for M in (m.L, m.A, m.B, m.C, m.D, m.nonlinear, m.output_nonlinear):
        h.update(repr(M.shape).encode())
        h.update(sp.srepr(sorted(M.todok().items())).encode())
        h.update(repr(M.args).encode())
    for part in (m.dissipation, m.supply, dict(m.section_variables)):
        h.update(sp.srepr(sorted(part.items())).encode())
    return h.hexdigest()[:16]


def measure(n: int) -> dict:
    """CPU seconds of building, deriving and reducing the N-stage chain in this process."""
    t0 = time.process_time()
    g = chain(n)
    t1 = time.process_time()
    model = pog.derive(g)
    t2 = time.process_time()
    red = reduce_rigid(model, [f"K{i}" for i in range(n)])
    t3 = time.process_time()
    assert red.n_states == 2 * n - 1, red.n_states
    return {"build": t1 - t0, "derive": t2 - t1, "reduce": t3 - t2, "total": t3 - t1,
            "derived": _model_hash(model), "reduced": _model_hash(red)}


def _in_process(tree: pathlib.Path, n: int) -> dict:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tree), str(tree / "models")]))
    done = subprocess.run([sys.executable, __file__, "--measure", str(n)], env=env,
                          capture_output=True, text=True, cwd=str(tree), check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def compare(tree: pathlib.Path, sizes: list[int], repeat: int) -> int:
    trees = {"this": ROOT, "baseline": tree.resolve()}
    med: dict[str, dict[int, dict]] = {name: {} for name in trees}
    same = True
    print(f"{'N':>6} {'tree':>9} {'derive[s]':>10} {'reduce[s]':>10} {'total[s]':>9} "
          f"{'ms/stage':>9} {'this/base':>10}")
    for n in sizes:
        runs: dict[str, list[dict]] = {name: [] for name in trees}
        for _ in range(repeat):
            for name, t in trees.items():
                runs[name].append(_in_process(t, n))
        for name, rs in runs.items():
            med[name][n] = {k: statistics.median(r[k] for r in rs)
                            for k in ("derive", "reduce", "total")}
            med[name][n]["hash"] = (rs[0]["derived"], rs[0]["reduced"])
        ok = med["this"][n]["hash"] == med["baseline"][n]["hash"]
        same &= ok
        for name in trees:
            m = med[name][n]
            ratio = m["total"] / med["baseline"][n]["total"]
            print(f"{n:>6} {name:>9} {m['derive']:10.3f} {m['reduce']:10.3f} {m['total']:9.3f} "
                  f"{1e3 * m['total'] / n:9.2f} {ratio:10.2f}", flush=True)
        print(f"{'':>6} models identical (derived, reduced): {ok}", flush=True)
    print("\ngrowth exponents of derive + reduce, log(t2/t1)/log(N2/N1):")
    for name in trees:
        ex = [math.log(med[name][b]["total"] / med[name][a]["total"]) / math.log(b / a)
              for a, b in zip(sizes, sizes[1:])]
        print(f"  {name:9s} " + "  ".join(f"N^{e:.2f}" for e in ex)
              + ("  (linear)" if ex and max(ex) <= 1.15 else ""))
    last = sizes[-1]
    t = med["this"][last]["total"]
    target = f" (target at N = 1000: < 5 s, {'met' if t < 5 else 'not met'})" if last == 1000 else ""
    print(f"\nderive + reduce of N = {last}: {t:.2f} s CPU{target}, baseline {med['baseline'][last]['total']:.2f} s, "
          f"ratio {t / med['baseline'][last]['total']:.2f}; models identical: {same}")
    return 0 if same else 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--measure", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--tree", type=pathlib.Path, default=None,
                    help="a checkout of an earlier pog: measure both in fresh processes")
    ap.add_argument("--sizes", type=int, nargs="+", default=None)
    ap.add_argument("--repeat", type=int, default=None)
    ap.add_argument("--baseline-max", type=int, default=200,
                    help="largest N for the plain sympy baseline (it is slow)")
    args = ap.parse_args(argv)
    if args.measure:
        print(json.dumps(measure(args.measure)))
        return 0
    if args.tree is not None:
        return compare(args.tree, args.sizes or [100, 200, 500, 1000], args.repeat or 3)
    args.sizes = args.sizes or [10, 100, 1000]
    args.repeat = args.repeat or 5
    rows = []
    print(f"{'N':>6} {'states':>12} {'build[s]':>9} {'derive[s]':>10} {'reduce[s]':>10} "
          f"{'baseline[s]':>12} {'reduce/baseline':>16}")
    for n in args.sizes:
        t0 = time.perf_counter()
        g = chain(n)
        t_build = time.perf_counter() - t0
        t_derive, model = timed(lambda: pog.derive(g), args.repeat)
        elements = [f"K{i}" for i in range(n)]
        t_reduce, red = timed(lambda: reduce_rigid(model, elements), args.repeat)
        assert red.n_states == 2 * n - 1, red.n_states
        if n <= args.baseline_max:
            t_base, _ = timed(lambda: plain_congruence(model, red.T1), args.repeat)
            ratio = f"{t_reduce / t_base:16.2f}"
            base = f"{t_base:12.3f}"
        else:
            t_base, ratio, base = math.nan, f"{'-':>16}", f"{'-':>12}"
        rows.append((n, t_derive, t_reduce))
        print(f"{n:>6} {model.n_states:>5} → {red.n_states:<4} {t_build:9.3f} {t_derive:10.3f} "
              f"{t_reduce:10.3f} {base} {ratio}", flush=True)
    print("\ngrowth exponents log(t2/t1)/log(N2/N1):")
    for (n1, d1, r1), (n2, d2, r2) in zip(rows, rows[1:]):
        e = math.log(n2 / n1)
        print(f"  N {n1:>5} → {n2:<5}  derive N^{math.log(d2 / d1) / e:.2f}   "
              f"reduce N^{math.log(r2 / r1) / e:.2f}")
    last = rows[-1]
    print(f"\nreduce of N = {last[0]}: {last[2]:.2f} s (target < 20 s); "
          f"derive + reduce: {last[1] + last[2]:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
