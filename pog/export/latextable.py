r"""The table of symbols of a model's LaTeX: each state with its meaning and unit, each input
with its unit, each parameter with its meaning and value in SI (:func:`symbol_table`).

A state's meaning is the variable, not the element: ``\omega_{c}``, "angular velocity of
c (carrier)", rad/s; ``F_{ps}``, "force of mesh ps", N. Its unit follows from the store
(inertia: rad/s, mass: m/s, inductor: A, capacitor: V, spring: N or N m by the stiffness's
unit); an input's from the store it drives (the power-conjugate variable). Parameters are
given in coherent SI units. Long tables are split every :data:`ROWS` rows, so that they
break across pages with base LaTeX (no ``longtable``).
"""

from __future__ import annotations

import math
import re
import unicodedata
from typing import Any, Callable, Mapping, Sequence

import sympy as sp
from sympy.core.function import AppliedUndef

from ..errors import UnitError
from ..symbolic import Model
from ..units import same_dimension, unit_factor
from .latexnames import GREEK as _GREEK

__all__ = ["symbol_table", "state_info", "text", "ROWS"]

#: rows of one tabular before the table is continued in the next one
ROWS = 24

# -- units and values ------------------------------------------------------------------

_NON_SI = {"min": "s", "h": "s", "t": "kg", "L": "m^3", "l": "m^3", "bar": "Pa", "Wh": "J",
           "rev": "rad", "rpm": "rad/s", "deg": "rad", "g": "kg", "Ah": "C"}
_SEP = re.compile(r"\s*[*\u00b7]\s*|\s+")


def _si_token(name: str) -> str | None:
    """The coherent SI unit of one unit name: prefix dropped, non-SI unit replaced."""
    candidates = [name] + ([name[1:]] if len(name) > 1 else [])
    for candidate in candidates:
        if candidate in _NON_SI:
            return _NON_SI[candidate]
        try:
            if unit_factor(candidate) == 1.0:
                return candidate
        except UnitError:
            continue
    return None


def _si_unit(unit: str) -> str | None:
    """The SI unit of a unit as written (``"mH"`` → ``"H"``, ``"rpm"`` → ``"rad/s"``,
    ``"kg m^2"`` unchanged), or ``None`` when it cannot be told for sure. The result is
    checked: its factor to SI must be 1 and its dimension that of ``unit``."""
    text = re.sub(r"\s*(\*\*|\^)\s*", "^", unit.strip())
    if not text:
        return ""
    num: list[str] = []
    den: list[str] = []
    for index, group in enumerate(text.split("/")):
        for token in (_SEP.split(group.strip()) if group.strip() else []):
            name, _, exp = token.partition("^")
            si = _si_token(name)
            if si is None or (exp and ("/" in si or "^" in si)):
                return None
            top, _, bottom = si.partition("/")
            if exp:
                top = f"{top}^{exp}"
            into_num, into_den = (num, den) if index == 0 else (den, num)
            if top != "1":
                into_num.append(top)
            if bottom:
                into_den.append(bottom)
    result = " ".join(num) or "1"
    if den:
        result += "/" + " ".join(den)
    if result == "1":
        return ""
    try:
        # factor 1 and the same dimension: "Ah" is not "A" with the hour's SI unit
        return (result if math.isclose(unit_factor(result), 1.0)
                and same_dimension(result, unit) else None)
    except UnitError:
        return None


def _latex_unit(unit: str) -> str:
    tex = unit.strip()
    tex = re.sub(r"\s*(\*\*|\^)\s*(-?[0-9]+)", r"^{\2}", tex)
    tex = re.sub(r"\s*[*\u00b7]\s*|\s+", r"\\,", tex)
    tex = re.sub("Ohm|ohm|\u03a9|\u2126", r"\\Omega ", tex)
    tex = tex.replace("\u00b5", r"\mu ").replace("\u03bc", r"\mu ")
    tex = tex.replace("%", r"\%")  # a bare % would comment out the rest of the line
    return rf"\mathrm{{{tex.strip()}}}"


def _latex_number(v: float) -> str:
    if v == 0:
        return "0"
    text = f"{v:.6g}"
    if "e" in text:
        mant, exp = text.split("e")
        exp_i = int(exp)
        return (f"{mant}\\times10^{{{exp_i}}}" if mant not in ("1", "-1")
                else f"{'-' if mant == '-1' else ''}10^{{{exp_i}}}")
    return text


def _value(value: float | None, unit: str, time_varying: bool) -> str:
    """The value in SI (its unit is in the table's unit column), or as written with its unit
    when that unit cannot be restated in SI."""
    if value is None:
        return "time-varying" if time_varying else "symbolic"
    if _si_unit(unit) is None:
        written = value / unit_factor(unit)
        return f"${_latex_number(written)}\\,{_latex_unit(unit)}$"
    return f"${_latex_number(value)}$"


_TEXT_ESCAPES = {"\\": r"\textbackslash{}", "{": r"\{", "}": r"\}", "$": r"\$", "&": r"\&",
                 "#": r"\#", "^": r"\^{}", "_": r"\_", "%": r"\%", "~": r"\~{}",
                 "<": r"$<$", ">": r"$>$", "|": r"$|$"}


def text(text: str) -> str:
    """Plain text for a table cell: special characters escaped, non-ASCII made ASCII."""
    out = []
    for ch in text:
        if ch in _TEXT_ESCAPES:
            out.append(_TEXT_ESCAPES[ch])
        elif ord(ch) < 128:
            out.append(ch if ch.isprintable() else " ")
        else:
            uname = unicodedata.name(ch, "")
            greek = uname.split()[-1].lower() if uname.startswith("GREEK") else ""
            if uname.startswith("GREEK CAPITAL"):
                greek = greek.capitalize()
            if greek in _GREEK:
                out.append(f"${_GREEK[greek]}$")
            elif ch in "\u00b5":
                out.append(r"$\mu$")
            elif ch in "\u2126":
                out.append(r"$\Omega$")
            else:
                plain = unicodedata.normalize("NFKD", ch).encode("ascii", "ignore").decode()
                out.append("".join(_TEXT_ESCAPES.get(c, c) for c in plain))
    return "".join(out)



# -- states and inputs: meaning and unit -------------------------------------------------

#: store type → (variable, unit of the state, unit of the conjugate input)
_VARIABLE = {
    "inertia": ("angular velocity", "rad/s", "N m"),
    "mass": ("velocity", "m/s", "N"),
    "inductor": ("current", "A", "V"),
    "capacitor": ("voltage", "V", "A"),
}


#: the unit of a store's coefficient when its parameter was given without one
_COEFFICIENT_UNIT = {"inertia": "kg m^2", "mass": "kg", "inductor": "H", "capacitor": "F"}


def _spring_units(model: Model, slot) -> tuple[str, str, str]:
    """A spring's state is a torque (N m) when its stiffness is written per radian, a force
    (N) when per metre, and "force or torque" when the unit is not known."""
    syms = set()
    for e in (slot.stiffness if slot.stiffness is not None else slot.coefficient):
        syms |= e.free_symbols
    units = [p.unit for p in model.parameters.values() if p.symbol in syms and p.unit]
    for u in units:
        if "rad" in u:
            return "torque", "N m", "rad/s"
        if re.search(r"\bm\b|/\s*m", u):
            return "force", "N", "m/s"
    return "force or torque", "N or N m", "m/s or rad/s"


def _slot_info(model: Model, slot) -> tuple[str, str, str]:
    if slot.type_name == "spring":
        return _spring_units(model, slot)
    return _VARIABLE.get(slot.type_name, ("co-energy variable", "", ""))


def state_info(model: Model) -> list[tuple[str, str]]:
    """Meaning and unit of each state of ``model``; a reduced model's kept states as in its
    parent (``getattr(model, "parent")``), its new states as "reduced state k"."""
    parent = getattr(model, "parent", None)
    if parent is not None:
        known = dict(zip(parent.states, state_info(parent)))
        return [known.get(s, (f"reduced state {k + 1} (x1 = T1ᵀ-coordinates)", ""))
                for k, s in enumerate(model.states)]
    owner = {i: b for b in model.slots for i in b.indices}
    out = []
    for i in range(model.n_states):
        slot = owner.get(i)
        if slot is None:
            out.append(("state", ""))
            continue
        var, unit, _ = _slot_info(model, slot)
        what = {"spring": "spring", "inertia": "body", "mass": "body"}.get(slot.type_name, "")
        desc = model.descriptions.get(slot.name, "")
        element = f"{what} {slot.name}".strip() + (f" ({desc})" if desc else "")
        out.append((f"{var} of {element}", unit))
    return out


def input_units(model: Model) -> list[str]:
    """The unit of each input: the conjugate of the state it drives with a gain ±1."""
    base = getattr(model, "parent", None) or model
    owner = {i: b for b in base.slots for i in b.indices}
    units = []
    for k in range(len(base.inputs)):
        unit = ""
        for i in range(base.n_states):
            if base.B[i, k] in (1, -1) and i in owner:
                unit = _slot_info(base, owner[i])[2]
                break
        units.append(unit)
    return units


def _unit_tex(unit: str) -> str:
    if not unit:
        return "---"
    if " or " in unit:
        return " or ".join(f"${_latex_unit(u)}$" for u in unit.split(" or "))
    return f"${_latex_unit(unit)}$"


# -- the table ---------------------------------------------------------------------------

_HEAD = (r"\begin{tabular}{lp{0.42\linewidth}ll}", r"\hline",
         r"Symbol & Meaning & Unit & Value \\", r"\hline")


def _quantities(model: Model) -> dict[sp.Basic, str]:
    """What each parameter is: a store's coefficient, a spring's stiffness, or "in" the
    stores and static blocks whose coefficients hold it."""
    quantity_of: dict[sp.Basic, str] = {}
    for b in model.slots:
        for e in b.coefficient:
            if isinstance(e, (sp.Symbol, AppliedUndef)):
                quantity_of.setdefault(e, f"{b.quantity} of {b.name}")
        for e in (b.stiffness if b.stiffness is not None else ()):
            if isinstance(e, (sp.Symbol, AppliedUndef)):
                quantity_of.setdefault(e, f"stiffness of {b.name}")
    users: dict[sp.Basic, list[str]] = {}
    for b in model.slots:
        for e in set().union(*(c.free_symbols | c.atoms(AppliedUndef) for c in b.coefficient)):
            users.setdefault(e, []).append(b.name)
    for bname, power in model.dissipation.items():
        for e in power.free_symbols | power.atoms(AppliedUndef):
            users.setdefault(e, []).append(bname)
    for e, where in users.items():
        quantity_of.setdefault(e, "in " + ", ".join(dict.fromkeys(where)))
    return quantity_of


def symbol_table(model: Model, state_tex: Sequence[str], input_tex: Sequence[str],
                 latex_of: Callable[[Any], str], values: Mapping[str, float]) -> str:
    """The table of symbols (see the module docstring); ``state_tex``, ``input_tex`` the
    LaTeX of the states and inputs, ``latex_of`` that of a parameter's symbol."""
    rows = []
    for tex, (meaning, unit) in zip(state_tex, state_info(model)):
        rows.append((f"${tex}$", text(meaning), _unit_tex(unit), "state"))
    display = model.symbols
    # an input is described by its source: the source whose supplied power holds it
    source_of = {u: name for name, power in model.supply.items() for u in power.free_symbols}
    for tex, s, unit in zip(input_tex, model.inputs, input_units(model)):
        desc = (model.descriptions.get(display.get(s, s.name), "")
                or model.descriptions.get(source_of.get(s, ""), ""))
        rows.append((f"${tex}$", text(desc or "input"), _unit_tex(unit), "input"))
    quantity_of = _quantities(model)
    used = set(model.free_symbols)
    base = getattr(model, "parent", None) or model
    T1 = getattr(model, "T1", None)
    if T1 is not None:
        used |= T1.free_symbols | T1.atoms(AppliedUndef)
    coefficient_unit = {e: _COEFFICIENT_UNIT[b.type_name] for b in base.slots
                        if b.type_name in _COEFFICIENT_UNIT for e in b.coefficient}
    for pname, p in model.parameters.items():
        sym = p.symbol
        if sym not in used:
            continue  # declared, but not in these equations (a reduced model's stiffness)
        meaning = model.descriptions.get(pname, "") or quantity_of.get(sym, "")
        if p.time_varying:
            meaning = (meaning + ", " if meaning else "") + "varies in time"
        v = values.get(pname, p.value)
        si = _si_unit(p.unit) if p.unit else coefficient_unit.get(sym, "")
        rows.append((f"${latex_of(sym)}$", text(meaning) or "---",
                     _unit_tex(si) if si else "---",
                     _value(None if v is None else float(v), p.unit, p.time_varying)))
    chunks = []
    for start in range(0, len(rows), ROWS):
        body = [" & ".join(r) + r" \\" for r in rows[start:start + ROWS]]
        chunks.append("\n".join(("\\begin{center}", *_HEAD, *body, r"\hline",
                                 r"\end{tabular}", r"\end{center}")))
    return "\n\n".join(chunks)
