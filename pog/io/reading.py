"""Reading model files within limits: a regular file of bounded size, and a bounded number
and depth of ``[include.*]`` files for one model.

Why: a model file of two lines that includes another twice, fifteen files deep, asks for
2¹⁵ copies; ``file = "/dev/zero"`` never ends. Each file is checked (``stat``) before it
is read, and the includes of one model share one :class:`ReadBudget`. The limits are
those of :mod:`pog.limits`: ``POG_MAX_MODEL_BYTES``, ``POG_MAX_INCLUDES``,
``POG_MAX_INCLUDE_DEPTH``.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import stat

from ..errors import ModelError
from ..limits import format_bytes, limit

__all__ = ["ReadBudget", "Refused", "read_model_text"]


class Refused(ModelError):
    """A file refused before it was read (the reader adds where it was named)."""


@dataclasses.dataclass
class ReadBudget:
    """What the files of one model have used so far: how many were read (each repeat
    counts) and their bytes."""

    files: int = 0
    bytes: int = 0

    def enter(self, chain: tuple[str, ...]) -> None:
        """Count one more included file, at the end of the include ``chain`` (the names
        from the top file down to it); :class:`Refused` past the depth or count limit."""
        depth, most = len(chain) - 1, limit("POG_MAX_INCLUDE_DEPTH")
        if depth > most:
            raise Refused(f"includes nested {depth} deep, more than {most}: "
                             + _chain(chain), hint="flatten the includes, or raise "
                             "POG_MAX_INCLUDE_DEPTH")
        self.files += 1
        most = limit("POG_MAX_INCLUDES")
        if self.files > most:
            raise Refused(f"more than {most} included files for one model (a file "
                             "included twice counts twice): " + _chain(chain),
                             hint="include a file once and share its parameters, or raise "
                                  "POG_MAX_INCLUDES")


def _chain(chain: tuple[str, ...]) -> str:
    """``include chain a.toml → b.toml → …`` (relative to the folder all share, the
    middle elided when long)."""
    try:
        common = os.path.commonpath([os.path.dirname(c) for c in chain])
    except ValueError:  # absolute and relative names mixed
        common = ""
    names = [os.path.relpath(c, common) if common else c for c in chain]
    shown = names if len(names) <= 8 else [*names[:3], "…", *names[-4:]]
    return "include chain " + " → ".join(shown)


def _check_file(info: os.stat_result, most: int, used: int) -> None:
    if not stat.S_ISREG(info.st_mode):
        kind = "a folder" if stat.S_ISDIR(info.st_mode) else \
            "a device" if stat.S_ISCHR(info.st_mode) or stat.S_ISBLK(info.st_mode) else \
            "a pipe or socket" if stat.S_ISFIFO(info.st_mode) or \
            stat.S_ISSOCK(info.st_mode) else "not a regular file"
        raise Refused(f"is {kind}, not a regular file",
                         hint="a model file is a .toml text file")
    if info.st_size > most - used:
        what = "it exceeds" if not used else \
            f"it and the {format_bytes(used)} read before exceed"
        raise Refused(f"has {format_bytes(info.st_size)}; {what} "
                         f"the limit of {format_bytes(most)} for a model",
                         hint="a model file is a few kB of text; raise "
                              "POG_MAX_MODEL_BYTES if this one is meant")


def read_model_text(path: pathlib.Path, budget: ReadBudget | None = None) -> str:
    """The text of the model file ``path`` (UTF-8): refused before reading unless it is a
    regular file of at most ``POG_MAX_MODEL_BYTES`` (default 16 MiB), which the files of
    one model (``budget``) may not exceed together either. Raises ``OSError`` /
    ``UnicodeDecodeError`` as reading does, and :class:`Refused` for a refused file, its
    message to follow the file's name ("is a device, not a regular file")."""
    most = limit("POG_MAX_MODEL_BYTES")
    used = budget.bytes if budget is not None else 0
    # stat before opening (opening a pipe waits for a writer), and what was opened again
    _check_file(os.stat(path), most, used)
    with open(path, "rb") as f:
        _check_file(os.fstat(f.fileno()), most, used)
        data = f.read(most - used + 1)  # a file that grows while read is cut here
    if len(data) > most - used:
        raise Refused(f"grew past the limit of {format_bytes(most)} while "
                         "being read", hint="raise POG_MAX_MODEL_BYTES")
    if budget is not None:
        budget.bytes += len(data)
    return data.decode("utf-8")
