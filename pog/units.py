"""Values written with units, converted to SI once, at load time.

Model files may give a parameter as ``"32.68 uH"`` or ``"1306 rpm"``; everything
downstream works in plain SI floats, so the conversion happens here and only here.

A unit expression is a list of factors separated by spaces, ``*`` or ``·``. Each ``/``
divides by every factor that follows it up to the next ``/`` (so ``"N m s/rad"`` is
N·m·s/rad and ``"m/s/s"`` is m/s²). A factor is a unit name, optionally with an SI
prefix, optionally raised to an integer power with ``^`` or ``**`` (``"m^-1"``,
``"s**2"``). Names are case-sensitive: ``h`` is the hour and ``H`` the henry, ``nm`` the
nanometre and ``Nm`` the newton metre. Nothing is ever evaluated.
"""

from __future__ import annotations

import math
import numbers
import re

from .errors import UnitError

__all__ = ["parse_quantity", "to_si", "unit_factor"]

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

# name -> (SI factor, prefixes it accepts). An exact name always wins over a
# prefix + name reading, which is what makes "min", "Pa" and "kg" unambiguous.
_UNITS: dict[str, tuple[float, frozenset[str]]] = {
    "m": (1.0, _WITH_CD),
    "s": (1.0, _ALL),
    "kg": (1.0, _NONE),
    "g": (1e-3, _ALL),
    "A": (1.0, _ALL),
    "rad": (1.0, _ALL),
    "Hz": (1.0, _ALL),
    "N": (1.0, _ALL),
    "Nm": (1.0, _ALL),
    "J": (1.0, _ALL),
    "W": (1.0, _ALL),
    "Pa": (1.0, _ALL),
    "V": (1.0, _ALL),
    "C": (1.0, _ALL),
    "F": (1.0, _ALL),
    "H": (1.0, _ALL),
    "S": (1.0, _ALL),
    "Ohm": (1.0, _ALL),
    "ohm": (1.0, _ALL),
    "\u03a9": (1.0, _ALL),  # Greek capital omega Ω
    "\u2126": (1.0, _ALL),  # ohm sign, what some keyboards and PDFs produce
    # Non-SI units in common use. No prefixes: "kt" or "mh" would be surprising.
    "min": (60.0, _NONE),
    "h": (3600.0, _NONE),
    "t": (1e3, _NONE),
    "L": (1e-3, _WITH_CD),
    "l": (1e-3, _WITH_CD),
    "bar": (1e5, _ALL),
    "Wh": (3600.0, _ALL),
    "rev": (2.0 * math.pi, _NONE),
    "rpm": (2.0 * math.pi / 60.0, _NONE),
    "deg": (math.pi / 180.0, _NONE),
    # Lets a pure rate be written "1/s" after the number ("0.5 1/s").
    "1": (1.0, _NONE),
}

_MAX_EXPONENT = 12  # far beyond any physical unit; stops "m^99999" overflowing

# Only plain decimal literals: float() would also take "nan", "inf" and "1_000".
_NUMBER = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_POWER = re.compile(r"\s*(?:\*\*|\^)\s*")
_FACTOR_SEP = re.compile(r"\s*[*\u00b7]\s*|\s+")  # "*" or middle dot "·"
_EXPONENT = re.compile(r"[+-]?[0-9]+")

_UNIT_HINT = ("known units include m, s, kg, g, t, N, Nm, J, Wh, W, V, A, Ohm, F, H, S, C, "
              "Pa, bar, L, Hz, rad, rev, rpm, deg, min, h; prefixes p n u µ m c d k M G")
_NUMBER_HINT = 'write a decimal number, optionally followed by a unit, e.g. "7.5 cm" or "1e-3"'


def _fail(message: str, where: str | None, hint: str) -> UnitError:
    return UnitError(f"{where}: {message}" if where else message, where=where, hint=hint)


def _lookup(name: str) -> float | None:
    if name in _UNITS:
        return _UNITS[name][0]
    # Every prefix is one character, so there is at most one prefix + unit reading.
    if len(name) > 1:
        entry = _UNITS.get(name[1:])
        if entry is not None and name[0] in entry[1]:
            return _PREFIXES[name[0]] * entry[0]
    return None


def _factor_of_token(token: str, unit: str, where: str | None) -> float:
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
    return base ** exponent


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
    if not isinstance(unit, str):
        raise _fail(f"unit must be text, not {type(unit).__name__}", where, _UNIT_HINT)
    if not unit.strip():
        return 1.0
    factor = 1.0
    for index, group in enumerate(_POWER.sub("^", unit).split("/")):
        group = group.strip()
        tokens = _FACTOR_SEP.split(group) if group else [""]
        for token in tokens:
            value = _factor_of_token(token, unit, where)
            factor = factor * value if index == 0 else factor / value
    # Many large or small factors multiplied together can still leave float range.
    if not math.isfinite(factor) or factor == 0.0:
        raise _fail(f"unit {unit!r} is out of floating-point range", where, _UNIT_HINT)
    return factor


def parse_quantity(text: str | int | float, *, where: str | None = None) -> tuple[float, str]:
    """Split a value with an optional unit and convert it to SI.

    ``parse_quantity("32.68 uH")`` is ``(3.268e-05, "uH")``; ``parse_quantity(2)`` and
    ``parse_quantity("1e-3")`` carry no unit and return ``(2.0, "")`` and ``(0.001, "")``.
    The space between number and unit may be omitted when the unit starts with a letter
    (``"5mm"``).

    Parameters
    ----------
    text:
        A real number, or text holding a decimal number optionally followed by a unit.
    where:
        What is being converted (e.g. ``"parameter 'L_se'"``), prefixed to error messages.

    Returns
    -------
    tuple[float, str]
        The value in SI and the unit text as written (stripped; ``""`` if none).

    Raises
    ------
    UnitError
        If the number is malformed or not finite, or the unit is invalid (see
        :func:`unit_factor`).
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
    # A unit glued to the number must start with a letter, so "1.5.2" or "5/s" is a bad
    # number rather than a strange unit.
    if match is None or (rest and not rest[0].isspace() and not rest[0].isalpha()):
        first = text.split()[0] if text.split() else text
        raise _fail(f"malformed number {first!r} in {text!r}", where, _NUMBER_HINT)
    value = float(match.group())
    unit = rest.strip()
    result = value * unit_factor(unit, where=where) if unit else value
    if not math.isfinite(result):
        raise _fail(f"value {text!r} is out of floating-point range", where, _NUMBER_HINT)
    return result, unit


def to_si(text: str | int | float, *, where: str | None = None) -> float:
    """Return the SI value of ``text``, a number optionally followed by a unit.

    Same rules and errors as :func:`parse_quantity`; the unit text is dropped.
    """
    return parse_quantity(text, where=where)[0]
