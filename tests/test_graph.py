"""Graph building and validation: every error names its culprit and says what is valid."""

from __future__ import annotations

import pytest
import sympy as sp

import pog
from canned import dc_motor, two_inertia_shaft


def test_networkx_graph_is_reachable():
    g = dc_motor()
    assert g.nx.number_of_nodes() == 7
    assert g.nx.has_edge("La", "Kt")
    assert g.nx.edges["La", "Kt"]["section"].name == "La->Kt"
    assert isinstance(g.nx.nodes["J"]["block"], pog.Inertia)


def test_duplicate_node_name():
    g = pog.Graph()
    g.add(pog.Inertia("J", "J_1"))
    with pytest.raises(pog.DuplicateNameError, match="'J' already exists"):
        g.add(pog.Inertia("J", "J_2"))


def test_duplicate_variable_and_parameter_names():
    g = pog.Graph()
    g.add(pog.Inertia("J1", "J_1", state="w"))
    with pytest.raises(pog.DuplicateNameError, match="'w'.*'J1'"):
        g.add(pog.Inertia("J2", "J_2", state="w"))
    g.parameter("b", 1.0)
    with pytest.raises(pog.DuplicateNameError, match="parameter 'b'"):
        g.parameter("b", 2.0)


def test_dangling_section_names_missing_node():
    g = pog.Graph()
    g.add(pog.Inertia("J", "J_1"))
    with pytest.raises(pog.DanglingSectionError, match="'Jx' does not exist.*did you mean 'J'"):
        g.connect("J", "Jx")


def test_connection_block_without_out_section():
    g = pog.Graph()
    g.add(pog.Inertia("J", "J_1"), pog.Transformer("n", 2))
    g.connect("J", "n")
    with pytest.raises(pog.DanglingSectionError, match="'n' has no section leaving it"):
        pog.derive(g)


def test_doubly_connected_section():
    g = pog.Graph()
    g.add(pog.Inertia("J", "J_1"), pog.Damper("b", "b"))
    g.connect("J", "b")
    with pytest.raises(pog.DoubleConnectionError, match="'b' and 'J' are already joined"):
        g.connect("b", "J")
    with pytest.raises(pog.DoubleConnectionError, match="itself"):
        g.connect("J", "J")


def _matrices(m):
    return [sp.Matrix(getattr(m, k)) for k in "LABCD"]


def test_source_on_two_sections_is_a_unit_junction():
    """A source may drive several sections: the model equals the one with a unit
    transformer between the source and those sections (the idiom it replaces), and the
    source's conjugate output is the sum of what both send back."""
    def quarter_car(unit_branch: bool):
        g = pog.Graph("tyre")
        g.add(pog.FlowSource("road", input="v_r"), pog.Mass("mu", "m_u", state="v_u"),
              pog.Spring("Kt", "k_t", state="F_t"), pog.Damper("ct", "c_t"))
        if unit_branch:
            g.add(pog.Transformer("one", 1))
            g.connect("road", "one")
            g.parallel("one", "mu", "Kt", "ct")
        else:
            g.parallel("road", "mu", "Kt", "ct")
        return pog.derive(g)

    direct, idiom = quarter_car(False), quarter_car(True)
    assert _matrices(direct) == _matrices(idiom)
    v_u, F_t, v_r, c_t = sp.symbols("v_u F_t v_r c_t")
    y = sp.Matrix(direct.C) * sp.Matrix([v_u, F_t]) + sp.Matrix(direct.D) * sp.Matrix([v_r])
    assert sp.expand(y[0] - (F_t + c_t * (v_r - v_u))) == 0   # tyre force: spring + damper
    assert direct.power_balance().residual() == 0


def test_effort_source_on_two_stores_supplies_both():
    g = pog.Graph()
    g.add(pog.EffortSource("V", input="V_in"), pog.Inductor("L1", "L_1", state="I_1"),
          pog.Inductor("L2", "L_2", state="I_2"))
    g.connect("V", "L1")
    g.connect("V", "L2")
    m = pog.derive(g)
    I_1, I_2, V_in = sp.symbols("I_1 I_2 V_in")
    assert sp.Matrix(m.B) == sp.Matrix([[1], [1]])
    assert m.supply["V"] == V_in * I_1 + V_in * I_2


def test_flow_source_on_two_sections_still_checks_kinds():
    g = pog.Graph()
    g.add(pog.FlowSource("v", input="v_in"), pog.Spring("K", "k", state="F"),
          pog.Mass("M", "m", state="w"))
    g.connect("v", "K")
    g.connect("v", "M")            # a velocity imposed on a mass: dependent
    with pytest.raises(pog.DependentStatesError, match="'v' and storage 'M'"):
        pog.derive(g)


def test_port_takes_one_section():
    g = pog.Graph()
    g.add(pog.Port("p"), pog.Inertia("J1", "J_1"), pog.Inertia("J2", "J_2"))
    g.connect("p", "J1")
    with pytest.raises(pog.DoubleConnectionError, match="port 'p' already has its section"):
        g.connect("p", "J2")


def test_parallel_is_a_kelvin_voigt_element():
    g = pog.Graph()
    g.add(pog.EffortSource("F", input="F_in"), pog.Mass("M", "m", state="v"))
    g.connect("F", "M")
    g.add(pog.Mass("M2", "m_2", state="v_2"))
    sections = g.parallel("M", "M2", pog.Spring("K", "k", state="F_K"), pog.Damper("d", "d"))
    assert [(s.src, s.dst) for s in sections] == [("M", "K"), ("K", "M2"), ("M", "d"),
                                                  ("d", "M2")]
    m = pog.derive(g)
    v, v_2, F_K, k, d = sp.symbols("v v_2 F_K k d")
    assert m.states == (v, v_2, F_K)
    assert sp.Matrix(m.L) == sp.diag(sp.Symbol("m"), sp.Symbol("m_2"), 1 / k)
    # the spring's skew pair and the damper's −d g gᵀ on the relative velocity v − v_2
    assert sp.Matrix(m.A) == sp.Matrix([[-d, d, -1], [d, -d, 1], [1, -1, 0]])
    with pytest.raises(pog.ModelError, match="at least one block"):
        g.parallel("M", "M2")


def test_conductor_reads_as_a_conductance():
    """Conductor(G) across a capacitor is the same model as Resistor("1/R") there."""
    def rc(load):
        g = pog.Graph("rc")
        g.add(pog.EffortSource("I", input="I_in"), pog.Inductor("L", "L_s", state="I_L"),
              pog.Capacitor("C", "C_1", state="V_C"), load)
        g.chain("I", "L", "C", "load")
        return pog.derive(g)

    conductor = rc(pog.Conductor("load", "1/R_load"))
    resistor = rc(pog.Resistor("load", "1/R_load"))
    assert _matrices(conductor) == _matrices(resistor)
    V_C, R_load = sp.symbols("V_C R_load")
    assert conductor.dissipation["load"] == V_C**2 / R_load


def test_conductor_between_currents_is_refused():
    g = pog.Graph()
    g.add(pog.EffortSource("V", input="V_in"), pog.Inductor("L", "L_s", state="I"),
          pog.Conductor("G", "G_1"))
    g.chain("V", "L", "G")
    with pytest.raises(pog.CoefficientError,
                       match="conductor 'G' receives a flow .*acts on an effort") as err:
        pog.derive(g)
    assert err.value.where == "G" and "Resistor(name, R)" in err.value.hint


def test_open_port_at_derivation():
    g = pog.Graph()
    g.add(pog.Inertia("J", "J_1"), pog.Port("shaft"))
    g.connect("J", "shaft")
    with pytest.raises(pog.OpenPortError, match="port 'shaft' is still open"):
        pog.derive(g)


def test_dependent_states_through_a_gear():
    g = pog.Graph()
    g.add(pog.Inertia("J1", "J_1"), pog.Transformer("n", "n"), pog.Inertia("J2", "J_2"))
    g.chain("J1", "n", "J2")
    with pytest.raises(pog.DependentStatesError, match="'J1'.*'J2'.*flow.*reduce") as e:
        pog.derive(g)
    assert "J1" in e.value.where and "J2" in e.value.where


def test_dependent_states_direct_capacitors():
    g = pog.Graph()
    g.add(pog.Capacitor("C1", "C_1"), pog.Capacitor("C2", "C_2"))
    g.connect("C1", "C2")
    with pytest.raises(pog.DependentStatesError, match="effort"):
        pog.derive(g)


def test_flow_source_on_an_inertia_is_dependent():
    g = pog.Graph()
    g.add(pog.FlowSource("w0"), pog.Inertia("J", "J_1"))
    g.connect("w0", "J")
    with pytest.raises(pog.DependentStatesError, match="source 'w0'"):
        pog.derive(g)


def test_gyrator_allows_same_kind():
    g = pog.Graph()
    g.add(pog.Inductor("L1", "L_1"), pog.Gyrator("G", "g"), pog.Inductor("L2", "L_2"))
    g.chain("L1", "G", "L2")
    assert pog.derive(g).n_states == 2


def test_algebraic_loop_between_static_blocks():
    g = pog.Graph()
    g.add(pog.EffortSource("V"), pog.Resistor("R1", "R_1"), pog.Resistor("R2", "R_2"),
          pog.Capacitor("C", "C"))
    g.chain("V", "R1", "R2", "C")
    with pytest.raises(pog.AlgebraicLoopError, match="'R1' and 'R2'.*merge"):
        pog.derive(g)


def test_loop_of_connection_blocks():
    g = pog.Graph()
    g.add(pog.Inertia("J", "J_1"), pog.Transformer("a", 2), pog.Transformer("b", 3),
          pog.Transformer("c", 4), pog.Spring("K", "K"))
    g.chain("J", "a", "b", "K")
    g.chain("a", "c")
    g.connect("c", "b")
    with pytest.raises(pog.AlgebraicLoopError, match="connection blocks"):
        pog.derive(g)


def test_dimension_mismatch_of_matrix_gain():
    g = pog.Graph()
    g.add(pog.Inertia("J", "J_1"), pog.Transformer("R", [[1, 2, 3], [4, 5, 6]]),
          pog.Spring("K", "K"))
    g.chain("J", "R", "K")
    with pytest.raises(pog.DimensionError, match="'J' sends 1 variable.*'R' takes 3"):
        pog.derive(g)


def test_dimension_mismatch_of_state_names():
    with pytest.raises(pog.DimensionError, match="2×2.*1 states"):
        pog.Inertia("J", sp.diag(1, 2), state="w")


@pytest.mark.parametrize("coef, match", [(0, "zero"), (-2, "not positive"),
                                         ("-J_1", "not positive")])
def test_bad_energy_coefficient(coef, match):
    g = pog.Graph()
    g.add(pog.EffortSource("T"), pog.Inertia("J", coef))
    g.connect("T", "J")
    with pytest.raises(pog.CoefficientError, match=f"'J'.*{match}"):
        pog.derive(g)


def test_non_symmetric_energy_coefficient():
    g = pog.Graph()
    g.add(pog.Storage("S", [[1, 2], [3, 4]], kind=pog.FLOW))
    with pytest.raises(pog.CoefficientError, match="'S'.*not symmetric"):
        pog.derive(g)


def test_negative_value_of_a_symbolic_coefficient():
    g = pog.Graph()
    g.parameter("J_1", -0.2)
    g.add(pog.EffortSource("T"), pog.Inertia("J", "J_1"))
    g.connect("T", "J")
    with pytest.raises(pog.CoefficientError, match="'J'.*given values.*J_1"):
        pog.derive(g)


def test_zero_stiffness():
    with pytest.raises(pog.CoefficientError, match="stiffness is zero"):
        pog.Spring("K", 0)


def test_invalid_names_and_kinds():
    with pytest.raises(pog.ModelError, match="invalid node name"):
        pog.Inertia("1J", "J")
    with pytest.raises(pog.ModelError, match="reserved for time"):
        pog.Inertia("t", "J")
    with pytest.raises(pog.ModelError, match="'flow'"):
        pog.Storage("S", 1, kind="pressure")


def test_unsafe_expression_is_rejected():
    with pytest.raises(pog.ExpressionError, match="column"):
        pog.Inertia("J", "__import__('os').system('true')")
    with pytest.raises(pog.ExpressionError, match="exponent"):
        pog.Damper("b", "9**9**9")


def test_unknown_unit_in_parameter():
    g = pog.Graph()
    with pytest.raises(pog.UnitError, match="furlong"):
        g.parameter("x", "3 furlong")


def test_port_join_orientation():
    a = pog.Graph("a")
    a.add(pog.Inertia("J", "J_1"), pog.Port("p"))
    a.connect("J", "p")
    b = pog.Graph("b")
    b.add(pog.Spring("K", "K"), pog.Port("q"))
    b.connect("K", "q")   # power leaves b through q as well: both out
    top = pog.Graph()
    top.include(a, "a")
    top.include(b, "b")
    with pytest.raises(pog.OrientationError, match="out of its graph at both ports"):
        top.join("a.p", "b.q")


def test_static_block_between_different_kinds():
    g = pog.Graph()
    g.add(pog.Inertia("J", "J_1"), pog.Damper("d", "d"), pog.Spring("K", "K"))
    g.chain("J", "d", "K")
    with pytest.raises(pog.DependentStatesError, match="'d' receives both"):
        pog.derive(g)


def test_copy_is_independent():
    g = two_inertia_shaft()
    h = g.copy()
    h.add(pog.Damper("extra", "c"))
    h.connect("J1", "extra")
    assert "extra" not in g and "extra" in h


@pytest.mark.parametrize("coef, value", [("-b_1", None), ("b_1", -0.5), (-2, None)])
def test_negative_dissipation_is_an_error(coef, value):
    """A static block with β < 0 would be an active element in disguise."""
    g = pog.Graph()
    g.parameter("b_1", value)
    g.add(pog.EffortSource("T"), pog.Inertia("J", "J_1"), pog.Damper("d", coef))
    g.chain("T", "J", "d")
    with pytest.raises(pog.CoefficientError, match="'d'.*negative"):
        pog.derive(g)
