"""The result store of a study as its own guard: it holds one study (a resume with other
settings is refused, naming what differs), one writer (a second one is refused, naming the
process holding the store; a lock left by a dead process is taken over), it survives damage
(a garbled row is skipped with a warning and its case runs again; a missing description is
one error), workers do not outlive a study killed with ``kill -9``, and it records its
provenance (:func:`pog.io.provenance`).

Processes that must die or be killed run in subprocesses with timeouts.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import signal
import subprocess
import sys
import textwrap
import time

import pytest

import pog
from pog.io import content_hash, provenance, writer_lock
from pog.io.origin import git_commit
from pog.study import ModelCase, Study, grid, read_store
from pog.study.store import StudyWarning
from test_study import rc_model

ROOT = pathlib.Path(__file__).resolve().parent.parent
TESTS = pathlib.Path(__file__).resolve().parent
ENV = dict(os.environ, PYTHONPATH=os.pathsep.join(
    [str(ROOT), str(TESTS), os.environ.get("PYTHONPATH", "")]))
T_END = 1.0


@pytest.fixture(scope="module")
def cm(tmp_path_factory):
    return pog.compile_model(rc_model(), backend="numpy",
                             cache_dir=str(tmp_path_factory.mktemp("cache")))


def rc_case(cm, **options):
    kw = dict(rtol=1e-10, atol=1e-12)
    kw.update(options)
    return ModelCase(cm, (0.0, T_END), {"v_end": "final:v"}, x0={"v": 1.0}, **kw)


SPACE = grid({"R": [1.0, 2.0, 4.0]})


def exact(r):
    """``v(T) = v0 exp(−T/(R C))`` with ``C = 0.5`` (the model's default)."""
    return math.exp(-T_END / (r["R"] * 0.5))


def square(params):
    """A module-level case (picklable): y = a²."""
    return {"y": params["a"] ** 2}


def slow_case(params):
    """Records this worker's pid, then runs for a minute (killed long before)."""
    folder = pathlib.Path(os.environ["POG_TEST_PIDS"])
    (folder / f"{os.getpid()}.pid").write_text(str(os.getpid()))
    time.sleep(60)
    return {"y": params["a"]}


# -- item 5: one store, one study ---------------------------------------------------------

def test_a_resume_with_other_settings_is_refused_naming_them(cm, tmp_path):
    """The case id hashes only the swept values: a resume with another tolerance used to
    reuse the stored rows as if they were of the new study."""
    store = tmp_path / "s.csv"
    Study(rc_case(cm), SPACE).run(store, executor="serial")
    with pytest.raises(pog.StudyError, match="holds another study") as err:
        Study(rc_case(cm, rtol=1e-4), SPACE).run(store, executor="serial")
    assert "options" in err.value.differences
    assert "rtol" in str(err.value) and "new store" in err.value.hint
    # another time span is another study too; the store is untouched by the refusals
    with pytest.raises(pog.StudyError, match="t_span"):
        Study(ModelCase(cm, (0.0, 2 * T_END), {"v_end": "final:v"}, x0={"v": 1.0},
                        rtol=1e-10, atol=1e-12), SPACE).run(store, executor="serial")
    again = Study(rc_case(cm), SPACE).run(store, executor="serial")
    assert again.computed == 0
    assert [r["v_end"] for r in again] == pytest.approx([exact(r) for r in again], rel=1e-6)


def test_the_store_records_its_study_and_provenance(cm, tmp_path):
    store = tmp_path / "s.csv"
    study = Study(rc_case(cm), SPACE)
    study.run(store, executor="serial")
    meta = json.loads((tmp_path / "s.csv.json").read_text())
    assert meta["study"] == json.loads(json.dumps(study.definition))
    assert meta["study"]["pog"] == pog.__version__
    assert meta["study"]["options"]["rtol"] == 1e-10
    prov = meta["provenance"]
    for key in ("pog", "git_commit", "versions", "command", "created_utc"):
        assert key in prov, key
    assert set(prov["versions"]) >= {"python", "numpy", "scipy", "sympy"}


def test_a_store_of_an_earlier_version_is_refused(cm, tmp_path):
    store = tmp_path / "s.csv"
    Study(rc_case(cm), SPACE).run(store, executor="serial")
    meta = tmp_path / "s.csv.json"
    data = json.loads(meta.read_text())
    data["study"]["pog"] = "0.0.1"
    meta.write_text(json.dumps(data))
    with pytest.raises(pog.StudyError, match="pog: stored '0.0.1', now"):
        Study(rc_case(cm), SPACE).run(store, executor="serial")


# -- item 13: a damaged store ---------------------------------------------------------------

def test_garbled_rows_are_skipped_with_a_warning_and_run_again(cm, tmp_path):
    store = tmp_path / "s.csv"
    Study(rc_case(cm), SPACE).run(store, executor="serial")
    lines = store.read_text().splitlines(keepends=True)
    lines[1] = "zz" + lines[1].replace(",", ";", 2)  # a garbled row: other field count
    lines[2] = lines[2].replace(",ok,", ",\x00k,", 1)  # an unknown status
    store.write_bytes("".join(lines).encode() + b"\xff\xfe,garbage\n")
    with pytest.warns(StudyWarning, match="3 damaged line"):
        res = Study(rc_case(cm), SPACE).run(store, executor="serial")
    assert res.computed == 2 and len(res) == 3 and not res.failed
    assert [r["v_end"] for r in res] == pytest.approx([exact(r) for r in res], rel=1e-6)


@pytest.mark.parametrize("damage", ["missing", "garbled", "not an object"])
def test_a_missing_or_damaged_description_is_one_error(cm, tmp_path, damage):
    store = tmp_path / "s.csv"
    Study(rc_case(cm), SPACE).run(store, executor="serial")
    meta = tmp_path / "s.csv.json"
    if damage == "missing":
        meta.unlink()
    elif damage == "garbled":
        meta.write_text(meta.read_text()[:20])
    else:
        meta.write_text("[1, 2]\n")
    with pytest.raises(pog.StudyError, match="s.csv.json (is missing|is damaged)") as err:
        Study(rc_case(cm), SPACE).run(store, executor="serial")
    assert "new store" in err.value.hint
    assert len(read_store(store)) == 3  # nothing was lost: the rows are still readable


# -- item 12: one writer ------------------------------------------------------------------

def holder(lock: pathlib.Path) -> subprocess.Popen:
    """A process holding the writer lock ``lock`` until killed."""
    script = textwrap.dedent(f"""
        import sys, time
        from pog.io import writer_lock
        with writer_lock({str(lock)!r}):
            print("held", flush=True)
            time.sleep(120)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], env=ENV, stdout=subprocess.PIPE,
                            text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_second_writer_of_a_store_is_refused_naming_the_holder(cm, tmp_path):
    store = tmp_path / "s.csv"
    proc = holder(tmp_path / "s.csv.lock")
    try:
        with pytest.raises(pog.LockedError, match=f"being written by process {proc.pid}"):
            Study(rc_case(cm), SPACE).run(store, executor="serial")
        assert not store.exists()
    finally:
        proc.kill()
        proc.wait(timeout=30)
    # the holder died without removing its lock: the next run takes it over
    assert (tmp_path / "s.csv.lock").exists()
    res = Study(rc_case(cm), SPACE).run(store, executor="serial")
    assert res.computed == 3 and not (tmp_path / "s.csv.lock").exists()


def test_a_lock_is_refused_within_one_process_too(tmp_path):
    with writer_lock(tmp_path / "x.lock", "the folder x"):
        with pytest.raises(pog.LockedError, match=f"the folder x is being written by "
                                                  f"process {os.getpid()}"):
            with writer_lock(tmp_path / "x.lock", "the folder x"):
                pass
    with writer_lock(tmp_path / "x.lock"):  # released: free again
        pass


def _running(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False
    except OSError:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        return True


@pytest.mark.skipif(sys.platform == "win32", reason="kill -9")
def test_workers_end_when_the_study_is_killed(tmp_path):
    """``kill -9`` of a study with two worker processes used to leave both running."""
    pids = tmp_path / "pids"
    pids.mkdir()
    script = textwrap.dedent(f"""
        from pog.study import Study, grid
        import test_study_store as T
        Study(T.slow_case, grid({{"a": [1.0, 2.0, 3.0, 4.0]}})).run(
            {str(tmp_path / "s.csv")!r}, executor="processes", workers=2)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], env=dict(ENV, POG_TEST_PIDS=str(pids)))
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while len(workers) < 2 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
            workers = [int(p.stem) for p in pids.glob("*.pid")]
        assert len(workers) == 2, "the workers did not start"
        proc.kill()
        proc.wait(timeout=30)
        deadline = time.monotonic() + 20
        while any(map(_running, workers)) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not any(map(_running, workers)), "a worker outlived its study"
    finally:
        for pid in workers:  # a failure must not leave them behind
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass
        if proc.poll() is None:
            proc.kill()


# -- item 17: provenance ------------------------------------------------------------------

def test_provenance_without_git_is_still_a_record(tmp_path):
    """With no git on the PATH (an installed package, a machine without git), the record
    says ``git_commit: None`` instead of failing."""
    script = "import json, pog.io; print(json.dumps(pog.io.provenance(model='x')))"
    env = dict(ENV, PATH=str(tmp_path))  # no git there
    done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    rec = json.loads(done.stdout)
    assert rec["git_commit"] is None and rec["model"] == "x" and rec["pog"] == pog.__version__
    here = provenance(cycle={"name": "c"})
    assert here["versions"]["numpy"] == __import__("numpy").__version__
    if (ROOT / ".git").exists():
        assert here["git_commit"] == git_commit() and here["git_commit"]


def test_content_hash_reads_bytes_and_canonical_json(tmp_path):
    f = tmp_path / "c.csv"
    f.write_bytes(b"t,v\n0,1\n")
    import hashlib
    assert content_hash(f) == "sha256:" + hashlib.sha256(b"t,v\n0,1\n").hexdigest()
    assert content_hash({"a": 1, "b": [2.5]}) == content_hash({"b": [2.5], "a": 1})
    assert content_hash({"a": 1}) != content_hash({"a": 2})
