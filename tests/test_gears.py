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
