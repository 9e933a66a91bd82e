"""The whole process against CasADi's CVODES: the 11-state stiff hybrid driveline.

The model (the same in both, written once for each tool):

* a **reduced planetary** gear set: carrier (ICE) and sun (EM2) speeds ``w_c``, ``w_s`` with
  rigid meshes, the ring's inertia reflected on both, ``M = diag(J_c, J_s) + J_r k kᵀ`` with
  ``k = (k_1, −k_2)``, the ring (through the gearbox ``R_q``) turning at
  ``w_g = (k_1 w_c − k_2 w_s)/R_q``, bearing dampers ``b_c``, ``b_s``;
* an **elastic chain** to the vehicle: gearbox spring ``K_t ∥ d_t``, shaft ``J_t, b_t``, the
  differential ``R_d``, axle spring ``K_w ∥ d_w``, wheels ``J_w, b_w``, the wheel radius
  ``R_r``, tyre spring ``K_v ∥ d_v``, vehicle ``M_v`` with a constant road load ``F_l``
  (eigenvalues up to about 1e4 rad/s: stiff);
* **two PI loops** (back-calculation anti-windup, the form of :class:`pog.blocks.PI`): the
  ICE's torque ``T_c`` holds ``w_c`` at 150 rad/s, the vehicle-speed loop asks a sun torque
  ``T_s`` through a first-order actuator lag (``τ Ṫ_s = −u − T_s``) to reach 3 m/s;

11 states, 20 s. ``M ẇ = T − B w − k T_g/R_q`` with ``T_g = T_t + d_t (w_g − w_t)``,
``Ṫ_t = K_t (w_g − w_t)``, ``J_t ẇ_t = T_g − b_t w_t − R_d T_a``, ``T_a = T_w + d_w (R_d w_t −
w_w)``, ``Ṫ_w = K_w (R_d w_t − w_w)``, ``J_w ẇ_w = T_a − b_w w_w − R_r F``, ``F = F_v + d_v (R_r
w_w − v)``, ``Ḟ_v = K_v (R_r w_w − v)``, ``M_v v̇ = F + F_l`` (SI: rad/s, N m, N, m/s).

Each side is **a whole fresh process**: its imports, building the model, compiling it (pog:
its compile cache, warmed by a first run; CasADi: building the CVODES integrator, which has
no cache) and one run with the same tolerances (``rtol = 1e-6``, ``atol = 1e-8``) on the same
output grid (10 ms). pog's script gives the closed loop its plant as a
:class:`pog.compile.ModelSource` (the graph, derived only on a cache miss), as a user's
script that runs the same model again would; ``--derive``: also the same script with
``pog.derive(g)``, derived on every run. Wall and CPU time (user + system of the child),
medians of ``--runs``, the two tools interleaved so that the machine's load moves both
alike; each process also reports its own phases (``time.process_time``). Accuracy: both
trajectories against a pog Rodas run at ``rtol = 1e-11`` (and CasADi's at ``1e-11`` as a
check of the reference).

Needs ``casadi`` (``pip install 'pog[bench]'``); without it the benchmark says so and stops.
With ``--baseline DIR`` (a checkout of an earlier pog) that tree's pog process is measured
too, interleaved. Run:
``python benchmarks/bench_casadi.py [--runs 7] [--baseline DIR] [--derive]``.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import pathlib
import resource
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent

#: the model's parameters (SI) and the run's settings, shared by both scripts
PARAMS = dict(J_c=2.0, J_s=0.3, J_r=0.5, b_c=0.05, b_s=0.02, k_1=4 / 3, k_2=1 / 3, R_q=3.0,
              K_t=2.0e6, d_t=40.0, J_t=0.02, b_t=0.1, R_d=0.2, K_w=5.0e5, d_w=200.0,
              J_w=40.0, b_w=2.0, R_r=1 / 0.75, K_v=4.0e6, d_v=2.0e3, M_v=14400.0)
LOOPS = dict(w_ref=150.0, KP_c=50.0, KI_c=0.5, Tc_max=3000.0, v_ref=3.0, KP_v=200.0,
             KI_v=2.0, u_v=600.0, tau=0.02, F_l=-1500.0)
T_END, DT_OUT = 20.0, 0.01
STATES = ("w_c", "w_s", "T_t", "w_t", "T_w", "w_w", "F_v", "v", "pi_c.I", "pi_v.I", "lag.y")

_COMMON = f"""
import sys, time
T0 = time.process_time()
PARAMS = {PARAMS!r}
LOOPS = {LOOPS!r}
T_END, DT_OUT = {T_END!r}, {DT_OUT!r}
RTOL = float(sys.argv[2]); ATOL = RTOL * 1e-2
"""

POG_SCRIPT = _COMMON + """
import numpy as np
import sympy as sp
import pog
import pog.compile
from pog.blocks import PI, ClosedLoop, Constant, FirstOrderLag
t_import = time.process_time()

g = pog.Graph("hybrid_driveline")
for k, v in PARAMS.items():
    g.parameter(k, v)
Jc, Js, Jr, k1, k2, Rq = sp.symbols("J_c J_s J_r k_1 k_2 R_q")
k = sp.Matrix([k1, -k2])
g.add(pog.EffortSource("T", input=["T_c", "T_s"]),
      pog.Inertia("pg", sp.diag(Jc, Js) + Jr * k * k.T, state=["w_c", "w_s"]),
      pog.Damper("b_pg", sp.diag(*sp.symbols("b_c b_s"))),
      pog.Transformer("ring", sp.Matrix([[k1 / Rq, -k2 / Rq]])),
      pog.Spring("Kt", "K_t", state="T_t"), pog.Damper("dt", "d_t"),
      pog.Inertia("Jt", "J_t", state="w_t"), pog.Damper("bt", "b_t"),
      pog.Transformer("diff", "R_d"), pog.Spring("Kw", "K_w", state="T_w"),
      pog.Damper("dw", "d_w"), pog.Inertia("Jw", "J_w", state="w_w"),
      pog.Damper("bw", "b_w"), pog.Transformer("wheel", "R_r"),
      pog.Spring("Kv", "K_v", state="F_v"), pog.Damper("dv", "d_v"),
      pog.Mass("Mv", "M_v", state="v"), pog.EffortSource("load", input="F_l"))
for a, b in (("T", "pg"), ("pg", "b_pg"), ("pg", "ring"), ("ring", "Kt"), ("Kt", "Jt"),
             ("ring", "dt"), ("dt", "Jt"), ("Jt", "bt"), ("Jt", "diff"), ("diff", "Kw"),
             ("Kw", "Jw"), ("diff", "dw"), ("dw", "Jw"), ("Jw", "bw"), ("Jw", "wheel"),
             ("wheel", "Kv"), ("Kv", "Mv"), ("wheel", "dv"), ("dv", "Mv"), ("load", "Mv")):
    g.connect(a, b)
L = LOOPS
# the plant by its source: derived only when the compile cache has no model of it
loop = ClosedLoop(pog.compile.ModelSource(g))
loop.add(Constant("w_ref", L["w_ref"]), Constant("v_ref", L["v_ref"]),
         PI("pi_c", "w_ref", "w_c", K_P=L["KP_c"], K_I=L["KI_c"], u_min=0.0,
            u_max=L["Tc_max"]),
         PI("pi_v", "v_ref", "v", K_P=L["KP_v"], K_I=L["KI_v"], u_min=-L["u_v"],
            u_max=L["u_v"]),
         FirstOrderLag("lag", "pi_v", tau=L["tau"], k=-1.0))
loop.drive("T_c", "pi_c").drive("T_s", "lag")
t_build = time.process_time()
cm = pog.compile_model(loop)
t_compile = time.process_time()
x0 = {"w_c": L["w_ref"], "w_s": L["w_ref"] * PARAMS["k_1"] / PARAMS["k_2"]}
res = pog.simulate(cm, (0.0, T_END), x0=x0, inputs={"F_l": L["F_l"]}, rtol=RTOL, atol=ATOL,
                   dt_out=DT_OUT, energy=False)
X = np.column_stack([res[s] for s in %(states)r])
t_run = time.process_time()
np.savez(sys.argv[1], t=res.t, X=X)
print(f"phases import {t_import - T0:.3f} build {t_build - t_import:.3f} "
      f"compile {t_compile - t_build:.3f} run {t_run - t_compile:.4f}")
""" % {"states": STATES}
#: the same script deriving the plant on every run, as before ``ModelSource`` (``--derive``)
POG_DERIVE_SCRIPT = POG_SCRIPT.replace("ClosedLoop(pog.compile.ModelSource(g))",
                                       "ClosedLoop(pog.derive(g))")

CASADI_SCRIPT = _COMMON + """
import numpy as np
import casadi as ca
t_import = time.process_time()

P, L = PARAMS, LOOPS
x = ca.SX.sym("x", 11)
w_c, w_s, T_t, w_t, T_w, w_w, F_v, v, I_c, I_v, T_s = ca.vertsplit(x)
# the two PI loops (back-calculation anti-windup, tracking time = K_I) and the lag
e_c = L["w_ref"] - w_c
v_c = L["KP_c"] * e_c + I_c
T_c = ca.fmin(ca.fmax(v_c, 0.0), L["Tc_max"])
e_v = L["v_ref"] - v
v_v = L["KP_v"] * e_v + I_v
u_v = ca.fmin(ca.fmax(v_v, -L["u_v"]), L["u_v"])
# the planetary (rigid meshes) and the elastic chain
k1, k2 = P["k_1"], P["k_2"]
w_g = (k1 * w_c - k2 * w_s) / P["R_q"]
T_g = T_t + P["d_t"] * (w_g - w_t)
T_a = T_w + P["d_w"] * (P["R_d"] * w_t - w_w)
F = F_v + P["d_v"] * (P["R_r"] * w_w - v)
M = ca.DM([[P["J_c"] + P["J_r"] * k1 ** 2, -P["J_r"] * k1 * k2],
           [-P["J_r"] * k1 * k2, P["J_s"] + P["J_r"] * k2 ** 2]])
rhs_pg = ca.vertcat(T_c - P["b_c"] * w_c - k1 / P["R_q"] * T_g,
                    T_s - P["b_s"] * w_s + k2 / P["R_q"] * T_g)
dw = ca.solve(M, rhs_pg)
xdot = ca.vertcat(dw, P["K_t"] * (w_g - w_t),
                  (T_g - P["b_t"] * w_t - P["R_d"] * T_a) / P["J_t"],
                  P["K_w"] * (P["R_d"] * w_t - w_w),
                  (T_a - P["b_w"] * w_w - P["R_r"] * F) / P["J_w"],
                  P["K_v"] * (P["R_r"] * w_w - v),
                  (F + L["F_l"]) / P["M_v"],
                  L["KP_c"] / L["KI_c"] * e_c + (T_c - v_c) / L["KI_c"],
                  L["KP_v"] / L["KI_v"] * e_v + (u_v - v_v) / L["KI_v"],
                  (-u_v - T_s) / L["tau"])
t_build = time.process_time()
grid = np.linspace(0.0, T_END, int(round(T_END / DT_OUT)) + 1)
F_int = ca.integrator("F", "cvodes", {"x": x, "ode": xdot}, 0.0, grid,
                      {"reltol": RTOL, "abstol": ATOL, "max_num_steps": 1000000})
t_compile = time.process_time()
x0 = np.zeros(11)
x0[0], x0[1] = L["w_ref"], L["w_ref"] * k1 / k2
X = np.asarray(F_int(x0=x0)["xf"]).T
X = np.vstack([x0, X[1:]]) if np.allclose(X[0], x0) else np.vstack([x0, X])
t_run = time.process_time()
np.savez(sys.argv[1], t=grid, X=X)
print(f"phases import {t_import - T0:.3f} build {t_build - t_import:.3f} "
      f"compile {t_compile - t_build:.3f} run {t_run - t_compile:.4f}")
"""


def _env(tree: pathlib.Path = ROOT) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = f"{tree}{os.pathsep}{env.get('PYTHONPATH', '')}"
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


def one_process(script: str, out: str, rtol: float = 1e-6,
                tree: pathlib.Path = ROOT) -> tuple[float, float, str]:
    """Wall and CPU seconds of ``script`` as a fresh ``python -c`` process, and its phase
    line (imports, build, compile, run: its own CPU seconds)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", script, out, repr(rtol)], env=_env(tree),
                          check=True, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, done.stdout.strip().splitlines()[-1]


def _phases(lines: list[str]) -> str:
    """The median of each phase over the runs' phase lines."""
    fields: dict[str, list[float]] = {}
    for line in lines:
        words = line.split()[1:]
        for name, value in zip(words[::2], words[1::2]):
            fields.setdefault(name, []).append(float(value))
    return ", ".join(f"{k} {statistics.median(v):.3f}" for k, v in fields.items())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--baseline", type=pathlib.Path, default=None,
                    help="a checkout of an earlier pog: its side measured too, interleaved")
    ap.add_argument("--derive", action="store_true",
                    help="also this pog with the plant derived on every run (pog.derive) "
                         "instead of found by its source")
    args = ap.parse_args()
    if importlib.util.find_spec("casadi") is None:
        print("bench_casadi: casadi is not installed (pip install 'pog[bench]', or "
              "pip install casadi); nothing measured")
        return
    import numpy as np

    tmp = tempfile.mkdtemp(prefix="bench-casadi-")
    scripts = {"pog": (POG_SCRIPT, ROOT), "casadi": (CASADI_SCRIPT, ROOT)}
    if args.baseline is not None:
        scripts["pog base"] = (POG_SCRIPT, args.baseline.resolve())
    if args.derive:
        scripts["pog derive"] = (POG_DERIVE_SCRIPT, ROOT)
    files = {k: os.path.join(tmp, f"{k.replace(' ', '_')}.npz") for k in scripts}
    for name, (script, tree) in scripts.items():  # warm pog's cache and the file system
        one_process(script, files[name], tree=tree)
    res: dict[str, list] = {k: [] for k in scripts}
    for _ in range(args.runs):
        for name, (script, tree) in scripts.items():
            res[name].append(one_process(script, files[name], tree=tree))
    print(f"whole process, 11-state driveline, 20 s (medians of {args.runs}; "
          "the phases are each process's own CPU s):")
    med = {}
    for name, rows in res.items():
        wall = statistics.median(r[0] for r in rows)
        cpu = statistics.median(r[1] for r in rows)
        med[name] = (wall, cpu)
        print(f"  {name:8s} {wall:7.3f} s wall  {cpu:7.3f} s CPU   ({_phases([r[2] for r in rows])})")
    for name in med:
        if name != "casadi":
            print(f"  ratio {name} / CasADi: wall {med[name][0] / med['casadi'][0]:.2f}, "
                  f"CPU {med[name][1] / med['casadi'][1]:.2f}")

    ref_file = os.path.join(tmp, "ref.npz")
    one_process(POG_SCRIPT, ref_file, rtol=1e-11)
    cas_ref_file = os.path.join(tmp, "cas_ref.npz")
    one_process(CASADI_SCRIPT, cas_ref_file, rtol=1e-11)
    ref = np.load(ref_file)
    X_ref = ref["X"]
    scale = np.maximum(np.max(np.abs(X_ref), axis=0), 1e-12)
    print("accuracy against pog rodas at rtol = 1e-11 (max |Δ| over the 10 ms grid; "
          "v in m/s, w_c in rad/s, max over states of |Δx|/max|x|):")
    for name, f in (*files.items(), ("casadi rtol 1e-11", cas_ref_file)):
        d = np.load(f)
        if d["X"].shape != X_ref.shape or not np.allclose(d["t"], ref["t"]):
            print(f"  {name}: a different output grid ({d['X'].shape}); not compared")
            continue
        err = np.abs(d["X"] - X_ref)
        print(f"  {name:18s} v {err[:, STATES.index('v')].max():.2e}  "
              f"w_c {err[:, 0].max():.2e}  relative {np.max(err / scale):.2e}")
    final = {s: float(X_ref[-1, i]) for i, s in enumerate(STATES) if s in ("v", "w_c", "w_s")}
    print(f"  (reference at 20 s: {', '.join(f'{k} = {v:.4f}' for k, v in final.items())})")


if __name__ == "__main__":
    main()
