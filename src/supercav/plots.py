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
    "manoeuvre_figure",
    "DEPTH_LABEL",
    "depth_of",
]

_POINTS = 401  # -, plotting points per curve (our choice: smooth at figure resolution)
_SIZE = (6.4, 4.0)  # in, figure size
#: the one depth convention of every figure: depth below the surface = -y (y is the height,
#: up), positive down, drawn with the axis pointing down
DEPTH_LABEL = "depth [m] (positive down)"


def depth_of(y):
    """Depth below the surface [m] (positive down) of heights ``y`` [m] (up)."""
    return -np.asarray(y, dtype=float)


def _spec_of(result):
    """The manoeuvre spec a result is drawn as, or None for the dive (its preset spec, issue 19:
    drawn as before, by its depth change)."""
    spec = getattr(result, "spec", None)
    return None if spec is None or getattr(spec, "preset", "") == "dive" else spec


def _as_list(results) -> list:
    items = list(results) if isinstance(results, Sequence) else [results]
    if not items:
        raise ValueError("results must be one DiveResult or a non-empty sequence of them")
    return items


def _labels(items, labels) -> list[str]:
    if labels is None:
        return [r.spec.name if _spec_of(r) is not None
                else f"Δh = {r.config.depth:g} m" for r in items]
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
    """Mass-centre depth below the surface (``-y``, positive down, axis pointing down) [m]
    against the horizontal distance x [m] (paper Fig. 6 with the depth convention of every
    figure here, :data:`DEPTH_LABEL`)."""
    items = _as_list(results)
    fig, ax = _figure()
    for r, label in zip(items, _labels(items, labels), strict=True):
        x = np.asarray(r.solution.state(_grid(r)))
        ax.plot(x[:, 0], depth_of(x[:, 1]), label=label)
    ax.invert_yaxis()
    title = ("Optimal diving trajectories" if all(_spec_of(r) is None
                                                  for r in items) else "Trajectories")
    _finish(ax, "horizontal distance x [m]", DEPTH_LABEL, title + _run_kind(items))
    return fig


def _run_kind(items) -> str:
    """' (paper mode, rate formulation)'-style title suffix when every result shares them."""
    cfgs = [getattr(r, "config", None) for r in items]
    if any(c is None or _spec_of(r) is not None for c, r in zip(cfgs, items, strict=True)):
        return ""
    meshes = {getattr(c, "mesh", None) for c in cfgs}
    forms = {c.formulation for c in cfgs}
    cavities = {c.cavity for c in cfgs}
    parts = []
    if len(meshes) == 1 and None not in meshes:
        m = meshes.pop()
        parts.append("paper mode" if m == "paper" else f"{m} mesh")
    if len(forms) == 1:
        parts.append(f"{forms.pop()} formulation")
    if len(cavities) == 1 and cavities != {"delayed"}:
        parts.append(f"{cavities.pop()} cavity")
    return f" ({', '.join(parts)})" if parts else ""


def _time_plot(results, labels, column, ylabel: str, title: str,
               bound: str | None = None) -> Figure:
    """One line per result against time; ``bound``: the DiveBounds field (rad) drawn as
    dashed ±lines with the side beyond it shaded (after the data lines: get_lines()[k] is the
    k-th result)."""
    items = _as_list(results)
    fig, ax = _figure()
    for r, label in zip(items, _labels(items, labels), strict=True):
        t = _grid(r)
        ax.plot(t, np.degrees(column(r, t)), label=label)
    if bound is not None:
        values = sorted({float(getattr(r.config.bounds, bound)) for r in items})
        lo_lim, hi_lim = ax.get_ylim()
        lim = max(abs(lo_lim), abs(hi_lim), *(1.15 * math.degrees(v) for v in values))
        for k, v in enumerate(values):
            b = math.degrees(v)
            for sign in (1.0, -1.0):
                ax.axhline(sign * b, color="0.35", lw=0.8, ls="--",
                           label=f"bound ±{b:.3g}°" if sign > 0 else None)
                ax.axhspan(*sorted((sign * b, sign * lim)), **_SHADE,
                           label="outside the bound" if (sign > 0 and k == 0) else None)
        ax.set_ylim(min(lo_lim, -1.05 * max(math.degrees(v) for v in values)),
                    max(hi_lim, 1.05 * max(math.degrees(v) for v in values)))
    _finish(ax, "time t [s]", ylabel, title + _run_kind(items))
    return fig


def pitch_figure(results, labels: Sequence[str] | None = None) -> Figure:
    """Pitch angle theta [deg] against time [s] (paper Fig. 7)."""
    return _time_plot(results, labels, lambda r, t: np.asarray(r.solution.state(t))[:, 4],
                      "pitch angle θ [deg]", "Pitch angle")


def cavitator_figure(results, labels: Sequence[str] | None = None) -> Figure:
    """Cavitator deflection delta_N [deg] against time [s] (paper Fig. 8), its bound dashed
    and the side beyond it shaded (the paper-mode polynomial overshoots it between nodes)."""
    return _time_plot(results, labels, lambda r, t: np.asarray(r.controls(t))[:, 0],
                      "cavitator angle δ_N [deg]", "Cavitator control", bound="delta_N_max")


def fin_figure(results, labels: Sequence[str] | None = None) -> Figure:
    """Fin deflection delta_F [deg] against time [s] (paper Fig. 9), its bound drawn."""
    return _time_plot(results, labels, lambda r, t: np.asarray(r.controls(t))[:, 1],
                      "fin angle δ_F [deg]", "Fin control", bound="delta_F_max")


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
    # depth below the cavitator (positive down, the axis pointing down: the one convention)
    ax.plot(snap["centre_x"] - x0, y0 - snap["centre_y"], ":", color="0.5",
            label="past cavitator track")
    ax.plot(snap["upper_x"][:last] - x0, y0 - snap["upper_y"][:last], color="tab:blue",
            label="cavity boundary (eq. 4)")
    ax.plot(snap["lower_x"][:last] - x0, y0 - snap["lower_y"][:last], color="tab:blue")
    ax.fill(snap["body_x"] - x0, y0 - snap["body_y"], color="tab:orange", alpha=0.6,
            label="vehicle")
    ax.invert_yaxis()
    ax.set_aspect(float(exaggeration))
    k = f"{exaggeration:g}"
    contact = (f"transom immersion h0 = {1000.0 * h0:.1f} mm" if h0 > 0.0
               else f"transom gap to the wall {-1000.0 * h0:.1f} mm")
    _finish(ax, "x − x_N(t) [m]", f"depth below the cavitator [m]\n(positive down; "
            f"vertical ×{k})",
            f"Cavity at t = {snap['t']:.3f} s, {_short_name(result)}, {contact}")
    return fig


def replay_figure(verifications, labels: Sequence[str]) -> Figure:
    """Depth error [m] of forward-simulation replays against time [s]: simulated minus
    collocated depth (positive: the replay is deeper; the height error y_sim - y_colloc with
    its sign turned, the one depth convention), one line per ``Verification``
    (``supercav.manoeuvres.verify``)."""
    items = _as_list(verifications)
    if len(labels) != len(items):
        raise ValueError(f"labels must have {len(items)} entries, got {len(labels)}")
    fig, ax = _figure()
    for v, lab in zip(items, labels, strict=True):
        err = np.asarray(v.replay_error, dtype=float)
        ax.plot(np.asarray(v.replay_t, dtype=float), -err[:, 1], label=lab)
    ax.axhline(0.0, color="0.6", lw=0.8)
    _finish(ax, "time t [s]", "depth error, replay − plan [m] (positive: deeper)",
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
        if bad:  # a group with no solved case is named by its crosses
            ax.plot([r[x] for r in bad], [0.02] * len(bad), "x", color=colour, ms=9, mew=2,
                    transform=ax.get_xaxis_transform(), label=None if good else label)
            failed_drawn = True
    if failed_drawn:
        ax.plot([], [], "x", color="0.3", ms=9, mew=2,
                label="no solution or refused (× at the axis)")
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
        fig.colorbar(sc, ax=ax, label="smallest transom gap [mm] (< 0: planed)")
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
        ax.scatter(xs[~ok], ys[~ok], marker="X", s=90, color="tab:red",
                   label="no solution or refused")
    _ticks(ax, xcat, ycat)
    ax.set_xlabel(_sweep_label(x))
    ax.set_ylabel(_sweep_label(y))
    ax.set_title("Planing boundary (transom gap = 0)")
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best", fontsize=8)
    return fig


def sweep_status_figure(table, x: str = "depth", y: str = "speed") -> Figure:
    """Status of every case in the (``x``, ``y``) plane: optimal, acceptable, unverified,
    failed (no solution found) or refused before solving (a failed row whose message says so:
    an input check such as the trim's authority, docs/config.md)."""
    rows = _sweep_rows(table, x, y)
    xs, ys, xcat, ycat = _plane(rows, x, y)
    fig, ax = _figure()
    refused = np.array([r["status"] == "failed" and str(r.get("message") or "").startswith(
        "refused before solving") for r in rows])
    for status, (marker, colour) in _STATUS_STYLE.items():
        sel = np.array([r["status"] == status for r in rows]) & ~refused
        if sel.any():
            ax.scatter(xs[sel], ys[sel], marker=marker, s=110, color=colour,
                       edgecolors="k", label=f"{status} ({int(sel.sum())})")
    if refused.any():
        ax.scatter(xs[refused], ys[refused], marker="s", s=110, color="0.75", edgecolors="k",
                   hatch="xx", label=f"refused before solving ({int(refused.sum())})")
    _ticks(ax, xcat, ycat)
    ax.set_xlabel(_sweep_label(x))
    ax.set_ylabel(_sweep_label(y))
    ax.set_title("Case status\n(failed: no solution found; refused: an input check before "
                 "any solve, e.g. the trim's authority)", fontsize=9)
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
    """Depth, pitch, deflections and their rates of a GuidanceResult: the closed loop, the
    nominal plan replayed open loop in the same plant, and the nominal plan; the deflection
    and rate bounds dashed (the flown rates as finite differences of the flown deflections at
    the loop's output times) and the configured force pulses shaded."""
    fig = Figure(figsize=(8.0, 10.0), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(4, 1, sharex=True)
    sol = result.nominal.solution
    tn = np.linspace(sol.t0, sol.tf, 301)
    xn = np.asarray(sol.state(tn))
    ol = result.open_loop
    rows = [(DEPTH_LABEL, 1, -1.0), ("pitch θ [deg]", 4, 180.0 / np.pi)]
    for ax, (label, k, f) in zip(axes[:2], rows, strict=True):
        ax.plot(tn, xn[:, k] * f, "k--", lw=1.0, label="nominal plan")
        if ol is not None:
            ax.plot(ol.t, ol.x[:, k] * f, color="tab:red", label="open loop (plant)")
        ax.plot(result.t, result.x[:, k] * f, color="tab:blue", label="closed loop (plant)")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].invert_yaxis()
    axes[0].legend(fontsize=8)
    ax = axes[2]
    d = 180.0 / np.pi
    ax.plot(tn, xn[:, 6] * d, "k--", lw=1.0, label="nominal δ_N")
    ax.plot(tn, xn[:, 7] * d, "k:", lw=1.0, label="nominal δ_F")
    ax.plot(result.t, result.u[:, 0] * d, color="tab:blue", label="closed loop δ_N")
    ax.plot(result.t, result.u[:, 1] * d, color="tab:green", label="closed loop δ_F")
    b = result.dive.bounds
    _pair_bounds(ax, b.delta_N_max * d, b.delta_F_max * d, "°")
    ax.set_ylabel("deflection [deg]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    ax = axes[3]
    if result.nominal.config.formulation == "rate":
        un = np.asarray(sol.control(tn))
        ax.plot(tn, un[:, 0] * d, "k--", lw=1.0, label="nominal dδ_N/dt")
        ax.plot(tn, un[:, 1] * d, "k:", lw=1.0, label="nominal dδ_F/dt")
    t = np.asarray(result.t, dtype=float)
    keep = np.concatenate([[True], np.diff(t) > 1e-12]) if t.size else np.zeros(0, bool)
    if keep.sum() >= 2:
        tk, uk = t[keep], np.asarray(result.u, dtype=float)[keep]
        for k, (name, colour) in enumerate((("δ_N", "tab:blue"), ("δ_F", "tab:green"))):
            ax.plot(tk, np.gradient(uk[:, k], tk) * d, color=colour, lw=1.0,
                    label=f"closed loop d{name}/dt (flown)")
    _pair_bounds(ax, b.rate_N_max * d, b.rate_F_max * d, "°/s")
    ax.set_ylabel("deflection rate [deg/s]")
    ax.set_xlabel("time t [s]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    for k, p in enumerate(getattr(getattr(result, "config", None), "disturbances", ()) or ()):
        for j, ax_ in enumerate(axes):  # the force pulses, where they act
            ax_.axvspan(p.start_s, p.start_s + p.duration_s, color="tab:purple", alpha=0.12,
                        lw=0, label=(f"force pulse {p.force_y_N:g} N up" if j == 0 and k == 0
                                     else None))
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Closed-loop guidance: {result.status} ({result.dive.depth:g} m dive)")
    return fig


def _pair_bounds(ax, bN: float, bF: float, unit: str) -> None:
    """Dashed ± bound lines of δ_N and δ_F (one pair, named for both, when they are equal)."""
    if abs(bN - bF) <= 1e-12 * max(abs(bN), 1.0):
        pairs = [(bN, "--", "0.5", f"bound ±{bN:.3g}{unit} (δ_N and δ_F)")]
    else:
        pairs = [(bN, "--", "0.5", f"|δ_N| bound ±{bN:.3g}{unit}"),
                 (bF, ":", "0.7", f"|δ_F| bound ±{bF:.3g}{unit}")]
    for v, ls, colour, label in pairs:
        ax.axhline(v, color=colour, lw=0.8, ls=ls, label=label)
        ax.axhline(-v, color=colour, lw=0.8, ls=ls)


def guidance_solve_time_figure(result) -> Figure:
    """Histogram of the per-step solve times [ms] of a GuidanceResult."""
    fig, ax = _figure()
    st = result.solve_times * 1e3
    if st.size:
        ax.hist(st, bins=min(30, max(5, st.size // 3)), color="tab:blue")
    for q, style in ((50, "--"), (95, ":")):
        if st.size:
            ax.axvline(np.percentile(st, q), color="k", ls=style, lw=1.0, label=f"p{q}")
    _finish(ax, "solve time per step [ms]", "steps [-]", "Receding-horizon re-solves")
    return fig


def guidance_comparison_figure(results, labels: Sequence[str]) -> Figure:
    """Depth error and transom immersion against time of several GuidanceResults (e.g. the
    delay-aware and the quasi-steady planner in the loop)."""
    fig = Figure(figsize=(8.0, 6.0), layout="constrained")
    FigureCanvasAgg(fig)
    a1, a2 = fig.subplots(2, 1, sharex=True)
    for r, lab in zip(results, labels, strict=True):
        a1.plot(r.t, depth_of(r.x[:, 1]) - depth_of(r.target["y"]), label=lab)
        a2.plot(r.t, r.h0 * 1e3, label=lab)
    a1.set_ylabel("depth − target [m]\n(positive: deeper)")
    a2.set_ylabel("transom immersion h0 [mm]")
    a2.set_xlabel("time t [s]")
    for a in (a1, a2):
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8)
    depths = sorted({float(r.dive.depth) for r in results})
    fig.suptitle("Closed loop: depth against the target and transom immersion"
                 + (f" ({depths[0]:g} m dive)" if len(depths) == 1 else ""))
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
        (line,) = ax.plot(x[:, 0], depth_of(x[:, 1]), label=res.spec.name)
        bx.plot(t, np.degrees(x[:, 4]), color=line.get_color(), label=res.spec.name)
        d0 = float(depth_of(res.config.y0))
        for ph in res.spec.phases:
            for pts, kind in ((ph.path.floor, "floor"), (ph.path.ceiling, "ceiling")):
                if pts:
                    p = np.asarray(pts)
                    ax.plot(p[:, 0], d0 + p[:, 1], color="0.4", lw=2.0,
                            ls="-" if kind == "floor" else "--",
                            label=f"{res.spec.name} {kind}")
    ax.invert_yaxis()
    ax.set_xlabel("horizontal distance x [m]")
    ax.set_ylabel(DEPTH_LABEL)
    ax.legend(fontsize=8)
    bx.set_xlabel("time t [s]")
    bx.set_ylabel("pitch θ [deg]")
    bx.legend(fontsize=8)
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
    bx.set_xlabel("time t [s]")
    for a in (ax, bx):
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout()
    return fig


# --------------------------------------------------------------------------------------------
# Saving: PNG bytes, and files with the usual mode (0666 masked by the umask, like every other
# output), written atomically (a temporary file in the same directory, then os.replace).
# --------------------------------------------------------------------------------------------
__all__ += ["figure_png", "save_figure", "result_figures", "states_figure", "controls_figure",
            "path_figure", "simulation_figure", "FIGURE_DPI"]

FIGURE_DPI = 120  # dots per inch of every written PNG (our choice)


def figure_png(fig: Figure, dpi: int = FIGURE_DPI) -> bytes:
    """The figure rendered as PNG bytes."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def save_figure(fig: Figure, path, dpi: int = FIGURE_DPI):
    """Write ``fig`` as a PNG to ``path`` atomically with the usual mode (0666 masked by the
    umask: 0644 under the default umask; ``tempfile.mkstemp`` alone gives 0600). Returns the
    destination as a Path (``supercav.io.write_bytes_atomic``)."""
    from .io import write_bytes_atomic

    return write_bytes_atomic(path, figure_png(fig, dpi))


# --------------------------------------------------------------------------------------------
# Figures from the result (a DiveResult or a ManoeuvreResult), not from the dive: titles from
# the spec, every quantity with its bounds shaded and its violations marked, evaluated on a
# fine grid between the nodes (the same grid as ManoeuvreResult.constraint_violations).
# --------------------------------------------------------------------------------------------
_FINE = 40  # points per segment of the fine grid (as constraint_violations / bound_violation)
_VIOLATION_MARK = 1e-6  # relative excess over a bound above which a point is marked
_TOLERANCE = 0.01  # relative excess of an "optimal" result (1 % of the bound)
_BAD = "tab:red"
_SHADE = dict(color="0.55", alpha=0.22, lw=0)


def _short_name(result, spec=None) -> str:
    spec = spec if spec is not None else _spec_of(result)
    if spec is not None:
        return f"'{spec.name}'"
    return f"Δh = {result.config.depth:g} m"


def _title(result, spec=None) -> str:
    """The figure title: the spec's name, its phases and objective, or the dive's depth change."""
    spec = spec if spec is not None else _spec_of(result)
    cfg = result.config
    start = f"from {float(depth_of(cfg.y0)):g} m depth at {cfg.speed:g} m/s"
    if spec is None:
        return f"{cfg.depth:g} m dive {start}"
    n = len(spec.phases)
    return (f"'{spec.name}' ({n} phase{'s' if n > 1 else ''}, {spec.objective}) {start}")


def _phase_list(result, spec=None) -> list[dict]:
    """Per phase: its solution, bounds, path limits and end conditions (the dive: one phase)."""
    spec = spec if spec is not None else _spec_of(result)
    sols = getattr(result, "phase_solutions", None)
    if spec is not None and sols is not None and len(sols) == len(spec.phases):
        return [{"k": k, "sol": s, "bounds": ph.bounds, "path": ph.path, "phase": ph}
                for k, (s, ph) in enumerate(zip(sols, spec.phases, strict=True))]
    return [{"k": 0, "sol": result.solution, "bounds": result.config.bounds, "path": None,
             "phase": None}]


def _rate_formulation(result) -> bool:
    return _spec_of(result) is not None or result.config.formulation == "rate"


def _thrust_control(result):
    spec = _spec_of(result)
    return None if spec is None else spec.thrust


def fine_series(result, spec=None, points: int = _FINE) -> list[dict]:
    """The result on the fine grid, per phase: ``t`` (``points`` per segment, both ends, and at
    least 401 along the phase), the
    states ``x``, the deflections ``delta`` (rad), their rates ``rate`` (rad/s, rate
    formulation; None in the box formulation) and the thrust ``thrust`` / ``thrust_rate``
    (thrust as a control) on the one-sided grid ``tc`` (each segment's control interpolant up
    to its ends, as the constraint check evaluates them)."""
    from .manoeuvres.dive import segment_grid

    out = []
    rate = _rate_formulation(result)
    th = _thrust_control(result)
    for ph in _phase_list(result, spec):
        sol = ph["sol"]
        n_seg = max(len(sol.breaks) - 1, 1)
        per = max(points, -(-_POINTS // n_seg))  # at least _POINTS along the phase, to draw
        t = segment_grid(sol.breaks, per)
        tc = segment_grid(sol.breaks, per, one_sided=True)
        x = np.asarray(sol.state(t), dtype=float)
        u = np.asarray(sol.control(tc), dtype=float)
        d = dict(ph, t=t, tc=tc, x=x)
        if rate:
            d["delta"] = x[:, 6:8]
            d["delta_t"] = t
            d["rate"] = u[:, :2]
        else:
            d["delta"] = u[:, :2]
            d["delta_t"] = tc
            d["rate"] = None
        if th is not None:
            from .manoeuvres.spec import THRUST

            d["thrust"] = x[:, THRUST]
            d["thrust_rate"] = u[:, 2]
        out.append(d)
    return out


def _excess(v, lo, hi, scale: float = 1e-300) -> np.ndarray:
    """Relative excess of v over [lo, hi] (0 inside), relative to the bound it crosses (at
    least ``scale``: a bound of 0, e.g. h0_max = 0, is measured against the library's
    CONTACT_SCALE as in ManoeuvreResult.constraint_violations)."""
    v = np.asarray(v, dtype=float)
    e = np.zeros_like(v)
    if hi is not None and math.isfinite(hi):
        e = np.maximum(e, (v - hi) / max(abs(hi), scale))
    if lo is not None and math.isfinite(lo):
        e = np.maximum(e, (lo - v) / max(abs(lo), scale))
    return e


def _bounded(ax, series, key, f: float, lo_hi, label: str, colour: str = "tab:blue",
             tkey: str = "t", col: int | None = None, ls: str = "-",
             scale: float = 1e-300) -> tuple[float, list]:
    """Plot series[key] (times series[tkey]) scaled by f in every phase, shade the region
    beyond the bounds lo_hi(phase) of each phase, mark the points beyond them; returns the
    largest relative excess."""
    worst = 0.0
    first = True
    spans = []
    for s in series:
        v = s[key] if col is None else s[key][:, col]
        t = s[tkey]
        ax.plot(t, f * v, ls, color=colour, lw=1.4, label=label if first else None)
        lo, hi = lo_hi(s)
        spans.append((float(t[0]), float(t[-1]), lo, hi))
        e = _excess(v, lo, hi, scale)
        bad = e > _VIOLATION_MARK
        if bad.any():
            ax.plot(t[bad], f * v[bad], "x", color=_BAD, ms=5, mew=1.3, zorder=5)
        worst = max(worst, float(e.max(initial=0.0)))
        first = False
    return worst, spans


def _shade_bounds(ax, spans, f: float, worst: float, name: str, unit: str) -> None:
    """Shade outside each phase's bounds (after the data is drawn, so the limits are known)
    and say the largest excess in the axes."""
    lo_lim, hi_lim = ax.get_ylim()
    vals = [f * b for _, _, lo, hi in spans for b in (lo, hi) if b is not None]
    if vals:
        span = max(hi_lim, max(vals)) - min(lo_lim, min(vals))
        lo_lim = min(lo_lim, min(vals) - 0.12 * span)
        hi_lim = max(hi_lim, max(vals) + 0.12 * span)
    labelled = False
    for t0, t1, lo, hi in spans:
        for b, edge in ((hi, hi_lim), (lo, lo_lim)):
            if b is None or not math.isfinite(b):
                continue
            ax.fill_between([t0, t1], [f * b, f * b], [edge, edge],
                            label=None if labelled else "outside the bounds", **_SHADE)
            ax.plot([t0, t1], [f * b, f * b], color="0.35", lw=0.8, ls="--")
            labelled = True
    ax.set_ylim(lo_lim, hi_lim)
    if worst > _VIOLATION_MARK:
        colour = _BAD if worst > _TOLERANCE else "tab:orange"
        ax.plot([], [], "x", color=_BAD, label="points beyond a bound")
        ax.text(0.99, 0.04, f"{name}: largest excess {100 * worst:.3g} % of the bound"
                f"{' (> 1 %)' if worst > _TOLERANCE else ''}", transform=ax.transAxes,
                ha="right", va="bottom", fontsize=7, color=colour)


def _phase_lines(axes, series) -> None:
    if len(series) < 2:
        return
    for s in series[1:]:
        for ax in axes:
            ax.axvline(float(s["t"][0]), color="0.3", lw=0.8, ls=":")
    axes[0].text(float(series[1]["t"][0]), 1.0, " phase 2", transform=axes[0].get_xaxis_transform(),
                 fontsize=7, va="bottom")


def _panel(ax, series, key, f, lo_hi, ylabel, name, unit, col=None, tkey="t",
           extra=None) -> float:
    worst, spans = _bounded(ax, series, key, f, lo_hi, name, tkey=tkey, col=col)
    if extra is not None:
        k2, c2, n2, colour = extra
        w2, _ = _bounded(ax, series, k2, f, lo_hi, n2, colour=colour, tkey=tkey, col=c2,
                         ls="--")
        worst = max(worst, w2)
    _shade_bounds(ax, spans, f, worst, name, unit)
    ax.set_ylabel(ylabel, fontsize=8)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=6.5, loc="best", ncol=3)
    return worst


def _sym(name):
    return lambda s: (-getattr(s["bounds"], name), getattr(s["bounds"], name))


def _contact_limited(series) -> bool:
    return any(s["path"] is not None and (s["path"].h0_max is not None
                                          or s["path"].h0_min is not None) for s in series)


def _immersion_panel(ax, result, series) -> float:
    """Transom immersion h0 [mm] (the exact contact model along the plan, as the library's
    constraint check computes it) against its no-contact limit h0_max, and with a planing limit
    h0_min the immersion into the planing wall against it; the excess relative to
    max(limit, CONTACT_SCALE), as in ManoeuvreResult.constraint_violations."""
    from .manoeuvres.terms import CONTACT_SCALE
    from .vehicle import transom_immersion as side_immersion

    side = []
    for s in series:
        ld = result.loads_exact(s["t"], s["x"])
        # before the positive part: < 0 is the gap to the wall, the constraint's margin
        s["h0"] = np.asarray(ld.get("h0_raw", ld["h0"]), dtype=float)
        p = s["path"]
        if p is not None and p.h0_min is not None:
            b = 1.0 if p.planing_wall == "lower" else -1.0
            s["h_side"] = np.asarray(side_immersion(b, ld["e_T"], ld["R_cT"],
                                                    result.config.params), dtype=float)
            side.append(s)
    worst, spans = _bounded(ax, series, "h0", 1e3, lambda s: (
        None, None if s["path"] is None else s["path"].h0_max),
        "h0, transom (< 0: gap to the wall)", scale=CONTACT_SCALE)
    if side:
        wall = side[0]["path"].planing_wall
        w2, sp2 = _bounded(ax, side, "h_side", 1e3, lambda s: (s["path"].h0_min, None),
                           f"immersion into the {wall} wall", colour="tab:green", ls="--",
                           scale=CONTACT_SCALE)
        worst, spans = max(worst, w2), spans + sp2
    _shade_bounds(ax, spans, 1e3, worst, "h0", "mm")
    ax.set_ylabel("transom immersion [mm]", fontsize=8)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=6.5, loc="best", ncol=3)
    return worst


def states_figure(result, spec=None) -> Figure:
    """Depth, speed, path angle and pitch, pitch rate and angle of attack against time on the
    fine grid, each with its bounds shaded and any point beyond them marked (a phase's own
    bounds over its time span; phase boundaries dotted); with a contact limit in the spec
    (``h0_max`` / ``h0_min``) also the transom immersion against it."""
    series = fine_series(result, spec)
    contact = _contact_limited(series) and hasattr(result, "loads_exact")
    fig = Figure(figsize=(7.5, 10.5 if contact else 9.0), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(6 if contact else 5, 1, sharex=True)
    d = 180.0 / math.pi
    ax = axes[0]
    for s in series:
        ax.plot(s["t"], depth_of(s["x"][:, 1]), color="tab:blue", lw=1.4,
                label="depth" if s["k"] == 0 else None)
    ax.invert_yaxis()
    ax.set_ylabel(DEPTH_LABEL, fontsize=8)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=6.5, loc="upper right")
    _panel(axes[1], series, "x", 1.0, lambda s: (s["bounds"].speed_min, s["bounds"].speed_max),
           "speed V [m/s]", "V", "m/s", col=2)
    _panel(axes[2], series, "x", d, _sym("pitch_max"), "angle [deg]", "pitch θ", "deg", col=4,
           extra=("x", 3, "path angle Θ", "tab:green"))
    _panel(axes[3], series, "x", d, _sym("omega_max"), "pitch rate ω [deg/s]", "ω", "deg/s",
           col=5)
    for s in series:
        s["alpha"] = s["x"][:, 4] - s["x"][:, 3]
    _panel(axes[4], series, "alpha", d, _sym("alpha_max"), "angle of attack α [deg]",
           "α = θ − Θ", "deg")
    if contact:
        _immersion_panel(axes[5], result, series)
    axes[-1].set_xlabel("time t [s]")
    _phase_lines(axes, series)
    fig.suptitle(f"States: {_title(result, spec)}", fontsize=10)
    return fig


def controls_figure(result, spec=None) -> Figure:
    """The deflections δ_N, δ_F and (rate formulation) their rates against time on the fine
    grid, bounds shaded, points beyond them marked: the flown rate is each segment's control
    interpolant up to its ends, where the between-node overshoot of paper mode shows."""
    series = fine_series(result, spec)
    rate = series[0]["rate"] is not None
    fig = Figure(figsize=(7.5, 7.5 if rate else 4.5), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(4 if rate else 2, 1, sharex=True)
    d = 180.0 / math.pi
    _panel(axes[0], series, "delta", d, _sym("delta_N_max"), "cavitator δ_N [deg]", "δ_N",
           "deg", col=0, tkey="delta_t")
    _panel(axes[1], series, "delta", d, _sym("delta_F_max"), "fin δ_F [deg]", "δ_F", "deg",
           col=1, tkey="delta_t")
    if rate:
        _panel(axes[2], series, "rate", d, _sym("rate_N_max"), "dδ_N/dt [deg/s]", "δ_N rate",
               "deg/s", col=0, tkey="tc")
        _panel(axes[3], series, "rate", d, _sym("rate_F_max"), "dδ_F/dt [deg/s]", "δ_F rate",
               "deg/s", col=1, tkey="tc")
    axes[-1].set_xlabel("time t [s]")
    _phase_lines(list(axes), series)
    fig.suptitle(f"Controls: {_title(result, spec)}", fontsize=10)
    return fig


def thrust_control_figure(result, spec=None) -> Figure:
    """Thrust T [N] and its rate [N/s] (a control) with their bounds shaded, and the speed."""
    th = _thrust_control(result)
    if th is None:
        raise ValueError("thrust_control_figure needs a result with [controls] thrust")
    series = fine_series(result, spec)
    fig = Figure(figsize=(7.5, 6.0), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 1, sharex=True)
    _panel(axes[0], series, "thrust", 1.0, lambda s: (th.min_N, th.max_N), "thrust T [N]",
           "T", "N")
    _panel(axes[1], series, "thrust_rate", 1.0, lambda s: (-th.rate_max_N_s, th.rate_max_N_s),
           "dT/dt [N/s]", "thrust rate", "N/s", tkey="tc")
    _panel(axes[2], series, "x", 1.0, lambda s: (s["bounds"].speed_min, s["bounds"].speed_max),
           "speed V [m/s]", "V", "m/s", col=2)
    axes[-1].set_xlabel("time t [s]")
    _phase_lines(list(axes), series)
    fig.suptitle(f"Thrust: {_title(result, spec)}", fontsize=10)
    return fig


__all__ += ["thrust_control_figure", "fine_series"]


def _end_text(ph, d0: float) -> str:
    """The phase's end conditions on x and depth, in words (absolute depth)."""
    parts = []
    for idx, name, unit, off in ((0, "x", "m", 0.0), (1, "depth", "m", d0)):
        c = ph.end_of(idx)
        if c is None:
            continue
        if c.lo == c.hi:
            parts.append(f"{name} {c.lo + off:g} {unit}")
        else:
            parts.append(f"{name} in [{c.lo + off:g}, {c.hi + off:g}] {unit}")
    return ", ".join(parts) if parts else "free"


def path_figure(result, spec=None) -> Figure:
    """Depth (positive down) against x on the fine grid: the path, a phase's floor / ceiling
    with the forbidden side shaded (over the phase's x span; constant beyond their points, as
    in the NLP), the phase boundaries (waypoints) and every end condition on x / depth, points
    below a floor or above a ceiling marked."""
    spec = spec if spec is not None else _spec_of(result)
    series = fine_series(result, spec)
    fig = Figure(figsize=(7.5, 4.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    d0 = float(depth_of(result.config.y0))
    xs = np.concatenate([s["x"][:, 0] for s in series])
    ds = np.concatenate([depth_of(s["x"][:, 1]) for s in series])
    ax.plot(xs, ds, color="tab:blue", lw=1.6, label="path (mass centre)")
    ax.plot(xs[0], ds[0], "o", color="tab:blue", ms=5, label="start")
    worst = 0.0
    walls = []
    for s in series:
        path = s["path"]
        if path is None:
            continue
        xa, xb = float(s["x"][0, 0]), float(s["x"][-1, 0])
        for pts, kind in ((path.floor, "floor"), (path.ceiling, "ceiling")):
            if not pts:
                continue
            p = np.asarray(pts, dtype=float)
            gx = np.linspace(min(xa, p[0, 0]), max(xb, p[-1, 0]), 400)
            gy = d0 + np.interp(gx, p[:, 0], p[:, 1])
            walls.append((kind, gx, gy))
            lim = d0 + np.interp(s["x"][:, 0], p[:, 0], p[:, 1])
            dd = depth_of(s["x"][:, 1])
            v = (dd - lim) if kind == "floor" else (lim - dd)
            e = np.maximum(v, 0.0) / np.maximum(np.abs(lim - d0), 1.0)
            bad = e > _VIOLATION_MARK
            if bad.any():
                ax.plot(s["x"][bad, 0], dd[bad], "x", color=_BAD, ms=4,
                        label=f"beyond the {kind}")
            worst = max(worst, float(e.max(initial=0.0)))
    lo, hi = ax.get_ylim()  # before the walls: the path's own range (inverted below)
    for _kind, _gx, gy in walls:
        lo, hi = min(lo, gy.min()), max(hi, gy.max())
    span = max(hi - lo, 1.0)
    lo, hi = lo - 0.15 * span, hi + 0.15 * span
    for kind, gx, gy in walls:
        ax.plot(gx, gy, color="0.25", lw=1.6, label=kind)
        ax.fill_between(gx, gy, hi if kind == "floor" else lo, **_SHADE)
    if spec is not None:
        for s in series:
            ph = s["phase"]
            xe, de = float(s["x"][-1, 0]), float(depth_of(s["x"][-1, 1]))
            last = s["k"] == len(series) - 1
            ax.plot(xe, de, "D" if not last else "s", mfc="white", color="k", ms=6)
            where = "end" if last else f"waypoint {s['k'] + 1}"
            ax.annotate(f"{where}: {_end_text(ph, d0)}",
                        (xe, de), textcoords="offset points", xytext=(-6, 8), ha="right",
                        fontsize=7)
            for idx in (1,):
                c = ph.end_of(idx)
                if c is not None and c.lo != c.hi:
                    ax.plot([xe, xe], [d0 + c.lo, d0 + c.hi], color="k", lw=3, alpha=0.4)
    else:
        ax.plot(xs[-1], ds[-1], "s", mfc="white", color="k", ms=6)
        ax.annotate(f"end: depth {d0 + result.config.depth:g} m, level", (xs[-1], ds[-1]),
                    textcoords="offset points", xytext=(-6, 8), ha="right", fontsize=7)
    ax.set_ylim(hi, lo)  # depth axis pointing down
    if worst > _VIOLATION_MARK:
        ax.text(0.99, 0.03, f"largest floor / ceiling excess {100 * worst:.3g} % of max(|limit|,"
                " 1 m)", transform=ax.transAxes, ha="right", fontsize=7,
                color=_BAD if worst > _TOLERANCE else "tab:orange")
    ax.set_xlabel("horizontal distance x [m]")
    ax.set_ylabel(DEPTH_LABEL)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    ax.set_title(f"Path: {_title(result, spec)}", fontsize=10)
    return fig


def _makers(result) -> dict:
    makers = {"trajectory.png": path_figure, "states.png": states_figure,
              "controls.png": controls_figure}
    if _thrust_control(result) is not None:
        makers["thrust.png"] = thrust_control_figure
    makers["cavity.png"] = lambda r, s: cavity_figure(r)
    return makers


def result_figures(result, spec=None) -> dict:
    """The figures of one result (a DiveResult or a ManoeuvreResult) by file name, each a
    writer ``writer(path)`` (PNG, usual mode; for ``export.write_set``): ``trajectory.png``
    (:func:`path_figure`), ``states.png``, ``controls.png``, ``thrust.png`` (thrust as a
    control only) and ``cavity.png`` (the cavity at the largest transom immersion). Titles
    come from ``spec`` (default ``result.spec``; a DiveResult has none: its depth change)."""
    makers = _makers(result)

    def writer(make):
        return lambda path: save_figure(make(result, spec), path)

    return {name: writer(make) for name, make in makers.items()}


def result_pngs(result, spec=None, dpi: int = FIGURE_DPI) -> dict[str, bytes]:
    """The figures of :func:`result_figures` rendered once as PNG bytes by file name: write
    each into the set (``lambda path, b=b: path.write_bytes(b)``) and embed the same bytes in
    report.html (``supercav.report_html.run_report(record, pngs)``). A figure that cannot be
    drawn (ValueError, e.g. NaN iterates of a failed solve) is left out."""
    makers = _makers(result)
    out = {}
    for name, make in makers.items():
        try:
            out[name] = figure_png(make(result, spec), dpi)
        except (ValueError, FloatingPointError, OverflowError):
            continue
    return out


__all__ += ["result_pngs"]


def simulation_figure(result, bounds=None, title: str | None = None) -> Figure:
    """A forward simulation (``supercav.manoeuvres.flight.SimulationResult``): depth, pitch and
    path angle, pitch rate, the deflections (with ``bounds``, a DiveBounds, shaded when given)
    and the transom immersion h0 [mm] against time."""
    d = 180.0 / math.pi
    t, x, u = np.asarray(result.t), np.asarray(result.x), np.asarray(result.u)
    try:
        h0 = np.asarray(result.h0, dtype=float)
    except KeyError:
        h0 = None
    fig = Figure(figsize=(7.5, 8.0), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(5 if h0 is not None else 4, 1, sharex=True)
    axes[0].plot(t, depth_of(x[:, 1]), color="tab:blue", label="depth")
    axes[0].invert_yaxis()
    axes[0].set_ylabel(DEPTH_LABEL, fontsize=8)
    axes[1].plot(t, d * x[:, 4], color="tab:blue", label="pitch θ")
    axes[1].plot(t, d * x[:, 3], "--", color="tab:green", label="path angle Θ")
    axes[1].set_ylabel("angle [deg]", fontsize=8)
    axes[2].plot(t, d * x[:, 5], color="tab:blue", label="ω")
    axes[2].set_ylabel("pitch rate ω [deg/s]", fontsize=8)
    axes[3].plot(t, d * u[:, 0], color="tab:blue", label="δ_N")
    axes[3].plot(t, d * u[:, 1], "--", color="tab:green", label="δ_F")
    axes[3].set_ylabel("deflection [deg]", fontsize=8)
    if bounds is not None:
        for b, ls in ((bounds.delta_N_max, "-"), (bounds.delta_F_max, ":")):
            for sgn in (1.0, -1.0):
                axes[3].axhline(sgn * d * b, color="0.35", lw=0.8, ls=ls)
        bmax = d * max(bounds.delta_N_max, bounds.delta_F_max)
        lo, hi = axes[3].get_ylim()
        top, bottom = max(hi, 1.15 * bmax), min(lo, -1.15 * bmax)
        axes[3].axhspan(d * bounds.delta_N_max, top, label="beyond |δ_N| bound", **_SHADE)
        axes[3].axhspan(bottom, -d * bounds.delta_N_max, **_SHADE)
        axes[3].set_ylim(bottom, top)
    if h0 is not None:
        axes[4].plot(t, 1e3 * h0, color="tab:red", label="h0")
        axes[4].set_ylabel("transom immersion h0 [mm]", fontsize=8)
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="upper left", ncol=3)
    axes[-1].set_xlabel("time t [s]")
    msg = "" if result.success else f" (failed: {result.message})"
    fig.suptitle(title or f"Forward simulation, {t[-1] - t[0]:g} s{msg}", fontsize=10)
    return fig
