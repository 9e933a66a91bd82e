import os
import pathlib
import sys

import matplotlib

matplotlib.use("Agg")

# the canned models next to the tests are importable as `canned`
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
os.environ.setdefault("MPLBACKEND", "Agg")
