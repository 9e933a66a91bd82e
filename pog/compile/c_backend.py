"""The C backend: find the system compiler, build a model's C source into a shared
library, load it with :mod:`ctypes` and declare the C signatures of its functions
(:class:`Kernel`).

The library of a model exports the generated model functions (``pog_rhs``, ``pog_jac``,
``pog_L``, ``pog_out``, ``pog_pow``, ``pog_events``, ``pog_dt``, ``pog_en``; their contract
in ``csrc/pog_model.h``) and the integration kernels ``pog_trap``, ``pog_rodas``,
``pog_rodas_batch`` and ``pog_eval_many`` (their arguments in the header comment of each
file of ``csrc/``).

A library is loaded only when its SHA-256 is the one recorded when it was built, and it
was built from the C source asked for (both in ``<library>.json`` beside it); else it is
built again. Building and loading one library hold a lock on ``<key>.lock``, so that two
processes compiling one model build it once and never load a half-written one.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import json
import os
import pathlib
import shlex
import shutil
import subprocess
import threading
from typing import Iterator

import numpy as np

from ..errors import CompilerError
from ..io import atomic_path, atomic_write
from .cache import sha256, warn_once
from .sources import generated_length

try:
    import fcntl
except ImportError:  # not POSIX: atomic renames alone keep the cache whole
    fcntl = None  # type: ignore[assignment]

__all__ = ["find_c_compiler", "c_compiler_command", "build_library", "load_kernel",
           "Kernel", "RODAS_CALLBACK", "MODEL_FUNCTIONS", "address"]

#: the generated functions of a model library, each ``void f(t, x, u, p, w, out)``
MODEL_FUNCTIONS = ("pog_rhs", "pog_jac", "pog_L", "pog_out", "pog_pow", "pog_events",
                   "pog_dt", "pog_en")

#: ``int callback(double t)`` of the compiled Rosenbrock kernel (inputs, user events)
RODAS_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_double)

_LOAD_LOCK = threading.Lock()
_CC_HINT = "set CC to an installed C compiler, e.g. CC=gcc, or unset it to use cc from the PATH"


def c_compiler_command() -> list[str]:
    """The command of the C compiler that ``backend='c'`` uses: ``$CC`` (a command line
    such as ``"ccache gcc"``), else ``cc``, else ``gcc`` on the ``PATH``. Raises
    :class:`~pog.errors.CompilerError` when there is none or ``$CC`` cannot be run."""
    cc = os.environ.get("CC", "")
    if cc.strip():
        try:
            words = shlex.split(cc)
        except ValueError as exc:
            raise CompilerError(f"the C compiler CC={cc!r} cannot be run: {exc}", where="CC",
                                hint=_CC_HINT) from None
        exe = shutil.which(words[0])
        if exe is None:
            if os.sep not in words[0]:
                why = "not found on the PATH"
            elif os.path.isdir(words[0]):
                why = os.strerror(errno.EISDIR)
            else:
                why = os.strerror(errno.EACCES if os.path.exists(words[0]) else errno.ENOENT)
            raise CompilerError(f"the C compiler CC={cc!r} cannot be run: {why}", where="CC",
                                hint=_CC_HINT)
        return [exe, *words[1:]]
    found = shutil.which("cc") or shutil.which("gcc")
    if found is None:
        raise CompilerError("no C compiler found for backend='c'",
                            hint="install a C compiler (cc) or use backend='numpy'")
    return [found]


def find_c_compiler() -> str | None:
    """The C compiler that ``backend='c'`` uses (:func:`c_compiler_command`, as one
    string); ``None`` when there is none or ``$CC`` cannot be run."""
    try:
        return shlex.join(c_compiler_command())
    except CompilerError:
        return None


def _first_error(output: str) -> str:
    """The compiler's first error line (else its first line) of ``output``."""
    lines = [ln.strip() for ln in output.splitlines() if ln.strip()]
    for ln in lines:
        if "error" in ln.lower():
            return ln
    return lines[0] if lines else "no output"


def _record_path(so_path: pathlib.Path) -> pathlib.Path:
    return so_path.with_name(so_path.name + ".json")


def build_library(source: str, so_path: pathlib.Path) -> None:
    """Build the C ``source`` of a model into the shared library ``so_path`` (the source is
    written beside it, ``<name>.c``, and the SHA-256 of both into ``<name>.so.json``); the
    library appears whole or not at all. Raises :class:`~pog.errors.CompilerError` when the
    compiler is missing or cannot be run, or the build fails."""
    cc = c_compiler_command()
    c_path = so_path.with_suffix(".c")
    atomic_write(c_path, source)
    # -O1 for large generated code: -O2 doubles the build time of straight-line code of a
    # 1000-stage model for little run-time gain. Only the generated part counts: the kernels
    # pasted into every source (with their comments) must not push a mid-sized model, whose
    # run time they are, down to -O1 (the wheel loader ran 2x slower that way)
    opt = "-O2" if generated_length(source) < 200_000 else "-O1"
    with atomic_path(so_path, suffix=".so", mode=0o777) as tmp:
        cmd = [*cc, opt, "-shared", "-fPIC", "-std=c99", "-o", str(tmp), str(c_path), "-lm"]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        except subprocess.TimeoutExpired:
            raise CompilerError(f"C build of {so_path.name} took more than 10 minutes",
                                hint="use backend='numpy' for very large models") from None
        except OSError as exc:
            raise CompilerError(f"the C compiler {cc[0]!r} cannot be run: "
                                f"{exc.strerror or exc}", where="CC", hint=_CC_HINT) from None
        if proc.returncode != 0:
            raise CompilerError(f"C build of {so_path.name} failed: "
                                f"{_first_error(proc.stderr + proc.stdout)}",
                                where=str(c_path),
                                hint="use backend='numpy'; please report the model")
        digest = sha256(tmp.read_bytes())
    atomic_write(_record_path(so_path), json.dumps({"so": digest, "c": sha256(source)}))


def _library_problem(so_path: pathlib.Path, c_source: str | None) -> str | None:
    """``None`` when ``so_path`` is the library recorded beside it and was built from
    ``c_source``; ``""`` when it is to be built without a word (missing, built by an
    earlier pog or from another source); else why it is corrupt."""
    if not so_path.exists():
        return ""
    try:
        record = json.loads(_record_path(so_path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        return ""  # built before libraries were recorded
    except (OSError, ValueError):
        return f"{_record_path(so_path).name} cannot be read"
    if not isinstance(record, dict) or not isinstance(record.get("so"), str):
        return f"{_record_path(so_path).name} lacks the library's hash"
    if c_source is not None and record.get("c") != sha256(c_source):
        return ""  # a stale library of an entry since rebuilt
    try:
        data = so_path.read_bytes()
    except OSError as exc:
        return f"it cannot be read: {exc.strerror or exc}"
    if sha256(data) != record["so"]:
        return "it is not the library pog built (its SHA-256 differs)"
    return None


@contextlib.contextmanager
def _locked(path: pathlib.Path) -> Iterator[None]:
    """An exclusive lock on the file ``path`` for the ``with`` block, across processes
    (none where the file cannot be opened or there is no ``fcntl``)."""
    try:
        f = open(path, "a")
    except OSError:
        f = None
    try:
        if f is not None and fcntl is not None:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX)
        yield
    finally:
        if f is not None:
            f.close()  # releases the lock


def _declare(lib: ctypes.CDLL) -> None:
    """Set the ctypes argument and result types of the library's functions."""
    dp = ctypes.POINTER(ctypes.c_double)
    ip = ctypes.POINTER(ctypes.c_int)
    for name in MODEL_FUNCTIONS:
        f = getattr(lib, name)
        f.restype = None
        f.argtypes = [ctypes.c_double, dp, dp, dp, dp, dp]
    ci, cd = ctypes.c_int, ctypes.c_double
    # the kernels take their arrays as addresses (c_void_p: a plain int or a ctypes
    # pointer), so that a run passes the addresses it took once instead of making a
    # ctypes pointer object per array and call (about 5 µs each)
    vp = ctypes.c_void_p
    lib.pog_trap.restype = ci
    lib.pog_trap.argtypes = [cd, cd, ci, vp, vp, ci, vp, ci, vp, vp, vp, vp, vp, vp, vp, vp,
                             ci, cd, ci, vp]
    lib.pog_rodas.restype = ci
    lib.pog_rodas.argtypes = [cd, vp, vp, vp, vp, RODAS_CALLBACK, RODAS_CALLBACK, vp, vp, ci,
                              vp, vp, vp, vp, vp, vp, vp, vp, vp, vp, vp, ci, vp, vp,
                              vp, ci, vp, vp, vp, vp, vp, vp]
    lib.pog_eval_many.restype = None
    lib.pog_eval_many.argtypes = [ci, ci, vp, vp, vp, vp, vp, vp]
    if hasattr(lib, "pog_rodas_batch"):  # absent from a library built before version 9
        lib.pog_rodas_batch.restype = ci
        lib.pog_rodas_batch.argtypes = [ci, cd, cd, cd, dp, dp, dp, dp, ci, ip, dp, ip,
                                        ip, ip, ip, ip, dp, ci, dp, ci, ip, ip, ip, dp,
                                        dp, ci, ip, ip, dp, dp, dp]


def address(a: np.ndarray) -> int:
    """The address of the first element of the C-contiguous array ``a``, for the kernels'
    pointer arguments (about six times cheaper than ``a.ctypes.data`` for a writable array;
    the caller keeps ``a`` alive while the address is in use)."""
    if a.flags.writeable and a.size:
        return ctypes.addressof(ctypes.c_char.from_buffer(a))  # type: ignore[arg-type]
    return int(a.ctypes.data)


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
        #: free work spaces of the solvers by their shape, reused run after run (a run
        #: takes one out and puts it back; two runs at once never share one)
        self.workspaces: dict[tuple, list] = {}

    def __repr__(self) -> str:
        return f"<pog kernel {self.lib._name}>"


def load_kernel(so_path: pathlib.Path, c_source: str | None, L_rows: np.ndarray,
                L_cols: np.ndarray) -> Kernel:
    """The :class:`Kernel` of the library ``so_path``, built first from ``c_source`` when it
    does not exist, was built from another source, or is not the library recorded (then
    with one :class:`~pog.compile.CompileWarning`)."""
    key = so_path.name.split(".", 1)[0]
    with _LOAD_LOCK, _locked(so_path.with_name(f"{key}.lock")):
        problem = _library_problem(so_path, c_source)
        if problem is not None:
            if c_source is None:
                raise CompilerError("compiled C model has no source to rebuild from",
                                    hint="compile it again with backend='c'")
            if problem:
                warn_once(str(so_path), f"compiled library {so_path.name} in "
                                        f"{so_path.parent} is corrupt ({problem}): rebuilding it")
            so_path.parent.mkdir(parents=True, exist_ok=True)
            build_library(c_source, so_path)
        try:
            lib = ctypes.CDLL(str(so_path))
        except OSError as exc:
            if problem is not None or c_source is None:  # just built, and still no library
                raise CompilerError(f"the C library {so_path.name} does not load: {exc}",
                                    hint="use backend='numpy'; please report the model"
                                    ) from None
            warn_once(str(so_path), f"compiled library {so_path.name} in {so_path.parent} "
                                    f"does not load ({exc}): rebuilding it")
            build_library(c_source, so_path)
            lib = ctypes.CDLL(str(so_path))
    _declare(lib)
    return Kernel(lib, L_rows, L_cols)
