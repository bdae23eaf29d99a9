"""The reusable solver: build a problem's NLP once (:class:`Solver`), solve it for many parameter
values and guesses with IPOPT, and package each result as a :class:`Solution`; :func:`solve` is
the one-call entry point."""

from __future__ import annotations

import math
import time
from dataclasses import replace

import casadi as ca
import numpy as np

from .kernels import jit_enabled
from .problem import MultiPhaseProblem, OptimalControlProblem
from .solution import PhasedSolution, Solution
from .transcription import TIME_GAP, Transcription

__all__ = ["solve", "Solver", "initial_guess"]

_DEFAULT_OPTIONS = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",  # suppress the IPOPT banner
    "print_time": False,
    # the multipliers of the parameters are not used: skip the reverse-mode gradient of the whole
    # NLP that nlpsol otherwise builds at start-up and evaluates after every solve (and that the
    # compiled kernels could not provide)
    "calc_lam_p": False,
    "no_nlp_grad": True,
}
# MUMPS fill-reducing ordering when the user sets none: AMD (0) for small NLPs, METIS (5) for large
# ones, instead of IPOPT's automatic choice (7). Measured on the dive (benchmarks/README.md): the
# paper's N = 20 segment (578 variables) warm re-solve 64 ms AMD / 94 ms METIS / 113 ms auto;
# 16 x 5 nodes (2378 variables) 78 / 60 / 126 ms per iteration; same iterates.
_ORDERING_SWITCH = 1500  # NLP variables; ours, from the two measurements above


def _mid(lo: float, hi: float, fallback: float = 0.0) -> float:
    if math.isfinite(lo) and math.isfinite(hi):
        return 0.5 * (lo + hi)
    if math.isfinite(lo):
        return lo
    if math.isfinite(hi):
        return hi
    return fallback


def _default_guess(tr: Transcription, bds):
    """Boundary times mid-bounds (increasing), states on straight lines between the boundary
    values given by the phases' initial/final states (interpolated in time where a boundary has
    none, else mid-bounds or 0), controls mid-bounds or 0."""
    n, m, P = tr.n, tr.m, tr.n_phases
    tb = tr._time_bounds(bds)
    T = np.array([_mid(lo, hi, math.nan) for lo, hi in tb])
    if math.isnan(T[0]):
        T[0] = 0.0
    for k in range(1, P + 1):
        if math.isnan(T[k]) or T[k] <= T[k - 1]:
            T[k] = T[k - 1] + 1.0
    V = np.full((n, P + 1), math.nan)  # state values at the boundaries
    for k in range(P + 1):
        for i in range(n):
            given = []
            if k < P:
                a = bds[k].x0[i]
                if math.isfinite(a[0]) or math.isfinite(a[1]):
                    given.append(_mid(*a))
            if k > 0:
                b = bds[k - 1].xf[i]
                if math.isfinite(b[0]) or math.isfinite(b[1]):
                    given.append(_mid(*b))
            if given:
                V[i, k] = float(np.mean(given))
    for i in range(n):
        ok = ~np.isnan(V[i])
        if ok.any():
            V[i] = np.interp(T, T[ok], V[i, ok])
        else:
            V[i] = _mid(*bds[0].x[i])
    t_all, _ = tr.point_times(T)
    X = np.column_stack([V[:, 0]] * t_all.size)
    for k in range(P):
        first, last, _lg = tr.phase_points(k)
        tt = t_all[first:last + 1]
        frac = (tt - T[k]) / (T[k + 1] - T[k])
        X[:, first:last + 1] = V[:, k:k + 1] + (V[:, k + 1] - V[:, k])[:, None] * frac[None, :]
    U = np.zeros((m, tr.n_lg))
    for i in range(tr.n_lg):
        ub = bds[tr.node_phase[i]].u
        U[:, i] = [_mid(*ub[j]) for j in range(m)]
    return T, X, U


def _eval_guess_fn(f, t, k, name):
    vals = np.array([np.asarray(f(ti), dtype=float).ravel() for ti in t])
    if vals.ndim != 2 or vals.shape[1] != k:
        raise ValueError(f"guess['{name}'](t) must return {k} values, got shape {vals.shape[1:]}")
    return vals


def _clip_times(T, tb, gap: float = 0.0):
    """The guess's phase boundary times clipped into their bounds. A phase of zero length (or
    one that ends up to 1e-6 (relative) before it starts: a converged solution may honour the
    duration row only to IPOPT's constraint tolerance, and a phase the optimiser shrank to its
    minimum lands there) is widened to ``gap`` if the bounds allow; anything else that does not
    increase is a ValueError."""
    T = np.array([float(np.clip(v, lo, hi)) for v, (lo, hi) in zip(T, tb, strict=True)])
    for k in range(1, T.size):
        if T[k] <= T[k - 1]:
            if T[k - 1] - T[k] <= 1e-6 * max(1.0, abs(T[k - 1])) and \
                    T[k - 1] + gap <= tb[k][1] and gap > 0.0:
                T[k] = T[k - 1] + gap
                continue
            raise ValueError(f"guess: boundary times must increase, got {T.tolist()}")
    return T


def initial_guess(tr: Transcription, guess, bds=None):
    """(T, X n x points, U m x M) in physical units from ``guess`` (see :func:`solve`) with the
    phases' bounds ``bds`` (default: at the problem's default parameters). T are the phase
    boundary times ([t0, tf] for one phase)."""
    n, m = tr.n, tr.m
    if bds is None:
        bds = [q.bounds_at() for q in tr.phases]
    elif not isinstance(bds, (list, tuple)):
        bds = [bds]
    tb = tr._time_bounds(bds)
    gap = 2 * TIME_GAP * tr.st  # twice the duration row's minimum (transcription.TIME_GAP)
    T, X, U = _default_guess(tr, bds)
    if guess is None:
        return T, X, U
    if isinstance(guess, (Solution, PhasedSolution)):
        if guess.n_states != n or guess.n_controls != m:
            raise ValueError(f"guess: Solution has {guess.n_states} states / {guess.n_controls} "
                             f"controls, problem has {n} / {m}")
        gT = guess.boundary_times
        if gT.size == T.size:
            T = _clip_times(gT, tb, gap)
        else:  # another number of phases: stretch the guess over [t0, tf]
            T = _clip_times(np.linspace(gT[0], gT[-1], T.size), tb, gap)
        t_all, t_lg = tr.point_times(T)
        X = guess.state(np.clip(t_all, gT[0], gT[-1])).T
        X[:, 0] = guess.initial_state
        if math.isclose(T[-1], gT[-1]):
            X[:, -1] = guess.final_state
        if m:
            U = guess.control(np.clip(t_lg, gT[0], gT[-1])).T
    elif isinstance(guess, dict):
        unknown = set(guess) - {"t", "x", "u", "t0", "tf", "T"}
        if unknown:
            raise ValueError(f"guess: unknown keys {sorted(unknown)}; allowed t, x, u, t0, tf, T")
        if "T" in guess:
            gT = np.asarray(guess["T"], dtype=float).ravel()
            if gT.size != T.size:
                raise ValueError(f"guess['T'] must have {T.size} boundary times, got {gT.size}")
            T = _clip_times(gT, tb, gap)
        if "t0" in guess:
            T[0] = float(np.clip(float(guess["t0"]), *tb[0]))
        if "tf" in guess:
            T[-1] = float(np.clip(float(guess["tf"]), *tb[-1]))
        t_all, t_lg = tr.point_times(T)
        tg = None
        if "t" in guess:
            tg = np.asarray(guess["t"], dtype=float).ravel()
            if tg.size < 1 or np.any(np.diff(tg) < 0):
                raise ValueError("guess['t'] must be a non-empty non-decreasing array")
        for key, k, tq in (("x", n, t_all), ("u", m, t_lg)):
            if key not in guess or (key == "u" and m == 0):
                continue
            v = guess[key]
            if callable(v):
                vals = _eval_guess_fn(v, tq, k, key)
            else:
                if tg is None:
                    raise ValueError(f"guess['{key}'] given as an array needs guess['t']")
                arr = np.asarray(v, dtype=float)
                if arr.ndim == 1 and k == 1:
                    arr = arr[:, None]
                if arr.shape != (tg.size, k):
                    raise ValueError(f"guess['{key}'] must have shape ({tg.size}, {k}), "
                                     f"got {arr.shape}")
                vals = np.column_stack([np.interp(tq, tg, arr[:, j]) for j in range(k)])
            if key == "x":
                X = vals.T
            else:
                U = vals.T
    else:
        raise ValueError("guess must be None, a Solution or a dict {'t', 'x', 'u'} "
                         "(arrays or callables of t)")
    return T, X, U


def _costates(tr: Transcription, lam_g: np.ndarray):
    """GPM covector mapping (Benson et al. 2006, Garg et al. 2010).

    CasADi's Lagrangian is J + lam_g^T g, so with defects g = D X - h f the multipliers are
    Lambda = -lambda-scaled; lambda_i = -(Lambda_i / w_i + Lambda_f), lambda(t0) from the initial
    defect: -(Lambda_f - sum_i D_i0 Lambda_i). Scaling: Lambda_phys = S_J * mu / S_x.
    """
    n = tr.n
    scale = tr.sj / tr.sx
    lam_pts = np.zeros((tr.n_points, n))
    lam_lg = np.zeros((tr.n_lg, n))
    lam_t0 = None
    blocks = zip(tr.segs, tr.point_index(), tr.defect_rows, tr.quad_rows, strict=True)
    for s, (_start, nodes, end, lgi), drows, qrows in blocks:
        Lam = lam_g[drows] * scale[None, :]  # (N, n)
        Lf = lam_g[qrows] * scale
        # the NLP uses (eq. 16 - sum_k w_k eq. 15_k); back to the multipliers of eq. 15 / 16
        Lam = Lam - s.w[:, None] * Lf[None, :]
        li = -(Lam / s.w[:, None] + Lf[None, :])
        lam_lg[lgi] = li
        lam_pts[nodes] = li
        lam_pts[end] = -Lf
        if lam_t0 is None:
            lam_t0 = -(Lf - s.D[:, 0] @ Lam)
    lam_pts[0] = lam_t0
    return lam_pts, lam_lg, lam_t0, lam_pts[-1].copy()


_WARM_OPTIONS = {  # IPOPT warm start from a previous primal-dual point of the same NLP
    "ipopt.warm_start_init_point": "yes",
    "ipopt.warm_start_bound_push": 1e-9,
    "ipopt.warm_start_bound_frac": 1e-9,
    "ipopt.warm_start_slack_bound_frac": 1e-9,
    "ipopt.warm_start_slack_bound_push": 1e-9,
    "ipopt.warm_start_mult_bound_push": 1e-9,
    "ipopt.mu_init": 1e-7,  # measured on the dive re-solves: 1e-4 16, 1e-5 13, 1e-7 4-7 iterations
    # a warm start that needs more is no warm start: stop and say so (measured on the dive: a
    # 10 m -> 5 m warm start went to restoration for 782 iterations, 28 s; +-2 m take 4-5, a
    # 10 m jump to 20 m 31)
    "ipopt.max_iter": 40,
}


class Solver:
    """A problem's NLP built once; :meth:`solve` re-solves it for new parameter values and guesses
    with no symbolic work.

    ``Solver(problem, mesh)`` traces the problem's callables once, builds the kernels and their
    derivative Functions and the IPOPT instance (``build_time`` seconds); ``problem`` is an
    :class:`OptimalControlProblem` or a :class:`MultiPhaseProblem` (then ``mesh`` is one mesh per
    phase and the result a :class:`PhasedSolution`). ``solve(parameters=..., guess=...,
    warm=True)`` evaluates the bounds at the parameter values, packs the guess and runs IPOPT; a
    guess that is a solution of this solver warm-starts from its primal and dual values (IPOPT's
    warm-start options). Delayed values are looked up in per-node windows of segments chosen from
    the build guess (``margin`` extra segments); when a guess or a solution puts a delayed time
    outside its window, the NLP is rebuilt with wider windows (counted in ``rebuilds`` and in the
    solution's ``timings["build"]``) -- never silently wrong. ``bound_points`` > 0 also imposes
    the state bounds at that many equally spaced points inside every segment (linear rows on the
    state polynomial), so the bounds hold between the nodes too; ``bound_path`` the path
    constraints at those points as well (an integer: at that many points per segment instead,
    e.g. fewer for path constraints that read the past); ``bound_controls`` bounds the
    Bernstein coefficients of each segment's control interpolant, so the control bounds hold
    everywhere in the segment (for a state driven by its rate, x' = u, this bounds the flown
    rate between the nodes).
    ``jit``: compiled kernels (C, cached on disk; docs/tdgpm.md); None: the environment variable
    SUPERCAV_JIT (default off).
    """

    def __init__(self, problem, mesh=20, *, guess=None, options: dict | None = None,
                 scaling: dict | None = None, margin: int = 1, parameters: dict | None = None,
                 bound_points: int = 0, bound_controls: bool = False,
                 bound_path: bool | int = False, jit: bool | None = None):
        if not isinstance(problem, (OptimalControlProblem, MultiPhaseProblem)):
            raise ValueError("ocp must be an OptimalControlProblem or a MultiPhaseProblem")
        if isinstance(margin, bool) or not isinstance(margin, int) or margin < 0:
            raise ValueError(f"margin must be an integer >= 0, got {margin!r}")
        opts = dict(_DEFAULT_OPTIONS)
        if options:
            if not isinstance(options, dict):
                raise ValueError("options must be a dict of nlpsol/IPOPT options")
            opts.update(options)
        self.problem = problem
        self.multi = isinstance(problem, MultiPhaseProblem)
        self.ocp = problem.phases[0] if self.multi else problem
        self.options = opts
        self.margin = margin
        self.rebuilds = 0
        tic = time.perf_counter()
        self.transcription = tr = Transcription(problem, mesh, scaling, bound_points,
                                                       bound_controls, bound_path)
        self.jit = tr.jit = jit_enabled(jit)
        self.mesh = tr.mesh
        opts.setdefault("ipopt.mumps_pivot_order", 0 if tr.n_w <= _ORDERING_SWITCH else 5)
        windows = None
        if tr.has_delays:
            pvec = self.ocp.parameter_values(parameters)
            T, X, U = initial_guess(tr, guess, tr.phase_bounds(pvec))
            Z = tr.lifted_values(T, X, U, pvec)
            windows = tr.windows_for(T, X, U, Z, pvec, margin)
        self._build(windows)
        self.build_time = time.perf_counter() - tic

    # ------------------------------------------------------------------------------------ build
    def _build(self, windows):
        cpu0 = time.process_time()
        tr = self.transcription
        nlp = tr.build(windows)
        w = ca.MX.sym("w", tr.n_w)
        p = ca.MX.sym("p", self.ocp.n_parameters)
        self._nlp = {"x": w, "p": p, "f": nlp.f(w, p), "g": nlp.g(w, p)}
        self._derivs = {"grad_f": nlp.grad_f, "jac_g": nlp.jac_g, "hess_lag": nlp.hess_lag}
        self._solvers: dict[tuple, ca.Function] = {}
        self._build_cpu = time.process_time() - cpu0  # CPU s of the last (re)build

    def _nlpsol(self, warm: bool, extra: dict | None = None) -> ca.Function:
        key = (warm, tuple(sorted((extra or {}).items())))
        if key not in self._solvers:
            opts = dict(self.options)
            opts.update(extra or {})
            if warm:
                for k, v in _WARM_OPTIONS.items():
                    opts.setdefault(k, v)
            opts.update(self._derivs)
            self._solvers[key] = ca.nlpsol("tdgpm", "ipopt", self._nlp, opts)
        return self._solvers[key]

    def _widen(self, needed) -> float:
        """Rebuild with windows covering both the current and the ``needed`` ones."""
        tr = self.transcription
        cur = tr.windows
        new = tuple(tuple(range(min(a[0], b[0]), a[-1] + 1)) for a, b in zip(cur, needed,
                                                                              strict=True))
        if new == cur:
            return 0.0
        tic = time.perf_counter()
        self._build(new)
        self.rebuilds += 1
        return time.perf_counter() - tic

    # ------------------------------------------------------------------------------------ solve
    def solve(self, parameters: dict | None = None, guess=None, warm: bool = True,
              options: dict | None = None):
        """Solve for ``parameters`` (a dict name -> value updating the defaults) from ``guess``
        (None, a :class:`Solution` / :class:`PhasedSolution` or a dict, as for :func:`solve`).
        ``options``: IPOPT options for this call only (e.g. ``{"ipopt.max_iter": 20}``; one IPOPT
        instance per distinct set, made once, no symbolic work). A CPU cap
        (``ipopt.max_cpu_time``, here or in the solver's options) bounds the whole call: when a
        solution's delayed times leave their windows, the NLP is widened and solved again only
        while enough of the cap is left for that (the CPU time of the last build + 10 ms), and
        that run gets what is left, in whole 10 ms; otherwise the status is
        ``Delayed_Time_Outside_Window``. Never raises for
        non-convergence: check ``success`` / ``status``."""
        if options is not None and not isinstance(options, dict):
            raise ValueError("options must be a dict of nlpsol/IPOPT options")
        cpu0 = time.process_time()
        # a CPU cap (IPOPT's max_cpu_time) bounds the whole call: the window widening and every
        # IPOPT run after it share what is left of it
        budget = (options or {}).get("ipopt.max_cpu_time", self.options.get("ipopt.max_cpu_time"))

        def cap_left() -> float:  # CPU s of the cap left now (budget is not None)
            return float(budget) - (time.process_time() - cpu0)

        def capped(left: float) -> dict:  # this call's options with the cap at ``left`` s
            return {**(options or {}), "ipopt.max_cpu_time": left}

        tr = self.transcription
        pvec = self.ocp.parameter_values(parameters)
        lbw, ubw, lbg, ubg, bds = tr.bounds(pvec)
        t_build = 0.0
        extra = getattr(guess, "_extra", None)
        lam = None
        if (warm and isinstance(extra, dict) and extra.get("solver") is self
                and extra.get("windows") == tr.windows):
            # a solution of this NLP (its windows held): start from its primal-dual point
            w0 = np.array(extra["w"], dtype=float)
            lam = (np.array(extra["lam_x"]), np.array(extra["lam_g"]))
        else:
            T, X, U = initial_guess(tr, guess, bds)
            Z = tr.lifted_values(T, X, U, pvec)  # checks the guess
            if tr.has_delays:
                needed = tr.windows_for(T, X, U, Z, pvec, self.margin)
                if not all(set(nw) <= set(cw) for nw, cw in zip(needed, tr.windows,
                                                                 strict=True)):
                    t_build += self._widen(needed)
                    lbw, ubw, lbg, ubg, bds = tr.bounds(pvec)
            w0 = tr.pack(T, X, U, pvec, Z=Z)
        w0 = np.clip(w0, lbw, ubw)
        tic = time.perf_counter()
        rounds = 0
        run_options = options
        if budget is not None and t_build > 0.0:  # the guess's widening spent part of the cap
            run_options = capped(max(math.floor(cap_left() * 100) / 100, 0.01))
        spent = False  # the CPU cap ran out before a widened NLP could be solved again
        while True:
            args = {"x0": w0, "p": pvec, "lbx": lbw, "ubx": ubw, "lbg": lbg, "ubg": ubg}
            if lam is not None:
                args["lam_x0"], args["lam_g0"] = lam
            solver = self._nlpsol(lam is not None, run_options)
            res = solver(**args)
            wv = np.array(res["x"]).ravel()
            T, X, U = tr.unpack(wv)
            Zs = tr.unpack_z(wv)
            windows_ok = tr.windows_hold(T, X, U, Zs, pvec, tr.windows)
            if windows_ok or rounds >= 3:
                break
            # a delayed time left its window: widen from the solution and solve again from it
            # (with a CPU cap: only while some of it is left, the run after the rebuild gets
            # the rest)
            if budget is not None and cap_left() < self._build_cpu + 0.01:
                # not enough left for a rebuild and a run
                spent = True
                break
            rounds += 1
            t_part = time.perf_counter()
            t_build += self._widen(tr.windows_for(T, X, U, Zs, pvec, self.margin))
            tic += time.perf_counter() - t_part
            lbw, ubw, lbg, ubg, bds = tr.bounds(pvec)
            w0 = np.clip(wv, lbw, ubw)
            lam = None
            if budget is not None:
                # what is left of the cap, in whole 10 ms (a bounded number of IPOPT instances)
                left = math.floor(cap_left() * 100) / 100
                if left < 0.01:
                    spent = True
                    break
                run_options = capped(left)
        t_solve = time.perf_counter() - tic
        stats = dict(solver.stats())
        status = str(stats.get("return_status", "unknown"))
        success = bool(stats.get("success", False)) and windows_ok
        if not windows_ok:
            status = "Delayed_Time_Outside_Window"
            if spent:
                stats["cpu_budget_spent"] = True
        lam_g = np.array(res["lam_g"]).ravel()
        return self._solution(res, wv, lam_g, stats, status, success, pvec, t_build, t_solve)

    def _solution(self, res, wv, lam_g, stats, status, success, pvec, t_build, t_solve):
        tr = self.transcription
        T, X, U = tr.unpack(wv)
        t_all, t_lg = tr.point_times(T)
        lam_pts, lam_lg, _l0, _lf = _costates(tr, lam_g)
        idx = tr.point_index()
        edges = tr.seg_edges(T)
        message = f"IPOPT: {stats.get('return_status', 'unknown')} after " \
                  f"{stats.get('iter_count', -1)} iterations"
        if status == "Delayed_Time_Outside_Window":
            message += ("; a delayed time lies outside its window of segments and the CPU cap "
                        "was spent before the widened NLP was solved"
                        if stats.get("cpu_budget_spent") else
                        "; a delayed time lies outside its window of segments after 3 rebuilds")
        params = dict(zip(self.ocp.param_names, (float(v) for v in pvec), strict=True))
        objective = float(res["f"]) * tr.sj
        extra = {"n_past_calls": tr.n_past_calls, "nlp_size": (tr.n_w, tr.n_g),
                 "solver": self, "windows": tr.windows, "w": wv,
                 "lam_x": np.array(res["lam_x"]).ravel(), "lam_g": lam_g, "parameters": params}
        timings = {"build": t_build, "solve": t_solve}
        phases = []
        for k in range(tr.n_phases):
            first, last, lg = tr.phase_points(k)
            ks = tr.phase_segments[k]
            segments = []
            for j in ks:
                s, (a, b), (start, nodes, _end, lgi) = tr.segs[j], edges[j], idx[j]
                coef = s.C @ X[:, [start, *nodes]].T
                segments.append((a, b, coef, s.tau, U[:, lgi].T))
            pts = list(range(first, last + 1))
            lg_cols = [c for j in ks for c in idx[j][1]]
            phases.append(Solution.make(
                success=success, status=status, message=message,
                objective=objective if tr.n_phases == 1 else math.nan,
                t0=float(T[k]), tf=float(T[k + 1]),
                t=t_all[pts], x=X[:, pts].T, u=U[:, lg].T, t_lg=t_lg[lg], x_lg=X[:, lg_cols].T,
                costate=lam_pts[pts], costate_lg=lam_lg[lg], costate_t0=lam_pts[first],
                costate_tf=lam_pts[last], initial_state=X[:, first], final_state=X[:, last],
                mesh=tr.meshes[k], iterations=int(stats.get("iter_count", -1)),
                timings=timings, stats=stats,
                breaks=np.array([edges[ks[0]][0]] + [edges[j][1] for j in ks], dtype=float),
                _segments=tuple(segments), _extra=extra))
        if not self.multi:
            return phases[0]
        return PhasedSolution(phases=tuple(phases), success=success, status=status,
                              message=message, objective=objective,
                              iterations=int(stats.get("iter_count", -1)), timings=timings,
                              stats=stats, _extra=extra)


def solve(ocp, mesh=20, guess=None, options: dict | None = None,
          scaling: dict | None = None, parameters: dict | None = None,
          tolerance: float | None = None, bound_points: int = 0, bound_controls: bool = False,
          bound_path: bool = False, jit: bool | None = None, **adaptive):
    """Solve ``ocp`` by the (time-delay) Gauss pseudospectral method with IPOPT (one call: builds
    a :class:`Solver` and solves once; ``timings["build"]`` is its build time).

    Parameters
    ----------
    ocp : an :class:`OptimalControlProblem`, or a :class:`MultiPhaseProblem` (then ``mesh`` is a
        list of meshes, one per phase, and the result a :class:`PhasedSolution`).
    mesh : :class:`Mesh`, an int N (one segment with N LG nodes), or ``"auto"``: hp-adaptive mesh
        refinement to ``tolerance`` (default 1e-6; docs/adaptive.md); extra keyword arguments go
        to :func:`supercav.tdgpm.adaptive.adaptive_solve`. The result is the last mesh's
        Solution with ``mesh_history`` (one record per iteration) and ``max_violation_rel``;
        ``success`` only when IPOPT converged AND the mesh tolerance was met (else the status
        is ``Mesh_Tolerance_Not_Met``).
    guess : None (straight line / mid-bounds), a previous :class:`Solution` (any mesh; its
        polynomials and tf are used), or a dict with ``"t"`` (array) and ``"x"``/``"u"`` arrays of
        shape (len(t), n) / (len(t), m), or callables of t; optional ``"t0"``, ``"tf"``.
    options : nlpsol/IPOPT options overriding the defaults (e.g. ``{"ipopt.max_iter": 50}``).
    scaling : optional dict with ``state`` (n), ``control`` (m), ``time``, ``objective`` scales
        (x_phys = scale * x_nlp); defaults from the problem's bounds and boundary values.
    parameters : values of the problem's runtime parameters (defaults from the problem).
    bound_points : state bounds also at this many equally spaced points inside every segment.
    bound_controls : the control bounds on the Bernstein coefficients of the control
        interpolant of every segment (so they hold everywhere in it) instead of at the nodes.
    bound_path : the path constraints also at the ``bound_points`` interior points (an
        integer >= 1: at that many equally spaced points per segment).
    jit : compiled kernels (see :class:`Solver`; None: SUPERCAV_JIT, default off); with
        ``mesh="auto"`` every mesh iteration's solver.

    Never raises for non-convergence: check ``Solution.success`` / ``status``.
    """
    if isinstance(mesh, str):
        if mesh != "auto":
            raise ValueError(f"mesh must be a Mesh, an int N >= 1 or 'auto', got {mesh!r}")
        from .adaptive import adaptive_solve

        res = adaptive_solve(ocp, tolerance=1e-6 if tolerance is None else tolerance,
                             guess=guess, options=options, scaling=scaling,
                             parameters=parameters, bound_points=bound_points,
                             bound_controls=bound_controls, bound_path=bound_path, jit=jit,
                             **adaptive)
        sol = res.solution
        status = sol.status if res.success or not sol.success else "Mesh_Tolerance_Not_Met"
        return replace(sol, success=bool(res.success), status=status,
                       message=f"{sol.message}; {res.message}", mesh_history=res.history,
                       max_violation_rel=float(res.max_violation_rel))
    if adaptive or tolerance is not None:
        raise ValueError("tolerance and adaptive options need mesh='auto'")
    solver = Solver(ocp, mesh, guess=guess, options=options, scaling=scaling,
                    parameters=parameters, bound_points=bound_points,
                    bound_controls=bound_controls, bound_path=bound_path, jit=jit)
    sol = solver.solve(parameters=parameters, guess=guess)
    sol.timings["build"] = solver.build_time + sol.timings["build"]
    return sol
