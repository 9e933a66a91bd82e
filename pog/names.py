"""Names: the one check of a model name and the one "did you mean" suggestion.

A name of a node, parameter, state, input, output or block starts with a letter and holds
letters, digits and underscores, optionally scoped by dots (``em2.I_q``). ``t`` is reserved
for time. :func:`suggest` is the hint every "unknown name" error of pog gives.
"""

from __future__ import annotations

import difflib
import re
from typing import Any, Iterable

from .errors import ModelError

__all__ = ["NAME_PATTERN", "SCOPE", "check_name", "suggest"]

#: a (possibly scoped) name: ``J_c``, ``omega_r``, ``em2.I_q``
NAME_PATTERN = re.compile(r"[A-Za-z][A-Za-z0-9_]*(\.[A-Za-z][A-Za-z0-9_]*)*")
#: the '.' of a scoped name as it appears inside a sympy symbol (``em2__I_q``)
SCOPE = "__"


def check_name(name: Any, what: str) -> str:
    """``name`` if it is a valid name for a ``what`` (node, parameter, output, ...), else a
    :class:`~pog.errors.ModelError` naming it and saying what a name may hold."""
    if not isinstance(name, str) or NAME_PATTERN.fullmatch(name) is None or SCOPE in name:
        raise ModelError(f"invalid {what} name {name!r}", where=str(name),
                         hint="a name starts with a letter and holds letters, digits and single "
                              "underscores, e.g. J_c or omega_r")
    if name == "t":
        raise ModelError(f"{what} name 't' is reserved for time", where=name)
    return name


def suggest(name: Any, candidates: Iterable[Any], *, what: str = "known", shown: int = 12,
            empty: str | None = None) -> str:
    """The hint for an unknown ``name``: ``"did you mean 'a' or 'b'?"`` when up to three
    ``candidates`` are close to it (difflib ratio ≥ 0.6), else ``"<what>: a, b, c, ..."``
    listing at most ``shown`` of them (sorted), or ``empty`` (default ``"none is <what>"``)
    when there are none."""
    cands = sorted({str(c) for c in candidates})
    near = difflib.get_close_matches(str(name), cands, n=3, cutoff=0.6)
    if near:
        return "did you mean " + " or ".join(repr(n) for n in near) + "?"
    if not cands:
        return empty if empty is not None else f"none is {what}"
    return f"{what}: " + ", ".join(cands[:shown]) + (", ..." if len(cands) > shown else "")
