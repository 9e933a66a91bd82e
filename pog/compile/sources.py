"""The C kernel sources shipped in ``pog/compile/csrc/``, and the C source of one model.

A model's C source is one translation unit: the kernels read the model's sizes
(``POG_N``, ``POG_NL``, …) as compile-time constants and call the generated model
functions, so they are built with each model, not once. :func:`c_model_source` pastes, in
this order, the generated sizes, ``pog_runtime.h`` (helpers of the generated
expressions), ``pog_model.h`` (the interface between the generated part and the kernels),
the generated model functions, and the kernels :data:`KERNELS`. Each local
``#include "x.h"`` of a kernel is replaced by the text of ``x.h`` where it is first
included and dropped after that (the headers hold static functions and types, with include
guards), so the source needs no include path and rebuilds alone from a cache entry or a
pickled :class:`~pog.compile.CompiledModel`.

:func:`kernel_digest` hashes every file of the folder: it is part of the structure key,
so that an edited kernel never meets a library built from the old one.
"""

from __future__ import annotations

import functools
import hashlib
import pathlib
import re
from typing import Sequence

__all__ = ["CSRC", "KERNELS", "kernel_digest", "read_source", "c_model_source",
           "generated_length"]

#: the folder of the kernel sources
CSRC = pathlib.Path(__file__).resolve().parent / "csrc"

#: the kernels pasted into every model source (each brings its headers), in this order
KERNELS = ("trapezoidal.c", "rodas.c", "rodas_batch.c", "eval_many.c")

#: the headers pasted before the generated model functions
_PRELUDE = ("pog_runtime.h", "pog_model.h")

_LOCAL_INCLUDE = re.compile(r'^[ \t]*#[ \t]*include[ \t]+"([^"]+)"[ \t]*$', re.MULTILINE)


@functools.lru_cache(maxsize=None)
def read_source(name: str) -> str:
    """The text of the kernel source file ``name`` of :data:`CSRC`."""
    return (CSRC / name).read_text(encoding="utf-8")


@functools.lru_cache(maxsize=1)
def kernel_digest() -> bytes:
    """SHA-256 of the names and contents of all kernel sources (``*.c``, ``*.h``)."""
    h = hashlib.sha256()
    for path in sorted(CSRC.iterdir()):
        if path.suffix in (".c", ".h"):
            h.update(path.name.encode())
            h.update(b"\0")
            h.update(read_source(path.name).encode())
            h.update(b"\0")
    return h.digest()


def _paste(name: str, done: set[str]) -> str:
    """``name`` with its local includes expanded at their first use (``done``: files
    pasted already, updated)."""
    done.add(name)

    def include(match: re.Match) -> str:
        dep = match.group(1)
        if dep in done:
            return f"/* #include \"{dep}\": pasted above */"
        return _paste(dep, done)

    body = _LOCAL_INCLUDE.sub(include, read_source(name))
    return (f"/* ---- pog/compile/csrc/{name} ---- */\n{body.rstrip()}\n"
            f"/* ---- end of {name} ---- */")


def c_model_source(banner: str, sizes: str, functions: Sequence[str]) -> str:
    """The complete C source of one model: ``banner`` (a comment), the ``sizes``
    (``#define POG_N …``), the prelude headers, the generated ``functions`` and the
    kernels."""
    done: set[str] = set()
    parts = [banner, sizes]
    parts += [_paste(name, done) for name in _PRELUDE]
    parts += list(functions)
    parts += [_paste(name, done) for name in KERNELS]
    return "\n".join(parts)


@functools.lru_cache(maxsize=1)
def _fixed_length() -> int:
    return len(c_model_source("", "", []))


def generated_length(source: str) -> int:
    """How many characters of a model's C ``source`` are generated (its functions and
    sizes), the kernels and headers pasted into it left out: what decides how hard the
    compiler may optimise it in reasonable time."""
    return max(0, len(source) - _fixed_length())
