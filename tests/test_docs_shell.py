"""Every shell command of the README and of docs/ runs, and says what the page says it says.

The convention (docs/architecture.md, "Documentation"): a session at the shell is a
```` ```console ```` block; each command is a line starting with ``$ ``; the lines after it,
up to the next command, are what it prints (an ``…`` stands for text left out, a line of
``...`` or ``…`` for lines left out, numbers may differ, and only the lines shown are
checked, each found in the output in order). A command
whose output holds ``prog: error:`` must end with exit code 2, every other with 0. A
```` ```text ```` block is a transcript that cannot be replayed (a Ctrl-C, two runs at once,
a full disk): it is shown, never run. A block without a language that holds a ``pog`` or
``hewl`` command fails this test, so that no command escapes it.

``pog`` and ``hewl`` run inside the test process (:mod:`clirun`), in a fresh folder per
page where the files a page names as the user's own (``my_model.toml``, ``my_cycle.csv``)
exist; ``NAME=VALUE`` before a command sets an environment variable for it, ``a; b`` runs
both, and ``touch``, ``mkdir`` and ``cp`` are done directly. Commands that cost more than
about 20 s on a warm cache (a study or a comparison of whole cycles, and a command the page
marks with the comment ``# slow``) run in the slow tier.
"""

from __future__ import annotations

import os
import pathlib
import re
import shlex
import shutil

import pytest

import clirun

ROOT = pathlib.Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
PAGES = sorted(DOCS.glob("*.md")) + [ROOT / "README.md"]
_FENCE = re.compile(r"^```([A-Za-z]*)[^\n]*\n(.*?)^```", re.S | re.M)

#: a command whose first words are one of these is slow (> ~20 s warm, or a large share of
#: the default run's budget): slow tier only
SLOW = (("hewl", "sweep"), ("hewl", "compare"), ("hewl", "report"),
        ("hewl", "equations", "full"),
        # the same run as the tour's first, on another cycle
        ("hewl", "simulate", "--cycle", "my_cycle.csv"))


def _tools():
    from hewl.cli import main as hewl_main

    from pog.cli import main as pog_main
    return {"pog": pog_main, "hewl": hewl_main}


def _user_files(folder: pathlib.Path) -> None:
    """The files the pages call the user's own, made from what pog and hewl ship."""
    import hewl
    import pog

    shutil.copyfile(pog.example_path("dc_motor"), folder / "my_model.toml")
    shutil.copyfile(pathlib.Path(hewl.__file__).parent / "data" / "cycle_paper.csv",
                    folder / "my_cycle.csv")


def console_blocks(page: pathlib.Path) -> list[tuple[int, list[tuple[str, list[str]]]]]:
    """The ``console`` blocks of ``page``: ``(line, [(command, expected output lines)])``."""
    text = page.read_text(encoding="utf-8")
    out = []
    for m in _FENCE.finditer(text):
        if m.group(1) != "console":
            continue
        line = text[:m.start()].count("\n") + 1
        session: list[tuple[str, list[str]]] = []
        for ln in m.group(2).splitlines():
            if ln.startswith("$ "):
                session.append((ln[2:], []))
            elif ln.strip() and ln.strip() not in ("...", "…"):  # a line of … : left out
                assert session, f"{page.name}:{line}: output before the first '$ ' command"
                session[-1][1].append(ln)
        out.append((line, session))
    return out


def _expected(line: str) -> re.Pattern:
    """A loose pattern of a documented output line: spaces as any run of spaces, numbers as
    any number, ``…`` as any text."""
    parts = re.split(r"(…|\s+|[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?)", line.strip())
    rx = []
    for p in parts:
        if not p:
            continue
        if p == "…":
            rx.append(".*?")
        elif p.isspace():
            rx.append(r"\s+")
        elif re.fullmatch(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?", p):
            rx.append(r"[-+]?[\d.]+(?:e[-+]?\d+)?")
        else:
            rx.append(re.escape(p))
    return re.compile("".join(rx))


def _run_one(command: str, cwd: pathlib.Path, monkeypatch) -> tuple[int, str, str, str]:
    """Run one shell command line (no pipes or redirections): ``(code, stdout, stderr,
    tool)``."""
    words = shlex.split(command, comments=True)
    env = {}
    while words and re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*=.*", words[0]):
        k, v = words.pop(0).split("=", 1)
        env[k] = v
    assert words, f"no command in {command!r}"
    assert not any(w in ("|", ">", "<", "&", "&&", ">>") for w in words), \
        f"{command!r}: pipes and redirections are not replayed (make the block ```text)"
    tool, args = words[0], words[1:]
    if tool == "touch":
        for a in args:
            (cwd / a).touch()
        return 0, "", "", tool
    if tool == "mkdir":
        for a in args:
            if a != "-p":
                (cwd / a).mkdir(parents=True, exist_ok=True)
        return 0, "", "", tool
    if tool == "cp":
        shutil.copyfile(cwd / args[0], cwd / args[1])
        return 0, "", "", tool
    tools = _tools()
    assert tool in tools, f"{command!r}: only pog, hewl, touch, mkdir and cp are replayed"
    with monkeypatch.context() as m:
        for k, v in env.items():
            m.setenv(k, v)
        code, out, err = clirun.call(tools[tool], args)
    return code, out, err, tool


def _check(page: pathlib.Path, line: int, command: str, expected: list[str], cwd, monkeypatch):
    for part in [c.strip() for c in command.split(";") if c.strip()]:
        code, out, err, tool = _run_one(part, cwd, monkeypatch)
    where = f"{page.name}:{line}: $ {command}"
    if tool in ("pog", "hewl"):
        clirun.check_exit(shlex.split(command.split(";")[-1], comments=True), code, err, tool)
    wants_error = any(re.match(r"^\w+( \w+)?: error:", e) for e in expected)
    assert code == (2 if wants_error else 0), f"{where}: exit {code}\n{err[-1500:]}"
    shown = out + err
    pos = 0
    for e in expected:
        m = _expected(e).search(shown, pos)
        assert m, f"{where}: the page shows\n  {e}\nbut the command printed\n{shown[-3000:]}"
        pos = m.end()


def _slow(command: str) -> bool:
    """A study, a comparison, or a command the page marks ``# slow``."""
    if re.search(r"#\s*slow\b", command):
        return True
    words = [w for w in shlex.split(command, comments=True) if "=" not in w or
             w.startswith("-")]
    return any(tuple(words[:len(s)]) == s for s in SLOW)


def _cases(slow: bool):
    """The sessions of every page: for the default tier each session's fast commands (a
    session of slow commands only is left out); for the slow tier every session holding a
    slow command, whole (its later commands may need what the slow ones wrote)."""
    for page in PAGES:
        for line, session in console_blocks(page):
            has_slow = any(_slow(c) for c, _ in session)
            if slow and has_slow:
                yield pytest.param(page, line, session, id=f"{page.name}:{line}")
            elif not slow and not all(_slow(c) for c, _ in session):
                fast = [(c, e) for c, e in session if not _slow(c)]
                yield pytest.param(page, line, fast, id=f"{page.name}:{line}")


@pytest.fixture
def folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    _user_files(tmp_path)
    return tmp_path


def _replay(page, line, session, folder, monkeypatch):
    for command, expected in session:
        _check(page, line, command, expected, folder, monkeypatch)


@pytest.mark.parametrize("page, line, session", list(_cases(slow=False)))
def test_shell_session_runs(page, line, session, folder, monkeypatch):
    _replay(page, line, session, folder, monkeypatch)


@pytest.mark.slow
@pytest.mark.parametrize("page, line, session", list(_cases(slow=True)))
def test_slow_shell_session_runs(page, line, session, folder, monkeypatch):
    _replay(page, line, session, folder, monkeypatch)


def test_no_command_hides_outside_a_console_block():
    """A block without a language, or a ``bash``/``sh`` block outside the README's Quick
    start (which CI runs itself), must not hold a ``pog`` or ``hewl`` command line."""
    bad = []
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        quick = re.search(r"^## Quick start$(.*?)^## ", text, re.S | re.M)
        for m in _FENCE.finditer(text):
            if m.group(1) not in ("", "bash", "sh", "shell"):
                continue
            if quick and quick.start(1) <= m.start() < quick.end(1):
                continue
            for ln in m.group(2).splitlines():
                if re.match(r"^\s*(\$ )?(\w+=\S+ )*(pog|hewl) [a-z-]", ln):
                    line = text[:m.start()].count("\n") + 1
                    bad.append(f"{page.name}:{line}: {ln.strip()[:70]}")
    assert not bad, "shell commands outside ```console blocks:\n" + "\n".join(bad)


def test_the_loose_match_is_loose_only_where_it_says():
    rx = _expected("hewl: error: --out 'f' is a file, … folder")
    assert rx.search("hewl: error: --out 'f' is a file, not a folder (give …)")
    assert not rx.search("hewl: error: --out 'g' is a file, not a folder")
    assert _expected("fuel  316.0 g").search("fuel 311.93 g")
    assert not _expected("fuel 316.0 g").search("fuel 316.0 kg")


def test_every_page_with_commands_has_them_run():
    """The README's tour and the model-file page have console sessions (a page converted
    back to bare blocks would silently stop being tested)."""
    for name in ("README.md", "model-files.md", "errors.md"):
        page = ROOT / name if name == "README.md" else DOCS / name
        assert console_blocks(page), name
    assert os.path.exists(DOCS / "architecture.md")
