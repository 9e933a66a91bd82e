"""The compile step: a model → its :class:`~pog.compile.CompiledModel`.

:func:`compile_model` takes the model's :class:`~pog.compile.SystemSpec`, hashes its
structure, reads the generated code from the cache under that key or generates it
(:mod:`pog.compile.codegen`) and stores it, then builds the compiled model with the
model's own parameter values (values are not part of the structure).
"""

from __future__ import annotations

import os
from typing import Any

from ..errors import CompilerError, ModelError
from ..progress import bar as progress_bar, logger
from .c_backend import c_compiler_command
from .cache import cache_dir as _cache_root
from .cache import fall_back, library_path, read_entry, warn_once, write_entry
from .codegen import generate
from .model import CompiledModel
from .source import (read_source_record, same_numbers, source_numbers,
                     write_source_record)
from .spec import as_spec

__all__ = ["compile_model"]

_log = logger(__name__)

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

    When the C build fails (``$CC`` cannot be run, a compile error), ``"c"`` raises
    :class:`~pog.errors.CompilerError` and ``"auto"`` uses numpy with one
    :class:`~pog.compile.CompileWarning` saying why. A corrupt cache entry is rebuilt (one
    warning); an unusable cache folder is replaced by a private temporary one (one warning).
    """
    if backend not in ("auto", "numpy", "c"):
        raise ModelError(f"unknown backend {backend!r}", where="backend",
                         hint="use 'auto', 'numpy' or 'c'")
    auto = backend == "auto"
    source = model.compile_source() if hasattr(model, "compile_source") else None
    root = _cache_root(cache_dir)
    if source is not None:
        cm = _from_source(root, source[0], source[1], backend)
        if cm is not None:
            return cm
    spec = as_spec(model)
    if auto:
        backend = "c" if (spec.n <= _C_BENEFIT_MAX_N and _compiler_usable()) else "numpy"
    key = spec.structure_key()
    if backend == "c" and not library_path(root, key).exists():
        c_compiler_command()  # no compiler: say so before the symbolic work, not after
    gen = read_entry(root, key, need_c=(backend == "c"))
    cache_hit = gen is not None
    if gen is not None:
        # values are not part of the structure: take them from this model, not the cache
        # (parameters, the run-time defaults, the schedules' times and values: a cycle)
        gen.meta["parameter_defaults"] = [spec.parameters.get(k) for k in spec.parameter_symbols]
        gen.meta["runtime_defaults"] = [float(v) for v in spec.runtime_defaults]
        gen.meta["discrete"] = spec.discrete_json()
    # a bar on a terminal while the code is generated and built (not for a cache hit)
    with progress_bar(2, f"compiling {spec.name}", unit="step",
                      show=False if cache_hit else None) as bar:
        if gen is None:
            gen = generate(spec, key, want_c=(backend == "c"))
            root = _store(root, gen)
        bar.update()
        cm = _load(gen, backend, root, auto, cached=cache_hit)
        bar.update()
    _log.debug("compiled %s (%d states, %s backend, %s)", spec.name, spec.n, backend,
               "cache hit" if cache_hit else "generated")
    if cm is None:  # the cached metadata does not fit this pog: rebuilt
        gen = generate(spec, key, want_c=(backend == "c"))
        root = _store(root, gen)
        cm = _load(gen, backend, root, auto, cached=False)
        cache_hit = False
        if cm is None:  # pragma: no cover - freshly generated metadata always fits
            raise ModelError(f"the generated code of model {spec.name!r} does not load",
                             where=spec.name, hint="report this as a pog bug")
    cm.cache_hit = cache_hit
    cm.spec = spec
    if source is not None:
        _record_source(root, source, gen, spec.name)
    return cm


def _from_source(root, source_key: str, numbers: dict, backend: str) -> CompiledModel | None:
    """The compiled model recorded under ``source_key`` with the ``numbers`` of this
    source, or ``None`` (no record, no entry, numbers that do not fit: the full build)."""
    rec = read_source_record(root, source_key)
    if rec is None:
        return None
    auto = backend == "auto"
    if auto:
        backend = "c" if (rec["n"] <= _C_BENEFIT_MAX_N and _compiler_usable()) else "numpy"
    gen = read_entry(root, rec["key"], need_c=(backend == "c"))
    if gen is None:
        return None
    try:
        filled = source_numbers(gen.meta, numbers)
    except (KeyError, TypeError, ValueError, IndexError, AttributeError):
        filled = None
    if filled is None:
        return None
    gen.meta.update(filled)
    cm = _load(gen, backend, root, auto, cached=True)
    if cm is not None:
        cm.cache_hit = True
    return cm


def _record_source(root, source: tuple[str, dict], gen, name: str) -> None:
    """Record ``source``'s key for the entry ``gen`` when its numbers, taken from the
    source, are those of the derivation; else say so once and record nothing."""
    source_key, numbers = source
    filled = source_numbers(gen.meta, numbers)
    if filled is None or not same_numbers(filled, gen.meta):
        warn_once(f"source:{name}", f"model {name!r}: the numbers taken from its source do "
                                    "not match its derivation, so a cache hit by its source "
                                    "is not recorded (report this as a pog bug)")
        return
    try:
        write_source_record(root, source_key, gen.key, int(gen.meta["n"]))
    except OSError:
        pass  # a cache that cannot keep the record: the next run derives again


def _compiler_usable() -> bool:
    """Whether ``backend="auto"`` may use C: a compiler is found (none at all is no
    warning: numpy is what ``auto`` promises then; a ``$CC`` that cannot be run is)."""
    try:
        c_compiler_command()
    except CompilerError as exc:
        if exc.where == "CC":
            _warn_numpy(exc)
        return False
    return True


def _warn_numpy(exc: CompilerError) -> None:
    hint = f" ({exc.hint})" if exc.where == "CC" else ""
    warn_once("backend", f"the C backend cannot be used: {exc.message}{hint}; using the "
                         "numpy backend (backend='numpy' chooses it without this warning)")


def _store(root, gen):
    """Write ``gen`` into the cache ``root``; into the private temporary cache when that
    fails (a full disk, a folder gone read-only). Returns the folder written."""
    try:
        write_entry(root, gen)
        return root
    except OSError as exc:
        private = fall_back(root, f"cannot be written: {exc.strerror or exc}",
                            "free disk space, or set POG_CACHE_DIR to a writable folder")
        if private == root:
            raise
        write_entry(private, gen)
        return private


def _load(gen, backend: str, root, auto: bool, *, cached: bool) -> CompiledModel | None:
    """The :class:`CompiledModel` of ``gen``; with numpy (one warning) when the C build
    fails under ``auto``; ``None`` when ``gen`` came from the cache and its metadata does
    not fit this pog (a missing or malformed key: one warning, the caller rebuilds)."""
    try:
        try:
            return CompiledModel(gen.meta, gen.py_source, gen.c_source, backend, str(root))
        except CompilerError as exc:
            if not auto:
                raise
            _warn_numpy(exc)
            return CompiledModel(gen.meta, gen.py_source, gen.c_source, "numpy", str(root))
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
        if not cached:
            raise
        warn_once(f"{root}/{gen.key}", f"compiled-model cache entry {gen.key[:16]} in {root} "
                                       f"is corrupt (its metadata does not fit: "
                                       f"{type(exc).__name__}: {exc}): rebuilding it")
        return None
