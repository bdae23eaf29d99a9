"""report.html (supercav.report_html): one self-contained page per run, sweep and campaign.

Each page is built from real results (a solved and replayed dive, a planned manoeuvre, a sweep
on a real Dask cluster), parsed for any reference that is not a data: URI, and rendered in
headless Chromium (Debian's ``chromium`` package) behind a dead proxy with its network log on:
the screenshot must not be blank, must show the status badge's colour, and the page must have
made no network request. Where Chromium is not installed the rendering tests skip and say so.
"""

from __future__ import annotations

import base64
import collections
import hashlib
import json
import os
import shutil
import socket
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from supercav import plots, report_html

# slow: the quick loop (-m 'not slow') stays near a minute; CI runs every test
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
PNG = b"\x89PNG\r\n\x1a\n"


# ------------------------------------------------------------------------------ the DOM check
class _Refs(HTMLParser):
    """Every URL-valued attribute of every element, and the elements' order."""

    URL_ATTRS = {"src", "href", "srcset", "data", "poster", "action", "formaction",
                 "background", "xlink:href"}

    def __init__(self):
        super().__init__()
        self.refs: list[tuple[str, str, str]] = []
        self.tags: list[str] = []
        self.text: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        self._skip = tag in ("title", "style")
        for k, v in attrs:
            if k in self.URL_ATTRS:
                self.refs.append((tag, k, v or ""))
        if tag in ("script", "iframe", "object", "embed", "link"):
            self.refs.append((tag, "tag", tag))

    def handle_endtag(self, tag):
        self._skip = False

    def handle_data(self, data):
        if data.strip() and not getattr(self, "_skip", False):
            self.text.append(data.strip())


def _external_refs(page: str) -> list:
    p = _Refs()
    p.feed(page)
    bad = [r for r in p.refs if r[1] == "tag" or not r[2].startswith("data:")]
    # CSS can fetch too: url(...) and @import
    for needle in ("url(", "@import"):
        if needle in page.split("<body>")[0]:
            bad.append(("style", needle, needle))
    return bad


def _images(page: str) -> list[bytes]:
    p = _Refs()
    p.feed(page)
    out = []
    for tag, attr, v in p.refs:
        if tag == "img" and attr == "src":
            assert v.startswith("data:image/png;base64,")
            out.append(base64.b64decode(v.split(",", 1)[1]))
    return out


def test_the_dom_check_catches_external_references():
    bad = ('<html><head><link rel="stylesheet" href="https://cdn.example.org/x.css"></head>'
           '<body><img src="http://example.com/a.png"><a href="https://e.org">x</a></body></html>')
    assert len(_external_refs(bad)) == 4  # the link tag, its href, the img, the anchor


# ----------------------------------------------------------------------------- the browser
def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


CHROMIUM = _chromium()
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="headless Chromium is not installed (Debian: apt-get install -y "
    "chromium); the DOM check still runs")


def _dead_port() -> int:
    """A loopback port nothing listens on (bound, then closed)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def render(page_path: Path, tmp: Path, width: int = 1200, height: int = 1400):
    """Screenshot of ``page_path`` in headless Chromium behind a dead proxy, and the URLs of
    every request the page made (its network log: requests whose isolation key is the page's
    file:// origin; Chromium's own background requests have another key)."""
    shot, netlog = tmp / "shot.png", tmp / "net.json"
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
           "--disable-extensions", "--disable-background-networking", "--disable-sync",
           "--disable-component-update", f"--user-data-dir={tmp / 'profile'}",
           f"--proxy-server=127.0.0.1:{_dead_port()}", "--host-resolver-rules=MAP * ~NOTFOUND",
           f"--log-net-log={netlog}", f"--screenshot={shot}",
           f"--window-size={width},{height}", "--hide-scrollbars",
           page_path.resolve().as_uri()]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert shot.exists(), done.stderr[-2000:]
    log = json.loads(netlog.read_text())
    types = {v: k for k, v in log["constants"]["logEventTypes"].items()}
    urls = [e["params"]["url"] for e in log["events"]
            if types.get(e["type"]) == "URL_REQUEST_START_JOB"
            and "file://" in str(e.get("params", {}).get("network_isolation_key", ""))]
    from PIL import Image

    with Image.open(shot) as im:
        pixels = np.asarray(im.convert("RGB"), dtype=int)
    return pixels, urls


def _check_rendering(pixels: np.ndarray, colour_hex: str) -> None:
    white = np.all(pixels >= 250, axis=2)
    assert white.mean() < 0.97, "the screenshot is (nearly) blank"
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 50  # text and figures, not a fill
    rgb = np.array([int(colour_hex[i:i + 2], 16) for i in (1, 3, 5)])
    top = pixels[: pixels.shape[0] // 4]  # the status comes first: in the top quarter
    assert np.any(np.all(np.abs(top - rgb) <= 3, axis=2)), "no status badge at the top"


@needs_chromium
def test_the_network_check_sees_a_page_that_fetches(tmp_path):
    """Control: the same rendering sees the requests of a page with external resources."""
    page = tmp_path / "ext.html"
    page.write_text('<!DOCTYPE html><html><body><h1>x</h1><img src="http://example.com/a.png">'
                    '<link rel="stylesheet" href="https://cdn.example.org/x.css"></body></html>')
    _, urls = render(page, tmp_path)
    assert set(urls) == {"http://example.com/a.png", "https://cdn.example.org/x.css"}


# ---------------------------------------------------------------------------- real results
@pytest.fixture(scope="module")
def dive_page(reduced_dive, reduced_replay):
    from supercav.manoeuvres.report import assess, dive_record

    result, v = reduced_dive, reduced_replay  # this run's (tests/conftest.py)
    a = assess(result, v)
    record = dive_record(result, v, a)
    pngs = plots.result_pngs(result)
    return record, pngs, report_html.run_report(record, pngs)


@pytest.fixture(scope="module")
def plan_page(builtin_plan):
    from supercav.manoeuvres.library import assess_manoeuvre
    from supercav.manoeuvres.report import dive_record

    path = ROOT / "examples" / "manoeuvres" / "obstacle.toml"
    result = builtin_plan("obstacle")[1]  # planned in this run (tests/conftest.py)
    v = builtin_plan.replay("obstacle")
    record = dive_record(result, v, assess_manoeuvre(result, v))
    record["constraint_violations"] = result.constraint_violations()
    text = path.read_bytes()
    record["spec"] = {"path": str(path), "sha256": hashlib.sha256(text).hexdigest(),
                      "toml": text.decode()}
    pngs = plots.result_pngs(result)
    return record, pngs, report_html.run_report(record, pngs)


def test_dive_page_is_self_contained_and_complete(dive_page):
    record, pngs, page = dive_page
    assert _external_refs(page) == []
    assert "Content-Security-Policy" in page
    # every figure embedded, byte for byte, in the order given
    assert _images(page) == list(pngs.values())
    assert list(pngs) == ["trajectory.png", "states.png", "controls.png", "cavity.png"]
    p = _Refs()
    p.feed(page)
    # the status and its reason come first, before any table or figure
    assert p.text[1] == record["status"] and p.text[2] == record["reason"]
    assert p.tags.index("table") > p.tags.index("span")
    for heading in ("Summary", "Figures", "Checks", "Forward replay", "Solver stages",
                    "Input as given", "Versions"):
        assert heading in p.text
    assert f"{record['final_time_s']:.6g}" in p.text
    assert sum(1 for s in record["stages"]) == 2 and "Solve_Succeeded" in page
    import numpy as _np

    assert report_html.versions()["numpy"] == _np.__version__ and _np.__version__ in p.text


def test_plan_page_shows_the_spec_as_given_and_the_constraints(plan_page):
    record, pngs, page = plan_page
    assert _external_refs(page) == []
    assert "Manoeuvre &#x27;obstacle&#x27;" in page or "Manoeuvre 'obstacle'" in page
    p = _Refs()
    p.feed(page)
    assert record["spec"]["toml"].strip() in "\n".join(p.text)  # the file's text, as given
    assert "phase0.floor" in p.text
    assert "Constraints between the nodes (fine grid)" in p.text
    assert len(_images(page)) == len(pngs) == 4


@needs_chromium
@pytest.mark.parametrize("which", ["dive", "plan"])
def test_run_pages_render_in_chromium_without_network(which, dive_page, plan_page, tmp_path):
    record, _, page = dive_page if which == "dive" else plan_page
    path = tmp_path / report_html.REPORT
    report_html.write_report(path, page)
    pixels, urls = render(path, tmp_path)
    assert urls == []
    _check_rendering(pixels, report_html._STATUS_COLOUR[record["status"]])


# ------------------------------------------------------------------------------------ sweep
SWEEP = """
[sweep]
name = "tiny"
[base]
nodes = [4, 8]
[axes]
depth = [5.0]
speed = [85.0]
[[cases]]
depth = 40.0
speed = 85.0
"bounds.pitch_max_deg" = 1.0
"bounds.tf_max" = 1.0
"""


@pytest.fixture(scope="module")
def sweep_page(tmp_path_factory):
    from supercav import sweep

    tmp = tmp_path_factory.mktemp("sweep")
    path = tmp / "tiny.toml"
    path.write_text(SWEEP)
    table = sweep.run(path, out=tmp / "out", workers=1)
    rows = table.to_pylist()
    figs = {name: plots.figure_png(fig)
            for name, fig in plots.sweep_figures(table, "depth", "speed").items()}
    return rows, figs, report_html.sweep_report(table, figs, axes=("depth", "speed"),
                                                spec=SWEEP)


def test_sweep_page_tables_the_failures_and_why(sweep_page):
    rows, figs, page = sweep_page
    assert _external_refs(page) == []
    statuses = collections.Counter(r["status"] for r in rows)
    assert statuses["optimal"] == 1 and sum(statuses.values()) == 2
    bad = next(r for r in rows if r["status"] != "optimal")
    p = _Refs()
    p.feed(page)
    i = p.text.index("Cases that are not optimal, and why")
    j = p.text.index("Every case")
    assert bad["message"] in p.text[i:j] and bad["case_id"] in p.text[i:j]
    ok = next(r for r in rows if r["status"] == "optimal")
    assert ok["case_id"] not in p.text[i:j] and ok["case_id"] in p.text[j:]
    assert "1 of 2 cases optimal" in p.text[2]
    assert _images(page) == list(figs.values()) and len(figs) == 4
    assert "[[cases]]" in page


@needs_chromium
def test_sweep_page_renders_without_network(sweep_page, tmp_path):
    _, _, page = sweep_page
    path = tmp_path / "sweep.html"
    path.write_text(page)
    pixels, urls = render(path, tmp_path)
    assert urls == []
    _check_rendering(pixels, report_html._STATUS_COLOUR["unverified"])


# --------------------------------------------------------------------------------- campaign
def _campaign(tmp_path):
    """A campaign summary computed from its rows (the renderer's input), with a histogram."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rng = np.random.default_rng(3)
    ratio = 1.0 + np.abs(rng.normal(0.0, 0.03, 12))
    rows = [{"run": k, "seed": 100 + k, "status": "reached" if r < 1.05 else "missed",
             "message": "" if r < 1.05 else f"time {r:.3f} x the plant's optimum (> 1.05)",
             "time_ratio": float(r)} for k, r in enumerate(ratio)]
    counts = dict(collections.Counter(r["status"] for r in rows))
    summary = {"counts": counts, "runs": len(rows),
               "time_ratio_p50": float(np.median(ratio)),
               "time_ratio_p95": float(np.percentile(ratio, 95))}
    fig = Figure()
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.hist(ratio, bins=6)
    ax.set_xlabel("time / plant optimum [-]")
    return rows, summary, {"time_ratio.png": plots.figure_png(fig)}


def test_campaign_page_counts_and_lists_the_misses(tmp_path):
    rows, summary, figs = _campaign(tmp_path)
    page = report_html.campaign_report(summary, figs, rows=rows, config="[monte_carlo]\nruns=12")
    assert _external_refs(page) == []
    p = _Refs()
    p.feed(page)
    n_reached = summary["counts"].get("reached", 0)
    assert p.text[2] == f"{n_reached} of 12 runs reached the target"
    assert p.text[1] == ("reached" if n_reached == 12 else "missed")
    i, j = p.text.index("Runs not reached, and why"), p.text.index("Every run")
    missed = [r for r in rows if r["status"] != "reached"]
    assert missed  # the seed gives both kinds
    for r in missed:
        assert r["message"] in p.text[i:j]
    assert _images(page) == list(figs.values())


@needs_chromium
def test_campaign_page_renders_without_network(tmp_path):
    rows, summary, figs = _campaign(tmp_path)
    path = tmp_path / "campaign.html"
    report_html.write_report(path, report_html.campaign_report(summary, figs, rows=rows))
    assert path.stat().st_mode & 0o777 == 0o666 & ~_umask()
    pixels, urls = render(path, tmp_path)
    assert urls == []
    _check_rendering(pixels, report_html._STATUS_COLOUR["missed"])


def _umask() -> int:
    m = os.umask(0o022)
    os.umask(m)
    return m


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="record"):
        report_html.run_report({"final_time_s": 1.0}, {})
    with pytest.raises(ValueError, match="PNG"):
        report_html.run_report({"status": "failed"}, {"a.png": b"GIF89a"})
    with pytest.raises(ValueError, match="sweep row"):
        report_html.sweep_report([], {})


def test_guidance_run_page_puts_the_status_and_message_first():
    summary = {"status": "missed", "message": "end depth off by 0.21 m (tolerance 0.1 m)",
               "depth_m": 20.0, "final_time_s": 3.4, "failures": [
                   {"t_s": 0.5, "status": "Maximum_Iterations_Exceeded", "action": "held"}]}
    page = report_html.guidance_report(summary, {}, config="mass = 0.05\n")
    assert _external_refs(page) == []
    p = _Refs()
    p.feed(page)
    assert p.text[:3] == ["Closed-loop guidance of the 20 m dive", "missed", summary["message"]]
    assert "Maximum_Iterations_Exceeded" in p.text and "mass = 0.05" in p.text
    with pytest.raises(ValueError, match="status"):
        report_html.guidance_report({"final_time_s": 1.0})


@pytest.mark.slow
def test_a_real_campaign_page_tables_each_miss_with_its_run_and_why(tmp_path, capsys):
    """`supercav guide SPEC.toml` on the smoke campaign (1 run of the 20 m dive, stopped
    after 0.15 s: status "missed" with the reason): its report.html names every run that was not
    reached by its case_id with the row's message, embeds the campaign's own PNGs, and renders in
    Chromium without a network request."""
    import json

    from supercav.cli import main
    from supercav.guidance.campaign import read_campaign

    out = tmp_path / "c"
    spec = Path(__file__).resolve().parents[1] / "examples" / "guidance" / "smoke_campaign.toml"
    code = main(["guide", str(spec), "--monte-carlo", "1", "--workers", "0", "--out", str(out),
                 "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert code == (0 if summary["counts"].get("reached", 0) == 1 else 1)
    rows = read_campaign(out).to_pylist()
    assert len(rows) == 1
    page = (out / "report.html").read_text(encoding="utf-8")
    assert _external_refs(page) == []
    p = _Refs()
    p.feed(page)
    i, j = p.text.index("Runs not reached, and why"), p.text.index("Every run")
    missed = [r for r in rows if r["status"] != "reached"]
    assert missed  # stopped at 0.15 s: never at the target
    for r in missed:
        k = p.text.index(r["case_id"], i, j)  # the run, then its status and its reason
        assert r["message"] and r["message"] in p.text[k:j]
    pngs = sorted(out.glob("*.png"))
    assert {q.name for q in pngs} == {"end_errors.png", "time_ratio.png", "step_times.png",
                                      "trajectories.png"}
    assert sorted(_images(page)) == sorted(q.read_bytes() for q in pngs)
    assert all(q.stat().st_mode & 0o777 == 0o666 & ~_umask() for q in [*pngs, out / "report.html"])
    if CHROMIUM:
        pixels, urls = render(out / "report.html", tmp_path)
        assert urls == []
        _check_rendering(pixels, report_html._STATUS_COLOUR["missed"])


@pytest.mark.slow
def test_every_file_of_a_guide_run_has_the_usual_mode(tmp_path):
    """`supercav guide` (a 10 m flight stopped after 0.1 s): the set it writes (trajectory.csv,
    guidance.png, solve_times.png, report.html, result.json) is 0666 less the umask, like every
    other command's (issue 22: its PNGs were 0600)."""
    from supercav.cli import main

    cfg = tmp_path / "g.toml"
    cfg.write_text("stop_at_s = 0.1\njit = false\n")
    out = tmp_path / "g"
    old = os.umask(0o022)
    try:
        code = main(["guide", "--depth", "10", "--config", str(cfg), "--out", str(out),
                     "--json"])
    finally:
        os.umask(old)
    assert code == 1  # stopped: "missed"
    sets = [d for d in tmp_path.iterdir() if d.is_dir() and (d / "result.json").exists()]
    assert len(sets) == 1
    names = {p.name for p in sets[0].iterdir()}
    assert {"guidance.png", "solve_times.png", "report.html", "result.json"} <= names
    assert all(p.stat().st_mode & 0o777 == 0o644 for p in sets[0].iterdir())
