"""Structure fingerprints: a digest of what a model is built from, taken before any algebra.

A cache of compiled models found by such a digest costs no symbolic work on a hit
(:class:`pog.compile.ModelSource`). The digest must therefore change whenever anything
that changes the generated code changes: it covers every attribute of every block (type,
name, gains, coefficients, state names), the sections, the parameters' names, units and
time dependence, the outputs, and pog's own code (:func:`code_version`); it leaves out the
parameters' values, which are run-time numbers. Including too much only costs a miss (the
model is derived, and the structure key of :mod:`pog.compile` still finds its code);
including too little would be a silently wrong answer, so attributes are taken whole.
"""

from __future__ import annotations

import hashlib
import pathlib
from typing import Any

import sympy as sp

__all__ = ["canonical", "digest", "code_version", "file_digest"]

_PACKAGE = pathlib.Path(__file__).resolve().parent.parent
_CODE: list[str] = []
_FILES: dict[str, str] = {}
_CLASSES: dict[type, str] = {}
_ATOMS = frozenset((str, int, float, bool, complex, type(None)))


def canonical(obj: Any) -> str:
    """A text that is equal for equal structures: sympy objects by ``srepr``, numpy arrays
    by dtype, shape and bytes, containers item by item (mappings sorted by key), other
    objects by their type and their attributes (``vars``), numbers by ``repr``."""
    kind = type(obj)
    # the most frequent types first, by exact type (a subclass takes the general path below,
    # whose answer for these types is the same text)
    if kind in _ATOMS:
        return f"{kind.__name__}:{obj!r}"
    if kind is list or kind is tuple:
        return f"{kind.__name__}[" + ",".join(canonical(v) for v in obj) + "]"
    import numpy as np

    if isinstance(obj, sp.MatrixBase) and not isinstance(obj, sp.Basic):
        # entry by entry, one numbering of dummies for all (no immutable copy built)
        memo: dict = {}
        dummies: dict = {}
        return f"M{obj.shape}[" + ",".join(_expr(e, memo, dummies) for e in obj) + "]"
    if isinstance(obj, sp.Basic):
        return _expr(obj, {}, {})
    if isinstance(obj, np.ndarray):
        return f"A{obj.dtype.str}{obj.shape}{obj.tobytes().hex()}"
    if isinstance(obj, (str, int, float, bool, complex)) or obj is None:
        return f"{type(obj).__name__}:{obj!r}"
    if isinstance(obj, (np.generic,)):
        return canonical(obj.item())
    if isinstance(obj, dict):
        items = sorted((canonical(k), canonical(v)) for k, v in obj.items())
        return "{" + ",".join(f"{k}:{v}" for k, v in items) + "}"
    if isinstance(obj, (set, frozenset)):
        return "s{" + ",".join(sorted(canonical(v) for v in obj)) + "}"
    if isinstance(obj, (list, tuple)):
        return f"{type(obj).__name__}[" + ",".join(canonical(v) for v in obj) + "]"
    state = getattr(obj, "__dict__", None)
    if state is None and hasattr(obj, "__slots__"):
        state = {k: getattr(obj, k) for k in obj.__slots__ if hasattr(obj, k)}
    if state is None:
        # no attributes to read: its text is all there is (a function would be unsafe)
        if callable(obj):
            raise TypeError(f"cannot fingerprint {obj!r}")
        return f"{type(obj).__qualname__}:{obj!r}"
    return f"{type(obj).__module__}.{type(obj).__qualname__}{_class_code(type(obj))}" + \
        canonical(dict(state))


def _class_code(cls: type) -> str:
    """The digest of the file defining ``cls`` when it is not pog's own (a user's block
    type: its methods are part of what it derives to); ``""`` for pog's (in
    :func:`code_version`) or when there is no source file."""
    if cls not in _CLASSES:
        code = ""
        if cls.__module__ != "pog" and not cls.__module__.startswith("pog."):
            import inspect
            try:
                path = inspect.getsourcefile(cls)
            except TypeError:
                path = None
            code = "@" + file_digest(path) if path else ""
        _CLASSES[cls] = code
    return _CLASSES[cls]


def _expr(e: sp.Basic, memo: dict, dummies: dict) -> str:
    """The text of a sympy object: its tree with each node's class, symbols with their
    assumptions, numbers exactly (a Float by its binary mantissa and exponent), a Dummy
    numbered in the order of its index within ``e`` (its index counts the dummies made so
    far in the process). Several times faster than ``srepr``, and as exact."""
    if e in memo:
        return memo[e]
    if e.args:
        head = type(e).__name__
        if isinstance(e, sp.core.function.AppliedUndef):
            head = "undef:" + head
        out = head + "(" + ",".join(_expr(a, memo, dummies) for a in e.args) + ")"
    elif isinstance(e, sp.Dummy):
        k = dummies.setdefault(e.dummy_index, len(dummies))
        out = f"Dummy[{k}]{e.name}{sorted(e.assumptions0.items())}"
    elif isinstance(e, sp.Symbol):
        out = f"Symbol({e.name!r}{sorted(e.assumptions0.items())})"
    elif isinstance(e, sp.Float):
        out = f"Float{e._mpf_}{e._prec}"
    elif isinstance(e, sp.Rational):
        out = f"Rational({e.p},{e.q})"
    else:
        out = sp.srepr(e)
    memo[e] = out
    return out


def digest(*parts: Any) -> str:
    """SHA-256 (hex, 32 digits) of the :func:`canonical` texts of ``parts``."""
    h = hashlib.sha256()
    for p in parts:
        h.update(canonical(p).encode())
        h.update(b"\0")
    return h.hexdigest()[:32]


def file_digest(path: str | pathlib.Path) -> str:
    """SHA-256 of a file's bytes (read once per process)."""
    key = str(path)
    if key not in _FILES:
        _FILES[key] = hashlib.sha256(pathlib.Path(path).read_bytes()).hexdigest()
    return _FILES[key]


def code_version() -> str:
    """A digest of pog's own code: every ``.py`` and C kernel file of the package, by path
    and content, so that any edit of pog (a derivation, a reduction, the code generator)
    gives new fingerprints. Computed once per process (a few milliseconds)."""
    if not _CODE:
        h = hashlib.sha256()
        for path in sorted(_PACKAGE.rglob("*")):
            if path.suffix in (".py", ".c", ".h") and "__pycache__" not in path.parts:
                h.update(str(path.relative_to(_PACKAGE)).encode())
                h.update(b"\0")
                h.update(path.read_bytes())
                h.update(b"\0")
        _CODE.append(h.hexdigest())
    return _CODE[0]
