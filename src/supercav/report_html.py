"""One self-contained HTML page per run (``report.html``), per sweep and per guidance campaign.

Every page is a single file with no external resource: the style is inline, there is no
script, every figure is embedded as a ``data:image/png;base64`` URI. What comes first is what a
reader needs first: the status and the one line saying why. Then the summary, the figures, the
checks (the forward replay against its thresholds, the constraint check between the nodes), the
solver stages, the input as given (the spec file's text, or the configuration) and the versions
of the software that made it.

- :func:`run_report` — a dive or a plan, from its record (the result.json content the CLI
  builds, ``supercav.manoeuvres.report.dive_record`` plus the plan's keys) and its figures;
- :func:`sweep_report` — a sweep, from its rows (``supercav.sweep`` results table, a
  ``pyarrow.Table`` or a list of dicts) and its maps: the status counts, the table of the cases
  that are not optimal with their messages, every case;
- :func:`campaign_report` — a guidance campaign, from its summary dict and figures (and its rows
  if given: the runs that were not reached and why).

Each returns the page as a ``str``; :func:`write_report` writes it atomically (usual mode).
"""

from __future__ import annotations

import base64
import html
import json
import math
import platform
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["run_report", "sweep_report", "campaign_report", "write_report", "versions",
           "REPORT"]

REPORT = "report.html"  # the file name in an output set

_STATUS_COLOUR = {"optimal": "#1a7f37", "reached": "#1a7f37", "acceptable": "#9a6700",
                  "unverified": "#bc4c00", "missed": "#bc4c00", "failed": "#cf222e"}

_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Helvetica,Arial,sans-serif;margin:1.5em auto;
max-width:1100px;padding:0 1em;color:#1f2328;line-height:1.4}
h1{font-size:1.5em;margin-bottom:.2em}h2{font-size:1.2em;border-bottom:1px solid #d0d7de;
padding-bottom:.2em;margin-top:1.6em}
.status{display:inline-block;padding:.25em .8em;border-radius:1em;color:#fff;font-weight:600;
font-size:1.1em}.reason{font-size:1.05em;margin:.5em 0 1em 0}
table{border-collapse:collapse;margin:.5em 0;font-size:.9em}
td,th{border:1px solid #d0d7de;padding:.25em .6em;text-align:left;vertical-align:top}
th{background:#f6f8fa}td.num{text-align:right;font-variant-numeric:tabular-nums}
.ok{color:#1a7f37;font-weight:600}.bad{color:#cf222e;font-weight:600}
pre{background:#f6f8fa;border:1px solid #d0d7de;padding:.8em;overflow-x:auto;font-size:.85em}
figure{margin:1em 0}figure img{max-width:100%;border:1px solid #d0d7de}
figcaption{font-size:.85em;color:#57606a}.muted{color:#57606a;font-size:.85em}
"""


def versions() -> dict[str, str]:
    """Versions of the software that made a page: supercav, Python and the numerical stack."""
    from importlib import metadata

    out = {"python": platform.python_version(), "platform": platform.platform()}
    for dist in ("supercav", "numpy", "scipy", "casadi", "matplotlib", "dask", "pyarrow"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            continue
    return out


# ------------------------------------------------------------------------------------ pieces
def _e(value: Any) -> str:
    return html.escape(str(value), quote=True)


def _fmt(value: Any) -> str:
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if not math.isfinite(value):
            return "—"
        return f"{value:.6g}"
    if isinstance(value, (list, tuple)) and all(isinstance(v, (int, float)) for v in value):
        return ", ".join(_fmt(v) for v in value)
    return str(value)


def _cell(value: Any) -> str:
    num = isinstance(value, (int, float)) and not isinstance(value, bool)
    return f'<td class="num">{_e(_fmt(value))}</td>' if num else f"<td>{_e(_fmt(value))}</td>"


def _kv_table(items: Mapping[str, Any]) -> str:
    rows = []
    for k, v in items.items():
        if isinstance(v, Mapping):
            inner = _kv_table(v) if v else "—"
            rows.append(f"<tr><th>{_e(k)}</th><td>{inner}</td></tr>")
        elif isinstance(v, (list, tuple)) and v and all(isinstance(x, Mapping) for x in v):
            rows.append(f"<tr><th>{_e(k)}</th><td>{_rows_table(v)}</td></tr>")
        else:
            rows.append(f"<tr><th>{_e(k)}</th>{_cell(v)}</tr>")
    return "<table>" + "".join(rows) + "</table>"


def _rows_table(rows: Sequence[Mapping[str, Any]], columns: Sequence[str] | None = None) -> str:
    if not rows:
        return '<p class="muted">none</p>'
    cols = list(columns) if columns is not None else list(dict.fromkeys(
        k for r in rows for k in r))
    head = "".join(f"<th>{_e(c)}</th>" for c in cols)
    body = "".join("<tr>" + "".join(_cell(r.get(c)) for c in cols) + "</tr>" for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _status(status: str, reason: str | None) -> str:
    colour = _STATUS_COLOUR.get(str(status), "#57606a")
    out = f'<p><span class="status" style="background:{colour}">{_e(status)}</span></p>'
    if reason:
        out += f'<p class="reason">{_e(reason)}</p>'
    return out


def _figures(figures: Mapping[str, bytes] | None, captions: Mapping[str, str] | None = None
             ) -> str:
    if not figures:
        return '<p class="muted">no figures</p>'
    parts = []
    for name, data in figures.items():
        if not isinstance(data, (bytes, bytearray)) or data[:8] != b"\x89PNG\r\n\x1a\n":
            raise ValueError(f"figures[{name!r}] must be the bytes of a PNG file")
        uri = "data:image/png;base64," + base64.b64encode(bytes(data)).decode("ascii")
        cap = (captions or {}).get(name, name)
        parts.append(f'<figure><img alt="{_e(name)}" src="{uri}"><figcaption>{_e(cap)}'
                     f"</figcaption></figure>")
    return "".join(parts)


def _page(title: str, body: str) -> str:
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            # no resource of any kind may be fetched: the policy says so to the browser too
            "<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; "
            "img-src data:; style-src 'unsafe-inline'\">"
            f"<title>{_e(title)}</title><style>{_CSS}</style></head><body>{body}"
            "</body></html>\n")


def _json_block(value: Any) -> str:
    return "<pre>" + _e(json.dumps(value, indent=2, allow_nan=True, default=str)) + "</pre>"


def _versions(given: Mapping[str, Any] | None) -> str:
    v = dict(given) if given else versions()
    return _kv_table(v)


# ---------------------------------------------------------------------------------- one run
_SUMMARY_KEYS = (("name", "manoeuvre"), ("final_time_s", "final time [s]"),
                 ("horizontal_distance_m", "horizontal distance [m]"),
                 ("max_pitch_deg", "largest |pitch| [deg]"),
                 ("final_speed_mps", "final speed [m/s]"),
                 ("objective", "objective"),
                 ("bound_violation_rel", "largest bound violation between the nodes [-]"),
                 ("constraint_violation_max", "largest constraint violation (fine grid) [-]"),
                 ("solver_status", "solver status"), ("return_status", "IPOPT return status"),
                 ("exit_code", "exit code"), ("run_id", "run id"), ("out", "output set"))


def _run_title(record: Mapping[str, Any]) -> str:
    if record.get("name"):
        return f"Manoeuvre '{record['name']}'"
    c = record.get("config") or {}
    if "depth_m" in c:
        return f"Dive of {c['depth_m']:g} m at {c.get('speed_mps', float('nan')):g} m/s"
    return "supercav run"


def run_report(record: Mapping[str, Any], figures: Mapping[str, bytes] | None = None, *,
               title: str | None = None, captions: Mapping[str, str] | None = None) -> str:
    """The page of one dive or plan: ``record`` is its result.json content (status, reason,
    summary keys, acceptance, verification, stages, config, and for a plan spec, phases and
    constraint_violations), ``figures`` PNG bytes by file name (embedded in that order)."""
    if not isinstance(record, Mapping) or "status" not in record:
        raise ValueError("record must be a result record with a 'status' (result.json)")
    title = title or _run_title(record)
    body = [f"<h1>{_e(title)}</h1>",
            _status(record["status"], record.get("reason") or record.get("message"))]
    problems = record.get("file_problems") or []
    if problems:
        body.append("<p class=\"bad\">files left out: " + _e("; ".join(problems)) + "</p>")
    summary = {label: record[k] for k, label in _SUMMARY_KEYS if k in record}
    body += ["<h2>Summary</h2>", _kv_table(summary)]
    if record.get("phases"):
        rows = []
        for k, ph in enumerate(record["phases"]):
            row = {"phase": k + 1, "ends at t [s]": ph.get("final_time_s"),
                   "duration [s]": ph.get("duration_s")}
            row.update({f"end {n}": v for n, v in (ph.get("end_state") or {}).items()})
            rows.append(row)
        body += ["<h3>Phases</h3>", _rows_table(rows)]
    body += ["<h2>Figures</h2>", _figures(figures, captions)]
    body.append("<h2>Checks</h2>")
    acc = record.get("acceptance") or {}
    checks = acc.get("checks") or {}
    if checks:
        rows = []
        for name, c in checks.items():
            if isinstance(c, Mapping):
                ok = c.get("ok")
                rows.append({"check": name, "value": c.get("value"), "limit": c.get("limit"),
                             "held": "yes" if ok else "NO"})
            else:
                rows.append({"check": name, "value": c, "limit": None, "held": None})
        body.append(_rows_table(rows, ("check", "value", "limit", "held")))
    else:
        body.append('<p class="muted">no replay checks (the replay was not run or the solve '
                    "failed)</p>")
    if acc.get("thresholds"):
        body += ["<h3>Replay thresholds</h3>", _kv_table(acc["thresholds"])]
    ver = record.get("verification")
    if ver:
        keep = {k: v for k, v in ver.items() if not isinstance(v, list) or len(v) <= 8}
        body += ["<h3>Forward replay</h3>", _kv_table(keep)]
    cons = record.get("constraint_violations")
    if cons:
        rows = [{"constraint": k, "violation (relative)": v,
                 "held to 1 %": "yes" if v <= 0.01 else "NO"}
                for k, v in sorted(cons.items(), key=lambda kv: -kv[1])]
        body += ["<h3>Constraints between the nodes (fine grid)</h3>", _rows_table(rows)]
    stages = record.get("stages") or []
    body += ["<h2>Solver stages</h2>", _rows_table(stages)]
    body.append("<h2>Input as given</h2>")
    spec = record.get("spec")
    if isinstance(spec, Mapping) and spec.get("toml") is not None:
        body.append(f"<p>spec file {_e(spec.get('path', ''))}, SHA-256 "
                    f"<code>{_e(spec.get('sha256', ''))}</code></p>")
        body.append("<pre>" + _e(spec["toml"]) + "</pre>")
    if record.get("config") is not None:
        body += ["<h3>Configuration</h3>", _json_block(record["config"])]
    if record.get("trim"):
        body += ["<h3>Trim</h3>", _kv_table(record["trim"])]
    body += ["<h2>Versions</h2>", _versions(record.get("versions"))]
    return _page(title, "".join(body))


# ------------------------------------------------------------------------------------ sweep
_SWEEP_SHOWN = ("case_id", "status", "message", "final_time_s", "horizontal_distance_m",
                "max_pitch_deg", "transom_clearance_m", "depth_error_m", "pitch_error_deg",
                "iterations", "stage_status")


def _as_rows(table: Any) -> list[dict]:
    if hasattr(table, "to_pylist"):
        return list(table.to_pylist())
    return [dict(r) for r in table]


def sweep_report(table: Any, figures: Mapping[str, bytes] | None = None, *,
                 axes: Sequence[str] = (), spec: Mapping[str, Any] | str | None = None,
                 title: str = "Envelope sweep", run_versions: Mapping[str, Any] | None = None
                 ) -> str:
    """The page of a sweep: the status counts first, the maps, the table of every case that
    is not optimal with its message (why), then every case (``axes`` columns first) and the
    sweep file (``spec``: its text, or a dict shown as JSON)."""
    rows = _as_rows(table)
    if not rows:
        raise ValueError("table must hold at least one sweep row")
    counts: dict[str, int] = {}
    for r in rows:
        counts[str(r.get("status"))] = counts.get(str(r.get("status")), 0) + 1
    n_ok = counts.get("optimal", 0)
    overall = "optimal" if n_ok == len(rows) else ("failed" if n_ok == 0 else "unverified")
    reason = (f"{n_ok} of {len(rows)} cases optimal; "
              + ", ".join(f"{v} {k}" for k, v in sorted(counts.items()) if k != "optimal"))
    body = [f"<h1>{_e(title)}</h1>", _status(overall, reason.rstrip("; "))]
    body += ["<h2>Status counts</h2>", _kv_table(counts)]
    body += ["<h2>Maps</h2>", _figures(figures)]
    cols = [c for c in ("case_id", *axes) if c] + [c for c in _SWEEP_SHOWN
                                                   if c not in ("case_id",)]
    cols = [c for c in dict.fromkeys(cols) if any(c in r for r in rows)]
    bad = [r for r in rows if r.get("status") != "optimal"]
    body += ["<h2>Cases that are not optimal, and why</h2>",
             _rows_table(bad, [c for c in cols if c in ("case_id", *axes, "status", "message",
                                                          "stage_status")])]
    body += ["<h2>Every case</h2>", _rows_table(rows, cols)]
    if spec is not None:
        body.append("<h2>Sweep file as given</h2>")
        body.append("<pre>" + _e(spec) + "</pre>" if isinstance(spec, str)
                    else _json_block(spec))
    body += ["<h2>Versions</h2>", _versions(run_versions)]
    return _page(title, "".join(body))


# --------------------------------------------------------------------------------- campaign
def campaign_report(summary: Mapping[str, Any], figures: Mapping[str, bytes] | None = None,
                    *, rows: Any = None, config: Any = None,
                    title: str = "Guidance campaign") -> str:
    """The page of a guidance (Monte Carlo) campaign: ``summary`` (its summary.json: counts
    per status, success rate and its bound, error percentiles, ...; a ``status`` / ``reason``
    pair if it has one), the histograms and maps in ``figures``, the runs that were not
    "reached" with their messages (from ``rows``, if given), and the configuration."""
    if not isinstance(summary, Mapping):
        raise ValueError("summary must be a dict (the campaign's summary.json)")
    counts = summary.get("counts") or summary.get("status_counts") or {}
    status = summary.get("status")
    reason = summary.get("reason") or summary.get("message")
    if status is None:
        n = sum(int(v) for v in counts.values()) if counts else None
        k = int(counts.get("reached", 0)) if counts else None
        status = ("reached" if n and k == n else "missed") if n else "unknown"
        if n:
            reason = f"{k} of {n} runs reached the target"
    body = [f"<h1>{_e(title)}</h1>", _status(status, reason)]
    body += ["<h2>Summary</h2>", _kv_table({k: v for k, v in summary.items()
                                             if k not in ("status", "reason", "message")})]
    body += ["<h2>Figures</h2>", _figures(figures)]
    if rows is not None:
        rs = _as_rows(rows)
        bad = [r for r in rs if r.get("status") != "reached"]
        cols = [c for c in ("case_id", "index", "run", "run_id", "seed", "status", "message",
                            "reason") if any(c in r for r in rs)]
        body += ["<h2>Runs not reached, and why</h2>", _rows_table(bad, cols or None)]
        body += ["<h2>Every run</h2>", _rows_table(rs)]
    if config is not None:
        body.append("<h2>Configuration as given</h2>")
        body.append("<pre>" + _e(config) + "</pre>" if isinstance(config, str)
                    else _json_block(config))
    body += ["<h2>Versions</h2>", _versions(summary.get("versions"))]
    return _page(title, "".join(body))


def guidance_report(summary: Mapping[str, Any], figures: Mapping[str, bytes] | None = None,
                    *, config: Any = None) -> str:
    """The page of one closed-loop run (``GuidanceResult.summary()``: its status and message
    first, the end errors, the open loop, the step times, every failed step and what the loop
    did), its figures and its configuration (the guidance TOML's text, or a dict)."""
    if not isinstance(summary, Mapping) or "status" not in summary:
        raise ValueError("summary must be a GuidanceResult.summary() dict with a 'status'")
    depth = summary.get("depth_m")
    title = ("Closed-loop guidance" + (f" of the {depth:g} m dive" if isinstance(
        depth, (int, float)) else ""))
    if isinstance(summary.get("spec"), str):  # a manoeuvre spec flown (supercav guide SPEC)
        title = f"Closed-loop guidance of the spec {summary['spec']}"
    return campaign_report(summary, figures, config=config, title=title)


__all__ += ["guidance_report"]


def write_report(path, page: str):
    """Write a page atomically with the usual mode (``supercav.io.write_text_atomic``)."""
    from .io import write_text_atomic

    return write_text_atomic(path, page)
