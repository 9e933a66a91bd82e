"""The numpy backend: the generated Python functions of a model, executed once.

The generated source (:mod:`pog.compile.codegen`) defines scalar functions of
``(t, x, u, p, w)`` for the solvers (``rhs``, ``jac``, ``Lvals``, ``events``, ``powers``) and
vectorised ones over samples for the post-processing of a run (``outputs_v``,
``powers_v``, ``energies_v``, ``Lvals_v``: ``x`` is ``(n, N)``, ``t`` ``(N,)``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Callable

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

__all__ = ["load_python", "vectorised"]


def load_python(source: str, name: str, root: str | None = None) -> dict[str, Any]:
    """The namespace of the generated Python ``source`` of the model ``name``, its code
    kept compiled in the cache folder ``root`` (:func:`pog.compile.cache.python_code`)."""
    from .cache import python_code

    ns: dict[str, Any] = {}
    exec(python_code(root, source, f"<pog compiled {name}>"), ns)
    return ns


def vectorised(f: Callable[..., np.ndarray], t: ArrayLike, x: ArrayLike, u: ArrayLike,
               p: ArrayLike, w: ArrayLike) -> np.ndarray:
    """``f(t, x, u, p, w)`` of a vectorised generated function over all samples. A
    Piecewise is evaluated branch by branch over all samples (``numpy.select``); the
    branches not selected may divide by zero there, which is no error of the selected
    values."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return f(t, x, u, p, w)
