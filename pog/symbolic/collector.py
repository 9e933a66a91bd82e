"""Python's cyclic garbage collector paused while a model is built.

Deriving or reducing a long chain allocates a few hundred thousand sympy objects that all
stay alive (they are the model). Each time the young generations fill, the collector walks
them, and its full passes walk every object alive, so its cost grows with the model: about
a third of deriving and half of reducing the 1000-stage chain. sympy's expressions form no
reference cycles the collector would have to free meanwhile (they are trees of immutable
nodes), so the collector is paused for the duration and resumed as it was; whatever cyclic
garbage was made is collected at its next pass. Results are unchanged: only when memory is
reclaimed moves. The same pause serves other work that makes many objects that stay
alive until it ends (a program drawing its figures, say).
"""

from __future__ import annotations

import contextlib
import functools
import gc
from typing import Callable, Iterator, TypeVar

__all__ = ["collector_paused", "without_collector"]

_F = TypeVar("_F", bound=Callable)


@contextlib.contextmanager
def collector_paused() -> Iterator[None]:
    """Pause the cyclic garbage collector inside the ``with`` block (if it was running)."""
    was = gc.isenabled()
    if was:
        gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def without_collector(f: _F) -> _F:
    """``f`` run with the cyclic garbage collector paused (:func:`collector_paused`)."""
    @functools.wraps(f)
    def run(*args, **kwargs):
        with collector_paused():
            return f(*args, **kwargs)
    return run  # type: ignore[return-value]
