r"""Names as papers write them: the mapping from pog's names to LaTeX.

A name is split at ``_`` into a head and subscripts; each part is mapped on its own:

==================  =========================  ==========================================
name                LaTeX                      rule
==================  =========================  ==========================================
``J_m``             ``J_{m}``                  head, subscripts joined by commas
``w_c``             ``\omega_{c}``             a head ``w`` is an angular speed: ``\omega``
``tau_x``           ``\tau_{x}``               Greek names (``alpha`` … ``Omega``)
``r_r1``, ``J1``    ``r_{r1}``, ``J_{1}``      trailing digits of a one-letter head subscript
``V_s_ref``         ``V_{s,\mathrm{ref}}``     subscripts of three letters or more upright
``wdot``, ``w_dot`` ``\dot{\omega}``           accent suffixes ``dot ddot hat bar tilde vec
                                               check breve``
``x_star``          ``x^{*}``                  ``star`` and ``prime`` as superscripts
``em2.I_q``         ``I_{q}^{(\mathrm{em2})}`` the scope of an included graph as superscript
==================  =========================  ==========================================

A parameter or state may carry its own LaTeX (``latex = "..."`` in a model file,
``latex=`` in Python); it replaces the mapped name and keeps the scope superscript.
"""

from __future__ import annotations

import re
from typing import Mapping

__all__ = ["latex_name", "GREEK"]

#: Greek letter names → LaTeX (capitals that look Latin are the Latin letter)
GREEK = {g: "\\" + g for g in (
    "alpha beta gamma delta epsilon varepsilon zeta eta theta vartheta iota kappa lambda mu "
    "nu xi pi varpi rho varrho sigma varsigma tau upsilon phi varphi chi psi omega "
    "Gamma Delta Theta Lambda Xi Pi Sigma Upsilon Phi Psi Omega").split()}
GREEK.update({"Alpha": "A", "Beta": "B", "Epsilon": "E", "Zeta": "Z", "Eta": "H", "Iota": "I",
              "Kappa": "K", "Mu": "M", "Nu": "N", "Omicron": "O", "omicron": "o", "Rho": "P",
              "Tau": "T", "Chi": "X"})
#: heads that papers write as another letter: ``w`` is the angular speed ``\omega``
_HEADS = {"w": r"\omega"}
_ACCENTS = ("ddot", "dot", "hat", "bar", "tilde", "vec", "check", "breve")
_SUPERSCRIPTS = {"star": "*", "prime": r"\prime"}
_TRAILING_DIGITS = re.compile(r"^([A-Za-z]+?)([0-9]+)$")
_WORD = re.compile(r"^[A-Za-z]{3,}$")


def _part(text: str, *, head: bool = False) -> str:
    """One part of a name: a Greek letter, an accented letter, a word, or the text itself."""
    if head and text in _HEADS:
        return _HEADS[text]
    if text in GREEK:
        return GREEK[text]
    for acc in _ACCENTS:
        if text.endswith(acc) and len(text) > len(acc):
            return f"\\{acc}{{{_part(text[:-len(acc)], head=head)}}}"
    if not head and _WORD.match(text):
        return rf"\mathrm{{{text}}}"
    return text


def _scope_mark(scopes: list[str]) -> str:
    return r"^{(\mathrm{" + ".".join(scopes).replace("_", r"\_") + "})}" if scopes else ""


def latex_name(name: str, overrides: Mapping[str, str] | None = None) -> str:
    r"""The LaTeX of a (possibly scoped) display or symbol name, by the rules of the module
    docstring; ``overrides`` maps a name (``"w_c"`` or scoped ``"em2.I_q"``) to its own LaTeX.

    ``J_c`` → ``J_{c}``, ``w_r`` → ``\omega_{r}``, ``V_s_ref`` → ``V_{s,\mathrm{ref}}``,
    ``J1`` → ``J_{1}``, scoped ``em2.I_q`` (symbol ``em2__I_q``) → ``I_{q}^{(\mathrm{em2})}``.
    """
    dotted = name.replace("__", ".")
    *scopes, base = dotted.split(".")
    if overrides:
        own = overrides.get(dotted)
        if own:
            return own if not scopes or "^{(" in own else f"{{{own}}}{_scope_mark(scopes)}"
    head, *subs = base.split("_")
    subs = [s for s in subs if s]
    accents = []
    sup = ""
    while subs and (subs[-1] in _ACCENTS or subs[-1] in _SUPERSCRIPTS):
        last = subs.pop()
        if last in _SUPERSCRIPTS:
            sup = _SUPERSCRIPTS[last]
        else:
            accents.append(last)
    if not subs:
        m = _TRAILING_DIGITS.match(head)
        if m and (m.group(1) in GREEK or m.group(1) in _HEADS or len(m.group(1)) == 1):
            head, subs = m.group(1), [m.group(2)]
    tex = _part(head, head=True)
    for acc in accents:
        tex = f"\\{acc}{{{tex}}}"
    if subs:
        tex += "_{" + ",".join(_part(s) for s in subs) + "}"
    if sup and scopes:
        tex += "^{" + sup + r",(\mathrm{" + ".".join(scopes).replace("_", r"\_") + "})}"
    elif sup:
        tex += "^{" + sup + "}"
    else:
        tex += _scope_mark(scopes)
    return tex
