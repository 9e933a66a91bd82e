"""Command lines run inside the test process, seen as a shell would see them."""

from __future__ import annotations

import contextlib
import io
import re
from typing import Callable, Sequence


def call(main: Callable[[list[str]], int], argv: Sequence[str]) -> tuple[int, str, str]:
    """``main(argv)``: its exit code (argparse's own errors and ``--help`` exit through
    SystemExit, usage errors with 2), stdout and stderr."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(argv))
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 2
    return code, out.getvalue(), err.getvalue()


def check_exit(argv: Sequence[str], code: int, err: str, prog: str) -> None:
    """A command ends with exit 0, or exit 2 with exactly one ``prog: error:`` line, the
    last on stderr; never with a traceback or another code."""
    assert "Traceback" not in err and code in (0, 2), (list(argv), code, err[-800:])
    if code == 2:
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert lines, (list(argv), "exit code 2 without a message")
        assert re.match(rf"^{prog}( \w+)?: error: ", lines[-1]), (list(argv), lines[-1])
        assert sum(bool(re.match(rf"^{prog}( \w+)?: error:", ln)) for ln in lines) == 1, err
