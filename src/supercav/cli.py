"""The ``supercav`` command: a thin shell over the library (no numerics here).

Angles are entered and printed in degrees, labelled as such; everything else is SI. Bad input gives
one line on stderr, ``supercav: error: <field> ... <allowed range>``, exit status 2, and no file.

Adding a subcommand: write one ``_cmd_<name>(args) -> int`` function and one parser block in
:func:`build_parser` that ends with ``set_defaults(func=_cmd_<name>)``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
from collections.abc import Sequence
from typing import Any

__all__ = ["main", "build_parser", "CliError"]

PROG = "supercav"
# Pitch limit of supercav.vehicle.trim.trim (|pitch| < 0.5 rad), shown in degrees at this edge.
_PITCH_LIMIT_DEG = math.degrees(0.5)
_MAX_DURATION_S = 60.0  # s; our cap on a CLI simulation (3 s of flight takes ~5 s to compute)
_MAX_STEP_DEG = 10.0  # deg; our cap on a control step, well inside the small-angle model


class CliError(Exception):
    """Bad command-line input: reported as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise CliError(message)


# --------------------------------------------------------------------------------------------
# Argument types: each names the option and its allowed range in the error.
# --------------------------------------------------------------------------------------------
def _number(lo: float, hi: float, unit: str, *, lo_open=False, hi_open=False):
    """argparse type: a finite float in the range; argparse prefixes the option's name."""
    left, right = ("(" if lo_open else "["), (")" if hi_open else "]")
    allowed = f"{left}{lo:g}, {hi:g}{right} {unit}".rstrip()

    def convert(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"must be a number in {allowed}, got {text!r}"
            ) from None
        ok = math.isfinite(value) and (value > lo if lo_open else value >= lo)
        ok = ok and (value < hi if hi_open else value <= hi)
        if not ok:
            raise argparse.ArgumentTypeError(f"must be in {allowed}, got {text}")
        return value

    return convert


def _load_vehicle(name_or_path: str | None) -> Any:
    """A preset name (paper, dk2003) or a TOML file of overrides; None: the paper's vehicle."""
    from supercav.vehicle.params import DEFAULT
    from supercav.vehicle.presets import resolve_vehicle

    return DEFAULT if name_or_path is None else resolve_vehicle(name_or_path)


# --------------------------------------------------------------------------------------------
# Output helpers: degrees at the edge
# --------------------------------------------------------------------------------------------
def _to_degrees(key: str, value: Any) -> tuple[str, Any]:
    """Rename and convert a radian-valued key (``*_rad``, ``*_radps``) to degrees."""
    for suffix, new in (("_radps", "_degps"), ("_rad", "_deg")):
        if key.endswith(suffix):
            return key[: -len(suffix)] + new, math.degrees(value)
    return key, value


def _print_table(title: str, items: dict[str, Any]) -> None:
    print(title)
    width = max(len(k) for k in items)
    for key, value in items.items():
        text = f"{value:.6g}" if isinstance(value, float) else str(value)
        print(f"  {key:<{width}}  {text}")


def _trim_record(tr: Any) -> dict[str, Any]:
    return {
        "speed_mps": tr.speed,
        "pitch_deg": math.degrees(tr.pitch),
        "thrust_N": tr.thrust,
        "delta_N_deg": math.degrees(tr.delta_N),
        "delta_F_deg": math.degrees(tr.delta_F),
        "residual_F_x_N": tr.residual[0],
        "residual_F_y_N": tr.residual[1],
        "residual_M_Nm": tr.residual[2],
        "residual_max": tr.residual_max,
        "success": tr.success,
    }


# --------------------------------------------------------------------------------------------
# Subcommands
# --------------------------------------------------------------------------------------------
def _cmd_trim(args: argparse.Namespace) -> int:
    from supercav.vehicle.trim import trim

    if args.vehicle is None and args.speed is None:
        return _trim_presets(args)
    try:
        params = _load_vehicle(args.vehicle)
    except ValueError as exc:
        raise CliError(f"--vehicle: {exc}") from None
    speed = 85.0 if args.speed is None else args.speed
    if args.speed is None and args.vehicle is not None:
        from supercav.vehicle.presets import PRESETS

        speed = PRESETS[args.vehicle].speed if args.vehicle in PRESETS else speed
    tr = trim(params, speed=speed, pitch=math.radians(args.pitch))
    record = _trim_record(tr)
    if args.json:
        print(json.dumps(record))
    else:
        _print_table("Level trim (paper sec. 4: F_T = 3.89 kN, delta_N = -0.903 deg, "
                     "delta_F = 0.770 deg at 85 m/s)", record)
    if not tr.success:
        print(f"{PROG}: error: trim did not converge (residual_max {tr.residual_max:.3g})",
              file=sys.stderr)
        return 1
    return 0


def _trim_presets(args: argparse.Namespace) -> int:
    """Both presets' level trims at their design speeds against their published values."""
    from supercav.vehicle.presets import trim_comparison

    rows = trim_comparison()
    if args.json:
        print(json.dumps(rows))
    else:
        def show(v, fmt):
            return "-" if v is None else format(v, fmt)

        print("Level trim of the vehicle presets at their design speeds, against the published "
              "values ('-': none published)")
        for r in rows:
            gap = r.get("thrust_gap_rel")
            print(f"  {r['vehicle']:<7} {r['speed_m_s']:g} m/s: thrust {r['thrust_N']:.1f} N "
                  f"(published {show(r.get('published_thrust_N'), '.0f')}"
                  f"{'' if gap is None else f', {100 * gap:+.1f} %'}), "
                  f"delta_N {r['delta_N_deg']:.3f} deg (published "
                  f"{show(r.get('published_delta_N_deg'), '.3f')}), delta_F "
                  f"{r['delta_F_deg']:.3f} deg (published "
                  f"{show(r.get('published_delta_F_deg'), '.3f')})")
            if r.get("linear_delta_N_deg") is not None:
                print(f"          the benchmark's linear force model: delta_N "
                      f"{r['linear_delta_N_deg']:.3f} deg, delta_F "
                      f"{r['linear_delta_F_deg']:.3f} deg")
    bad = [r["vehicle"] for r in rows if not r["success"]]
    if bad:
        print(f"{PROG}: error: trim did not converge for {', '.join(bad)}", file=sys.stderr)
        return 1
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from supercav.io import write_csv_atomic
    from supercav.simulate import simulate_from_trim, summarize, trajectory_table

    stepped = args.fin_step != 0.0 or args.cavitator_step != 0.0
    if stepped and args.step_time >= args.duration:
        raise CliError(f"--step-time must be in [0, {args.duration:g}) s (before the end of "
                       f"--duration), got {args.step_time:g}")
    params = _load_vehicle(args.vehicle)
    _RUN["phase"] = "simulating"
    tr, result = simulate_from_trim(
        params,
        speed=args.speed,
        pitch=math.radians(args.pitch),
        duration=args.duration,
        d_delta_N=math.radians(args.cavitator_step),
        d_delta_F=math.radians(args.fin_step),
        step_time=args.step_time,
        step_duration=math.inf if args.step_duration is None else args.step_duration,
    )
    if not tr.success:
        raise RuntimeError(f"trim did not converge (residual_max {tr.residual_max:.3g})")
    if args.out is not None:
        header, rows = trajectory_table(result)
        converted = [_to_degrees(h, 0.0)[0] for h in header]
        is_angle = [c != h for c, h in zip(converted, header, strict=True)]
        rows = [[math.degrees(v) if a else v for v, a in zip(row, is_angle, strict=True)]
                for row in rows]
        _RUN["phase"] = "writing"
        write_csv_atomic(args.out, converted, rows)
        _RUN["phase"] = "done"
    summary = dict(_to_degrees(k, v) for k, v in summarize(result).items())
    summary.update({f"trim_{k}": v for k, v in _trim_record(tr).items()})
    summary["controls"] = args.controls
    summary["fin_step_deg"] = args.fin_step
    summary["cavitator_step_deg"] = args.cavitator_step
    summary["out"] = args.out
    if args.json:
        print(json.dumps(summary))
    else:
        _print_table("Simulation from level trim", summary)
    if not result.success:
        print(f"{PROG}: error: simulation failed: {result.message}", file=sys.stderr)
        return 1
    return 0


# --------------------------------------------------------------------------------------------
# dive
# --------------------------------------------------------------------------------------------
_DIVE_OUT = "out/dive"  # default output directory of `supercav dive`
_DIVE_FIGURES = (("trajectory.png", "trajectory_figure"), ("pitch.png", "pitch_figure"),
                 ("cavitator.png", "cavitator_figure"), ("fins.png", "fin_figure"),
                 ("cavity.png", "cavity_figure"))


def _node_list(text: str) -> tuple[int, ...]:
    """argparse type: comma-separated node counts, each an integer in [2, MAX_NODES]."""
    from supercav.manoeuvres.config import MAX_NODES

    parts = [p.strip() for p in text.split(",")]
    try:
        nodes = tuple(int(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be comma-separated integers in [2, {MAX_NODES}] (e.g. 5,20), got {text!r}"
        ) from None
    if not nodes or any(n < 2 for n in nodes):
        raise argparse.ArgumentTypeError(
            f"each node count must be an integer in [2, {MAX_NODES}] (>= 2), got {text}")
    return nodes


def _sample_count(text: str) -> int:
    """argparse type: an integer in [3, MAX_SAMPLES] (samples of the delay window)."""
    from supercav.manoeuvres.config import MAX_SAMPLES

    try:
        value = int(text)
    except ValueError:
        value = 0
    if not 3 <= value <= MAX_SAMPLES:
        raise argparse.ArgumentTypeError(
            f"must be an integer in [3, {MAX_SAMPLES}] (>= 3), got {text!r}")
    return value


def _dive_config(args: argparse.Namespace) -> Any:
    """DiveConfig: defaults, then --config FILE, then --vehicle, then explicit options."""
    import dataclasses

    from supercav.manoeuvres.config import DiveConfig, load_config

    try:
        cfg = DiveConfig() if args.config is None else load_config(args.config)
    except ValueError as exc:
        raise CliError(f"--config: {exc}") from None
    if args.vehicle is not None:
        try:
            cfg = dataclasses.replace(cfg, params=_load_vehicle(args.vehicle))
        except ValueError as exc:
            raise CliError(f"--vehicle: {exc}") from None
    for key in ("depth", "nodes", "samples", "formulation", "cavity", "mesh", "tolerance",
                "jit"):
        value = getattr(args, key)
        if value is not None:
            try:
                cfg = dataclasses.replace(cfg, **{key: value})
            except ValueError as exc:
                raise CliError(f"--{key}: {exc}") from None
    return cfg


def _json_safe(value: Any) -> Any:
    from supercav.manoeuvres.report import json_safe

    return json_safe(value)


def _dive_files(result: Any) -> dict[str, Any]:
    """The set's files other than result.json: name -> writer(path)."""
    from supercav import plots
    from supercav.io import write_csv_atomic
    from supercav.manoeuvres.report import trajectory_table

    files: dict[str, Any] = {
        "trajectory.csv": lambda path: write_csv_atomic(path, *trajectory_table(result))}
    for name, attr in _DIVE_FIGURES:
        make = getattr(plots, attr)

        def write(path, make=make) -> None:
            make(result).savefig(path, format="png", dpi=120)
        files[name] = write
    return files


def _cmd_dive(args: argparse.Namespace) -> int:
    from pathlib import Path

    from supercav.export import check_target
    from supercav.manoeuvres.config import check_ipopt_options, check_trim
    from supercav.vehicle.trim import trim

    # every input check happens here, before any solve and before anything is written
    cfg = _dive_config(args)
    try:
        check_ipopt_options(cfg.ipopt_options)
    except ValueError as exc:
        raise CliError(f"--config [ipopt]: {exc}") from None
    tr = trim(cfg.params, speed=cfg.speed)
    check_trim(cfg, tr)
    out = check_target(Path(args.out))
    return _supervised(lambda: _dive_work(args, cfg, tr, out))


def _verify_and_assess(result, assess, verify: bool = True):
    """The forward replay of a converged result (unless ``verify`` is False) and its earned
    status by ``assess`` (report.assess or library.assess_manoeuvre): (verification or None,
    assessment). A replay that raises is a reason in the assessment, never a crash."""
    from supercav.manoeuvres.verify import verify_dive

    _check_signal()
    _set_phase("verifying")
    verification, replay_error = None, None
    if result.success and verify:
        try:
            verification = verify_dive(result)
        except (ValueError, ArithmeticError) as exc:
            replay_error = " ".join(str(exc).split())
    _check_signal()
    return verification, assess(result, verification, replay_error=replay_error)


def _dive_work(args: argparse.Namespace, cfg: Any, tr: Any, out: Any) -> int:
    """Solve, verify, assess and write one dive (runs in the supervised child)."""
    from supercav.export import is_good_set, write_set
    from supercav.manoeuvres.dive import solve_dive
    from supercav.manoeuvres.report import assess, dive_record, summary_lines

    _set_phase("solving")
    result = solve_dive(cfg, tr)
    verification, assessment = _verify_and_assess(result, assess, not args.no_verify)
    record = dive_record(result, verification, assessment)
    dest = out
    if not assessment.optimal and is_good_set(out) and not args.overwrite_failed:
        dest = out.with_name(f"{out.name}.{assessment.status}")  # never replace a good result
    record["out"] = str(dest)
    _set_phase("writing")
    try:
        record = write_set(dest, _dive_files(result), record, critical=_Deferred)
    except OSError as exc:
        raise RuntimeError(f"cannot write to --out {str(dest)!r}: {exc}") from exc
    _set_phase("done")
    if args.json:
        print(json.dumps(record))
    else:
        print("\n".join(summary_lines(record)))
        print(f"  files                  {dest}/: {', '.join(record['files'])}")
    if not assessment.optimal:
        kept = (f" (the optimal set in {out} is kept; --overwrite-failed replaces it)"
                if dest != out else "")
        print(f"{PROG}: {assessment.status}: {assessment.reason}; results in {dest}{kept}",
              file=sys.stderr)
    return assessment.exit_code


def _cmd_plan(args: argparse.Namespace) -> int:
    """`supercav plan SPEC.toml`: any manoeuvre spec (docs/manoeuvres.md), the dive's outputs and
    exit codes; the status also needs constraint_violation_max <= 1 % (library.assess_manoeuvre)."""
    from dataclasses import replace
    from pathlib import Path

    from supercav import plots
    from supercav.export import check_target, is_good_set, write_set
    from supercav.io import write_csv_atomic
    from supercav.manoeuvres.config import check_ipopt_options, check_trim
    from supercav.manoeuvres.library import (
        assess_manoeuvre,
        check_start,
        plan,
        trajectory_table,
    )
    from supercav.manoeuvres.report import dive_record, summary_lines
    from supercav.manoeuvres.spec import load_spec
    from supercav.vehicle.trim import trim

    spec = load_spec(args.spec)  # every input check before any solve or write
    cfg = spec.base
    try:
        check_ipopt_options(cfg.ipopt_options)
    except ValueError as exc:
        raise CliError(f"{args.spec} [solver.ipopt]: {exc}") from None
    tr = trim(cfg.params, speed=cfg.speed)
    for k, ph in enumerate(spec.phases):
        try:
            check_trim(replace(cfg, bounds=ph.bounds), tr)
        except ValueError as exc:
            raise CliError(f"phase[{k}].bounds: {exc}") from None
    try:
        check_start(spec, tr)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    out = check_target(Path(args.out if args.out else f"out/plan/{spec.name}"))

    def work() -> int:
        _set_phase("solving")
        result = plan(spec, tr)
        verification, assessment = _verify_and_assess(result, assess_manoeuvre)
        record = dive_record(result, verification, assessment)
        record["constraint_violations"] = result.constraint_violations()
        # the spec as given (its [controls], [start] and phases are not all in record["config"],
        # which is the DiveConfig underneath): the file's text and its SHA-256
        spec_text = Path(args.spec).read_bytes()
        record["spec"] = {"path": str(args.spec), "sha256": hashlib.sha256(spec_text).hexdigest(),
                          "toml": spec_text.decode("utf-8")}
        dest = out
        if not assessment.optimal and is_good_set(out):
            dest = out.with_name(f"{out.name}.{assessment.status}")  # keep a good result
        record["out"] = str(dest)
        files = {"trajectory.csv": lambda path: write_csv_atomic(path,
                                                                 *trajectory_table(result))}
        figs = [("trajectory.png", plots.trajectory_figure), ("pitch.png", plots.pitch_figure)]
        if result.thrust_controlled and result.success:
            figs.append(("thrust.png", plots.thrust_figure))
        for name, make in figs:
            files[name] = (lambda path, make=make:
                           make(result).savefig(path, format="png", dpi=120))
        _set_phase("writing")
        try:
            record = write_set(dest, files, record, critical=_Deferred)
        except OSError as exc:
            raise RuntimeError(f"cannot write to --out {str(dest)!r}: {exc}") from exc
        _set_phase("done")
        if args.json:
            print(json.dumps(record))
        else:
            lines = summary_lines(record)
            lines[0] = (f"Manoeuvre {spec.name!r}: {len(spec.phases)} phase(s) from "
                        f"{-cfg.y0:g} m depth at {cfg.speed:g} m/s ({spec.objective})")
            for k, ph in enumerate(record["phases"]):
                e = ph["end_state"]
                lines.append(f"  phase {k + 1} ends at     t = {ph['final_time_s']:.4f} s, "
                             f"x = {e['x_m']:.2f} m, depth {e['depth_m']:+.3f} m, "
                             f"V = {e['speed_mps']:.3f} m/s")
            lines.append(f"  constraints (fine grid) largest violation "
                         f"{100 * record['constraint_violation_max']:.2f} % of the limit")
            print("\n".join(lines))
            print(f"  files                  {dest}/: {', '.join(record['files'])}")
        if not assessment.optimal:
            print(f"{PROG}: {assessment.status}: {assessment.reason}; results in {dest}",
                  file=sys.stderr)
        return assessment.exit_code

    return _supervised(work)


# --------------------------------------------------------------------------------------------
# Interrupts: SIGINT / SIGTERM end the run with one line and exit 128 + signal number.
#
# IPOPT holds the interpreter while it iterates, so a Python signal handler would only run when
# the stage ends (minutes for a large mesh). The solve therefore runs in a forked child that the
# parent supervises: on a signal the parent forwards it; the child stops at once in Python
# code (a write in progress removes its temporary set; the final rename is never cut), and a
# child stuck in IPOPT is killed - it has written nothing then. The child dies with the parent
# (PR_SET_PDEATHSIG), so a SIGKILL of the command leaves no orphan that writes later.
# --------------------------------------------------------------------------------------------
_PHASES = ("starting", "solving", "verifying", "writing", "done")
_RUN: dict[str, Any] = {"phase": "starting", "signal": None, "critical": False, "deferred": None,
                        "shared": None}
_GRACE_S = 1.0  # s a child has to stop by itself before it is killed (outside the write phase)


class _Interrupted(BaseException):
    """Raised by the signal handler (a BaseException so no `except Exception` swallows it)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _set_phase(phase: str) -> None:
    _RUN["phase"] = phase
    if _RUN["shared"] is not None:
        _RUN["shared"].value = _PHASES.index(phase)


def _on_signal(signum: int, frame: Any) -> None:
    _RUN["signal"] = signum
    if _RUN["critical"]:
        _RUN["deferred"] = signum  # inside the final rename: act right after it
        return
    raise _Interrupted(signum)


def _check_signal() -> None:
    """A signal that arrived while C++ code ran and was absorbed there ends the run."""
    if _RUN["signal"] is not None:
        raise _Interrupted(_RUN["signal"])


class _Deferred:
    """Context manager: signals during the rename of the output set act after it."""

    def __enter__(self):
        _RUN["critical"] = True
        return self

    def __exit__(self, exc_type, exc, tb):
        _RUN["critical"] = False
        if exc_type is None and _RUN["deferred"] is not None:
            _set_phase("done")
            raise _Interrupted(_RUN["deferred"])
        return False


def _run_captured(work) -> tuple[int, str, str]:
    """Run ``work()`` as main() would: (exit code, stdout text, stderr text), never raising."""
    import contextlib
    import io

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = _guarded(work)
        except Exception as exc:  # a bug: still one line, never a traceback on the terminal
            print(f"{PROG}: error: internal error {type(exc).__name__}: "
                  f"{' '.join(str(exc).split())} while {_RUN['phase']}", file=sys.stderr)
            code = 1
    return code, out.getvalue(), err.getvalue()


def _child(work, conn, shared) -> None:
    import ctypes
    import signal

    try:  # die with the parent (Linux): no orphan that writes a set after a SIGKILL
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        pass
    _RUN.update(phase="starting", signal=None, critical=False, deferred=None, shared=shared)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _on_signal)
    conn.send(_run_captured(work))
    conn.close()


def _supervised(work) -> int:
    """Run ``work`` in a forked child (see above); in-process where fork is unavailable."""
    import multiprocessing
    import os
    import signal

    try:
        ctx = multiprocessing.get_context("fork")
    except ValueError:
        return work()
    shared = ctx.Value("i", 0, lock=False)
    receiver, sender = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(work, sender, shared), daemon=True)
    old = {sig: signal.signal(sig, _note_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        proc.start()
        sender.close()
        received, killed_at = None, None
        import time

        while received is None:
            if receiver.poll(0.05):
                try:
                    received = receiver.recv()
                except EOFError:
                    break
                break
            if not proc.is_alive() and not receiver.poll(0):
                break
            if _RUN["signal"] is not None:
                if killed_at is None:
                    killed_at = time.monotonic()
                    os.kill(proc.pid, _RUN["signal"])  # the same signal: stops in Python code
                elif (_PHASES[shared.value] != "writing"
                      and time.monotonic() - killed_at > _GRACE_S):
                    proc.kill()  # stuck in IPOPT: nothing written yet
                    proc.join()
                    break
        proc.join()
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    phase = _PHASES[shared.value]
    if _RUN["signal"] is not None:
        said = ([line for line in received[2].splitlines() if line.startswith(f"{PROG}: ")
                 and "interrupted" in line] if received is not None else [])
        if said:  # the child's own line (not CasADi's warnings about the interrupt)
            print(said[-1], file=sys.stderr)
        else:
            _RUN["phase"] = phase
            print(f"{PROG}: {_interrupted_line(_RUN['signal'])}", file=sys.stderr)
        return 128 + int(_RUN["signal"])
    if received is None:
        print(f"{PROG}: error: the solver process ended unexpectedly (exit status "
              f"{proc.exitcode}) while {phase}; nothing written", file=sys.stderr)
        return 1
    code, out, err = received
    sys.stdout.write(out)
    sys.stderr.write(err)
    return code


def _note_signal(signum: int, frame: Any) -> None:
    _RUN["signal"] = signum


def _interrupted_line(signum: int) -> str:
    import signal

    name = signal.Signals(signum).name
    phase = _RUN["phase"]
    if phase == "done":
        return f"interrupted ({name}) after the output set was written"
    what = {"solving": "while solving", "verifying": "during the replay check",
            "writing": "while writing the output", "starting": "while starting",
            "simulating": "while simulating"}
    tail = ("--out keeps its previous content" if phase == "writing" else "nothing written")
    return f"interrupted ({name}) {what.get(phase, phase)}; {tail}"


def _cmd_sweep(args: argparse.Namespace) -> int:
    """``supercav sweep FILE`` runs a sweep; ``supercav sweep --plot DIR`` redraws its maps."""
    import os
    import tempfile
    from pathlib import Path

    from supercav import plots, sweep

    def save_maps(table, out: Path, axes: list[str]) -> list[str]:
        x = "depth" if "depth" in axes else (axes[0] if axes else "depth")
        rest = [a for a in axes if a != x]
        y = "speed" if "speed" in rest else (rest[0] if rest else None)
        names = []
        for name, fig in plots.sweep_figures(table, x, y).items():
            fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=out)
            os.close(fd)
            try:
                fig.savefig(tmp, format="png", dpi=120)
                os.replace(tmp, out / name)
            except BaseException:
                os.unlink(tmp)
                raise
            names.append(name)
        return names

    def axes_of(out: Path) -> list[str]:
        try:
            return list(json.loads((out / "sweep.json").read_text()).get("axes", []))
        except (OSError, ValueError):
            return []

    if args.plot is not None:
        if args.file is not None:
            raise CliError("give either a sweep FILE or --plot DIR, not both")
        out = Path(args.plot)
        table = sweep.read_results(out)
        names = save_maps(table, out, axes_of(out))
        if args.json:
            print(json.dumps({"out": str(out), "files": names, "cases": table.num_rows}))
        else:
            print(f"{table.num_rows} cases from {out}/results: wrote {', '.join(names)}")
        return 0
    if args.file is None:
        raise CliError("the sweep FILE is required (or --plot DIR)")
    if args.scheduler is not None and args.workers is not None:
        raise CliError("--workers starts a local cluster; it cannot be used with --scheduler")
    spec = sweep.load_spec(args.file)  # every input check before any work
    out = Path(args.out)
    client = None
    if args.scheduler is not None:
        from distributed import Client

        try:
            client = Client(args.scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise CliError(f"--scheduler: cannot connect to {args.scheduler!r}: "
                           f"{exc}") from None
    try:
        table = sweep.run(spec, client=client, out=out, resume=args.resume,
                          progress=not args.json, workers=args.workers or 2)
    finally:
        if client is not None:
            client.close()
    names = save_maps(table, out, [n for n, _ in spec.axes])
    rows = table.to_pylist()
    counts: dict[str, int] = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    others = [r for r in rows if r["status"] != "optimal"]
    if args.json:
        print(json.dumps(_json_safe({
            "out": str(out), "cases": len(rows), "counts": counts,
            "files": ["results/", "summary.csv", "sweep.json", *names],
            "not_optimal": [{"case_id": r["case_id"], "status": r["status"],
                             "message": r["message"],
                             **{c: r[c] for c in spec.columns}} for r in others]})))
    else:
        print(f"Sweep {spec.name}: {len(rows)} cases, "
              + ", ".join(f"{n} {s}" for s, n in sorted(counts.items())))
        for r in others:
            inputs = ", ".join(f"{c}={r[c]}" for c in spec.columns)
            print(f"  {r['case_id']} ({inputs}): {r['status']}: {r['message']}")
        print(f"  files  {out}/: results/, summary.csv, sweep.json, {', '.join(names)}")
    if others:
        print(f"{PROG}: error: {len(others)} of {len(rows)} cases not optimal; see "
              f"{out}/summary.csv", file=sys.stderr)
        return 1
    return 0


# --------------------------------------------------------------------------------------------
# Parser
# --------------------------------------------------------------------------------------------
def _cmd_guide(args: argparse.Namespace) -> int:
    """``supercav guide``: closed-loop receding-horizon guidance of the dive in a perturbed plant
    (supercav.manoeuvres.guidance); exit 0 reached, 1 missed or failed, 2 bad input."""
    from pathlib import Path

    from supercav.manoeuvres import guidance as gd
    from supercav.manoeuvres.dive import DiveConfig

    g = gd.load_guidance_config(args.config) if args.config else gd.GuidanceConfig()
    kw: dict[str, Any] = {}
    if args.mismatch:
        kw.update(gd.parse_assignments(args.mismatch, gd.MISMATCH_KEYS, "--mismatch", True))
    if args.offset:
        for k, v in gd.parse_assignments(args.offset, gd.OFFSET_KEYS, "--offset", False).items():
            kw[gd.OFFSET_KEYS[k][0]] = v
    for name in ("period", "seed", "nodes"):
        if getattr(args, name) is not None:
            kw[name] = getattr(args, name)
    if args.cavity is not None:
        kw["cavity"] = args.cavity
    g = gd.guidance_config_from_dict(kw, g)
    dive = DiveConfig(depth=args.depth)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CliError(f"--out: {out} exists and is not a directory")
    result = gd.run_guidance(dive, g)
    record = _json_safe(result.summary())
    if not args.json:
        _print_table(f"guide: {record['status']}", {
            k: record[k] for k in ("final_time_s", "nominal_time_s", "depth_error_m",
                                   "pitch_error_deg", "deflection_error_deg",
                                   "max_immersion_m", "steps", "failed_steps")})
        _print_table("open loop (nominal plan in the same plant)", record["open_loop"])
        _print_table("per-step solve time [s]", record["step_solve_s"])
        print(record["message"])
    import os
    import tempfile

    from supercav import plots
    from supercav.io import write_csv_atomic, write_json_atomic

    out.mkdir(parents=True, exist_ok=True)
    files = []
    write_csv_atomic(out / "trajectory.csv", *result.trajectory_table())
    files.append("trajectory.csv")
    for name, make in (("guidance.png", plots.guidance_figure),
                       ("solve_times.png", plots.guidance_solve_time_figure)):
        fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=out)
        os.close(fd)
        try:
            make(result).savefig(tmp, format="png", dpi=110)
            os.replace(tmp, out / name)
            files.append(name)
        except BaseException:
            os.unlink(tmp)
            raise
    record["files"] = files + ["result.json"]
    write_json_atomic(out / "result.json", record)
    if args.json:
        print(json.dumps(record))
    return 0 if record["status"] == "reached" else 1


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, description="Optimal manoeuvres of supercavitating vehicles.")
    sub = parser.add_subparsers(dest="command", title="commands", parser_class=_Parser)

    def vehicle_option(p: argparse.ArgumentParser) -> None:
        p.add_argument("--vehicle", metavar="NAME|FILE.toml",
                       help="vehicle preset (paper, dk2003) or TOML file overriding vehicle "
                            "parameters (keys of VehicleParams); default: paper")

    def flight_options(p: argparse.ArgumentParser, speed_default=85.0, note="") -> None:
        p.add_argument("--speed", type=_number(0.0, 1000.0, "m/s", lo_open=True),
                       default=speed_default,
                       help=f"flight speed [m/s] (default {note or '85, paper sec. 4'})")
        p.add_argument("--pitch", metavar="DEG", default=0.0,
                       type=_number(-_PITCH_LIMIT_DEG, _PITCH_LIMIT_DEG, "deg",
                                    lo_open=True, hi_open=True),
                       help="trim pitch angle [deg] (default 0)")

    # --- trim
    p = sub.add_parser("trim", help="level trim flight: thrust and control angles (alone: both "
                                     "vehicle presets against their published trims)")
    flight_options(p, None, "the preset's design speed; with neither --speed nor --vehicle "
                            "both presets are compared with their published trims")
    vehicle_option(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_trim)

    # --- simulate
    p = sub.add_parser("simulate", help="forward simulation from trim (delay system)")
    p.add_argument("--controls", choices=["trim"], default="trim",
                   help="control law: 'trim' = trim controls held, plus the optional step below")
    p.add_argument("--duration", metavar="S", default=3.0,
                   type=_number(0.0, _MAX_DURATION_S, "s", lo_open=True),
                   help="simulated time [s] (default 3)")
    p.add_argument("--fin-step", metavar="DEG", default=0.0,
                   type=_number(-_MAX_STEP_DEG, _MAX_STEP_DEG, "deg"),
                   help="increment of the fin angle delta_F [deg] from --step-time (default 0)")
    p.add_argument("--cavitator-step", metavar="DEG", default=0.0,
                   type=_number(-_MAX_STEP_DEG, _MAX_STEP_DEG, "deg"),
                   help="increment of the cavitator angle delta_N [deg] from --step-time")
    p.add_argument("--step-time", metavar="S", default=0.1,
                   type=_number(0.0, _MAX_DURATION_S, "s"),
                   help="start of the step [s] (default 0.1)")
    p.add_argument("--step-duration", metavar="S", default=None,
                   type=_number(0.0, _MAX_DURATION_S, "s", lo_open=True),
                   help="length of the step [s]: a pulse; default: held to the end")
    flight_options(p)
    vehicle_option(p)
    p.add_argument("--out", metavar="FILE.csv",
                   help="write the trajectory (t, states, controls, contact loads) as CSV")
    p.add_argument("--json", action="store_true", help="print one JSON summary object")
    p.set_defaults(func=_cmd_simulate)

    # --- dive
    from supercav.manoeuvres.config import MAX_DEPTH_M, MIN_DEPTH_M, DiveConfig

    d = DiveConfig()
    p = sub.add_parser("dive", help="minimum-time diving manoeuvre (paper sec. 4) by TDGPM")
    p.add_argument("--depth", metavar="M", default=None,
                   type=_number(MIN_DEPTH_M, MAX_DEPTH_M, "m"),
                   help=f"depth change [m] (default {d.depth:g}, paper sec. 4)")
    p.add_argument("--nodes", metavar="N1,N2,...", default=None, type=_node_list,
                   help="LG nodes of each solve stage, each warm-started from the previous "
                        f"(default {','.join(map(str, d.nodes))}, paper sec. 4)")
    p.add_argument("--samples", metavar="M", default=None, type=_sample_count,
                   help="samples of the delay window [t - 2L/V, t] (default "
                        f"{d.samples}, integer >= 3)")
    p.add_argument("--formulation", choices=["rate", "box"], default=None,
                   help="'rate': deflections are states and their rates the controls; 'box': "
                        f"deflections are the controls (default {d.formulation})")
    p.add_argument("--cavity", choices=["delayed", "quasi-steady"], default=None,
                   help="'delayed' (time-delay cavity, paper sec. 2.2) or 'quasi-steady' (no "
                        f"memory) (default {d.cavity})")
    p.add_argument("--vehicle", metavar="NAME|FILE.toml",
                   help="vehicle preset (paper, dk2003) or TOML file overriding vehicle "
                        "parameters (keys of VehicleParams; default: paper Table 1)")
    p.add_argument("--mesh", choices=["paper", "auto"], default=None,
                   help="'paper': the --nodes stages on one global segment each (paper sec. 4); "
                        "'auto': the first stage, then the hp-adaptive mesh with the state "
                        f"bounds held between the nodes too (default {d.mesh}; "
                        "docs/reproduction.md)")
    p.add_argument("--tolerance", metavar="TOL", default=None,
                   type=_number(0.0, 0.1, "", lo_open=True),
                   help=f"--mesh auto: relative error per segment (default {d.tolerance:g})")
    p.add_argument("--jit", action="store_true", default=None,
                   help="compiled kernels: C by the system compiler, cached under "
                        "~/.cache/supercav/kernels (the first use compiles for ~20 s; later "
                        "solves are about 2x faster; same optimum; default off, or the "
                        "environment variable SUPERCAV_JIT=1)")
    p.add_argument("--config", metavar="FILE.toml",
                   help="dive configuration TOML (DiveConfig keys, [bounds] with NAME_deg for "
                        "angles, [ipopt] options); explicit options above override it "
                        "(default: none)")
    p.add_argument("--out", metavar="DIR", default=_DIVE_OUT,
                   help="directory for result.json, trajectory.csv and the PNG figures "
                        f"(default {_DIVE_OUT})")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object instead of the table (default: table)")
    p.add_argument("--no-verify", action="store_true",
                   help="skip the forward-simulation check of the solution; the status is then "
                        "'unverified' and the exit code 1 (default: verify)")
    p.add_argument("--overwrite-failed", action="store_true",
                   help="let a non-optimal result replace an optimal set in --out (default: it "
                        "is written beside it, in DIR.<status>)")
    p.set_defaults(func=_cmd_dive)

    # --- plan
    p = sub.add_parser("plan", help="any manoeuvre from a spec TOML (docs/manoeuvres.md)")
    p.add_argument("spec", metavar="SPEC.toml",
                   help="manoeuvre spec: [start], [[phase]] with [phase.end], [phase.bounds], "
                        "[phase.path]; e.g. examples/manoeuvres/climb.toml")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="directory for result.json, trajectory.csv and the PNG figures "
                        "(default out/plan/<spec name>)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object instead of the table (default: table)")
    p.set_defaults(func=_cmd_plan)

    # --- sweep
    p = sub.add_parser("sweep", help="envelope sweep of dives on a Dask cluster (docs/sweep.md)")
    p.add_argument("file", nargs="?", metavar="FILE.toml", default=None,
                   help="sweep file: [base] dive keys, [axes] NAME = [values], [[cases]]")

    def worker_count(text: str) -> int:
        if not text.strip().isdigit() or not 1 <= int(text) <= 512:
            raise argparse.ArgumentTypeError(f"must be an integer in [1, 512], got {text!r}")
        return int(text)

    p.add_argument("--workers", metavar="K", default=None, type=worker_count,
                   help="worker processes of the local Dask cluster (default 2)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="address of an existing Dask scheduler (default: a local cluster)")
    p.add_argument("--out", metavar="DIR", default="out/sweep",
                   help="directory for results/ (Parquet), summary.csv and the maps "
                        "(default out/sweep)")
    p.add_argument("--resume", action="store_true",
                   help="keep the rows already in --out and compute only the missing cases")
    p.add_argument("--plot", metavar="DIR", default=None,
                   help="redraw the maps of the sweep saved in DIR, without solving")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object, no progress bar (default: table and bar)")
    p.set_defaults(func=_cmd_sweep)

    # --- guide
    p = sub.add_parser("guide", help="closed-loop receding-horizon guidance of the dive in a "
                                     "perturbed plant")
    p.add_argument("--depth", metavar="M", default=20.0,
                   type=_number(MIN_DEPTH_M, MAX_DEPTH_M, "m"),
                   help="depth change [m] (default 20)")
    p.add_argument("--mismatch", metavar="K=V,...", default=None,
                   help="plant parameter errors, relative (+5%% or 0.05): mass, inertia, sigma, "
                        "cavitator_drag, fin_lift (default none)")
    p.add_argument("--offset", metavar="K=V,...", default=None,
                   help="initial offsets: depth (m, deeper), pitch (deg), speed (m/s) "
                        "(default none)")
    p.add_argument("--period", metavar="S", default=None,
                   type=_number(0.005, 1.0, "s"), help="control period [s] (default 0.05)")
    p.add_argument("--nodes", metavar="N", default=None, type=int,
                   help="LG nodes in each of the horizon's 4 graded segments (default 4,4,5,6)")
    p.add_argument("--seed", metavar="N", default=None, type=int,
                   help="seed of the measurement noise (default 1)")
    p.add_argument("--cavity", choices=["delayed", "quasi-steady"], default=None,
                   help="cavity model of the planner in the loop (default delayed)")
    p.add_argument("--config", metavar="FILE.toml",
                   help="guidance TOML (GuidanceConfig keys, [mismatch], [offset], "
                        "[[disturbance]] start_s duration_s force_y_N); options above override")
    p.add_argument("--out", metavar="DIR", default="out/guide",
                   help="directory for result.json, trajectory.csv, figures (default out/guide)")
    p.add_argument("--json", action="store_true", help="print one JSON object (default: table)")
    p.set_defaults(func=_cmd_guide)

    return parser


def _guarded(work) -> int:
    """``work()`` with the CLI's error policy: one line, exit 2 for bad input, 1 otherwise."""
    import signal

    try:
        try:
            return int(work())
        except (CliError, ValueError) as exc:
            _check_signal()
            print(f"{PROG}: error: {' '.join(str(exc).split())}", file=sys.stderr)
            return 2
        except RuntimeError as exc:
            _check_signal()
            print(f"{PROG}: error: {' '.join(str(exc).split())}", file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            raise _Interrupted(signal.SIGINT) from None
    except _Interrupted as exc:
        print(f"{PROG}: {_interrupted_line(exc.signum)}", file=sys.stderr)
        return 128 + int(exc.signum)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``supercav`` command; return the exit status (0 ok, 1 not optimal / failed,
    2 bad input, 128 + signal number when interrupted by SIGINT (130) or SIGTERM (143))."""
    import signal
    import threading

    _RUN.update(phase="starting", signal=None, critical=False, deferred=None, shared=None)
    handlers = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            handlers[sig] = signal.signal(sig, _on_signal)

    def work() -> int:
        parser = build_parser()
        args = parser.parse_args(None if argv is None else list(argv))
        if getattr(args, "func", None) is None:
            parser.print_help()
            return 0
        return int(args.func(args))

    try:
        return _guarded(work)
    finally:
        for sig, old in handlers.items():
            signal.signal(sig, old)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
