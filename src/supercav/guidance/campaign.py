"""Monte Carlo campaigns of the closed loop (docs/guidance.md "Monte Carlo campaigns").

A campaign is a base dive and guidance configuration plus the distributions of a
``[monte_carlo]`` table; run ``i`` draws its mismatch, offsets and force pulse from
``numpy.random.default_rng([seed, i])`` (independent of the number of runs, of the order they
run in and of the worker: a rerun or a resumed campaign draws the same values), flies the loop
(:func:`~supercav.guidance.loop.run_guidance`) and becomes one row. The runs go to a Dask cluster
(a local one of ``workers`` processes, or an existing scheduler); each finished run is written as
its own Parquet part, atomically (temporary file, fsync, rename), so a killed campaign resumes
without losing or duplicating a run. ``summary.json``: the count of runs per status, the success
rate with its Clopper-Pearson 95 % interval (``scipy.stats.beta``) and error percentiles.

Spec (TOML)::

    [dive]              # depth [m], speed [m/s]
    depth = 20.0
    [guidance]          # GuidanceConfig keys (and its [mismatch], [offset], [[disturbance]])
    period = 0.05
    [monte_carlo]
    runs = 300
    seed = 1
    [monte_carlo.mismatch]   # relative, uniform in +-value (or a table {low, high})
    mass = 0.05
    [monte_carlo.offset]     # depth [m], pitch [deg], speed [m/s]: uniform in +-value
    depth = 0.3
    [monte_carlo.noise]      # standard deviations: depth_m, speed_mps, angle_deg, rate_degps
    depth_m = 0.001
    [monte_carlo.pulse]      # a vertical force pulse in a fraction of the runs
    probability = 0.3
    force_y_N = 200.0
    duration_s = 0.2
    window_s = [0.5, 2.5]    # its start, uniform in this window [s]
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
import time
import uuid
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .. import fields as F
from .config import (
    OFFSET_KEYS,
    ForcePulse,
    GuidanceConfig,
    read_campaign_file,
)

__all__ = ["CampaignSpec", "campaign_spec_from_dict", "load_campaign", "dive_campaign",
           "spec_campaign",
           "draw", "run_one", "run_campaign", "read_campaign", "summarise",
           "clopper_pearson", "campaign_figures", "ISSUE_DISTRIBUTIONS"]

NOISE_KEYS = {"depth_m": "noise_depth_m", "speed_mps": "noise_speed_mps",
              "angle_deg": "noise_angle_deg", "rate_degps": "noise_rate_degps"}
PULSE_KEYS = ("probability", "force_y_N", "duration_s", "window_s")

#: the issue's acceptance distributions (issue 21): uniform mass +-5 %, inertia, sigma,
#: cavitator drag, fin lift +-10 %; depth +-0.3 m, pitch +-0.3 deg; the documented noise; a
#: 200 N vertical pulse of 0.2 s at a random time in 30 % of the runs
ISSUE_DISTRIBUTIONS = {
    "mismatch": {"mass": 0.05, "inertia": 0.10, "sigma": 0.10, "cavitator_drag": 0.10,
                 "fin_lift": 0.10},
    "offset": {"depth": 0.3, "pitch": 0.3},
    "noise": {"depth_m": 0.001, "speed_mps": 0.01, "angle_deg": 0.01, "rate_degps": 0.05},
    "pulse": {"probability": 0.3, "force_y_N": 200.0, "duration_s": 0.2,
              "window_s": [0.5, 2.5]},
}


@dataclass(frozen=True)
class CampaignSpec:
    """A campaign: the dive (``depth``, ``speed``), the base guidance configuration, the number
    of runs, the seed, and the distributions (``mismatch``: key -> (low, high) relative;
    ``offset``: key -> (low, high) in the key's unit; ``noise``: GuidanceConfig noise field ->
    std; ``pulse``: probability, force_y_N, duration_s, window_s)."""

    depth: float = 20.0
    speed: float | None = None
    guidance: GuidanceConfig = field(default_factory=GuidanceConfig)
    runs: int = 20
    seed: int = 1
    mismatch: tuple = ()
    offset: tuple = ()
    noise: tuple = ()
    pulse: tuple = ()
    # the TOML text of a single-phase manoeuvre spec flown instead of the dive ("": the dive of
    # ``depth`` / ``speed``; ``supercav guide SPEC.toml --monte-carlo N`` with a manoeuvre spec)
    manoeuvre: str = ""

    def as_dict(self) -> dict:
        """A plain, JSON-able description (the campaign file and the workers' input)."""
        from dataclasses import asdict

        g = asdict(self.guidance)
        return {"depth": self.depth, "speed": self.speed, "guidance": g, "runs": self.runs,
                "seed": self.seed, "mismatch": [list(m) for m in self.mismatch],
                "offset": [list(m) for m in self.offset], "noise": [list(m) for m in self.noise],
                "pulse": [list(m) if isinstance(m, tuple) else m for m in self.pulse],
                **({"manoeuvre": self.manoeuvre} if self.manoeuvre else {})}

    def key(self) -> str:
        """A hash of everything but the number of runs (what a resumed campaign must match)."""
        d = self.as_dict()
        d.pop("runs")
        return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]


def campaign_spec_from_dict(data: dict) -> CampaignSpec:
    """A CampaignSpec from a parsed TOML (module docstring), read by the one settings reader
    (guidance.config.CampaignFile); ValueError ``key: ...`` naming the field. The draws keep
    the order of the file's keys."""
    f = read_campaign_file(data)
    mc = data.get("monte_carlo", {})
    m = f.monte_carlo
    mism = tuple((k, *getattr(m.mismatch, k)) for k in mc.get("mismatch", {}))
    off = tuple((k, *getattr(m.offset, k)) for k in mc.get("offset", {}))
    noise = tuple((k, getattr(m.noise, k)) for k in mc.get("noise", {}))
    pulse: tuple = ()
    if m.pulse is not None:
        p = m.pulse
        pulse = (("probability", p.probability), ("force_y_N", p.force_y_N),
                 ("duration_s", p.duration_s), ("window_s", tuple(p.window_s)))
    return CampaignSpec(depth=f.dive.depth, speed=f.dive.speed, guidance=f.guidance,
                        runs=m.runs, seed=m.seed, mismatch=mism, offset=off, noise=noise,
                        pulse=pulse)


def load_campaign(path) -> CampaignSpec:
    """Read a campaign TOML (module docstring); errors as ``FILE: key: ...``."""
    return F.load(path, campaign_spec_from_dict, "campaign spec")


def dive_campaign(depth: float = 20.0, runs: int = 300, seed: int = 1,
                  guidance: dict | None = None, distributions: dict | None = None
                  ) -> CampaignSpec:
    """The dive of ``depth`` with the issue's distributions (:data:`ISSUE_DISTRIBUTIONS`, or
    ``distributions``) (``supercav guide --depth D --monte-carlo N``)."""
    return campaign_spec_from_dict({
        "dive": {"depth": depth}, "guidance": dict(guidance or {}),
        "monte_carlo": {"runs": runs, "seed": seed,
                        **(ISSUE_DISTRIBUTIONS if distributions is None else distributions)}})


def spec_campaign(text: str, runs: int = 300, seed: int = 1, guidance: dict | None = None,
                  distributions: dict | None = None) -> CampaignSpec:
    """A campaign of the single-phase manoeuvre spec whose TOML text is ``text`` with the
    issue's distributions (:data:`ISSUE_DISTRIBUTIONS`, or ``distributions``) (``supercav guide
    SPEC.toml --monte-carlo N`` with a manoeuvre spec). ValueError naming the field for a spec
    the loop cannot fly."""
    from .horizon import horizon_spec
    from .loop import flight_spec

    horizon_spec(_manoeuvre(text))
    flight_spec(_manoeuvre(text))
    return replace(dive_campaign(runs=runs, seed=seed, guidance=guidance,
                                 distributions=distributions), manoeuvre=str(text))


def _manoeuvre(text: str):
    """The ManoeuvreSpec of a campaign's manoeuvre TOML text."""
    import tomllib

    from ..manoeuvres.spec import spec_from_dict

    return spec_from_dict(tomllib.loads(text))


# -------------------------------------------------------------------------------- one run
def draw(spec: CampaignSpec, index: int) -> dict:
    """The draws of run ``index`` (a dict of GuidanceConfig fields and the pulse's start),
    from ``numpy.random.default_rng([seed, index])`` in a fixed order."""
    rng = np.random.default_rng([int(spec.seed), int(index)])
    out: dict[str, Any] = {}
    for k, lo, hi in spec.mismatch:
        out[k] = float(rng.uniform(lo, hi))
    for k, lo, hi in spec.offset:
        out[OFFSET_KEYS[k][0]] = float(rng.uniform(lo, hi))
    pu = dict(spec.pulse)
    hit = bool(pu) and float(rng.uniform()) < pu["probability"]
    start = float(rng.uniform(*pu["window_s"])) if pu else float("nan")
    out["pulse_start_s"] = start if hit else float("nan")
    out["pulse_force_y_N"] = float(pu["force_y_N"]) if hit else 0.0
    out["noise_seed"] = int(rng.integers(0, 2 ** 31 - 1))
    return out


def _config_for(spec: CampaignSpec, d: dict) -> GuidanceConfig:
    kw = {k: v for k, v in d.items() if k in GuidanceConfig.__dataclass_fields__}
    kw.update({NOISE_KEYS[k]: v for k, v in spec.noise})
    kw["seed"] = int(d["noise_seed"])
    g = replace(spec.guidance, **kw)
    if math.isfinite(d["pulse_start_s"]):
        pu = dict(spec.pulse)
        g = replace(g, disturbances=g.disturbances + (
            ForcePulse(d["pulse_start_s"], pu["duration_s"], d["pulse_force_y_N"]),))
    return g


_NOMINAL: dict = {}  # per process: campaign dive key -> (DiveConfig, nominal DiveResult)


def _nominal(spec: CampaignSpec):
    """(what the runs fly: the DiveConfig or the ManoeuvreSpec, its nominal result), made once
    per process."""
    from ..manoeuvres.dive import DiveConfig, DivePlanner

    key = (spec.depth, spec.speed, spec.manoeuvre)
    if key not in _NOMINAL and spec.manoeuvre:
        from ..manoeuvres.planner import Planner

        ms = _manoeuvre(spec.manoeuvre)
        _NOMINAL[key] = (ms, Planner(ms).solve())
    if key not in _NOMINAL:
        dive = DiveConfig(depth=spec.depth, mesh="paper") if spec.speed is None else \
            DiveConfig(depth=spec.depth, speed=spec.speed, mesh="paper")
        _NOMINAL[key] = (dive, DivePlanner(dive).solve())
    return _NOMINAL[key]


_HORIZON: dict = {}  # per process: (dive key, horizon settings) -> RecedingHorizon
#: the GuidanceConfig fields the horizon is built from (the same for every run of a campaign:
#: the draws change the plant, not the planner)
HORIZON_FIELDS = ("nodes", "history_degree", "cavity", "ipopt_tol", "breaks", "bound_points",
                  "max_solve_cpu_s", "bias_time_s", "max_iter", "rate_weight", "jit",
                  "bound_controls", "bound_deflections")


def _horizon(spec: CampaignSpec, g: GuidanceConfig):
    """The receding horizon of the campaign's runs, built once per process (a re-solve depends
    on its parameters and guess only: the rows of a campaign are the same on one process or
    on a cluster, tests/guidance/test_campaign.py)."""
    from .horizon import RecedingHorizon

    key = ((spec.depth, spec.speed, spec.manoeuvre),
           tuple(getattr(g, k) for k in HORIZON_FIELDS))
    if key not in _HORIZON:
        dive, nominal = _nominal(spec)
        _HORIZON[key] = RecedingHorizon(
            dive, nominal.trim, nominal, g.nodes, g.history_degree, g.cavity, g.ipopt_tol,
            g.breaks, g.bound_points, g.max_solve_cpu_s, g.bias_time_s, g.max_iter,
            g.rate_weight, jit=g.jit, bound_controls=g.bound_controls,
            bound_states=(6, 7) if g.bound_deflections else ())
    return _HORIZON[key]


def run_one(spec: CampaignSpec, index: int) -> dict:
    """Run ``index`` of the campaign: its row (never raises: a run that raised is a row with
    status "failed" and the message)."""
    from .loop import plant_minimum_time, run_guidance

    tic = time.perf_counter()
    d = draw(spec, index)
    row: dict[str, Any] = {"case_id": f"run-{index:06d}", "index": int(index),
                           "seed": int(spec.seed), **d}
    try:
        dive, nominal = _nominal(spec)
        g = replace(_config_for(spec, d), open_loop_replay=False)  # no open-loop column
        # a run stopped early (stop_at_s: tests, diagnosis) is "missed" before its time is
        # judged: no oracle
        t_plant = plant_minimum_time(dive, g) if g.stop_at_s is None else float("nan")
        r = run_guidance(dive, g, nominal=nominal, horizon=_horizon(spec, g),
                         plant_time=t_plant)
        s = r.summary()
        a = s["actuators"]
        cpu = s["inflight_step_cpu_s"]
        row.update(
            status=s["status"], message=s["message"][:500],
            final_time_s=s["final_time_s"], plant_time_s=t_plant,
            nominal_time_s=s["nominal_time_s"],
            time_ratio_plant=s["final_time_s"] / t_plant if t_plant else float("nan"),
            time_ratio_nominal=s["time_ratio"],
            depth_error_m=s["depth_error_m"], pitch_error_deg=s["pitch_error_deg"],
            deflection_error_deg=s["deflection_error_deg"],
            max_immersion_m=s["max_immersion_m"],
            steps=s["steps"], failed_steps=s["failed_steps"],
            fallback_steps=s["fallback_steps"],
            infeasible_steps=sum("Infeasible" in st.status for st in r.steps),
            step_cpu_median_s=cpu["median"], step_cpu_p95_s=cpu["p95"],
            step_cpu_p99_s=cpu["p99"], step_cpu_max_s=cpu["max"],
            max_command_deg_N=a["max_command_deg"][0], max_command_deg_F=a["max_command_deg"][1],
            max_command_rate_degps_N=a["max_command_rate_degps"][0],
            max_command_rate_degps_F=a["max_command_rate_degps"][1],
            max_flown_deg_N=a["max_flown_deg"][0], max_flown_deg_F=a["max_flown_deg"][1],
            max_flown_rate_degps_N=a["max_flown_rate_degps"][0],
            max_flown_rate_degps_F=a["max_flown_rate_degps"][1],
            deflection_bound_deg_N=a["deflection_bound_deg"][0],
            deflection_bound_deg_F=a["deflection_bound_deg"][1],
            rate_bound_degps_N=a["rate_bound_degps"][0],
            rate_bound_degps_F=a["rate_bound_degps"][1])
        if r.t.size > 1:
            tt = np.linspace(float(r.t[0]), float(r.t[-1]), TRAJ_POINTS)
            row.update(traj_t_s=tt.tolist(), traj_y_m=np.interp(tt, r.t, r.x[:, 1]).tolist(),
                       traj_pitch_deg=(np.interp(tt, r.t, r.x[:, 4]) * 180.0 / math.pi
                                       ).tolist())
    except Exception as exc:  # noqa: BLE001 - a run that raised is a failed row
        row.update(status="failed", message=f"{type(exc).__name__}: {exc}"[:500])
    row["wall_s"] = time.perf_counter() - tic
    return {k: row.get(k, _DEFAULTS.get(k)) for k in COLUMNS}


#: the row's columns, in order (floats NaN and ints -1 when a run failed before they exist)
COLUMNS = ("case_id", "index", "seed", "mass", "inertia", "sigma", "cavitator_drag", "fin_lift",
           "offset_depth_m", "offset_pitch_deg", "offset_speed_mps", "pulse_start_s",
           "pulse_force_y_N", "noise_seed", "status", "message", "final_time_s", "plant_time_s",
           "nominal_time_s", "time_ratio_plant", "time_ratio_nominal", "depth_error_m",
           "pitch_error_deg", "deflection_error_deg", "max_immersion_m", "steps",
           "failed_steps", "fallback_steps", "infeasible_steps", "step_cpu_median_s",
           "step_cpu_p95_s", "step_cpu_p99_s", "step_cpu_max_s", "max_command_deg_N",
           "max_command_deg_F", "max_command_rate_degps_N", "max_command_rate_degps_F",
           "max_flown_deg_N", "max_flown_deg_F", "max_flown_rate_degps_N",
           "max_flown_rate_degps_F", "deflection_bound_deg_N", "deflection_bound_deg_F",
           "rate_bound_degps_N", "rate_bound_degps_F", "wall_s", "traj_t_s", "traj_y_m",
           "traj_pitch_deg")
#: the run's trajectory downsampled to this many times, uniform over the flight (the
#: trajectories' dispersion figure)
TRAJ_POINTS = 41
_LIST = {"traj_t_s", "traj_y_m", "traj_pitch_deg"}
_INT = {"index", "seed", "noise_seed", "steps", "failed_steps", "fallback_steps",
        "infeasible_steps"}
_STR = {"case_id", "status", "message"}
_DEFAULTS = {k: (-1 if k in _INT else "" if k in _STR else [] if k in _LIST
                 else float("nan")) for k in COLUMNS}
_DEFAULTS.update({k: 0.0 for k in ("mass", "inertia", "sigma", "cavitator_drag", "fin_lift",
                                   "offset_depth_m", "offset_pitch_deg", "offset_speed_mps")})
#: the columns that are measurements of the machine, not results (differ between reruns)
TIMING_COLUMNS = ("step_cpu_median_s", "step_cpu_p95_s", "step_cpu_p99_s", "step_cpu_max_s",
                  "wall_s")


def _run_task(spec_dict: dict, index: int) -> dict:
    return run_one(_spec_from_plain(spec_dict), index)


def _spec_from_plain(d: dict) -> CampaignSpec:
    g = dict(d["guidance"])
    g["disturbances"] = tuple(ForcePulse(**p) for p in g.get("disturbances", ()))
    for k in ("nodes", "breaks", "fail_windows"):
        if isinstance(g.get(k), list):
            g[k] = tuple(tuple(v) if isinstance(v, list) else v for v in g[k])
    return CampaignSpec(depth=d["depth"], speed=d["speed"], guidance=GuidanceConfig(**g),
                        runs=d["runs"], seed=d["seed"],
                        mismatch=tuple(tuple(m) for m in d["mismatch"]),
                        offset=tuple(tuple(m) for m in d["offset"]),
                        noise=tuple(tuple(m) for m in d["noise"]),
                        pulse=tuple((k, tuple(v) if isinstance(v, list) else v)
                                    for k, v in d["pulse"]), manoeuvre=d.get("manoeuvre", ""))


# -------------------------------------------------------------------------------- storage
def _schema():
    import pyarrow as pa

    return pa.schema([(k, pa.int64() if k in _INT else pa.string() if k in _STR
                       else pa.list_(pa.float64()) if k in _LIST else pa.float64())
                      for k in COLUMNS])


def _write_part(results: Path, row: dict) -> Path:
    """One row as its own Parquet part, atomically (temporary file, fsync, rename)."""
    import pyarrow as pa

    from ..sweep.files import _write_part as write_part

    return write_part(results, pa.Table.from_pylist([row], schema=_schema()),
                      tag=f"{row['index']:06d}-")


def read_campaign(out) -> Any:
    """Every run saved under ``out/results/`` (a ``pyarrow.Table``, one row per run, the last
    written of a run if one was written twice, sorted by run index)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    results = Path(out) / "results"
    files = sorted(results.glob("part-*.parquet")) if results.is_dir() else []
    if not files:
        return pa.Table.from_pylist([], schema=_schema())
    table = pa.concat_tables([pq.read_table(f) for f in files])
    ids = table.column("case_id").to_pylist()
    last = {cid: i for i, cid in enumerate(ids)}
    if len(last) != len(ids):
        table = table.take(sorted(last.values()))
    return table.sort_by("index")


# -------------------------------------------------------------------------------- summary
def clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """The Clopper-Pearson (exact binomial) interval of a rate k / n at ``level``."""
    from scipy.stats import beta

    a = 1.0 - level
    lo = 0.0 if k == 0 else float(beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1 - a / 2, k + 1, n - k))
    return lo, hi


def summarise(table) -> dict:
    """The campaign's summary: runs per status, the success ("reached") rate with its
    Clopper-Pearson 95 % interval, percentiles of the end errors, the time ratios and the
    in-flight step CPU times, the failed / fallback / infeasible steps, and the runs whose
    largest command exceeds a bound."""
    rows = table.to_pylist() if hasattr(table, "to_pylist") else list(table)
    n = len(rows)
    counts = {s: sum(r["status"] == s for r in rows) for s in ("reached", "missed", "failed")}
    k = counts["reached"]
    lo, hi = clopper_pearson(k, n) if n else (float("nan"), float("nan"))

    def pct(key, f=abs):
        v = np.array([f(r[key]) for r in rows if r[key] is not None
                      and np.isfinite(r[key])], dtype=float)
        if not v.size:
            return {}
        return {p: float(np.percentile(v, q)) for p, q in
                (("p50", 50), ("p90", 90), ("p99", 99), ("max", 100))}

    over = sum(any((r[f"max_command_deg_{a}"] or 0) > 1.01 * (r[f"deflection_bound_deg_{a}"]
                                                              or np.inf)
                   or (r[f"max_command_rate_degps_{a}"] or 0) > 1.01 * (
                       r[f"rate_bound_degps_{a}"] or np.inf) for a in "NF") for r in rows)
    return {"runs": n, "counts": counts,
            "success_rate": k / n if n else float("nan"),
            "success_rate_ci95": [lo, hi],
            "depth_error_m": pct("depth_error_m"), "pitch_error_deg": pct("pitch_error_deg"),
            "deflection_error_deg": pct("deflection_error_deg"),
            "time_ratio_plant": pct("time_ratio_plant", float),
            "time_ratio_nominal": pct("time_ratio_nominal", float),
            "step_cpu_median_s": pct("step_cpu_median_s", float),
            "step_cpu_p99_s": pct("step_cpu_p99_s", float),
            "step_cpu_max_s": pct("step_cpu_max_s", float),
            "failed_steps": int(sum(max(r["failed_steps"], 0) for r in rows)),
            "fallback_steps": int(sum(max(r["fallback_steps"], 0) for r in rows)),
            "infeasible_steps": int(sum(max(r["infeasible_steps"], 0) for r in rows)),
            "steps": int(sum(max(r["steps"], 0) for r in rows)),
            "runs_with_a_command_over_its_bound": int(over)}


# -------------------------------------------------------------------------------- the runner
def run_campaign(spec: CampaignSpec | str | Path, runs: int | None = None,
                 seed: int | None = None, out: str | Path | None = None,
                 resume: bool = False, workers: int = 2, scheduler: str | None = None,
                 client=None, progress: bool = False, figures: bool = True) -> dict:
    """Run a campaign; return its summary (:func:`summarise`) with the rows under ``"rows"``.

    ``spec``: a CampaignSpec or the path of a campaign TOML; ``runs`` / ``seed`` override its
    ``[monte_carlo]`` values. ``out``: directory for ``results/`` (one Parquet part per run,
    atomic), ``campaign.json`` (the spec) and ``summary.json``; None keeps the rows in memory.
    ``resume``: keep the runs already in ``out`` (the spec must be the same, the number of runs
    may grow) and run only the missing ones; without it ``out`` must hold no results.
    ``workers``: processes of a local Dask cluster; ``scheduler``: the address of an existing
    one (or ``client``, a ``distributed.Client``); ``workers=0`` runs in this process (no Dask).
    ``progress``: a tqdm bar on stderr; ``figures``: :func:`campaign_figures` into ``out``.
    ValueError for bad input, before any work."""
    if not isinstance(spec, CampaignSpec):
        spec = load_campaign(spec)
    if runs is not None:
        if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
            raise ValueError(f"runs: must be an integer >= 1, got {runs!r}")
        spec = replace(spec, runs=runs)
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed: must be an integer >= 0, got {seed!r}")
        spec = replace(spec, seed=seed)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 0:
        raise ValueError(f"workers: must be an integer >= 0, got {workers!r}")
    out_dir = None if out is None else Path(out)
    done: dict[int, dict] = {}
    if out_dir is not None:
        results = out_dir / "results"
        meta = out_dir / "campaign.json"
        if results.is_dir() and any(results.glob("part-*.parquet")):
            if not resume:
                raise ValueError(f"out: {out_dir} already holds campaign results (use resume)")
            try:
                old = json.loads(meta.read_text())
            except (OSError, ValueError):
                raise ValueError(f"out: {meta} is missing or unreadable: cannot resume") from None
            if old.get("key") != spec.key():
                raise ValueError(f"out: {out_dir} holds a different campaign (spec or seed "
                                 "changed): cannot resume")
            done = {r["index"]: r for r in read_campaign(out_dir).to_pylist()}
        results.mkdir(parents=True, exist_ok=True)
        from ..io import write_json_atomic

        write_json_atomic(meta, {"key": spec.key(), "spec": spec.as_dict()})
    todo = [i for i in range(spec.runs) if i not in done]
    rows = [done[i] for i in sorted(done) if i < spec.runs]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=spec.runs, initial=len(rows), unit="run", file=sys.stderr,
                   dynamic_ncols=True, desc="campaign")

    def finish(row: dict) -> None:
        rows.append(row)
        if out_dir is not None:
            _write_part(out_dir / "results", row)
        if bar is not None:
            bar.set_postfix(reached=sum(r["status"] == "reached" for r in rows), refresh=False)
            bar.update(1)

    own = own_client = None
    try:
        if todo and workers == 0 and client is None and scheduler is None:
            for i in todo:
                finish(run_one(spec, i))
        elif todo:
            from distributed import Client, as_completed

            if client is None:
                if scheduler is not None:
                    client = own_client = Client(scheduler)
                else:
                    from ..sweep import local_cluster

                    own = local_cluster(workers)
                    client = own_client = Client(own)
            plain = spec.as_dict()
            futures = {client.submit(_run_task, plain, i, pure=False,
                                     key=f"guide-{spec.key()}-{i}-{uuid.uuid4().hex[:8]}"): i
                       for i in todo}
            for fut in as_completed(list(futures)):
                i = futures[fut]
                try:
                    row = fut.result()
                except Exception as exc:  # noqa: BLE001 - a lost worker: a failed row
                    row = {k: _DEFAULTS[k] for k in COLUMNS}
                    row.update(case_id=f"run-{i:06d}", index=i, seed=spec.seed,
                               status="failed", message=f"worker lost: {exc}"[:500],
                               **{k: v for k, v in draw(spec, i).items()})
                finish(row)
    finally:
        if bar is not None:
            bar.close()
        if own_client is not None:
            own_client.close()
        if own is not None:
            own.close()
    rows.sort(key=lambda r: r["index"])
    summary = summarise(rows)
    summary.update(seed=spec.seed, campaign_key=spec.key())
    if out_dir is not None:
        from ..io import write_json_atomic

        write_json_atomic(out_dir / "summary.json", summary)
        if figures and rows:
            import pyarrow as pa

            campaign_figures(out_dir, pa.Table.from_pylist(rows, schema=_schema()))
    return {**summary, "rows": rows}


# -------------------------------------------------------------------------------- figures
def campaign_figures(out, table=None) -> list[Path]:
    """The campaign's figures under ``out``: ``end_errors.png`` (depth against pitch error per
    run, by status, with the tolerance box), ``time_ratio.png`` (histogram of the time over the
    plant's own optimum, the 1.05 limit marked) and ``step_times.png`` (histogram of the runs'
    in-flight step CPU median / p99 / max, log axis, the 10 / 40 / 50 ms targets marked) and
    ``trajectories.png`` (the runs' downsampled depth and pitch against time, by status: the
    dispersion)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    rows = (read_campaign(out) if table is None else table).to_pylist()
    paths = []

    def save(fig, name: str) -> None:
        fig.tight_layout()
        paths.append(out / name)
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)

    colours = {"reached": "tab:green", "missed": "tab:orange", "failed": "tab:red"}
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    for st, c in colours.items():
        sel = [r for r in rows if r["status"] == st]
        ax.scatter([r["depth_error_m"] for r in sel], [r["pitch_error_deg"] for r in sel], s=14,
                   c=c, label=f"{st} ({len(sel)})")
    ax.add_patch(plt.Rectangle((-0.1, -0.2), 0.2, 0.4, fill=False, ls="--", color="k"))
    ax.set_xlabel("end depth error [m]")
    ax.set_ylabel("end pitch error [deg]")
    ax.set_xscale("symlog", linthresh=0.1)
    ax.set_yscale("symlog", linthresh=0.2)
    ax.legend(fontsize=8)
    ax.set_title(f"end errors, {len(rows)} runs")
    save(fig, "end_errors.png")
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    v = [r["time_ratio_plant"] for r in rows if r["time_ratio_plant"] is not None
         and np.isfinite(r["time_ratio_plant"])]
    if v:
        ax.hist(v, bins=max(5, min(40, len(v))), color="tab:blue")
    ax.axvline(1.05, color="k", ls="--", label="1.05 x the plant's optimum")
    ax.set_xlabel("closed-loop time / the plant's own minimum time")
    ax.set_ylabel("runs")
    ax.legend(fontsize=8)
    save(fig, "time_ratio.png")
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for key, c in (("step_cpu_median_s", "tab:green"), ("step_cpu_p99_s", "tab:orange"),
                   ("step_cpu_max_s", "tab:red")):
        v = np.array([r[key] for r in rows if r[key] is not None and np.isfinite(r[key])
                      and r[key] > 0]) * 1e3
        if v.size:
            ax.hist(v, bins=np.logspace(0, 4, 41), alpha=0.6, color=c, label=key[9:-2])
    for ms in (10, 40, 50):
        ax.axvline(ms, color="k", ls=":", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlabel("in-flight step CPU time per run [ms] (targets 10 / 40 / 50 ms)")
    ax.set_ylabel("runs")
    ax.set_title(f"step CPU time per run, {len(rows)} runs", fontsize=9)
    if ax.get_legend_handles_labels()[0]:  # a campaign of stopped runs has no in-flight step
        ax.legend(fontsize=8)
    save(fig, "step_times.png")
    fig, axs = plt.subplots(2, 1, figsize=(5.5, 5.2), sharex=True)
    for r in rows:
        t = r.get("traj_t_s") or []
        if len(t) < 2:
            continue
        c = colours.get(r["status"], "k")
        # depth below the surface, positive down: plots.DEPTH_LABEL's convention
        axs[0].plot(t, -np.asarray(r["traj_y_m"], dtype=float), color=c, lw=0.7, alpha=0.6)
        axs[1].plot(t, r["traj_pitch_deg"], color=c, lw=0.7, alpha=0.6)
    axs[0].invert_yaxis()
    axs[0].set_ylabel("depth [m] (positive down)")
    axs[1].set_ylabel("pitch [deg]")
    axs[1].set_xlabel("t [s]")
    axs[0].set_title(f"trajectories of {len(rows)} runs (green reached, orange missed, "
                     f"red failed)", fontsize=9)
    save(fig, "trajectories.png")
    return paths
