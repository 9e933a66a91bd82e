"""Tests of pog.units: values with units converted to SI at load time."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from pog.errors import UnitError
from pog.units import parse_quantity, to_si, unit_factor

PI = math.pi

# (text as a model file would write it, expected SI value)
EXAMPLES = [
    ("32.68 uH", 32.68e-6),                   # inductance, H
    ("7.5 cm", 0.075),                        # length, m
    ("0.95 mOhm", 0.95e-3),                   # resistance, ohm
    ("2.64 nV/A^2", 2.64e-9),                 # V/A^2
    ("3.4e-9 N m s^2/rad^2", 3.4e-9),         # torque per (angular acceleration) in SI is 1:1
    ("1e-3 N*m*s/rad", 1e-3),                 # rotational friction, N m s/rad
    ("0.22 kg m^2", 0.22),                    # inertia
    ("1306 rpm", 1306 * 2 * PI / 60),         # rad/s
    ("14.4 t", 14400.0),                      # tonne -> kg
    ("50 F", 50.0),                           # supercapacitor
    ("10 mF", 0.01),
    ("284.5e3 N s/m", 284.5e3),               # damper
    ("4.01e7 Nm/rad", 4.01e7),                # shaft stiffness
    ("20 km/h", 20 * 1000 / 3600),            # m/s
    ("43 kJ/g", 43e3 / 1e-3),                 # fuel heating value, J/kg
    ("192 g/kWh", 192e-3 / 3.6e6),            # specific fuel consumption, kg/J
    ("8 kW", 8000.0),
    ("0.83 uN m", 0.83e-6),
    ("0.83 \u00b5N m", 0.83e-6),              # micro sign
    ("0.83 \u03bcN m", 0.83e-6),              # Greek mu
    ("3 ms", 3e-3),                           # millisecond, not metre-second
    ("90 deg", PI / 2),
    ("850 g/L", 850.0),                       # density, kg/m^3
    ("1 bar", 1e5),                           # Pa
    ("2 min", 120.0),                         # minute, not milli-inch
    ("4 mm", 4e-3),
    ("3 kPa", 3e3),
    ("1.5 h", 5400.0),                        # hour (H would be henry)
    ("2 kg", 2.0),
    ("5 mg", 5e-6),
    ("2 rev", 4 * PI),
    ("50 Hz", 50.0),
    ("4.7 k\u03a9", 4.7e3),                   # Greek omega
    ("4.7 k\u2126", 4.7e3),                   # ohm sign
    ("2 kohm", 2e3),
    ("3 mS", 3e-3),                           # millisiemens
    ("1.2 mC", 1.2e-3),
    ("12 V", 12.0),
    ("3 A", 3.0),
    ("2 J", 2.0),
    ("5 mL", 5e-6),
    ("5 ml", 5e-6),
    ("9.81 m/s/s", 9.81),                     # each "/" divides
    ("9.81 m s^-2", 9.81),
    ("9.81 m*s**-2", 9.81),
    ("1 cm^2", 1e-4),                         # the prefix is raised with the unit
    ("2 N\u00b7m", 2.0),                      # middle dot
    ("0.5 1/s", 0.5),
    ("-3.5 kN", -3500.0),
    ("5mm", 5e-3),                            # glued unit
]


@pytest.mark.parametrize(("text", "expected"), EXAMPLES)
def test_examples_convert_to_si(text: str, expected: float) -> None:
    value, unit = parse_quantity(text)
    assert value == pytest.approx(expected, rel=1e-12)
    assert unit == (text.split(None, 1)[1] if " " in text else "mm")
    assert to_si(text) == value


def test_unit_text_is_returned_as_written() -> None:
    assert parse_quantity("  3.4e-9 N m s^2/rad^2  ") == (pytest.approx(3.4e-9, rel=1e-12),
                                                          "N m s^2/rad^2")
    assert parse_quantity("5mm")[1] == "mm"


@pytest.mark.parametrize(("text", "expected"),
                         [(5, 5.0), (2.5, 2.5), ("1e-3", 1e-3), ("  42 ", 42.0), ("-.5", -0.5)])
def test_plain_numbers_have_no_unit(text: int | float | str, expected: float) -> None:
    value, unit = parse_quantity(text)
    assert unit == ""
    assert isinstance(value, float)
    assert value == expected


def test_round_trip_identities() -> None:
    assert to_si("1 kWh") == pytest.approx(3.6e6, rel=1e-12)
    assert unit_factor("kWh") == pytest.approx(unit_factor("kW") * unit_factor("h"), rel=1e-12)
    assert to_si("1 rpm") == pytest.approx(2 * PI / 60, rel=1e-12)
    assert to_si("60 rpm") == pytest.approx(to_si("1 rev") / to_si("1 s"), rel=1e-12)
    assert unit_factor("N m s/rad") == 1.0
    assert unit_factor("Nm") == unit_factor("N m") == unit_factor("N*m") == 1.0
    assert unit_factor("W h") == unit_factor("Wh") == unit_factor("J") * 3600
    assert unit_factor("m/s/s") == unit_factor("m s^-2") == unit_factor("m/s^2")
    assert unit_factor("km/h") == pytest.approx(1 / 3.6, rel=1e-12)
    assert unit_factor("L") == pytest.approx(unit_factor("dm^3"), rel=1e-12)
    assert unit_factor("bar") == pytest.approx(unit_factor("kPa") * 100, rel=1e-12)
    assert unit_factor("deg") * 360 == pytest.approx(unit_factor("rev"), rel=1e-12)
    assert unit_factor("t") == unit_factor("Mg")
    assert unit_factor("  ") == 1.0


# (text, the token the message must quote)
ERRORS = [
    ("5 furlong", "'furlong'"),
    ("5 m//s", "'m//s'"),
    ("5 m/", "'m/'"),
    ("5 /s", "'/s'"),
    ("5 m * * s", "'m * * s'"),
    ("5 m^x", "'x'"),
    ("5 m^", "''"),
    ("5 m^1.5", "'1.5'"),
    ("5 m^99999", "'m^99999'"),
    ("5 m^13", "'m^13'"),
    ("nan V", "'nan'"),
    ("inf", "'inf'"),
    ("1e999 V", "'1e999 V'"),
    ("1.5.2 m", "'1.5.2'"),
    ("1_000 m", "'1_000'"),
    ("abc", "'abc'"),
    ("", "''"),
    ("5 T", "'T'"),            # tesla is deliberately not known
    ("5 kt", "'kt'"),          # the tonne takes no prefix
    ("5 cV", "'cV'"),          # centi only on lengths and volumes
    ("5 mkg", "'mkg'"),        # no double prefixes
    ("5 Kg", "'Kg'"),          # case matters
]


@pytest.mark.parametrize(("text", "token"), ERRORS)
def test_errors_name_the_bad_token(text: str, token: str) -> None:
    with pytest.raises(UnitError) as info:
        parse_quantity(text)
    assert token in info.value.message
    assert info.value.hint


def test_error_message_starts_with_where() -> None:
    with pytest.raises(UnitError) as info:
        to_si("32.68 uX", where="parameter 'L_se'")
    err = info.value
    assert err.message.startswith("parameter 'L_se'")
    assert "'uX'" in err.message
    assert err.where == "parameter 'L_se'"
    assert "uH" not in err.hint and "H" in err.hint  # the hint lists known units


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 10**400, True, None, [1]])
def test_non_finite_or_non_numeric_values(bad: object) -> None:
    with pytest.raises(UnitError):
        parse_quantity(bad)  # type: ignore[arg-type]


@pytest.mark.parametrize("unit", ["furlong", "m//s", "m^x", "", "m^-13"])
def test_unit_factor_errors(unit: str) -> None:
    if unit == "":
        assert unit_factor(unit) == 1.0
        return
    with pytest.raises(UnitError):
        unit_factor(unit, where="x")


def test_factor_out_of_float_range() -> None:
    with pytest.raises(UnitError):
        unit_factor(" ".join(["Gm^12"] * 4))


def test_never_evaluates() -> None:
    with pytest.raises(UnitError):
        to_si("1 __import__('os')")


POWERS = {"p": -12, "n": -9, "u": -6, "\u00b5": -6, "\u03bc": -6, "m": -3, "k": 3, "M": 6,
          "G": 9}


@given(prefix=st.sampled_from(sorted(POWERS)), base=st.sampled_from(["V", "A", "m", "s", "F", "H"]),
       exponent=st.integers(min_value=-3, max_value=3))
def test_prefix_factor_is_power_of_ten(prefix: str, base: str, exponent: int) -> None:
    assert unit_factor(prefix + base) == pytest.approx(10.0 ** POWERS[prefix], rel=1e-12)
    assert unit_factor(f"{prefix}{base}^{exponent}") == pytest.approx(
        10.0 ** (POWERS[prefix] * exponent), rel=1e-12)


@given(prefix=st.sampled_from(["c", "d"]), base=st.sampled_from(["m", "L", "l"]))
def test_centi_deci_on_lengths_and_volumes(prefix: str, base: str) -> None:
    scale = 1e-3 if base in "Ll" else 1.0
    assert unit_factor(prefix + base) == pytest.approx(
        scale * 10.0 ** {"c": -2, "d": -1}[prefix], rel=1e-12)
