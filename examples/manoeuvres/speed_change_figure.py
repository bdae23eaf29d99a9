"""docs/figures/manoeuvre_speed_change.png: the speed_change built-in (thrust, speed against t).

Run from the repository root: ``PYTHONPATH=src python examples/manoeuvres/speed_change_figure.py``.
"""

from pathlib import Path

from supercav import plots
from supercav.manoeuvres.library import plan
from supercav.manoeuvres.spec import load_spec

ROOT = Path(__file__).resolve().parents[2]

if __name__ == "__main__":
    res = plan(load_spec(ROOT / "examples" / "manoeuvres" / "speed_change.toml"))
    print(res.solver_status, float(res.solution.tf))
    plots.thrust_figure([res]).savefig(ROOT / "docs" / "figures" / "manoeuvre_speed_change.png",
                                       dpi=110)
