"""A machine's steady-state relations (hewl.quasistatic.machine_relations) found in the
compile cache by a new process: the same numbers as solving them, no derivation, a new
record for new values, and a record that is not the one written is not used."""

import json
import os
import subprocess
import sys
import textwrap

import pytest

# prints float.hex of the relations on a grid of torques, speeds and currents; with
# "no-derive" any derivation raises (a hit must not need one)
SCRIPT = textwrap.dedent("""
    import sys
    import numpy as np
    import pog
    from hewl.params import defaults
    from hewl.quasistatic import machine_relations
    if "no-derive" in sys.argv:
        def refuse(*a, **k):
            raise AssertionError("derived")
        pog.derive = refuse
    v = defaults()
    v["em2.R_s"] *= float(sys.argv[1])
    current, losses = machine_relations(v, "em2")
    T = np.linspace(-900.0, 900.0, 37)
    w = np.linspace(-400.0, 400.0, 37)
    out = np.concatenate([current(T, w), losses(current(T, w), w), losses(T, -w)])
    print(" ".join(float(x).hex() for x in out))
""")


def _run(cache, *args):
    env = dict(os.environ, POG_CACHE_DIR=str(cache))
    done = subprocess.run([sys.executable, "-c", SCRIPT, *args], env=env, text=True,
                          capture_output=True, timeout=300)
    return done.returncode, done.stdout.strip(), done.stderr


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    root = tmp_path_factory.mktemp("relations")
    code, first, err = _run(root, "1.0")
    assert code == 0, err
    return root, first


def test_a_new_process_finds_the_relations_without_deriving(cache):
    root, first = cache
    code, again, err = _run(root, "1.0", "no-derive")
    assert code == 0, err
    assert again == first  # bit for bit


def test_other_values_are_solved_again(cache):
    root, first = cache
    code, _, err = _run(root, "1.5", "no-derive")
    assert code != 0 and "derived" in err  # not found by the record of other values
    code, other, err = _run(root, "1.5")
    assert code == 0, err
    assert other != first  # a larger stator resistance loses more
    code, again, err = _run(root, "1.5", "no-derive")
    assert code == 0 and again == other, err


def test_an_edited_record_is_not_used(tmp_path):
    code, first, err = _run(tmp_path, "1.0")
    assert code == 0, err
    [path] = tmp_path.glob("relations-*.json")
    rec = json.loads(path.read_text())
    rec["losses"] = rec["losses"].replace("return ", "return 0*")
    path.write_text(json.dumps(rec))
    code, _, err = _run(tmp_path, "1.0", "no-derive")
    assert code != 0 and "derived" in err  # its hash does not match: solved again
    code, again, err = _run(tmp_path, "1.0")
    assert code == 0 and again == first, err
