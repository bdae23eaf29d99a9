"""The one tracer of a problem's functions: :class:`Trace` calls the user's dynamics, running
cost, path constraints, histories and terminal cost once on SX symbols (``past(s)`` recorded by
:func:`recording_past`) and keeps the result on the problem object (:func:`trace_of`), shared by
the transcription's kernels, every solver of the problem and the adaptive loop's numerical
evaluation (``adaptive.ProblemEvaluator``)."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from .problem import OptimalControlProblem, ParameterValues, same_call

__all__ = ["Trace", "trace_of", "as_column", "recording_past"]


def as_column(v, n: int, name: str) -> ca.SX:
    """Convert a list / array / CasADi value to an SX column of n entries (ValueError otherwise)."""
    if isinstance(v, (ca.SX, ca.DM, ca.MX)):
        if isinstance(v, ca.MX):
            raise ValueError(f"{name} returned an MX expression; use SX-compatible operations")
        col = ca.SX(v)
        if col.numel() != n:
            raise ValueError(f"{name} must return {n} values, got {col.numel()}")
        return ca.reshape(col, n, 1)
    if isinstance(v, np.ndarray):
        v = v.ravel().tolist()
    elif not isinstance(v, (list, tuple)):
        v = [v]
    if len(v) != n:
        raise ValueError(f"{name} must return {n} values, got {len(v)}")
    if n == 0:
        return ca.SX(0, 1)
    return ca.vertcat(*[ca.SX(e) if not isinstance(e, ca.SX) else e for e in v])


def recording_past(n: int, m: int):
    """(past, calls): a ``past(s)`` / ``past.control(s)`` accessor for tracing a problem's
    functions on SX symbols. Each call returns a fresh SX symbol (n state or m control entries)
    and appends (s, symbol, is_control) to ``calls``; ValueError for an MX or non-scalar s and for
    ``past.control`` without controls."""
    calls: list[tuple[ca.SX, ca.SX, bool]] = []

    def lookup(sv, control):
        if isinstance(sv, ca.MX):
            raise ValueError("past(s): s must be a float or an SX expression, not MX")
        if control and m == 0:
            raise ValueError("past.control(s) called but n_controls = 0")
        sv = ca.SX(sv)
        if sv.numel() != 1:
            raise ValueError(f"past(s): s must be a scalar, got {sv.numel()} entries")
        z = same_call(calls, sv, bool(control))
        if z is not None:  # the same delayed value asked for again: one symbol
            return z
        z = ca.SX.sym(f"zp{len(calls)}", m if control else n)
        calls.append((sv, z, bool(control)))
        return z

    def past(sv):
        return lookup(sv, False)

    past.control = lambda sv: lookup(sv, True)
    return past, calls


class Trace:
    """The user's functions traced once on SX symbols: node Function (t, x, u, z, p) ->
    (f, L, path, S), the lifted delayed entries (kind, rows) and the history Functions."""

    def __init__(self, ocp: OptimalControlProblem):
        n, m, q = ocp.n_states, ocp.n_controls, ocp.n_path
        pre = getattr(ocp, "_pretrace", None)
        if pre is not None and _pretrace_usable(pre, m):
            # the problem's own size checks already traced the user's functions: reuse that trace
            tp, xp, up = pre["t"], pre["x"], pre["u"]
            psym = ca.vertcat(*pre["p"]) if pre["p"] else ca.SX.sym("p", 0)
            pmap = ParameterValues(ocp.param_names, list(pre["p"]))
            calls = [(ca.SX(sv), z, ctl) for sv, z, ctl in pre["calls"]]
            f = as_column(pre["dynamics"], n, "dynamics")
            L = (as_column(pre["running_cost"], 1, "running_cost")
                 if ocp.running_cost is not None else ca.SX(0))
            g = (as_column(pre["path_constraints"], q, "path_constraints")
                 if q else ca.SX(0, 1))
        else:
            tp, xp, up = ca.SX.sym("t"), ca.SX.sym("x", n), ca.SX.sym("u", m)
            psym = ca.SX.sym("p", ocp.n_parameters)
            pmap = ParameterValues(ocp.param_names, [psym[k] for k in range(ocp.n_parameters)])
            past, calls = recording_past(n, m)
            f = as_column(ocp.call("dynamics", tp, xp, up, past, p=pmap), n, "dynamics")
            L = (as_column(ocp.call("running_cost", tp, xp, up, p=pmap), 1, "running_cost")
                 if ocp.running_cost is not None else ca.SX(0))
            g = (as_column(ocp.call_path(tp, xp, up, past, p=pmap), q,
                           "path_constraints") if q else ca.SX(0, 1))
        self.n_calls = len(calls)
        # every call's delay t - s (lifted or not), for the constant-delay detection of the
        # adaptive mesh (:meth:`constant_delays`)
        zc = ca.vertcat(*[z for _s, z, _c in calls]) if calls else ca.SX(0, 1)
        dl = ca.vertcat(*[tp - ca.SX(sv) for sv, _z, _c in calls]) if calls else ca.SX(0, 1)
        free = ca.vertcat(tp, xp, up, zc)
        self._delay_fn = ca.Function("tdgpm_delays", [free, psym], [dl, ca.jacobian(dl, free)])
        self._n_free = int(free.numel())
        # a delayed value is lifted if an output or another delayed time (nested) reads it
        outs = ca.vertcat(f, L, g, *[ca.SX(sv) for sv, _z, _c in calls])
        lifted, zu, s_used = [], [], []
        for sv, z, ctl in calls:
            rows = [r for r in range(z.numel()) if ca.depends_on(outs, z[r])]
            if rows:
                lifted.append((ctl, tuple(rows)))
                zu += [z[r] for r in rows]
                s_used.append(sv)
        self.lifted = tuple(lifted)
        self.n_z = len(zu)
        zvec = ca.SX.sym("z", self.n_z)
        if zu:
            f, L, g, S = ca.substitute([f, L, g, ca.vertcat(*s_used)], [ca.vertcat(*zu)], [zvec])
        else:
            S = ca.SX(0, 1)
        self.node = ca.Function("tdgpm_node", [tp, xp, up, zvec, psym], [f, L, g, S])
        # the path constraints read delayed values (path_constraints(t, x, u, past)); a delayed
        # time that depends on another delayed value (nested delays) needs one pass per call
        self.path_past = bool(self.n_z and ca.depends_on(g, zvec))
        self.nested = bool(self.n_z and ca.depends_on(S, zvec))
        self.rows_x = tuple(sorted({r for c, rows in lifted if not c for r in rows}))
        self.rows_u = tuple(sorted({r for c, rows in lifted if c for r in rows}))
        # history Functions (s, p) -> value; None = the default (the initial state / control)
        sp = ca.SX.sym("s")
        self.hist_x = (ca.Function("tdgpm_hist", [sp, psym],
                                   [as_column(ocp.call("history", sp, p=pmap), n, "history(s)")])
                       if ocp.history is not None else None)
        self.hist_u = (ca.Function("tdgpm_uhist", [sp, psym],
                                   [as_column(ocp.call("control_history", sp, p=pmap), m,
                                              "control_history(s)")])
                       if ocp.control_history is not None else None)
        self.terminal = None
        if ocp.terminal_cost is not None:
            t0, tf = ca.SX.sym("t0"), ca.SX.sym("tf")
            x0, xf = ca.SX.sym("x0", n), ca.SX.sym("xf", n)
            val = as_column(ocp.call("terminal_cost", t0, x0, tf, xf, p=pmap), 1, "terminal_cost")
            self.terminal = ca.Function("tdgpm_terminal", [t0, x0, tf, xf, psym], [val])


def _pretrace_usable(pre: dict, m: int) -> bool:
    """The problem's size-check trace can stand for the transcription's: every past(s) call had
    a scalar SX-compatible s (else the fresh trace raises the proper error)."""
    for sv, _z, ctl in pre["calls"]:
        if isinstance(sv, ca.MX) or (ctl and m == 0):
            return False
        try:
            if ca.SX(sv).numel() != 1:
                return False
        except Exception:
            return False
    return True


def trace_of(ocp: OptimalControlProblem) -> Trace:
    """The problem's trace, made once per problem object and kept on it (every Solver of the same
    problem, e.g. the stages of a dive on different meshes, shares it)."""
    tr = getattr(ocp, "_tdgpm_trace", None)
    if tr is None:
        tr = Trace(ocp)
        object.__setattr__(ocp, "_tdgpm_trace", tr)
    return tr


def constant_delays(trace: Trace, pvec) -> tuple[float, ...]:
    """The constant delays tau of the problem's ``past(t - tau)`` calls (a number tau): calls
    whose t - s has a zero gradient in (t, x, u, the delayed values) and the same value at a few
    random points (SX does not simplify t - (t - 1) to 1); at the parameter vector ``pvec``."""
    fd = trace._delay_fn
    nf = trace._n_free
    pvec = np.asarray(pvec, dtype=float).ravel()
    v0 = np.array(fd(np.zeros(nf), pvec)[0], dtype=float).ravel()  # at t = 0: tau for t - tau
    rng = np.random.default_rng(0)
    samples = [fd(rng.uniform(-2.0, 2.0, nf), pvec) for _ in range(3)]
    out = set()
    for j, val in enumerate(v0):
        const = math.isfinite(val) and val > 0.0
        for v, dv in samples:
            const = const and bool(np.all(np.array(dv)[j] == 0.0)) and (
                abs(float(np.array(v).ravel()[j]) - val) <= 1e-12 * (1.0 + abs(val)))
        if const:
            out.add(float(f"{val:.12g}"))
    return tuple(sorted(out))
