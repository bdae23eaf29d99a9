"""The manoeuvre figures of docs/figures (manoeuvre_paths.png, manoeuvre_speed_change.png, the
result figures of every built-in spec; with --planing manoeuvre_contact.png): now drawn by
``examples/figures.py --only manoeuvres``, which this runs.

Run from the repository root: ``PYTHONPATH=src python examples/manoeuvres/figures.py
[--planing]``.
"""

import runpy
import sys
from pathlib import Path

if __name__ == "__main__":
    sys.argv = [sys.argv[0], "--only", "manoeuvres", *sys.argv[1:]]
    runpy.run_path(str(Path(__file__).resolve().parents[1] / "figures.py"), run_name="__main__")
