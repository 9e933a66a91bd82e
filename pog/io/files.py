"""Atomic output files: a reader sees the old file or the whole new one, never a part.

Every file pog and hewl write (results, summaries, figures, reports, compiled-model cache
entries, study stores) is written to a temporary file in the target's folder and renamed
over the target (``os.replace``, atomic on POSIX within one file system). The file gets the
permissions of an ordinary new file (``0o666`` less the umask), not the ``0o600`` of a
temporary file.
"""

from __future__ import annotations

import contextlib
import os
import pathlib
import tempfile
from typing import Iterator

__all__ = ["atomic_write", "atomic_path", "current_umask"]


def current_umask() -> int:
    """The process's umask: read from ``/proc/self/status`` where Linux gives it (no
    change of the process's state, safe with threads), else by setting it and straight
    back (``os.umask`` can only be read that way)."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, suffix: str = "", fsync: bool = False,
                mode: int = 0o666) -> Iterator[pathlib.Path]:
    """A temporary path beside ``path`` to write into; on leaving the ``with`` block without
    an exception it is renamed over ``path`` (the temporary file is removed otherwise).

    ``suffix`` keeps the extension a writer may insist on (``".png"`` for matplotlib,
    ``".npz"``); ``fsync`` flushes the data to disk before the rename; ``mode`` is the
    permission before the umask."""
    target = pathlib.Path(path)
    fd, tmp_name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.",
                                    suffix=".partial" + suffix)
    os.close(fd)
    tmp = pathlib.Path(tmp_name)
    try:
        yield tmp
        os.chmod(tmp, mode & ~current_umask())
        if fsync:
            with open(tmp, "rb") as f:
                os.fsync(f.fileno())
        os.replace(tmp, target)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write(path: str | os.PathLike, data: str | bytes, *, fsync: bool = False,
                 mode: int = 0o666) -> pathlib.Path:
    """Write ``data`` (text as UTF-8, or bytes) to ``path`` atomically; returns the path."""
    target = pathlib.Path(path)
    raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    with atomic_path(target, fsync=fsync, mode=mode) as tmp:
        tmp.write_bytes(raw)
    return target
