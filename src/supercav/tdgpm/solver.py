"""The reusable solver: build a problem's NLP once (:class:`Solver`), solve it for many parameter
values and guesses with IPOPT, and package each result as a :class:`Solution`; :func:`solve` is
the one-call entry point."""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import replace

import casadi as ca
import numpy as np

from .guess import initial_guess
from .kernels import _notice, jit_enabled
from .problem import MultiPhaseProblem, OptimalControlProblem
from .sensitivity import Sensitivity, parametric_sensitivity
from .solution import PhasedSolution, Solution
from .stages import StructureError, stage_layout
from .transcription import Transcription
from .watchdog import TimeLimit, run_limited

__all__ = ["Solver", "solve_fixed", "initial_guess", "BACKENDS"]

BACKENDS = ("ipopt", "fatrop")
# FATROP's iteration cap when fatrop_options sets none: where it converges it needs 5-20
# iterations (the validation problems, the dive's coarse stage: 17); on the dive's 8 x 5 stage it
# ran 3001 iterations without converging (213 s at 71 ms each, measured 20 Dec 2026) before the
# stage fell back to IPOPT (37 iterations, 1 s)
FATROP_MAX_ITER = 50
# wall-clock limit of one FATROP solve (fatrop_options["max_wall_s"] sets another): FATROP has
# no time limit of its own and can hang in its restoration phase (watchdog.py); where it
# converges on our NLPs it takes well under a second of CPU, its 50 iterations on the dive's
# 8 x 5 stage ~4 s (a loaded machine stretches the wall clock: past the limit the solve falls
# back to IPOPT, as when FATROP does not converge)
FATROP_WALL_S = 10.0
# FATROP 1.1.8 does not converge on an NLP without any inequality (only equalities and fixed
# variables): the primal point is optimal after a step, the dual infeasibility stays (measured:
# a 6-variable two-stage problem converges in 6 iterations with one inactive bound and runs
# into its iteration cap without it; the LQ problems and delay problem B on every mesh tried).
# Such an NLP gets this bound, inactive, on every free variable of the (scaled, O(1)) staged
# layout; a solution with a variable beyond half of it is refused (the fallback says so)
FATROP_WIDE_BOUND = 1.0e4


def _has_inequality(lbv, ubv, lbs, ubs) -> bool:
    """Some variable bound or constraint row is an inequality with a finite side."""
    return bool(np.any((lbv < ubv) & (np.isfinite(lbv) | np.isfinite(ubv))) or
                np.any((lbs < ubs) & (np.isfinite(lbs) | np.isfinite(ubs))))


class _Ran:
    """The statistics of a solve that ran in a child process (what ``solver.stats()`` gives)."""

    def __init__(self, stats: dict):
        self._stats = stats

    def stats(self) -> dict:
        return self._stats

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
# a unique key per Solver for its once-said notices (id() is reused after a solver is collected)
_SOLVER_IDS = itertools.count()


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
    rate between the nodes); ``bound_states=(i, j, ...)`` bounds the Bernstein coefficients of
    those states' segment polynomials (linear rows in the points), so their bounds hold
    everywhere in every segment, exactly and conservatively (docs/tdgpm.md).
    ``jit``: compiled kernels (C, cached on disk; docs/tdgpm.md); None: the environment variable
    SUPERCAV_JIT (default off). ``backend``: "ipopt" (default) or "fatrop" (the stage layout of
    :mod:`supercav.tdgpm.stages` solved by CasADi's FATROP plugin, ``fatrop_options`` passed to
    it; where the NLP does not take the structure, or a FATROP solve does not converge, IPOPT,
    said once on stderr: ``fallback_reason``, ``stats["backend"]``, ``stats["fatrop_fallback"]``).
    """

    def __init__(self, problem, mesh=20, *, guess=None, options: dict | None = None,
                 scaling: dict | None = None, margin: int = 1, parameters: dict | None = None,
                 bound_points: int = 0, bound_controls: bool = False,
                 bound_path: bool | int = False, jit: bool | None = None,
                 backend: str = "ipopt", fatrop_options: dict | None = None,
                 bound_states=()):
        if not isinstance(problem, (OptimalControlProblem, MultiPhaseProblem)):
            raise ValueError("ocp must be an OptimalControlProblem or a MultiPhaseProblem")
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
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
        self.backend = backend
        self.fatrop_options = dict(fatrop_options or {})
        # why the fatrop backend fell back to IPOPT (None: it did not, or it was not asked for)
        self.fallback_reason: str | None = None
        self._uid = next(_SOLVER_IDS)
        self.rebuilds = 0
        tic = time.perf_counter()
        self.transcription = tr = Transcription(problem, mesh, scaling, bound_points,
                                                bound_controls, bound_path, bound_states)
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
        self._fatrop = None
        if self.backend == "fatrop" and self.fallback_reason is None:
            self._setup_fatrop()
        self._build_cpu = time.process_time() - cpu0  # CPU s of the last (re)build

    # ------------------------------------------------------------------------------- fatrop
    def _fall_back(self, why: str) -> None:
        """Use IPOPT from now on, and say why (once per process and reason, on stderr)."""
        self._fatrop = None
        self.fallback_reason = why
        _notice(f"fatrop:{why}", f"backend fatrop cannot take this NLP ({why}); solving with "
                                 f"IPOPT")

    def _setup_fatrop(self) -> None:
        """The stage layout of the NLP (stages.py) and CasADi's FATROP instance on it."""
        tr = self.transcription
        try:
            lay = stage_layout(tr)
        except StructureError as err:
            self._fall_back(str(err))
            return
        v = ca.MX.sym("v", lay.n_v)
        p = ca.MX.sym("p", self.ocp.n_parameters)
        lam_f = ca.MX.sym("lam_f")
        lam_s = ca.MX.sym("lam_g", lay.perm.size)
        rows = lay.row_perm.tolist()
        inv = np.empty(lay.perm.size, dtype=np.int64)
        inv[lay.row_perm] = np.arange(lay.perm.size)
        A = lay.nlp
        g_s = A.g(v, p)[rows]
        gj, J = A.jac_g(v, p)
        J_s = J[rows, :]
        lam_o = lam_s[inv.tolist()]
        Hu = A.hess_lag(v, p, lam_f, lam_o)
        H = Hu + Hu.T - ca.diag(ca.diag(Hu))
        grad = A.grad_f(v, p)[1]
        grad_l = lam_f * grad + ca.mtimes(J.T, lam_o)
        derivs = {
            "nlp_grad_f": ca.Function("nlp_grad_f", [v, p], [grad], ["x", "p"], ["grad_f_x"]),
            "nlp_jac_g": ca.Function("nlp_jac_g", [v, p], [gj[rows], J_s], ["x", "p"],
                                 ["g", "jac_g_x"]),
            "nlp_hess_l": ca.Function("nlp_hess_l", [v, p, lam_f, lam_s], [grad_l, H],
                                    ["x", "p", "lam_f", "lam_g"],
                                    ["grad_gamma_x", "hess_gamma_x_x"]),
            # what nlpsol reads after a solve (the multipliers of the parameters are not used)
            "nlp_grad": ca.Function("nlp_grad", [v, p, lam_f, lam_s],
                                    [A.f(v, p), g_s, grad_l, ca.MX.zeros(p.numel())],
                                    ["x", "p", "lam_f", "lam_g"],
                                    ["f", "g", "grad_gamma_x", "grad_gamma_p"])}
        fopts = {"print_level": 0, "tol": float(self.options.get("ipopt.tol", 1e-8)),
                 "max_iter": min(int(self.options.get("ipopt.max_iter", 3000)),
                                 FATROP_MAX_ITER)}
        fopts.update(self.fatrop_options)
        self._fatrop_wall_s = float(fopts.pop("max_wall_s", FATROP_WALL_S))
        opts = {"structure_detection": "manual", "N": lay.N, "nx": lay.nx, "nu": lay.nu,
                "ng": lay.ng, "fatrop": fopts, "print_time": False, "calc_lam_p": False,
                "cache": derivs}
        try:
            fsol = ca.nlpsol("tdgpm_fatrop", "fatrop", {"x": v, "p": p, "f": A.f(v, p),
                                                        "g": g_s}, opts)
        except RuntimeError as err:
            self._fall_back(str(err).strip().splitlines()[-1][:200])
            return
        self._fatrop = (lay, fsol)

    def _run(self, args: dict, warm: bool, run_options):
        """One NLP solve from ``args`` (nlpsol's inputs in the original layout): FATROP on the
        stage layout when it is set up, else IPOPT. (result in the original layout, the solver
        whose ``stats()`` describe it)."""
        if self._fatrop is not None:
            lay, fsol = self._fatrop
            lbv, ubv = lay.bounds_v(args["lbx"], args["ubx"])
            lbs, ubs = lay.g_bounds(args["lbg"], args["ubg"])
            wide = None
            if not _has_inequality(lbv, ubv, lbs, ubs):
                wide = np.isinf(lbv) & np.isinf(ubv)
                lbv = np.where(wide, -FATROP_WIDE_BOUND, lbv)
                ubv = np.where(wide, FATROP_WIDE_BOUND, ubv)
            try:
                # in a child process with a wall-clock limit: FATROP can hang in its
                # restoration phase (watchdog.py)
                r, st, cpu = run_limited(fsol, {"x0": lay.to_v(np.asarray(args["x0"],
                                                                          dtype=float)),
                                                "p": args["p"], "lbx": lbv, "ubx": ubv,
                                                "lbg": lbs, "ubg": ubs}, self._fatrop_wall_s)
            except TimeLimit as err:
                self._fall_back(f"FATROP {err}")
                self._last_run = {"backend": "ipopt", "fatrop_fallback": self.fallback_reason}
                solver = self._nlpsol(warm, run_options)
                return solver(**args), solver
            except RuntimeError as err:
                self._fall_back(str(err).strip().splitlines()[-1][:200])
            else:
                st = dict(st, fatrop_cpu_s=cpu)
                if st.get("success") and wide is not None and np.any(
                        np.abs(np.asarray(r["x"])[wide]) > 0.5 * FATROP_WIDE_BOUND):
                    st["success"] = False
                    st["refused"] = (f"FATROP's solution puts a variable beyond half of the "
                                     f"inactive bound {FATROP_WIDE_BOUND:g} it was given")
                if st.get("success"):
                    vv = np.array(r["x"]).ravel()
                    lam_s = np.array(r["lam_g"]).ravel()
                    lam_g = np.zeros(self.transcription.n_g)
                    orig = lay.perm >= 0
                    lam_g[lay.perm[orig]] = lam_s[orig]
                    self._last_run = {"backend": "fatrop",
                                      "fatrop_return_status": st.get("return_status")}
                    return ({"x": vv[lay.home], "f": float(r["f"][0]), "lam_g": lam_g,
                             "lam_x": np.array(r["lam_x"]).ravel()[lay.home]}, _Ran(st))
                # not converged: this solve again with IPOPT, from the same point, said once;
                # the solver's later solves go to IPOPT directly (fallback_reason)
                why = st.get("refused") or (
                    f"FATROP did not converge (return flag {st.get('return_status')} after "
                    f"{st.get('iter_count')} iterations)")
                _notice(f"fatrop-run:{self._uid}", f"{why}; this solve falls back to IPOPT, "
                                                  f"and so do this solver's next ones")
                self._fatrop = None
                self.fallback_reason = why
                self._last_run = {"backend": "ipopt", "fatrop_fallback": why,
                                  "fatrop_cpu_s": cpu,
                                  "fatrop_iterations": int(st.get("iter_count", -1)),
                                  "fatrop_time": float(st.get("fatrop", {}).get("time_total",
                                                                                 math.nan))}
                solver = self._nlpsol(warm, run_options)
                return solver(**args), solver
        self._last_run = {"backend": "ipopt"}
        if self.fallback_reason is not None:
            self._last_run["fatrop_fallback"] = self.fallback_reason
        solver = self._nlpsol(warm, run_options)
        return solver(**args), solver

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

    # ------------------------------------------------------------------------------ public API
    def owns(self, solution) -> bool:
        """True if ``solution`` is a solution of this solver's current NLP (its windows held), so
        that :meth:`solve` warm-starts from its primal-dual point."""
        extra = getattr(solution, "_extra", None)
        return (isinstance(extra, dict) and extra.get("solver") is self
                and extra.get("windows") == self.transcription.windows)

    def bounds(self, parameters: dict | None = None):
        """(lbw, ubw, lbg, ubg) of the scaled NLP at the parameter values."""
        lbw, ubw, lbg, ubg, _bds = self.transcription.bounds(
            self.ocp.parameter_values(parameters))
        return lbw, ubw, lbg, ubg

    def guess_point(self, guess, parameters: dict | None = None):
        """(T, X, U) physical on this solver's points from ``guess`` (as for :meth:`solve`), with
        the bounds at the parameter values."""
        tr = self.transcription
        bds = tr.phase_bounds(self.ocp.parameter_values(parameters))
        return initial_guess(tr, guess, bds)

    def pack(self, guess, parameters: dict | None = None, check: bool = True) -> np.ndarray:
        """The scaled NLP vector of ``guess`` (lifted delayed values consistent with it)."""
        tr = self.transcription
        pvec = self.ocp.parameter_values(parameters)
        T, X, U = initial_guess(tr, guess, tr.phase_bounds(pvec))
        return tr.pack(T, X, U, pvec, check=check)

    def with_primal(self, solution, guess, parameters: dict | None = None):
        """``solution`` (of this solver) with its primal point replaced by ``guess`` packed on
        this NLP and its multipliers kept: a warm start of :meth:`solve` from a shifted plan
        (the guidance's receding horizon). ValueError if ``solution`` is not this solver's or the
        guess cannot be packed."""
        if getattr(solution, "solver", None) is not self:
            raise ValueError("with_primal: the solution is not one of this solver's")
        w0 = self.pack(guess, parameters, check=False)
        return replace(solution, _extra={**solution._extra, "w": np.asarray(w0, dtype=float)})

    def sensitivity(self, solution, names=None) -> Sensitivity:
        """d(objective)/d(parameter) and d(solution)/d(parameter) at ``solution`` (an optimum of
        this solver) for the runtime parameters ``names`` (default all; the bounds a problem
        gives as callables of p are included through them), from the KKT system of the NLP
        (:mod:`supercav.tdgpm.sensitivity`). ValueError when the solution is not this solver's,
        did not converge or its KKT matrix is singular."""
        return parametric_sensitivity(self, solution, names)

    def rti(self, parameters: dict | None = None, guess=None,
            deadline_cpu_s: float | None = None):
        """One real-time iteration (one exact-Hessian SQP step, :mod:`supercav.tdgpm.rti`) from
        ``guess`` (a Solution of this solver, e.g. the previous step or a
        :meth:`with_primal` shift of it) for ``parameters``: a Solution at the new point,
        ``stats["rti"]`` its :class:`~supercav.tdgpm.rti.RTIStats` (KKT residual, CPU time).
        The :class:`~supercav.tdgpm.rti.RealTimeIteration` is made once (``rti_engine``)."""
        return self.rti_engine.step(parameters, guess, deadline_cpu_s=deadline_cpu_s)

    @property
    def rti_engine(self):
        """This solver's :class:`~supercav.tdgpm.rti.RealTimeIteration` (made on first use)."""
        if getattr(self, "_rti", None) is None:
            from .rti import RealTimeIteration
            self._rti = RealTimeIteration(self)
        return self._rti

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
        if warm and self.owns(guess):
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
            res, solver = self._run(args, lam is not None, run_options)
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
        stats.update(self._last_run)
        if stats["backend"] == "fatrop":  # IPOPT's names for the statuses callers test
            stats["return_status"] = "Solve_Succeeded" if stats.get("success") else \
                f"FATROP_{stats.get('fatrop_return_status')}"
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
        message = f"{stats.get('backend', 'ipopt').upper()}: " \
                  f"{stats.get('return_status', 'unknown')} after " \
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


def solve_fixed(ocp, mesh=20, guess=None, options: dict | None = None,
                scaling: dict | None = None, parameters: dict | None = None,
                bound_points: int = 0, bound_controls: bool = False, bound_path: bool = False,
                jit: bool | None = None, backend: str = "ipopt", bound_states=()):
    """One solve on a fixed mesh (a :class:`Solver` built and solved once; ``timings["build"]``
    includes its build time); :func:`supercav.tdgpm.solve` with a mesh that is not "auto"."""
    solver = Solver(ocp, mesh, guess=guess, options=options, scaling=scaling,
                    parameters=parameters, bound_points=bound_points,
                    bound_controls=bound_controls, bound_path=bound_path, jit=jit,
                    backend=backend, bound_states=bound_states)
    sol = solver.solve(parameters=parameters, guess=guess)
    sol.timings["build"] = solver.build_time + sol.timings["build"]
    return sol
