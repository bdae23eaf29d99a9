"""The figures of docs/manoeuvres.md from the built-in specs of this folder:
docs/figures/manoeuvre_paths.png (climb, S, obstacle: depth against x with the floor, pitch
against t), manoeuvre_contact.png (no_contact and planing) and manoeuvre_speed_change.png
(thrust and speed against t). Prints each plan's solver status and final time.

Run from the repository root: ``PYTHONPATH=src python examples/manoeuvres/figures.py``.
"""

from pathlib import Path

from supercav import plots
from supercav.manoeuvres.library import plan
from supercav.manoeuvres.spec import load_spec

ROOT = Path(__file__).resolve().parents[2]
FIG = ROOT / "docs" / "figures"


def _plan(name):
    res = plan(load_spec(ROOT / "examples" / "manoeuvres" / f"{name}.toml"))
    print(f"{name}: {res.solver_status}, t_f = {float(res.solution.tf):.4f} s", flush=True)
    return res


if __name__ == "__main__":
    paths = [_plan(n) for n in ("climb", "s_manoeuvre", "obstacle")]
    plots.manoeuvre_figure(paths).savefig(FIG / "manoeuvre_paths.png", dpi=110)
    contact = [_plan(n) for n in ("no_contact", "planing")]
    plots.manoeuvre_figure(contact).savefig(FIG / "manoeuvre_contact.png", dpi=110)
    plots.thrust_figure([_plan("speed_change")]).savefig(FIG / "manoeuvre_speed_change.png",
                                                         dpi=110)
