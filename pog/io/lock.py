"""One writer at a time: the lock of an output folder or of a study store.

:func:`writer_lock` holds the lock file ``path`` (``<folder>/.pog.lock``, ``<store>.lock``)
for the ``with`` block, the holder's process id written in it. A second writer — another
process, or another lock in this one — gets a :class:`~pog.errors.LockedError` at once,
naming the folder or store and the process holding it; it never waits, and never writes
into the first writer's files.

On POSIX the lock is ``fcntl.flock`` on the open file: the kernel releases it when its
holder ends however it ends (``kill -9`` too), so a lock file left behind by a dead process
is *stale* and simply taken over. Elsewhere the file is created with ``O_EXCL``; one that
exists names a process id, and when that process no longer runs the file is stale and is
replaced. The file is removed when the block ends.
"""

from __future__ import annotations

import contextlib
import errno
import os
import pathlib
from typing import Iterator

from ..errors import LockedError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

__all__ = ["writer_lock", "lock_holder", "LOCK_NAME"]

#: the lock file's name inside a locked folder
LOCK_NAME = ".pog.lock"

#: lock files held by this process (a second lock of the same file here is refused too:
#: flock would grant it to a second open file of one process on some systems)
_HELD: set[str] = set()


def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # it runs, as another user
        return True
    except OSError:
        return False
    return True


def lock_holder(path: str | os.PathLike) -> int | None:
    """The process id written in the lock file ``path``, or ``None`` (none, unreadable)."""
    try:
        return int(pathlib.Path(path).read_text(encoding="ascii").split()[0])
    except (OSError, ValueError, IndexError, UnicodeDecodeError):
        return None


def _refuse(path: pathlib.Path, what: str, pid: int | None) -> LockedError:
    who = f"process {pid}" if pid else "another process"
    return LockedError(f"{what} is being written by {who} (lock file {path.name})",
                       where=what,
                       hint="wait for that run to end, or write elsewhere; the lock of a "
                            "process that died is taken over")


@contextlib.contextmanager
def writer_lock(path: str | os.PathLike, what: str | None = None) -> Iterator[pathlib.Path]:
    """Hold the lock file ``path`` for the block (module docstring); ``what`` names the
    locked thing in the error (default: the lock file's folder)."""
    path = pathlib.Path(path)
    what = what or str(path.parent)
    key = str(path.absolute())
    if key in _HELD:
        raise _refuse(path, what, os.getpid())
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = _acquire_flock(path, what) if fcntl is not None else _acquire_excl(path, what)
    _HELD.add(key)
    try:
        yield path
    finally:
        _HELD.discard(key)
        with contextlib.suppress(OSError):
            path.unlink()
        os.close(fd)


def _acquire_flock(path: pathlib.Path, what: str) -> int:
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                raise _refuse(path, what, lock_holder(path)) from None
            raise
        # the holder before us may have removed the file between our open and our lock:
        # then we hold the lock of a file nobody else sees; take the one at the path
        try:
            same = os.path.samestat(os.fstat(fd), os.stat(path))
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode("ascii"))
    return fd


def _acquire_excl(path: pathlib.Path, what: str) -> int:  # pragma: no cover - Windows
    for _ in range(3):
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            pid = lock_holder(path)
            if pid is not None and _pid_alive(pid):
                raise _refuse(path, what, pid) from None
            with contextlib.suppress(OSError):  # stale: its holder died
                path.unlink()
            continue
        os.write(fd, f"{os.getpid()}\n".encode("ascii"))
        return fd
    raise _refuse(path, what, lock_holder(path))
