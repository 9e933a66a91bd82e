"""The compile step: a model → its :class:`~pog.compile.CompiledModel`.

:func:`compile_model` takes the model's :class:`~pog.compile.SystemSpec`, hashes its
structure, reads the generated code from the cache under that key or generates it
(:mod:`pog.compile.codegen`) and stores it, then builds the compiled model with the
model's own parameter values (values are not part of the structure).
"""

from __future__ import annotations

import os
from typing import Any

from ..errors import ModelError
from .c_backend import find_c_compiler
from .cache import cache_dir as _cache_root
from .cache import read_entry, write_entry
from .codegen import generate
from .model import CompiledModel
from .spec import as_spec

__all__ = ["compile_model"]

# Beyond this size the C build of the generated functions takes longer than it saves (the
# kernels themselves are banded and scale linearly).
_C_BENEFIT_MAX_N = 5000


def compile_model(model: Any, *, backend: str = "auto",
                  cache_dir: str | os.PathLike | None = None) -> CompiledModel:
    """Compile ``model`` (a :class:`pog.Model`, a :class:`SystemSpec` or a closed loop of
    :mod:`pog.blocks`) into a :class:`CompiledModel`.

    ``backend``: ``"numpy"`` (generated Python, always available), ``"c"`` (generated C
    through the system compiler, plus compiled integration kernels: the Rosenbrock method
    ``"rodas"`` and the fixed-step trapezoidal rule) or ``"auto"`` (C when a compiler is
    found and the model has at most a few thousand states, else numpy). Code is
    cached under :func:`cache_dir` by a hash of the model's structure, not of its values.
    """
    if backend not in ("auto", "numpy", "c"):
        raise ModelError(f"unknown backend {backend!r}", where="backend",
                         hint="use 'auto', 'numpy' or 'c'")
    spec = as_spec(model)
    if backend == "auto":
        backend = "c" if (find_c_compiler() and spec.n <= _C_BENEFIT_MAX_N) else "numpy"
    key = spec.structure_key()
    root = _cache_root(cache_dir)
    gen = read_entry(root, key, need_c=(backend == "c"))
    cache_hit = gen is not None
    if gen is not None:
        # values are not part of the structure: take them from this model, not the cache
        # (parameters, the run-time defaults, the schedules' times and values: a cycle)
        gen.meta["parameter_defaults"] = [spec.parameters.get(k) for k in spec.parameter_symbols]
        gen.meta["runtime_defaults"] = [float(v) for v in spec.runtime_defaults]
        gen.meta["discrete"] = spec.discrete_json()
    else:
        gen = generate(spec, key, want_c=(backend == "c"))
        write_entry(root, gen)
    cm = CompiledModel(gen.meta, gen.py_source, gen.c_source, backend, str(root))
    cm.cache_hit = cache_hit
    cm.spec = spec
    return cm
