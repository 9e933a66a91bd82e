"""Congruence reductions (pog.reduce): hand derivations, limits K → ∞ and J → 0, invariants."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sl
import sympy as sp
from scipy.integrate import solve_ivp

import pog
from pog.reduce import (ReducedModel, congruence, local_modes, reduce_massless, reduce_rigid,
                        switch_reset)

from canned import planetary_R, planetary_elastic

t = pog.TIME
BODIES = ("c", "p", "s", "r", "a", "m")


def S(*names):
    return sp.symbols(" ".join(names))


def zero(M) -> bool:
    return sp.simplify(sp.Matrix(M)) == sp.zeros(*sp.Matrix(M).shape)


def num(M, vals) -> np.ndarray:
    return np.array(sp.Matrix(M).xreplace(vals).evalf(), dtype=float)


# ----------------------------------------------------------------------------------------
# The paper's planetary gear set, eqs. (3)-(5), against the hand results of the notes
# ----------------------------------------------------------------------------------------

rc, rp, rs, rr1, rr2, ra1, ra2, rm = S("r_c", "r_p", "r_s", "r_r1", "r_r2", "r_a1", "r_a2", "r_m")
J = sp.diag(*S(*[f"J_{b}" for b in BODIES]))
BJ = sp.diag(*S(*[f"b_{b}" for b in BODIES]))
# notes §1: the columns of Q1 (w = Q1 [w_c; w_r])
Q1_HAND = sp.Matrix([[1, 0],
                     [-rc / rp, rr1 / rp],
                     [2 * rc / rs, -rr1 / rs],
                     [0, 1],
                     [0, -rr2 / ra1],
                     [0, ra2 * rr2 / (ra1 * rm)]])


@pytest.fixture(scope="module")
def paper_reduced():
    full = pog.derive(planetary_elastic())
    return full, reduce_rigid(full, ["K"], keep=["omega_c", "omega_r"])


def test_paper_Q1_is_the_kernel_of_R(paper_reduced):
    full, red = paper_reduced
    assert [s.name for s in red.states] == ["omega_c", "omega_r"]
    assert zero(red.Q1 - Q1_HAND)
    # T1 = [Q1; 0]: the mesh forces leave the state
    assert zero(sp.Matrix(red.T1) - sp.Matrix.vstack(Q1_HAND, sp.zeros(4, 2)))
    assert zero(planetary_R() * red.Q1)
    assert red.reconstruction[sp.Symbol("omega_p")] == -rc / rp * sp.Symbol("omega_c") + \
        rr1 / rp * sp.Symbol("omega_r")


def test_paper_L1_A1_B1_by_hand(paper_reduced):
    """L1 = [[J1, J3], [J3, J2]] written out by hand; A1 = −Q1ᵀ B_J Q1 (the mesh damping
    drops out); B1 = Q1ᵀ; y = w gives C1 = Q1."""
    _, red = paper_reduced
    Jc, Jp, Js, Jr, Ja, Jm = J.diagonal()
    J1 = Jc + Jp * rc**2 / rp**2 + 4 * Js * rc**2 / rs**2
    J2 = Jr + Jp * rr1**2 / rp**2 + Js * rr1**2 / rs**2 + Ja * rr2**2 / ra1**2 + \
        Jm * ra2**2 * rr2**2 / (ra1**2 * rm**2)
    J3 = -Jp * rc * rr1 / rp**2 - 2 * Js * rc * rr1 / rs**2
    assert zero(sp.Matrix(red.L) - sp.Matrix([[J1, J3], [J3, J2]]))
    assert zero(sp.Matrix(red.A) + Q1_HAND.T * BJ * Q1_HAND)
    assert not (sp.Matrix(red.A).free_symbols & set(S("b_ps", "b_pr", "b_ra", "b_am")))
    assert zero(sp.Matrix(red.B) - Q1_HAND.T)
    assert zero(sp.Matrix(red.C) - Q1_HAND)


def _table_i(r_c: float) -> dict:
    v = dict(J_c=0.047, J_p=0.63e-3, J_s=0.67e-3 + 0.22, J_r=0.06, J_a=8.6e-3,
             J_m=0.45e-3 + 0.22, r_c=r_c, r_p=0.034, r_s=0.042, r_r1=0.11, r_r2=0.046,
             r_a1=0.0264, r_a2=0.046, r_m=0.024)
    return {sp.Symbol(k): x for k, x in v.items()}


@pytest.mark.parametrize("r_c, L1", [
    (0.076, [[2.94037, -2.09617], [-2.09617, 4.06510]]),
    (0.075, [[2.86473, -2.06859], [-2.06859, 4.06510]]),  # Table I as printed, paper's R
])
def test_paper_L1_numbers(paper_reduced, r_c, L1):
    _, red = paper_reduced
    assert np.allclose(num(red.L, _table_i(r_c)), L1, atol=6e-6)


def test_paper_steady_state_eq_5(paper_reduced):
    _, red = paper_reduced
    Tc, Ts, Tr, Tm = S("T_c", "T_s", "T_r", "T_m")
    T = sp.Matrix([Tc, 0, Ts, Tr, 0, Tm])  # no torque on the planet and gear a
    eq5 = [Tc + 2 * rc / rs * Ts, -rr1 / rs * Ts + Tr + ra2 * rr2 / (ra1 * rm) * Tm]
    assert zero(red.Q1.T * T - sp.Matrix(eq5))


def test_constraint_forces_satisfy_the_body_equations(paper_reduced):
    """F solves J ẇ = T − B_J w − Rᵀ F on the reduced motion (ẇ from the reduced model) and
    equals (R J⁻¹ Rᵀ)⁻¹ R J⁻¹ (T − B_J w) (notes §4), at a random point."""
    full, red = paper_reduced
    rng = np.random.default_rng(1)
    vals = {s: sp.Float(rng.uniform(0.5, 2.0)) for s in full.free_symbols}
    xu = {s: sp.Float(rng.uniform(-1, 1)) for s in (*red.states, *red.inputs)}
    R = num(planetary_R(), vals)
    Jn, BJn = num(J, vals), num(BJ, vals)
    T = np.array([float(xu[u]) for u in red.inputs])
    x1 = np.array([float(xu[s]) for s in red.states])
    w = num(red.Q1, vals) @ x1
    F = np.array([float(red.constraint_forces[s].xreplace(vals).xreplace(xu))
                  for s in full.states[6:]])
    Jinv = np.linalg.inv(Jn)
    F_formula = np.linalg.solve(R @ Jinv @ R.T, R @ Jinv @ (T - BJn @ w))
    assert np.allclose(F, F_formula, rtol=1e-9, atol=1e-9)
    x1dot = np.linalg.solve(num(red.L, vals), num(red.A, vals) @ x1 + num(red.B, vals) @ T)
    wdot = num(red.Q1, vals) @ x1dot
    assert np.allclose(Jn @ wdot, T - BJn @ w - R.T @ F, atol=1e-9)


def test_reduced_model_energy_balance_and_passivity(paper_reduced):
    _, red = paper_reduced
    assert red.power_balance().residual() == 0
    # mesh damping dissipates nothing on the rigid motion
    assert all(sp.simplify(red.dissipation[k]) == 0 for k in red.dissipation if "B_K" in k)
    vals = {p: 1.0 for p in red.parameters}
    rep = red.check_passivity(vals)
    assert rep.passive is True


def test_report_says_what_was_done(paper_reduced):
    full, red = paper_reduced
    rep = red.report
    assert rep.kind == "rigid" and rep.elements_removed == ("K",)
    assert rep.states_before == tuple(s.name for s in full.states)
    assert rep.states_after == ("omega_c", "omega_r")
    assert rep.groups[0][2] == 2
    text = str(rep)
    assert "10 → 2" in text and "omega_c" in text and "keep" in text
    assert isinstance(red, ReducedModel) and red.parent is full


def test_default_choice_is_deterministic_and_reported():
    full = pog.derive(planetary_elastic())
    a = reduce_rigid(full, ["K"])
    b = reduce_rigid(full, ["K"])
    assert a.states == b.states and len(a.states) == 2
    assert "priority" in a.report.choice
    assert zero(planetary_R() * a.Q1)
    # with Table I inertias the heaviest bodies (the two machines' gears) are kept
    heavy = reduce_rigid(full.subs({k: float(v) for k, v in _table_i(0.076).items()}), ["K"])
    assert {s.name for s in heavy.states} == {"omega_s", "omega_m"}


def test_generalized_eigenvalues_do_not_depend_on_the_kept_states(paper_reduced):
    full, red = paper_reduced
    other = reduce_rigid(full, ["K"], keep=["omega_s", "omega_m"])
    vals = {s: sp.Float(v) for s, v in zip(sorted(full.free_symbols, key=str),
                                           np.linspace(0.6, 1.7, len(full.free_symbols)))}
    e1 = np.sort(sl.eigvals(num(red.A, vals), num(red.L, vals)).real)
    e2 = np.sort(sl.eigvals(num(other.A, vals), num(other.L, vals)).real)
    assert np.allclose(e1, e2, rtol=1e-9)


# ----------------------------------------------------------------------------------------
# Time-varying T1
# ----------------------------------------------------------------------------------------


def ratio_chain() -> pog.Graph:
    """J1 (u1, b1) → ratio r(t) → stiff spring K with damper d → J2 (u2, b2)."""
    g = pog.Graph("ratio_chain")
    g.parameter("r", time_varying=True)
    g.add(pog.EffortSource("U1", input="u1"), pog.Inertia("J1", "J_1", state="w1"),
          pog.Damper("b1", "b_1"), pog.Transformer("gear", "r"), pog.Spring("K", "K", state="F"),
          pog.Damper("d", "d"), pog.Inertia("J2", "J_2", state="w2"), pog.Damper("b2", "b_2"),
          pog.EffortSource("U2", input="u2"))
    g.chain("U1", "J1", "gear", "K", "J2")
    g.connect("gear", "d")
    g.connect("d", "J2")
    g.connect("J1", "b1")
    g.connect("J2", "b2")
    g.connect("U2", "J2")
    return g


def test_time_varying_ratio_by_hand():
    """(J1 + J2 r²) ẇ1 = (−J2 r ṙ − b1 − b2 r²) w1 + u1 + r u2: the −T1ᵀ L Ṫ1 term."""
    red = reduce_rigid(pog.derive(ratio_chain()), ["K"], keep=["w1"])
    J1, J2, b1, b2 = S("J_1", "J_2", "b_1", "b_2")
    r = sp.Function("r")(t)
    assert [s.name for s in red.states] == ["w1"]
    assert sp.simplify(red.L[0, 0] - (J1 + J2 * r**2)) == 0
    assert sp.simplify(red.A[0, 0] - (-J2 * r * r.diff(t) - b1 - b2 * r**2)) == 0
    assert zero(sp.Matrix(red.B) - sp.Matrix([[1, r]]))
    assert red.is_time_varying
    assert red.slots[0].time_varying == "energy"  # T1(t) exchanges no energy
    # the symmetric part of −T1ᵀ L Ṫ1 is −½ L̇1: no dissipation
    assert sp.simplify(-J2 * r * r.diff(t) + sp.Rational(1, 2) * red.L[0, 0].diff(t)) == 0


def test_time_varying_energy_balance_holds_identically():
    red = reduce_rigid(pog.derive(ratio_chain()), ["K"], keep=["w1"])
    pb = red.power_balance()
    assert pb.residual() == 0
    # supplied = dE/dt + dissipated, with E = ½ (J1 + J2 r²) w1²
    w1, u1, u2 = S("w1", "u1", "u2")
    r = sp.Function("r")(t)
    assert sp.simplify(sum(pb.supplied.values()) - (u1 + r * u2) * w1) == 0


def test_congruence_with_user_T1_matches_rigid_reduction():
    full = pog.derive(ratio_chain())
    r = sp.Function("r")(t)
    red = congruence(full, sp.Matrix([[1], [0], [r]]))
    rig = reduce_rigid(full, ["K"], keep=["w1"])
    assert red.states == rig.states  # w1's row of T1 is its unit vector: it keeps its name
    assert zero(sp.Matrix(red.L) - sp.Matrix(rig.L))
    assert zero(sp.Matrix(red.A) - sp.Matrix(rig.A))
    assert zero(sp.Matrix(red.B) - sp.Matrix(rig.B))


def test_congruence_rates_substitute_parameter_derivatives():
    full = pog.derive(ratio_chain())
    r = sp.Function("r")(t)
    k = sp.Symbol("k")
    red = congruence(full, sp.Matrix([[1], [0], [r]]), rates={"r": k * sp.Symbol("w1")})
    J2 = sp.Symbol("J_2")
    b1, b2 = S("b_1", "b_2")
    assert sp.simplify(red.A[0, 0] - (-J2 * r * k * sp.Symbol("w1") - b1 - b2 * r**2)) == 0
    assert "k" in red.parameters  # a symbol the rate brought in is a (symbolic) parameter


def test_congruence_is_a_change_of_basis():
    """A square invertible T1 keeps the generalized eigenvalues of (A, L)."""
    full = pog.derive(planetary_elastic())
    T = sp.eye(10)
    T[1, 0], T[2, 3], T[7, 8] = 2, -1, sp.Rational(1, 3)
    red = congruence(full, T)
    vals = {s: sp.Float(v) for s, v in zip(sorted(full.free_symbols, key=str),
                                           np.linspace(0.5, 2.0, len(full.free_symbols)))}
    e1 = np.sort_complex(sl.eigvals(num(full.A, vals), num(full.L, vals)))
    e2 = np.sort_complex(sl.eigvals(num(red.A, vals), num(red.L, vals)))
    assert np.allclose(e1, e2, rtol=1e-8)
    assert red.power_balance().residual() == 0


# ----------------------------------------------------------------------------------------
# Limits K → ∞: a gear–shaft chain
# ----------------------------------------------------------------------------------------


def gear_shaft_chain() -> pog.Graph:
    """J1 (T, b1) → gear n → shaft K1 ∥ d1 → J2 (b2) → shaft K2 ∥ d2 → J3 (b3)."""
    g = pog.Graph("gear_shaft")
    g.add(pog.EffortSource("T", input="T_in"), pog.Inertia("J1", "J_1", state="w1"),
          pog.Damper("b1", "b_1"), pog.Transformer("n", "n"),
          pog.Spring("K1", "K_1", state="F1"), pog.Damper("d1", "d_1"),
          pog.Inertia("J2", "J_2", state="w2"), pog.Damper("b2", "b_2"),
          pog.Spring("K2", "K_2", state="F2"), pog.Damper("d2", "d_2"),
          pog.Inertia("J3", "J_3", state="w3"), pog.Damper("b3", "b_3"))
    g.chain("T", "J1", "n", "K1", "J2", "K2", "J3")
    g.connect("n", "d1")
    g.connect("d1", "J2")
    g.connect("J2", "d2")
    g.connect("d2", "J3")
    for k in ("1", "2", "3"):
        g.connect(f"J{k}", f"b{k}")
    return g


CHAIN_VALUES = dict(J_1=0.5, J_2=0.2, J_3=1.0, b_1=0.3, b_2=0.1, b_3=0.5, n=2.5, d_1=5.0,
                    d_2=3.0)


def _chain_vals(kappa: float) -> dict:
    v = {sp.Symbol(k): sp.Float(x) for k, x in CHAIN_VALUES.items()}
    v[sp.Symbol("K_1")] = sp.Float(kappa)
    v[sp.Symbol("K_2")] = sp.Float(2 * kappa)
    return v


def test_chain_eigenvalues_converge_like_one_over_K():
    full = pog.derive(gear_shaft_chain())
    red = reduce_rigid(full, ["K1", "K2"], keep=["w1"])
    J1, J2, J3, b1, b2, b3, n = S("J_1", "J_2", "J_3", "b_1", "b_2", "b_3", "n")
    assert sp.simplify(red.L[0, 0] - (J1 + (J2 + J3) * n**2)) == 0
    assert sp.simplify(red.A[0, 0] + b1 + (b2 + b3) * n**2) == 0
    lam = float((red.A[0, 0] / red.L[0, 0]).xreplace(_chain_vals(1.0)))
    errors, fast = [], []
    for kappa in (1e4, 1e5, 1e6, 1e7):
        ev = sl.eigvals(num(full.A, _chain_vals(kappa)), num(full.L, _chain_vals(kappa)))
        ev = ev[np.argsort(abs(ev))]
        errors.append(abs(ev[0] - lam) / abs(lam))
        fast.append(abs(ev[1:]).min())
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all((ratios > 6) & (ratios < 16)), (errors, ratios)  # ~1/K over three decades
    assert np.all(np.diff(np.log10(fast)) > 0.4)  # the fast modes run away (~√K)


def _simulate(L, A, B, u, x0, times):
    M = np.linalg.solve(L, A)
    N = np.linalg.solve(L, B @ u)
    sol = solve_ivp(lambda _t, x: M @ x + N, (0.0, times[-1]), x0, method="Radau",
                    t_eval=times, jac=lambda _t, x: M, rtol=1e-10, atol=1e-12)
    assert sol.success
    return sol.y


def test_chain_trajectories_converge():
    """Started on the slow manifold (spring forces = the reduced model's constraint forces),
    the elastic chain follows the rigid one ever closer as K grows."""
    full = pog.derive(gear_shaft_chain())
    red = reduce_rigid(full, ["K1", "K2"], keep=["w1"])
    u = np.array([2.0])
    times = np.linspace(0.0, 1.0, 11)
    base = _chain_vals(1.0)
    yr = _simulate(num(red.L, base), num(red.A, base), num(red.B, base), u, np.zeros(1), times)
    Q = num(sp.Matrix([red.reconstruction[s] for s in S("w1", "w2", "w3")]).jacobian(
        red.states), base)
    w_rigid = Q @ yr
    at0 = {**base, sp.Symbol("w1"): 0.0, sp.Symbol("T_in"): 2.0}
    F0 = [float(red.constraint_forces[s].xreplace(at0)) for s in S("F1", "F2")]
    errors = []
    for kappa in (1e3, 1e4, 1e5):
        vals = _chain_vals(kappa)
        y = _simulate(num(full.L, vals), num(full.A, vals), num(full.B, vals), u,
                      np.array([0.0, F0[0], 0.0, F0[1], 0.0]), times)
        errors.append(abs(y[[0, 2, 4]] - w_rigid).max() / abs(w_rigid).max())
    assert errors[0] < 1e-2
    assert errors[1] < errors[0] / 4 and errors[2] < errors[1] / 4, errors


# ----------------------------------------------------------------------------------------
# Reduction by frequency, the massless dual, resets
# ----------------------------------------------------------------------------------------


def test_local_mode_definition():
    """ω² = K (n²/J1 + 1/J2) for a shaft behind a gear: the spring alone between free bodies."""
    modes = local_modes(pog.derive(gear_shaft_chain()), dict(CHAIN_VALUES, K_1=1e6, K_2=4.0))
    v = CHAIN_VALUES
    assert modes["K1"] == pytest.approx(np.sqrt(1e6 * (v["n"]**2 / v["J_1"] + 1 / v["J_2"])))
    assert modes["K2"] == pytest.approx(np.sqrt(4.0 * (1 / v["J_2"] + 1 / v["J_3"])))


def test_reduce_above_a_frequency_removes_only_stiff_elements():
    full = pog.derive(gear_shaft_chain())
    values = dict(CHAIN_VALUES, K_1=1e8, K_2=10.0)
    red = reduce_rigid(full, above=1e3, values=values)
    assert red.report.elements_removed == ("K1",)
    assert [s.name for s in red.states] == ["w1", "F2", "w3"]
    assert red.report.local_modes["K1"] > 1e3 > red.report.local_modes["K2"]
    nothing = reduce_rigid(full, above=1e9, values=values)
    assert nothing.n_states == full.n_states and nothing.report.notes


def test_reduce_above_needs_values():
    with pytest.raises(pog.ReductionError, match="needs values"):
        reduce_rigid(pog.derive(gear_shaft_chain()), above=1e3)


def series_springs() -> pog.Graph:
    """J1 → spring K1 → massless body m → spring K2 → J2."""
    g = pog.Graph("series")
    g.add(pog.EffortSource("T", input="T_1"), pog.Inertia("J1", "J_1", state="w1"),
          pog.Spring("K1", "K_1", state="F1"), pog.Inertia("m", "J_m", state="w_m"),
          pog.Spring("K2", "K_2", state="F2"), pog.Inertia("J2", "J_2", state="w2"))
    g.chain("T", "J1", "K1", "m", "K2", "J2")
    return g


def test_massless_body_gives_series_compliance():
    full = pog.derive(series_springs())
    red = reduce_massless(full, ["m"], keep=["F1"])
    K1, K2 = S("K_1", "K_2")
    w1, w2, F1 = S("w1", "w2", "F1")
    assert [s.name for s in red.states] == ["w1", "F1", "w2"]
    assert sp.simplify(red.L[1, 1] - (1 / K1 + 1 / K2)) == 0
    assert red.reconstruction[sp.Symbol("F2")] == F1
    # the massless body's speed: (K1 w1 + K2 w2)/(K1 + K2)
    wm = red.constraint_forces[sp.Symbol("w_m")]
    assert sp.simplify(wm - (K1 * w1 + K2 * w2) / (K1 + K2)) == 0
    assert red.power_balance().residual() == 0


def test_switch_reset_conserves_generalized_momentum():
    J1, J2, r1, r2, w = 0.5, 2.0, 3.0, 1.5, 10.0
    L = np.diag([J1, J2])
    Tm, Tp = np.array([[1.0], [r1]]), np.array([[1.0], [r2]])
    xp, dE = switch_reset(Tm, Tp, L, [w])
    assert xp[0] == pytest.approx((J1 + J2 * r1 * r2) * w / (J1 + J2 * r2**2))
    E_before = 0.5 * (J1 + J2 * r1**2) * w**2
    E_after = 0.5 * (J1 + J2 * r2**2) * xp[0]**2
    assert dE == pytest.approx(E_before - E_after) and dE > 0
    same, loss = switch_reset(Tm, Tm, L, [w])
    assert same[0] == pytest.approx(w) and abs(loss) < 1e-12


def test_switch_reset_symbolic_form():
    J1, J2, a, b, w = S("J_1", "J_2", "a", "b", "w")
    xp, dE = switch_reset(sp.Matrix([[1], [a]]), sp.Matrix([[1], [b]]), sp.diag(J1, J2),
                          sp.Matrix([w]))
    assert sp.simplify(xp[0] - (J1 + J2 * a * b) * w / (J1 + J2 * b**2)) == 0
    # the loss is ½ J1 J2 (a − b)² w² / (J1 + J2 b²) ≥ 0
    assert sp.simplify(dE - J1 * J2 * (a - b)**2 * w**2 / (2 * (J1 + J2 * b**2))) == 0


def test_output_reading_a_removed_spring_gets_its_constraint_force():
    g = gear_shaft_chain()
    g.output("shaft_torque", "F1")
    full = pog.derive(g)
    red = reduce_rigid(full, ["K1", "K2"], keep=["w1"])
    k = list(red.outputs).index("shaft_torque")
    y = (sp.Matrix(red.C) * red.x + sp.Matrix(red.D) * red.u)[k] + red.output_nonlinear[k]
    assert sp.simplify(y - red.constraint_forces[sp.Symbol("F1")]) == 0


# ----------------------------------------------------------------------------------------
# Errors
# ----------------------------------------------------------------------------------------


def test_unknown_element_suggests_names():
    with pytest.raises(pog.ReductionError, match="did you mean 'K1'"):
        reduce_rigid(pog.derive(gear_shaft_chain()), ["K11"])


def test_inertia_is_not_elastic():
    with pytest.raises(pog.ReductionError, match="not an elastic element.*reduce_massless"):
        reduce_rigid(pog.derive(gear_shaft_chain()), ["J2"])
    with pytest.raises(pog.ReductionError, match="not an inertia"):
        reduce_massless(pog.derive(gear_shaft_chain()), ["K1"])


def test_kept_states_not_independent_are_named():
    full = pog.derive(planetary_elastic())
    with pytest.raises(pog.ReductionError) as exc:
        reduce_rigid(full, ["K"], keep=["omega_r", "omega_a"])
    msg = str(exc.value)
    assert "omega_r" in msg and "omega_a" in msg and "not independent" in msg
    assert "keep e.g." in msg


def test_wrong_number_of_kept_states():
    full = pog.derive(planetary_elastic())
    with pytest.raises(pog.ReductionError, match="2 degree"):
        reduce_rigid(full, ["K"], keep=["omega_c"])
    with pytest.raises(pog.ReductionError, match="did you mean"):
        reduce_rigid(full, ["K"], keep=["omega_cc", "omega_r"])


def test_dependent_constraints_are_rank_loss():
    """Two shafts in parallel between the same two bodies: their rigid forces are
    statically indeterminate."""
    g = pog.Graph("parallel")
    g.add(pog.EffortSource("T", input="T_1"), pog.Inertia("J1", "J_1", state="w1"),
          pog.Spring("Ka", "K_a", state="Fa"), pog.Transformer("g", 1),
          pog.Spring("Kb", "K_b", state="Fb"), pog.Inertia("J2", "J_2", state="w2"))
    g.chain("T", "J1", "Ka", "J2")
    g.chain("J1", "g", "Kb", "J2")
    with pytest.raises(pog.ReductionError, match="dependent.*indeterminate"):
        reduce_rigid(pog.derive(g), ["Ka", "Kb"])


def test_spring_driven_by_a_source_is_refused():
    g = pog.Graph("driven")
    g.add(pog.FlowSource("v", input="v_0"), pog.Spring("K", "k", state="F"),
          pog.Mass("M", "m", state="v"))
    g.chain("v", "K", "M")
    with pytest.raises(pog.ReductionError, match="driven directly"):
        reduce_rigid(pog.derive(g), ["K"])


def test_state_dependent_T1_is_refused():
    full = pog.derive(ratio_chain())
    w1 = sp.Symbol("w1")
    with pytest.raises(pog.ReductionError, match="depends on the state"):
        congruence(full, sp.Matrix([[1], [0], [w1]]))
    with pytest.raises(pog.ReductionError, match="rows"):
        congruence(full, sp.Matrix([[1], [0]]))
    with pytest.raises(pog.ReductionError, match="rank"):
        congruence(full, sp.Matrix([[1, 2], [0, 0], [1, 2]]))


def test_neither_or_both_selections_are_refused():
    full = pog.derive(gear_shaft_chain())
    with pytest.raises(pog.ReductionError, match="either"):
        reduce_rigid(full)
    with pytest.raises(pog.ReductionError, match="either"):
        reduce_rigid(full, ["K1"], above=10.0)


def test_reductions_compose():
    """Making K1 rigid, then K2, gives the model that makes both rigid at once."""
    full = pog.derive(gear_shaft_chain())
    both = reduce_rigid(full, ["K1", "K2"], keep=["w1"])
    step = reduce_rigid(reduce_rigid(full, ["K1"], keep=["w1"]), ["K2"], keep=["w1"])
    for M in ("L", "A", "B"):
        assert zero(sp.Matrix(getattr(both, M)) - sp.Matrix(getattr(step, M)))


@pytest.mark.parametrize("seed", range(5))
def test_passivity_is_preserved_for_random_parameters(seed):
    """L1 ≻ 0 and A1 + A1ᵀ ≼ 0 whatever the (positive) parameters and the kept states."""
    full = pog.derive(planetary_elastic())
    rng = np.random.default_rng(seed)
    keep = [["omega_c", "omega_r"], ["omega_s", "omega_m"], ["omega_p", "omega_a"]][seed % 3]
    red = reduce_rigid(full, ["K"], keep=keep)
    vals = {s: sp.Float(rng.uniform(0.01, 5.0)) for s in full.free_symbols}
    L1, A1 = num(red.L, vals), num(red.A, vals)
    assert np.linalg.eigvalsh(L1).min() > 0
    assert np.linalg.eigvalsh(A1 + A1.T).max() <= 1e-12 * abs(A1).max()
