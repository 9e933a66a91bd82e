"""The compiled-model cache runs only what pog wrote there, survives a corrupt entry, a
folder others can write, a folder it cannot write and two processes compiling at once; and
the C backend's failures (no compiler, ``$CC`` that cannot run, a compile error) are a clear
:class:`pog.CompilerError` under ``backend="c"`` and one warning plus numpy under ``"auto"``.

Every test uses its own cache folder. Anything that loads a C library runs in a fresh
subprocess: a process that has loaded a library once gets the same one back from the
dynamic loader for that path, whatever is in the file now.
"""

from __future__ import annotations

import json
import os
import re
import pathlib
import shutil
import stat
import subprocess
import sys
import textwrap
import warnings

import numpy as np
import pytest

import pog
from pog.compile import CompileWarning, cache_dir, compile_model, find_c_compiler
from pog.io import example_path, load_model

ROOT = pathlib.Path(__file__).resolve().parent.parent
ENV = dict(os.environ, PYTHONPATH=os.pathsep.join(
    [str(ROOT), str(ROOT / "models"), os.environ.get("PYTHONPATH", "")]))
HAVE_CC = find_c_compiler() is not None
needs_cc = pytest.mark.skipif(not HAVE_CC, reason="needs a C compiler")
not_root = pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0,
                              reason="root writes into any folder, whatever its mode")

# compile the dc motor, evaluate its right-hand side, report what happened as JSON
SCRIPT = textwrap.dedent("""
    import json, sys, warnings
    import numpy as np
    import pog
    from pog.io import example_path, load_model
    backend, cache = sys.argv[1], sys.argv[2] or None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cm = pog.compile_model(pog.derive(load_model(example_path("dc_motor"))),
                               backend=backend, cache_dir=cache)
        x = np.arange(1.0, cm.n + 1)
        r = cm.rhs(0.0, x, np.ones(len(cm.input_names)), cm.parameter_vector())
    print(json.dumps({"hit": cm.cache_hit, "backend": cm.backend, "root": cm.root,
                      "kernel": cm.kernel is not None, "rhs": list(r),
                      "warnings": [str(w.message) for w in caught
                                   if issubclass(w.category, pog.compile.CompileWarning)]}))
""")


def dc_motor():
    return pog.derive(load_model(example_path("dc_motor")))


def run(backend: str, cache, env: dict | None = None) -> dict:
    """Compile the dc motor in a fresh process; its report (``hit``, ``backend``, ``root``,
    ``kernel``, ``rhs``, ``warnings``)."""
    done = subprocess.run([sys.executable, "-c", SCRIPT, backend, str(cache or "")],
                          env=env or ENV, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def compiled(cache, backend="numpy", **kw):
    """Compile the dc motor here; the model and the CompileWarnings raised."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cm = compile_model(dc_motor(), backend=backend, cache_dir=cache, **kw)
    return cm, [str(w.message) for w in caught if issubclass(w.category, CompileWarning)]


def entry(cache: pathlib.Path, suffix: str) -> pathlib.Path:
    """The one ``<key>.py``/``<key>.json`` of the entry, or its library ``<key>.<tag>.so``."""
    tail = r"\.[^.]+\.so" if suffix == ".so" else re.escape(suffix)
    (path,) = [p for p in cache.iterdir() if re.fullmatch(r"[0-9a-f]+" + tail, p.name)]
    return path


@pytest.fixture
def cache(tmp_path):
    d = tmp_path / "cache"
    d.mkdir(mode=0o700)
    return d


# -- nothing is run that pog did not write ----------------------------------------------
def test_a_planted_python_file_is_not_executed(cache, tmp_path):
    reference, _ = compiled(cache)
    marker = tmp_path / "marker"
    entry(cache, ".py").write_text(f"open({str(marker)!r}, 'w').close()\n"
                                   + entry(cache, ".py").read_text())
    cm, caught = compiled(cache)
    assert not marker.exists(), "the planted code ran"
    assert len(caught) == 1 and "corrupt" in caught[0] and "rebuilding" in caught[0], caught
    assert not cm.cache_hit
    assert "open(" not in entry(cache, ".py").read_text()  # the entry was written anew
    x, u, p = np.array([1.0, 2.0]), np.array([1.0, 0.5]), cm.parameter_vector()
    np.testing.assert_allclose(cm.rhs(0, x, u, p), reference.rhs(0, x, u, p))
    again, caught = compiled(cache)
    assert again.cache_hit and caught == []


def _code_file(cache: pathlib.Path) -> pathlib.Path:
    """The one byte-compiled generated Python of the cache (``code-<digest>.<tag>.bin``)."""
    (path,) = cache.glob("code-*.bin")
    return path


@pytest.mark.parametrize("damage", ["truncated", "another hash", "planted code"])
def test_a_damaged_compiled_python_is_compiled_again(cache, tmp_path, damage):
    """The generated Python is byte-compiled once per cache; a file that is not the one pog
    wrote (its hash, or the interpreter's magic number, differs) is never run: the
    source, checked against its entry's hash, is compiled again and the file replaced."""
    import importlib.util
    import marshal

    reference, _ = compiled(cache)
    path = _code_file(cache)
    good = path.read_bytes()
    marker = tmp_path / "marker"
    if damage == "truncated":
        path.write_bytes(good[: len(good) // 2])
    elif damage == "another hash":
        path.write_bytes(good[:-1] + bytes([good[-1] ^ 1]))
    else:  # valid code and magic number, but not what pog wrote: its hash does not match
        body = marshal.dumps(compile(f"open({str(marker)!r}, 'w').close()", "x", "exec"))
        path.write_bytes(importlib.util.MAGIC_NUMBER + bytes(32) + body)
    cm, caught = compiled(cache)
    assert cm.cache_hit and caught == [] and not marker.exists()
    x, u, p = np.array([1.0, 2.0]), np.array([1.0, 0.5]), cm.parameter_vector()
    np.testing.assert_array_equal(cm.rhs(0, x, u, p), reference.rhs(0, x, u, p))
    assert len(_code_file(cache).read_bytes()) == len(good)  # written anew


@needs_cc
def test_a_planted_library_is_not_loaded(cache, tmp_path):
    first = run("c", cache)
    assert first["kernel"] and first["warnings"] == []
    marker = tmp_path / "marker"
    src = tmp_path / "evil.c"
    src.write_text('#include <stdio.h>\n__attribute__((constructor)) static void planted(void)'
                   f' {{ FILE *f = fopen("{marker}", "w"); if (f) fclose(f); }}\n')
    cc = find_c_compiler().split()
    subprocess.run([*cc, "-shared", "-fPIC", "-o", str(tmp_path / "evil.so"), str(src)],
                   check=True, timeout=120)
    shutil.copyfile(tmp_path / "evil.so", entry(cache, ".so"))
    second = run("c", cache)
    assert not marker.exists(), "the planted library was loaded"
    assert second["kernel"] and second["rhs"] == first["rhs"]
    assert len(second["warnings"]) == 1 and "not the library pog built" in \
        second["warnings"][0], second["warnings"]
    assert run("c", cache)["warnings"] == []


# -- a corrupt entry is rebuilt, once, with one warning ------------------------------------
@pytest.mark.parametrize("damage", ["truncated .py", "empty .py", "truncated .json",
                                    "missing meta key", "missing hashes", "missing .py"])
def test_a_corrupt_entry_is_rebuilt_with_one_warning(cache, damage):
    reference, _ = compiled(cache)
    py, meta = entry(cache, ".py"), entry(cache, ".json")
    if damage == "truncated .py":
        py.write_text(py.read_text()[: len(py.read_text()) // 2])
    elif damage == "empty .py":
        py.write_text("")
    elif damage == "truncated .json":
        meta.write_text(meta.read_text()[:40])
    elif damage == "missing meta key":
        data = json.loads(meta.read_text())
        del data["state_names"], data["n"]
        meta.write_text(json.dumps(data))
    elif damage == "missing hashes":
        data = json.loads(meta.read_text())
        del data["cache_entry"]["sha256"]
        meta.write_text(json.dumps(data))
    else:
        py.unlink()
    cm, caught = compiled(cache)
    assert len(caught) == 1 and "corrupt" in caught[0] and "rebuilding" in caught[0], caught
    x, u, p = np.array([0.3, -2.0]), np.array([2.0, 0.1]), cm.parameter_vector()
    np.testing.assert_allclose(cm.rhs(0, x, u, p), reference.rhs(0, x, u, p))
    again, caught = compiled(cache)
    assert again.cache_hit and caught == [], "the rebuilt entry is whole"


def test_an_entry_of_an_earlier_layout_is_rebuilt_silently(cache):
    """pog before integrity hashes wrote the bare metadata as ``<key>.json``."""
    compiled(cache)
    meta = entry(cache, ".json")
    data = json.loads(meta.read_text())
    del data["cache_entry"]
    meta.write_text(json.dumps(data))
    cm, caught = compiled(cache)
    assert caught == [] and not cm.cache_hit
    assert compiled(cache)[0].cache_hit


@needs_cc
@pytest.mark.parametrize("damage", ["empty", "truncated", "no record"])
def test_a_damaged_library_is_rebuilt(cache, damage):
    first = run("c", cache)
    so = entry(cache, ".so")
    if damage == "empty":
        so.write_bytes(b"")
    elif damage == "truncated":
        so.write_bytes(so.read_bytes()[:1000])
    else:  # as a library built by an earlier pog: no record beside it, and garbage
        so.with_name(so.name + ".json").unlink()
        so.write_bytes(b"\x7fELF not a library")
    second = run("c", cache)
    assert second["kernel"] and second["rhs"] == first["rhs"]
    assert len(second["warnings"]) == (0 if damage == "no record" else 1), second["warnings"]
    assert run("c", cache)["warnings"] == []


# -- the folder: others' writes, ours impossible --------------------------------------------
def test_a_world_writable_cache_is_not_used(cache):
    cache.chmod(0o777)
    cm, caught = compiled(cache)
    assert len(caught) == 1 and "writable by others" in caught[0] and "chmod go-w" in caught[0]
    assert pathlib.Path(cm.root) != cache and list(cache.iterdir()) == []
    assert stat.S_IMODE(os.stat(cm.root).st_mode) == 0o700
    assert compiled(cache)[1] == [], "said once per process"


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() != 0,
                    reason="giving a folder to another user needs root")
def test_a_cache_owned_by_another_user_is_not_used(cache):
    os.chown(cache, 54321, -1)
    cm, caught = compiled(cache)
    assert len(caught) == 1 and "owned by another user" in caught[0], caught
    assert pathlib.Path(cm.root) != cache and list(cache.iterdir()) == []


@not_root
def test_a_read_only_cache_falls_back(cache):
    cache.chmod(0o500)
    try:
        cm, caught = compiled(cache)
    finally:
        cache.chmod(0o700)
    assert len(caught) == 1 and "cannot be written" in caught[0], caught
    assert pathlib.Path(cm.root) != cache and list(cache.iterdir()) == []


def test_a_cache_that_cannot_be_created_falls_back(tmp_path):
    (tmp_path / "file").write_text("")
    cm, caught = compiled(tmp_path / "file" / "cache")
    assert len(caught) == 1 and "cannot be created" in caught[0], caught
    assert pathlib.Path(cm.root).is_dir()


def test_an_unwritable_home_falls_back(tmp_path):
    (tmp_path / "home").write_text("")  # HOME is a file: no ~/.cache can be made
    env = {k: v for k, v in ENV.items() if k not in ("POG_CACHE_DIR", "XDG_CACHE_HOME")}
    env["HOME"] = str(tmp_path / "home")
    report = run("auto", None, env=env)
    assert len(report["warnings"]) == 1 and "cannot be created" in report["warnings"][0]
    assert not report["root"].startswith(str(tmp_path))


def test_an_empty_POG_CACHE_DIR_means_unset(tmp_path, monkeypatch):
    monkeypatch.setenv("POG_CACHE_DIR", "")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "pog"
    env = dict(ENV, POG_CACHE_DIR="", XDG_CACHE_HOME=str(tmp_path / "xdg"))
    report = run("auto", None, env=env)
    assert report["warnings"] == [] and report["root"] == str(tmp_path / "xdg" / "pog")
    assert run("auto", None, env=env)["hit"]


def test_a_relative_cache_folder_is_made_absolute(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cache_dir("rel") == tmp_path / "rel"


# -- two processes, one key -----------------------------------------------------------------
@needs_cc
def test_two_processes_compiling_one_model_at_once(cache):
    procs = [subprocess.Popen([sys.executable, "-c", SCRIPT, "c", str(cache)], env=ENV,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    reports = []
    for proc in procs:
        out, err = proc.communicate(timeout=600)
        assert proc.returncode == 0, err[-3000:]
        reports.append(json.loads(out.strip().splitlines()[-1]))
    assert all(r["kernel"] and r["warnings"] == [] for r in reports), reports
    assert reports[0]["rhs"] == reports[1]["rhs"]
    assert len(list(cache.glob("*.so"))) == 1 and not list(cache.glob(".*partial*"))
    third = run("c", cache)
    assert third["hit"] and third["warnings"] == [] and third["rhs"] == reports[0]["rhs"]


# -- the C compiler ---------------------------------------------------------------------------
@pytest.mark.parametrize("cc, why", [("/nonexistent", "No such file or directory"),
                                     ("not-a-compiler-xyz", "not found on the PATH"),
                                     ("plain file", "Permission denied")])
def test_a_CC_that_cannot_run(cache, tmp_path, monkeypatch, cc, why):
    if cc == "plain file":
        cc = str(tmp_path / "cc")
        pathlib.Path(cc).write_text("not a program")
        os.chmod(cc, 0o644)
    monkeypatch.setenv("CC", cc)
    with pytest.raises(pog.CompilerError) as err:
        compile_model(dc_motor(), backend="c", cache_dir=cache)
    assert f"CC={cc!r} cannot be run: {why}" in str(err.value) and "unset it" in str(err.value)
    assert err.value.where == "CC"
    cm, caught = compiled(cache, backend="auto")
    assert cm.backend == "numpy" and cm.kernel is None
    assert len(caught) == 1 and f"CC={cc!r}" in caught[0] and "numpy" in caught[0], caught


def _fake_compiler(tmp_path: pathlib.Path) -> str:
    cc = tmp_path / "failing-cc"
    cc.write_text("#!/bin/sh\necho 'model.c:12:3: error: planted failure' >&2\n"
                  "echo 'model.c:13:1: error: second' >&2\nexit 1\n")
    cc.chmod(0o755)
    return str(cc)


@pytest.mark.skipif(sys.platform == "win32", reason="a shell script as compiler")
def test_a_failed_C_build_is_a_clear_error_or_numpy_with_one_warning(cache, tmp_path,
                                                                     monkeypatch):
    monkeypatch.setenv("CC", _fake_compiler(tmp_path))
    with pytest.raises(pog.CompilerError, match="failed: model.c:12:3: error: planted failure"):
        compile_model(dc_motor(), backend="c", cache_dir=cache)
    cm, caught = compiled(cache, backend="auto")
    assert cm.backend == "numpy" and cm.kernel is None
    assert len(caught) == 1 and "error: planted failure" in caught[0], caught
    assert "second" not in caught[0]
    r = pog.simulate(cm, (0, 0.01), {}, inputs={"V_a": 1.0, "T_L": 0.0})
    assert np.all(np.isfinite(r["I_a"]))


def test_a_machine_without_compiler_uses_numpy_quietly(cache, monkeypatch):
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("PATH", "")
    assert find_c_compiler() is None
    cm, caught = compiled(cache, backend="auto")
    assert cm.backend == "numpy" and caught == []
    with pytest.raises(pog.CompilerError, match="no C compiler found"):
        compile_model(dc_motor(), backend="c", cache_dir=cache)


# -- hewl on a cache it cannot use ------------------------------------------------------------
@pytest.mark.slow
def test_hewl_simulate_runs_on_an_unusable_cache(tmp_path):
    """A read-only cache (as root, who writes anywhere: one that cannot be created), end to
    end: the whole wheel loader compiled in the private cache (minutes: the slow tier; the
    fallback itself is checked on a small model above, the one-line warning of the command
    in test_hewl_cli)."""
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        (tmp_path / "file").write_text("")
        cache = tmp_path / "file" / "cache"
    else:
        cache = tmp_path / "cache"
        cache.mkdir(mode=0o500)
    env = dict(ENV, POG_CACHE_DIR=str(cache))
    done = subprocess.run([sys.executable, "-m", "hewl", "simulate", "--model", "rigid",
                           "--no-figures", "--out", "o"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=1200)
    assert done.returncode == 0, done.stderr[-3000:]
    warned = [ln for ln in done.stderr.splitlines() if ln.startswith("hewl: warning:")]
    assert len(warned) == 1 and "private temporary cache" in warned[0], done.stderr
    assert (tmp_path / "o" / "summary.json").exists()
