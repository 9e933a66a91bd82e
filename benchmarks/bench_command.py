"""Where users wait: the whole ``hewl simulate`` command, and finding a cached compiled model.

* **Whole command, warm cache**: ``python -m hewl simulate --out <tmp> --force`` (the paper
  cycle, figures included) as a new process, wall and CPU time (user + system of the
  child), median of ``--runs`` runs. With ``--baseline DIR`` (a checkout of an earlier pog,
  e.g. ``git worktree add <dir> <commit>``) the same command of that tree runs
  interleaved with this one, and the ratios this / baseline are printed: the machine's load
  moves both alike.
* **Empty cache** (``--cold``): the same command with ``POG_CACHE_DIR`` set to a new empty
  folder, once per tree.
* **Profile** (``--profile``): the warm command of each tree once under ``cProfile`` with
  CPU time as its clock (the whole process: imports, figures and files included), its
  largest cumulative entries and their shares of the whole.
* **Finding the cached model** (in this process, after one warm-up): the source path
  (:func:`hewl.plant.plant_source`, the closed loop, ``pog.compile_model``: no derivation)
  against the derived path (:func:`hewl.plant.plant_model`, the closed loop, the
  structure key), and the source key alone (the graph's fingerprint and the blocks'
  structure), CPU time, medians.
* **The first hit in a new process** (``--first-hit``): the source path of the elastic
  loop as the first work of a new interpreter of each tree (after its imports, which are
  not counted), where no memo of a parse or a check helps: what a warm command pays.

Run: ``python benchmarks/bench_command.py [--runs 5] [--baseline DIR] [--cold] [--profile]
[--first-hit]``.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import resource
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent


def _env(tree: pathlib.Path, cache: str | None = None) -> dict:
    # the child runs in ``tree`` (``cwd=tree``): ``python -m`` and ``-c`` put the working
    # directory before PYTHONPATH, so a baseline run from this checkout would import this
    # checkout's pog
    env = dict(os.environ)
    env["PYTHONPATH"] = f"{tree}{os.pathsep}{tree / 'models'}"
    env["MPLBACKEND"] = "Agg"
    if cache is not None:
        env["POG_CACHE_DIR"] = cache
    return env


def command(tree: pathlib.Path, out: str, cache: str | None = None) -> tuple[float, float]:
    """Wall and CPU seconds of one ``hewl simulate`` of ``tree``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "hewl", "simulate", "--out", out, "--force"],
                   env=_env(tree, cache), check=True, stdout=subprocess.DEVNULL, cwd=tree)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    _REPORTED.setdefault(str(tree), []).append((wall, _reported(out)))
    return wall, cpu


#: per tree: (wall measured here, the whole command's seconds its summary reports)
_REPORTED: dict[str, list[tuple[float, float | None]]] = {}


def _reported(out: str) -> float | None:
    """``timing_s.command`` of the run's ``summary.json`` (``None`` if it has none)."""
    try:
        with open(os.path.join(out, "summary.json"), encoding="utf-8") as f:
            return json.load(f)["timing_s"].get("command")
    except (OSError, KeyError, ValueError):
        return None


def _median(xs):
    return statistics.median(xs)


def whole_command(trees: dict[str, pathlib.Path], runs: int) -> dict[str, tuple[float, float]]:
    out = tempfile.mkdtemp(prefix="bench-command-")
    for tree in trees.values():  # warm the cache and the file system
        command(tree, out)
    res: dict[str, list] = {k: [] for k in trees}
    for _ in range(runs):
        for name, tree in trees.items():
            res[name].append(command(tree, out))
    return {k: (_median([w for w, _ in v]), _median([c for _, c in v])) for k, v in res.items()}


def cold_command(trees: dict[str, pathlib.Path]) -> dict[str, tuple[float, float]]:
    out = tempfile.mkdtemp(prefix="bench-command-")
    return {name: command(tree, out, tempfile.mkdtemp(prefix="bench-cache-"))
            for name, tree in trees.items()}


_PROFILED = """
import cProfile, pstats, sys, time
pr = cProfile.Profile(time.process_time)
pr.enable()
from hewl.cli import main
code = main(["simulate", "--out", sys.argv[1], "--force", "--quiet"])
pr.disable()
pr.dump_stats(sys.argv[2])
raise SystemExit(code)
"""

#: entries of the libraries to show (substrings of their pstats names) and the imports
#: (module-level code of these files)
_LIBRARY = ("figure.py:3360(savefig)", "mathtext.py:62(parse)", "axis.py:1335(_update_ticks)",
            "legend.py:765(draw)")
_IMPORTS = ("numpy/__init__.py", "sympy/__init__.py", "networkx/__init__.py",
            "scipy/interpolate/__init__.py", "scipy/optimize/__init__.py",
            "matplotlib/figure.py")


def profile(tree: pathlib.Path, top: int = 14) -> list[tuple[str, float]]:
    """The warm ``hewl simulate`` of ``tree`` once under cProfile (CPU clock): the whole
    command's profiled seconds, the ``top`` entries of pog and hewl by cumulative CPU time,
    the library entries of :data:`_LIBRARY` and the imports of :data:`_IMPORTS`, each
    ``(name, seconds)``."""
    import pstats

    out = tempfile.mkdtemp(prefix="bench-command-")
    stats_file = os.path.join(out, "profile.stats")
    subprocess.run([sys.executable, "-c", _PROFILED, os.path.join(out, "run"), stats_file],
                   env=_env(tree), check=True, stdout=subprocess.DEVNULL, cwd=tree)
    st = pstats.Stats(stats_file)
    own, lib, imports = [], [], []
    for (file, line, fn), (_, _, _, cum, _) in st.stats.items():
        path = pathlib.Path(file).as_posix()
        name = f"{pathlib.Path(file).name}:{line}({fn})"
        if fn == "<module>" and line <= 1 and any(path.endswith("site-packages/" + m) for m in _IMPORTS):
            imports.append((f"import {path.rsplit('site-packages/', 1)[-1]}", cum))
        elif any(name.endswith(e) for e in _LIBRARY):
            lib.append((name, cum))
        elif "site-packages" not in path and ("/pog/" in path or "/hewl/" in path):
            pkg = "hewl" if "/hewl/" in path else "pog"
            rel = f"{pkg}/" + path.split(f"/{pkg}/", 1)[-1]
            own.append((f"{rel}:{line}({fn})", cum))
    ranked = sorted(own, key=lambda kv: -kv[1])[:top]
    return [("whole command (profiled)", st.total_tt), *ranked,
            *sorted(lib, key=lambda kv: -kv[1]), *sorted(imports, key=lambda kv: -kv[1])]


def lookup(runs: int) -> dict[str, float]:
    """CPU seconds (medians) of finding the cached HEWL loop by its source and by its
    derivation, and of the source key alone."""
    sys.path[:0] = [str(ROOT), str(ROOT / "models")]
    import pog
    from hewl.control import closed_loop
    from hewl.cycle import load_cycle
    from hewl.params import defaults
    from hewl.plant import plant_model, plant_source
    from hewl.simulation import strategy_from

    v = defaults()
    s = strategy_from(v)
    cyc = load_cycle("paper", empty_mass=14.4e3)

    def by_source():
        return pog.compile_model(closed_loop(plant_source("elastic", v), cyc, v, s))

    def by_derivation():
        return pog.compile_model(closed_loop(plant_model("elastic", v), cyc, v, s))

    def key_only():
        loop = closed_loop(plant_source("elastic", v), cyc, v, s)
        t = time.process_time()
        loop.compile_source()
        return time.process_time() - t

    assert by_source().meta["key"] == by_derivation().meta["key"]
    out: dict[str, list] = {"source": [], "derivation": [], "key": []}
    for _ in range(runs):
        for name, fn in (("source", by_source), ("derivation", by_derivation)):
            t = time.process_time()
            fn()
            out[name].append(time.process_time() - t)
        out["key"].append(key_only())
    return {k: _median(v) for k, v in out.items()}


_FIRST_HIT = """
import sys, time
import pog
from hewl.control import closed_loop
from hewl.cycle import load_cycle
from hewl.params import defaults
from hewl.plant import plant_source
from hewl.simulation import strategy_from
v = defaults()
s, cyc = strategy_from(v), load_cycle("paper", empty_mass=14.4e3)
t = time.process_time()
cm = pog.compile_model(closed_loop(plant_source("elastic", v), cyc, v, s))
print(time.process_time() - t, cm.cache_hit)
"""


def first_hit(trees: dict[str, pathlib.Path], runs: int) -> dict[str, float]:
    """CPU seconds (medians) of the first cache hit of the elastic HEWL loop in a new
    process of each tree, interleaved (a first run of each warms the cache)."""
    out: dict[str, list] = {name: [] for name in trees}
    for k in range(runs + 1):
        for name, tree in trees.items():
            done = subprocess.run([sys.executable, "-c", _FIRST_HIT], env=_env(tree),
                                  cwd=tree, check=True, capture_output=True, text=True)
            sec, hit = done.stdout.split()
            if k:
                assert hit == "True", f"{name}: not a cache hit"
                out[name].append(float(sec))
    return {name: _median(v) for name, v in out.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--baseline", type=pathlib.Path, default=None,
                    help="a checkout of an earlier pog to compare with")
    ap.add_argument("--cold", action="store_true", help="also the empty-cache command")
    ap.add_argument("--profile", action="store_true",
                    help="also the warm command of each tree once under cProfile")
    ap.add_argument("--first-hit", action="store_true",
                    help="only the first cache hit in a new process of each tree")
    args = ap.parse_args()
    trees = {"this": ROOT}
    if args.baseline is not None:
        trees["baseline"] = args.baseline.resolve()
    if args.first_hit:
        fh = first_hit(trees, args.runs)
        print(f"first cache hit of the HEWL loop in a new process (CPU, medians of "
              f"{args.runs}):")
        for name, sec in fh.items():
            print(f"  {name:9s} {sec * 1e3:8.1f} ms")
        if "baseline" in fh:
            print(f"  ratio this / baseline: {fh['this'] / fh['baseline']:.3f}")
        return
    print(f"whole command, warm cache (medians of {args.runs}; wall / CPU s):")
    warm = whole_command(trees, args.runs)
    for name, (w, c) in warm.items():
        print(f"  {name:9s} {w:7.2f} s wall  {c:7.2f} s CPU")
    if "baseline" in warm:
        print(f"  ratio this / baseline: wall {warm['this'][0] / warm['baseline'][0]:.2f}, "
              f"CPU {warm['this'][1] / warm['baseline'][1]:.2f}")
    for name, tree in trees.items():
        pairs = [(w, r) for w, r in _REPORTED.get(str(tree), []) if r is not None]
        if pairs:  # the summary's timing line against the wall time measured from outside
            print(f"  {name:9s} the summary's 'whole command' is "
                  f"{_median([r / w for w, r in pairs]):.3f} of the wall time measured here "
                  f"(median of {len(pairs)}; the rest: starting the interpreter, exiting)")
    if args.cold:
        print("whole command, empty cache (one run; wall / CPU s):")
        for name, (w, c) in cold_command(trees).items():
            print(f"  {name:9s} {w:7.2f} s wall  {c:7.2f} s CPU")
    if args.profile:
        for name, tree in trees.items():
            rows = profile(tree)
            whole = rows[0][1]
            print(f"profile of the warm command, {name} (cumulative CPU s, share):")
            for entry, sec in rows:
                print(f"  {sec:8.2f}  {100 * sec / whole:5.1f} %  {entry}")
    lk = lookup(args.runs)
    print(f"finding the cached HEWL loop (CPU, medians of {args.runs}):")
    print(f"  by its source      {lk['source'] * 1e3:8.1f} ms (graph, loop, key, entry)")
    print(f"  by its derivation  {lk['derivation'] * 1e3:8.1f} ms (derive, reduce, spec, "
          f"structure key, entry)")
    print(f"  source key alone   {lk['key'] * 1e3:8.1f} ms")
    print(f"  ratio source / derivation: {lk['source'] / lk['derivation']:.3f}")


if __name__ == "__main__":
    main()
