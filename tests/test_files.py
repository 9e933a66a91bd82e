"""pog.io.files: atomic outputs get the permissions of an ordinary new file (0o666, or 0o777
for a library, less the umask), never the 0o600 of a temporary file; so do the entries of
the compile cache. The umask is set in subprocesses only, never in the test process."""

from __future__ import annotations

import os
import pathlib
import stat
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
ENV = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))


def run(code: str, *, cwd: pathlib.Path, umask: int, env: dict | None = None) -> None:
    done = subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env or ENV, umask=umask,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]


def mode(path: pathlib.Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.mark.parametrize("umask, file_mode, exec_mode", [(0o022, 0o644, 0o755),
                                                         (0o027, 0o640, 0o750),
                                                         (0o077, 0o600, 0o700)])
def test_atomic_writes_respect_the_umask(tmp_path, umask, file_mode, exec_mode):
    run("from pog.io import atomic_path, atomic_write\n"
        "from pog.io.files import current_umask\n"
        f"assert current_umask() == {umask:#o}, oct(current_umask())\n"
        "atomic_write('a.txt', 'text')\n"
        "with atomic_path('b.csv', suffix='.csv') as tmp:\n"
        "    tmp.write_text('1,2')\n"
        "with atomic_path('c.so', suffix='.so', mode=0o777) as tmp:\n"
        "    tmp.write_bytes(b'')\n", cwd=tmp_path, umask=umask)
    assert mode(tmp_path / "a.txt") == file_mode and mode(tmp_path / "b.csv") == file_mode
    assert mode(tmp_path / "c.so") == exec_mode
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.csv", "c.so"]


def test_compile_cache_entries_respect_the_umask(tmp_path):
    cache = tmp_path / "cache"
    env = dict(ENV, POG_CACHE_DIR=str(cache))
    run("import pog\n"
        "from pog.io import example_path, load_model\n"
        "m = pog.derive(load_model(example_path('rlc')))\n"
        "for backend in ('numpy', 'c'):\n"
        "    cm = pog.compile_model(m, backend=backend)\n"
        "    pog.simulate(cm, (0, 1e-3), {}, inputs={'V_in': 1.0})\n",
        cwd=tmp_path, umask=0o022, env=env)
    files = [p for p in cache.rglob("*") if p.is_file()]
    assert any(p.suffix == ".so" for p in files) and any(p.suffix == ".py" for p in files)
    for p in files:
        assert mode(p) == (0o755 if p.suffix == ".so" else 0o644), (p.name, oct(mode(p)))
    for d in [cache, *(p for p in cache.rglob("*") if p.is_dir())]:
        assert mode(d) & 0o077 in (0o055, 0o000), (d, oct(mode(d)))
