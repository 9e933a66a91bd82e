"""What ``hewl simulate`` and ``hewl sweep`` leave behind, as a user runs them: a sweep ranks
designs by the charge-sustaining fuel of ``hewl compare``; its store holds one study (a
resume with another ``--set``/``--cycle``/``--model`` is refused) and survives damage; one
writer per output folder and store (a second one is refused naming the process holding
it); Ctrl-C keeps the partial run; every output records its provenance.

The runs use the rigid model on a 2 s cycle (the one of tests/test_hewl_cli.py, so that the
compiled code is shared through the default compile cache), in subprocesses where a signal
or a second process is involved, with timeouts.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import textwrap

import pytest

import pog
from test_hewl_cli import hewl, one_line_error
from test_study_store import holder

ROOT = pathlib.Path(__file__).resolve().parent.parent
ENV = dict(os.environ, PYTHONPATH=os.pathsep.join(
    [str(ROOT), str(ROOT / "models"), os.environ.get("PYTHONPATH", "")]))
QUICK = ("--model", "rigid", "--no-figures")
CYCLE = "t [s],v [km/h]\n0,0\n2,5\n"
SWEEP = ("sweep", "--param", "st.C_s=40:60:2", "--cycle", "./mine.csv", "--model", "rigid",
         "--workers", "1", "--no-figures")


def sweep(*extra: str, cycle: str = "./mine.csv", model: str = "rigid") -> list[str]:
    """:data:`SWEEP` with another cycle or model, and ``extra`` options."""
    argv = list(SWEEP)
    argv[argv.index("--cycle") + 1] = cycle
    argv[argv.index("--model") + 1] = model
    return argv + list(extra)


@pytest.fixture
def here(tmp_path):
    (tmp_path / "mine.csv").write_text(CYCLE)
    return tmp_path


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """The folder ``sw`` of one run of :data:`SWEEP`, done once for this module; a test
    that changes it works on a copy (:func:`swept_into`)."""
    folder = tmp_path_factory.mktemp("swept")
    (folder / "mine.csv").write_text(CYCLE)
    done = hewl(*SWEEP, "--out", "sw", cwd=folder)
    assert done.returncode == 0, done.stderr[-3000:]
    return folder / "sw"


def swept_into(swept: pathlib.Path, here: pathlib.Path) -> pathlib.Path:
    """A copy of the module's sweep as ``here/sw``, as if :data:`SWEEP` had run in ``here``
    (the store records the cycle by its relative name and its hash, both the same)."""
    shutil.copytree(swept, here / "sw")
    return here / "sw"


# -- item 8 and 5: the sweep's ranking, one study per store ---------------------------------

def test_sweep_ranks_by_charge_sustaining_fuel_and_refuses_a_mixed_resume(swept, here):
    from hewl.compare import charge_correction
    from hewl.params import defaults

    out = swept_into(swept, here)
    with open(out / "table.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2
    d = defaults()
    for r in rows:
        # the correction is hewl compare's, of this case's own end voltage
        want = charge_correction(float(r["st.C_s"]), d["V_s0"], float(r["vs_final"]),
                                 d["w_opt"])["delta_fuel_g"]
        assert float(r["charge_correction_g"]) == pytest.approx(want, rel=1e-12)
        assert float(r["fuel_corrected_g"]) == pytest.approx(
            float(r["fuel_g"]) - want, rel=1e-12)
        # energy left in the store (V_s rose) is fuel the run burnt for later
        assert (want > 0) == (float(r["vs_final"]) > d["V_s0"])
    best = json.loads((out / "best.json").read_text())
    assert best["ranked_by"] == "fuel_corrected_g"
    ranked = [e["fuel_corrected_g"] for e in best["ranking"]]
    assert ranked == sorted(float(r["fuel_corrected_g"]) for r in rows)
    assert best["best"]["fuel_corrected_g"]["value"] == ranked[0]
    md = (out / "best.md").read_text()
    assert "| rank | fuel [g] | burnt [g] | charge correction [g] |" in md
    prov = best["provenance"]
    assert prov["cycle"]["sha256"] == "sha256:" + hashlib.sha256(CYCLE.encode()).hexdigest()
    assert prov["model"] == "rigid" and prov["swept"] == ["st.C_s=40:60:2"]
    study = json.loads((out / "cases.csv.json").read_text())["study"]
    assert study["cycle"]["sha256"] == prov["cycle"]["sha256"]
    assert study["model"] == "rigid" and study["overrides"] == {}

    # an unfinished study (no best.json) resumed with other settings: refused, not mixed
    (out / "best.json").unlink()
    before = (out / "cases.csv").read_text()
    (here / "other.csv").write_text(CYCLE.replace("2,5", "2,6"))
    for argv, what in ((sweep("--set", "Delta_T=20"), 'overrides: stored {}, now {"Delta_T"'),
                       (sweep(model="elastic"), "model: stored 'rigid', now 'elastic'"),
                       (sweep(cycle="./other.csv"), "cycle: stored")):
        done = hewl(*argv, "--out", "sw", cwd=here)
        one_line_error(done, "holds another study", what, "--out sw-2")
    assert (out / "cases.csv").read_text() == before
    # the same settings resume it: nothing computed again
    done = hewl(*SWEEP, "--out", "sw", cwd=here)
    assert done.returncode == 0, done.stderr[-3000:]
    assert (out / "cases.csv").read_text() == before


# -- item 13: a damaged store ---------------------------------------------------------------

def test_a_damaged_sweep_store_is_a_warning_or_one_line(swept, here):
    store = swept_into(swept, here) / "cases.csv"
    (here / "sw" / "best.json").unlink()
    lines = store.read_text().splitlines(keepends=True)
    store.write_text(lines[0] + lines[1][: len(lines[1]) // 2] + "\n" + lines[2])
    done = hewl(*SWEEP, "--out", "sw", cwd=here)
    assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr[-3000:]
    warned = [ln for ln in done.stderr.splitlines() if ln.startswith("hewl: warning:")]
    assert any("1 damaged line(s) skipped" in ln and "run again" in ln for ln in warned)
    assert len(json.loads((here / "sw" / "best.json").read_text())["ranking"]) == 2
    (here / "sw" / "best.json").unlink()
    (here / "sw" / "cases.csv.json").write_text('{"parameters": ["st.C_s"')
    one_line_error(hewl(*SWEEP, "--out", "sw", cwd=here), "cases.csv.json is damaged",
                   "new store")


# -- item 12: one writer ------------------------------------------------------------------

def test_a_second_writer_is_refused_naming_the_folder_and_pid(here):
    (here / "o").mkdir()
    proc = holder(here / "o" / ".pog.lock")
    try:
        done = hewl("simulate", *QUICK, "--cycle", "./mine.csv", "--out", "o", "--force",
                    cwd=here)
        one_line_error(done, "'o'", f"process {proc.pid}")
        assert sorted(p.name for p in (here / "o").iterdir()) == [".pog.lock"]
    finally:
        proc.kill()
        proc.wait(timeout=30)
    # its holder was killed (the lock file stays): the folder is free again
    done = hewl("simulate", *QUICK, "--cycle", "./mine.csv", "--out", "o", cwd=here)
    assert done.returncode == 0, done.stderr[-3000:]
    assert sorted(p.name for p in (here / "o").iterdir()) == ["results.csv", "summary.json"]


def test_two_sweeps_on_one_store_are_refused(here):
    (here / "sw").mkdir()
    proc = holder(here / "sw" / "cases.csv.lock")
    try:
        done = hewl(*SWEEP, "--out", "sw", cwd=here)
        one_line_error(done, "result store", "cases.csv", f"process {proc.pid}")
        assert not (here / "sw" / "cases.csv").exists()
    finally:
        proc.kill()
        proc.wait(timeout=30)


# -- item 14: Ctrl-C keeps the partial run ------------------------------------------------

#: hewl simulate, its integration held at t = 1 s by an event that waits (so that the
#: SIGINT lands inside the integration, whatever the machine's speed)
PAUSED = textwrap.dedent("""
    import sys, time
    import pog
    import hewl.cli

    real = pog.simulate

    def wait(t, x):
        print("at t = 1 s", file=sys.stderr, flush=True)
        time.sleep(300)

    def paused(*args, **kw):
        kw["events"] = list(kw.get("events") or []) + [pog.Scheduled("wait", [1.0], wait)]
        return real(*args, **kw)

    pog.simulate = paused
    raise SystemExit(hewl.cli.main(sys.argv[1:]))
""")


def test_ctrl_c_keeps_the_partial_result(here):
    proc = subprocess.Popen([sys.executable, "-c", PAUSED, "simulate", *QUICK, "--cycle",
                             "./mine.csv", "--set", "Delta_T=20", "--out", "run"], cwd=here,
                            env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        assert proc.stderr.readline().strip() == "at t = 1 s"
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err[-3000:]
    assert "Traceback" not in err
    assert err.strip().splitlines() == [
        "hewl: interrupted at t = 1.00 s of 2.00 s; wrote the partial results.csv, "
        "summary.json to run"]
    summary = json.loads((here / "run" / "summary.json").read_text())
    assert summary["partial"]["interrupted"] is True
    assert summary["partial"]["stopped_at_s"] == pytest.approx(1.0)
    assert summary["partial"]["cycle_duration_s"] == 2.0
    assert summary["duration_s"] == pytest.approx(1.0)
    assert summary["provenance"]["overrides"] == {"Delta_T": 20.0}
    with open(here / "run" / "results.csv", newline="") as f:
        t = [float(r["t"]) for r in csv.DictReader(f)]
    assert t[0] == 0.0 and t[-1] == pytest.approx(1.0) and len(t) == 101
    assert sorted(p.name for p in (here / "run").iterdir()) == ["results.csv", "summary.json"]


# -- item 17: provenance ------------------------------------------------------------------

def test_summary_records_what_produced_it(here):
    done = hewl("simulate", *QUICK, "--cycle", "./mine.csv", "--set", "st.C_s=40 F",
                "--out", "o", cwd=here)
    assert done.returncode == 0, done.stderr[-3000:]
    prov = json.loads((here / "o" / "summary.json").read_text())["provenance"]
    assert prov["pog"] == pog.__version__
    assert prov["command"] == ["hewl", "simulate", *QUICK, "--cycle", "./mine.csv", "--set",
                               "st.C_s=40 F", "--out", "o"]
    assert prov["cycle"] == {"name": "mine", "source": "mine.csv",
                             "sha256": "sha256:" + hashlib.sha256(CYCLE.encode()).hexdigest()}
    assert prov["overrides"] == {"st.C_s": 40.0} and prov["model"] == "rigid"
    assert prov["solver"]["rtol"] > 0 and prov["solver"]["atol"] > 0
    assert prov["method_run"] in ("rodas", "Radau", "BDF", "LSODA", "RK45")
    import numpy
    import scipy
    import sympy
    assert prov["versions"] == {"python": sys.version.split()[0],
                                "numpy": numpy.__version__, "scipy": scipy.__version__,
                                "sympy": sympy.__version__}
    assert "git_commit" in prov


def test_comparison_and_report_record_their_provenance(tmp_path, monkeypatch):
    import hewl.compare as cmp

    def entry(name, **kw):  # the runs are not what is tested here: a stand-in entry
        return {"duration_s": 1.0}, None, None

    monkeypatch.setattr(cmp, "compare_cycle", entry)
    result, _ = cmp.compare(["paper"], overrides={"Delta_T": 20.0}, losses=False)
    prov = result["provenance"]
    assert prov["cycles"][0]["name"] == "paper" and prov["overrides"] == {"Delta_T": 20.0}
    assert prov["cycles"][0]["sha256"].startswith("sha256:") and prov["model"] == "elastic"


def test_report_ends_with_its_provenance(hewl_report):
    folder, files = hewl_report
    md = (folder / "report.md").read_text()
    tex = (folder / "report.tex").read_text()
    assert {f.name for f in files} == {"report.tex", "report.md", "plant.png", "planetary.png",
                                      "transmission.png"}
    tail = md.split("## Provenance", 1)[1]
    assert f"pog {pog.__version__}" in tail and "numpy" in tail
    rec = json.loads(tex.split(r"\section*{Provenance}", 1)[1]
                     .split(r"\begin{verbatim}", 1)[1].split(r"\end{verbatim}", 1)[0])
    assert rec["pog"] == pog.__version__ and rec["figures"] is None
