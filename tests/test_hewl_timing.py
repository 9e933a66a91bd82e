"""hewl simulate's timing line reports the whole command, imports and figures included."""

import sys
import time

import pytest

from hewl.cli import _command_seconds
from hewl.simulation import summary_table

_IMPORTED = time.perf_counter()

SUMMARY = {"model": "elastic", "cycle": "paper", "duration_s": 89.0, "fuel_g": 610.3,
           "fuel_L": 0.718, "speed_rms_error": 0.0085, "speed_max_error": 0.0749,
           "vdc_max_deviation": 0.0, "vdc_max_deviation_pct": 0.0, "vs_min": 669.9,
           "vs_max": 720.3, "modes": [[0.0, "OPT"]], "energy_balance_error": 2e-10,
           "wall_time_s": 0.74, "ice_path_rms_deviation": None,
           "timing_s": {"model": 0.3, "compile": 0.15, "simulate": 0.28, "postprocess": 0.01}}


def test_the_timing_line_shows_the_whole_command():
    line = [ln for ln in summary_table(SUMMARY).splitlines() if "wall time" in ln][0]
    assert "whole command" not in line and "compile 0.15 s" in line
    whole = {**SUMMARY, "timing_s": {**SUMMARY["timing_s"], "command": 2.5}}
    line = [ln for ln in summary_table(whole).splitlines() if "wall time" in ln][0]
    assert "whole command 2.50 s" in line and "simulation 0.280 s" in line


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_command_seconds_count_from_the_process_start():
    since_import = time.perf_counter() - _IMPORTED
    seconds = _command_seconds()
    assert seconds is not None and seconds >= since_import - 0.02
    with open("/proc/uptime") as f:
        assert seconds <= float(f.read().split()[0])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_command_seconds_leave_out_what_ran_before_an_exec(tmp_path):
    """``bash -c 'pip install … && hewl simulate'`` runs hewl in the shell's own process
    (its last command is exec-ed): the time the shell spent before it is not the
    command's (the Quick start's first run once reported pip's install as its own)."""
    import os
    import shutil
    import subprocess

    bash = shutil.which("bash")
    if bash is None:
        pytest.skip("needs bash")
    code = "import hewl.cli as c; print(c._command_seconds())"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    t0 = time.perf_counter()
    out = subprocess.run([bash, "-c", f'sleep 2.5; exec "{sys.executable}" -c "{code}"'],
                         capture_output=True, text=True, timeout=120, env=env)
    whole = time.perf_counter() - t0  # the shell's 2.5 s, then the interpreter's run
    assert out.returncode == 0, out.stderr
    seconds = float(out.stdout.strip().splitlines()[-1])
    assert 0.0 < seconds < whole - 2.0  # hewl's (and pog's) import, not the shell's sleep


def test_the_command_exits_with_mains_code_and_runs_the_exit_handlers(tmp_path):
    """``hewl.cli.run`` (``python -m hewl``, the ``hewl`` script) exits with the code of
    :func:`hewl.cli.main` after its fast teardown, and exit handlers still run: a user's
    mistake is exit code 2 with its one line."""
    import subprocess
    import textwrap

    code = textwrap.dedent("""
        import atexit, sys
        atexit.register(lambda: print("exit handlers ran", flush=True))
        sys.argv = ["hewl", "simulate", "--set", "no_such_parameter=1", "--out", sys.argv[1]]
        from hewl.cli import run
        run()
    """)
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "out")],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert "exit handlers ran" in out.stdout
    assert out.stderr.strip().startswith("hewl: error") and "no_such_parameter" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
