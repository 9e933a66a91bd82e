"""The cache of compiled models: one entry per structure key in :func:`cache_dir`.

An entry is ``<key>.json`` (the metadata), ``<key>.py`` (the generated Python) and, with
the C backend, ``<key>.c`` (the complete C source) and the library built from it,
``<key>.<python tag>.so``. Entries are written atomically (:func:`pog.io.atomic_write`),
so that processes sharing a cache never read a part of one; parameter values are not
part of an entry.
"""

from __future__ import annotations

import json
import os
import pathlib
import sys

from ..io import atomic_write
from .codegen import Generated

__all__ = ["cache_dir", "read_entry", "write_entry", "library_path"]


def cache_dir(path: str | os.PathLike | None = None) -> pathlib.Path:
    """The directory of compiled models: ``path``, else ``$POG_CACHE_DIR``, else a ``pog``
    folder in the user cache directory (``$XDG_CACHE_HOME`` or ``~/.cache``)."""
    if path is None:
        path = os.environ.get("POG_CACHE_DIR")
    if path is None:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"),
                                                                 ".cache")
        path = os.path.join(base, "pog")
    p = pathlib.Path(path)
    p.mkdir(parents=True, exist_ok=True)
    return p


def _paths(root: pathlib.Path, key: str) -> tuple[pathlib.Path, pathlib.Path, pathlib.Path]:
    return root / f"{key}.json", root / f"{key}.py", root / f"{key}.c"


def read_entry(root: pathlib.Path, key: str, *, need_c: bool) -> Generated | None:
    """The cached code of ``key``, or ``None`` when it is missing, unreadable, or has no C
    source and ``need_c``."""
    meta_path, py_path, c_path = _paths(root, key)
    if not (meta_path.exists() and py_path.exists() and (not need_c or c_path.exists())):
        return None
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
        return Generated(key, meta, py_path.read_text(encoding="utf-8"),
                         c_path.read_text(encoding="utf-8") if c_path.exists() else None)
    except (OSError, ValueError):
        return None


def write_entry(root: pathlib.Path, gen: Generated) -> None:
    """Store ``gen`` under its key (the metadata last: its presence marks a whole entry)."""
    meta_path, py_path, c_path = _paths(root, gen.key)
    atomic_write(py_path, gen.py_source)
    if gen.c_source is not None:
        atomic_write(c_path, gen.c_source)
    atomic_write(meta_path, json.dumps(gen.meta))


def library_path(root: str | os.PathLike, key: str) -> pathlib.Path:
    """Where the C library of ``key`` is built, per Python implementation."""
    return pathlib.Path(root) / f"{key}.{sys.implementation.cache_tag}.so"

