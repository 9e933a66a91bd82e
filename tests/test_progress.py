"""Progress bars appear on a terminal and nowhere else; diagnostics go through logging.

The terminal is a pseudo-terminal around a child process (a bar is drawn only when stderr
is a TTY); the same program with stderr on a pipe must print no bar at all.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import pathlib
import subprocess
import sys

import pytest

import clirun
import pog
from pog import progress

ROOT = pathlib.Path(__file__).resolve().parent.parent

# a compile that misses the cache (a fresh cache folder) takes long enough to show its bar
_COMPILE = """
import sys, pog
g = pog.Graph("rc_bar")
g.parameter("R", 2.0); g.parameter("C", 0.5)
g.add(pog.EffortSource("V", input="V_in"), pog.Resistor("R1", "R"),
      pog.Capacitor("C1", "C", state="v"))
g.chain("V", "R1", "C1")
pog.compile_model(pog.derive(g), backend="numpy", cache_dir=sys.argv[1])
print("done")
"""


def _env(tmp_path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), str(ROOT / "models"),
                                         env.get("PYTHONPATH", "")])
    env.pop("POG_QUIET", None)
    env["COLUMNS"] = "100"
    return env


def _in_pty(args, env, timeout=120) -> str:
    """Run ``args`` with stdin, stdout and stderr on a pseudo-terminal; all it wrote."""
    pty = pytest.importorskip("pty")
    import fcntl
    import struct
    import termios

    master, slave = pty.openpty()
    # a new pseudo-terminal is 0 columns wide, where tqdm draws nothing: make it 100 wide
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    proc = subprocess.Popen(args, stdin=slave, stdout=slave, stderr=slave, env=env)
    os.close(slave)
    chunks = []
    try:
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:  # EIO: the child closed the terminal
                break
            if not data:
                break
            chunks.append(data)
    finally:
        os.close(master)
        proc.wait(timeout=timeout)
    assert proc.returncode == 0, b"".join(chunks).decode(errors="replace")[-2000:]
    return b"".join(chunks).decode(errors="replace")


def test_a_compile_shows_a_bar_on_a_terminal_only(tmp_path):
    env = _env(tmp_path)
    tty = _in_pty([sys.executable, "-c", _COMPILE, str(tmp_path / "c1")], env)
    assert "compiling rc_bar" in tty and "done" in tty, tty
    piped = subprocess.run([sys.executable, "-c", _COMPILE, str(tmp_path / "c2")], env=env,
                           capture_output=True, text=True, timeout=120)
    assert piped.returncode == 0, piped.stderr
    assert piped.stdout.strip() == "done" and piped.stderr == "", piped.stderr


def test_the_bar_follows_the_terminal_and_quiet(monkeypatch):
    class Tty:
        def isatty(self):
            return True

        def write(self, s):
            return len(s)

        def flush(self):
            pass

    monkeypatch.setattr(sys, "stderr", Tty())
    monkeypatch.delenv("POG_QUIET", raising=False)
    assert progress.enabled() and not progress.enabled(False)
    monkeypatch.setenv("POG_QUIET", "1")
    assert not progress.enabled() and progress.enabled(True)
    monkeypatch.delenv("POG_QUIET")
    progress.set_quiet()
    try:
        assert not progress.enabled()
        with progress.bar(3, "x") as b:  # the stand-in takes the calls a tqdm bar takes
            b.update()
            b.set_postfix_str("y")
    finally:
        progress.set_quiet(False)


def test_command_diagnostics_are_log_records_with_the_command_name(tmp_path, monkeypatch):
    """``hewl`` reports a redirected output folder through the ``hewl`` logger (a warning
    record, written as ``hewl: warning: …`` by the command), and every command takes
    ``--quiet``."""
    from hewl.cli import main, output_folder

    monkeypatch.chdir(tmp_path)
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "x.txt").write_text("kept")
    records = []

    class Keep(logging.Handler):
        def emit(self, record):
            records.append(record)

    h = Keep()
    logging.getLogger("hewl").addHandler(h)
    try:
        assert output_folder("out", False) == pathlib.Path("out-2")
    finally:
        logging.getLogger("hewl").removeHandler(h)
    assert [r.levelno for r in records] == [logging.WARNING]
    assert "writing to out-2" in records[0].getMessage()
    (tmp_path / "out-2").mkdir()
    (tmp_path / "out-2" / "x.txt").write_text("kept")
    err = io.StringIO()
    with contextlib.redirect_stderr(err), progress.console_logging("hewl", loggers=("hewl",)):
        output_folder("out", False)  # as the command runs it: one line on stderr
    assert err.getvalue() == ("hewl: warning: out exists; writing to out-3 (use --force to "
                              "overwrite)\n"), err.getvalue()

    code, out, _ = clirun.call(main, ["compare", "--quiet", "--help"])
    assert code == 0 and "--quiet" in out


def test_console_logging_writes_prog_lines_and_quiet_keeps_errors(capsys):
    log = logging.getLogger("pog.test_progress")
    with progress.console_logging("pog"):
        log.info("not shown")
        log.warning("shown")
    with progress.console_logging("pog", quiet=True):
        assert not progress.enabled()  # --quiet: no bar, even on a terminal
        log.warning("hidden")
        log.error("kept")
    assert not progress.is_quiet()
    err = capsys.readouterr().err
    assert err == "pog: warning: shown\npog: error: kept\n", err
