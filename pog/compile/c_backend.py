"""The C backend: find the system compiler, build a model's C source into a shared
library, load it with :mod:`ctypes` and declare the C signatures of its functions
(:class:`Kernel`).

The library of a model exports the generated model functions (``pog_rhs``, ``pog_jac``,
``pog_L``, ``pog_out``, ``pog_pow``, ``pog_events``, ``pog_dt``, ``pog_en``; their contract
in ``csrc/pog_model.h``) and the integration kernels ``pog_trap``, ``pog_rodas``,
``pog_rodas_batch`` and ``pog_eval_many`` (their arguments in the header comment of each
file of ``csrc/``).
"""

from __future__ import annotations

import ctypes
import os
import pathlib
import shutil
import subprocess
import threading

import numpy as np

from ..errors import ModelError
from ..io import atomic_path, atomic_write
from .sources import generated_length

__all__ = ["find_c_compiler", "build_library", "load_kernel", "Kernel", "RODAS_CALLBACK",
           "MODEL_FUNCTIONS"]

#: the generated functions of a model library, each ``void f(t, x, u, p, w, out)``
MODEL_FUNCTIONS = ("pog_rhs", "pog_jac", "pog_L", "pog_out", "pog_pow", "pog_events",
                   "pog_dt", "pog_en")

#: ``int callback(double t)`` of the compiled Rosenbrock kernel (inputs, user events)
RODAS_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_double)

_LOAD_LOCK = threading.Lock()


def find_c_compiler() -> str | None:
    """The C compiler that ``backend='c'`` uses: ``$CC``, else ``cc``, else ``gcc`` on the
    ``PATH``; ``None`` when there is none."""
    return os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")


def build_library(source: str, so_path: pathlib.Path) -> None:
    """Build the C ``source`` of a model into the shared library ``so_path`` (the source is
    written beside it, ``<name>.c``); the library appears whole or not at all."""
    cc = find_c_compiler()
    if cc is None:
        raise ModelError("no C compiler found for backend='c'",
                         hint="install a C compiler (cc) or use backend='numpy'")
    c_path = so_path.with_suffix(".c")
    atomic_write(c_path, source)
    # -O1 for large generated code: -O2 doubles the build time of straight-line code of a
    # 1000-stage model for little run-time gain. Only the generated part counts: the kernels
    # pasted into every source (with their comments) must not push a mid-sized model, whose
    # run time they are, down to -O1 (the wheel loader ran 2x slower that way)
    opt = "-O2" if generated_length(source) < 200_000 else "-O1"
    with atomic_path(so_path, suffix=".so", mode=0o777) as tmp:
        cmd = [cc, opt, "-shared", "-fPIC", "-std=c99", "-o", str(tmp), str(c_path), "-lm"]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        except subprocess.TimeoutExpired:
            raise ModelError(f"C build of {so_path.name} took more than 10 minutes",
                             hint="use backend='numpy' for very large models") from None
        if proc.returncode != 0:
            raise ModelError(f"C build failed: {proc.stderr[-2000:]}",
                             hint="use backend='numpy'; please report the model")


def _declare(lib: ctypes.CDLL) -> None:
    """Set the ctypes argument and result types of the library's functions."""
    dp = ctypes.POINTER(ctypes.c_double)
    ip = ctypes.POINTER(ctypes.c_int)
    for name in MODEL_FUNCTIONS:
        f = getattr(lib, name)
        f.restype = None
        f.argtypes = [ctypes.c_double, dp, dp, dp, dp, dp]
    ci, cd = ctypes.c_int, ctypes.c_double
    lib.pog_trap.restype = ci
    lib.pog_trap.argtypes = [cd, cd, ci, dp, dp, ci, dp, ci, dp, dp, ip, ip, ip, ip, ip, ip,
                             ci, cd, ci, ip]
    lib.pog_rodas.restype = ci
    lib.pog_rodas.argtypes = [cd, dp, dp, dp, dp, RODAS_CALLBACK, RODAS_CALLBACK, dp, dp, ci,
                              dp, ip, dp, ip, ip, ip, ip, ip, dp, ip, dp, ci, ip, dp,
                              dp, ci, ip, dp, dp, ip, ip, ip]
    lib.pog_eval_many.restype = None
    lib.pog_eval_many.argtypes = [ci, ci, dp, dp, dp, dp, dp, dp]
    if hasattr(lib, "pog_rodas_batch"):  # absent from a library built before version 9
        lib.pog_rodas_batch.restype = ci
        lib.pog_rodas_batch.argtypes = [ci, cd, cd, cd, dp, dp, dp, dp, ci, ip, dp, ip,
                                        ip, ip, ip, ip, dp, ci, dp, ci, ip, ip, ip, dp,
                                        dp, ci, ip, ip, dp, dp, dp]


class Kernel:
    """The compiled C library of one model, as the solvers call it.

    ``rodas`` (``pog_rodas``: Rodas4 with events and dense output from one time to the
    next), ``trap`` (``pog_trap``: fixed-step trapezoidal rule), ``rodas_batch``
    (``pog_rodas_batch``: K parameter vectors in one call) and ``eval_many``
    (``pog_eval_many``: outputs, powers or energies at many samples) are the ctypes
    functions with their argument types set; ``L_rows``/``L_cols`` the pattern of ``L``
    that the kernels take. The C signatures are documented in the kernel sources.
    """

    def __init__(self, lib: ctypes.CDLL, L_rows: np.ndarray, L_cols: np.ndarray):
        self.lib = lib
        self.rodas = lib.pog_rodas
        self.trap = lib.pog_trap
        self.rodas_batch = getattr(lib, "pog_rodas_batch", None)
        self.eval_many = lib.pog_eval_many
        self.L_rows, self.L_cols = L_rows, L_cols

    def __repr__(self) -> str:
        return f"<pog kernel {self.lib._name}>"


def load_kernel(so_path: pathlib.Path, c_source: str | None, L_rows: np.ndarray,
                L_cols: np.ndarray) -> Kernel:
    """The :class:`Kernel` of the library ``so_path``, built first from ``c_source`` when it
    does not exist (in this or another process)."""
    with _LOAD_LOCK:
        if not so_path.exists():
            if c_source is None:
                raise ModelError("compiled C model has no source to rebuild from",
                                 hint="compile it again with backend='c'")
            so_path.parent.mkdir(parents=True, exist_ok=True)
            build_library(c_source, so_path)
        lib = ctypes.CDLL(str(so_path))
    _declare(lib)
    return Kernel(lib, L_rows, L_cols)

