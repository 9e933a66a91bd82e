"""Finding a compiled model by its source (pog.compile.ModelSource): the key changes with
every change of structure and not with a run-time value, and a hit, which derives nothing,
runs exactly as the derived model does."""

import numpy as np
import pytest

import pog
from pog.blocks import PI, ClosedLoop, Expression, Lookup1D, Lookup2D, TimeTable
from pog.compile import ModelSource


def shaft(*, K="K", J2="J_2", edge=True, unit="", tv=False, b_value=0.05):
    g = pog.Graph("shaft")
    for name, value in dict(J_1=0.1, J_2=0.4, K=1e4, b=b_value).items():
        g.parameter(name, value, unit=unit if name == "b" else None,
                    time_varying=tv and name == "b")
    g.add(pog.EffortSource("T", input="T_m"), pog.Inertia("J1", "J_1", state="omega_1"),
          pog.Spring("Ks", K, state="T_s"), pog.Inertia("J2", J2, state="omega_2"),
          pog.Damper("friction", "b"))
    g.chain("T", "J1", "Ks", "J2")
    if edge:
        g.connect("J2", "friction")
    else:
        g.connect("J1", "friction")
    return g


def loop_of(source, *, K_P=2.0, times=(0.0, 1.0), values=(1.0, 2.0), measured="omega_1",
            interpolation="previous"):
    loop = ClosedLoop(source, name="shaft_loop")
    loop.add(TimeTable("w_ref", list(times), list(values), interpolation=interpolation),
             PI("pi", "w_ref", measured, K_P=K_P, K_I=0.5))
    loop.drive("T_m", "pi")
    return loop


def key(g, **kw):
    return loop_of(ModelSource(g), **kw).compile_source()[0]


def test_graph_fingerprint_follows_structure_not_values():
    base = shaft().fingerprint()
    assert shaft().fingerprint() == base  # built again: the same
    assert shaft(b_value=0.3).fingerprint() == base  # a value is run-time data
    changed = {"node": shaft(K="2*K").fingerprint(),  # a coefficient
               "name": shaft(J2="J_1").fingerprint(),  # which parameter a block reads
               "edge": shaft(edge=False).fingerprint(),  # where the damper sits
               "unit": shaft(unit="N*m*s/rad").fingerprint(),  # a parameter's declaration
               "time-varying": shaft(tv=True).fingerprint()}
    assert base not in changed.values()
    assert len(set(changed.values())) == len(changed)


def test_graph_fingerprint_sees_a_node_type():
    g, h = shaft(), shaft()
    h.nx.nodes["friction"]["block"] = pog.Resistor("friction", "b")
    assert g.fingerprint() != h.fingerprint()


def test_loop_key_follows_blocks_not_run_time_values():
    base = key(shaft())
    # a PI gain is a parameter, a time table's breakpoints are run-time data (a schedule)
    assert key(shaft(), K_P=7.0) == base
    assert key(shaft(), times=(0.0, 3.0), values=(5.0, 1.0)) == base
    assert key(shaft(), times=(0.0, 1.0, 2.0), values=(1.0, 2.0, 3.0)) == base
    assert key(shaft(b_value=1.0)) == base
    # which signal the PI measures, how the table interpolates, the plant
    others = [key(shaft(), measured="omega_2"), key(shaft(), interpolation="linear"),
              key(shaft(K="2*K"))]
    assert base not in others and len(set(others)) == 3
    # the recipe of the build, and the code that builds
    assert ModelSource(shaft(), recipe=("a",)).source_key() != \
        ModelSource(shaft(), recipe=("b",)).source_key()


def _formula_key(formula, inputs=None, block="lim"):
    loop = loop_of(ModelSource(shaft()))
    loop.add(Expression(block, inputs or {"w": "omega_1", "v": "omega_2"}, formula))
    return loop.compile_source()[0]


def test_loop_key_follows_a_formula_not_its_spacing():
    """An ``Expression`` enters the key by its text's normal form (unparsed): a change
    that may change its equation changes the key, spacing and redundant parentheses do
    not."""
    base = _formula_key("K*w - b*v")
    assert _formula_key(" (K * w) - b*v ") == base
    others = [_formula_key("K*w - b*v + 0"), _formula_key("K*v - b*w"),
              _formula_key("K*w - b*v", {"w": "omega_2", "v": "omega_1"}),  # other wiring
              _formula_key("K*w - b*v", {"v": "omega_1", "w": "omega_2"}),  # other order
              _formula_key("K*w - J_1*v"), _formula_key("K*w - b*v", block="lim2")]
    assert base not in others and len(set(others)) == len(others)


def _table_key(x=(0.0, 1.0, 2.0), y=(0.0, 3.0, 1.0), extrapolation="clamp",
               grid=((0.0, 1.0), (0.0, 2.0, 4.0)), z=((1.0, 2.0, 3.0), (4.0, 5.0, 6.0))):
    loop = loop_of(ModelSource(shaft()))
    loop.add(Lookup1D("tab", "omega_1", list(x), list(y), extrapolation=extrapolation),
             Lookup2D("map", ["omega_1", "tab"], list(grid[0]), list(grid[1]), z))
    return loop.compile_source()


def test_loop_key_follows_a_tables_breakpoints_not_its_values():
    """A lookup table's breakpoints and extrapolation are structure (they place the
    branches), its values run-time parameters: in the numbers, not in the key."""
    base, numbers = _table_key()
    other_values, other_numbers = _table_key(y=(1.0, -2.0, 5.0), z=((0, 0, 0), (9, 9, 9)))
    assert other_values == base
    assert numbers["parameters"]["tab.y1"] == 3.0
    assert other_numbers["parameters"]["tab.y1"] == -2.0
    assert other_numbers["parameters"]["map.z1_2"] == 9.0
    others = [_table_key(x=(0.0, 1.5, 2.0))[0], _table_key(extrapolation="linear")[0],
              _table_key(grid=((0.0, 1.0), (0.0, 2.5, 4.0)))[0],
              _table_key(x=(0.0, 1.0, 2.0, 3.0), y=(0.0, 3.0, 1.0, 1.0))[0]]
    assert base not in others and len(set(others)) == len(others)


def test_graph_fingerprint_follows_a_matrix_coefficient():
    """A vector store's coefficient matrix is read entry by entry: which entry holds which
    parameter is structure."""
    import sympy as sp

    def two_mass(L):
        g = pog.Graph("pair")
        g.parameter("a", 1.0)
        g.parameter("c", 0.5)
        g.add(pog.EffortSource("T", input=["T_1", "T_2"]),
              pog.Inertia("J", sp.Matrix(L), state=["w_1", "w_2"]))
        g.connect("T", "J")
        return g.fingerprint()

    a, c = sp.symbols("a c")
    base = two_mass([[a, c], [c, a]])
    assert two_mass([[a, c], [c, a]]) == base
    others = [two_mass([[c, a], [a, c]]), two_mass([[a, 0], [0, a]]),
              two_mass([[a, c], [c, 2 * a]])]
    assert base not in others and len(set(others)) == len(others)


def test_a_formula_naming_an_unknown_parameter_has_no_source_key():
    """As its equations would: the full build then reports it by the block's name."""
    loop = loop_of(ModelSource(shaft()))
    loop.add(Expression("lim", {"w": "omega_1"}, "K_unknown*w"))
    assert loop.compile_source() is None
    with pytest.raises(pog.SignalError, match="lim.*K_unknown"):
        loop.to_spec()


def _reduced(g):
    return pog.reduce_rigid(pog.derive(g), ["Ks"], keep=["omega_1"])


def test_a_hit_derives_nothing_and_runs_as_the_derived_model(tmp_path):
    # first: no record, the model is derived and compiled, the record written
    first = ModelSource(shaft(), _reduced)
    a = pog.compile_model(loop_of(first), backend="numpy", cache_dir=tmp_path)
    assert first._model is not None
    assert list(tmp_path.glob("*.source.json"))
    # new values for a plant parameter, the gain and the table: found without deriving
    g = shaft()
    g.set_value("b", 0.2)
    second = ModelSource(g, _reduced)
    loop = loop_of(second, K_P=3.0, times=(0.0, 0.5), values=(2.0, 1.0))
    b = pog.compile_model(loop, backend="numpy", cache_dir=tmp_path)
    assert second._model is None and b.cache_hit
    # the reference: the same loop on the derived plant, compiled by its structure
    ref = pog.compile_model(loop_of(_reduced(g), K_P=3.0, times=(0.0, 0.5), values=(2.0, 1.0)),
                            backend="numpy", cache_dir=tmp_path / "ref")
    for k in ("parameter_names", "parameter_defaults", "runtime_names", "runtime_defaults",
              "discrete", "state_names", "output_names"):
        assert b.meta[k] == ref.meta[k], k
    rb = pog.simulate(b, (0.0, 1.0), dt_out=0.01)
    rr = pog.simulate(ref, (0.0, 1.0), dt_out=0.01)
    assert np.allclose(rb["omega_1"], rr["omega_1"], rtol=1e-12, atol=1e-12)
    assert abs(rb["omega_1"][-1] - rb["omega_1"][0]) > 0.1  # it did move


def test_a_changed_structure_is_never_a_hit(tmp_path):
    pog.compile_model(loop_of(ModelSource(shaft(), _reduced)), backend="numpy",
                      cache_dir=tmp_path)
    other = ModelSource(shaft(J2="J_1"), _reduced)
    cm = pog.compile_model(loop_of(other), backend="numpy", cache_dir=tmp_path)
    assert other._model is not None  # derived: its key is another
    assert cm.meta["key"] != pog.compile_model(
        loop_of(ModelSource(shaft(), _reduced)), backend="numpy",
        cache_dir=tmp_path).meta["key"]


def test_a_record_pointing_at_a_missing_entry_derives(tmp_path):
    src = ModelSource(shaft(), _reduced)
    cm = pog.compile_model(loop_of(src), backend="numpy", cache_dir=tmp_path)
    (tmp_path / f"{cm.meta['key']}.json").unlink()
    again = ModelSource(shaft(), _reduced)
    cm2 = pog.compile_model(loop_of(again), backend="numpy", cache_dir=tmp_path)
    assert again._model is not None and cm2.meta["key"] == cm.meta["key"]


def test_a_source_stands_in_for_its_model():
    src = ModelSource(shaft(), _reduced)
    ref = _reduced(shaft())
    assert src._model is None
    assert src.L == ref.L and src.A == ref.A and src.states == ref.states
    assert src._model is not None


def test_model_source_alone_compiles_with_its_values(tmp_path):
    pog.compile_model(ModelSource(shaft()), backend="numpy", cache_dir=tmp_path)
    g = shaft(b_value=0.7)
    src = ModelSource(g)
    cm = pog.compile_model(src, backend="numpy", cache_dir=tmp_path)
    assert src._model is None
    assert dict(zip(cm.parameter_names, cm.parameter_vector()))["b"] == pytest.approx(0.7)


def test_a_hit_still_refuses_a_value_the_derivation_refuses(tmp_path):
    pog.compile_model(loop_of(ModelSource(shaft(), _reduced)), backend="numpy",
                      cache_dir=tmp_path)
    g = shaft()
    g.set_value("J_2", -0.4)
    with pytest.raises(pog.CoefficientError, match="J2"):
        pog.compile_model(loop_of(ModelSource(g, _reduced)), backend="numpy",
                          cache_dir=tmp_path)


def _with_other_value(g):
    """A build that gives the implicit J_x another value than the source says."""
    import dataclasses

    m = pog.derive(g)
    params = dict(m.parameters)
    params["J_x"] = dataclasses.replace(params["J_x"], value=2.0)
    return dataclasses.replace(m, parameters=params)


def test_numbers_that_disagree_with_the_derivation_are_never_recorded(tmp_path):
    src = ModelSource(shaft(J2="J_x"), _with_other_value, values={"J_x": 1.0})
    with pytest.warns(pog.compile.CompileWarning, match="do not match its derivation"):
        cm = pog.compile_model(src, backend="numpy", cache_dir=tmp_path)
    assert dict(zip(cm.parameter_names, cm.parameter_vector()))["J_x"] == 2.0
    assert not list(tmp_path.glob("*.source.json"))


class MyInertia(pog.Inertia):
    """A block type of the user's own: the file defining it is part of the key."""


def test_a_users_block_type_brings_its_code_into_the_key():
    g, h = shaft(), shaft()
    h.nx.nodes["J2"]["block"] = MyInertia("J2", "J_2", state="omega_2")
    assert g.fingerprint() != h.fingerprint()


def test_hewl_key_follows_variant_and_loss_model_not_values():
    from hewl.control import closed_loop
    from hewl.cycle import load_cycle
    from hewl.params import defaults
    from hewl.plant import plant_source
    from hewl.simulation import strategy_from

    cyc = load_cycle("paper", empty_mass=14.4e3)

    def hewl_key(kind="elastic", **over):
        v = defaults()
        v.update(over)
        return closed_loop(plant_source(kind, v), cyc, v, strategy_from(v)).compile_source()[0]

    base = hewl_key()
    # a plant parameter, a controller gain, a threshold: run-time values
    assert hewl_key(**{"st.C_s": 45.0, "K_P_ice": 3.0, "V_s_up": 715.0}) == base
    # the loss model is on by default: switching it off changes the plant graph
    assert len({base, hewl_key("rigid"), hewl_key(loss_model=0.0)}) == 3
