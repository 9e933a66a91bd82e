"""Where users wait: the whole ``hewl compare`` command (every shipped cycle, figures included).

* **Warm cache**: ``python -m hewl compare --out <tmp> --force --quiet`` as a new process,
  wall and CPU time (user + system of the child and of its worker processes), median of
  ``--runs`` runs after one warm-up run per tree. With ``--baseline DIR`` (a checkout of
  an earlier pog, e.g. ``git worktree add <dir> <commit>``) the same command of that tree
  runs interleaved with this one, and the ratios this / baseline are printed: the
  machine's load moves both alike. ``--jobs N`` is passed to this tree's command (default:
  the command's own, all cores); the baseline runs its own default.
* **Empty cache** (``--cold``): the same command with ``POG_CACHE_DIR`` set to a new empty
  folder, once per tree (every compiled loop generated and built).
* **Same results**: each tree's ``comparison.json`` of its last run, compared entry by
  entry without the provenance (the command line, the time, the commit): ``identical`` or
  the first keys that differ.
* **Profile** (``--profile``): this tree's warm command once, serial (``--jobs 1``: a
  profile sees one process), under ``cProfile`` with CPU time as its clock; its largest
  cumulative entries and their shares.

``--serial`` adds this tree with ``--jobs 1`` to the warm runs (a third command,
interleaved).

Run: ``python benchmarks/bench_compare.py [--runs 3] [--baseline DIR] [--jobs N] [--serial]
[--cold] [--profile]``.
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

# the child's environment: its tree's pog and hewl first, matplotlib without a display
from bench_command import _env  # noqa: E402 - this script's folder is on the path

ROOT = pathlib.Path(__file__).resolve().parent.parent


def command(tree: pathlib.Path, out: str, extra: list[str], cache: str | None = None
            ) -> tuple[float, float]:
    """Wall and CPU seconds of one ``hewl compare`` of ``tree`` (the CPU of its worker
    processes included: they are its children, waited for)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "hewl", "compare", "--out", out, "--force",
                    "--quiet", *extra], env=_env(tree, cache), check=True,
                   stdout=subprocess.DEVNULL, cwd=tree)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def _load() -> str:
    return ", ".join(f"{x:.1f}" for x in os.getloadavg())


def same_results(outs: dict[str, str]) -> str:
    """``identical`` when every tree's ``comparison.json`` (less its provenance) is the
    first's, else the keys where they part."""
    docs = {}
    for name, out in outs.items():
        with open(os.path.join(out, "comparison.json"), encoding="utf-8") as f:
            d = json.load(f)
        d.pop("provenance", None)
        docs[name] = d
    first, *rest = docs.values()
    diffs = [p for d in rest for p in _differ(first, d, "")]
    return "identical" if not diffs else "DIFFERENT at " + ", ".join(diffs[:8])


def _differ(a, b, path: str) -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        keys = list(a) + [k for k in b if k not in a]
        return [p for k in keys for p in _differ(a.get(k), b.get(k), f"{path}/{k}")]
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [p for i, (x, y) in enumerate(zip(a, b)) for p in _differ(x, y, f"{path}[{i}]")]
    return [] if json.dumps(a) == json.dumps(b) else [path or "/"]


def warm(trees: dict[str, pathlib.Path], runs: int, extra: dict[str, list[str]]) -> dict:
    outs = {name: tempfile.mkdtemp(prefix=f"bench-compare-{name}-") for name in trees}
    for name, tree in trees.items():  # warm the cache and the file system
        command(tree, outs[name], extra[name])
    res: dict[str, list] = {k: [] for k in trees}
    for i in range(runs):
        for name, tree in trees.items():
            res[name].append(command(tree, outs[name], extra[name]))
            print(f"  run {i + 1} {name}: {res[name][-1][0]:.1f} s wall, "
                  f"{res[name][-1][1]:.1f} s CPU (load {_load()})", flush=True)
    med = {k: (statistics.median([w for w, _ in v]), statistics.median([c for _, c in v]))
           for k, v in res.items()}
    return {"medians": med, "results": same_results(outs)}


def cold(trees: dict[str, pathlib.Path], extra: dict[str, list[str]]) -> dict:
    out: dict[str, tuple[float, float]] = {}
    for name, tree in trees.items():
        folder = tempfile.mkdtemp(prefix=f"bench-compare-{name}-")
        out[name] = command(tree, folder, extra[name], tempfile.mkdtemp(prefix="bench-cache-"))
        print(f"  empty cache {name}: {out[name][0]:.1f} s wall, {out[name][1]:.1f} s CPU "
              f"(load {_load()})", flush=True)
    return out


_PROFILED = """
import cProfile, pstats, sys, time
pr = cProfile.Profile(time.process_time)
pr.enable()
from hewl.cli import main
code = main(["compare", "--out", sys.argv[1], "--force", "--quiet", "--jobs", "1"])
pr.disable()
pr.dump_stats(sys.argv[2])
raise SystemExit(code)
"""


def profile(tree: pathlib.Path, top: int = 25) -> None:
    import pstats

    out = tempfile.mkdtemp(prefix="bench-compare-prof-")
    dump = os.path.join(out, "profile.out")
    subprocess.run([sys.executable, "-c", _PROFILED, out, dump], env=_env(tree), check=True,
                   stdout=subprocess.DEVNULL, cwd=tree)
    st = pstats.Stats(dump)
    total = max(v[3] for v in st.stats.values())
    rows = sorted(st.stats.items(), key=lambda kv: -kv[1][3])[:top]
    print(f"profile of {tree} (CPU clock, serial; whole {total:.1f} s):")
    for (file, line, fn), (_, _, _, cum, _) in rows:
        short = "/".join(pathlib.Path(file).parts[-2:])
        print(f"  {cum:8.2f} s {100 * cum / total:5.1f} %  {short}:{line}({fn})")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--baseline", type=pathlib.Path, default=None)
    ap.add_argument("--jobs", type=int, default=None, help="this tree's --jobs")
    ap.add_argument("--serial", action="store_true",
                    help="also this tree with --jobs 1, interleaved (not on the empty cache)")
    ap.add_argument("--cold", action="store_true")
    ap.add_argument("--profile", action="store_true")
    args = ap.parse_args(argv)
    trees = {"this": ROOT}
    if args.baseline is not None:
        trees["baseline"] = args.baseline.resolve()
    extra = {k: [] for k in trees}
    if args.jobs is not None:
        extra["this"] = ["--jobs", str(args.jobs)]
    if args.serial:
        trees["this --jobs 1"] = ROOT
        extra["this --jobs 1"] = ["--jobs", "1"]
    print(f"hewl compare, {os.cpu_count()} cores, load {_load()} at the start", flush=True)
    w = warm(trees, args.runs, extra)
    for name, (wall, cpu) in w["medians"].items():
        print(f"warm, median of {args.runs}, {name}: {wall:.1f} s wall, {cpu:.1f} s CPU")
    if "baseline" in trees:
        (tw, tc), (bw, bc) = w["medians"]["this"], w["medians"]["baseline"]
        print(f"warm this / baseline: wall {tw / bw:.2f}, CPU {tc / bc:.2f}")
    print(f"comparison.json of the trees: {w['results']}")
    if "this --jobs 1" in trees:
        (sw, sc), (bw, bc) = w["medians"]["this --jobs 1"], w["medians"]["baseline"]
        print(f"warm this --jobs 1 / baseline: wall {sw / bw:.2f}, CPU {sc / bc:.2f}")
    if args.cold:
        c = cold({k: t for k, t in trees.items() if k != "this --jobs 1"}, extra)
        if "baseline" in c:
            (tw, tc), (bw, bc) = c["this"], c["baseline"]
            print(f"empty cache this / baseline: wall {tw / bw:.2f}, CPU {tc / bc:.2f}")
    if args.profile:
        for tree in trees.values():
            profile(tree)
    print(f"load {_load()} at the end")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
