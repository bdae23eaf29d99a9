"""No stale number: the prose of docs/manoeuvres.md says what its built-ins table says, and the
table says what the built-in specs plan today.

The fast tests read the docs only: every final time, pitch and ratio that the prose quotes for a
built-in is the table's (to the digits written). The slow test plans the built-ins (not planing:
about 10 minutes) and compares the table and the prose's waypoint numbers with the plans.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC = (ROOT / "docs" / "manoeuvres.md").read_text(encoding="utf-8")
DIVE_10M_S = 2.3272  # the 10 m dive (paper mode), docs/reproduction.md and the prose


def builtins_table() -> dict[str, dict[str, str]]:
    """The rows of the built-ins table by spec name (the first word of the first cell)."""
    start = DOC.index("| spec | status | t_f [s]")
    lines = DOC[start:].splitlines()
    head = [c.strip() for c in lines[0].strip("|").split("|")]
    rows = {}
    for line in lines[2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        name = cells[0].split()[0]
        if name in rows:  # "planing on the fixed 8 x 5 mesh": a second planing row
            name += "_fixed"
        rows[name] = dict(zip(head, cells, strict=True))
    return rows


TABLE = builtins_table()


def section(title_start: str) -> str:
    i = DOC.index(f"### {title_start}")
    j = DOC.find("\n### ", i + 1)
    return DOC[i:j if j > 0 else None]


def _agree(prose: str, table: str) -> bool:
    """The prose number and the table's agree to the digits of the less precise one."""
    d = min(len(prose.partition(".")[2]), len(table.partition(".")[2]))
    return round(float(prose), d) == round(float(table), d)


def test_the_table_has_every_builtin():
    assert {"climb", "s_manoeuvre", "obstacle", "no_contact", "speed_change",
            "planing"} <= set(TABLE)


def test_climb_prose_is_the_table():
    text = section("climb.toml")
    m = re.search(r"\(2\.3272 s\): ([0-9.]+) s, ([0-9.]+) % slower", text)
    assert m, "the climb paragraph no longer states its time against the dive's"
    t_f = TABLE["climb"]["t_f [s]"]
    assert _agree(m.group(1), t_f)
    assert float(m.group(2)) == round(100 * (float(t_f) / DIVE_10M_S - 1), 1)


def test_s_manoeuvre_prose_is_the_table():
    text = section("s_manoeuvre.toml")
    m = re.search(r"Total ([0-9.]+) s", text)
    assert m and _agree(m.group(1), TABLE["s_manoeuvre"]["t_f [s]"])


def test_obstacle_prose_is_the_table():
    text = section("obstacle.toml")
    m = re.search(r"pitch up to ([0-9.]+)°\), t_f = ([0-9.]+) s", text)
    assert m
    assert _agree(m.group(1), TABLE["obstacle"]["max pitch [deg]"])
    assert _agree(m.group(2), TABLE["obstacle"]["t_f [s]"])


def test_speed_change_prose_is_the_table():
    text = section("speed_change.toml")
    m = re.search(r"t_f = ([0-9.]+) s, ([0-9.]+) % faster than the constant-thrust dive", text)
    assert m
    t_f = TABLE["speed_change"]["t_f [s]"]
    assert _agree(m.group(1), t_f)
    assert float(m.group(2)) == round(100 * (1 - float(t_f) / DIVE_10M_S))


def test_contact_prose_is_the_table():
    text = section("no_contact.toml and planing.toml")
    m = re.search(r"does\s+\*\*not\*\* plane: ([0-9.]+) s", text)
    assert m and _agree(m.group(1), TABLE["no_contact"]["t_f [s]"])
    m = re.search(r"t_f = ([0-9.]+) s, ([0-9.]+) % faster\s+than no_contact \(([0-9.]+) s\)", text)
    assert m
    assert _agree(m.group(1), TABLE["planing"]["t_f [s]"])
    assert _agree(m.group(3), TABLE["no_contact"]["t_f [s]"])
    assert float(m.group(2)) == round(100 * (1 - float(m.group(1)) / float(m.group(3))), 2)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["climb", "s_manoeuvre", "obstacle", "no_contact",
                                  "speed_change"])
def test_the_table_is_what_the_builtins_plan_today(name, builtin_plan):
    import math

    from supercav.manoeuvres.library import assess_manoeuvre

    res = builtin_plan(name)[1]  # planned in this run (tests/conftest.py: once per worker)
    v = builtin_plan.replay(name)
    row = TABLE[name]
    s = res.summary()
    assert assess_manoeuvre(res, v).status == row["status"]
    assert _agree(f"{s['final_time_s']:.6f}", row["t_f [s]"])
    assert _agree(f"{s['horizontal_distance_m']:.4f}", row["x [m]"])
    assert _agree(f"{s['max_pitch_deg']:.4f}", row["max pitch [deg]"])
    if name == "s_manoeuvre":  # the waypoint numbers of the prose
        text = section("s_manoeuvre.toml")
        m = re.search(r"waypoint at t = ([0-9.]+) s with omega = ([0-9.]+)°/s", text)
        assert m
        ph = s["phases"][0]
        assert _agree(f"{ph['final_time_s']:.6f}", m.group(1))
        assert _agree(f"{ph['end_state']['omega_degps']:.4f}", m.group(2))
        assert math.isclose(abs(ph["end_state"]["delta_N_deg"]), 1.34, rel_tol=1e-3)
