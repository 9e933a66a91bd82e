"""Parameter spaces of a study: ordered lists of points ``name → value``.

A :class:`Space` is a full grid (:func:`grid`, the Cartesian product of its axes), an
explicit list (:func:`points`) or random / Latin-hypercube samples of a box with a seed
(:func:`samples`). Values are SI numbers or texts (a cycle name); every parameter name must
be usable as a column of the result store. :func:`case_id` names a point by a hash of its
values, :func:`case_seed` derives a reproducible seed from it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
from typing import Any, Iterable, Iterator, Mapping, Sequence

import numpy as np

from ..errors import ParameterError, StudyError
from ..limits import limit
from .store import FIXED_COLUMNS

__all__ = ["Space", "Value", "grid", "points", "samples", "case_id", "case_seed",
           "check_case_count"]

#: one parameter value of a point: an SI number or a text
Value = float | int | str


@dataclasses.dataclass(frozen=True)
class Space:
    """An ordered list of parameter points (``name → value``, SI or a text such as a cycle
    name); every point has the same ``names``."""

    names: tuple[str, ...]
    points: tuple[dict[str, Value], ...]
    kind: str = "points"

    def __len__(self) -> int:
        return len(self.points)

    def __iter__(self) -> Iterator[dict[str, Value]]:
        return iter(dict(p) for p in self.points)

    def __add__(self, other: "Space") -> "Space":
        if set(other.names) != set(self.names):
            raise StudyError("spaces with different parameters cannot be joined",
                             where=", ".join(other.names), hint="expected " +
                             ", ".join(self.names))
        return Space(self.names, self.points + other.points, "points")


def _value(name: str, v: Any) -> Value:
    if isinstance(v, (str, bool)):
        return v if isinstance(v, str) else int(v)
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ParameterError(f"parameter {name!r}: value {v!r} is neither a number nor a text",
                             where=name) from None
    if not math.isfinite(f):
        raise ParameterError(f"parameter {name!r}: value {v!r} is not finite", where=name)
    return f


def _check_name(name: Any) -> str:
    if not isinstance(name, str) or not name or any(c in name for c in ",\n\r\"") \
            or name in FIXED_COLUMNS:
        raise ParameterError(f"parameter name {name!r} cannot be a column of the result store",
                             where=str(name), hint="use a name without commas, quotes or "
                             "newlines, other than " + ", ".join(FIXED_COLUMNS))
    return name


def check_case_count(count: int, what: str, fewer: str = "fewer values per axis (or "
                     "samples instead of a full grid)") -> None:
    """Refuse a space of more than ``$POG_MAX_CASES`` cases (default 10⁶,
    :mod:`pog.limits`) before it is built, with the count, how to reduce it (``fewer``)
    and how to raise the limit."""
    most = limit("POG_MAX_CASES")
    if count > most:
        raise StudyError(f"{what} has {count:,} cases, more than the limit of {most:,}",
                         where=what, hint=f"use {fewer}; or raise the limit with "
                                          f"POG_MAX_CASES={count}")


def grid(axes: Mapping[str, Sequence[Any]] | None = None, **more: Sequence[Any]) -> Space:
    """The full grid (Cartesian product) of the axes, the last axis varying fastest.

    ``grid({"R": [1, 2], "C": [0.1, 0.2, 0.3]})`` has 6 points."""
    axes = {**(axes or {}), **more}
    if not axes:
        raise StudyError("a grid needs at least one axis", hint='e.g. grid({"R": [1, 2]})')
    names = tuple(_check_name(k) for k in axes)
    raw = [np.atleast_1d(np.asarray(axes[k], dtype=object)).reshape(-1) for k in names]
    for k, vs in zip(names, raw):
        if not len(vs):
            raise StudyError(f"grid axis {k!r} has no values", where=k)
    # the product is counted, not built, before it is refused
    check_case_count(math.prod(len(vs) for vs in raw),
                     "the grid " + " × ".join(f"{k} ({len(vs)})" for k, vs in zip(names, raw)))
    values = [[_value(k, v) for v in vs] for k, vs in zip(names, raw)]
    pts = tuple(dict(zip(names, combo)) for combo in itertools.product(*values))
    return Space(names, pts, "grid")


def points(rows: Iterable[Mapping[str, Any]]) -> Space:
    """An explicit list of parameter points (each a mapping with the same names)."""
    rows = [dict(r) for r in rows]
    if not rows:
        raise StudyError("an explicit list of points is empty")
    names = tuple(_check_name(k) for k in rows[0])
    for i, r in enumerate(rows):
        if set(r) != set(names):
            raise StudyError(f"point {i} has parameters {sorted(r)}, point 0 has "
                             f"{sorted(names)}", where=f"point {i}")
    return Space(names, tuple({k: _value(k, r[k]) for k in names} for r in rows), "points")


def samples(bounds: Mapping[str, tuple[float, float]], n: int, *, seed: int,
            method: str = "lhs", log: Sequence[str] = ()) -> Space:
    """``n`` samples of the box ``bounds`` (``name → (low, high)``), reproducible from
    ``seed``: ``method="lhs"`` a Latin hypercube (each parameter's range cut into ``n``
    equal strata, one sample in each; ``scipy.stats.qmc.LatinHypercube``), ``"random"``
    independent uniform draws. Parameters in ``log`` are sampled uniformly in ``log10``."""
    if method not in ("lhs", "random"):
        raise StudyError(f"unknown sampling method {method!r}", where="method",
                         hint="use 'lhs' or 'random'")
    if not isinstance(n, (int, np.integer)) or n < 1:
        raise StudyError(f"number of samples must be a positive integer, got {n!r}",
                         where="n")
    check_case_count(int(n), "the sample", "fewer samples")
    names = tuple(_check_name(k) for k in bounds)
    if not names:
        raise StudyError("samples need at least one parameter range")
    lo, hi = [], []
    for k in names:
        try:
            a, b = (float(v) for v in bounds[k])
        except (TypeError, ValueError):
            raise StudyError(f"range of {k!r} must be (low, high), got {bounds[k]!r}",
                             where=k) from None
        if not (math.isfinite(a) and math.isfinite(b) and a < b):
            raise StudyError(f"range of {k!r} must have low < high, got {bounds[k]!r}", where=k)
        if k in log:
            if a <= 0:
                raise StudyError(f"log-sampled {k!r} needs a positive range", where=k)
            a, b = math.log10(a), math.log10(b)
        lo.append(a)
        hi.append(b)
    unknown = [k for k in log if k not in names]
    if unknown:
        raise StudyError(f"log names unknown parameter(s) {unknown}", where=", ".join(unknown))
    d = len(names)
    if method == "lhs":
        from scipy.stats import qmc
        unit = qmc.LatinHypercube(d=d, seed=np.random.default_rng(seed)).random(n)
    else:
        unit = np.random.default_rng(seed).random((n, d))
    x = np.asarray(lo) + unit * (np.asarray(hi) - np.asarray(lo))
    pts: list[dict[str, Value]] = []
    for row in x:
        pts.append({k: float(10 ** v if k in log else v) for k, v in zip(names, row)})
    return Space(names, tuple(pts), method)


def case_id(params: Mapping[str, Any]) -> str:
    """The stable id of a case: a hash (16 hex digits) of its parameter names and values,
    independent of their order, of the executor and of the process."""
    canon = json.dumps({k: (repr(float(v)) if not isinstance(v, str) else v)
                        for k, v in sorted(params.items())}, sort_keys=True)
    return hashlib.sha256(canon.encode()).hexdigest()[:16]


def case_seed(params: Mapping[str, Any]) -> int:
    """A deterministic seed (0 ≤ seed < 2³²) for a stochastic case, from its case id: the
    same on every executor and every re-run."""
    return int(case_id(params)[:8], 16)
