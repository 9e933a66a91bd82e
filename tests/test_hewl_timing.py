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
