"""Figures of dive results (paper Figures 6-9 and a cavity snapshot). The only module importing
matplotlib; it renders with the non-interactive Agg canvas and never touches pyplot's global state.

Every function takes result objects (``supercav.manoeuvres.dive.DiveResult``) and returns a
``matplotlib.figure.Figure``; save it with ``fig.savefig(path)``. Angles are plotted in degrees,
everything else in SI units, each axis labelled with its unit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .manoeuvres.snapshot import cavity_snapshot, time_of_max_immersion, transom_immersion

__all__ = [
    "trajectory_figure",
    "pitch_figure",
    "cavitator_figure",
    "fin_figure",
    "replay_figure",
    "cavity_figure",
    "guidance_figure",
    "guidance_solve_time_figure",
    "guidance_comparison_figure",
    "thrust_figure",
]

_POINTS = 401  # -, plotting points per curve (our choice: smooth at figure resolution)
_SIZE = (6.4, 4.0)  # in, figure size


def _as_list(results) -> list:
    items = list(results) if isinstance(results, Sequence) else [results]
    if not items:
        raise ValueError("results must be one DiveResult or a non-empty sequence of them")
    return items


def _labels(items, labels) -> list[str]:
    if labels is None:
        return [f"Δh = {r.config.depth:g} m" for r in items]
    labels = [str(s) for s in labels]
    if len(labels) != len(items):
        raise ValueError(f"labels must have one entry per result ({len(items)}), "
                         f"got {len(labels)}")
    return labels


def _figure() -> tuple[Figure, object]:
    fig = Figure(figsize=_SIZE, layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot()


def _grid(result) -> np.ndarray:
    sol = result.solution
    return np.linspace(float(sol.t0), float(sol.tf), _POINTS)


def _finish(ax, xlabel: str, ylabel: str, title: str) -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend()


def trajectory_figure(results, labels: Sequence[str] | None = None) -> Figure:
    """Mass-centre height y [m] against horizontal distance x [m] (paper Fig. 6)."""
    items = _as_list(results)
    fig, ax = _figure()
    for r, label in zip(items, _labels(items, labels), strict=True):
        x = np.asarray(r.solution.state(_grid(r)))
        ax.plot(x[:, 0], x[:, 1], label=label)
    _finish(ax, "horizontal distance x [m]", "height y [m] (up)", "Optimal diving trajectories")
    return fig


def _time_plot(results, labels, column, ylabel: str, title: str) -> Figure:
    items = _as_list(results)
    fig, ax = _figure()
    for r, label in zip(items, _labels(items, labels), strict=True):
        t = _grid(r)
        ax.plot(t, np.degrees(column(r, t)), label=label)
    _finish(ax, "time t [s]", ylabel, title)
    return fig


def pitch_figure(results, labels: Sequence[str] | None = None) -> Figure:
    """Pitch angle theta [deg] against time [s] (paper Fig. 7)."""
    return _time_plot(results, labels, lambda r, t: np.asarray(r.solution.state(t))[:, 4],
                      "pitch angle θ [deg]", "Pitch angle")


def cavitator_figure(results, labels: Sequence[str] | None = None) -> Figure:
    """Cavitator deflection delta_N [deg] against time [s] (paper Fig. 8)."""
    return _time_plot(results, labels, lambda r, t: np.asarray(r.controls(t))[:, 0],
                      "cavitator angle δ_N [deg]", "Cavitator control")


def fin_figure(results, labels: Sequence[str] | None = None) -> Figure:
    """Fin deflection delta_F [deg] against time [s] (paper Fig. 9)."""
    return _time_plot(results, labels, lambda r, t: np.asarray(r.controls(t))[:, 1],
                      "fin angle δ_F [deg]", "Fin control")


def cavity_figure(result, t: float | None = None, exaggeration: float = 5.0,
                  m: int = 60) -> Figure:
    """Cavity outline (eq. 4) and body at time ``t`` [s]; default: the time of the largest
    transom immersion (``time_of_max_immersion``). Coordinates relative to the current cavitator;
    the vertical axis is stretched ``exaggeration`` times (said on the axis label)."""
    if not isinstance(exaggeration, (int, float)) or not math.isfinite(exaggeration) \
            or exaggeration <= 0:
        raise ValueError(f"exaggeration must be a finite number > 0, got {exaggeration!r}")
    if t is None:
        t = time_of_max_immersion(result)
    snap = cavity_snapshot(result, t, m=m)
    h0 = float(transom_immersion(result, [snap["t"]], raw=True)[0])  # < 0: gap to the wall
    x0, y0 = snap["cavitator"]
    fig, ax = _figure()
    open_ = snap["radius"] > 0.0
    last = min(int(np.count_nonzero(open_)) + 1, open_.size)  # include the closure point
    ax.plot(snap["centre_x"] - x0, snap["centre_y"] - y0, ":", color="0.5",
            label="past cavitator track")
    ax.plot(snap["upper_x"][:last] - x0, snap["upper_y"][:last] - y0, color="tab:blue",
            label="cavity boundary (eq. 4)")
    ax.plot(snap["lower_x"][:last] - x0, snap["lower_y"][:last] - y0, color="tab:blue")
    ax.fill(snap["body_x"] - x0, snap["body_y"] - y0, color="tab:orange", alpha=0.6,
            label="vehicle")
    ax.set_aspect(float(exaggeration))
    k = f"{exaggeration:g}"
    contact = (f"transom immersion h0 = {1000.0 * h0:.1f} mm" if h0 > 0.0
               else f"transom gap to the wall {-1000.0 * h0:.1f} mm")
    _finish(ax, "x − x_N(t) [m]", f"y − y_N(t) [m]  (vertical scale ×{k})",
            f"Cavity at t = {snap['t']:.3f} s, Δh = {result.config.depth:g} m, {contact}")
    return fig


def replay_figure(verifications, labels: Sequence[str]) -> Figure:
    """Depth error [m] of forward-simulation replays against time [s]: simulated minus
    collocated height, one line per ``Verification`` (``supercav.manoeuvres.verify``)."""
    items = _as_list(verifications)
    if len(labels) != len(items):
        raise ValueError(f"labels must have {len(items)} entries, got {len(labels)}")
    fig, ax = _figure()
    for v, lab in zip(items, labels, strict=True):
        err = np.asarray(v.replay_error, dtype=float)
        ax.plot(np.asarray(v.replay_t, dtype=float), err[:, 1], label=lab)
    ax.axhline(0.0, color="0.6", lw=0.8)
    _finish(ax, "time t [s]", "depth error y_sim − y_colloc [m]",
            "Replay of the optimal controls in the delay model")
    return fig


# --------------------------------------------------------------------------------------------
# Sweep maps (supercav.sweep): each takes the results table (a pyarrow.Table or a list of row
# dicts, columns as in docs/sweep.md) and returns a Figure.
# --------------------------------------------------------------------------------------------
__all__ += [
    "sweep_time_figure",
    "sweep_pitch_figure",
    "planing_boundary_figure",
    "sweep_status_figure",
    "sweep_figures",
]

_SWEEP_LABELS = {
    "depth": "depth change Δh [m]",
    "speed": "initial speed V0 [m/s]",
    "params.sigma": "cavitation number σ [-]",
    "bounds.delta_N_max_deg": "|δ_N| bound [deg]",
    "bounds.delta_F_max_deg": "|δ_F| bound [deg]",
}
_SOLVED = ("optimal", "acceptable", "unverified")
_STATUS_STYLE = {  # status -> (marker, colour)
    "optimal": ("o", "tab:green"),
    "acceptable": ("s", "tab:olive"),
    "unverified": ("D", "tab:orange"),
    "failed": ("X", "tab:red"),
}


def _sweep_rows(table, *columns: str | None) -> list[dict]:
    rows = table.to_pylist() if hasattr(table, "to_pylist") else [dict(r) for r in table]
    if not rows:
        raise ValueError("table must hold at least one sweep row")
    for c in ("status",) + tuple(c for c in columns if c is not None):
        if c not in rows[0]:
            raise ValueError(f"table has no column {c!r} (columns: {', '.join(rows[0])})")
    return rows


def _sweep_label(name: str) -> str:
    return _SWEEP_LABELS.get(name, name)


def _axis_positions(values) -> tuple[list[float], list | None]:
    """Numeric positions of the values; category positions and labels if they are not numbers."""
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return [float(v) for v in values], None
    cats = sorted({str(v) for v in values})
    return [float(cats.index(str(v))) for v in values], cats


def _curves_figure(table, x: str, group: str | None, column: str, ylabel: str,
                   title: str) -> Figure:
    rows = _sweep_rows(table, x, group, column)
    fig, ax = _figure()
    keys = [None]
    if group is not None:
        keys = list({r[group] for r in rows})
        numeric = all(isinstance(k, (int, float)) and not isinstance(k, bool) for k in keys)
        keys.sort(key=(lambda k: k) if numeric else str)
    colours = [f"C{k % 10}" for k in range(len(keys))]
    failed_drawn = False
    for key, colour in zip(keys, colours, strict=True):
        sel = [r for r in rows if group is None or r[group] == key]
        sel.sort(key=lambda r: r[x])
        good = [r for r in sel if r["status"] in _SOLVED and r[column] is not None
                and math.isfinite(r[column])]
        label = None
        if group is not None:
            name, _, unit = _sweep_label(group).partition(" [")
            label = (f"{name} = {key:g} {unit.rstrip(']')}".rstrip(" -")
                     if isinstance(key, (int, float)) else f"{name} = {key}")
        if good:
            ax.plot([r[x] for r in good], [r[column] for r in good], "-", color=colour,
                    label=label)
            for r in good:
                marker, _ = _STATUS_STYLE[r["status"]]
                face = colour if r["status"] == "optimal" else "white"
                ax.plot(r[x], r[column], marker, color=colour, markerfacecolor=face)
        bad = [r for r in sel if r not in good]
        if bad:
            ax.plot([r[x] for r in bad], [0.02] * len(bad), "x", color=colour, ms=9, mew=2,
                    transform=ax.get_xaxis_transform(),
                    label=None if failed_drawn else "× no solution (at the axis)")
            failed_drawn = True
    ax.plot([], [], "o", color="0.3", label="optimal (converged, replay passed)")
    ax.plot([], [], "o", color="0.3", markerfacecolor="white", label="other status")
    _finish(ax, _sweep_label(x), ylabel, title)
    ax.legend(fontsize=8)
    return fig


def sweep_time_figure(table, x: str = "depth", group: str | None = "speed") -> Figure:
    """Minimum time t_f [s] against ``x`` (default the depth change), one curve per ``group``
    value (default the initial speed); cases with no solution are crosses on the axis."""
    return _curves_figure(table, x, group, "final_time_s", "minimum time t_f [s]",
                          "Minimum dive time")


def sweep_pitch_figure(table, x: str = "depth", group: str | None = "speed") -> Figure:
    """Peak pitch |θ| [deg] against ``x``, one curve per ``group`` value."""
    return _curves_figure(table, x, group, "max_pitch_deg", "peak pitch |θ| [deg]",
                          "Peak pitch angle")


def _plane(rows, x, y):
    xs, xcat = _axis_positions([r[x] for r in rows])
    ys, ycat = _axis_positions([r[y] for r in rows])
    return np.asarray(xs), np.asarray(ys), xcat, ycat


def _ticks(ax, xcat, ycat) -> None:
    if xcat is not None:
        ax.set_xticks(range(len(xcat)), xcat)
    if ycat is not None:
        ax.set_yticks(range(len(ycat)), ycat)


def planing_boundary_figure(table, x: str = "depth", y: str = "speed") -> Figure:
    """The (``x``, ``y``) plane coloured by the smallest transom gap to the cavity wall [mm]
    over the optimal dive (negative: the tail planed), with the zero-gap line (the planing
    boundary) where the gap changes sign; failed cases are red crosses."""
    rows = _sweep_rows(table, x, y, "transom_clearance_m")
    xs, ys, xcat, ycat = _plane(rows, x, y)
    gap = np.array([r["transom_clearance_m"] if r["status"] in _SOLVED
                    and r["transom_clearance_m"] is not None else np.nan for r in rows],
                   dtype=float)
    fig, ax = _figure()
    ok = np.isfinite(gap)
    if ok.any():
        mm = 1000.0 * gap[ok]
        sc = ax.scatter(xs[ok], ys[ok], c=mm, cmap="coolwarm_r", s=90, edgecolors="k",
                        vmin=min(mm.min(), -abs(mm).max()), vmax=abs(mm).max())
        fig.colorbar(sc, ax=ax, label="smallest transom gap to the wall [mm] (< 0: planing)")
        planed = ok & (gap < 0.0)
        if planed.any():
            ax.scatter(xs[planed], ys[planed], marker="^", s=30, color="k",
                       label="tail planed")
        if mm.min() < 0.0 < mm.max() and ok.sum() >= 3:
            try:
                ax.tricontour(xs[ok], ys[ok], mm, levels=[0.0], colors="k", linewidths=1.5)
            except (ValueError, RuntimeError):  # degenerate (collinear) points: no line
                pass
    if (~ok).any():
        ax.scatter(xs[~ok], ys[~ok], marker="X", s=90, color="tab:red", label="no solution")
    _ticks(ax, xcat, ycat)
    ax.set_xlabel(_sweep_label(x))
    ax.set_ylabel(_sweep_label(y))
    ax.set_title("Planing boundary (transom gap = 0)")
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best", fontsize=8)
    return fig


def sweep_status_figure(table, x: str = "depth", y: str = "speed") -> Figure:
    """Status of every case in the (``x``, ``y``) plane: optimal, acceptable, unverified or
    failed (the infeasible region, where no solution was found)."""
    rows = _sweep_rows(table, x, y)
    xs, ys, xcat, ycat = _plane(rows, x, y)
    fig, ax = _figure()
    for status, (marker, colour) in _STATUS_STYLE.items():
        sel = np.array([r["status"] == status for r in rows])
        if sel.any():
            ax.scatter(xs[sel], ys[sel], marker=marker, s=110, color=colour,
                       edgecolors="k", label=f"{status} ({int(sel.sum())})")
    _ticks(ax, xcat, ycat)
    ax.set_xlabel(_sweep_label(x))
    ax.set_ylabel(_sweep_label(y))
    ax.set_title("Case status (failed: no solution found)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return fig


def sweep_figures(table, x: str = "depth", y: str | None = "speed") -> dict[str, Figure]:
    """The sweep maps by file name: time and pitch curves, and with a second axis ``y`` the
    planing boundary and the status map."""
    figs = {"sweep_time.png": sweep_time_figure(table, x, y),
            "sweep_pitch.png": sweep_pitch_figure(table, x, y)}
    if y is not None:
        figs["sweep_planing.png"] = planing_boundary_figure(table, x, y)
        figs["sweep_status.png"] = sweep_status_figure(table, x, y)
    return figs

# Guidance (supercav.manoeuvres.guidance): closed loop vs open loop vs nominal plan
# --------------------------------------------------------------------------------------------
def guidance_figure(result) -> Figure:
    """Depth, pitch and deflections of a GuidanceResult: the closed loop, the nominal plan
    replayed open loop in the same plant, and the nominal plan."""
    fig = Figure(figsize=(8.0, 8.0), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 1, sharex=True)
    sol = result.nominal.solution
    tn = np.linspace(sol.t0, sol.tf, 301)
    xn = np.asarray(sol.state(tn))
    ol = result.open_loop
    rows = [("depth y [m]", 1, 1.0), ("pitch theta [deg]", 4, 180.0 / np.pi)]
    for ax, (label, k, f) in zip(axes[:2], rows, strict=True):
        ax.plot(tn, xn[:, k] * f, "k--", lw=1.0, label="nominal plan")
        if ol is not None:
            ax.plot(ol.t, ol.x[:, k] * f, color="tab:red", label="open loop (plant)")
        ax.plot(result.t, result.x[:, k] * f, color="tab:blue", label="closed loop (plant)")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)
    ax = axes[2]
    d = 180.0 / np.pi
    ax.plot(tn, xn[:, 6] * d, "k--", lw=1.0, label="nominal delta_N")
    ax.plot(tn, xn[:, 7] * d, "k:", lw=1.0, label="nominal delta_F")
    ax.plot(result.t, result.u[:, 0] * d, color="tab:blue", label="closed loop delta_N")
    ax.plot(result.t, result.u[:, 1] * d, color="tab:green", label="closed loop delta_F")
    bN = result.dive.bounds.delta_N_max * d
    ax.axhline(bN, color="0.5", lw=0.8)
    ax.axhline(-bN, color="0.5", lw=0.8)
    ax.set_ylabel("deflection [deg]")
    ax.set_xlabel("t [s]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.suptitle(f"guidance: {result.status} ({result.dive.depth:g} m dive)")
    return fig


def guidance_solve_time_figure(result) -> Figure:
    """Histogram of the per-step solve times [ms] of a GuidanceResult."""
    fig, ax = _figure()
    st = result.solve_times * 1e3
    if st.size:
        ax.hist(st, bins=min(30, max(5, st.size // 3)), color="tab:blue")
    for q, style in ((50, "--"), (95, ":")):
        if st.size:
            ax.axvline(np.percentile(st, q), color="k", ls=style, lw=1.0, label=f"p{q}")
    _finish(ax, "solve time per step [ms]", "steps", "receding-horizon re-solves")
    return fig


def guidance_comparison_figure(results, labels: Sequence[str]) -> Figure:
    """Depth error and transom immersion against time of several GuidanceResults (e.g. the
    delay-aware and the quasi-steady planner in the loop)."""
    fig = Figure(figsize=(8.0, 6.0), layout="constrained")
    FigureCanvasAgg(fig)
    a1, a2 = fig.subplots(2, 1, sharex=True)
    for r, lab in zip(results, labels, strict=True):
        a1.plot(r.t, r.x[:, 1] - r.target["y"], label=lab)
        a2.plot(r.t, r.h0 * 1e3, label=lab)
    a1.set_ylabel("y - y_target [m]")
    a2.set_ylabel("transom immersion h0 [mm]")
    a2.set_xlabel("t [s]")
    for a in (a1, a2):
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8)
    return fig


def manoeuvre_figure(results, points: int = 401) -> Figure:
    """Depth below the start against x (top) and pitch against time (bottom) of manoeuvre
    results (``supercav.manoeuvres.library.ManoeuvreResult``), each labelled with its spec name;
    a phase's floor / ceiling drawn as a grey line."""
    fig = Figure(figsize=(8.0, 6.0))
    FigureCanvasAgg(fig)
    ax, bx = fig.add_subplot(2, 1, 1), fig.add_subplot(2, 1, 2)
    for res in results:
        sol = res.solution
        t = np.linspace(float(sol.t0), float(sol.tf), points)
        x = np.asarray(sol.state(t))
        depth = res.config.y0 - x[:, 1]
        (line,) = ax.plot(x[:, 0], depth, label=res.spec.name)
        bx.plot(t, np.degrees(x[:, 4]), color=line.get_color(), label=res.spec.name)
        for ph in res.spec.phases:
            for pts in (ph.path.floor, ph.path.ceiling):
                if pts:
                    p = np.asarray(pts)
                    ax.plot(p[:, 0], p[:, 1], color="0.5", lw=2.0)
    ax.invert_yaxis()
    ax.set_xlabel("x [m]")
    ax.set_ylabel("depth below the start [m]")
    ax.legend(fontsize=8)
    bx.set_xlabel("t [s]")
    bx.set_ylabel("pitch theta [deg]")
    fig.tight_layout()
    return fig


def thrust_figure(results, points: int = 401) -> Figure:
    """Thrust [N] (top) and speed [m/s] (bottom) against time of manoeuvre results
    (``ManoeuvreResult.thrust``: the planned thrust control, or the constant trim thrust)."""
    fig = Figure(figsize=(8.0, 5.0))
    FigureCanvasAgg(fig)
    ax, bx = fig.add_subplot(2, 1, 1), fig.add_subplot(2, 1, 2)
    for res in _as_list(results):
        sol = res.solution
        t = np.linspace(float(sol.t0), float(sol.tf), points)
        x = np.asarray(sol.state(t))
        (line,) = ax.plot(t, res.thrust(t), label=res.spec.name)
        bx.plot(t, x[:, 2], color=line.get_color(), label=res.spec.name)
        th = res.spec.thrust
        if th is not None:
            for v in (th.min_N, th.max_N):
                ax.axhline(v, color="0.5", lw=1.0, ls="--")
    ax.set_ylabel("thrust T [N]")
    bx.set_ylabel("speed V [m/s]")
    bx.set_xlabel("t [s]")
    for a in (ax, bx):
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout()
    return fig
