"""Simulation benchmarks: pog's compiled routes against a hand-written baseline.

Baseline (what a careful user writes): ``sympy.lambdify`` of ``L⁻¹(A x + B u)`` and of its
Jacobian, integrated by ``scipy.integrate.solve_ivp`` (Radau, exact Jacobian, same
tolerances). Cases:

(a) the elastic driveline of the reference notes §2 (ring torque → ring inertia → gearbox
    R_q → K_t ∥ d_t → J_t, b_t → 1/R_d → K_w ∥ d_w → J_w, b_w → R_r → K_v ∥ d_v → M_v with
    the load F_l), stiff, with a vehicle-speed PI loop, 20 s;
(b) the same with K_t, K_w, K_v → ∞ (``pog.reduce.reduce_rigid``: one rigid body with the
    reflected inertias, plus the PI integral), against the baseline run of (a);
(c) a chain of N stiff stages (inertias with dampers to ground, springs between them),
    N = 10, 100, 1000: how the cost grows with size.

pog routes: the compiled Rosenbrock method ``method="rodas"`` (the default with the C
backend), scipy's Radau on pog's generated numpy code, and the compiled fixed-step
trapezoidal rule.

Prints wall time per simulated second (median of >= 5 runs), the ratio to the baseline and
the largest trajectory difference. Run: ``python benchmarks/bench_simulate.py``.
"""

from __future__ import annotations

import os
import pathlib
import platform
import statistics
import sys
import tempfile
import time

import numpy as np
import sympy as sp
from scipy.integrate import solve_ivp

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

import pog  # noqa: E402
from pog.blocks import PI, ClosedLoop, Constant  # noqa: E402
from pog.compile import compile_model  # noqa: E402
from pog.simulation import simulate  # noqa: E402

RUNS = 5
RTOL, ATOL = 1e-6, 1e-8
T_A = 20.0  # s, cases (a) and (b)
T_C = 0.2   # s, case (c)


def driveline():
    g = pog.Graph("driveline")
    for name, value in dict(J_r=0.5, b_r=0.05, R_q=3.0, K_t=2.0e6, d_t=40.0, J_t=0.02,
                            b_t=0.1, R_d=0.2, K_w=5.0e5, d_w=200.0, J_w=40.0, b_w=2.0,
                            R_r=1.0 / 0.75, K_v=4.0e6, d_v=2.0e3, M_v=14400.0).items():
        g.parameter(name, value)
    g.add(pog.EffortSource("ring", input="T_r"), pog.Inertia("Jr", "J_r", state="w_r"),
          pog.Damper("br", "b_r"), pog.Transformer("gear", "R_q"),
          pog.Spring("Kt", "K_t", state="T_t"), pog.Damper("dt", "d_t"),
          pog.Inertia("Jt", "J_t", state="w_t"), pog.Damper("bt", "b_t"),
          pog.Transformer("diff", "R_d"), pog.Spring("Kw", "K_w", state="T_w"),
          pog.Damper("dw", "d_w"), pog.Inertia("Jw", "J_w", state="w_w"),
          pog.Damper("bw", "b_w"), pog.Transformer("wheel", "R_r"),
          pog.Spring("Kv", "K_v", state="F_v"), pog.Damper("dv", "d_v"),
          pog.Mass("Mv", "M_v", state="v"), pog.EffortSource("load", input="F_l"))
    g.connect("ring", "Jr"); g.connect("Jr", "br"); g.connect("Jr", "gear")
    g.connect("gear", "Kt"); g.connect("Kt", "Jt"); g.connect("gear", "dt"); g.connect("dt", "Jt")
    g.connect("Jt", "bt"); g.connect("Jt", "diff")
    g.connect("diff", "Kw"); g.connect("Kw", "Jw"); g.connect("diff", "dw"); g.connect("dw", "Jw")
    g.connect("Jw", "bw"); g.connect("Jw", "wheel")
    g.connect("wheel", "Kv"); g.connect("Kv", "Mv"); g.connect("wheel", "dv"); g.connect("dv", "Mv")
    g.connect("load", "Mv")
    return pog.derive(g)


def driveline_loop():
    loop = ClosedLoop(driveline())
    loop.add(Constant("v_ref", 3.0), PI("pi", "v_ref", "v", K_P=4000.0, K_I=2.0,
                                        u_min=-3000.0, u_max=3000.0))
    loop.drive("T_r", "pi")
    return loop


def chain(N):
    g = pog.Graph(f"chain{N}")
    g.parameter("J", 0.01); g.parameter("K", 1e5); g.parameter("d", 2.0); g.parameter("b", 0.1)
    g.add(pog.EffortSource("T", input="T_in"))
    prev = "T"
    for i in range(N):
        g.add(pog.Inertia(f"J{i}", "J", state=f"w{i}"), pog.Damper(f"b{i}", "b"))
        g.connect(prev, f"J{i}")
        g.connect(f"J{i}", f"b{i}")
        if i < N - 1:
            g.add(pog.Spring(f"K{i}", "K", state=f"F{i}"), pog.Damper(f"d{i}", "d"))
            g.connect(f"J{i}", f"K{i}"); g.connect(f"J{i}", f"d{i}")
            prev = f"K{i}"
    return pog.derive(g)


def baseline(spec, params, inputs):
    """lambdify of L⁻¹ r and of its Jacobian (sympy), as a user would write it."""
    sub = {spec.parameter_symbols[k]: v for k, v in params.items()}
    L = sp.Matrix(spec.L).xreplace(sub)
    r = sp.Matrix(spec.rhs).xreplace(sub).xreplace(dict(zip(spec.inputs, inputs)))
    f = L.inv() * r if spec.n <= 60 else sp.diag(*[1 / L[i, i] for i in range(spec.n)]) * r
    x = sp.Matrix(spec.states)
    J = f.jacobian(x)
    t = pog.TIME
    fl = sp.lambdify((t, list(spec.states)), list(f), "numpy")
    Jl = sp.lambdify((t, list(spec.states)), J, "numpy")
    return (lambda tt, xx: np.asarray(fl(tt, xx), dtype=float)), \
        (lambda tt, xx: np.asarray(Jl(tt, xx), dtype=float))


def median_time(fn, runs=RUNS):
    times, out = [], None
    for _ in range(runs):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


HEADER = (f"    {'route':46s} {'s/sim-s':>10s} {'× real time':>12s} {'speed-up':>9s} "
          f"{'max |Δv| (m/s)':>15s}")


def case_a(cache):
    print("\n(a) elastic driveline with a speed PI loop, 20 s")
    loop = driveline_loop()
    t = time.perf_counter()
    cm_c = compile_model(loop, backend="c", cache_dir=cache)
    t_compile = time.perf_counter() - t
    cm_np = compile_model(loop, backend="numpy", cache_dir=cache)
    print(f"    compile (C, cold cache, includes the numpy code): {t_compile:.2f} s; "
          f"{cm_c.n} states; band of the Rosenbrock matrix (kl, ku) = "
          f"({cm_c.band_structure()['kl']}, {cm_c.band_structure()['ku']})")
    spec = cm_np.spec
    params = dict(zip(cm_np.parameter_names, cm_np.parameter_vector()))
    fb, Jb = baseline(spec, params, [500.0])
    x0 = np.zeros(cm_c.n)
    grid = np.linspace(0, T_A, 2001)

    def run_base():
        return solve_ivp(fb, (0, T_A), x0, method="Radau", jac=Jb, rtol=RTOL, atol=ATOL,
                         t_eval=grid)
    tb, sb = median_time(run_base)
    ref = solve_ivp(fb, (0, T_A), x0, method="Radau", jac=Jb, rtol=1e-10, atol=1e-12,
                    t_eval=grid)
    iv = cm_c.state_names.index("v")
    print(HEADER)

    def row(name, tw, v):
        print(f"    {name:46s} {tw / T_A:10.2e} {T_A / tw:12.0f} {tb / tw:9.1f} "
              f"{np.max(np.abs(v - ref.y[iv])):15.2e}")
    row("baseline lambdify + Radau", tb, sb.y[iv])
    tn, rn = median_time(lambda: simulate(cm_np, (0, T_A), inputs={"F_l": 500.0},
                                          method="Radau", rtol=RTOL, atol=ATOL, t_eval=grid,
                                          energy=False))
    row("pog numpy + Radau (exact J)", tn, rn["v"])
    t_rodas = {}
    for rt, at in ((RTOL, ATOL), (RTOL / 10, ATOL / 10)):
        tr, rr = t_rodas[rt] = median_time(lambda: simulate(cm_c, (0, T_A), inputs={"F_l": 500.0},
                                              method="rodas", rtol=rt, atol=at, t_eval=grid,
                                              energy=False))
        row(f"pog C rodas rtol={rt:g} ({rr.stats['nsteps']} steps)", tr, rr["v"])
    for dt in (2e-3, 1e-3):
        tc, rc = median_time(lambda: simulate(cm_c, (0, T_A), inputs={"F_l": 500.0},
                                              method="fixed-trapezoidal", dt=dt, dt_out=0.01,
                                              energy=False))
        row(f"pog C fixed-trapezoidal dt={dt:g}", tc, rc["v"])
    # a new process would pay the compile once; a parameter change pays only the run
    first = t_compile + t_rodas[RTOL][0]
    p2 = cm_c.parameter_vector({"pi.K_P": 3000.0})
    tp, _ = median_time(lambda: simulate(cm_c, (0, T_A), inputs={"F_l": 500.0}, p=p2,
                                         rtol=RTOL, atol=ATOL, t_eval=grid, energy=False))
    print(f"    parameter change + re-run (rodas, same compiled model): {tp * 1e3:.2f} ms = "
          f"{100 * tp / first:.2f} % of the first run (cold compile + run: {first:.2f} s)")
    re = simulate(cm_c, (0, T_A), inputs={"F_l": 500.0}, rtol=RTOL, atol=ATOL)
    print(f"    energy balance closure (rodas, rtol={RTOL:g}): relative "
          f"{re.energy_balance.relative_error:.2e}")
    return tb, ref.y[iv], grid


def case_b(cache, tb_a, ref_v, grid):
    print("\n(b) the same driveline with K_t, K_w, K_v → ∞ (pog.reduce.reduce_rigid), 20 s")
    from pog.reduce import reduce_rigid
    t = time.perf_counter()
    red = reduce_rigid(driveline(), ["Kt", "Kw", "Kv"])
    loop = ClosedLoop(red)
    loop.add(Constant("v_ref", 3.0), PI("pi", "v_ref", "v", K_P=4000.0, K_I=2.0,
                                        u_min=-3000.0, u_max=3000.0))
    loop.drive("T_r", "pi")
    cm = compile_model(loop, backend="c", cache_dir=cache)
    print(f"    reduce + compile (cold): {time.perf_counter() - t:.2f} s; states "
          f"{', '.join(cm.state_names)}")
    tr, rr = median_time(lambda: simulate(cm, (0, T_A), inputs={"F_l": 500.0}, rtol=RTOL,
                                          atol=ATOL, t_eval=grid, energy=False), 2 * RUNS)
    print(f"    {'route':46s} {'s/sim-s':>10s} {'× real time':>12s} {'vs base (a)':>11s} "
          f"{'max |Δv| vs elastic':>20s}")
    print(f"    {'pog C rodas (auto), rigid':46s} {tr / T_A:10.2e} {T_A / tr:12.0f} "
          f"{tb_a / tr:11.1f} {np.max(np.abs(rr['v'] - ref_v)):20.2e}")
    print(f"    ({rr.stats['nsteps']} steps; the elastic reference differs by the 1/K "
          "terms and the torsional transients)")


def case_c(cache):
    print(f"\n(c) chain of N stiff stages, {T_C} s (cost per simulated second; errors: "
          "max |Δx| / max |x| against a rtol = 1e-10 run)")
    print(f"    {'N':>5s} {'states':>6s} {'compile':>8s} {'band':>6s} "
          f"{'baseline':>17s} {'pog Radau':>10s} {'pog rodas rtol=1e-6':>20s} "
          f"{'pog rodas rtol=1e-7':>20s} {'speed-up':>8s}")
    print(f"    {'':>5s} {'':>6s} {'C, cold':>8s} {'kl,ku':>6s} {'s/sim-s   error':>17s} "
          f"{'s/sim-s':>10s} {'s/sim-s   error':>20s} {'s/sim-s   error':>20s} "
          f"{'(1e-7)':>8s}")
    costs = {}
    for N in (10, 100, 1000):
        m = chain(N)
        t = time.perf_counter()
        cm = compile_model(m, backend="c", cache_dir=cache)
        tcomp = time.perf_counter() - t
        cmn = compile_model(m, backend="numpy", cache_dir=cache)
        x0 = np.zeros(cm.n)
        grid = np.linspace(0, T_C, 21)
        band = cm.band_structure()
        ref = simulate(cm, (0, T_C), x0, inputs={"T_in": 1.0}, method="rodas", rtol=1e-10,
                       atol=1e-12, t_eval=grid, energy=False)
        scale = np.max(np.abs(ref.x))

        def rodas(rt, at):
            return median_time(lambda: simulate(cm, (0, T_C), x0, inputs={"T_in": 1.0},
                                                method="rodas", rtol=rt, atol=at,
                                                t_eval=grid, energy=False))
        tr6, rr6 = rodas(RTOL, ATOL)
        tr7, rr7 = rodas(RTOL / 10, ATOL / 10)
        tp, rp = median_time(lambda: simulate(cmn, (0, T_C), x0, inputs={"T_in": 1.0},
                                              method="Radau", rtol=RTOL, atol=ATOL,
                                              t_eval=grid, energy=False))
        costs[N] = tr6 / T_C
        if N <= 100:
            params = dict(zip(cm.parameter_names, cm.parameter_vector()))
            fb, Jb = baseline(cm.spec, params, [1.0])
            tb, sb = median_time(lambda: solve_ivp(fb, (0, T_C), x0, method="Radau",
                                                   jac=Jb, rtol=RTOL, atol=ATOL,
                                                   t_eval=grid))
            base = f"{tb / T_C:9.2e} {np.max(np.abs(sb.y - ref.x)) / scale:7.1e}"
            sp_up = f"{tb / tr7:8.0f}"
        else:
            base, sp_up = f"{'(skipped: dense)':>17s}", f"{'-':>8s}"
        e6 = np.max(np.abs(rr6.x - ref.x)) / scale
        e7 = np.max(np.abs(rr7.x - ref.x)) / scale
        print(f"    {N:5d} {cm.n:6d} {tcomp:8.2f} {band['kl']:>2d},{band['ku']:<3d} {base} "
              f"{tp / T_C:10.2e} {tr6 / T_C:12.2e} {e6:7.1e} {tr7 / T_C:12.2e} {e7:7.1e} "
              f"{sp_up}")
    print(f"    cost growth of rodas (rtol=1e-6) per simulated second: N 10→100: "
          f"{costs[100] / costs[10]:.1f}×, N 100→1000: {costs[1000] / costs[100]:.1f}× "
          "(states ×10 each)")


def main():
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, {platform.processor() or ''}"
          f" Python {platform.python_version()}, numpy {np.__version__}")
    with tempfile.TemporaryDirectory() as cache:
        t = time.perf_counter()
        tb, ref, grid = case_a(cache)
        case_b(cache, tb, ref, grid)
        case_c(cache)
        print(f"\ntotal benchmark time: {time.perf_counter() - t:.0f} s")


if __name__ == "__main__":
    main()
