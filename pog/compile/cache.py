"""The cache of compiled models: one entry per structure key in :func:`cache_dir`.

An entry is ``<key>.json`` (the metadata and, under ``cache_entry``, the layout and the
SHA-256 of the entry's sources),
``<key>.py`` (the generated Python) and, with the C backend, ``<key>.c`` (the complete C
source) and the library built from it, ``<key>.<python tag>.so``, whose own SHA-256 and
that of the C source it was built from are kept beside it in ``<key>.<python tag>.so.json``;
the generated Python's byte code, by the digest of its source, in
``code-<digest>.<python tag>.bin`` (:func:`python_code`).
Files are written atomically (:func:`pog.io.atomic_write`), the metadata last, so that
processes sharing a cache never read a part of one; parameter values are not part of an
entry.

Nothing is executed or loaded from the cache unless its hash matches the one recorded
when pog wrote it: a truncated, empty, edited or planted file is a corrupt entry, rebuilt
with one :class:`CompileWarning`. A cache folder that others could write into (group- or
world-writable, or owned by another user) is not used at all, as ``ssh`` ignores a key file
others can read; nor is one that cannot be created or written. Either way pog goes on with
a private temporary cache for the process and says so once, with the fix.
"""

from __future__ import annotations

import atexit
import hashlib
import json
import os
import pathlib
import shutil
import stat
import sys
import tempfile
import types
import threading
import warnings

from ..io import atomic_write
from .codegen import Generated

__all__ = ["cache_dir", "read_entry", "write_entry", "library_path", "sha256",
           "private_cache_dir", "python_code", "CompileWarning", "ENTRY_FORMAT"]

#: the layout of ``<key>.json``; an entry of another layout is rebuilt without a warning
ENTRY_FORMAT = 2
# the entry's own record in ``<key>.json``, beside the metadata (which an earlier pog,
# sharing the folder, reads as before: it ignores the key)
_ENTRY_KEY = "cache_entry"

_LOCK = threading.Lock()
_WARNED: set[tuple[str, str]] = set()
_PRIVATE: list[pathlib.Path] = []
_PACKAGE = os.path.dirname(os.path.dirname(os.path.abspath(__file__))) + os.sep


class CompileWarning(UserWarning):
    """The compile step went on in a fallback: the cache folder is unsafe or unwritable (a
    private temporary cache is used), a cache entry was corrupt (it is rebuilt), or the C
    build failed under ``backend="auto"`` (the numpy backend is used)."""


def sha256(data: str | bytes) -> str:
    """The SHA-256 of ``data`` (text as UTF-8), as hex."""
    return hashlib.sha256(data.encode("utf-8") if isinstance(data, str) else data).hexdigest()


def warn_once(tag: str, message: str) -> None:
    """Emit ``message`` as a :class:`CompileWarning` once per process and ``tag``."""
    with _LOCK:
        if (tag, message) in _WARNED:
            return
        _WARNED.add((tag, message))
    # point at the caller's line, the first frame outside pog (its depth varies)
    level, frame = 1, sys._getframe(0)  # type: int, types.FrameType | None
    while frame is not None and frame.f_code.co_filename.startswith(_PACKAGE):
        frame, level = frame.f_back, level + 1
    warnings.warn(message, CompileWarning, stacklevel=level)


def _configured(path: str | os.PathLike | None) -> pathlib.Path:
    """The folder asked for: ``path``, else ``$POG_CACHE_DIR`` (empty = unset), else
    ``pog`` in ``$XDG_CACHE_HOME`` (used only when absolute, as the XDG rules say) or in
    ``~/.cache``; made absolute, so that a library path never depends on the working
    directory of the loader."""
    if path is None or str(path) == "":
        path = os.environ.get("POG_CACHE_DIR") or None
    if path is None:
        base = os.environ.get("XDG_CACHE_HOME") or ""
        if not os.path.isabs(base):
            base = os.path.join(os.path.expanduser("~"), ".cache")
        path = os.path.join(base, "pog")
    return pathlib.Path(path).expanduser().absolute()


def _problem(p: pathlib.Path) -> tuple[str, str] | None:
    """Why the folder ``p`` cannot serve as the cache (creating it, mode 0700, when it does
    not exist), with the fix; ``None`` when it can."""
    try:
        p.mkdir(mode=0o700, parents=True, exist_ok=True)
        st = p.stat()
    except OSError as exc:
        return (f"cannot be created: {exc.strerror or exc}",
                "set POG_CACHE_DIR to a folder you can write")
    if not stat.S_ISDIR(st.st_mode):
        return "is not a folder", "set POG_CACHE_DIR to a folder you can write"
    posix = os.name == "posix"  # elsewhere the mode bits say nothing of other users
    if posix and st.st_uid not in (os.getuid(), 0):
        return (f"is owned by another user (uid {st.st_uid})",
                "set POG_CACHE_DIR to a folder of your own")
    if posix and st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return (f"is writable by others (mode {stat.S_IMODE(st.st_mode):04o}), so anyone could "
                "plant code in it", f"run chmod go-w '{p}', or set POG_CACHE_DIR to a folder "
                "only you can write")
    try:
        fd, probe = tempfile.mkstemp(dir=p, prefix=".pog-write-test-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        return (f"cannot be written: {exc.strerror or exc}",
                "make it writable, or set POG_CACHE_DIR to a folder you can write")
    return None


def private_cache_dir() -> pathlib.Path:
    """A private temporary cache for this process (mode 0700, removed at exit)."""
    with _LOCK:
        if not _PRIVATE or not _PRIVATE[0].is_dir():
            d = pathlib.Path(tempfile.mkdtemp(prefix="pog-cache-"))
            _PRIVATE[:] = [d]
            owner = os.getpid()
            # a forked worker inherits the handler: only the creator removes the folder

            def remove() -> None:
                if os.getpid() == owner:
                    shutil.rmtree(d, True)

            atexit.register(remove)
        return _PRIVATE[0]


def fall_back(p: pathlib.Path, problem: str, hint: str) -> pathlib.Path:
    """Warn once that the cache ``p`` is not used (``problem``, ``hint`` the fix) and
    return the private temporary cache instead."""
    warn_once(str(p), f"the compiled-model cache {p} {problem}; using a private temporary "
                      f"cache for this process ({hint})")
    return private_cache_dir()


def cache_dir(path: str | os.PathLike | None = None) -> pathlib.Path:
    """The directory of compiled models: ``path``, else ``$POG_CACHE_DIR`` (empty counts
    as unset), else a ``pog`` folder in the user cache directory (``$XDG_CACHE_HOME`` or
    ``~/.cache``), created with mode 0700. When that folder cannot be created or written,
    is writable by others or owned by another user, a private temporary cache for this
    process, with one :class:`CompileWarning` saying why and how to fix it."""
    p = _configured(path)
    problem = _problem(p)
    if problem is None:
        return p
    return fall_back(p, *problem)


def _paths(root: pathlib.Path, key: str) -> tuple[pathlib.Path, pathlib.Path, pathlib.Path]:
    return root / f"{key}.json", root / f"{key}.py", root / f"{key}.c"


def _corrupt(root: pathlib.Path, key: str, why: str) -> None:
    warn_once(f"{root}/{key}", f"compiled-model cache entry {key[:16]} in {root} is corrupt "
                               f"({why}): rebuilding it")


def read_entry(root: pathlib.Path, key: str, *, need_c: bool) -> Generated | None:
    """The cached code of ``key``, its sources checked against the hashes of its metadata;
    ``None`` when it is missing, of an older layout, or has no C source and ``need_c``
    (silently), or when it is corrupt: unreadable, not of the layout, a source missing or
    not the one recorded (with one :class:`CompileWarning`; the caller rebuilds it)."""
    meta_path, py_path, c_path = _paths(root, key)
    try:
        text = meta_path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as exc:
        _corrupt(root, key, f"{meta_path.name} cannot be read: {exc}")
        return None
    try:
        entry = json.loads(text)
    except ValueError as exc:
        _corrupt(root, key, f"{meta_path.name} is not JSON: {exc}")
        return None
    info = entry.pop(_ENTRY_KEY, None) if isinstance(entry, dict) else None
    if not isinstance(info, dict) or info.get("format") != ENTRY_FORMAT:
        return None  # an entry of an earlier pog: simply rebuilt
    meta, digests = entry, info.get("sha256")
    if not (isinstance(digests, dict) and meta.get("key") == key
            and isinstance(digests.get("py"), str)):
        _corrupt(root, key, f"{meta_path.name} lacks its key or hashes")
        return None
    if need_c and not isinstance(digests.get("c"), str):
        return None  # generated for numpy only: generated again with C
    sources: dict[str, str | None] = {}
    for kind, path in (("py", py_path), ("c", c_path)):
        if not isinstance(digests.get(kind), str):
            sources[kind] = None
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, ValueError) as exc:
            _corrupt(root, key, f"{path.name} cannot be read: "
                                f"{getattr(exc, 'strerror', None) or exc}")
            return None
        if sha256(text) != digests[kind]:
            _corrupt(root, key, f"{path.name} is not the file pog wrote (its SHA-256 differs)")
            return None
        sources[kind] = text
    py = sources["py"]
    assert py is not None  # its digest was checked to be a text above
    return Generated(key, meta, py, sources["c"])


def write_entry(root: pathlib.Path, gen: Generated) -> None:
    """Store ``gen`` under its key with the SHA-256 of its sources (the metadata last: its
    presence marks a whole entry)."""
    meta_path, py_path, c_path = _paths(root, gen.key)
    atomic_write(py_path, gen.py_source)
    if gen.c_source is not None:
        atomic_write(c_path, gen.c_source)
    digests = {"py": sha256(gen.py_source),
               "c": None if gen.c_source is None else sha256(gen.c_source)}
    atomic_write(meta_path, json.dumps({**gen.meta, _ENTRY_KEY: {"format": ENTRY_FORMAT,
                                                                "sha256": digests}}))


def library_path(root: str | os.PathLike, key: str) -> pathlib.Path:
    """Where the C library of ``key`` is built, per Python implementation."""
    return pathlib.Path(root) / f"{key}.{sys.implementation.cache_tag}.so"


def python_code(root: str | os.PathLike | None, source: str, filename: str) -> types.CodeType:
    """The code object of the generated Python ``source`` (``filename``: its name in
    tracebacks), compiled once per cache folder ``root``: byte-compiling a wheel loader's
    60 kB source is 20–30 ms of every cache hit. Kept as
    ``code-<digest>.<python tag>.bin``, the digest that of ``filename`` and ``source``:
    the interpreter's bytecode magic number, the SHA-256 of the marshalled code and the
    code. A file whose magic number or hash does not match is compiled again and
    replaced; ``root=None`` or a folder that cannot be written: compiled, not kept."""
    import importlib.util
    import marshal

    def fresh() -> types.CodeType:
        return compile(source, filename, "exec")

    if root is None:
        return fresh()
    magic = importlib.util.MAGIC_NUMBER
    name = sha256(f"{filename}\0{source}")[:32]
    path = pathlib.Path(root) / f"code-{name}.{sys.implementation.cache_tag}.bin"
    try:
        data = path.read_bytes()
    except OSError:
        data = b""
    head, digest, body = data[:len(magic)], data[len(magic):len(magic) + 32], \
        data[len(magic) + 32:]
    if head == magic and body and hashlib.sha256(body).digest() == digest:
        try:
            code = marshal.loads(body)
        except (ValueError, EOFError, TypeError):
            code = None
        if isinstance(code, types.CodeType):
            return code
    code = fresh()
    body = marshal.dumps(code)
    try:
        atomic_write(path, magic + hashlib.sha256(body).digest() + body)
    except OSError:  # a cache that cannot be written: compiled again next time
        pass
    return code
