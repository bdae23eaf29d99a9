"""Dive configuration: :class:`DiveBounds`, :class:`DiveConfig`, :class:`ReplayThresholds` and their
TOML/dict readers.

Angles are radians inside. In a dict or TOML file every angle key ends in ``_deg`` and every
angular-rate key in ``_degps`` (``[bounds]`` table); the bare radian name is refused with the
suggested key, so ``delta_N_max = 1.34`` can never silently mean 76.8 degrees. Booleans are never
numbers. Every field's unit, default and allowed range is in the field's metadata, checked here
and written to ``docs/config.md`` by :func:`reference_markdown` (a test keeps the file in step).
All bound choices and their reasons are in ``docs/reproduction.md``; the measured envelope of
what solves is in ``docs/config.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from .. import _validate as V
from .. import fields as F
from ..vehicle import DEFAULT, VehicleParams

__all__ = ["DiveBounds", "DiveConfig", "ReplayThresholds", "config_from_dict", "load_config",
           "MAX_NODES", "MAX_SAMPLES", "MAX_DEPTH_M", "MIN_DEPTH_M", "WALL_TIME_DEFAULT_S",
           "mesh_estimate", "reference_markdown", "check_trim", "check_ipopt_options"]

_DEG = math.pi / 180.0
_FORMULATIONS = ("rate", "box")
_CAVITIES = ("delayed", "quasi-steady")
_GUESSES = ("glide", "straight")
_MESHES = ("paper", "segments", "auto")
# the NLP backends of the engine (supercav.tdgpm.solver.BACKENDS; not imported here, so that
# reading a config does not load CasADi; tests/tdgpm/test_backend_edges.py keeps them equal)
_BACKENDS = ("ipopt", "fatrop")

# Largest LG node count of one stage. Measured with the kernel engine on the 2-core machine (the
# default dive with --nodes 5,N: build + both solves, CPU seconds on one core, peak RSS of the
# process; the paper-mode stages are one global segment, so the coupling grows like N^2):
#   N = 20: 0.8 s, 0.12 GB; N = 40: 2.7 s; N = 60: 7.7 s, 0.21 GB; N = 80: 15 s, 0.29 GB;
#   N = 120: 47 s, 0.51 GB
# i.e. ~7.7 s (N/60)^2.6 and ~0.21 GB (N/60)^1.3 (N = 200: ~4 min, ~1 GB). Beyond 120 (under a
# minute) the CLI refuses with the estimate. (The SX engine before it: N = 40 took 14 s to build
# and 0.85 GB, 5,40 ~50 s in all, N = 200 ~18 GB; issue 8 saw 24 GB and a kernel kill.)
MAX_NODES = 120
# Largest number of samples of the delay window (each is one past(s) per node: build time grows
# about linearly with it; 12 is the paper's choice, 24 doubles the build).
MAX_SAMPLES = 24
# Depth change range the default bounds solve (docs/config.md, measured envelope).
MIN_DEPTH_M = 1.0
MAX_DEPTH_M = 100.0
# Default IPOPT wall-clock limit per solve stage [s] (ipopt.max_wall_time): a default dive stage
# solves in < 1 s, 5,40 in ~50 s; a runaway solve ends with status Maximum_WallTime_Exceeded.
WALL_TIME_DEFAULT_S = 120.0


def mesh_estimate(nodes: int, samples: int = 12) -> tuple[float, float]:
    """Estimated (build + solve seconds, peak memory GB) of a dive whose largest stage has
    ``nodes`` LG nodes: the power laws fitted to the measurements above (MAX_NODES), scaled
    linearly with ``samples``."""
    s = samples / 12.0
    return 7.7 * (nodes / 60.0) ** 2.6 * s, 0.21 * (nodes / 60.0) ** 1.3 * max(s, 1.0)


#: the one metadata helper of every settings field (supercav.fields.setting)
_spec = F.setting


def _check_field(obj: Any, f, prefix: str = "") -> None:
    """Check and normalise one field of ``obj`` (supercav.fields.check_value)."""
    v = F.check_value(f, getattr(obj, f.name), prefix + f.name)
    object.__setattr__(obj, f.name, v)


@dataclass(frozen=True)
class DiveBounds:
    """Box bounds of the dive (the paper's X_min, X_max, u_min, u_max, not given there).

    Every bound is symmetric about zero and in SI units / radians; docs/reproduction.md gives the
    reason for each default and the sensitivity of the optimal time to it.
    """

    # |delta_N|, |delta_F|: the one bound fitted to the paper (docs/reproduction.md): 1.34 deg
    # minimises the largest error over the four published numbers (2.29 s, 193.8 m, 3.27 s, 276 m)
    delta_N_max: float = _spec(1.34 * _DEG, "rad", 0.0, 10 * _DEG, lo_open=True,
                               doc="|delta_N|, cavitator deflection (fitted to the paper)")
    delta_F_max: float = _spec(1.34 * _DEG, "rad", 0.0, 10 * _DEG, lo_open=True,
                               doc="|delta_F|, fin deflection (fitted to the paper)")
    rate_N_max: float = _spec(10.0 * _DEG, "rad/s", 0.0, 180 * _DEG, lo_open=True,
                              doc="|d delta_N/dt| (rate formulation)")
    rate_F_max: float = _spec(10.0 * _DEG, "rad/s", 0.0, 180 * _DEG, lo_open=True,
                              doc="|d delta_F/dt| (rate formulation)")
    alpha_max: float = _spec(1.0 * _DEG, "rad", 0.0, 10 * _DEG, lo_open=True,
                             doc="|theta - Theta|, keeps the tail near the cavity wall")
    omega_max: float = _spec(20.0 * _DEG, "rad/s", 0.0, 180 * _DEG, lo_open=True,
                             doc="|omega|, pitch rate")
    pitch_max: float = _spec(20.0 * _DEG, "rad", 0.0, 45 * _DEG, lo_open=True,
                             doc="|theta| and |Theta|")
    speed_min: float = _spec(60.0, "m/s", 0.0, 300.0, lo_open=True,
                             doc="V lower bound (keeps 2L/V and sigma meaningful)")
    speed_max: float = _spec(110.0, "m/s", 0.0, 300.0, lo_open=True, doc="V upper bound")
    tf_min: float = _spec(0.2, "s", 0.0, 100.0, lo_open=True, doc="final-time lower bound")
    tf_max: float = _spec(20.0, "s", 0.0, 100.0, lo_open=True, doc="final-time upper bound")

    def __post_init__(self):
        F.check(self, "bounds.")
        if self.speed_min >= self.speed_max:
            raise ValueError(f"bounds.speed_min: must be < speed_max = {self.speed_max:g} m/s "
                             f"(got {self.speed_min:g})")
        if self.tf_min > self.tf_max:  # equal: a fixed final time (a manoeuvre spec's phase)
            raise ValueError(f"bounds.tf_min: must be <= tf_max = {self.tf_max:g} s "
                             f"(got {self.tf_min:g})")


@dataclass(frozen=True)
class ReplayThresholds:
    """Largest forward-replay miss at t_f for which a converged dive is called "optimal"
    (issue 8; the paper's accuracy bars). Field names carry their units."""

    depth_m: float = _spec(0.1, "m", 0.0, 100.0, lo_open=True,
                           doc="|y_sim(tf) - y(tf)|, replay depth miss")
    pitch_deg: float = _spec(0.2, "deg", 0.0, 90.0, lo_open=True,
                             doc="|theta_sim(tf) - theta(tf)|, replay pitch miss")
    speed_rel: float = _spec(0.005, "-", 0.0, 1.0, lo_open=True,
                             doc="|V_sim(tf) - V(tf)| / V(tf), relative replay speed miss")
    # s: the replay of a 100 m dive takes ~20 s on the loaded 2-core machine; a replay that
    # cannot finish (a given past that contradicts its own speed ran > 15 min) stops here
    max_wall_s: float = _spec(300.0, "s", 0.0, 3600.0, lo_open=True,
                              doc="wall-clock limit of the forward replay check; past it the "
                                  "status is 'unverified' with the limit named")

    def __post_init__(self):
        F.check(self, "acceptance.")

    def as_dict(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def _opt(default, unit, lo=None, hi=None, lo_open=False, doc=""):
    return _spec(default, unit, lo, hi, lo_open=lo_open, doc=doc, optional=True, kind="real")


def _ipopt_table(value: Any, name: str, current: Any) -> tuple[tuple[str, Any], ...]:
    """The [ipopt] table of a file merged over the current options (names without the
    ``ipopt.`` prefix in the file)."""
    if not isinstance(value, dict):
        raise ValueError(f"{name}: must be a table of IPOPT options (got {V.show(value)})")
    merged = dict(current)
    merged.update({(k if "." in k else f"ipopt.{k}"): v for k, v in value.items()})
    return tuple(merged.items())


@dataclass(frozen=True)
class DiveConfig:
    """Everything that defines one dive. Angles in radians, SI units."""

    depth: float = _spec(10.0, "m", MIN_DEPTH_M, MAX_DEPTH_M,
                         doc="depth change (paper section 4: 10 m and 20 m)")
    y0: float = _spec(-10.0, "m", -1.0e4, 1.0e4, doc="initial height (paper section 4: -10 m)")
    speed: float = _spec(85.0, "m/s", 0.0, 300.0, lo_open=True,
                         doc="initial (trim) speed (paper section 4); its trim deflections "
                             "must lie inside the deflection bounds")
    nodes: tuple[int, ...] = _spec((5, 20), "-", 2, MAX_NODES,
                                   doc="LG nodes of each solve stage, each warm-started from the "
                                       "previous (paper section 4: N = 5 then N = 20); mesh "
                                       "'segments' / 'auto' use nodes[0] for the first stage "
                                       "only")
    samples: int = _spec(12, "-", 3, MAX_SAMPLES,
                         doc="samples of the delay window [t - 2L/V, t] (paper section 3.2)")
    formulation: str = _spec("rate", "", choices=_FORMULATIONS,
                             doc="'rate': deflections are states, their rates the "
                                             "controls; 'box': deflections are the controls")
    cavity: str = _spec("delayed", "", choices=_CAVITIES,
                        doc="'delayed' (Logvinovich, with memory) or "
                                           "'quasi-steady' (no memory)")
    # m, smoothing width of max(0, .) inside the optimiser, one per stage (the last repeats):
    # 1 mm makes the rough stage robust from the plain guess; the final 0.3 mm keeps the smooth
    # clips' bias on the fin and planing forces small (1 mm alone: 0.11 m replay miss at 20 m,
    # docs/reproduction.md section 4; 0.1 mm from the start fails at some depths)
    contact_width: float | tuple[float, ...] = _spec(
        (1.0e-3, 3.0e-4), "m", 0.0, 0.01, lo_open=True, scalar=True,
        doc="smoothing width of the contact clips, one per stage (the last repeats)")
    final_speed: float | None = _opt(None, "m/s", 0.0, 300.0, lo_open=True,
                                     doc="V(tf); unset leaves it free; inside the speed bounds")
    bounds: DiveBounds = _spec(default_factory=DiveBounds, cls=DiveBounds,
                               doc="the [bounds] table")
    params: VehicleParams = _spec(DEFAULT, cls=VehicleParams, in_file=False,
                                  doc="the vehicle (--vehicle FILE.toml, not this file)")
    tf_guess: float | None = _opt(None, "s", 0.0, 100.0, lo_open=True,
                                  doc="final-time guess; unset: the plain rule of initial_guess()")
    # "glide": straight glide with its path angle (default); "straight": the literal straight
    # line between the end states, made usable by a quasi-steady-cavity warm-up solve
    guess: str = _spec("glide", "", choices=_GUESSES,
                       doc="'glide' (straight glide with its path angle) or "
                                        "'straight' (the state-space line, via a quasi-steady "
                                        "warm-up solve)")
    mesh: str = _spec("segments", "", choices=_MESHES,
                      doc="'paper': the stages of `nodes` (one global segment each, paper sec. "
                          "4; the bounds held at the nodes only); 'segments': `nodes[0]`, then "
                          "8 x 5 nodes with every bound held between the nodes too; "
                          "'auto': the first stage, then the hp-adaptive mesh to "
                          "`tolerance` with the state bounds, alpha and the deflection rates also "
                          "held between the nodes")
    tolerance: float = _spec(5.0e-3, "-", 0.0, 0.1, lo_open=True,
                             doc="mesh = 'auto': relative error per segment and relative "
                                 "between-node bound violation to reach")
    jit: bool = _spec(False, "", choices=(False, True),
                      doc="true: compiled kernels (C by the system compiler, cached under "
                          "~/.cache/supercav/kernels; the first use compiles for ~20 s; "
                          "docs/tdgpm.md); false: the environment variable SUPERCAV_JIT decides "
                          "(default off)")
    backend: str = _spec("ipopt", "", choices=_BACKENDS,
                         doc="NLP solver of every stage: 'ipopt' (the reference) or 'fatrop' "
                             "(the stage-structured layout of docs/tdgpm.md); where it cannot "
                             "take a stage's NLP or does not converge, the stage is solved by "
                             "IPOPT and result.json says so under each stage's "
                             "'backend_used' and 'fallback'")
    ipopt_options: tuple[tuple[str, Any], ...] = _spec((), key="ipopt", kind="raw",
                                                       parse=_ipopt_table,
                                                       doc="the [ipopt] table")
    acceptance: ReplayThresholds = _spec(default_factory=ReplayThresholds, cls=ReplayThresholds,
                                         doc="the [acceptance] table")

    def __post_init__(self):
        nodes = self.nodes
        if isinstance(nodes, (list, tuple)):
            for n in nodes:
                if isinstance(n, int) and not isinstance(n, bool) and n > MAX_NODES:
                    t, gb = mesh_estimate(n, self.samples if isinstance(self.samples, int)
                                          else 12)
                    raise ValueError(
                        f"nodes: must each be in [2, {MAX_NODES}] (got {n}): a stage of {n} "
                        f"nodes would take about {t:.0f} s and {gb:.1f} GB to build and solve "
                        f"(measured growth ~N^2.6 in time, ~N^1.3 in memory; "
                        f"supercav.manoeuvres.config.MAX_NODES)")
        F.check(self)
        if not isinstance(self.contact_width, tuple):
            object.__setattr__(self, "contact_width", (self.contact_width,))
        b = self.bounds
        if self.final_speed is not None and not b.speed_min <= self.final_speed <= b.speed_max:
            raise ValueError(f"final_speed: must be in [bounds.speed_min, bounds.speed_max] = "
                             f"[{b.speed_min:g}, {b.speed_max:g}] m/s (got {self.final_speed:g})")
        if not b.speed_min <= self.speed <= b.speed_max:
            raise ValueError(f"speed: must be in [bounds.speed_min, bounds.speed_max] = "
                             f"[{b.speed_min:g}, {b.speed_max:g}] m/s (got {self.speed:g})")
        if b.tf_min == b.tf_max:
            raise ValueError(f"bounds.tf_min: equal to bounds.tf_max ({b.tf_min:g} s) fixes the "
                             f"final time, but the dive minimises it (a fixed final time needs a "
                             f"manoeuvre spec with another objective, docs/manoeuvres.md)")
        if self.tf_guess is not None and not b.tf_min <= self.tf_guess <= b.tf_max:
            raise ValueError(f"tf_guess: must be in [bounds.tf_min, bounds.tf_max] = "
                             f"[{b.tf_min:g}, {b.tf_max:g}] s (got {self.tf_guess:g})")
        object.__setattr__(self, "ipopt_options", _ipopt_options(self.ipopt_options))

    def stage_width(self, k: int) -> float:
        """Contact smoothing width [m] of solve stage k (the last given width repeats)."""
        return self.contact_width[min(k, len(self.contact_width) - 1)]

    @property
    def n_states(self) -> int:
        return 8 if self.formulation == "rate" else 6


_FIELDS = {f.name: f for f in fields(DiveConfig)}


# IPOPT options a file or a caller may set: numerical ones only (tolerances, limits, barrier,
# line search, scaling, warm start, linear-solver numerics). Options that name a file to write
# or read (output_file, option_file_name, the derivative-test and HSL library paths) and the
# print options are refused: they write outside --out, read any file or flood the terminal
# (print_level = 12 printed 54 MB for one small dive); print_level itself is accepted in 0-5,
# IPOPT's iteration table, for anyone who wants to watch the solve.
IPOPT_ALLOWED = frozenset("""
    tol max_iter max_wall_time max_cpu_time dual_inf_tol constr_viol_tol compl_inf_tol
    acceptable_tol acceptable_iter acceptable_dual_inf_tol acceptable_constr_viol_tol
    acceptable_compl_inf_tol acceptable_obj_change_tol diverging_iterates_tol s_max
    mu_strategy mu_oracle mu_init mu_min mu_max mu_target mu_linear_decrease_factor
    mu_superlinear_decrease_power adaptive_mu_globalization barrier_tol_factor
    bound_push bound_frac slack_bound_push slack_bound_frac bound_relax_factor
    honor_original_bounds bound_mult_init_val bound_mult_init_method constr_mult_init_max
    nlp_scaling_method nlp_scaling_max_gradient nlp_scaling_min_value obj_scaling_factor
    hessian_approximation limited_memory_max_history limited_memory_update_type
    hessian_constant jac_c_constant jac_d_constant fixed_variable_treatment
    line_search_method alpha_for_y recalc_y recalc_y_feas_tol max_soc corrector_type
    accept_every_trial_step accept_after_max_steps watchdog_shortened_iter_trigger
    watchdog_trial_iter_max tiny_step_tol tiny_step_y_tol nu_init theta_max_fact
    theta_min_fact kappa_d expect_infeasible_problem start_with_resto
    required_infeasibility_reduction max_resto_iter evaluate_orig_obj_at_resto_trial
    warm_start_init_point warm_start_bound_push warm_start_bound_frac
    warm_start_slack_bound_push warm_start_slack_bound_frac warm_start_mult_bound_push
    linear_solver mumps_pivtol mumps_pivtolmax mumps_mem_percent mumps_permuting_scaling
    mumps_pivot_order mumps_scaling linear_system_scaling neg_curv_test_tol
    perturb_always_cd max_hessian_perturbation min_hessian_perturbation print_level
""".split())
IPOPT_PRINT_LEVEL_MAX = 5


def _ipopt_options(options: Any) -> tuple[tuple[str, Any], ...]:
    """Sorted (name, value) pairs with ``ipopt.max_wall_time`` defaulted to WALL_TIME_DEFAULT_S.

    Names are ``ipopt.NAME`` with NAME in IPOPT_ALLOWED (numerical options only), values strings
    or finite numbers (never booleans: IPOPT has none). Whether IPOPT knows the value and type
    is checked by the CLI with a tiny solver build before solving (check_ipopt_options).
    """
    items = dict(options.items() if isinstance(options, dict) else options)
    for k, v in items.items():
        if not isinstance(k, str) or not k:
            raise ValueError(f"ipopt option names must be strings, got {k!r}")
        name = k.removeprefix("ipopt.")
        if not k.startswith("ipopt.") or name not in IPOPT_ALLOWED:
            raise ValueError(
                f"ipopt.{name} is not an accepted IPOPT option: only numerical options are "
                "(tolerances, iteration and time limits, barrier, line search, scaling, warm "
                "start, linear solver; docs/config.md); options that write or read files or "
                "print are refused")
        if isinstance(v, bool) or not isinstance(v, (str, int, float)):
            raise ValueError(f"ipopt.{name} must be a string or a number, got {v!r}")
        if isinstance(v, float) and not math.isfinite(v):
            raise ValueError(f"ipopt.{name} must be finite, got {v!r}")
        if name == "print_level" and not (isinstance(v, int)
                                          and 0 <= v <= IPOPT_PRINT_LEVEL_MAX):
            raise ValueError(f"ipopt.print_level must be an integer in "
                             f"[0, {IPOPT_PRINT_LEVEL_MAX}], got {v!r}")
    items.setdefault("ipopt.max_wall_time", WALL_TIME_DEFAULT_S)
    return tuple(sorted(items.items()))


# ------------------------------------------------------------------------------------------
# dict / TOML readers
# ------------------------------------------------------------------------------------------
_EDGE = F.EDGE_UNITS
_edge_key = F.edge_key


def _read_table(cls, table: Any, prefix: str) -> dict[str, Any]:
    """Keyword arguments of ``cls`` from a file table (supercav.fields.read_kw; kept for the
    callers of the old name)."""
    return F.read_kw(cls, table, prefix)


def config_from_dict(data: dict, base: DiveConfig | None = None) -> DiveConfig:
    """A DiveConfig from a plain dict (e.g. parsed TOML), by the one settings reader
    (supercav.fields.read). Angle keys end in ``_deg`` (degrees) and angular rates in
    ``_degps`` (degrees per second) in the ``[bounds]`` table; the ``[acceptance]`` table sets
    the ReplayThresholds and ``[ipopt]`` the IPOPT options (names without the ``ipopt.``
    prefix). Unknown keys, bare radian keys, booleans for numbers and out-of-range values raise
    one ValueError ``key: ...`` naming the key."""
    return F.read(DiveConfig, data, "", base=DiveConfig() if base is None else base)


def load_config(path: str | Path, base: DiveConfig | None = None) -> DiveConfig:
    """Read a dive configuration TOML file (see ``config_from_dict``); errors as
    ``FILE: key: ...``."""
    return F.load(path, lambda t: config_from_dict(t, base), "config file")


def reference_markdown() -> str:
    """The generated key tables of docs/config.md (every settings object of the package;
    supercav.settings_reference)."""
    from ..settings_reference import reference_markdown as _ref

    return _ref()


# ------------------------------------------------------------------------------------------
# checks that need the vehicle's trim or IPOPT (run by the CLI before any solve)
# ------------------------------------------------------------------------------------------
# fraction of a deflection bound the trim must leave free: at 70 m/s the trim delta_N -1.308 deg
# leaves 0.032 deg of 1.34 (2.4 %) and the 20 m dive's plan (12.97 s, open-loop unstable) missed
# its replay by 0.125 m; at 72 m/s (0.104 deg, 7.8 %) it is optimal (measured, issue 18)
TRIM_AUTHORITY_MARGIN = 0.05


def check_trim(config: DiveConfig, trim_result: Any) -> None:
    """The dive starts and ends at trim: its deflections must lie inside the deflection bounds.
    ValueError naming the speed, the trim value and the bound otherwise."""
    if not getattr(trim_result, "success", True):
        raise ValueError(f"speed: the level trim at {config.speed:g} m/s did not converge "
                         f"(residual {getattr(trim_result, 'residual_max', float('nan')):.3g})")
    b = config.bounds
    for label, key, value, bound in (("delta_N", "delta_N_max_deg", trim_result.delta_N,
                                      b.delta_N_max),
                                     ("delta_F", "delta_F_max_deg", trim_result.delta_F,
                                      b.delta_F_max)):
        if abs(value) >= bound:
            raise ValueError(
                f"speed: the trim {label} {math.degrees(value):+.3g} deg at {config.speed:g} m/s "
                f"lies outside the +-{math.degrees(bound):.3g} deg bound bounds.{key} (the dive "
                f"starts and ends at trim): raise the speed or the bound")
        if abs(value) > (1.0 - TRIM_AUTHORITY_MARGIN) * bound:
            raise ValueError(
                f"speed: the trim {label} {math.degrees(value):+.3g} deg at {config.speed:g} m/s "
                f"leaves {math.degrees(bound - abs(value)):.3g} deg of the "
                f"+-{math.degrees(bound):.3g} deg bound bounds.{key} to manoeuvre with; at least "
                f"{100 * TRIM_AUTHORITY_MARGIN:g} % of it is needed (70 m/s, 2.4 %: the 20 m "
                "dive's plan missed its replay by 0.125 m): raise the speed or the bound")


def _hsl_available() -> bool:
    import ctypes.util

    return any(ctypes.util.find_library(n) for n in ("hsl", "coinhsl", "pardiso"))


def check_ipopt_options(options: Any) -> None:
    """Each IPOPT option's name, type and value checked by IPOPT itself on a one-variable
    problem (a few ms each). ValueError with one line naming the option otherwise."""
    import os
    import sys

    import casadi as ca

    x = ca.SX.sym("x")
    nlp = {"x": x, "f": (x - 1.0) ** 2}
    base = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False}
    for key, value in dict(options).items():
        if not key.startswith("ipopt."):
            raise ValueError(f"{key}: only IPOPT options (ipopt.NAME) are accepted")
        if key == "ipopt.linear_solver" and value != "mumps" and not _hsl_available():
            # IPOPT's failed attempt to load the HSL library crashes the process at exit
            raise ValueError(f"{key} = {value!r}: only 'mumps' is available in this IPOPT "
                             "build (no HSL/Pardiso library found)")
        # IPOPT prints its own complaint on stdout: silence the file descriptor meanwhile
        sys.stdout.flush()
        saved = os.dup(1)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        try:
            solver = ca.nlpsol("check", "ipopt", nlp, {**base, key: value})
            solver(x0=0.0)
            status = str(solver.stats().get("return_status", ""))
            problem = "not a valid value" if status in ("Invalid_Option", "Invalid_Problem_"
                                                        "Definition") else ""
        except RuntimeError as exc:
            lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
            last = next((ln.split(": ", 1)[-1] for ln in reversed(lines)
                         if "No such IPOPT option" in ln or "mismatch" in ln
                         or "Invalid options" in ln or "Unknown option" in ln), lines[-1])
            problem = {"type mismatch": "wrong type (a number where IPOPT wants text, or "
                                        "text for a number)",
                       "Invalid options were detected by Ipopt.": "not a valid value"}.get(
                last, last)
        finally:
            os.dup2(saved, 1)
            os.close(saved)
            os.close(devnull)
        if problem:
            raise ValueError(f"{key} = {value!r}: {problem}")


def update_reference(path: str | Path) -> bool:
    """Rewrite the generated section of docs/config.md (supercav.settings_reference); True if
    it changed."""
    from ..settings_reference import update_reference as _upd

    return _upd(path)


def committed_reference(path: str | Path) -> str:
    """The generated section as committed in ``path`` (for the drift test)."""
    from ..settings_reference import committed_reference as _com

    return _com(path)


if __name__ == "__main__":  # pragma: no cover
    import sys

    print("updated" if update_reference(sys.argv[1]) else "unchanged")
