"""Simulation benchmarks: pog's compiled routes against a hand-written baseline.

Baseline (what a careful user writes): ``sympy.lambdify`` of ``L⁻¹(A x + B u)`` and of its
Jacobian, integrated by ``scipy.integrate.solve_ivp`` (Radau, exact Jacobian, same
tolerances). Cases:

(a) the elastic driveline of the reference notes §2 (ring torque → ring inertia → gearbox
    R_q → K_t ∥ d_t → J_t, b_t → 1/R_d → K_w ∥ d_w → J_w, b_w → R_r → K_v ∥ d_v → M_v with
    the load F_l), stiff, with a vehicle-speed PI loop, 20 s;
(c) a chain of N stiff stages (inertia, spring, dampers), N = 10, 100, 1000.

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
from pog.simulate import simulate  # noqa: E402

RUNS = 5
RTOL, ATOL = 1e-6, 1e-8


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
            g.connect(f"d{i}", f"J{i + 1}") if False else None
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


def case_a(cache):
    print("\n(a) elastic driveline with a speed PI loop, 20 s")
    loop = driveline_loop()
    t = time.perf_counter()
    cm_np = compile_model(loop, backend="numpy", cache_dir=cache)
    cm_c = compile_model(loop, backend="c", cache_dir=cache)
    print(f"    compile (both backends, cold cache): {time.perf_counter() - t:.2f} s; "
          f"{cm_c.n} states")
    spec = cm_np.spec
    params = dict(zip(cm_np.parameter_names, cm_np.parameter_vector()))
    fb, Jb = baseline(spec, params, [500.0])
    x0 = np.zeros(cm_c.n)
    T_END = 20.0
    grid = np.linspace(0, T_END, 2001)

    def run_base():
        return solve_ivp(fb, (0, T_END), x0, method="Radau", jac=Jb, rtol=RTOL, atol=ATOL,
                         t_eval=grid)
    tb, sb = median_time(run_base)
    ref = solve_ivp(fb, (0, T_END), x0, method="Radau", jac=Jb, rtol=1e-10, atol=1e-12,
                    t_eval=grid)
    iv = cm_c.state_names.index("v")
    print(f"    {'route':44s} {'s/sim-s':>10s} {'× real time':>12s} {'speed-up':>9s} "
          f"{'max |Δv| (m/s)':>15s}")

    def row(name, tw, v):
        print(f"    {name:44s} {tw / T_END:10.2e} {T_END / tw:12.0f} {tb / tw:9.1f} "
              f"{np.max(np.abs(v - ref.y[iv])):15.2e}")
    row("baseline lambdify + Radau", tb, sb.y[iv])
    tn, rn = median_time(lambda: simulate(cm_np, (0, T_END), inputs={"F_l": 500.0},
                                          rtol=RTOL, atol=ATOL, t_eval=grid, energy=False))
    row("pog numpy + Radau (exact sparse-aware J)", tn, rn["v"])
    for dt in (2e-3, 1e-3, 5e-4):
        tc, rc = median_time(lambda: simulate(cm_c, (0, T_END), inputs={"F_l": 500.0},
                                              method="fixed-trapezoidal", dt=dt, dt_out=0.01,
                                              energy=False))
        row(f"pog C fixed-trapezoidal dt={dt:g}", tc, rc["v"])
    p2 = cm_c.parameter_vector({"pi.K_P": 3000.0})
    tp, _ = median_time(lambda: simulate(cm_c, (0, T_END), inputs={"F_l": 500.0}, p=p2,
                                         method="fixed-trapezoidal", dt=1e-3, dt_out=0.01,
                                         energy=False))
    print(f"    parameter change + re-run (C, dt=1e-3): {tp:.4f} s (no symbolic work, "
          "same compiled model)")
    re = simulate(cm_c, (0, T_END), inputs={"F_l": 500.0}, method="fixed-trapezoidal",
                  dt=1e-3)
    print(f"    energy balance closure (C trapezoid, dt=1e-3): relative "
          f"{re.energy_balance.relative_error:.2e}")


def case_c(cache):
    print("\n(c) chain of N stiff stages, 0.2 s (cost per simulated second)")
    print(f"    {'N':>5s} {'states':>6s} {'compile s':>9s} {'baseline s/sim-s':>16s} "
          f"{'pog Radau s/sim-s':>18s} {'speed-up':>8s} {'max |Δ|':>9s}")
    T_END = 0.2
    for N in (10, 100, 1000):
        m = chain(N)
        t = time.perf_counter()
        cm = compile_model(m, backend="numpy", cache_dir=cache)
        tcomp = time.perf_counter() - t
        runs = RUNS
        x0 = np.zeros(cm.n)
        grid = np.linspace(0, T_END, 21)
        tp, rp = median_time(lambda: simulate(cm, (0, T_END), x0, inputs={"T_in": 1.0},
                                              rtol=RTOL, atol=ATOL, t_eval=grid,
                                              energy=False), runs)
        if N <= 100:
            params = dict(zip(cm.parameter_names, cm.parameter_vector()))
            fb, Jb = baseline(cm.spec, params, [1.0])
            tb, sb = median_time(lambda: solve_ivp(fb, (0, T_END), x0, method="Radau",
                                                   jac=Jb, rtol=RTOL, atol=ATOL,
                                                   t_eval=grid), runs)
            diff = np.max(np.abs(sb.y - rp.x))
            print(f"    {N:5d} {cm.n:6d} {tcomp:9.2f} {tb / T_END:16.3e} {tp / T_END:18.3e} "
                  f"{tb / tp:8.1f} {diff:9.1e}")
        else:
            print(f"    {N:5d} {cm.n:6d} {tcomp:9.2f} {'(skipped: dense)':>16s} "
                  f"{tp / T_END:18.3e} {'-':>8s} {'-':>9s}")


def main():
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, {platform.processor() or ''}"
          f" Python {platform.python_version()}, numpy {np.__version__}")
    with tempfile.TemporaryDirectory() as cache:
        t = time.perf_counter()
        case_a(cache)
        case_c(cache)
        print(f"\ntotal benchmark time: {time.perf_counter() - t:.0f} s")


if __name__ == "__main__":
    main()
