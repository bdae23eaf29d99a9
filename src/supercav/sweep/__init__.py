"""Envelope sweeps: many dives or manoeuvres over a grid of inputs, run on ``dask.distributed``,
streamed to Parquet (docs/sweep.md).

A sweep is a :class:`SweepSpec`: a base dive configuration (any key ``supercav dive --config``
reads, plus ``params.NAME`` for vehicle parameters) or a base manoeuvre spec file (``[base]
spec = "examples/manoeuvres/climb.toml"``, axes addressing its keys: ``start.depth``,
``phase[0].end.depth``, ``phase[0].bounds.delta_N_max_deg``, ...) and axes whose product,
together with an optional explicit list of cases, gives the cases. :func:`run` ships every
case as a small plain record (a dict of numbers and strings) to the workers of a Dask cluster,
where :func:`_solve_case` solves and replays it (``supercav.pipeline``); nothing CasADi
crosses a process boundary. Rows stream into ``DIR/results/part-*.parquet`` (one file per
batch, each written atomically), and ``DIR/summary.csv`` is rewritten (atomically) after
every batch; ``resume=True`` recomputes only the cases that have no row yet.

Status of a row: the earned status of ``report.assess``, the one rule of every command:
``"optimal"`` only when IPOPT returned Solve_Succeeded in every stage AND the forward replay
(``verify_dive``) ends within 0.1 m in depth, 0.2 deg in pitch and 0.5 % in speed of the
collocated end state AND every bound holds between the nodes to 1 %; ``"acceptable"`` when a
stage stopped at IPOPT's acceptable level, or paper mode exceeds a bound between its nodes;
``"unverified"`` when the replay misses (or was not run); ``"failed"`` otherwise (no
convergence, trim failure, a worker that died twice), with the reason in ``message``.

Modules: ``keys`` (what a key addresses), ``spec`` (the sweep file), ``worker`` (one case ->
one row), ``files`` (schema, Parquet, summary.csv), ``driver`` (the Dask run).
"""

from .driver import local_cluster, run
from .files import _dedupe, _to_table, read_results, schema
from .keys import _RUNTIME_KEYS, build_config
from .spec import Case, SweepSpec, load_spec, spec_from_dict
from .worker import CACHE as _CACHE
from .worker import case_status as _case_status
from .worker import empty_row as _empty_row
from .worker import run_case as _run_case
from .worker import solve_case as _solve_case
from .worker import structure_key as _structure_key

__all__ = [
    "SweepSpec",
    "Case",
    "load_spec",
    "spec_from_dict",
    "run",
    "read_results",
    "local_cluster",
    "build_config",
    "schema",
]
# old private names, kept for callers of the single module this package replaced
_PRIVATE = (_RUNTIME_KEYS, _CACHE, _case_status, _empty_row, _run_case, _solve_case,
            _structure_key, _dedupe, _to_table)
