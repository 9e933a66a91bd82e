"""What a long-running step tells its user while it runs: progress bars and the log.

A bar (:func:`bar`) is a tqdm bar on stderr when stderr is a terminal and nothing asked for
quiet (:func:`set_quiet`, the commands' ``--quiet``, or the environment variable
``POG_QUIET=1``); otherwise it is a silent stand-in with the same methods, so that callers
never test for it. Diagnostics go through :mod:`logging`: the ``pog`` logger and its
children (``pog.compile``, ``pog.simulation``, …), ``hewl`` likewise. A library leaves the
handlers to the application; the command-line tools install one with
:func:`console_logging` (``prog: message`` on stderr, warnings and worse; ``--quiet``:
errors only).
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import sys
from typing import Any, Iterator

__all__ = ["bar", "new_bar", "enabled", "set_quiet", "is_quiet", "console_logging", "logger"]

_quiet = False


def set_quiet(quiet: bool = True) -> None:
    """Silence (or allow again) every progress bar of this process."""
    global _quiet
    _quiet = bool(quiet)


def is_quiet() -> bool:
    """Whether bars are silenced: :func:`set_quiet`, or ``POG_QUIET`` set to a non-empty
    value other than ``0``."""
    return _quiet or os.environ.get("POG_QUIET", "") not in ("", "0")


def enabled(requested: bool | None = None) -> bool:
    """Whether to show a bar: ``requested`` when given, else stderr is a terminal and
    nothing asked for quiet."""
    if requested is not None:
        return bool(requested)
    if is_quiet():
        return False
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):  # a replaced or closed stderr
        return False


class _Silent:
    """The stand-in for a bar that is not shown: every tqdm method used here, doing
    nothing."""

    n: float = 0

    def update(self, n: float = 1) -> None:
        self.n += n

    def set_description_str(self, text: str) -> None:
        pass

    def set_postfix_str(self, text: str) -> None:
        pass

    def refresh(self) -> None:
        pass

    def close(self) -> None:
        pass


def new_bar(total: float | None, desc: str, *, unit: str = "it", show: bool | None = None,
            leave: bool = False, initial: float = 0) -> Any:
    """A progress bar of ``total`` steps labelled ``desc`` (close it when done): tqdm on
    stderr when :func:`enabled` (``show`` forces it on or off), else a silent stand-in."""
    if not enabled(show):
        return _Silent()
    try:
        from tqdm import tqdm
    except ImportError:  # tqdm is a dependency, but a stripped install may lack it
        return _Silent()
    # a terminal that reports no size (0 × 0: a new pseudo-terminal, some CI runners) would
    # get no bar at all from tqdm: take the usual 80 × 24 then
    size = shutil.get_terminal_size((80, 24))
    return tqdm(total=total, desc=desc, unit=unit, leave=leave, file=sys.stderr,
                ncols=size.columns, nrows=size.lines, initial=initial)


@contextlib.contextmanager
def bar(total: float | None, desc: str, *, unit: str = "it", show: bool | None = None,
        leave: bool = False) -> Iterator[Any]:
    """:func:`new_bar` for the block, closed when it ends."""
    b = new_bar(total, desc, unit=unit, show=show, leave=leave)
    try:
        yield b
    finally:
        b.close()


def logger(name: str) -> logging.Logger:
    """The logger of a module: ``logger(__name__)`` (``pog.compile.pipeline`` → a child of
    ``pog``)."""
    return logging.getLogger(name)


class _StderrHandler(logging.Handler):
    """Writes each record to the ``sys.stderr`` of the moment it is emitted (so that a
    redirected stderr, as in tests, receives it)."""

    def __init__(self, prog: str):
        super().__init__()
        self.prog = prog

    def emit(self, record: logging.LogRecord) -> None:
        try:
            level = "" if record.levelno < logging.WARNING else \
                f"{record.levelname.lower()}: "
            sys.stderr.write(f"{self.prog}: {level}{record.getMessage()}\n")
        except Exception:  # pragma: no cover - logging must never raise
            self.handleError(record)


@contextlib.contextmanager
def console_logging(prog: str, *, quiet: bool = False, loggers: tuple[str, ...] = ("pog",)
                    ) -> Iterator[None]:
    """For a command's run: the records of ``loggers`` (and their children) as
    ``prog: level: message`` lines on stderr, warnings and worse (``quiet``: errors only),
    and, with ``quiet``, no progress bars. Restored when the block ends."""
    handler = _StderrHandler(prog)
    saved = []
    for name in loggers:
        log = logging.getLogger(name)
        saved.append((log, log.level, log.propagate))
        log.addHandler(handler)
        log.setLevel(logging.ERROR if quiet else logging.WARNING)
        log.propagate = False
    was_quiet = _quiet
    if quiet:
        set_quiet(True)
    try:
        yield
    finally:
        set_quiet(was_quiet)
        for log, level, propagate in saved:
            log.removeHandler(handler)
            log.setLevel(level)
            log.propagate = propagate
