"""Dimensions of values with units: every value written with a unit (a model file, an
include's ``set``, ``pog --set``, ``hewl --set``, the Python graph API, a cycle header) must
have the dimension of its parameter's declared unit, else a located UnitError naming both.

The rule (``pog.units``): the seven SI exponents agree; the radian counts as 1 (rpm, rad/s
and 1/s are angular speeds); the hertz counts cycles and is never taken for an angle.
"""

from __future__ import annotations

import io
import math
import os
import pathlib
import subprocess
import sys

import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

import pog
from pog.cli import main
from pog.io import loads_model
from pog.units import (check_unit, dimension, parse_quantity, same_dimension, to_si,
                       unit_factor)

ROOT = pathlib.Path(__file__).resolve().parent.parent


# ----------------------------------------------------------------------------------------
# pog.units: the dimension of a unit and the rule
# ----------------------------------------------------------------------------------------

SAME = [
    ("rpm", "rad/s"), ("1/s", "rad/s"), ("Hz", "1/s"), ("Hz", "kHz"), ("N m", "N m/rad"),
    ("Nm", "J"), ("kWh", "J"), ("Wh", "N m"), ("mAh", "C"), ("A s", "Ah"), ("N m s/rad", "kg m^2/s"),
    ("kg m^2", "N m s^2/rad"), ("V s/rad", "N m/A"), ("Ohm", "V/A"), ("\u03a9", "mOhm"),
    ("km/h", "m/s"), ("g/kWh", "kg/J"), ("L", "m^3"), ("bar", "Pa"), ("%", ""), ("%", "1"),
    ("rad", ""), ("deg", "1"), ("rev", "rad"), ("F", "A s/V"), ("H", "V s/A"), ("S", "1/Ohm"),
    ("m*s**-2", "m/s/s"), ("h", "s"), ("min", "ms"), ("t", "kg"),
]
DIFFERENT = [
    ("km", "s"), ("V", "F"), ("H", "Ohm"), ("h", "H"), ("Hz", "rad/s"), ("rpm", "Hz"),
    ("rad/s", "kHz"), ("rev/s", "Hz"), ("m", ""), ("N", "N m"), ("W", "J"), ("Wh", "W"),
    ("Ah", "A"), ("mm", "Nm"), ("nm", "Nm"), ("kg m^2", "kg m"), ("Hz", ""), ("V", "1"),
]


@pytest.mark.parametrize(("a", "b"), SAME)
def test_units_of_one_dimension(a: str, b: str) -> None:
    assert same_dimension(a, b) and same_dimension(b, a)
    check_unit(a, b, name="x")


@pytest.mark.parametrize(("a", "b"), DIFFERENT)
def test_units_of_different_dimensions(a: str, b: str) -> None:
    assert not same_dimension(a, b) and not same_dimension(b, a)
    with pytest.raises(pog.UnitError) as info:
        check_unit(a, b, name="x", value=f"2 {a}", where="--set x")
    err = info.value
    # both dimensions are named, and the hint says what x takes
    assert str(dimension(a)) in err.message and str(dimension(b)) in err.message
    assert err.message.startswith(f'--set x: "2 {a}" is ') and err.where == "--set x"
    assert err.hint and "x" in err.hint


def test_named_dimensions_read_as_written() -> None:
    assert str(dimension("km")) == "a length (m)"
    assert str(dimension("min")) == "a time (s)"
    assert str(dimension("uF")) == "a capacitance (F)"
    assert str(dimension("rpm")) == "an angular speed (rad/s)"
    assert str(dimension("kHz")) == "a frequency (Hz)"
    assert str(dimension("%")) == "dimensionless (1)"
    assert str(dimension("N m s/rad")) == "a rotational damping (N m s/rad)"
    assert str(dimension("kWh")) == "a torque or an energy (N m)"
    # a dimension without a name is given in SI base units
    assert str(dimension("V/A^2")) == "a quantity (kg m^2 s^-3 A^-3)"


def test_percent_and_compound_units_convert() -> None:
    assert to_si("92 %", expect="") == pytest.approx(0.92)
    assert to_si("92%", expect="1") == pytest.approx(0.92)
    assert to_si("2.5 Ah", expect="C") == pytest.approx(9000.0)
    assert to_si("40 mAh") == pytest.approx(144.0)
    assert to_si("1 kWh", expect="J") == pytest.approx(3.6e6)
    assert to_si("1306 rpm", expect="rad/s") == pytest.approx(1306 * 2 * math.pi / 60)
    assert to_si("30 deg", expect="") == pytest.approx(math.pi / 6)
    # a plain number is SI and takes no check, whatever the declared unit
    assert to_si("20", expect="s") == 20.0 and to_si(20, expect="F") == 20.0


def test_hz_and_angular_speed_never_mix() -> None:
    with pytest.raises(pog.UnitError, match=r"frequency \(Hz\), but w is an angular speed") as info:
        to_si("50 Hz", expect="rad/s", name="w", where="--set w")
    assert "2π" in info.value.hint and "rpm" in info.value.hint
    with pytest.raises(pog.UnitError, match=r"angular speed \(rad/s\), but f is a frequency"):
        to_si("3000 rpm", expect="Hz", name="f")


def test_an_unknown_declared_unit_is_named() -> None:
    with pytest.raises(pog.UnitError, match="'furlong'"):
        to_si("2 m", expect="furlong")


# The units pog knows with the prefixes each takes (an unprefixed name as well).
_PREFIXED = [(p, u) for u in ("m", "s", "g", "A", "N", "J", "W", "V", "F", "H", "Ohm", "Hz",
                              "Pa", "Wh", "Ah", "C", "S", "rad", "L", "bar", "mol")
             for p in ("", "p", "n", "u", "\u00b5", "m", "k", "M", "G")]
_UNITS = ["m", "s", "kg", "g", "t", "A", "N", "Nm", "J", "W", "V", "F", "H", "S", "C", "Ohm",
          "Pa", "bar", "L", "min", "h", "Wh", "Ah", "rad", "rev", "rpm", "deg", "%", "K", "mol"]


@given(st.sampled_from(_PREFIXED), st.integers(-3, 3),
       st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False))
def test_a_prefix_changes_the_factor_never_the_dimension(pu, k: int, x: float) -> None:
    prefix, unit = pu
    written = f"{prefix}{unit}^{k}"
    assert dimension(written) == dimension(unit) ** k
    # the value converts to SI and passes the check against its own unprefixed unit
    value = to_si(f"{x!r} {written}", expect=f"{unit}^{k}", name="x")
    assert value == pytest.approx(x * unit_factor(written), rel=1e-12, abs=1e-300)


@given(st.lists(st.tuples(st.sampled_from(_UNITS), st.integers(-2, 2)), min_size=1, max_size=4),
       st.lists(st.sampled_from(_UNITS), max_size=2))
def test_the_si_base_form_has_the_dimension_and_factor_one(num, den) -> None:
    """unit → SI base units: the same dimension, and the factor of the base form is 1."""
    unit = " ".join(f"{u}^{k}" for u, k in num) + "".join(f"/{u}" for u in den)
    d = dimension(unit)
    assume(max(map(abs, d.exponents)) <= 12)  # the largest power a unit may be written with
    base = d.base_form
    assert dimension(base) == d and unit_factor(base) == 1.0
    assert same_dimension(unit, base)
    # a product's dimension is the product of the dimensions
    product = dimension(num[0][0]) ** num[0][1]
    for u, k in num[1:]:
        product = product * dimension(u) ** k
    for u in den:
        product = product * dimension(u) ** -1
    assert product == d


# ----------------------------------------------------------------------------------------
# The graph API and model files
# ----------------------------------------------------------------------------------------

def test_set_value_checks_the_declared_dimension() -> None:
    g = pog.Graph("m")
    g.parameter("R_a", "0.5 Ohm")
    g.parameter("w", 100.0, unit="rad/s")
    g.parameter("k", 3.0)  # declared without a unit: takes any
    with pytest.raises(pog.UnitError) as info:
        g.set_value("R_a", "2 H")
    assert info.value.message == ("parameter 'R_a': \"2 H\" is an inductance (H), but R_a "
                                  "is a resistance (Ohm)")
    assert g.parameters["R_a"].value == 0.5  # nothing changed
    g.set_value("R_a", "500 mOhm")
    g.set_value("w", "1306 rpm")
    g.set_value("k", "2 H")
    g.set_value("R_a", 0.7)  # SI
    assert g.parameters["R_a"].value == 0.7 and g.parameters["R_a"].unit == "Ohm"
    assert g.parameters["w"].value == pytest.approx(136.764, rel=1e-5)
    with pytest.raises(pog.UnitError, match="frequency"):
        g.set_value("w", "20 Hz")


def test_a_value_next_to_a_unit_key_is_checked() -> None:
    g = pog.Graph("m")
    g.parameter("w_0", "1306 rpm", unit="rad/s")
    assert g.parameters["w_0"].value == pytest.approx(1306 * 2 * math.pi / 60)
    assert g.parameters["w_0"].unit == "rad/s"
    g.parameter("eta", "92 %", unit="1")
    assert g.parameters["eta"].value == pytest.approx(0.92)
    with pytest.raises(pog.UnitError, match=r"is a length \(m\), but eta is dimensionless"):
        g.set_value("eta", "3 m")
    with pytest.raises(pog.UnitError, match=r"voltage \(V\), but C is a capacitance"):
        g.parameter("C", "40 V", unit="F")


MOTOR = 'R = {value = "0.5 Ohm"}\nL = "1.2 mH"\n'


def test_model_file_unit_key_and_value_of_another_dimension(tmp_path) -> None:
    with pytest.raises(pog.UnitError) as info:
        loads_model('[parameters]\nx = 1\nC_s = {value = "40 V", unit = "F"}\n', source="m.toml")
    err = info.value
    assert isinstance(err, pog.ModelFileError) and (err.line, err.column) == (3, 17)
    assert '"40 V" is a voltage (V), but C_s is a capacitance (F)' in err.message


def test_include_set_of_another_dimension_is_located(tmp_path) -> None:
    (tmp_path / "motor.toml").write_text("[parameters]\n" + MOTOR, encoding="utf-8")
    top = tmp_path / "top.toml"
    top.write_text('[parameters]\nx = 1\n\n[include.m]\nfile = "motor.toml"\n'
                   'set = {L = "3 uH", R = "2 H"}\n', encoding="utf-8")
    with pytest.raises(pog.UnitError) as info:
        pog.io.load_model(top)
    err = info.value
    assert isinstance(err, pog.ModelFileError) and (err.line, err.column) == (6, 20)
    assert err.message.endswith("top.toml:6:20: include 'm' set R: \"2 H\" is an inductance "
                                "(H), but R is a resistance (Ohm)")
    top.write_text('[include.m]\nfile = "motor.toml"\nset = {L = "3 uH", R = "2 mOhm"}\n',
                   encoding="utf-8")
    g = pog.io.load_model(top)
    assert g.parameters["m.R"].value == pytest.approx(2e-3)
    assert g.parameters["m.L"].value == pytest.approx(3e-6)


def test_shared_parameter_of_two_dimensions_is_refused(tmp_path) -> None:
    (tmp_path / "motor.toml").write_text("[parameters]\n" + MOTOR, encoding="utf-8")
    top = tmp_path / "top.toml"
    top.write_text('[parameters]\nL = {value = 1, unit = "Ohm"}\n\n[include.m]\n'
                   'file = "motor.toml"\nshared = ["L"]\n', encoding="utf-8")
    with pytest.raises(pog.UnitError, match=r"'L' is a resistance \(Ohm\) here, but an "
                                            r"inductance \(H\) in 'motor.toml'") as info:
        pog.io.load_model(top)
    assert info.value.line == 6


# ----------------------------------------------------------------------------------------
# The command lines: the three repros of the issue
# ----------------------------------------------------------------------------------------

def test_pog_derive_set_of_another_dimension_is_one_line() -> None:
    """``pog derive dc_motor --set "R_a=2 H"`` used to print "given in Ohm" with 2 Ω."""
    out, err = io.StringIO(), io.StringIO()
    code = main(["derive", "dc_motor", "--set", "R_a=2 H"], stdout=out, stderr=err)
    assert code == 2 and out.getvalue() == ""
    assert err.getvalue().splitlines() == [
        'pog: error: --set R_a: "2 H" is an inductance (H), but R_a is a resistance (Ohm) '
        '(R_a takes a resistance: write it in Ohm)']
    code = main(["derive", "dc_motor", "--set", "R_a=2 kOhm"], stdout=out, stderr=err)
    assert code == 0 and "R_a = 2000 (SI), given in Ohm" in out.getvalue()


@pytest.mark.parametrize(("item", "words"), [
    ("Delta_T=20 km", '--set Delta_T: "20 km" is a length (m), but Delta_T is a time (s)'),
    ("st.C_s=40 V", '--set st.C_s: "40 V" is a voltage (V), but st.C_s is a capacitance (F)'),
    ("w_opt=30 Hz", "is a frequency (Hz), but w_opt is an angular speed (rad/s)"),
    ("tr.R_d=5 m", "is a length (m), but tr.R_d is dimensionless (1)"),
    ("eta_gb=5 V", "is a voltage (V), but eta_gb is dimensionless (1)"),
])
def test_hewl_set_of_another_dimension(item: str, words: str) -> None:
    from hewl.simulation import parse_overrides

    with pytest.raises(pog.UnitError) as info:
        parse_overrides([item])
    assert words in info.value.message
    assert info.value.where == "--set " + item.split("=")[0]


def test_hewl_set_takes_units_of_the_declared_dimension() -> None:
    from hewl.simulation import parse_overrides

    got = parse_overrides(["Delta_T=0.5 min", "st.C_s=40000 mF", "w_opt=1306 rpm",
                           "eta_gb=92 %", "tr.K_t=4e7 Nm", "tr.R_d=21"])
    assert got == pytest.approx({"Delta_T": 30.0, "st.C_s": 40.0,
                                 "w_opt": 1306 * 2 * math.pi / 60, "eta_gb": 0.92,
                                 "tr.K_t": 4e7, "tr.R_d": 21.0})


def test_every_hewl_unit_is_known() -> None:
    from hewl.params import PARAMETERS

    for name, p in PARAMETERS.items():
        dimension(p.unit, where=name)  # raises on a unit pog cannot check against


def test_hewl_subsystem_set_is_checked() -> None:
    from hewl.subsystems import subsystem_model

    with pytest.raises(pog.UnitError, match=r"C_s: \"40 V\" is a voltage"):
        subsystem_model("storage", overrides=["C_s=40 V"])


def test_hewl_simulate_refuses_before_the_run(tmp_path) -> None:
    """``hewl simulate --set Delta_T="20 km"`` used to run with Delta_T = 20 000 s."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT), str(ROOT / "models"), os.environ.get("PYTHONPATH", "")]))
    done = subprocess.run([sys.executable, "-m", "hewl", "simulate", "--out", "run",
                           "--set", "Delta_T=20 km"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.splitlines() == [
        'hewl: error: --set Delta_T: "20 km" is a length (m), but Delta_T is a time (s) '
        '(Delta_T takes a time: write it in s, min or h)']
    assert not (tmp_path / "run").exists()


# ----------------------------------------------------------------------------------------
# Cycle files
# ----------------------------------------------------------------------------------------

@pytest.mark.parametrize(("header", "col", "words"), [
    ("t [s],v [kN]", 2, "column 'v': unit 'kN' is a force (N), but v is a speed (m/s)"),
    ("t [Hz],v [m/s]", 1, "column 't': unit 'Hz' is a frequency (Hz), but t is a time (s)"),
    ("t [s],v [m/s],M [N]", 3, "column 'M': unit 'N' is a force (N), but M is a mass (kg)"),
    ("t [s],v [m/s],P_pp [kWh]", 3, "P_pp is a power (W)"),
])
def test_cycle_column_of_another_dimension_is_located(header: str, col: int, words: str):
    from hewl.cycle import loads_cycle

    body = "\n0" + ",0" * header.count(",") + "\n"
    with pytest.raises(pog.UnitError) as info:
        loads_cycle(header + body, source="c.csv")
    err = info.value
    assert isinstance(err, pog.ModelFileError) and (err.line, err.column) == (1, col)
    assert err.message.startswith(f"c.csv:1:{col}: ") and words in err.message


def test_cycle_columns_take_any_unit_of_their_dimension():
    from hewl.cycle import loads_cycle

    c = loads_cycle("t [min],v [m s^-1],M [t],P_pp [MW],F_dig [kN]\n0,1,14,0.1,2\n"
                    "0.5,2,15,,\n", source="c.csv")
    assert c.duration == 30.0
    assert c.value("v", 30.0) == 2.0 and c.value("M", 30.0) == 15e3
    assert c.value("P_pp", 0.0) == 1e5 and c.value("F_dig", 0.0) == 2e3


def test_parse_quantity_returns_the_written_unit_when_checked():
    assert parse_quantity("1306 rpm", expect="rad/s") == (pytest.approx(136.764, rel=1e-5),
                                                          "rpm")


def test_latex_symbol_table_with_the_new_units():
    """"%" would comment out the rest of a LaTeX line; "Ah" is a charge, not a time."""
    from pog.export.latex import to_latex

    g = pog.Graph("m")
    g.parameter("eta", "92 %")
    g.parameter("q", "2 mAh")
    g.add(pog.EffortSource("V", input="V_in"), pog.Inductor("L", "eta*q", state="I"))
    g.connect("V", "L")
    rows = [row for row in to_latex(pog.derive(g)).splitlines() if " & in L & " in row]
    # symbol & meaning & SI unit & value: a percentage is written as given, with \%; a charge
    # in mAh is restated in coulombs
    assert rows == [r"$\eta$ & in L & --- & $92\,\mathrm{\%}$ \\",
                    r"$q$ & in L & $\mathrm{C}$ & $7.2$ \\"]


def test_gear_set_parameters_are_checked_too():
    from pog.reduce.gears import GearSet

    gs = GearSet("pg")
    gs.parameter("r_s", "4.2 cm")
    gs.set_value("r_s", "50 mm")
    assert gs.parameters["r_s"].value == pytest.approx(0.05)
    with pytest.raises(pog.UnitError, match=r"is a time \(s\), but r_s is a length \(m\)"):
        gs.set_value("r_s", "3 s")
