"""Gear sets from the radius matrix (pog.reduce.gears): the paper's set, simple, double-planet,
stepped-planet and Ravigneaux sets, geometry checks, and the K → ∞ limit."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.linalg as sl
import sympy as sp
from scipy.integrate import solve_ivp

import pog
from pog.reduce import GearSet, GeometryWarning

S = sp.symbols
rc, rp, rs, rr1, rr2, ra1, ra2, rm = S("r_c r_p r_s r_r1 r_r2 r_a1 r_a2 r_m")
PAPER_R = sp.Matrix([[rc, -rp, -rs, 0, 0, 0],
                     [rc, rp, 0, -rr1, 0, 0],
                     [0, 0, 0, -rr2, -ra1, 0],
                     [0, 0, 0, 0, -ra2, -rm]])
TABLE_I = dict(J_c=0.047, J_p=0.63e-3, J_s=0.67e-3 + 0.22, J_r=0.06, J_a=8.6e-3,
               J_m=0.45e-3 + 0.22)
RADII = dict(r_p="3.4 cm", r_s="4.2 cm", r_r1="11 cm", r_r2="4.6 cm", r_a1="2.64 cm",
             r_a2="4.6 cm", r_m="2.4 cm")


def zero(M) -> bool:
    M = sp.Matrix(M)
    return sp.simplify(M) == sp.zeros(*M.shape)


def num(M, vals) -> np.ndarray:
    return np.array(sp.Matrix(M).xreplace(vals).evalf(), dtype=float)


def paper_set(r_c="7.6 cm", check=True, values=True) -> GearSet:
    """The paper's six bodies and four meshes, with the planet's axis distance r_c."""
    gs = GearSet("planetary", check_geometry=check)
    if values:
        for k, v in TABLE_I.items():
            gs.parameter(k, v, unit="kg m^2")
        for k, v in dict(RADII, r_c=r_c).items():
            gs.parameter(k, v)
    gs.carrier("c")
    gs.planet("p", carrier="c", arm="r_c")
    gs.sun("s")
    gs.ring("r", radii=["r_r1", "r_r2"])
    gs.gear("a", radii=["r_a1", "r_a2"])
    gs.gear("m")
    gs.mesh("ps", "p", "s", sign=-1)
    gs.mesh("pr", "p", "r", internal=True, radii={"r": "r_r1"})
    gs.mesh("ra", "r", "a", radii={"r": "r_r2", "a": "r_a1"}, sign=-1)
    gs.mesh("am", "a", "m", radii={"a": "r_a2"}, sign=-1)
    return gs


# ----------------------------------------------------------------------------------------
# The paper's set
# ----------------------------------------------------------------------------------------


def test_paper_radius_matrix_as_printed():
    assert paper_set(values=False).radius_matrix() == PAPER_R


def test_rule_without_arm_agrees_with_the_paper_when_the_geometry_holds():
    """The primer's rule (carrier entry −(r_i + s r_j)) gives the paper's R once
    r_c = r_p + r_s and r_r1 = 2 r_p + r_s."""
    gs = GearSet("rule")
    gs.carrier("c")
    gs.planet("p", carrier="c")
    gs.sun("s")
    gs.ring("r", radii=["r_r1", "r_r2"])
    gs.gear("a", radii=["r_a1", "r_a2"])
    gs.gear("m")
    gs.mesh("ps", "p", "s", sign=-1)
    gs.mesh("pr", "p", "r", internal=True, radii={"r": "r_r1"})
    gs.mesh("ra", "r", "a", radii={"r": "r_r2", "a": "r_a1"}, sign=-1)
    gs.mesh("am", "a", "m", radii={"a": "r_a2"}, sign=-1)
    R = gs.radius_matrix()
    assert not zero(R - PAPER_R.subs(rc, rp + rs))  # they differ while r_r1 is free
    assert zero(R.subs(rr1, 2 * rp + rs) - PAPER_R.subs(rc, rp + rs).subs(rr1, 2 * rp + rs))
    # the locked motion solves R w = 0 on the carrier's meshes for any radii
    assert zero(R[:2, :] * sp.ones(6, 1))


def test_paper_elastic_model_is_eq_2():
    gs = paper_set(values=False)
    m = gs.model()
    R = gs.radius_matrix()
    assert zero(sp.Matrix(m.L) - sp.diag(gs.J, gs.K.inv()))
    A = sp.Matrix(sp.BlockMatrix([[-gs.B_J - R.T * gs.B_K * R, -R.T], [R, sp.zeros(4)]]))
    assert zero(sp.Matrix(m.A) - A)
    assert zero(sp.Matrix(m.B) - sp.Matrix.vstack(sp.eye(6), sp.zeros(4, 6)))
    assert zero(sp.Matrix(m.C) - sp.Matrix.hstack(sp.eye(6), sp.zeros(6, 4)))


def test_paper_reduction_eqs_3_4_5():
    gs = paper_set(values=False)
    red = gs.reduced(["c", "r"])
    Q1 = sp.Matrix([[1, 0], [-rc / rp, rr1 / rp], [2 * rc / rs, -rr1 / rs], [0, 1],
                    [0, -rr2 / ra1], [0, ra2 * rr2 / (ra1 * rm)]])
    assert zero(red.Q1 - Q1)
    assert zero(gs.radius_matrix() * red.Q1)
    assert zero(sp.Matrix(red.L) - Q1.T * gs.J * Q1)
    assert zero(sp.Matrix(red.A) + Q1.T * gs.B_J * Q1)
    assert zero(sp.Matrix(red.B) - Q1.T)
    Tc, Ts, Tr, Tm = S("T_c T_s T_r T_m")
    eq5 = gs.steady_state(["c", "r"], unloaded=["p", "a"], reduced=red)
    assert [sp.simplify(e.lhs - h) for e, h in zip(eq5, [
        Tc + 2 * rc / rs * Ts, -rr1 / rs * Ts + Tr + ra2 * rr2 / (ra1 * rm) * Tm])] == [0, 0]
    assert all(e.rhs == 0 for e in eq5)


@pytest.mark.parametrize("r_c, L1", [
    ("7.6 cm", [[2.94037, -2.09617], [-2.09617, 4.06510]]),
    ("7.5 cm", [[2.86473, -2.06859], [-2.06859, 4.06510]]),
])
def test_paper_L1_numbers(r_c, L1):
    red = paper_set(r_c, check=False).reduced(["c", "r"])
    assert np.allclose(num(red.L, red.values(strict=False)), L1, atol=6e-6)


def test_printed_r_c_is_inconsistent_geometry():
    with pytest.raises(pog.GeometryError) as exc:
        paper_set("7.5 cm").model()
    msg = str(exc.value)
    assert "r_c = r_p + r_s" in msg
    assert "r_c = 7.5 cm" in msg and "r_p + r_s = 7.6 cm" in msg
    assert "check_geometry=False" in msg
    assert isinstance(exc.value, pog.ModelError)
    rels = {str(r.relation): r.holds for r in paper_set("7.5 cm").geometry()}
    assert rels["Eq(r_r1, 2*r_p + r_s)"] is True  # Table I's r_r1 = 11 cm is consistent
    assert all(r.holds for r in paper_set("7.6 cm").geometry())


def test_geometry_override_warns_or_stays_silent():
    with pytest.warns(GeometryWarning, match="r_c = r_p \\+ r_s"):
        paper_set("7.5 cm", check="warn").graph()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        paper_set("7.5 cm", check=False).graph()


def test_rule_form_detects_a_ring_that_does_not_fit():
    gs = GearSet("bad")
    gs.parameter("r_s", 0.04)
    gs.parameter("r_p", 0.02)
    gs.parameter("r_r", 0.09)  # should be r_s + 2 r_p = 0.08
    gs.carrier("c")
    gs.sun("s")
    gs.ring("r")
    gs.planet("p", carrier="c")
    gs.mesh("sp", "p", "s")
    gs.mesh("pr", "p", "r", internal=True)
    with pytest.raises(pog.GeometryError, match=r"r_r = 2\*r_p \+ r_s.*0\.09.*0\.08"):
        gs.radius_matrix() and gs.graph()


def test_direct_radius_matrix_checks_the_locked_motion():
    vals = {k: v for k, v in RADII.items()}
    ok = GearSet.from_radius_matrix(PAPER_R, list("cpsram"), ["ps", "pr", "ra", "am"],
                                    carriers=["c"], parameters=dict(vals, r_c="7.6 cm"))
    red = ok.reduced(["c", "r"])
    assert zero(PAPER_R * red.Q1)
    bad = GearSet.from_radius_matrix(PAPER_R, list("cpsram"), ["ps", "pr", "ra", "am"],
                                     carriers=["c"], parameters=dict(vals, r_c="7.5 cm"))
    with pytest.raises(pog.GeometryError) as exc:
        bad.model()
    assert "r_c = r_p + r_s" in str(exc.value) and "7.5 cm" in str(exc.value)
    rels = {str(r.relation): r.holds for r in bad.geometry()}
    assert rels["Eq(r_r1, 2*r_p + r_s)"] is True
    wrong_ring = GearSet.from_radius_matrix(
        PAPER_R, list("cpsram"), ["ps", "pr", "ra", "am"], carriers=["c"],
        parameters=dict(vals, r_c="7.6 cm", r_r1="12 cm"))
    rels = {str(r.relation): r.holds for r in wrong_ring.geometry()}
    assert rels["Eq(r_r1, 2*r_p + r_s)"] is False


def test_reduced_paper_set_is_passive_and_loses_nothing():
    gs = paper_set()
    red = gs.reduced(["c", "r"])
    vals = {k: 1e-3 for k in ("b_c", "b_p", "b_s", "b_r", "b_a", "b_m")}
    assert red.check_passivity(vals).passive is True
    assert red.power_balance().residual() == 0
    assert set(red.constraint_forces) == set(S("F_ps F_pr F_ra F_am"))


# ----------------------------------------------------------------------------------------
# K → ∞ for the elastic planetary gear set (with mesh dampers)
# ----------------------------------------------------------------------------------------


def _limit_values(gs: GearSet, kappa: float) -> dict:
    vals = {s: sp.Float(v) for s, v in gs.model().values(strict=False).items()}
    for b in "cpsram":
        vals[sp.Symbol(f"b_{b}")] = sp.Float(1e-3)
    for k in gs.meshes:
        vals[sp.Symbol(f"K_{k}")] = sp.Float(kappa)
        vals[sp.Symbol(f"b_{k}")] = sp.Float(1e3)
    return vals


def test_planetary_eigenvalues_converge_like_one_over_K():
    gs = paper_set()
    full, red = gs.model(), gs.reduced(["c", "r"])
    base = _limit_values(gs, 1.0)
    slow = sl.eigvals(num(red.A, base), num(red.L, base)).real
    errors, fast = [], []
    for kappa in (1e5, 1e6, 1e7, 1e8):
        vals = _limit_values(gs, kappa)
        ev = sl.eigvals(num(full.A, vals), num(full.L, vals))
        ev = ev[np.argsort(abs(ev))]
        errors.append(max(min(abs(ev[:2] - s)) / abs(s) for s in slow))
        fast.append(abs(ev[2:]).min())
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all((ratios > 6) & (ratios < 16)), (errors, ratios)
    assert np.all(np.diff(np.log10(fast)) > 0.4)


def test_planetary_trajectories_and_mesh_forces_converge():
    gs = paper_set()
    full, red = gs.model(), gs.reduced(["c", "r"])
    T = np.array([100.0, 0.0, -30.0, -50.0, 0.0, 20.0])
    times = np.linspace(0.0, 0.5, 11)

    def run(L, A, B, x0):
        M = np.linalg.solve(L, A)
        N = np.linalg.solve(L, B @ T)
        sol = solve_ivp(lambda _t, x: M @ x + N, (0, times[-1]), x0, method="Radau",
                        t_eval=times, jac=lambda _t, x: M, rtol=1e-10, atol=1e-12)
        assert sol.success
        return sol.y

    base = _limit_values(gs, 1.0)
    y1 = run(num(red.L, base), num(red.A, base), num(red.B, base), np.zeros(2))
    w_rigid = num(red.Q1, base) @ y1
    forces = [red.constraint_forces[s] for s in full.states[6:]]
    inputs = {sp.Symbol(f"T_{b}"): sp.Float(v) for b, v in zip("cpsram", T)}

    def F_at(k):
        at = {**base, **inputs, red.states[0]: sp.Float(y1[0, k]),
              red.states[1]: sp.Float(y1[1, k])}
        return np.array([float(f.xreplace(at)) for f in forces])

    F0, Fend = F_at(0), F_at(-1)
    errors, ferrors = [], []
    for kappa in (1e5, 1e6, 1e7):
        vals = _limit_values(gs, kappa)
        y = run(num(full.L, vals), num(full.A, vals), num(full.B, vals), np.r_[np.zeros(6), F0])
        errors.append(abs(y[:6] - w_rigid).max() / abs(w_rigid).max())
        ferrors.append(abs(y[6:, -1] - Fend).max() / abs(Fend).max())
    assert errors[0] < 1e-3
    assert errors[1] < errors[0] / 4 and errors[2] < errors[1] / 4, errors
    assert ferrors[2] < ferrors[0] and ferrors[2] < 1e-3, ferrors


# ----------------------------------------------------------------------------------------
# Other sets: simple, double planet, stepped planet, Ravigneaux
# ----------------------------------------------------------------------------------------


def simple_set() -> GearSet:
    gs = GearSet("simple")
    gs.carrier("c")
    gs.sun("s")
    gs.ring("r")
    gs.planet("p", carrier="c")
    gs.mesh("sp", "s", "p")
    gs.mesh("pr", "p", "r", internal=True)
    return gs


def test_simple_set_willis_ratio():
    gs = simple_set()
    assert gs.degrees_of_freedom() == 2
    r_s, r_r, r_p = S("r_s r_r r_p")
    # carrier held: the ring turns backwards, ratio −z_s/z_r
    assert sp.simplify(gs.speed_ratio("r", "s", fixed="c") + r_s / r_r) == 0
    # ring held: w_c / w_s = z_s / (z_s + z_r) once the ring fits (r_r = r_s + 2 r_p)
    ratio = gs.speed_ratio("c", "s", fixed="r")
    assert sp.simplify(ratio.subs(r_r, r_s + 2 * r_p) - r_s / (r_s + r_s + 2 * r_p)) == 0
    red = gs.reduced(["c", "s"])
    assert red.n_states == 2 and zero(gs.radius_matrix() * red.Q1)


def test_double_planet_set_reverses_the_willis_ratio():
    gs = GearSet("double")
    gs.carrier("c")
    gs.sun("s")
    gs.ring("r")
    gs.planet("p1", carrier="c")
    gs.planet("p2", carrier="c")
    gs.mesh("s1", "s", "p1")
    gs.mesh("p12", "p1", "p2")
    gs.mesh("p2r", "p2", "r", internal=True)
    r_s, r_r = S("r_s r_r")
    assert gs.degrees_of_freedom() == 2
    assert sp.simplify(gs.speed_ratio("r", "s", fixed="c") - r_s / r_r) == 0


def test_double_planets_that_cannot_fit_are_reported():
    gs = GearSet("double")
    for k, v in dict(r_s=0.03, r_p1=0.01, r_p2=0.01, r_r=0.09).items():
        gs.parameter(k, v)
    gs.carrier("c")
    gs.sun("s")
    gs.ring("r")
    gs.planet("p1", carrier="c")
    gs.planet("p2", carrier="c")
    gs.mesh("s1", "s", "p1")
    gs.mesh("p12", "p1", "p2")
    gs.mesh("p2r", "p2", "r", internal=True)
    # axes at 0.04 and 0.08 from the centre cannot be 0.02 apart
    with pytest.raises(pog.GeometryError, match="must fit"):
        gs.model()


def test_stepped_planet_compound_radii():
    gs = GearSet("stepped")
    gs.carrier("c")
    gs.sun("s")
    gs.ring("r")
    gs.planet("p", carrier="c", radii=["r_p1", "r_p2"])
    gs.mesh("sp", "s", "p", radii={"p": "r_p1"})
    gs.mesh("pr", "p", "r", internal=True, radii={"p": "r_p2"})
    r_s, r_r, r_p1, r_p2 = S("r_s r_r r_p1 r_p2")
    assert sp.simplify(gs.speed_ratio("r", "s", fixed="c") + r_s * r_p2 / (r_p1 * r_r)) == 0
    rels = [str(r.relation) for r in gs.geometry()]
    assert "Eq(r_r, r_p1 + r_p2 + r_s)" in rels


def ravigneaux() -> GearSet:
    """Small sun s1 – short planet p1 – long planet p2 – ring; large sun s2 – long planet."""
    gs = GearSet("ravigneaux")
    gs.carrier("c")
    gs.sun("s1")
    gs.sun("s2")
    gs.ring("r")
    gs.planet("p1", carrier="c")
    gs.planet("p2", carrier="c")
    gs.mesh("s1p1", "s1", "p1")
    gs.mesh("p1p2", "p1", "p2")
    gs.mesh("s2p2", "s2", "p2")
    gs.mesh("p2r", "p2", "r", internal=True)
    return gs


def test_ravigneaux_two_dof_and_willis_ratios():
    gs = ravigneaux()
    assert gs.degrees_of_freedom() == 2
    red = gs.reduced(["c", "s1"])
    assert red.n_states == 2
    r_s1, r_s2, r_r = S("r_s1 r_s2 r_r")
    # through the planet pair the ring follows the small sun (+z_s1/z_r) ...
    assert sp.simplify(gs.speed_ratio("r", "s1", fixed="c") - r_s1 / r_r) == 0
    # ... and, as in a simple set, runs against the large sun (−z_s2/z_r)
    assert sp.simplify(gs.speed_ratio("r", "s2", fixed="c") + r_s2 / r_r) == 0
    # locked motion: every body turns with the carrier
    w = red.Q1 * sp.Matrix([1, 1])
    assert zero(w - sp.ones(6, 1))


def test_ravigneaux_geometry_relation():
    rels = [str(r.relation) for r in ravigneaux().geometry()]
    assert "Eq(r_r, 2*r_p2 + r_s2)" in rels


# ----------------------------------------------------------------------------------------
# Mistakes
# ----------------------------------------------------------------------------------------


def test_builder_mistakes():
    gs = simple_set()
    with pytest.raises(pog.ModelError, match="did you mean 'p'"):
        gs.mesh("x", "pp", "s")
    with pytest.raises(pog.ModelError, match="carrier.*no teeth"):
        gs.mesh("x", "c", "s")
    with pytest.raises(pog.ModelError, match="share the central axis"):
        gs.mesh("x", "s", "r")
    with pytest.raises(pog.ModelError, match="internal mesh joins a ring"):
        gs.mesh("x", "p", "s", internal=True)
    with pytest.raises(pog.ModelError, match="needs carrier"):
        gs.body("q", "planet")
    with pytest.raises(pog.ModelError, match="unknown role"):
        gs.body("q", "moon")
    gs.gear("g")
    with pytest.raises(pog.ModelError, match="fixed-axis gear"):
        gs.mesh("x", "p", "g")
    gs.ring("rr", radii=["r_i", "r_o"])
    gs.gear("h")
    with pytest.raises(pog.ModelError, match="several radii"):
        gs.mesh("y", "rr", "h")
    with pytest.raises(pog.ModelError, match="not a radius"):
        gs.mesh("y", "rr", "h", radii={"rr": "r_x"})
    with pytest.raises(pog.ParameterError, match="did you mean"):
        paper_set().set_value("r_cc", 0.1)


def test_direct_form_mistakes():
    with pytest.raises(pog.ModelError, match="4 meshes and 5 bodies"):
        GearSet.from_radius_matrix(PAPER_R, list("cpsra"), ["ps", "pr", "ra", "am"])
    with pytest.raises(pog.ModelError, match="carrier 'x'"):
        GearSet.from_radius_matrix(PAPER_R, list("cpsram"), ["ps", "pr", "ra", "am"],
                                   carriers=["x"])


def test_speed_ratio_needs_two_dof():
    gs = GearSet("pair")
    gs.gear("a")
    gs.gear("b")
    gs.gear("c")
    gs.mesh("ab", "a", "b")
    gs.mesh("bc", "b", "c")
    assert gs.degrees_of_freedom() == 1
    with pytest.raises(pog.ReductionError, match="1 degree"):
        gs.speed_ratio("c", "a", fixed="b")


def test_invalid_names_are_refused_early():
    gs = simple_set()
    with pytest.raises(pog.ModelError, match="invalid mesh name '12'"):
        gs.mesh("12", "p", "s")
    with pytest.raises(pog.ModelError, match="invalid body name"):
        gs.gear("a b")


# ----------------------------------------------------------------------------------------
# Planet sets, ports, input selection, bulk parameters, the geometry opt-out
# ----------------------------------------------------------------------------------------


def planets_by_hand(count: int) -> GearSet:
    """Sun, ring, carrier and ``count`` identical planets added one by one."""
    gs = GearSet("by_hand")
    gs.carrier("c"); gs.sun("s"); gs.ring("r")
    for i in range(1, count + 1):
        gs.planet(f"p{i}", "J_p", carrier="c", radius="r_p", b="b_p", input=False)
    for i in range(1, count + 1):
        gs.mesh(f"sp{i}", f"p{i}", "s", stiffness="K_sp", damping="b_sp")
        gs.mesh(f"pr{i}", f"p{i}", "r", internal=True, stiffness="K_pr", damping="b_pr")
    return gs


def lumped_set(count: int) -> GearSet:
    gs = GearSet("lumped")
    gs.carrier("c"); gs.sun("s"); gs.ring("r")
    gs.planet("p", "J_p", carrier="c", radius="r_p", b="b_p", input=False, count=count)
    gs.mesh("sp1", "p", "s", stiffness="K_sp", damping="b_sp")
    gs.mesh("pr1", "p", "r", internal=True, stiffness="K_pr", damping="b_pr")
    return gs


def test_a_planet_set_of_three_is_three_planets_turning_alike():
    """count=3 is the congruence of three planets added by hand onto their common motion:
    x_hand = T x_count with the three planets at one speed and each of the three contacts of
    a mesh carrying a third of its force; L, A, B are Tᵀ L T, Tᵀ A T, Tᵀ B, and the rigid
    models are the same."""
    hand, lumped = pog.derive(planets_by_hand(3).graph()), lumped_set(3).model()
    # hand: w_c, w_s, w_r, w_p1..3, F_sp1, F_pr1, F_sp2, F_pr2, F_sp3, F_pr3
    # lumped: w_c, w_s, w_r, w_p, F_sp1, F_pr1
    T = sp.zeros(12, 6)
    for i in range(3):
        T[i, i] = 1
        T[3 + i, 3] = 1
        T[6 + 2 * i, 4] = sp.Rational(1, 3)
        T[7 + 2 * i, 5] = sp.Rational(1, 3)
    assert zero(sp.Matrix(lumped.L) - T.T * sp.Matrix(hand.L) * T)
    assert zero(sp.Matrix(lumped.A) - T.T * sp.Matrix(hand.A) * T)
    assert zero(sp.Matrix(lumped.B) - T.T * sp.Matrix(hand.B))
    assert lumped.inputs == hand.inputs == tuple(S("T_c T_s T_r"))   # planets: input=False
    # rigid: the lumped Q1 with the planet row repeated is an exact motion of the three
    # planets (R Q1 = 0) and gives the same L1, A1; all six meshes of the three planets made
    # rigid by hand are statically indeterminate (the load sharing), which count= avoids
    rigid_lumped = lumped_set(3).reduced(keep=["c", "r"])
    P = sp.Matrix([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0, 0, 0, 1],
                   [0, 0, 0, 1]])
    Q1 = P * rigid_lumped.Q1
    by_hand = planets_by_hand(3)
    assert zero(by_hand.radius_matrix() * Q1)
    assert zero(Q1.T * by_hand.J * Q1 - sp.Matrix(rigid_lumped.L))
    assert zero(-Q1.T * by_hand.B_J * Q1 - sp.Matrix(rigid_lumped.A))
    with pytest.raises(pog.ReductionError, match="statically indeterminate"):
        by_hand.reduced(keep=["c", "r"])
    J_p = S("J_p")
    assert lumped_set(3).J[3, 3] == 3 * J_p and lumped_set(3).K[0, 0] == 3 * S("K_sp")


def test_planet_count_mistakes():
    gs = GearSet("bad")
    gs.carrier("c"); gs.sun("s")
    with pytest.raises(pog.ModelError, match="count must be a positive whole number"):
        gs.planet("p", carrier="c", count=0)
    with pytest.raises(pog.ModelError, match="only a planet set has count="):
        gs.gear("g", count=2)
    gs.planet("p1", carrier="c", count=3); gs.planet("p2", carrier="c", count=2)
    with pytest.raises(pog.ModelError, match="differ in number"):
        gs.mesh("pp", "p1", "p2")


def _driveline(gs_graph: pog.Graph, by_ports: bool) -> pog.Model:
    """An engine on the carrier through an elastic shaft, the ring driving a vehicle
    inertia through another: once by the set's ports, once by blocks added at body names."""
    top = pog.Graph("driveline")
    if by_ports:
        engine = pog.Graph("engine")
        engine.add(pog.EffortSource("T", input="T_e"), pog.Inertia("J", "J_e", state="w_e"),
                   pog.Spring("K", "K_e", state="T_sh"), pog.Port("out"))
        engine.chain("T", "J", "K", "out")
        vehicle = pog.Graph("vehicle")
        vehicle.add(pog.Port("in"), pog.Spring("K", "K_v", state="T_ax"),
                    pog.Inertia("J", "J_v", state="w_v"))
        vehicle.chain("in", "K", "J")
        top.include(engine, "eng", shared=["J_e", "K_e", "T_e"])
        top.include(vehicle, "veh", shared=["K_v", "J_v"])
        top.include(gs_graph, "pg", shared=list(gs_graph.parameters))
        top.join("eng.out", "pg.c_shaft")
        top.join("pg.r_shaft", "veh.in")
    else:
        top.include(gs_graph, "pg", shared=list(gs_graph.parameters))
        top.add(pog.EffortSource("eng.T", input="eng.T_e"),
                pog.Inertia("eng.J", "J_e", state="eng.w_e"),
                pog.Spring("eng.K", "K_e", state="eng.T_sh"),
                pog.Spring("veh.K", "K_v", state="veh.T_ax"),
                pog.Inertia("veh.J", "J_v", state="veh.w_v"))
        top.chain("eng.T", "eng.J", "eng.K", "pg.c")
        top.chain("pg.r", "veh.K", "veh.J")
    return pog.derive(top)


def test_ports_join_a_driveline_to_the_set():
    gs = lumped_set(3)
    joined = _driveline(gs.graph(ports={"c": "in", "r": "out"}), by_ports=True)
    by_hand = _driveline(lumped_set(3).graph(), by_ports=False)
    # the ports replace the torque sources of c and r; the rest is the same model
    assert set(by_hand.inputs) - set(joined.inputs) == set(S("pg__T_c pg__T_r"))
    assert set(joined.states) == set(by_hand.states)
    kept = [by_hand.inputs.index(u) for u in joined.inputs]
    order = [by_hand.states.index(x) for x in joined.states]
    for name in "LA":
        assert zero(sp.Matrix(getattr(joined, name)) -
                    sp.Matrix(getattr(by_hand, name)).extract(order, order))
    assert zero(sp.Matrix(joined.B) - sp.Matrix(by_hand.B).extract(order, kept))
    assert joined.power_balance().residual() == 0
    every = gs.graph(ports=True)
    assert sorted(b.name for b in every.blocks if b.role == "port") == [
        "c_shaft", "p_shaft", "r_shaft", "s_shaft"]
    assert not [b for b in every.blocks if b.role == "source"]
    with pytest.raises(pog.OpenPortError, match="'c_shaft' is still open"):
        pog.derive(every)
    with pytest.raises(pog.ModelError, match="'x' is not a body"):
        gs.graph(ports=["x"])
    with pytest.raises(pog.ModelError, match="oriented 'up'"):
        gs.graph(ports={"c": "up"})


def test_from_radius_matrix_selects_the_torque_inputs():
    gs = GearSet.from_radius_matrix([["-r_p - r_s", "r_s", 0, "r_p"],
                                     ["r_r - r_p", 0, "-r_r", "r_p"]],
                                    ["c", "s", "r", "p"], ["sp", "pr"], carriers=["c"],
                                    inputs=["c", "r"])
    assert gs.model().inputs == tuple(S("T_c T_r"))
    with pytest.raises(pog.ModelError, match="inputs: 'q' is not one of the bodies"):
        GearSet.from_radius_matrix([[1, -1]], ["a", "b"], ["ab"], inputs=["q"])


def test_declare_takes_many_parameters_in_one_call():
    gs = GearSet("p", parameters=dict(r_s="4.2 cm"))
    syms = gs.declare(J_c=0.047, J_p=0.63e-3, unit="kg m^2")
    gs.declare({"r_p": "3.4 cm"})
    assert syms == {"J_c": S("J_c"), "J_p": S("J_p")}
    assert gs.parameters["J_c"].unit == "kg m^2" and gs.parameters["r_p"].value == 0.034
    assert gs.parameters["r_s"].value == pytest.approx(0.042)
    with pytest.raises(pog.ParameterError, match="declared twice"):
        gs.declare(J_c=1.0)


def test_printed_geometry_builds_on_request_and_reports_its_residual():
    gs = paper_set("7.5 cm", check=False)
    model = gs.model()
    assert "geometry not consistent (built anyway)" in model.history[-1]
    assert "residual -0.1 cm" in model.history[-1]
    res = gs.residuals()
    assert res["r_c = r_p + r_s"] == pytest.approx(-1e-3)
    assert res["r_r1 = 2*r_p + r_s"] == 0.0
    assert all(v == 0.0 for v in paper_set("7.6 cm").residuals().values())
    assert not any("geometry" in h for h in paper_set("7.6 cm").model().history)
