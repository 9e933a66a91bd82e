"""Values written with units, converted to SI once, at load time, and checked against the
dimension their parameter declares.

Model files may give a parameter as ``"32.68 uH"`` or ``"1306 rpm"``; everything
downstream works in plain SI floats, so the conversion happens here and only here.

A unit expression is a list of factors separated by spaces, ``*`` or ``·``. Each ``/``
divides by every factor that follows it up to the next ``/`` (so ``"N m s/rad"`` is
N·m·s/rad and ``"m/s/s"`` is m/s²). A factor is a unit name, optionally with an SI
prefix, optionally raised to an integer power with ``^`` or ``**`` (``"m^-1"``,
``"s**2"``). Names are case-sensitive: ``h`` is the hour and ``H`` the henry, ``nm`` the
nanometre and ``Nm`` the newton metre. Nothing is ever evaluated.

Dimensions. Every unit carries its exponents of the seven SI base dimensions (m, kg, s, A,
K, mol, cd) and two counts SI treats as dimensionless: the angle (rad, deg, rev, rpm) and
the cycle (Hz). Two units measure the same quantity (:func:`same_dimension`) when their
seven SI exponents agree and they do not mix cycles with angles:

* the radian is 1, as in SI: ``rad/s``, ``rpm`` and ``1/s`` are all angular speeds,
  ``N m`` is accepted for ``N m/rad`` and ``rad``, ``deg`` or ``%`` for a dimensionless
  parameter;
* the hertz counts cycles: ``Hz`` is accepted for ``Hz`` and ``1/s`` but never for
  ``rad/s`` or ``rpm`` (one cycle is 2π rad, so taking one for the other would be off by
  2π), nor ``rad/s`` or ``rpm`` for ``Hz``;
* ``J`` and ``N m`` have the same dimension, so an energy cannot be told from a torque.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import re

from .errors import UnitError

__all__ = ["Dimension", "parse_quantity", "to_si", "unit_factor", "dimension",
           "same_dimension", "check_unit"]

#: the SI base dimensions, then the two dimensionless counts (angle, cycles)
_BASE = ("m", "kg", "s", "A", "K", "mol", "cd", "rad", "cycle")
_N_SI = 7


@dataclasses.dataclass(frozen=True)
class Dimension:
    """The exponents of a unit: the seven SI base dimensions (m, kg, s, A, K, mol, cd),
    then the angle (rad) and the cycle (Hz) counts, which SI treats as dimensionless."""

    exponents: tuple[int, ...] = (0,) * len(_BASE)

    def __mul__(self, other: "Dimension") -> "Dimension":
        return Dimension(tuple(a + b for a, b in zip(self.exponents, other.exponents)))

    def __pow__(self, power: int) -> "Dimension":
        return Dimension(tuple(a * power for a in self.exponents))

    @property
    def si(self) -> tuple[int, ...]:
        """The exponents of the seven SI base dimensions."""
        return self.exponents[:_N_SI]

    @property
    def angle(self) -> int:
        return self.exponents[_N_SI]

    @property
    def cycles(self) -> int:
        return self.exponents[_N_SI + 1]

    @property
    def base_form(self) -> str:
        """The dimension in SI base units, e.g. ``"kg m^2 s^-3 A^-1"`` (``"1"`` if none)."""
        order = (1, 0, 2, 3, 4, 5, 6, 7, 8)  # kg first, as usually written
        parts = [_BASE[i] + ("" if self.exponents[i] == 1 else f"^{self.exponents[i]}")
                 for i in order if self.exponents[i]]
        return " ".join(parts) or "1"

    def __str__(self) -> str:
        """What the dimension measures, e.g. ``"a length (m)"`` or ``"dimensionless (1)"``."""
        name, symbol = _describe(self)
        return f"{name} ({symbol})"


def _dim(**exponents: int) -> Dimension:
    return Dimension(tuple(exponents.get(b, 0) for b in _BASE))


_ONE = _dim()
_L, _M, _T, _I = _dim(m=1), _dim(kg=1), _dim(s=1), _dim(A=1)
_ANGLE = _dim(rad=1)
_FORCE = _dim(kg=1, m=1, s=-2)
_ENERGY = _dim(kg=1, m=2, s=-2)
_WATT = _dim(kg=1, m=2, s=-3)
_VOLT = _dim(kg=1, m=2, s=-3, A=-1)
_OHM = _dim(kg=1, m=2, s=-3, A=-2)

_PREFIXES: dict[str, float] = {
    "p": 1e-12, "n": 1e-9, "u": 1e-6,
    "\u00b5": 1e-6,  # micro sign µ
    "\u03bc": 1e-6,  # Greek mu μ, what NFKC normalisation turns µ into
    "m": 1e-3,
    "c": 1e-2, "d": 1e-1, "k": 1e3, "M": 1e6, "G": 1e9,
}
_ALL = frozenset(_PREFIXES) - {"c", "d"}
# centi and deci are only idiomatic on lengths and volumes (cm, dL); elsewhere a
# leading c or d is far more likely a typo than a deliberate prefix.
_WITH_CD = frozenset(_PREFIXES)
_NONE: frozenset[str] = frozenset()

# name -> (SI factor, prefixes it accepts, dimension). An exact name always wins over a
# prefix + name reading, which is what makes "min", "Pa" and "kg" unambiguous.
_UNITS: dict[str, tuple[float, frozenset[str], Dimension]] = {
    "m": (1.0, _WITH_CD, _L),
    "s": (1.0, _ALL, _T),
    "kg": (1.0, _NONE, _M),
    "g": (1e-3, _ALL, _M),
    "A": (1.0, _ALL, _I),
    "K": (1.0, _NONE, _dim(K=1)),
    "mol": (1.0, _ALL, _dim(mol=1)),
    "cd": (1.0, _NONE, _dim(cd=1)),
    "rad": (1.0, _ALL, _ANGLE),
    "Hz": (1.0, _ALL, _dim(s=-1, cycle=1)),
    "N": (1.0, _ALL, _FORCE),
    "Nm": (1.0, _ALL, _ENERGY),
    "J": (1.0, _ALL, _ENERGY),
    "W": (1.0, _ALL, _WATT),
    "Pa": (1.0, _ALL, _dim(kg=1, m=-1, s=-2)),
    "V": (1.0, _ALL, _VOLT),
    "C": (1.0, _ALL, _dim(A=1, s=1)),
    "F": (1.0, _ALL, _dim(kg=-1, m=-2, s=4, A=2)),
    "H": (1.0, _ALL, _dim(kg=1, m=2, s=-2, A=-2)),
    "S": (1.0, _ALL, _OHM ** -1),
    "Ohm": (1.0, _ALL, _OHM),
    "ohm": (1.0, _ALL, _OHM),
    "\u03a9": (1.0, _ALL, _OHM),  # Greek capital omega Ω
    "\u2126": (1.0, _ALL, _OHM),  # ohm sign, what some keyboards and PDFs produce
    # Non-SI units in common use. No prefixes: "kt" or "mh" would be surprising.
    "min": (60.0, _NONE, _T),
    "h": (3600.0, _NONE, _T),
    "t": (1e3, _NONE, _M),
    "L": (1e-3, _WITH_CD, _L ** 3),
    "l": (1e-3, _WITH_CD, _L ** 3),
    "bar": (1e5, _ALL, _dim(kg=1, m=-1, s=-2)),
    "Wh": (3600.0, _ALL, _ENERGY),
    "Ah": (3600.0, _ALL, _dim(A=1, s=1)),
    "rev": (2.0 * math.pi, _NONE, _ANGLE),
    "rpm": (2.0 * math.pi / 60.0, _NONE, _dim(rad=1, s=-1)),
    "deg": (math.pi / 180.0, _NONE, _ANGLE),
    "%": (1e-2, _NONE, _ONE),
    # Lets a pure rate be written "1/s" after the number ("0.5 1/s").
    "1": (1.0, _NONE, _ONE),
}

# What a dimension is called in messages: (name, unit whose dimension it is). The first
# whose dimension matches exactly is used, else the first whose SI exponents match.
_NAMED = (
    ("dimensionless", "1"), ("an angle", "rad"), ("a length", "m"), ("a mass", "kg"),
    ("a time", "s"), ("a current", "A"), ("a temperature", "K"),
    ("an amount of substance", "mol"), ("a luminous intensity", "cd"),
    ("a frequency", "Hz"), ("an angular speed", "rad/s"), ("a rate", "1/s"),
    ("an angular acceleration", "rad/s^2"), ("a speed", "m/s"), ("an acceleration", "m/s^2"),
    ("an area", "m^2"), ("a volume", "m^3"), ("a force", "N"),
    ("a torque or an energy", "N m"), ("a power", "W"), ("a pressure", "Pa"),
    ("a voltage", "V"), ("a charge", "C"), ("a capacitance", "F"), ("an inductance", "H"),
    ("a resistance", "Ohm"), ("a conductance", "S"), ("a moment of inertia", "kg m^2"),
    ("a torsional stiffness", "N m/rad"), ("a rotational damping", "N m s/rad"),
    ("a stiffness", "N/m"), ("a damping", "N s/m"), ("a torque constant", "N m/A"),
    ("a density", "kg/m^3"), ("a specific energy", "J/kg"),
    ("a specific consumption", "kg/J"),
)

# compound units worth suggesting for a dimension, beside its single-name units
_ALSO = {"m/s": ("km/h",), "kg/J": ("g/kWh",), "m^3": ("L",)}

_MAX_EXPONENT = 12  # far beyond any physical unit; stops "m^99999" overflowing

# Only plain decimal literals: float() would also take "nan", "inf" and "1_000".
_NUMBER = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_POWER = re.compile(r"\s*(?:\*\*|\^)\s*")
_FACTOR_SEP = re.compile(r"\s*[*\u00b7]\s*|\s+")  # "*" or middle dot "·"
_EXPONENT = re.compile(r"[+-]?[0-9]+")

_UNIT_HINT = ("known units include m, s, kg, g, t, N, Nm, J, Wh, W, V, A, Ah, Ohm, F, H, S, "
              "C, Pa, bar, L, Hz, rad, rev, rpm, deg, min, h, %; prefixes p n u µ m c d k M G")
_NUMBER_HINT = 'write a decimal number, optionally followed by a unit, e.g. "7.5 cm" or "1e-3"'


def _fail(message: str, where: str | None, hint: str) -> UnitError:
    return UnitError(f"{where}: {message}" if where else message, where=where, hint=hint)


def _lookup(name: str) -> tuple[float, Dimension] | None:
    entry = _UNITS.get(name)
    if entry is not None:
        return entry[0], entry[2]
    # Every prefix is one character, so there is at most one prefix + unit reading.
    if len(name) > 1:
        entry = _UNITS.get(name[1:])
        if entry is not None and name[0] in entry[1]:
            return _PREFIXES[name[0]] * entry[0], entry[2]
    return None


def _factor_of_token(token: str, unit: str, where: str | None) -> tuple[float, Dimension]:
    name, caret, exp_text = token.partition("^")
    if not name:
        raise _fail(f"empty unit factor in {unit!r}", where, _UNIT_HINT)
    exponent = 1
    if caret:
        if not _EXPONENT.fullmatch(exp_text):
            raise _fail(f"bad exponent {exp_text!r} in unit {token!r}: expected an integer",
                        where, "e.g. m^2 or s^-1")
        exponent = int(exp_text)
        if abs(exponent) > _MAX_EXPONENT:
            raise _fail(f"exponent {exponent} in unit {token!r} is out of range",
                        where, f"exponents must be between -{_MAX_EXPONENT} and {_MAX_EXPONENT}")
    base = _lookup(name)
    if base is None:
        context = f" in {unit!r}" if unit.strip() != name else ""
        raise _fail(f"unknown unit {name!r}{context}", where, _UNIT_HINT)
    return base[0] ** exponent, base[1] ** exponent


def _parse_unit(unit: str, where: str | None) -> tuple[float, Dimension]:
    """``(SI factor, dimension)`` of a unit expression (see the module docstring)."""
    if isinstance(unit, str):
        try:
            return _parse_known(unit)
        except UnitError:
            pass  # parsed again below, for the message with ``where``
    return _parse_new(unit, where)


@functools.lru_cache(maxsize=1024)
def _parse_known(unit: str) -> tuple[float, Dimension]:
    # a file repeats a few units many times; the result is immutable, so it is shared
    return _parse_new(unit, None)


def _parse_new(unit: str, where: str | None) -> tuple[float, Dimension]:
    if not isinstance(unit, str):
        raise _fail(f"unit must be text, not {type(unit).__name__}", where, _UNIT_HINT)
    if not unit.strip():
        return 1.0, _ONE
    factor, dim = 1.0, _ONE
    for index, group in enumerate(_POWER.sub("^", unit).split("/")):
        group = group.strip()
        tokens = _FACTOR_SEP.split(group) if group else [""]
        for token in tokens:
            value, d = _factor_of_token(token, unit, where)
            if index == 0:
                factor, dim = factor * value, dim * d
            else:
                factor, dim = factor / value, dim * d ** -1
    # Many large or small factors multiplied together can still leave float range.
    if not math.isfinite(factor) or factor == 0.0:
        raise _fail(f"unit {unit!r} is out of floating-point range", where, _UNIT_HINT)
    return factor, dim


def unit_factor(unit: str, *, where: str | None = None) -> float:
    """Return the factor that converts a value in ``unit`` to SI.

    ``unit_factor("km/h")`` is ``1000/3600``; a blank unit is dimensionless (1.0).

    Parameters
    ----------
    unit:
        A unit expression such as ``"N m s/rad"``, ``"kg m^2"`` or ``"g/kWh"``.
    where:
        What is being converted (e.g. ``"parameter 'L_se'"``), prefixed to error messages.

    Raises
    ------
    UnitError
        If a factor is empty, an exponent is not a bounded integer, or a unit is unknown.
    """
    return _parse_unit(unit, where)[0]


def dimension(unit: str, *, where: str | None = None) -> Dimension:
    """Return the :class:`Dimension` of ``unit``: ``dimension("km/h")`` is that of m s^-1;
    a blank unit is dimensionless. Same errors as :func:`unit_factor`."""
    return _parse_unit(unit, where)[1]


def _compatible(a: Dimension, b: Dimension) -> bool:
    # Angles are 1 (SI), but a cycle is 2π rad: never convert one into the other.
    return a.si == b.si and not (a.angle != b.angle and (a.cycles or b.cycles))


def same_dimension(unit: str, other: str) -> bool:
    """Whether a value in ``unit`` may stand for one in ``other``: the same SI dimension
    (the radian counts as 1), and no cycles (Hz) taken for angles (rad, rpm) or back.

    ``same_dimension("rpm", "rad/s")`` and ``same_dimension("N m", "N m/rad")`` are true,
    ``same_dimension("Hz", "rad/s")`` and ``same_dimension("km", "s")`` false.
    Raises :class:`UnitError` if either unit is invalid."""
    return _compatible(dimension(unit), dimension(other))


@functools.lru_cache(maxsize=None)
def _named() -> tuple[tuple[str, str, Dimension], ...]:
    return tuple((name, unit, dimension(unit)) for name, unit in _NAMED)


def _describe(dim: Dimension) -> tuple[str, str]:
    for name, unit, d in _named():
        if d == dim:
            return name, unit
    for name, unit, d in _named():
        if d.si == dim.si and d.cycles == dim.cycles:
            return name, unit
    return "a quantity", dim.base_form


def _units_of(dim: Dimension) -> list[str]:
    """The unprefixed units of exactly ``dim``, one spelling per factor."""
    seen: set[float] = set()
    out = []
    for name, (factor, _, d) in _UNITS.items():
        if d == dim and factor not in seen and name != "1":
            seen.add(factor)
            out.append(name)
    return out


def check_unit(unit: str, declared: str, *, name: str, value: str | None = None,
               where: str | None = None) -> None:
    """Check that a value written in ``unit`` may be given for ``name``, declared in
    ``declared`` (:func:`same_dimension`); a blank ``unit`` (a plain SI number) always may.

    Raises
    ------
    UnitError
        Naming both dimensions, e.g. ``--set Delta_T: "20 km" is a length (m), but Delta_T
        is a time (s)``, with a hint of units ``name`` takes; or if a unit is invalid.
    """
    if not unit.strip():
        return
    got, want = dimension(unit, where=where), dimension(declared, where=where)
    if _compatible(got, want):
        return
    shown = f'"{value}"' if value is not None else f"unit {unit.strip()!r}"
    if want.si == _ONE.si and not want.cycles:
        hint = (f"{name} is an angle: give a plain number (rad) or one in deg or rev"
                if want.angle else f"{name} is dimensionless: give a plain number (or one in %)")
    elif got.si == want.si:  # a cycle for an angle or back
        hint = (f"1 Hz is one cycle per second, 2π rad/s: give {name} in "
                + (" or ".join(dict.fromkeys([declared, "rad/s", "rpm"])) if want.angle
                   else " or ".join(dict.fromkeys([declared, "Hz"]))))
    else:
        units = list(dict.fromkeys([declared.strip()] + _units_of(want)
                                   + list(_ALSO.get(_describe(want)[1], ()))))[:6]
        listed = ", ".join(units[:-1]) + " or " + units[-1] if len(units) > 1 else units[0]
        hint = f"{name} takes {_describe(want)[0]}: write it in {listed}"
    raise _fail(f"{shown} is {got}, but {name} is {want}", where, hint)


def parse_quantity(text: str | int | float, *, where: str | None = None,
                   expect: str | None = None,
                   name: str | None = None) -> tuple[float, str]:
    """Split a value with an optional unit and convert it to SI.

    ``parse_quantity("32.68 uH")`` is ``(3.268e-05, "uH")``; ``parse_quantity(2)`` and
    ``parse_quantity("1e-3")`` carry no unit and return ``(2.0, "")`` and ``(0.001, "")``.
    The space between number and unit may be omitted when the unit starts with a letter
    or is ``%`` (``"5mm"``, ``"92%"``).

    Parameters
    ----------
    text:
        A real number, or text holding a decimal number optionally followed by a unit.
    where:
        What is being converted (e.g. ``"parameter 'L_se'"``), prefixed to error messages.
    expect:
        The unit the quantity is declared in (``""`` or ``"1"``: dimensionless); a unit
        written in ``text`` must have its dimension (:func:`check_unit`). ``None``: no check.
    name:
        The name of the quantity in that error (default: ``where``).

    Returns
    -------
    tuple[float, str]
        The value in SI and the unit text as written (stripped; ``""`` if none).

    Raises
    ------
    UnitError
        If the number is malformed or not finite, the unit is invalid (see
        :func:`unit_factor`) or of another dimension than ``expect``.
    """
    if isinstance(text, bool) or not isinstance(text, (str, numbers.Real)):
        raise _fail(f"expected a number or text, not {type(text).__name__} {text!r}",
                    where, _NUMBER_HINT)
    if not isinstance(text, str):
        try:
            value = float(text)
        except OverflowError:
            value = math.inf
        if not math.isfinite(value):
            raise _fail(f"value {text!r} is not finite", where, _NUMBER_HINT)
        return value, ""

    match = _NUMBER.match(text.strip())
    rest = text.strip()[match.end():] if match else ""
    # A unit glued to the number must start with a letter (or be %), so "1.5.2" or "5/s"
    # is a bad number rather than a strange unit.
    if match is None or (rest and not rest[0].isspace() and not rest[0].isalpha()
                         and rest[0] != "%"):
        first = text.split()[0] if text.split() else text
        raise _fail(f"malformed number {first!r} in {text!r}", where, _NUMBER_HINT)
    value = float(match.group())
    unit = rest.strip()
    if unit and expect is not None:
        check_unit(unit, expect, name=name or where or "the value", value=text.strip(),
                   where=where)
    result = value * unit_factor(unit, where=where) if unit else value
    if not math.isfinite(result):
        raise _fail(f"value {text!r} is out of floating-point range", where, _NUMBER_HINT)
    return result, unit


def to_si(text: str | int | float, *, where: str | None = None, expect: str | None = None,
          name: str | None = None) -> float:
    """Return the SI value of ``text``, a number optionally followed by a unit.

    Same rules, checks and errors as :func:`parse_quantity`; the unit text is dropped.
    """
    return parse_quantity(text, where=where, expect=expect, name=name)[0]
