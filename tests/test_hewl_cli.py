"""The ``hewl`` command as a user runs it, in a subprocess: ``--version``, ``python -m hewl``,
the shipped cycles that no local file hides, and the mistakes that used to end in a
traceback — each now one line ``hewl: error: ...`` with the fix and exit status 2, found
before the run, not after it.

Compiled models are shared with the other tests through the default compile cache (the
subprocesses inherit the environment), so a run of the rigid model takes a few seconds.
"""

from __future__ import annotations

import json
import os
import pathlib
import shutil
import stat
import subprocess
import sys
import tempfile

import pytest

import pog
from hewl.cycle import load_cycle, shipped_cycles

ROOT = pathlib.Path(__file__).resolve().parent.parent
ENV = dict(os.environ, PYTHONPATH=os.pathsep.join(
    [str(ROOT), str(ROOT / "models"), os.environ.get("PYTHONPATH", "")]))
QUICK = ("--model", "rigid", "--no-figures")
#: a 2 s cycle (the one of tests/test_hewl_outputs.py): for the runs whose outcome does not
#: depend on the cycle, so that they cost a second of simulation and not 89 s of cycle
CYCLE = "t [s],v [km/h]\n0,0\n2,5\n"


def short_cycle(folder: pathlib.Path) -> str:
    """The 2 s cycle written into ``folder``, as the path to give ``--cycle``."""
    (folder / "mine.csv").write_text(CYCLE)
    return "./mine.csv"


def hewl(*argv: str, cwd: pathlib.Path, env: dict | None = None, timeout: float = 600,
         **kwargs) -> subprocess.CompletedProcess:
    """``python -m hewl ARGV`` in ``cwd`` with this checkout first on the path."""
    return subprocess.run([sys.executable, "-m", "hewl", *argv], cwd=cwd, env=env or ENV,
                          capture_output=True, text=True, timeout=timeout, **kwargs)


def one_line_error(done: subprocess.CompletedProcess, *words: str) -> str:
    """The run failed with status 2 and exactly one line ``hewl: error: ...`` holding
    ``words``, no traceback, and no run (nothing on stdout)."""
    assert done.returncode == 2, done.stderr[-3000:]
    assert "Traceback" not in done.stderr, done.stderr[-3000:]
    lines = [ln for ln in done.stderr.splitlines() if ln.startswith("hewl: error:")]
    assert len(lines) == 1, done.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert done.stdout == "", done.stdout[-1000:]
    return lines[0]


# ----------------------------------------------------------------------------------------
# --version, python -m hewl
# ----------------------------------------------------------------------------------------

def test_version_and_python_dash_m_hewl(tmp_path):
    done = hewl("--version", cwd=tmp_path)
    assert done.returncode == 0 and done.stdout.strip() == f"hewl {pog.__version__}"
    done = hewl("equations", "planetary", cwd=tmp_path)
    assert done.returncode == 0 and "planetary" in done.stdout
    script = pathlib.Path(sys.executable).with_name("hewl")
    if script.exists():  # the installed console script
        done = subprocess.run([str(script), "--version"], cwd=tmp_path, env=ENV,
                              capture_output=True, text=True, timeout=120)
        assert done.returncode == 0 and done.stdout.strip() == f"hewl {pog.__version__}"


# ----------------------------------------------------------------------------------------
# shipped cycles win over local files of the same name
# ----------------------------------------------------------------------------------------

def test_a_local_file_or_folder_does_not_hide_a_shipped_cycle(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "paper").mkdir()
    (tmp_path / "realistic").write_text("not a cycle\n")
    for name in ("paper", "realistic"):
        c = load_cycle(name)
        assert c.name == name and pathlib.Path(c.source) == shipped_cycles()[name]
    with pytest.raises(pog.ModelFileError, match="cannot read header"):  # asked for by path
        load_cycle("./realistic")
    with pytest.raises(pog.ModelFileError, match="not a cycle file"):
        load_cycle("./paper")
    (tmp_path / "mine.csv").write_text("t [s],v [km/h]\n0,0\n2,5\n")
    assert load_cycle("mine.csv").duration == 2.0


def test_simulate_after_an_output_folder_named_paper(tmp_path):
    """``hewl simulate --out paper`` used to make the next ``hewl simulate`` fail with
    "Is a directory". (The first run only makes the folder: any cycle does.)"""
    first = hewl("simulate", *QUICK, "--cycle", short_cycle(tmp_path), "--out", "paper",
                 cwd=tmp_path)
    assert first.returncode == 0, first.stderr[-3000:]
    second = hewl("simulate", *QUICK, "--out", "next", cwd=tmp_path)
    assert second.returncode == 0, second.stderr[-3000:]
    assert json.loads((tmp_path / "next" / "summary.json").read_text())["cycle"] == "paper"


# ----------------------------------------------------------------------------------------
# outputs respect the umask
# ----------------------------------------------------------------------------------------

def test_outputs_respect_the_umask(tmp_path):
    # every figure is written whatever the cycle: the short one writes the same files
    done = hewl("simulate", "--model", "rigid", "--cycle", short_cycle(tmp_path), "--out",
                "run", cwd=tmp_path, umask=0o022)
    assert done.returncode == 0, done.stderr[-3000:]
    out = tmp_path / "run"
    names = sorted(p.name for p in out.iterdir())
    assert names == ["fig10.png", "fig7.png", "fig8.png", "fig9.png", "fig_electric.png",
                     "results.csv",
                     "summary.json"]
    assert stat.S_IMODE(out.stat().st_mode) == 0o755
    for p in out.iterdir():
        assert stat.S_IMODE(p.stat().st_mode) == 0o644, (p.name, oct(p.stat().st_mode))


# ----------------------------------------------------------------------------------------
# mistakes that used to end in a traceback
# ----------------------------------------------------------------------------------------

def test_out_is_a_file(tmp_path):
    (tmp_path / "f").touch()
    one_line_error(hewl("simulate", *QUICK, "--out", "f", cwd=tmp_path), "--out 'f'",
                   "is a file", "folder")
    one_line_error(hewl("simulate", *QUICK, "--out", "f/sub", cwd=tmp_path), "inside the file")


def _unwritable_folder(tmp_path: pathlib.Path) -> pathlib.Path:
    """A folder this process cannot write into: a read-only one, or (for root, who may
    write anywhere the file system allows) /sys."""
    if os.geteuid() != 0:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        return ro
    sys_dir = pathlib.Path("/sys")
    try:
        with tempfile.TemporaryFile(dir=sys_dir):
            pass
    except OSError:
        return sys_dir
    pytest.skip("no folder here refuses writing")


def test_a_read_only_out_is_found_before_the_run(tmp_path):
    ro = _unwritable_folder(tmp_path)
    try:
        line = one_line_error(hewl("simulate", *QUICK, "--out", str(ro / "run"), cwd=tmp_path),
                              "cannot write into", str(ro))
        assert "choose a folder you may write to" in line
    finally:
        if ro.is_relative_to(tmp_path):
            ro.chmod(0o755)


def test_inconsistent_set_points_name_both(tmp_path):
    line = one_line_error(hewl("simulate", *QUICK, "--out", "o", "--set", "V_s_min=390",
                               "--set", "V_s_ref=300", cwd=tmp_path),
                          "V_s_low = 670 V is not below V_s_ref = 300 V", "V_s_min = 390")
    assert "--set" in line
    assert not (tmp_path / "o").exists()


def test_a_closed_pipe_ends_quietly(tmp_path):
    """``hewl equations full | head -1`` used to print a BrokenPipeError traceback."""
    proc = subprocess.Popen([sys.executable, "-m", "hewl", "equations", "full"], cwd=tmp_path,
                            env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    proc.stdout.close()  # the reader goes away before hewl writes anything
    err = proc.stderr.read()
    assert proc.wait(timeout=300) == 141 and err == "", err


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
def test_a_full_disk_is_one_line(tmp_path):
    with open("/dev/full", "w") as full:
        done = subprocess.run([sys.executable, "-m", "hewl", "equations", "planetary"],
                              cwd=tmp_path, env=ENV, stdout=full, stderr=subprocess.PIPE,
                              text=True, timeout=300)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert done.stderr.strip() == "hewl: error: cannot write the output: No space left on device"


def _cache_without_libraries(dest: pathlib.Path, cycle: str) -> pathlib.Path:
    """A compile cache in ``dest`` holding the default cache's entries (the derivations and
    the generated code, among them the rigid model's on ``cycle``) but no compiled C
    library: nothing is compiled for the C compiler yet, and the minutes of a cold
    derivation of the wheel loader are not spent again (a cold build of it is the test of
    an unusable cache in tests/test_cache.py)."""
    from hewl.simulation import simulate_hewl
    from pog.compile.cache import cache_dir

    simulate_hewl(cycle, kind="rigid")  # the rigid model's entry in the default cache
    dest.mkdir()
    for p in cache_dir().iterdir():
        if p.is_file() and not p.name.endswith((".so", ".so.json", ".lock")):
            shutil.copy2(p, dest / p.name)
    return dest


def test_a_C_compiler_that_does_not_exist_is_named(tmp_path):
    """``CC=/nonexistent hewl simulate`` (with nothing compiled yet) used to end in a
    FileNotFoundError traceback. Either it is one line naming CC, or, where pog falls back
    to numpy when the C build fails, one warning naming it."""
    cycle = short_cycle(tmp_path)
    cache = _cache_without_libraries(tmp_path / "cache", str(tmp_path / "mine.csv"))
    env = dict(ENV, CC="/nonexistent", POG_CACHE_DIR=str(cache))
    # the compile does not depend on the cycle (a run-time table): the short one suffices
    done = hewl("simulate", *QUICK, "--cycle", cycle, "--out", "o", cwd=tmp_path, env=env)
    assert "Traceback" not in done.stderr, done.stderr[-3000:]
    if done.returncode == 2:
        line = one_line_error(done, "CC='/nonexistent'", "cannot be run")
        assert "unset it" in line
    else:
        assert done.returncode == 0, done.stderr[-3000:]
        assert any(ln.startswith("hewl: warning:") and "/nonexistent" in ln
                   for ln in done.stderr.splitlines()), done.stderr


def test_an_unreachable_scheduler_is_one_line(tmp_path):
    """``--scheduler tcp://127.0.0.1:9`` used to end in an OSError traceback."""
    pytest.importorskip("distributed")
    env = dict(ENV, DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT="2s")
    done = hewl("sweep", "--param", "Delta_T=15:25:2", "--scheduler", "tcp://127.0.0.1:9",
                "--out", "sw", "--no-figures", cwd=tmp_path, env=env)
    one_line_error(done, "cannot reach the Dask scheduler 'tcp://127.0.0.1:9'", "dask scheduler")
