"""An animation of a manoeuvre (``animation.gif``): the vehicle in its delayed cavity.

:func:`animate` draws, frame by frame over ``[t0, tf]`` of a result (a DiveResult or a
ManoeuvreResult, anything :func:`supercav.manoeuvres.snapshot.cavity_snapshot` reads):

- top: the whole path, depth (positive down) against x, with the cavitator's past track up to
  now and the vehicle's position;
- bottom: the vehicle and its cavity outline (paper eq. 4, ``cavity_snapshot``) in the body
  frame of now (from the cavitator, along and normal to the body axis), the normal axis
  stretched ``exaggeration`` times, with the
  cavitator's past track through the cavity window; when the transom touches the cavity wall
  (``transom_immersion`` > 0, exact contact model) the transom is marked and the immersion h0
  is written on the frame.

Written with Matplotlib's Pillow writer (a GIF, ``fps`` frames per second of the file). The
figure never touches pyplot's global state.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .manoeuvres.snapshot import cavity_snapshot, transom_immersion
from .plots import DEPTH_LABEL, _title, depth_of

__all__ = ["animate", "ANIMATION"]

ANIMATION = "animation.gif"  # the file name in an output set


def _frame_times(result, frames: int) -> np.ndarray:
    sol = result.solution
    return np.linspace(float(sol.t0), float(sol.tf), frames)


def animate(result, path, *, frames: int = 48, fps: int = 12, exaggeration: float = 5.0,
            sections: int = 40, dpi: int = 72, spec=None) -> Path:
    """Write the animation of ``result`` to ``path`` (a GIF) and return the path.

    ``frames`` (>= 2) times uniformly over the manoeuvre, ``sections`` cavity sections per
    frame, the close-up's vertical scale ``exaggeration`` (> 0). The file gets the usual mode
    (it is written by Pillow with ``open``); into an output set, pass a path inside it."""
    from matplotlib.animation import PillowWriter

    if isinstance(frames, bool) or not isinstance(frames, int) or frames < 2:
        raise ValueError(f"frames must be an integer >= 2, got {frames!r}")
    if isinstance(fps, bool) or not isinstance(fps, int) or not 1 <= fps <= 60:
        raise ValueError(f"fps must be an integer in [1, 60], got {fps!r}")
    if not isinstance(exaggeration, (int, float)) or not math.isfinite(exaggeration) \
            or exaggeration <= 0:
        raise ValueError(f"exaggeration must be a finite number > 0, got {exaggeration!r}")
    p = result.config.params
    sol = result.solution
    times = _frame_times(result, frames)
    fine = np.linspace(float(sol.t0), float(sol.tf), 401)
    xf = np.asarray(sol.state(fine), dtype=float)
    # the cavitator track (eq. 14: l_MC ahead of the mass centre along the body axis)
    cx = xf[:, 0] + p.l_MC * np.cos(xf[:, 4])
    cy = xf[:, 1] + p.l_MC * np.sin(xf[:, 4])
    h0 = np.asarray(transom_immersion(result, times), dtype=float)  # exact model, >= 0
    snaps = [cavity_snapshot(result, float(t), m=sections) for t in times]

    fig = Figure(figsize=(7.0, 6.0))  # fixed margins: a layout engine per frame costs seconds
    FigureCanvasAgg(fig)
    top, bot = fig.subplots(2, 1, height_ratios=[1.0, 1.3])
    fig.subplots_adjust(left=0.11, right=0.98, top=0.95, bottom=0.08, hspace=0.3)
    top.plot(xf[:, 0], depth_of(xf[:, 1]), color="0.75", lw=1.0, label="path (mass centre)")
    (track,) = top.plot([], [], color="tab:blue", lw=1.6, label="cavitator track")
    (dot,) = top.plot([], [], "o", color="tab:orange", ms=6, label="vehicle")
    top.invert_yaxis()
    top.set_xlabel("horizontal distance x [m]")
    top.set_ylabel(DEPTH_LABEL)
    top.grid(True, alpha=0.3)
    top.legend(fontsize=7, loc="upper right")
    top.set_title(_title(result, spec), fontsize=9)

    # the close-up: fixed limits over every frame, so that the motion reads
    L = p.L
    def body_frame(s, xs, ys):
        """(xi, eta): along the current body axis (forward +) and normal to it (up +), from
        the current cavitator."""
        th = float(s["state"][4])
        dx, dy = np.asarray(xs) - s["cavitator"][0], np.asarray(ys) - s["cavitator"][1]
        return dx * math.cos(th) + dy * math.sin(th), -dx * math.sin(th) + dy * math.cos(th)

    ymax = max(float(np.max(np.abs(np.concatenate(
        [body_frame(s, s[f"{w}_x"], s[f"{w}_y"])[1] for w in ("upper", "lower", "body")]))))
        for s in snaps)
    # limits whose ratio is the box's times the exaggeration (1 m across = exaggeration m up):
    # the x span [-2.2 L, 0.3 L] widened when the cavity needs more height than that allows
    pos = bot.get_position()
    box = (pos.height * fig.get_figheight()) / (pos.width * fig.get_figwidth())
    xspan = 2.5 * L
    yspan = max(2.6 * ymax, xspan * box / exaggeration)
    xspan = yspan * exaggeration / box
    bot.set_xlim(0.3 * L - xspan, 0.3 * L)
    bot.set_ylim(-0.5 * yspan, 0.5 * yspan)
    (upper,) = bot.plot([], [], color="tab:blue", lw=1.2, label="cavity boundary (eq. 4)")
    (lower,) = bot.plot([], [], color="tab:blue", lw=1.2)
    (past,) = bot.plot([], [], ":", color="0.4", lw=1.0, label="cavitator's past track")
    (body,) = bot.fill([], [], color="tab:orange", alpha=0.6, label="vehicle")
    (contact,) = bot.plot([], [], "o", color="tab:red", ms=8, mfc="none", mew=2,
                          label="transom on the wall")
    text = bot.text(0.01, 0.04, "", transform=bot.transAxes, fontsize=8)
    bot.set_xlabel("along the body axis from the cavitator ξ [m]")
    bot.set_ylabel(f"normal to the axis η [m] (×{exaggeration:g})")
    bot.grid(True, alpha=0.3)
    bot.legend(fontsize=7, loc="upper left", ncol=2)

    def draw(k: int):
        s, t = snaps[k], float(times[k])
        now = fine <= t + 1e-12
        track.set_data(cx[now], depth_of(cy[now]))
        dot.set_data([s["state"][0]], [float(depth_of(s["state"][1]))])
        last = min(int(np.count_nonzero(s["radius"] > 0.0)) + 1, s["radius"].size)
        upper.set_data(*body_frame(s, s["upper_x"][:last], s["upper_y"][:last]))
        lower.set_data(*body_frame(s, s["lower_x"][:last], s["lower_y"][:last]))
        past.set_data(*body_frame(s, s["centre_x"], s["centre_y"]))
        body.set_xy(np.column_stack(body_frame(s, s["body_x"], s["body_y"])))
        pitch = math.degrees(float(s["state"][4]))
        if h0[k] > 0.0:
            # the transom: the two rear corners of the body polygon (stations L)
            bx, by = body_frame(s, s["body_x"][2:4], s["body_y"][2:4])
            side = int(np.argmax(np.abs(by)))  # the corner nearer to the touched wall
            contact.set_data([float(bx[side])], [float(by[side])])
            text.set_text(f"t = {t:.3f} s, pitch {pitch:+.2f}°: transom on the cavity wall, "
                          f"h0 = {1e3 * h0[k]:.2f} mm")
            text.set_color("tab:red")
        else:
            contact.set_data([], [])
            text.set_text(f"t = {t:.3f} s, pitch {pitch:+.2f}°: transom inside the cavity")
            text.set_color("k")
        return track, dot, upper, lower, past, body, contact, text

    dest = Path(path)
    writer = PillowWriter(fps=fps)
    # one draw per frame through the writer's public API (FuncAnimation.save draws each frame
    # twice: measured 18 s against 9 s of CPU for the 10 m dive's 48 frames)
    with writer.saving(fig, str(dest), dpi):
        for k in range(len(times)):
            draw(k)
            writer.grab_frame()
    return dest
