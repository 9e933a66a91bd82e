"""Optimal energy management of the HEWL on the quasi-static model: dynamic programming and
a quasi-static ECMS.

**Dynamic programming** (deterministic, as the DPM function of Sundström and Guzzella,
2009). The state is the supercapacitor's stored energy ``E`` (J) on a uniform grid; the
control at step ``k`` is an engine operating point ``u = (w_c, T_c)`` of a grid of speeds
and torques (optionally also the engine off, ``(0, 0)``). The quasi-static model
(:class:`hewl.quasistatic.QuasiStaticModel`) gives the fuel rate ``ṁ_f(k, u)`` (g/s) and
``Ė(k, u, E)`` (W); with steps of ``Δt``,

    E_{k+1} = E_k + Ė Δt,
    J_N(E) = λ_N max(|E − E_f| − ε, 0),
    J_k(E) = min_u [ ṁ_f(k, u) Δt + J_{k+1}(E + Ė Δt) ]          (g)

backward in time, ``J_{k+1}`` interpolated linearly between grid points, an infeasible
control (a limit, a next state outside the grid) costing ``INFEASIBLE``. The final-state
constraint ``E_N = E_f`` (``E_f = E_0``: charge-sustaining; or a given level) is an exact
penalty: with ``λ_N`` above every value the co-state takes (:data:`PENALTY`, a hundred
times the fuel of a joule at 10 % engine efficiency), the minimum of ``J`` meets the
constraint whenever it can be met (an ℓ1 penalty is exact beyond the multiplier), and ``E_f``
is a grid point, so that the interpolated ``J_N`` is exact there; the dead band ``ε`` (half
a grid step, or of the controls' resolution) keeps coarse controls from paying to land
exactly, and the miss within it is booked at the co-state. The optimal trajectory is
found forward from ``E_0`` by the same minimisation at the state reached (not at the grid),
which gives the fuel ``Σ ṁ_f Δt`` (the optimum to within the grids' discretisation: a
trajectory the model can drive, so above the exact optimum by the interpolation error,
less than 0.5 % at the default grids) and, from ``∂J_k/∂E`` (finite differences of
the grid's cost-to-go, at the trajectory), the co-state ``λ(t) = −∂J/∂E`` (g/J): the fuel
a joule in the store is worth.

**ECMS** (quasi-static): at each step, the feasible point minimising ``ṁ_f + s P_s``, with
``P_s = −Ė`` the power taken from the store (W) and ``s`` (g/J) constant, by default the
median of the DP co-state.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping

import numpy as np

import pog

from .cycle import Cycle
from .engine import RPM, EngineMaps
from .quasistatic import QuasiStaticModel

__all__ = ["DPResult", "EngineGrid", "engine_grid", "dynamic_programming", "solve_dp",
           "ecms", "tune_ecms", "check_grids", "check_size", "PENALTY", "INFEASIBLE"]

#: the cost of an infeasible state or control (g): far above any cycle's fuel
INFEASIBLE = 1e9
#: weight of the final-state penalty (g/J): 100 × the fuel of a joule at 10 % efficiency
PENALTY = 100.0 / (0.10 * 43.0e3)
#: most values of one array of steps × points (about 80 MB of float64)
MAX_CELLS = 10_000_000
#: a cost-to-go at or above this is infeasible (g): interpolation towards INFEASIBLE
FEASIBLE_BELOW = 1e6


@dataclasses.dataclass(frozen=True)
class EngineGrid:
    """The engine operating points a step may choose: speeds ``w`` (rad/s) and torques ``T``
    (N m), flattened, with ``off`` marking the engine-off point ``(0, 0)``."""

    w: np.ndarray
    T: np.ndarray
    off: np.ndarray


def check_grids(n_E: int, n_w: int, n_T: int) -> None:
    """A :class:`pog.ParameterError` naming the option unless the stored-energy grid has at
    least 3 points and the engine grid at least 2 speeds and 2 torques."""
    if int(n_E) != n_E or n_E < 3:
        raise pog.ParameterError(f"the stored-energy grid needs at least 3 points, not "
                                 f"{n_E!r}", where="--grid", hint="e.g. --grid 201")
    for name, n in (("speeds", n_w), ("torques", n_T)):
        if int(n) != n or n < 2:
            raise pog.ParameterError(f"the engine grid needs at least 2 {name}, not {n!r}",
                                     where="--engine-grid", hint="e.g. --engine-grid 50x20")


def check_size(steps: int, points: int, n_E: int = 1) -> None:
    """A :class:`pog.ParameterError` when the arrays of steps × engine points, or of steps ×
    stored-energy points, would pass :data:`MAX_CELLS` (memory: several arrays of that
    size are held at once)."""
    for what, n, option in (("engine points", points, "--engine-grid"),
                            ("stored-energy points", n_E, "--grid")):
        if steps * n > MAX_CELLS:
            raise pog.ParameterError(
                f"{steps} steps × {n} {what} = {steps * n:.3g} values, more than the "
                f"{MAX_CELLS:.0e} held at once", where=option,
                hint=f"a larger --dt or a smaller {option}")


def engine_grid(engine: EngineMaps, n_w: int = 50, n_T: int = 20, *,
                engine_off: bool = False) -> EngineGrid:
    """``n_w`` speeds from idle to the full-load curve's last speed with torque, times
    ``n_T`` torques from 0 to the largest full-load torque (points above the full-load
    curve are infeasible and left out); ``engine_off`` adds ``(0, 0)``."""
    check_grids(3, n_w, n_T)
    w = np.linspace(engine.idle_rpm * RPM, float(engine.full_load_rpm[-2]) * RPM, int(n_w))
    T = np.linspace(0.0, float(np.max(engine.full_load_Nm)), int(n_T))
    W, TT = (a.ravel() for a in np.meshgrid(w, T, indexing="ij"))
    keep = TT <= engine.full_load_torque(W) + 1e-9
    W, TT = W[keep], TT[keep]
    off = np.zeros(W.shape, dtype=bool)
    if engine_off:
        W, TT, off = np.r_[W, 0.0], np.r_[TT, 0.0], np.r_[off, True]
    return EngineGrid(W, TT, off)


@dataclasses.dataclass
class DPResult:
    """The optimum: per step ``t`` (s, step starts; ``E`` has one more entry, J), the chosen
    engine point ``w_c``, ``T_c``, the machines' ``T_em2``, ``T_em1`` (N m), ``w_em2``,
    ``w_em1`` (rad/s), ``P_s`` (W, from the store), ``fuel_rate`` (g/s), ``costate``
    (g/J, ``−∂J/∂E``); ``fuel_g`` the fuel lower bound; ``grid`` the stored-energy grid (J);
    ``info`` the figures of ``summary.json``."""

    t: np.ndarray
    E: np.ndarray
    columns: dict[str, np.ndarray]
    fuel_g: float
    grid: np.ndarray
    info: dict[str, Any]


def _energy_grid(lo: float, hi: float, target: float, n: int) -> np.ndarray:
    """A uniform grid of at least ``n`` (at most ``n + 1``) points within ``[lo, hi]`` with
    ``target`` a node."""
    if not lo < hi:
        raise pog.ParameterError(f"the stored-energy range is empty ({lo:g} … {hi:g} J)",
                                 where="grid")
    for m in (n - 1, n):  # the target's node costs at most one point against n - 1 steps
        step = (hi - lo) / m
        below = int(np.floor((target - lo) / step + 1e-9))
        above = int(np.floor((hi - target) / step + 1e-9))
        if below + above + 1 >= n:
            break
    return target + step * np.arange(-below, above + 1)


def _interp(grid: np.ndarray, J: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``J`` (on the uniform ``grid``) at ``x``, linear; ``INFEASIBLE`` outside the grid."""
    h = grid[1] - grid[0]
    s = (x - grid[0]) / h
    inside = (s >= -1e-9) & (s <= len(grid) - 1 + 1e-9)
    s = np.clip(s, 0.0, len(grid) - 1)
    i = np.minimum(s.astype(np.intp), len(grid) - 2)
    f = s - i
    out = J[i] * (1.0 - f) + J[i + 1] * f
    return np.where(inside, out, INFEASIBLE)


def _store_bounds(qs: QuasiStaticModel) -> tuple[float, float]:
    """The stored energies allowed (J): the window ``st.V_min`` … ``st.V_max`` where given,
    and always below the bus voltage ``V_dc_ref`` (the DC/DC steps the bus down to the
    store, paper Sec. II) and above 0."""
    w_lo, w_hi = qs.energy_window()
    top = 0.5 * qs.C_s * qs.values["V_dc_ref"] ** 2
    return (max(w_lo or 0.0, 0.0), min(w_hi if w_hi is not None else top, top))


def _reachable(qs: QuasiStaticModel, ok: np.ndarray, P_bus: np.ndarray, E0: float,
               Ef: float, cap: tuple[float, float]) -> tuple[float, float]:
    """The energies the store can take on the way from ``E0`` to ``Ef`` (J): the forward
    reach from ``E0`` intersected with the backward reach of ``Ef``, within ``cap``; the
    electric path taken lossless for this bound, widened by 2 %."""
    dt = qs.demand.dt
    big = np.where(ok, -P_bus, np.nan)
    with np.errstate(all="ignore"):
        up = np.nan_to_num(np.nanmax(big, axis=1), nan=0.0) * dt
        down = np.nan_to_num(np.nanmin(big, axis=1), nan=0.0) * dt
    f_hi = np.minimum(E0 + np.cumsum(np.maximum(up, 0)), cap[1])
    f_lo = np.maximum(E0 + np.cumsum(np.minimum(down, 0)), cap[0])
    b_hi = Ef - np.cumsum(np.minimum(down, 0)[::-1])[::-1]
    b_lo = Ef - np.cumsum(np.maximum(up, 0)[::-1])[::-1]
    lo = max(cap[0], min(E0, Ef, float(np.min(np.maximum(f_lo, b_lo)))))
    hi = min(cap[1], max(E0, Ef, float(np.max(np.minimum(f_hi, b_hi)))))
    pad = 0.02 * (hi - lo)
    return max(cap[0], lo - pad), min(cap[1], hi + pad)


def dynamic_programming(qs: QuasiStaticModel, *, n_E: int = 201, n_w: int = 50,
                        n_T: int = 20, engine_off: bool = False, E0: float | None = None,
                        E_final: float | None = None, final_tolerance: float | None = None,
                        E_range: tuple[float, float] | None = None,
                        controls: EngineGrid | None = None) -> DPResult:
    """The DP of the module docstring on the quasi-static model ``qs``: ``n_E`` stored-energy
    points, ``n_w × n_T`` engine points (:func:`engine_grid`; or the given ``controls``),
    starting at ``E0`` (J; default ``C_s V_s0²/2``) and ending within ``final_tolerance``
    (J; default half a grid step, or half the widest gap between the energy changes of the
    last step's controls) of ``E_final`` (default ``E0``); the fuel is then corrected by
    the co-state for the miss (``info["end_correction_g"]``). ``E_range`` (J) sets the
    grid's range instead of the energies reachable on the way (:func:`_reachable`)."""
    import time

    check_grids(n_E, n_w, n_T)
    wall0 = time.perf_counter()
    v = qs.values
    C = qs.C_s
    E0 = 0.5 * C * v["V_s0"] ** 2 if E0 is None else float(E0)
    Ef = E0 if E_final is None else float(E_final)
    eg = controls or engine_grid(qs.engine, n_w, n_T, engine_off=engine_off)
    check_size(len(qs.demand.t), len(eg.w), int(n_E))
    ev = qs.evaluate_all(eg.w, eg.T)
    ok, P_bus = ev["feasible"], ev["P_bus"]
    fuel = ev["fuel"] * qs.demand.dt
    dt, N = qs.demand.dt, len(qs.demand.t)
    _check_steps(qs, ok, eg)
    cap = _store_bounds(qs)
    for name, E in (("start", E0), ("end", Ef)):
        if not cap[0] <= E <= cap[1]:
            raise pog.ParameterError(
                f"the {name} state V_s = {np.sqrt(2 * E / C):.1f} V is outside the store's "
                f"range {np.sqrt(2 * cap[0] / C):.1f} … {np.sqrt(2 * cap[1] / C):.1f} V (the "
                "window st.V_min … st.V_max where given, below V_dc_ref)",
                where="V_s0" if name == "start" else "E_final")
    lo, hi = E_range if E_range is not None else _reachable(qs, ok, P_bus, E0, Ef, cap)
    grid = _energy_grid(lo, hi, Ef, int(n_E))
    if final_tolerance is None:
        # half a grid step, or half the widest gap between the energy changes the last
        # step's controls can make (coarse controls cannot land closer than that)
        steps = np.unique(-P_bus[N - 1, ok[N - 1]] * dt)
        gap = float(np.max(np.diff(steps))) if len(steps) > 1 else 0.0
        tol = 0.5 * max(grid[1] - grid[0], gap)
    else:
        tol = float(final_tolerance)
    J = np.empty((N + 1, len(grid)))
    J[N] = PENALTY * np.maximum(np.abs(grid - Ef) - tol, 0.0)
    cols = [np.nonzero(ok[k])[0] for k in range(N)]
    for k in range(N - 1, -1, -1):
        c = cols[k]
        dE, _, sc_ok = qs.supercap(grid[:, None], P_bus[k, c][None, :])
        nxt = grid[:, None] + dE * dt
        cost = fuel[k, c][None, :] + _interp(grid, J[k + 1], nxt)
        cost = np.where(sc_ok, cost, INFEASIBLE)
        J[k] = np.minimum(cost.min(axis=1), INFEASIBLE)
    wall_back = time.perf_counter() - wall0
    if _interp(grid, J[0], np.array([E0]))[0] >= FEASIBLE_BELOW:
        raise _infeasible_error(qs, grid, J, ok, P_bus, E0, Ef)
    res = _forward(qs, eg, ev, grid, J, E0, cols)
    # within the tolerance the end state misses the target by a little: that energy is
    # booked at the co-state, so the fuel is the charge-sustaining one
    lam = res.info["costate_g_per_J"]["median"]
    burnt = res.fuel_g
    res.fuel_g = burnt + lam * (Ef - res.E[-1])
    res.info.update({
        "fuel_g": res.fuel_g, "fuel_burnt_g": burnt,
        "end_correction_g": res.fuel_g - burnt, "final_tolerance_J": tol,
        "method": "dp", "E0_J": E0, "E_final_target_J": Ef, "grid_points": len(grid),
        "grid_J": [float(grid[0]), float(grid[-1])],
        "grid_V": [float(np.sqrt(2 * grid[0] / C)), float(np.sqrt(2 * grid[-1] / C))],
        "engine_points": int(len(eg.w)), "engine_grid": [int(n_w), int(n_T)],
        "engine_off": bool(eg.off.any()), "dt_s": dt, "steps": N,
        "final_state": f"exact l1 penalty beyond {tol:.4g} J of the target, weight "
                       f"{PENALTY:.4g} g/J",
        "cost_to_go_g": float(_interp(grid, J[0], np.array([E0]))[0]),
        "wall_backward_s": wall_back, "wall_s": time.perf_counter() - wall0})
    return res


def _forward(qs: QuasiStaticModel, eg: EngineGrid, ev: Mapping[str, np.ndarray],
             grid: np.ndarray, J: np.ndarray, E0: float, cols: list) -> DPResult:
    """The optimal trajectory from ``E0``: at each step the control minimising the step's
    fuel plus the interpolated cost-to-go at the state actually reached."""
    dt, N = qs.demand.dt, len(qs.demand.t)
    E = np.empty(N + 1)
    E[0] = E0
    pick = np.empty(N, dtype=np.intp)
    P_s = np.empty(N)
    dJ = np.gradient(J, grid, axis=1)
    costate = np.empty(N)
    for k in range(N):
        c = cols[k]
        dE, _, sc_ok = qs.supercap(np.full(len(c), E[k]), ev["P_bus"][k, c])
        cost = ev["fuel"][k, c] * dt + _interp(grid, J[k + 1], E[k] + dE * dt)
        cost = np.where(sc_ok, cost, INFEASIBLE)
        j = int(np.argmin(cost))
        pick[k] = c[j]
        E[k + 1] = E[k] + dE[j] * dt
        P_s[k] = -dE[j]
        costate[k] = -float(np.interp(E[k], grid, dJ[k]))
    return _result(qs, eg, ev, E, pick, P_s, {"costate": costate}, grid)


def _result(qs, eg, ev, E, pick, P_s, extra, grid) -> DPResult:
    """A trajectory's columns and summary figures from the chosen control indices."""
    k = np.arange(len(pick))
    cols = {"w_c": eg.w[pick], "T_c": eg.T[pick], "engine_off": eg.off[pick].astype(float)}
    for name in ("T_em2", "T_em1", "w_em2", "w_em1", "P_em2", "P_em1"):
        cols[name] = ev[name][k, pick]
    cols["P_s"] = P_s
    cols["fuel_rate"] = ev["fuel"][k, pick]
    cols.update(extra)
    C = qs.C_s
    fuel = float(np.sum(cols["fuel_rate"]) * qs.demand.dt)
    info = {"fuel_g": fuel, "E_end_J": float(E[-1]),
            "V_s_start_V": float(np.sqrt(2 * E[0] / C)),
            "V_s_end_V": float(np.sqrt(2 * E[-1] / C)),
            "V_s_range_V": [float(np.sqrt(2 * E.min() / C)), float(np.sqrt(2 * E.max() / C))],
            "engine_off_s": float(np.sum(cols["engine_off"]) * qs.demand.dt),
            "limits": qs.limits_report(), "cycle": qs.cycle.name,
            "loss_model": qs.losses}
    if "costate" in extra:
        lam = extra["costate"]
        info["costate_g_per_J"] = {"median": float(np.median(lam)), "min": float(lam.min()),
                                   "max": float(lam.max())}
    return DPResult(t=qs.demand.t, E=E, columns=cols, fuel_g=fuel, grid=grid, info=info)


def _check_steps(qs: QuasiStaticModel, ok: np.ndarray, eg: EngineGrid) -> None:
    """A :class:`pog.ParameterError` naming the first time at which no engine point is
    feasible, and the limits that rule them out."""
    bad = np.nonzero(~ok.any(axis=1))[0]
    if not len(bad):
        return
    k = int(bad[0])
    t = qs.demand.t[k] + qs.demand.dt / 2
    raise pog.ParameterError(
        f"the cycle {qs.cycle.name!r} is infeasible at t = {t:.2f} s: no engine operating "
        f"point of the grid is within every limit ({_binding_limits(qs, k, eg)})",
        where=f"t = {t:.2f} s",
        hint="the limits applied are in the summary (limits.applied); lower the cycle's "
             "demand there or raise a limit with --set")


def _binding_limits(qs: QuasiStaticModel, k: int, eg: EngineGrid) -> str:
    """How many of the engine points each limit rules out at step ``k`` (a phrase)."""
    r = qs.evaluate(k, eg.w, eg.T)
    n = len(eg.w)
    parts = [f"the engine's full load rules out {int(np.sum(~r['engine_ok']))} of {n}"]
    for em in ("em2", "em1"):
        T, w = r[f"T_{em}"], r[f"w_{em}"]
        out = int(np.sum(~qs.within_envelope(em, T, w)))
        lim = ", ".join(f"{name} = {qs.limits[name]:g}" for name in
                        (f"lim.T_{em}", f"lim.P_{em}", f"lim.w_{em}") if name in qs.limits)
        if lim:
            parts.append(f"{em.upper()}'s envelope ({lim}) rules out {out}: it is asked "
                         f"{float(np.min(np.abs(T))):.0f} … {float(np.max(np.abs(T))):.0f} N m "
                         f"at {float(np.min(np.abs(w))):.0f} … {float(np.max(np.abs(w))):.0f} "
                         "rad/s")
    return "; ".join(parts)


def _infeasible_error(qs, grid, J, ok, P_bus, E0, Ef) -> pog.ParameterError:
    """No trajectory from ``E0`` ends at ``Ef`` within the limits: name the latest time from
    which no stored energy of the grid can reach the end, and what rules out its controls
    (the current limit, the window, the end state)."""
    C = qs.C_s
    dt = qs.demand.dt
    dead = np.nonzero((J[:-1] >= FEASIBLE_BELOW).all(axis=1))[0]
    k = int(dead[-1]) if len(dead) else 0
    c = np.nonzero(ok[k])[0]
    dE, _, sc_ok = qs.supercap(grid[:, None], P_bus[k, c][None, :])
    nxt = grid[:, None] + dE * dt
    outside = (nxt < grid[0]) | (nxt > grid[-1])
    n = sc_ok.size
    window = (f"{np.sqrt(2 * grid[0] / C):.1f} … {np.sqrt(2 * grid[-1] / C):.1f} V")
    I_lim = qs.limits.get("lim.I_s")
    current = (f"the current limit lim.I_s = {I_lim:g} A rules out {int(np.sum(~sc_ok))}, "
               if I_lim is not None else "")
    return pog.ParameterError(
        f"the cycle {qs.cycle.name!r} cannot be driven from V_s = {np.sqrt(2 * E0 / C):.1f} V "
        f"to V_s = {np.sqrt(2 * Ef / C):.1f} V within the limits: at t = {qs.demand.t[k]:.2f} s "
        f"no stored energy of the grid can still reach the end (of {n} pairs of state and "
        f"control, {current}the store's range {window} rules out "
        f"{int(np.sum(outside & sc_ok))}, the rest lead to states that cannot reach the "
        "end)", where=f"t = {qs.demand.t[k]:.2f} s",
        hint="another end level, wider limits (--set), or a finer --grid")


def solve_dp(cycle: Cycle | str, values: Mapping[str, float] | None = None, *,
             dt: float = 0.1, **options: Any) -> DPResult:
    """:func:`dynamic_programming` on ``cycle`` (a :class:`hewl.cycle.Cycle` or a shipped
    name or file) with the parameter ``values``; ``options`` are those of
    :func:`dynamic_programming`."""
    from .cycle import load_cycle

    cyc = cycle if isinstance(cycle, Cycle) else load_cycle(cycle)
    return dynamic_programming(QuasiStaticModel(cyc, values, dt=dt), **options)


def ecms(qs: QuasiStaticModel, s: float, *, n_w: int = 50, n_T: int = 20,
         engine_off: bool = False, E0: float | None = None) -> DPResult:
    """The quasi-static ECMS: at each step the feasible engine point minimising
    ``ṁ_f + s P_s`` (g/s; ``s`` in g/J, ``P_s`` the power from the store, W), the store kept
    within its window. Not charge-sustaining by construction: ``info`` has the end state."""
    if not (np.isfinite(s) and s > 0):
        raise pog.ParameterError(f"the equivalence factor must be a positive number (g/J), "
                                 f"not {s!r}", where="--s")
    v = qs.values
    C = qs.C_s
    E0 = 0.5 * C * v["V_s0"] ** 2 if E0 is None else float(E0)
    lo, hi = _store_bounds(qs)
    eg = engine_grid(qs.engine, n_w, n_T, engine_off=engine_off)
    check_size(len(qs.demand.t), len(eg.w))
    ev = qs.evaluate_all(eg.w, eg.T)
    _check_steps(qs, ev["feasible"], eg)
    dt, N = qs.demand.dt, len(qs.demand.t)
    E = np.empty(N + 1)
    E[0] = E0
    pick = np.empty(N, dtype=np.intp)
    P_s = np.empty(N)
    for k in range(N):
        c = np.nonzero(ev["feasible"][k])[0]
        dE, _, sc_ok = qs.supercap(np.full(len(c), E[k]), ev["P_bus"][k, c])
        nxt = E[k] + dE * dt
        good = sc_ok & (nxt >= lo) & (nxt <= hi)
        if not good.any():
            t = qs.demand.t[k]
            full = E[k] > 0.5 * (lo + hi)
            exc = pog.ParameterError(
                f"ECMS with s = {s:.4g} g/J: at t = {t:.2f} s no engine point keeps the "
                f"supercapacitor within {np.sqrt(2 * lo / C):.0f} … "
                f"{np.sqrt(2 * hi / C):.0f} V (it is {'full' if full else 'empty'})",
                where=f"t = {t:.2f} s", hint="another s (--s), or the DP's (the default)")
            exc.store_full = bool(full)
            raise exc
        H = np.where(good, ev["fuel"][k, c] - s * dE, np.inf)
        j = int(np.argmin(H))
        pick[k] = c[j]
        E[k + 1] = nxt[j]
        P_s[k] = -dE[j]
    res = _result(qs, eg, ev, E, pick, P_s, {}, np.array([lo, hi]))
    res.info.update({"method": "ecms", "s_g_per_J": float(s), "E0_J": E0, "dt_s": dt,
                     "engine_grid": [int(n_w), int(n_T)], "engine_off": bool(engine_off)})
    return res


def tune_ecms(qs: QuasiStaticModel, s0: float, *, rel_span: float = 0.1,
              iterations: int = 16, **options: Any) -> DPResult:
    """The ECMS whose constant ``s`` makes the cycle charge-sustaining: bisection on ``s``
    in ``[s0 (1 − rel_span), s0 (1 + rel_span)]`` (the end energy grows with ``s``) for the
    end state nearest the start; ``s0`` is the DP co-state. ``info["s_dp_g_per_J"]`` keeps
    ``s0``."""
    lo, hi = s0 * (1 - rel_span), s0 * (1 + rel_span)
    best = None
    for _ in range(int(iterations)):
        mid = 0.5 * (lo + hi)
        try:
            r = ecms(qs, mid, **options)
        except pog.ParameterError as exc:  # the store ran full (s too high) or empty
            if not hasattr(exc, "store_full"):
                raise
            if exc.store_full:
                hi = mid
            else:
                lo = mid
            continue
        gap = r.info["E_end_J"] - r.info["E0_J"]
        if best is None or abs(gap) < abs(best.info["E_end_J"] - best.info["E0_J"]):
            best = r
        if gap > 0:
            hi = mid
        else:
            lo = mid
    if best is None:
        raise pog.ParameterError(f"no equivalence factor within {lo:.4g} … {hi:.4g} g/J "
                                 "keeps the store within its window over the cycle",
                                 where="--s", hint="give s with --s")
    best.info["s_dp_g_per_J"] = float(s0)
    return best
