"""Resource limits: how much work a small input may ask for before pog refuses it.

A few lines of input can ask for unbounded work: a cycle lasting a day sampled every 10 ms,
a model file including another twice in a chain, an include naming ``/dev/zero``, a sweep of
10¹² cases. Each such request is measured *before* the work (the bytes of the output, the
included size, the case count) and refused above a limit with a message giving the measure
and how to reduce it or raise the limit. Every limit is read from an environment variable
when it is used, so a user raises it for one command (``POG_MAX_CASES=10000000 hewl
sweep ...``) without touching code:

========================== =================================================== ===========
variable                   what it bounds                                      default
========================== =================================================== ===========
``POG_MAX_OUTPUT_MEMORY``  the memory of a run's samples (bytes; ``4G``, …)    half the
                                                                               available
``POG_MAX_INCLUDE_DEPTH``  the depth of ``[include.*]`` chains of model files  16
``POG_MAX_INCLUDES``       the model files read for one model (with repeats)   1000
``POG_MAX_MODEL_BYTES``    the size of one model file, and of all files read   16M
                           for one model (bytes)
``POG_MAX_CASES``          the cases of one study space                        1000000
========================== =================================================== ===========
"""

from __future__ import annotations

import os
import re

from .errors import ModelError

__all__ = ["limit", "available_memory", "max_output_memory", "format_bytes", "DEFAULTS"]

#: the default of each limit (``None``: computed when asked, see :func:`max_output_memory`)
DEFAULTS: dict[str, int | None] = {
    "POG_MAX_OUTPUT_MEMORY": None,
    "POG_MAX_INCLUDE_DEPTH": 16,
    "POG_MAX_INCLUDES": 1000,
    "POG_MAX_MODEL_BYTES": 16 * 2**20,
    "POG_MAX_CASES": 1_000_000,
}

_SUFFIX = {"": 1, "k": 2**10, "m": 2**20, "g": 2**30, "t": 2**40}


def limit(name: str) -> int:
    """The limit ``name`` (one of :data:`DEFAULTS`): ``$name`` when set — a positive whole
    number, for sizes optionally with a binary suffix ``K``, ``M``, ``G``, ``T`` (``4G`` =
    4·2³⁰ bytes) — else its default. A malformed value is a :class:`~pog.errors.ModelError`
    naming the variable."""
    text = os.environ.get(name, "").strip()
    if not text:
        default = DEFAULTS[name]
        return max_output_memory_default() if default is None else default
    m = re.fullmatch(r"(\d+(?:\.\d*)?(?:[eE]\d+)?)\s*([kKmMgGtT]?)(?:i?[bB])?", text)
    value = float(m.group(1)) * _SUFFIX[m.group(2).lower()] if m else 0.0
    if not m or not 1 <= value < 2**63:
        raise ModelError(f"environment variable {name}={text!r} is not a positive whole "
                         "number", where=name, hint=f"e.g. {name}=" +
                         ("4G" if "MEMORY" in name or "BYTES" in name else "1000"))
    return int(value)


def available_memory() -> int | None:
    """The memory the system can still give (bytes): ``MemAvailable`` of
    ``/proc/meminfo``, else the physical memory; None when neither is known."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):
        return None


def max_output_memory_default() -> int:
    """Half the available memory (:func:`available_memory`), at least 256 MiB; 4 GiB when
    the available memory is unknown."""
    avail = available_memory()
    return 4 * 2**30 if avail is None else max(avail // 2, 256 * 2**20)


def max_output_memory() -> int:
    """The memory a run's samples may take (bytes): ``$POG_MAX_OUTPUT_MEMORY``, else
    :func:`max_output_memory_default`."""
    return limit("POG_MAX_OUTPUT_MEMORY")


def format_bytes(n: float) -> str:
    """``n`` bytes for people: ``1.5 GB`` (powers of 1024, one decimal)."""
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if abs(n) < 1024 or unit == "PB":
            return f"{n:.0f} B" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    raise AssertionError("unreachable")
