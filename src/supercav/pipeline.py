"""The one manoeuvre pipeline behind every command (issue 19):

    solve -> replay -> constraint check -> earned status -> record -> the set's file writers

``supercav dive`` (a :class:`~supercav.manoeuvres.config.DiveConfig`), ``supercav plan`` (a
:class:`~supercav.manoeuvres.spec.ManoeuvreSpec`) and the sweep worker call :func:`run` (or its
steps) and get one :class:`Outcome`; the command then writes ``set_files(outcome.result,
record)`` (with report.html) and the record with ``export.write_set`` (the atomic set writer)
and prints ``outcome.summary_lines()``. The earned status is ``report.assess`` (one rule:
IPOPT's status, the forward replay's thresholds and every bound held between the nodes to 1 %).

Nothing here parses arguments, prints or writes: the CLI owns those (docs/architecture.md).
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["Outcome", "solve", "replay", "run", "record", "set_files", "is_spec", "spec_of"]


def is_spec(target: Any) -> bool:
    """Whether ``target`` is a ManoeuvreSpec (else a DiveConfig)."""
    from .manoeuvres.spec import ManoeuvreSpec

    return isinstance(target, ManoeuvreSpec)


def spec_of(target):
    """The spec of a target: a ManoeuvreSpec itself, a DiveConfig its ``dive_spec``."""
    if is_spec(target):
        return target
    from .manoeuvres.spec import dive_spec

    return dive_spec(target)


def solve(target, trim_result=None, progress: Callable[[str], Any] | None = None):
    """Solve a DiveConfig or a ManoeuvreSpec with the one planner (``library.plan`` of its
    spec: a ManoeuvreResult, alias DiveResult); ``progress(text)`` hears each stage; never
    raises for non-convergence."""
    from .manoeuvres.library import plan

    return plan(spec_of(target), trim_result, progress=progress)


def replay(result, verify: bool = True, local: bool = True):
    """(verification or None, replay error message or None): the forward replay of a
    converged result (``verify.verify_dive``); a replay that raises is a message, never a
    crash, and so is one past ``acceptance.max_wall_s``; nothing is run for a failed solve or
    with ``verify=False``."""
    from .dde import TimeLimitExceeded, time_limit
    from .manoeuvres.verify import verify_dive

    if not (result.success and verify):
        return None, None
    try:  # bounded: a replay that cannot finish is a reason, not a hang (issue 18)
        with time_limit(result.config.acceptance.max_wall_s, "the replay check",
                        "acceptance.max_wall_s"):
            return verify_dive(result, local=local), None
    except TimeLimitExceeded as exc:
        return None, str(exc)
    except (ValueError, ArithmeticError) as exc:
        return None, " ".join(str(exc).split())


def record(result, verification, assessment,
           spec_source: tuple[str, bytes] | None = None) -> dict:
    """result.json's content (``report.dive_record``; a manoeuvre adds its
    ``constraint_violations`` and, given ``spec_source`` = (path, the bytes read once before
    solving), the spec file's text and SHA-256: what was planned, whatever the file holds now)."""
    from .manoeuvres.report import dive_record

    rec = dive_record(result, verification, assessment)
    rec["constraint_violations"] = result.constraint_violations()
    if spec_source is not None:
        path, text = spec_source
        rec["spec"] = {"path": str(path), "sha256": hashlib.sha256(text).hexdigest(),
                       "toml": text.decode("utf-8")}
    return rec


def set_files(result, record: dict | None = None, *,
              animate: bool = False) -> dict[str, Callable[[Path], Any]]:
    """The set's files other than result.json: name -> writer(path): trajectory.csv (the
    manoeuvre's table has the thrust columns with thrust as a control), the figures of
    ``plots.result_pngs`` (drawn once: trajectory, states, controls with their bounds and any
    violation between the nodes, thrust, cavity), given ``record`` the self-contained
    report.html of those figures, and with ``animate`` animation.gif."""
    from . import plots
    from .io import write_csv_atomic
    from .manoeuvres.result import trajectory_table

    files: dict[str, Callable[[Path], Any]] = {
        "trajectory.csv": lambda path: write_csv_atomic(path, *trajectory_table(result))}
    pngs = plots.result_pngs(result)
    for name, data in pngs.items():
        files[name] = lambda path, data=data: path.write_bytes(data)
    if record is not None:
        from .report_html import run_report

        files["report.html"] = lambda path: path.write_text(run_report(record, pngs),
                                                            encoding="utf-8")
    if animate:
        from .animation import animate as write_gif

        files["animation.gif"] = lambda path: write_gif(result, path)
    return files


@dataclass
class Outcome:
    """One run of the pipeline: the result, its replay, its earned status, its record and the
    timings of each step (seconds)."""

    target: Any
    result: Any
    verification: Any
    assessment: Any
    record: dict
    timings: dict = field(default_factory=dict)

    @property
    def files(self) -> dict[str, Callable[[Path], Any]]:
        return set_files(self.result)

    @property
    def exit_code(self) -> int:
        return self.assessment.exit_code

    def summary_lines(self) -> list[str]:
        """The human-readable summary (``report.summary_lines``; a manoeuvre's title, phase
        ends and constraint line as ``supercav plan`` prints them)."""
        from .manoeuvres.report import summary_lines

        lines = summary_lines(self.record)
        if not is_spec(self.target):
            return lines
        spec, cfg = self.target, self.target.base
        lines[0] = (f"Manoeuvre {spec.name!r}: {len(spec.phases)} phase(s) from "
                    f"{-cfg.y0:g} m depth at {cfg.speed:g} m/s ({spec.objective})")
        for k, ph in enumerate(self.record.get("phases", [])):
            e = ph["end_state"]
            lines.append(f"  phase {k + 1} ends at     t = {ph['final_time_s']:.4f} s, "
                         f"x = {e['x_m']:.2f} m, depth {e['depth_m']:+.3f} m, "
                         f"V = {e['speed_mps']:.3f} m/s")
        if self.record.get("constraint_violation_max") is not None:
            lines.append(f"  constraints (fine grid) largest violation "
                         f"{100 * self.record['constraint_violation_max']:.2f} % of the limit")
        return lines


def run(target, trim_result=None, *, verify: bool = True, local: bool = True,
        spec_source: tuple[str, bytes] | None = None,
        phase: Callable[[str], Any] | None = None,
        progress: Callable[[str], Any] | None = None) -> Outcome:
    """The whole pipeline for one DiveConfig or ManoeuvreSpec: solve, replay (unless
    ``verify=False``; ``local=False`` skips the node-to-node check), the earned status
    (``report.assess``) and the record. ``phase(name)`` is called as each step starts
    ("solving", "verifying", "recording": the CLI's supervisor shows it), ``progress(text)``
    as each solve stage starts and ends (the CLI's progress line). Input checks
    (``check_ipopt_options``, ``check_trim``, ``library.check_start``) belong before it."""
    from .manoeuvres.report import assess

    note = phase if phase is not None else (lambda name: None)
    timings: dict[str, float] = {}
    tic = time.perf_counter()
    note("solving")
    result = solve(target, trim_result, progress)
    timings["solve_s"] = time.perf_counter() - tic
    tic = time.perf_counter()
    note("verifying")
    verification, replay_error = replay(result, verify, local)
    timings["verify_s"] = time.perf_counter() - tic
    note("recording")
    assessment = assess(result, verification, replay_error=replay_error)
    rec = record(result, verification, assessment, spec_source)
    return Outcome(target, result, verification, assessment, rec, timings)
