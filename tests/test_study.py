"""Design studies (pog.study): spaces, the resumable result store, executors, HEWL sweeps.

Most tests run an RC circuit (``C v' = −v/R``, so ``v(T) = v0 exp(−T/(R C))``) compiled
with the numpy backend; one sweeps the HEWL rigid model over two cases.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import canned
import pog
from pog.study import ModelCase, Study, case_id, grid, points, read_store, samples

ROOT = pathlib.Path(__file__).resolve().parent.parent
T_END = 1.0


def rc_model():
    g = pog.Graph("rc_study")
    g.parameter("C", 0.5)
    g.parameter("R", 2.0)
    g.add(pog.Capacitor("c", "C", state="v"), pog.Resistor("r", "1/R"))
    g.connect("c", "r")
    return pog.derive(g)


@pytest.fixture(scope="module")
def rc_case(tmp_path_factory):
    cm = pog.compile_model(rc_model(), backend="numpy",
                           cache_dir=str(tmp_path_factory.mktemp("cache")))
    return ModelCase(cm, (0.0, T_END), {"v_end": "final:v", "v_max": "max:v"},
                     x0={"v": 1.0}, rtol=1e-10, atol=1e-12)


def rc_space():
    return grid({"R": [1.0, 2.0, 4.0], "C": [0.25, 0.5]})


class Counting:
    """Wraps a case; appends one line per call to ``log`` (a file shared by processes)."""

    def __init__(self, case, log, *, fail_on=None, exit_after=None, interrupt_after=None):
        self.case, self.log = case, str(log)
        self.fail_on, self.exit_after, self.interrupt_after = fail_on, exit_after, interrupt_after
        self.calls = 0
        # the same cases as the wrapped one: the same study
        self.definition = getattr(case, "definition", None)

    def __call__(self, params):
        if self.exit_after is not None and self.calls >= self.exit_after:
            os._exit(3)  # a hard kill: no cleanup, no exception
        if self.interrupt_after is not None and self.calls >= self.interrupt_after:
            raise KeyboardInterrupt
        self.calls += 1
        with open(self.log, "a") as f:
            f.write(json.dumps(params) + "\n")
        if self.fail_on is not None and params["R"] == self.fail_on:
            raise ValueError(f"no design with R = {params['R']}")
        return self.case(params)


def _calls(log) -> list[dict]:
    p = pathlib.Path(log)
    return [json.loads(s) for s in p.read_text().splitlines()] if p.exists() else []


class WithSetup:
    """A case whose heavy state is built in setup(); logs the pid of every setup."""

    def __init__(self, log):
        self.log, self.state = str(log), None

    def setup(self):
        with open(self.log, "a") as f:
            f.write(f"{os.getpid()}\n")
        self.state = 2.0

    def __call__(self, params):
        return {"y": self.state * params["a"], "pid": float(os.getpid())}


# -- spaces ------------------------------------------------------------------------------

def test_grid_is_the_full_product_last_axis_fastest():
    s = grid({"a": [1, 2], "b": [10.0, 20.0, 30.0]})
    assert len(s) == 6
    assert [p["b"] for p in s][:3] == [10.0, 20.0, 30.0]
    assert {(p["a"], p["b"]) for p in s} == {(a, b) for a in (1, 2) for b in (10, 20, 30)}


@pytest.mark.parametrize("method", ["lhs", "random"])
def test_samples_are_reproducible_and_inside_the_box(method):
    box = {"x": (0.0, 1.0), "y": (-5.0, 5.0)}
    a = samples(box, 20, seed=7, method=method)
    b = samples(box, 20, seed=7, method=method)
    c = samples(box, 20, seed=8, method=method)
    assert a.points == b.points
    assert a.points != c.points
    for p in a:
        assert 0.0 <= p["x"] <= 1.0 and -5.0 <= p["y"] <= 5.0


def test_latin_hypercube_has_one_sample_per_stratum():
    n = 16
    s = samples({"x": (2.0, 4.0), "y": (0.0, 1.0)}, n, seed=1)
    for k, (lo, hi) in (("x", (2.0, 4.0)), ("y", (0.0, 1.0))):
        strata = sorted(int((p[k] - lo) / (hi - lo) * n) for p in s)
        assert strata == list(range(n))


def test_log_sampling_covers_decades():
    s = samples({"C": (1e-3, 1e3)}, 6, seed=0, log=["C"])
    decades = sorted(int(math.floor(math.log10(p["C"]))) for p in s)
    assert decades == [-3, -2, -1, 0, 1, 2]


def test_case_id_is_a_function_of_the_values_only():
    assert case_id({"a": 1, "b": 2.5}) == case_id({"b": 2.5, "a": 1.0})
    assert case_id({"a": 1, "b": 2.5}) != case_id({"a": 1, "b": 2.5000001})
    assert case_id({"cycle": "paper", "a": 1}) != case_id({"cycle": "realistic", "a": 1})


def test_bad_spaces_are_refused():
    with pytest.raises(pog.StudyError):
        samples({"x": (1.0, 1.0)}, 3, seed=0)
    with pytest.raises(pog.StudyError):
        points([{"a": 1}, {"b": 2}])
    with pytest.raises(pog.ParameterError):
        grid({"status": [1]})


# -- a model study ----------------------------------------------------------------------

def test_model_study_matches_the_exponential_decay(rc_case, tmp_path):
    res = Study(rc_case, rc_space()).run(tmp_path / "s.csv", executor="serial")
    assert len(res) == 6 and not res.failed
    for r in res:
        assert r["v_end"] == pytest.approx(math.exp(-T_END / (r["R"] * r["C"])), rel=1e-7)
        assert r["v_max"] == pytest.approx(1.0, rel=1e-12)  # a passive decay never rises


def test_serial_and_process_pool_give_the_same_table(rc_case, tmp_path):
    serial = Study(rc_case, rc_space()).run(tmp_path / "a.csv", executor="serial")
    pool = Study(rc_case, rc_space()).run(tmp_path / "b.csv", executor="processes", workers=2)
    assert serial.table() == pool.table()
    # the stores on disk read back as the same table too, whatever the arrival order
    assert read_store(tmp_path / "a.csv").table() == read_store(tmp_path / "b.csv").table()


def test_setup_runs_once_per_worker_not_per_case(tmp_path):
    log = tmp_path / "setup.log"
    space = grid({"a": [float(i) for i in range(8)]})
    res = Study(WithSetup(log), space).run(tmp_path / "s.csv", workers=2)
    assert [r["y"] for r in res] == [2.0 * i for i in range(8)]
    pids = log.read_text().split()
    assert len(pids) == len(set(pids)) <= 2
    assert set(pids) >= {str(int(p)) for p in res["pid"]}


def test_failing_cases_are_recorded_and_the_study_goes_on(rc_case, tmp_path):
    log = tmp_path / "calls.log"
    res = Study(Counting(rc_case, log, fail_on=2.0), rc_space()).run(
        tmp_path / "s.csv", executor="serial")
    assert len(res) == 6
    failed = res.failed
    assert sorted(r["C"] for r in failed) == [0.25, 0.5] and all(r["R"] == 2.0 for r in failed)
    assert all("ValueError: no design with R = 2.0" in r["error"] for r in failed)
    assert all(math.isnan(r["v_end"]) for r in failed)
    assert len(res.ok) == 4
    # a re-run keeps the failures; retry_failed runs exactly them again
    again = Study(Counting(rc_case, log, fail_on=None), rc_space()).run(tmp_path / "s.csv",
                                                                        executor="serial")
    assert again.computed == 0 and len(again.failed) == 2
    fixed = Study(Counting(rc_case, log), rc_space()).run(tmp_path / "s.csv",
                                                          executor="serial", retry_failed=True)
    assert fixed.computed == 2 and not fixed.failed
    assert len(_calls(log)) == 8


def test_interrupted_study_resumes_without_recomputing(rc_case, tmp_path):
    log = tmp_path / "calls.log"
    store = tmp_path / "s.csv"
    with pytest.raises(KeyboardInterrupt):
        Study(Counting(rc_case, log, interrupt_after=4), rc_space()).run(store,
                                                                         executor="serial")
    assert len(read_store(store)) == 4
    res = Study(Counting(rc_case, log), rc_space()).run(store, executor="processes",
                                                        workers=2)
    assert res.computed == 2 and len(res) == 6
    ids = [case_id(p) for p in _calls(log)]
    assert len(ids) == len(set(ids)) == 6  # every case ran exactly once, over both runs
    ref = Study(rc_case, rc_space()).run(tmp_path / "ref.csv", executor="serial")
    assert res.table() == ref.table()


def test_killed_process_resumes_where_it_stopped(tmp_path):
    """A study killed hard (os._exit, no cleanup) in another process, then resumed here."""
    store, log = tmp_path / "s.csv", tmp_path / "calls.log"
    script = textwrap.dedent(f"""
        import sys
        sys.path[:0] = [{str(ROOT)!r}, {str(pathlib.Path(__file__).parent)!r}]
        import pog
        from pog.study import Study
        import test_study as T
        cm = pog.compile_model(T.rc_model(), backend="numpy", cache_dir={str(tmp_path)!r})
        case = pog.study.ModelCase(cm, (0.0, T.T_END), {{"v_end": "final:v"}}, x0={{"v": 1.0}})
        Study(T.Counting(case, {str(log)!r}, exit_after=3), T.rc_space()).run(
            {str(store)!r}, executor="serial")
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 3, proc.stderr
    assert len(read_store(store)) == 3
    cm = pog.compile_model(rc_model(), backend="numpy", cache_dir=str(tmp_path))
    case = ModelCase(cm, (0.0, T_END), {"v_end": "final:v"}, x0={"v": 1.0})
    res = Study(Counting(case, log), rc_space()).run(store, executor="serial")
    assert res.computed == 3 and not res.failed
    ids = [case_id(p) for p in _calls(log)]
    assert sorted(ids) == sorted(case_id(p) for p in rc_space())


def test_a_line_cut_by_a_kill_is_dropped_and_its_case_rerun(rc_case, tmp_path):
    store = tmp_path / "s.csv"
    Study(rc_case, rc_space()).run(store, executor="serial")
    text = store.read_text()
    store.write_text(text[:-7])  # the last row loses its end, as if killed mid-write
    res = Study(rc_case, rc_space()).run(store, executor="serial")
    assert res.computed == 1 and len(res) == 6 and len(read_store(store)) == 6
    for r in res:
        assert r["v_end"] == pytest.approx(math.exp(-T_END / (r["R"] * r["C"])), rel=1e-5)


def test_a_store_of_another_study_is_refused(rc_case, tmp_path):
    Study(rc_case, rc_space()).run(tmp_path / "s.csv", executor="serial")
    with pytest.raises(pog.StudyError, match="another study"):
        Study(rc_case, grid({"R": [1.0]})).run(tmp_path / "s.csv", executor="serial")


def test_unpicklable_case_says_what_to_do(tmp_path):
    with pytest.raises(pog.StudyError, match="module level"):
        Study(lambda p: {"y": p["a"]}, grid({"a": [1.0, 2.0]})).run(tmp_path / "s.csv")


# -- Dask --------------------------------------------------------------------------------

def test_dask_missing_says_how_to_install(rc_case, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import fails as if not installed
    with pytest.raises(pog.StudyError, match=r'pip install -e "\.\[dask\]"'):
        Study(rc_case, rc_space()).run(tmp_path / "s.csv", scheduler="tcp://127.0.0.1:1")


def test_dask_local_cluster_gives_the_same_table(rc_case, tmp_path):
    distributed = pytest.importorskip("distributed")
    log = tmp_path / "setup.log"
    serial = Study(rc_case, rc_space()).run(tmp_path / "a.csv", executor="serial")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        on_dask = Study(rc_case, rc_space()).run(tmp_path / "b.csv", client=client)
        space = grid({"a": [float(i) for i in range(6)]})
        setup = Study(WithSetup(log), space).run(tmp_path / "c.csv", client=client)
    assert serial.table() == on_dask.table()
    assert [r["y"] for r in setup] == [2.0 * i for i in range(6)]
    pids = log.read_text().split()
    assert len(pids) == len(set(pids)) <= 2


# -- kept channels ------------------------------------------------------------------------

CHANNELS = {"v": 0.1, "F_k": 0.25}
MSD_KW = dict(x0={"v": 1.0}, inputs={"F_in": 0.0}, dt_out=0.01, rtol=1e-10, atol=1e-12)
MSD_SPAN = (0.0, 2.0)


@pytest.fixture(scope="module")
def msd_cm(tmp_path_factory):
    return pog.compile_model(pog.derive(canned.msd_graph()), backend="auto",
                             cache_dir=str(tmp_path_factory.mktemp("cache_msd")))


def _by_hand(cm, b, name, t):
    kw = {k: v for k, v in MSD_KW.items() if k != "x0"}
    res = pog.simulate(cm, MSD_SPAN, MSD_KW["x0"], params={"b": b}, **kw)
    return np.interp(t, res.t, res[name])


@pytest.mark.parametrize("executor,batch", [("serial", None), ("processes", None),
                                            ("processes", 2)])
def test_kept_channels_are_the_run_resampled(msd_cm, tmp_path, executor, batch):
    if batch and msd_cm.backend != "c":
        pytest.skip("no C compiler")
    case = ModelCase(msd_cm, MSD_SPAN, {"v_end": "final:v"}, channels=CHANNELS,
                     batch=batch, **MSD_KW)
    space = grid({"b": [0.1, 0.5, 2.0]})
    res = Study(case, space).run(tmp_path / "s.csv", executor=executor, workers=2)
    assert len(res) == 3 and not res.failed
    for i, row in enumerate(res):
        got = res.channels(row)
        assert set(got) == set(CHANNELS)
        for name, dt in CHANNELS.items():
            t, y = got[name]
            n = round((MSD_SPAN[1] - MSD_SPAN[0]) / dt)
            assert len(t) == n + 1 and t[0] == MSD_SPAN[0] and t[-1] == MSD_SPAN[1]
            assert np.allclose(np.diff(t), dt, rtol=0, atol=1e-12)
            assert np.max(np.abs(y - _by_hand(msd_cm, row["b"], name, t))) <= 1e-12
        # a case id and a row number name the same case
        assert np.array_equal(res.channels(row["case_id"])["v"][1], got["v"][1])
        assert np.array_equal(res.channels(i)["v"][1], got["v"][1])


def test_kept_channels_survive_a_resume(msd_cm, tmp_path):
    log = tmp_path / "calls.log"
    store = tmp_path / "s.csv"
    space = grid({"b": [0.1, 0.5, 2.0]})
    case = ModelCase(msd_cm, MSD_SPAN, {"v_end": "final:v"}, channels=CHANNELS, **MSD_KW)
    first = Study(Counting(case, log), space).run(store, executor="serial")
    again = Study(case, space).run(store, executor="processes", workers=2)
    assert again.computed == 0 and again.table() == first.table()
    back = read_store(store)
    for i in range(3):
        a, b = first.channels(i), back.channels(i)
        for name in CHANNELS:
            assert np.array_equal(a[name][0], b[name][0])
            assert np.array_equal(a[name][1], b[name][1])
    # a row whose channels file is gone runs again (and only that one)
    cid = first.rows[1]["case_id"]
    (tmp_path / "s.csv.channels" / f"{cid}.npz").unlink()
    third = Study(case, space).run(store, executor="serial")
    assert third.computed == 1 and third.table() == first.table()
    assert np.array_equal(third.channels(cid)["v"][1], first.channels(1)["v"][1])
    # a study without kept channels says so
    bare = ModelCase(msd_cm, MSD_SPAN, {"v_end": "final:v"}, **MSD_KW)
    assert bare.channels == {}
    plain = Study(bare, space).run(tmp_path / "plain.csv", executor="serial")
    with pytest.raises(pog.StudyError, match="kept no channels"):
        plain.channels(0)


@pytest.mark.parametrize("channels,match", [
    ({"nope": 0.1}, "no channel 'nope'"),
    ({"v": 0.0}, "channel 'v'.*positive"),
    ({"v": -0.1}, "channel 'v'.*positive"),
    ({"v": float("inf")}, "channel 'v'.*positive"),
    ({"v": "fast"}, "channel 'v'.*positive"),
])
def test_bad_kept_channels_are_refused(msd_cm, channels, match):
    with pytest.raises(pog.StudyError, match=match) as err:
        ModelCase(msd_cm, MSD_SPAN, {"v_end": "final:v"}, channels=channels, **MSD_KW)
    if "nope" in channels:
        assert "F_k" in err.value.hint and "v" in err.value.hint


# -- HEWL ---------------------------------------------------------------------------------

def test_hewl_sweep_matches_simulate_hewl(tmp_path, hewl_run):
    """Two cases of the rigid model through ``hewl sweep``: the per-worker fast path gives
    the figures of simulate_hewl, and the outputs are written. (The second case is the
    default Delta_T = 30 s, so that the reference is the session's run of the rigid model.)"""
    hewl_cli = pytest.importorskip("hewl.cli")
    from hewl.params import defaults

    assert defaults()["Delta_T"] == 30.0
    out = tmp_path / "sweep"
    assert hewl_cli.main(["sweep", "--param", "Delta_T=25:30:2", "--model", "rigid",
                          "--workers", "1", "--out", str(out)]) == 0
    for name in ("cases.csv", "table.csv", "best.json", "best.md", "fuel_vs_tracking.png"):
        assert (out / name).exists(), name
    res = read_store(out / "cases.csv")
    assert len(res) == 2 and not res.failed
    best = json.loads((out / "best.json").read_text())
    assert best["best"]["fuel_g"]["value"] == min(res["fuel_g"])
    row = res.rows[1]
    assert row["Delta_T"] == 30.0
    ref = hewl_run("paper", "rigid").summary
    for k in ("fuel_g", "speed_rms_error", "vs_min", "vs_max", "energy_balance_error"):
        assert row[k] == pytest.approx(ref[k], rel=1e-9, abs=1e-12), k
    assert row["n_mode_switches"] == len(ref["modes"]) - 1


def test_the_default_worker_count_is_the_cores_this_process_may_use(monkeypatch):
    """A process pinned to one core (``taskset``, a container's cpuset) on a many-core
    machine gets one worker by default, not one per core of the machine."""
    import os

    from pog.study.workers import usable_cpus

    monkeypatch.setattr(os, "cpu_count", lambda: 64)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {3}, raising=False)
    assert usable_cpus() == 1
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1, 5}, raising=False)
    assert usable_cpus() == 3
    monkeypatch.delattr(os, "sched_getaffinity", raising=False)
    assert usable_cpus() == 64
