"""hp-adaptive mesh refinement for the TDGPM core, aware of constant delays (issue 7, section 3).

``adaptive_solve(ocp, tolerance=1e-6)`` starts from a coarse mesh, solves, estimates the error of
every segment, refines (raise the degree where the solution is smooth, split where it is not),
re-solves warm-started from the previous solution, and repeats until every segment meets the
tolerance or a limit is hit. Built on the core's public API only (``solve``, ``Mesh``, the
returned ``Solution``); docs/adaptive.md describes the method and shows mesh histories.

Error estimate (per segment, relative, in the spirit of Patterson, Hager & Rao 2014 and Haman &
Rao 2024): the dynamics are re-integrated across the segment from the segment's initial state
along the collocated state and control polynomials, x_hat(t) = x(a) + int_a^t f(s, x(s), u(s),
past) ds (composite Gauss quadrature on a fine grid), and

    e_k = max_i max_grid |x_hat_i(t) - x_i(t)| / (1 + max_grid |x_i(t)|).

The relative residual of the dynamics, max |x'(t) - f(...)| / (1 + max |x'|), is computed on the
same points and reported. ``past(s)`` is the solution's piecewise polynomial state for s >= t0 and
``ocp.history(s)`` before (the core's semantics).

Between-node feasibility: state, control and path-constraint bounds on the same grid; a
violation relative to the bound's magnitude above the tolerance counts as error.

Refinement of a segment with error e > tol (N nodes, N_max = max_nodes_per_segment):
* a control that switches between its bounds inside the segment and violates them between the
  nodes (bang-bang): a break at the switch estimated by equal impulse (the integral of the
  collocated control equals that of a one-switch bang-bang control), or that break moved when an
  existing break is within 10 % of the segment length of it (Liu, Hager & Rao 2015 bracket
  nonsmooth points instead of raising the degree there);
* a segment whose last degree raise gained less than a third of the predicted decades is not
  smooth: bisected, both halves at the old degree;
* otherwise the ph rule of Patterson, Hager & Rao 2014: P = ceil(log_N(e / tol)); if N + P <=
  N_max the degree is raised to N + P, else the segment is split into
  B = max(ceil((N + P) / N_max), 2) equal pieces of max(N_min, ceil((N + P) / B)) nodes (PHR:
  ceil((N + P) / N_min) pieces of N_min nodes).
Constant delays tau (``delays``, by default found in the dynamics): breaks at t0 + k tau (kinks
of the state propagated from t0), at tf - k tau (kinks of the adjoint, hence of the control,
propagated back from tf; with a free tf re-aligned to each new tf) and at the images b +- k tau
of every break, so that the delayed values of each segment come from one segment.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from numpy.polynomial import chebyshev as cheb

from .problem import Mesh, OptimalControlProblem
from .solution import Solution
from .solver import solve_fixed
from .trace import constant_delays, trace_of

__all__ = ["adaptive_solve", "AdaptiveResult", "MeshRecord", "SegmentAssessment",
           "ProblemEvaluator", "assess"]

GRID_POINTS = 20  # points per segment (at least 2N + 2) for the feasibility check and the
# re-integration grid; ours
QUAD_POINTS = 6  # Gauss points per grid sub-interval of the re-integration (degree 11 exact)
ON_BOUND = 1e-4  # a node within 1e-4 of the control range from a bound sits on it; ours
SWITCH_NEAR = 0.15  # ... within 15 %: near it (the sliver case of the switch estimate); ours
MOVE_FRACTION = 0.10  # move an existing break to a switch estimate closer than 10 % of h
RAISE_GAIN = 1.0 / 3.0  # a degree raise that gained < 1/3 of the predicted decades: nonsmooth
_UIDS = itertools.count()


class ProblemEvaluator:
    """Numerical evaluation of a problem's dynamics (with delays), path constraints and history
    on a Solution, from the problem's one trace (:func:`supercav.tdgpm.trace.trace_of`, the same
    the transcription's kernels use): the node Function (t, x, u, z, p) -> (f, L, g, S) with the
    lifted delayed values z; S first (at z = 0; one more pass per delayed call when a delayed
    time reads a delayed value), z from the Solution's polynomials (or the history before t0),
    then f and g.
    """

    def __init__(self, ocp: OptimalControlProblem, parameters: dict | None = None):
        self.ocp = ocp
        self.n, self.m = ocp.n_states, ocp.n_controls
        self.bounds = ocp.bounds_at(parameters)
        self.trace = trace_of(ocp)
        self.pvec = ocp.parameter_values(parameters)
        self.nz = self.trace.n_z
        self.constant_delays = constant_delays(self.trace, self.pvec)

    def _mapped(self, fn: ca.Function, args, P: int) -> list[np.ndarray]:
        out = fn.map(P)(*args)
        out = out if isinstance(out, (list, tuple)) else [out]
        return [np.array(o, dtype=float) for o in out]

    def _past_values(self, s: np.ndarray, control: bool, sol: Solution) -> np.ndarray:
        """(P, n or m) delayed values at times s (the core's past(s) semantics)."""
        k = self.m if control else self.n
        out = np.empty((s.size, k))
        after = s >= sol.t0
        if np.any(after):
            out[after] = (sol.control if control else sol.state)(s[after])
        before = ~after
        if np.any(before):
            fh = self.trace.hist_u if control else self.trace.hist_x
            if fh is not None:
                out[before] = self._mapped(fh, [s[before][None, :], self.pvec],
                                           int(before.sum()))[0].T
            else:
                first = sol.u[0] if control else sol.initial_state
                out[before] = np.asarray(first, dtype=float)[None, :]
        return out

    def _node(self, t, Xt, Ut, z):
        """(f, L, g, S) of the trace's node Function at the P points."""
        return self._mapped(self.trace.node, [t[None, :], Xt, Ut, z, self.pvec], t.size)

    def _args(self, t, X, U, sol):
        """(t, X^T, U^T, z): the points and the lifted delayed values at them from ``sol``."""
        t = np.asarray(t, dtype=float).ravel()
        P = t.size
        Xt, Ut = np.asarray(X, dtype=float).T, np.asarray(U, dtype=float).reshape(P, self.m).T
        z = np.zeros((self.nz, P))
        if self.nz:
            for _ in range(len(self.trace.lifted) if self.trace.nested else 1):
                S = self._node(t, Xt, Ut, z)[3]
                row = 0
                for q, (control, rows) in enumerate(self.trace.lifted):
                    vals = self._past_values(S[q], control, sol)
                    z[row:row + len(rows)] = vals[:, list(rows)].T
                    row += len(rows)
        return t, Xt, Ut, z

    def dynamics(self, t, X, U, sol: Solution) -> np.ndarray:
        """f(t_j, X_j, U_j, past) for P points (t (P,), X (P, n), U (P, m)) -> (P, n)."""
        t, Xt, Ut, z = self._args(t, X, U, sol)
        return self._node(t, Xt, Ut, z)[0].T

    def path(self, t, X, U, sol: Solution) -> np.ndarray:
        """The path constraints at P points -> (P, n_path), the past (if they read it) from
        ``sol``."""
        if not self.ocp.n_path:
            return np.zeros((np.asarray(t).size, 0))
        t, Xt, Ut, z = self._args(t, X, U, sol)
        return self._node(t, Xt, Ut, z)[2].T


# --------------------------------------------------------------------------- segment polynomials
@dataclass(frozen=True)
class _SegPoly:
    """The state (degree N) and control (degree N - 1) polynomials of one segment, as Chebyshev
    series on [a, b], rebuilt exactly from ``Solution.state`` / ``Solution.control``."""

    a: float
    b: float
    N: int
    cx: np.ndarray  # (N + 1, n)
    cu: np.ndarray  # (N, m)
    t_lg: np.ndarray
    u_lg: np.ndarray

    @staticmethod
    def build(sol: Solution, k: int, lg0: int) -> _SegPoly:
        a, b = float(sol.breaks[k]), float(sol.breaks[k + 1])
        N = int(sol.mesh.nodes[k])
        xi = np.cos(np.pi * (np.arange(N + 1) + 0.5) / (N + 1))
        cx = cheb.chebfit(xi, sol.state(0.5 * (a + b) + 0.5 * (b - a) * xi), N)
        m = sol.n_controls
        if m:
            xu = np.cos(np.pi * (np.arange(N) + 0.5) / N)
            cu = cheb.chebfit(xu, sol.control(0.5 * (a + b) + 0.5 * (b - a) * xu), N - 1)
        else:
            cu = np.zeros((1, 0))
        cx = cx.reshape(N + 1, -1)
        cu = cu.reshape(-1, m) if m else cu
        return _SegPoly(a, b, N, cx, cu, np.asarray(sol.t_lg[lg0:lg0 + N], dtype=float),
                        np.asarray(sol.u[lg0:lg0 + N], dtype=float))

    def _tau(self, t):
        return (2.0 * np.asarray(t, dtype=float) - (self.a + self.b)) / (self.b - self.a)

    def x(self, t) -> np.ndarray:
        return cheb.chebval(self._tau(t), self.cx).T

    def dx(self, t) -> np.ndarray:
        d = cheb.chebder(self.cx, axis=0) if self.N >= 1 else np.zeros_like(self.cx)
        return cheb.chebval(self._tau(t), d).T * (2.0 / (self.b - self.a))

    def u(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        if self.cu.shape[1] == 0:
            return np.zeros((t.size, 0))
        return cheb.chebval(self._tau(t), self.cu).T


# ------------------------------------------------------------------------------------ assessment
@dataclass(frozen=True)
class SegmentAssessment:
    """Accuracy and between-node feasibility of one segment of a Solution."""

    a: float
    b: float
    nodes: int
    error: float  # relative re-integration error (the refinement criterion)
    residual: float  # relative dynamics residual |x' - f| / (1 + max |x'|)
    violation: float  # largest absolute bound / path violation on the grid (0 if none)
    violation_rel: float  # the same relative to the violated bound's magnitude (|bound| or 1)
    violation_where: str  # e.g. "u[0] > 1 at t=0.731" ("" if none)

    def needs(self) -> float:
        """The larger of error and relative violation (what is compared with the tolerance)."""
        return max(self.error, self.violation_rel)


def _bound_scale(bnd: float, lo: float, hi: float) -> float:
    """Magnitude a violation of ``bnd`` is measured against: max(|bound|, half the range of a
    two-sided bound), or 1 when both are zero."""
    half = 0.5 * (hi - lo) if math.isfinite(lo) and math.isfinite(hi) else 0.0
    scale = max(abs(bnd), half)
    return scale if scale > 0.0 else 1.0


def _violations(vals: np.ndarray, bounds, name: str, tg: np.ndarray):
    """Largest absolute and relative violation of ``bounds`` by vals (P, k), and where."""
    best = (0.0, 0.0, "")
    for i, (lo, hi) in enumerate(bounds):
        v = vals[:, i]
        for bnd, viol, op in ((lo, lo - v, "<"), (hi, v - hi, ">")):
            if not math.isfinite(bnd):
                continue
            j = int(np.argmax(viol))
            if viol[j] > 0.0:
                rel = viol[j] / _bound_scale(bnd, lo, hi)
                if rel > best[1]:
                    where = f"{name}[{i}] {op} {bnd:g} at t={tg[j]:.6g}"
                    best = (float(viol[j]), float(rel), where)
    return best


def assess(ocp: OptimalControlProblem, sol: Solution, evaluator: ProblemEvaluator | None = None,
           grid_points: int = GRID_POINTS, quad_points: int = QUAD_POINTS,
           check_controls: bool = True) -> list[SegmentAssessment]:
    """Error estimate and between-node feasibility of every segment of ``sol`` (see module doc);
    ``check_controls=False`` leaves the control interpolant out of the bound check (for controls
    that are only defined at the nodes, e.g. rates whose integral is the flown state)."""
    ev = evaluator if evaluator is not None else ProblemEvaluator(ocp)
    xg, wg = np.polynomial.legendre.leggauss(quad_points)
    polys, lg0 = [], 0
    for k in range(len(sol.mesh.nodes)):
        polys.append(_SegPoly.build(sol, k, lg0))
        lg0 += polys[-1].N
    # all evaluation points of all segments at once (one mapped call of the dynamics)
    t_all, x_all, u_all, parts = [], [], [], []
    for sp in polys:
        # at least 2N + 2 points: a degree N - 1 control has up to N - 2 extrema between nodes
        tg = np.linspace(sp.a, sp.b, max(grid_points, 2 * sp.N + 2))
        h = np.diff(tg)
        tq = ((tg[:-1] + tg[1:])[:, None] / 2 + (h / 2)[:, None] * xg[None, :]).ravel()
        tt = np.concatenate([tq, tg])
        t_all.append(tt)
        x_all.append(sp.x(tt))
        u_all.append(sp.u(tt))
        parts.append((tg, h, tq.size))
    T = np.concatenate(t_all)
    F = ev.dynamics(T, np.vstack(x_all), np.vstack(u_all), sol)
    G = ev.path(T, np.vstack(x_all), np.vstack(u_all), sol) if ocp.n_path else None
    out, row = [], 0
    for sp, (tg, h, nq), tt, xx, uu in zip(polys, parts, t_all, x_all, u_all, strict=True):
        f = F[row:row + tt.size]
        fq = f[:nq].reshape(len(h), quad_points, -1)
        incr = np.einsum("q,iqn->in", wg, fq) * (h / 2)[:, None]
        xg_poly = xx[nq:]
        x_hat = xg_poly[0][None, :] + np.vstack([np.zeros((1, ev.n)), np.cumsum(incr, axis=0)])
        err = np.max(np.abs(x_hat - xg_poly) / (1.0 + np.max(np.abs(xg_poly), axis=0)))
        dx = sp.dx(tt)
        res = np.max(np.abs(dx - f) / (1.0 + np.max(np.abs(dx), axis=0)))
        ug = uu[nq:]
        bd = ev.bounds
        viols = [_violations(xg_poly, bd.x, "x", tg)]
        if check_controls:
            viols.append(_violations(ug, bd.u, "u", tg))
        if G is not None:
            viols.append(_violations(G[row + nq:row + tt.size], bd.g, "path", tg))
        v = max(viols, key=lambda q: q[1])
        out.append(SegmentAssessment(sp.a, sp.b, sp.N, float(err), float(res), v[0], v[1], v[2]))
        row += tt.size
    return out


# ------------------------------------------------------------------------------------- records
@dataclass(frozen=True)
class MeshRecord:
    """One iteration of the adaptive loop: the mesh solved on and what was found."""

    iteration: int
    n_segments: int
    nodes: tuple[int, ...]
    breaks: tuple[float, ...]  # absolute segment edges t0 ... tf of this solve
    absolute: bool  # whether the Mesh passed to the solver had absolute breaks
    max_error: float
    errors: tuple[float, ...]
    residuals: tuple[float, ...]
    max_violation: float  # absolute
    max_violation_rel: float
    violation_where: str
    success: bool  # IPOPT
    status: str  # IPOPT return status
    ipopt_iterations: int
    wall_time: float  # s, this solve + assessment
    objective: float
    t0: float
    tf: float
    action: str  # how the next mesh was made from this one ("" on the last iteration)
    delay_misalignment: float = 0.0  # largest |delay break - where it belongs| / (tf - t0)
    objective_change: float = math.nan  # |J - J_previous| / max(1, |J|) (reported, not used)

    @property
    def total_nodes(self) -> int:
        return int(sum(self.nodes))


@dataclass(frozen=True)
class AdaptiveResult:
    """Result of :func:`adaptive_solve`.

    ``solution`` is the last Solution (its ``status`` is IPOPT's); ``success`` is True only when
    IPOPT converged on the last mesh AND every segment met the tolerance (error estimate and
    between-node violation); ``status`` is ``"mesh tolerance met"``, ``"mesh tolerance not met"``
    or ``"solver failed"``; ``message`` says why in one line; ``history`` has one
    :class:`MeshRecord` per solve.
    """

    solution: Solution
    history: tuple[MeshRecord, ...]
    success: bool
    status: str
    message: str
    tolerance: float
    segments: tuple[SegmentAssessment, ...] = field(repr=False, default=())

    @property
    def max_error(self) -> float:
        return self.history[-1].max_error

    @property
    def max_violation(self) -> float:
        return self.history[-1].max_violation

    @property
    def max_violation_rel(self) -> float:
        return self.history[-1].max_violation_rel

    @property
    def mesh(self) -> Mesh:
        return self.solution.mesh

    def history_table(self) -> str:
        """The mesh history as a Markdown table (used in docs/adaptive.md)."""
        rows = ["| it | segments | nodes | max error | max violation (rel) | IPOPT | iter | "
                "objective | change | tf | time (s) |",
                "|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|"]
        for r in self.history:
            ch = "" if math.isnan(r.objective_change) else f"{r.objective_change:.1e}"
            rows.append(f"| {r.iteration} | {r.n_segments} | {r.total_nodes} | "
                        f"{r.max_error:.1e} | {r.max_violation_rel:.1e} | {r.status} | "
                        f"{r.ipopt_iterations} | {r.objective:.12g} | {ch} | {r.tf:.10g} | "
                        f"{r.wall_time:.2f} |")
        return "\n".join(rows)


# ------------------------------------------------------------------------------ mesh bookkeeping
@dataclass
class _Break:
    """An interior break: ``abs`` (a time), ``rel`` (a fraction of [t0, tf]), ``tf`` (tf minus
    value: a delay image of the final time, re-aligned to each new tf) or ``img`` (parent's
    position plus value: a delay image of another break)."""

    kind: str
    value: float
    delay: bool = False  # placed because of a delay (never moved by the switch rule)
    moved: int = 0  # sign of this break's last move by the switch rule (0: never moved)
    uid: int = field(default_factory=lambda: next(_UIDS))  # names the segments beside it

    parent: _Break | None = None  # kind "img": the break this one is a delay image of

    def at(self, t0: float, tf: float) -> float:
        if self.kind == "abs":
            return self.value
        if self.kind == "rel":
            return t0 + (tf - t0) * self.value
        if self.kind == "img":
            return self.parent.at(t0, tf) + self.value
        return tf - self.value


class _WorkMesh:
    def __init__(self, breaks: list[_Break], nodes: list[int], raised: dict | None = None):
        self.breaks, self.nodes = breaks, nodes
        # segments whose degree was raised on the last refinement: key (left uid, right uid) ->
        # (error before, N before), for the nonsmoothness check of the next refinement
        self.raised = raised or {}

    def key(self, k: int) -> tuple[int, int]:
        left = self.breaks[k - 1].uid if k > 0 else -1
        right = self.breaks[k].uid if k < len(self.breaks) else -2
        return (left, right)

    def positions(self, t0, tf):
        return [b.at(t0, tf) for b in self.breaks]

    def normalise(self, t0: float, tf: float) -> None:
        """Sort the breaks at (t0, tf); drop those outside (t0, tf) or within 1e-9 of another."""
        span = tf - t0
        order = sorted(range(len(self.breaks)), key=lambda i: self.breaks[i].at(t0, tf))
        if order != list(range(len(self.breaks))):
            self.breaks = [self.breaks[i] for i in order]
        keep_b, keep_n = [], [self.nodes[0]]
        last = t0
        for b, n_right in zip(self.breaks, self.nodes[1:], strict=True):
            p = b.at(t0, tf)
            if p - last <= 1e-9 * span or tf - p <= 1e-9 * span:
                keep_n[-1] = max(keep_n[-1], n_right)
                continue
            keep_b.append(b)
            keep_n.append(n_right)
            last = p
        self.breaks, self.nodes = keep_b, keep_n

    def to_mesh(self, ocp: OptimalControlProblem, t0: float, tf: float) -> Mesh:
        self.normalise(t0, tf)
        if not self.breaks:
            return Mesh(breaks=(0.0, 1.0), nodes=tuple(self.nodes))
        pos = self.positions(t0, tf)
        lo, hi = ocp.t0_bounds[1], ocp.tf_bounds[0]
        margin = 1e-9 * max(1.0, abs(hi - lo))
        if (all(b.kind != "rel" for b in self.breaks)
                and all(lo + margin < p < hi - margin for p in pos)):
            return Mesh(breaks=tuple(pos), nodes=tuple(self.nodes), absolute=True)
        fr = [(p - t0) / (tf - t0) for p in pos]
        return Mesh(breaks=(0.0, *fr, 1.0), nodes=tuple(self.nodes))

    def split_kind(self, ocp: OptimalControlProblem, where: float, t0: float, tf: float) -> _Break:
        """A new break at time ``where``: absolute if every break so far is and it fits."""
        lo, hi = ocp.t0_bounds[1], ocp.tf_bounds[0]
        if all(b.kind != "rel" for b in self.breaks) and lo < where < hi:
            return _Break("abs", where)
        return _Break("rel", (where - t0) / (tf - t0))


def _delay_breaks(delays, t0: float, tf: float, t_end: float, with_tf: bool) -> list[_Break]:
    """t0 + k tau below t_end (absolute) and, if with_tf, tf - k tau above t0 (tf-anchored)."""
    out = []
    for tau in delays:
        k = 1
        while t0 + k * tau < t_end * (1 - 1e-12) - 1e-12 and k < 10_000:
            out.append(_Break("abs", t0 + k * tau, delay=True))
            k += 1
        if with_tf:
            k = 1
            while tf - k * tau > t0 + 1e-9 * (tf - t0) and k < 10_000:
                out.append(_Break("tf", k * tau, delay=True))
                k += 1
    return out


def _close_under_delays(work: _WorkMesh, delays, t0: float, tf: float,
                        max_breaks: int = 2000) -> int:
    """Add the images b + k tau, b - k tau (inside (t0, tf)) of every break, so that every
    segment maps under each delay onto a whole segment (or the history): the delayed values
    ``past(t - tau)`` of a segment then come from one smooth polynomial. Returns how many were
    added (stops adding at ``max_breaks`` breaks)."""
    added = 0
    eps = 1e-9 * (tf - t0)
    for _round in range(3):
        new = []
        for b in list(work.breaks):
            p = b.at(t0, tf)
            for tau in delays:
                for sign in (1.0, -1.0):
                    k = 1
                    while (t0 + eps < p + sign * k * tau < tf - eps) and k < 10_000:
                        new.append(_Break("img", sign * k * tau, delay=True, parent=b))
                        k += 1
        before = len(work.breaks)
        _insert(work, new[:max(0, max_breaks - before)], t0, tf)
        added += len(work.breaks) - before
        if len(work.breaks) == before:
            break
    return added


def _insert(work: _WorkMesh, new: list[_Break], t0: float, tf: float) -> None:
    """Insert breaks, each splitting the segment containing it (both pieces keep its N)."""
    for b in new:
        p = b.at(t0, tf)
        pos = work.positions(t0, tf)
        eps = 1e-9 * (tf - t0)
        if any(abs(p - q) <= eps for q in pos) or not (t0 + eps < p < tf - eps):
            continue
        k = int(np.searchsorted(pos, p))
        work.breaks.insert(k, b)
        work.nodes.insert(k, work.nodes[k])


def _initial_work_mesh(ocp, initial_mesh, delays, t0, tf, min_nodes) -> _WorkMesh:
    n0 = max(min_nodes, 4)
    if initial_mesh is None:
        if delays:
            work = _WorkMesh([], [n0])
        else:
            work = _WorkMesh([_Break("rel", f) for f in (0.25, 0.5, 0.75)], [n0] * 4)
    else:
        mesh = Mesh.coerce(initial_mesh)
        if mesh.absolute:
            work = _WorkMesh([_Break("abs", b) for b in mesh.breaks], list(mesh.nodes))
        else:
            work = _WorkMesh([_Break("rel", b) for b in mesh.breaks[1:-1]], list(mesh.nodes))
    if delays:
        _insert(work, _delay_breaks(delays, t0, tf, ocp.tf_bounds[0], not ocp.free_tf), t0, tf)
        _close_under_delays(work, delays, t0, tf)
    return work


# ------------------------------------------------------------------------------------ refinement
def _switch_estimate(sp: _SegPoly, bounds) -> float | None:
    """Equal-impulse estimate of a bang-bang switch inside the segment, or None.

    For a control whose first and last LG values sit on opposite bounds (u_A then u_B), the
    switch t_s satisfies int_a^b u = u_A (t_s - a) + u_B (b - t_s), with the integral from the
    Gauss weights of the collocated control. First control with such a pattern wins."""
    h = sp.b - sp.a
    _tau, w = np.polynomial.legendre.leggauss(sp.N)
    for j, (lo, hi) in enumerate(bounds):
        if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo or sp.N < 2:
            continue
        u = sp.u_lg[:, j]

        def side(v, near, lo=lo, hi=hi):
            return lo if v <= lo + near * (hi - lo) else (hi if v >= hi - near * (hi - lo)
                                                          else None)

        integral = 0.5 * h * float(w @ u)
        ua, ub = side(u[0], ON_BOUND), side(u[-1], ON_BOUND)
        if ua is not None and ub is not None and ua != ub:
            ts = sp.a + (integral - ub * h) / (ua - ub)
        else:
            # one end on a bound, the other node off it towards the other bound: a sliver of
            # the other bound at that end (the switch just beside a break placed slightly off it)
            on = ua if ua is not None else ub
            if on is None or side(u[0], SWITCH_NEAR) != on or side(u[-1], SWITCH_NEAR) != on:
                continue
            at_start = abs(u[0] - on) > abs(u[-1] - on)
            other = hi if on == lo else lo
            width = (integral - on * h) / (other - on)
            if not (0.0 < width < 0.5 * h):
                continue
            ts = sp.a + width if at_start else sp.b - width
        return float(np.clip(ts, sp.a, sp.b))
    return None


def _refine(work: _WorkMesh, ocp, segs: list[SegmentAssessment], polys: list[_SegPoly],
            tol: float, min_nodes: int, max_nodes_per_segment: int, sol: Solution
            ) -> tuple[_WorkMesh, str]:
    """The next working mesh from the assessment of the current one, and a description."""
    t0, tf = sol.t0, sol.tf
    new_breaks: list[_Break] = []
    new_nodes: list[int] = []
    moves: list[tuple[int, float]] = []  # (break index, new time)
    raised: dict[int, tuple[float, int]] = {}  # new segment index -> (error, N before the raise)
    acts = []
    for k, (sa, sp) in enumerate(zip(segs, polys, strict=True)):
        if k > 0:
            new_breaks.append(work.breaks[k - 1])
        e = sa.needs()
        N = work.nodes[k]
        if e <= tol:
            new_nodes.append(N)
            continue
        h = sp.b - sp.a
        ts = _switch_estimate(sp, ocp.u_bounds) if sa.violation_rel > tol else None
        if ts is not None:
            # move an adjacent movable break if it is close, else split at the estimate
            cand = []
            if k > 0 and not work.breaks[k - 1].delay and ts - sp.a < MOVE_FRACTION * h:
                cand.append((ts - sp.a, k - 1))
            if k < len(work.breaks) and not work.breaks[k].delay and sp.b - ts < MOVE_FRACTION * h:
                cand.append((sp.b - ts, k))
            if cand:
                idx = min(cand)[1]
                b = work.breaks[idx]
                step = ts - b.at(t0, tf)
                # a move back against the last one would oscillate: keep the break and split
                # (the switch is then bracketed by two breaks, Liu, Hager & Rao 2015)
                if b.moved * step >= 0:
                    moves.append((idx, ts))
                    new_nodes.append(N)
                    acts.append(f"seg {k}: break moved to switch t={ts:.6g}")
                    continue
            ts = float(np.clip(ts, sp.a + 0.02 * h, sp.b - 0.02 * h))  # no slivers
            new_nodes += [max(min_nodes, 2), max(min_nodes, 2)]
            new_breaks.append(work.split_kind(ocp, ts, t0, tf))
            acts.append(f"seg {k}: split at switch t={ts:.6g}")
            continue
        prev = work.raised.get(work.key(k))
        if prev is not None and prev[0] > e and N > prev[1] and (
                math.log(prev[0] / e) < RAISE_GAIN * math.log(prev[0] / tol)):
            # the last degree raise gained far less than predicted: not smooth here; bisect
            # (Liu, Hager & Rao 2015 bracket nonsmooth points), both halves at the old degree
            new_nodes += [max(min_nodes, prev[1])] * 2
            new_breaks.append(work.split_kind(ocp, sp.a + 0.5 * h, t0, tf))
            acts.append(f"seg {k}: nonsmooth (N {prev[1]}->{N}: {prev[0]:.1e}->{e:.1e}), "
                        f"bisected")
            continue
        base = N if N >= 2 else 2
        P = max(1, math.ceil(math.log(e / tol) / math.log(base)))
        if N + P <= max_nodes_per_segment:
            raised[len(new_nodes)] = (e, N)
            new_nodes.append(N + P)
            acts.append(f"seg {k}: N {N}->{N + P}")
            continue
        # the N + P nodes the rule asks for, over B = max(2, ceil((N + P) / N_max)) equal pieces
        # (Patterson, Hager & Rao: ceil((N + P) / N_min) pieces of N_min nodes, which on smooth
        # solutions throws the degree away and can raise the error; ours)
        B = max(math.ceil((N + P) / max_nodes_per_segment), 2)
        Np = max(min_nodes, math.ceil((N + P) / B))
        cuts = [sp.a + h * i / B for i in range(1, B)]
        new_nodes += [Np] * B
        new_breaks += [work.split_kind(ocp, c, t0, tf) for c in cuts]
        acts.append(f"seg {k}: split into {B} x N={Np}")
    out = _WorkMesh(new_breaks, new_nodes)
    done = set()
    for idx, ts in moves:
        b = work.breaks[idx]
        if idx in done:
            continue
        done.add(idx)
        j = next(i for i, q in enumerate(out.breaks) if q is b)
        if b.kind != "tf":
            nb = work.split_kind(ocp, ts, t0, tf)
            nb.moved = 1 if ts > b.at(t0, tf) else -1
            out.breaks[j] = nb
            for q in out.breaks:
                if q.kind == "img" and q.parent is b:
                    q.parent = nb
    out.raised = {out.key(i): v for i, v in raised.items()}
    return out, "; ".join(acts)


# ------------------------------------------------------------------------------- the main loop
def _check_positive_int(v, name: str, lo: int) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
        raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
    return int(v)


def _mid(lo: float, hi: float) -> float:
    return 0.5 * (lo + hi) if math.isfinite(lo) and math.isfinite(hi) else (
        lo if math.isfinite(lo) else hi)


def adaptive_solve(ocp: OptimalControlProblem, tolerance: float = 1e-6, initial_mesh=None,
                   max_iterations: int = 15, max_nodes: int = 600, min_nodes: int = 3,
                   max_nodes_per_segment: int = 12, delays: Sequence[float] | None = None,
                   guess=None, options: dict | None = None,
                   solve_fn: Callable[..., Solution] | None = None,
                   grid_points: int = GRID_POINTS, parameters: dict | None = None,
                   scaling: dict | None = None, check_controls: bool = True,
                   bound_points: int = 0, bound_controls: bool = False, bound_path: bool = False,
                   jit: bool | None = None, backend: str = "ipopt",
                   bound_states=(), progress: Callable[[str], None] | None = None
                   ) -> AdaptiveResult:
    """Solve ``ocp`` on an hp-adaptive mesh refined until every segment meets ``tolerance``.

    Parameters
    ----------
    tolerance : relative error per segment (re-integration estimate, module docstring) and
        between-node bound violation relative to the bound's magnitude; > 0.
    initial_mesh : a :class:`Mesh` (or int) to start from; default: breaks at the delays'
        t0 + k tau (and tf - k tau) with 4 nodes per segment, or 4 equal segments x 4 nodes.
    max_iterations : most solves; max_nodes : most LG nodes in total (the next mesh would exceed
        it -> stop); min_nodes / max_nodes_per_segment : N_min / N_max of the ph rule.
    delays : constant delays tau (s) of the dynamics: breaks at t0 + k tau, tf - k tau and the
        images b +- k tau of every break. None (default): the constant delays found in the
        dynamics (``past(t - tau)`` with a number tau); ``()``: none.
    guess, options : passed to the first solve (later solves are warm-started from the previous
        Solution).
    solve_fn : ``solve_fn(ocp, mesh, guess=..., options=...) -> Solution`` (default the core's
        :func:`solve` with ``parameters`` and ``scaling``).
    parameters : values of the problem's runtime parameters (defaults from the problem); the
        error estimate and the bound checks use them too.
    check_controls : False leaves the control interpolant between the nodes out of the bound
        check (states and path constraints are still checked).
    bound_points : passed to the default ``solve_fn`` (state bounds between the nodes).
    bound_controls, bound_path : passed to the default ``solve_fn`` (control bounds on the
        interpolant's Bernstein coefficients; path constraints at the bound points).
    bound_states : passed to the default ``solve_fn`` (state indices bounded on their
        polynomials' Bernstein coefficients).
    jit : passed to the default ``solve_fn`` (compiled kernels; None: SUPERCAV_JIT).
    backend : passed to the default ``solve_fn`` ("ipopt" or "fatrop", :class:`Solver`).
    progress : ``progress(text)`` hears each mesh iteration (its segments, nodes, largest error
        estimate and solver status), e.g. the CLI's progress line; None: silent.

    Never raises for non-convergence: see :class:`AdaptiveResult` ``success`` / ``status``.
    """
    if not isinstance(ocp, OptimalControlProblem):
        raise ValueError("ocp must be an OptimalControlProblem")
    try:
        tol = float(tolerance)
    except (TypeError, ValueError):
        raise ValueError(f"tolerance must be a number > 0, got {tolerance!r}") from None
    if not (math.isfinite(tol) and tol > 0):
        raise ValueError(f"tolerance must be a finite number > 0, got {tolerance!r}")
    max_iterations = _check_positive_int(max_iterations, "max_iterations", 1)
    max_nodes = _check_positive_int(max_nodes, "max_nodes", 1)
    min_nodes = _check_positive_int(min_nodes, "min_nodes", 1)
    max_nodes_per_segment = _check_positive_int(max_nodes_per_segment, "max_nodes_per_segment",
                                                min_nodes + 1)
    grid_points = _check_positive_int(grid_points, "grid_points", 2)
    if solve_fn is None:
        # the backend of the next mesh: once a FATROP solve fell back to IPOPT, the later meshes
        # (the same problem, refined) go to IPOPT directly and say why (each would otherwise
        # pay FATROP's iteration cap or wall limit again)
        use = {"backend": backend, "why": None}

        def solve_fn(ocp, mesh, guess=None, options=None):
            sol = solve_fixed(ocp, mesh, guess=guess, options=options, parameters=parameters,
                              scaling=scaling, bound_points=bound_points,
                              bound_controls=bound_controls, bound_path=bound_path, jit=jit,
                              backend=use["backend"], bound_states=bound_states)
            why = sol.stats.get("fatrop_fallback") if isinstance(sol.stats, dict) else None
            if use["why"] is not None:
                sol.stats.setdefault("fatrop_fallback", f"an earlier mesh: {use['why']}")
            elif why and use["backend"] == "fatrop":
                use["backend"], use["why"] = "ipopt", why
            return sol
    ev = ProblemEvaluator(ocp, parameters)
    dl = []
    for d in (ev.constant_delays if delays is None else delays):
        try:
            d = float(d)
        except (TypeError, ValueError):
            raise ValueError(f"delays must be numbers > 0 (s), got {d!r}") from None
        if not (math.isfinite(d) and d > 0):
            raise ValueError(f"delays must be finite numbers > 0 (s), got {d!r}")
        dl.append(d)
    t0 = _mid(*ev.bounds.t0)
    tf = _mid(*ev.bounds.tf)
    if isinstance(guess, Solution):
        t0, tf = guess.t0, guess.tf
    elif isinstance(guess, dict):
        t0, tf = float(guess.get("t0", t0)), float(guess.get("tf", tf))
    work = _initial_work_mesh(ocp, initial_mesh, dl, t0, tf, min_nodes)
    history: list[MeshRecord] = []
    sol, segs = None, []
    status, message, success = "mesh tolerance not met", "", False
    for it in range(max_iterations):
        tic = time.perf_counter()
        mesh = work.to_mesh(ocp, t0, tf)
        sol = solve_fn(ocp, mesh, guess=guess, options=options)
        segs = assess(ocp, sol, ev, grid_points=grid_points, check_controls=check_controls)
        wall = time.perf_counter() - tic
        errs = tuple(s.error for s in segs)
        worst_v = max(segs, key=lambda s: s.violation_rel)
        rec = dict(iteration=it, n_segments=len(segs), nodes=tuple(mesh.nodes),
                   breaks=tuple(float(b) for b in sol.breaks), absolute=mesh.absolute,
                   max_error=max(errs), errors=errs, residuals=tuple(s.residual for s in segs),
                   max_violation=worst_v.violation, max_violation_rel=worst_v.violation_rel,
                   violation_where=worst_v.violation_where, success=bool(sol.success),
                   status=str(sol.status), ipopt_iterations=int(sol.iterations), wall_time=wall,
                   objective=float(sol.objective), t0=float(sol.t0), tf=float(sol.tf), action="",
                   objective_change=(abs(sol.objective - history[-1].objective)
                                     / max(1.0, abs(sol.objective)) if history else math.nan))
        # delay breaks must sit where they belong for the solution's t0, tf (tf - k tau, and
        # t0 + k tau on relative meshes, move with a free tf); missing tf - k tau images count
        span = sol.tf - sol.t0
        misalign = max([abs(float(sol.breaks[1 + i]) - b.at(sol.t0, sol.tf)) / span
                        for i, b in enumerate(work.breaks) if b.delay] + [0.0])
        missing = bool(dl) and ocp.free_tf and any(
            all(q.kind != "tf" or q.value != b.value for q in work.breaks)
            for b in _delay_breaks(dl, sol.t0, sol.tf, ocp.tf_bounds[0], True) if b.kind == "tf")
        rec["delay_misalignment"] = math.inf if missing else misalign
        met = all(s.needs() <= tol for s in segs) and not missing and misalign <= tol
        if progress is not None:
            progress(f"mesh iteration {it + 1}/{max_iterations}: {len(segs)} segments, "
                     f"{sum(mesh.nodes)} nodes, max error {max(errs):.1e} (tolerance {tol:g}), "
                     f"{sol.status}")
        if not sol.success:
            history.append(MeshRecord(**rec))
            status = "solver failed"
            message = (f"IPOPT did not converge on mesh iteration {it} ({sum(mesh.nodes)} nodes): "
                       f"{sol.status}")
            break
        if met:
            history.append(MeshRecord(**rec))
            status, success = "mesh tolerance met", True
            message = (f"mesh tolerance {tol:g} met after {it + 1} iterations: "
                       f"{len(segs)} segments, {sum(mesh.nodes)} nodes, max error "
                       f"{max(errs):.2e}, max violation {worst_v.violation_rel:.2e} (rel)")
            break
        polys, lg0 = [], 0
        for k in range(len(segs)):
            polys.append(_SegPoly.build(sol, k, lg0))
            lg0 += polys[-1].N
        t0, tf = sol.t0, sol.tf
        new, action = _refine(work, ocp, segs, polys, tol, min_nodes, max_nodes_per_segment, sol)
        if dl and ocp.free_tf:
            # tf - k tau images (re-aligned to the new tf)
            _insert(new, [b for b in _delay_breaks(dl, t0, tf, ocp.tf_bounds[0], True)
                          if b.kind == "tf" and all(q.kind != "tf" or q.value != b.value
                                                    for q in new.breaks)], t0, tf)
        if dl:
            n_img = _close_under_delays(new, dl, t0, tf)
            if n_img:
                action = (action + "; " if action else "") + f"{n_img} delay images added"
        if not action and misalign > tol:
            action = f"delay breaks re-aligned to tf={tf:.10g}"
        elif missing:
            action = (action + "; " if action else "") + "tf - k tau breaks added"
        rec["action"] = action
        history.append(MeshRecord(**rec))
        new.normalise(t0, tf)
        if sum(new.nodes) > max_nodes:
            message = (f"mesh tolerance {tol:g} not met after {it + 1} iterations: the next mesh "
                       f"would have {sum(new.nodes)} > max_nodes={max_nodes} nodes (max error "
                       f"{max(errs):.2e}, max violation {worst_v.violation_rel:.2e} rel)")
            break
        if it == max_iterations - 1:
            message = (f"mesh tolerance {tol:g} not met after {it + 1} iterations "
                       f"(max_iterations): max error {max(errs):.2e}, max violation "
                       f"{worst_v.violation_rel:.2e} (rel)")
            break
        work = new
        guess = sol
    return AdaptiveResult(solution=sol, history=tuple(history), success=success, status=status,
                          message=message, tolerance=tol, segments=tuple(segs))

