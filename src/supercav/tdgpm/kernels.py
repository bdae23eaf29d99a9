"""Kernels: an NLP assembled from small SX Functions and their exact local derivatives.

The transcription writes every constraint row and objective term as an instance of a *kernel*, a
small SX Function ``k(v, d, p)`` of a few local decision variables ``v = w[idx]`` (gathered by an
index row), numeric per-instance data ``d`` and the runtime parameters ``p``. A :class:`Block` is
one kernel with the index and data rows of all its instances (dymos' ``GridData`` spirit: the mesh
as plain index arrays). The size of a kernel does not depend on the mesh; only the number of
instances does.

:func:`assemble` turns a list of blocks into the five Functions IPOPT needs -- f, g, grad f,
jac g and the upper triangle of the Lagrangian Hessian -- each one MX graph of ``map`` calls of
the kernels (or of their symbolic Jacobians / Hessians, derived once per kernel), followed by a
constant sparse scatter into the global sparsity. No symbolic work touches the whole NLP, so the
build time is that of the kernels (independent of the mesh) plus index bookkeeping in NumPy.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import stat
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

__all__ = ["Block", "assemble", "Assembled", "jit_enabled", "jit_cache_dir", "JIT_FLAGS"]

# Compiled kernels (optional, off by default): every kernel and its Jacobian / Hessian Functions
# are generated as C, compiled with the system C compiler into a shared library and loaded with
# ``casadi.external``; the library is cached on disk under a hash of the kernel (its serialized SX
# Function, the CasADi version and the flags), so a kernel is compiled once per machine. Measured
# on the dive (benchmarks/README.md): the Lagrangian Hessian 5.5 -> 0.9 ms per evaluation at
# N = 20, bitwise the same values.
JIT_FLAGS = tuple(os.environ.get("SUPERCAV_JIT_FLAGS", "-O1").split()) + ("-fPIC", "-shared")
_JIT_VERSION = "2"  # bump when the generated code's layout changes (2: a verified record)
_NOTICED: set = set()  # the reasons already told on stderr in this process (once each)


def _notice(key: str, text: str) -> None:
    """One line on stderr, once per process for each ``key``."""
    if key not in _NOTICED:
        _NOTICED.add(key)
        print(f"supercav: {text}", file=sys.stderr, flush=True)


def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _unsafe(path: Path) -> str | None:
    """Why ``path`` may not be trusted (None: it may): not a regular file or directory (a
    symbolic link), not owned by the current user, or writable by the group or the world."""
    try:
        st = os.lstat(path)
    except OSError as err:
        return f"{path.name}: {err.strerror}"
    if not (stat.S_ISREG(st.st_mode) or stat.S_ISDIR(st.st_mode)):
        return f"{path.name} is not a regular file"
    if hasattr(os, "getuid") and st.st_uid != os.getuid():
        return f"{path.name} is not owned by the current user"
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return f"{path.name} is writable by the group or others"
    return None


def jit_enabled(jit=None) -> bool:
    """``jit`` if given, else the environment variable SUPERCAV_JIT (1 / yes / true / on)."""
    if jit is None:
        jit = os.environ.get("SUPERCAV_JIT", "").strip().lower() in ("1", "yes", "true", "on")
    return bool(jit)


def jit_cache_dir() -> Path:
    """SUPERCAV_CACHE (or ~/.cache/supercav) / kernels."""
    base = os.environ.get("SUPERCAV_CACHE") or os.path.join(os.path.expanduser("~"), ".cache",
                                                            "supercav")
    return Path(base) / "kernels"


def _compiler():
    cc = os.environ.get("CC", "cc")
    return shutil.which(cc) or shutil.which("gcc") or shutil.which("clang")


@dataclass(frozen=True)
class Block:
    """Instances of one kernel. ``fn(v[nv], d[nd], p[np]) -> out[k]`` (an SX Function);
    ``idx`` (n_inst x nv) indices into the decision vector (a row may repeat an index: the
    derivatives are summed);
    ``data`` (n_inst x nd) numeric data; ``objective``: the output (k = 1) is added to the
    objective instead of forming constraint rows."""

    name: str
    fn: ca.Function
    idx: np.ndarray
    data: np.ndarray
    objective: bool = False
    # (fn_h, v_idx, d_idx): the same Hessian from a smaller kernel fn_h(v[v_idx], d[d_idx], p)
    # (fn - fn_h is linear in v), e.g. the collocation defect without its D X part: fn_h does
    # not depend on the segment's degree, so its Hessian is derived (and compiled) once for all
    hess_part: tuple | None = None

    @property
    def n_inst(self) -> int:
        return int(self.idx.shape[0])

    @property
    def n_out(self) -> int:
        return int(self.fn.size1_out(0))


@dataclass(frozen=True)
class Assembled:
    """The NLP Functions (all ``(x, p, ...)``, CasADi's nlpsol naming) and the constraint count."""

    f: ca.Function
    g: ca.Function
    grad_f: ca.Function
    jac_g: ca.Function
    hess_lag: ca.Function
    n_g: int
    row_offsets: tuple[int, ...]  # first g row of every constraint block, in block order
    n_compiled: int = 0  # kernels evaluated as compiled C (jit), the others in CasADi's SX VM


def _csc(nrow: int, ncol: int, rows: np.ndarray, cols: np.ndarray):
    """Unique (row, col) pairs in CSC order, the Sparsity and the slot of every input pair."""
    key = cols.astype(np.int64) * nrow + rows.astype(np.int64)
    uniq, inv = np.unique(key, return_inverse=True)
    r = (uniq % nrow).astype(np.int64)
    c = (uniq // nrow).astype(np.int64)
    colind = np.zeros(ncol + 1, dtype=np.int64)
    np.add.at(colind, c + 1, 1)
    colind = np.cumsum(colind)
    sp = ca.Sparsity(nrow, ncol, colind.tolist(), r.tolist())
    return sp, inv.astype(np.int64), uniq.size


def _summing(n_out: int, slots: np.ndarray, weights: np.ndarray | None = None) -> ca.DM:
    """Constant sparse matrix S (n_out x len(slots)) with S[slots[j], j] = weights[j] (or 1)."""
    n = slots.size
    sp = ca.Sparsity(n_out, n, list(range(n + 1)), slots.tolist())
    return ca.DM(sp, np.ones(n) if weights is None else np.asarray(weights, dtype=float))


def _nz(expr: ca.MX) -> ca.MX:
    """All structural nonzeros of an MX matrix as a dense column (column-major)."""
    return ca.sparsity_cast(expr, ca.Sparsity.dense(expr.nnz(), 1))


_MEMO: dict = {}  # (unit key, cache dir or None) -> (Functions, compiled): once per process
_MEMO_SIZE = 64  # entries kept (oldest dropped first); ours


def _unit_key(kind: str, fn: ca.Function, n_p: int) -> str:
    """Hash of a kernel unit: what it derives (kind), the kernel (its serialized SX Function),
    the CasADi version and the compiler flags."""
    h = hashlib.sha256()
    for part in (_JIT_VERSION, ca.__version__, " ".join(JIT_FLAGS), kind, str(n_p),
                 fn.serialize()):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()[:32]


class _Unit:
    """The derivative Functions of one SX kernel Function: ``"fj"`` (fn and its Jacobian
    ``jac`` (v, d, p) -> (out, dout/dv)) or ``"h"`` (``hess`` (v, d, p, lam) ->
    triu(d2 lam.out/dv2)); SX Functions, or compiled ones (``compiled``) loaded from the cache
    or compiled into it. Memoised per process by the unit's hash."""

    _NAMES = {"fj": ("fn", "jac"), "h": ("hess",)}

    def __init__(self, kind: str, fn: ca.Function, n_p: int, jit: bool):
        self.kind, self.src, self.n_p, self.jit = kind, fn, n_p, jit
        self.key = _unit_key(kind, fn, n_p)
        self.path = jit_cache_dir() / f"k_{self.key}.so"
        self.record = self.path.with_suffix(".json")  # SHA-256 of the C source, flags, library
        self._job = None
        self._memo_key = (self.key, str(self.path.parent) if jit else None)
        memo = _MEMO.get(self._memo_key)
        if memo is not None:
            self.funcs, self.compiled = memo
            return
        self.compiled = False
        if jit and self._load():
            return
        self.funcs = self._derive()
        if jit:
            self._start_compile()
        else:
            self._remember()

    def _remember(self):
        _MEMO[self._memo_key] = (self.funcs, self.compiled)
        while len(_MEMO) > _MEMO_SIZE:
            _MEMO.pop(next(iter(_MEMO)))

    def _derive(self) -> dict:
        fn = self.src
        nv, nd = fn.size1_in(0), fn.size1_in(1)
        v, d, p = ca.SX.sym("v", nv), ca.SX.sym("d", nd), ca.SX.sym("p", self.n_p)
        out = fn(v, d, p)
        if self.kind == "fj":
            J = ca.jacobian(out, v)
            return {"fn": fn, "jac": ca.Function(f"{fn.name()}_jac", [v, d, p], [out, J])}
        lam = ca.SX.sym("lam", out.numel())
        H = ca.triu(ca.hessian(ca.dot(lam, out), v)[0])
        return {"hess": ca.Function(f"{fn.name()}_hess", [v, d, p, lam], [H])}

    def verify(self) -> str | None:
        """Why the cached library may not be loaded (None: it may). The cache directory, the
        library and its record must be the current user's and not group/world-writable; the
        record (written after the compile) must name this unit's key, the compiler flags and
        the SHA-256 of the generated C source, and the library's SHA-256 must be the recorded
        one (a library changed after its compile is not loaded)."""
        for f in (self.path.parent, self.path, self.record):
            why = _unsafe(f)
            if why is not None:
                return why
        try:
            rec = json.loads(self.record.read_text())
        except (OSError, ValueError):
            return f"{self.record.name} is not a readable record"
        if not isinstance(rec, dict) or rec.get("key") != self.key:
            return f"{self.record.name} is the record of another kernel"
        if rec.get("flags") != list(JIT_FLAGS) or not rec.get("source_sha256"):
            return f"{self.record.name} records other compile options"
        if rec.get("library_sha256") != _sha256_file(self.path):
            return f"{self.path.name} does not match its recorded SHA-256"
        return None

    def _load(self) -> bool:
        """Load the cached library of this unit; False if there is none (or it is unusable:
        :meth:`verify` refused it -- said once on stderr -- or it does not load)."""
        if not self.path.is_file():
            return False
        why = self.verify()
        if why is not None:
            _notice(f"reject:{self.path}", f"cached kernel not loaded ({why}); compiling it "
                                           f"again")
            return False
        try:
            funcs = {n: ca.external(f"k{n}", str(self.path)) for n in self._NAMES[self.kind]}
        except Exception:  # a corrupt or foreign file: compile it again
            return False
        self.funcs, self.compiled = funcs, True
        self._remember()
        return True

    def _start_compile(self):
        """Generate C for the unit's Functions into a temporary directory of the cache; the
        compile itself runs in :func:`_compile_all` (all units of a build, as many at once as
        there are cores), then :meth:`finish` moves the library into the cache (atomically) and
        loads it. Without a working C compiler the SX Functions stay."""
        cc = _compiler()
        if cc is None:
            self._remember()
            return
        try:
            self.path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
            tmp = tempfile.mkdtemp(dir=self.path.parent, prefix=".build-")
            src = Path(tmp) / "k.c"
            cg = ca.CodeGenerator("k.c", {"with_header": False})
            for n in self._NAMES[self.kind]:
                cg.add(_renamed(self.funcs[n], f"k{n}"))
            code = cg.dump()
            src.write_text(code)
        except OSError:
            self._remember()
            return
        lib = Path(tmp) / "k.so"
        self._source_sha = hashlib.sha256(code.encode()).hexdigest()
        self._job = ([cc, *JIT_FLAGS, str(src), "-o", str(lib), "-lm"], tmp, lib)

    def compile(self) -> bool:
        """Run the compile prepared by :meth:`_start_compile` (True: the library was built)."""
        if self._job is None:
            return False
        cmd, _tmp, _lib = self._job
        try:
            return subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                  timeout=3600).returncode == 0
        except (OSError, subprocess.SubprocessError):
            return False

    def finish(self, built: bool):
        """Move a library that :meth:`compile` built into the cache and load it."""
        job, self._job = self._job, None
        if job is None:
            return
        _cmd, tmp, lib = job
        try:
            if built:
                os.chmod(lib, 0o600)  # the user's alone, whatever the umask
                rec = {"key": self.key, "flags": list(JIT_FLAGS), "casadi": ca.__version__,
                       "source_sha256": self._source_sha, "library_sha256": _sha256_file(lib)}
                rtmp = Path(tmp) / "k.json"
                rtmp.write_text(json.dumps(rec))
                os.chmod(rtmp, 0o600)
                # atomic renames, the library first: a reader in between finds a library whose
                # record does not match (and compiles it again), never a record that vouches for
                # an unfinished library
                os.replace(lib, self.path)
                os.replace(rtmp, self.record)
        except OSError:
            pass
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        if not self._load():
            self._remember()  # compile failed: keep the SX Functions


def _compile_all(units: list[_Unit]):
    """Compile the prepared units, as many at once as there are cores, and load them."""
    todo = [u for u in units if u._job is not None]
    if not todo:
        return
    print(f"supercav: compiling {len(todo)} kernel{'s' if len(todo) != 1 else ''} (once per "
          f"machine, cached in {todo[0].path.parent}) ...", file=sys.stderr, flush=True)
    workers = max(1, min(len(todo), os.cpu_count() or 1))
    tic = time.perf_counter()
    with ThreadPoolExecutor(max_workers=workers) as pool:
        built = list(pool.map(_Unit.compile, todo))
    for u, ok in zip(todo, built, strict=True):
        u.finish(ok)
    print(f"supercav: compiled {sum(built)} of {len(todo)} kernels in "
          f"{time.perf_counter() - tic:.1f} s", file=sys.stderr, flush=True)


class _Kernel:
    """A block's kernel with its derivative Functions: ``fn``, ``jac`` (unit "fj" of the block's
    kernel) and ``hess`` (unit "h" of the kernel or of its ``hess_part``, whose local variables
    are ``hv`` and data ``hd`` of the kernel's, None: all)."""

    def __init__(self, block: Block, n_p: int, jit: bool = False):
        self.nv = block.fn.size1_in(0)
        self.k = block.fn.numel_out(0)
        self.fj = _Unit("fj", block.fn, n_p, jit)
        if block.hess_part is None:
            self.h = _Unit("h", block.fn, n_p, jit)
            self.hv = self.hd = None
        else:
            fn_h, hv, hd = block.hess_part
            self.h = _Unit("h", fn_h, n_p, jit)
            self.hv = np.asarray(hv, dtype=np.int64)
            self.hd = np.asarray(hd, dtype=np.int64)

    @property
    def units(self) -> tuple[_Unit, _Unit]:
        return self.fj, self.h

    @property
    def compiled(self) -> bool:
        return self.fj.compiled and self.h.compiled

    @property
    def fn(self) -> ca.Function:
        return self.fj.funcs["fn"]

    @property
    def jac(self) -> ca.Function:
        return self.fj.funcs["jac"]

    @property
    def hess(self) -> ca.Function:
        return self.h.funcs["hess"]

    @property
    def spJ(self) -> ca.Sparsity:
        return self.jac.sparsity_out(1)

    @property
    def spH(self) -> ca.Sparsity:
        return self.hess.sparsity_out(0)


def _renamed(fn: ca.Function, name: str) -> ca.Function:
    """``fn`` under another name (the symbol in the generated library)."""
    return ca.Function(name, fn.sx_in(), fn.call(fn.sx_in()), fn.name_in(), fn.name_out())


def assemble(blocks: list[Block], n_w: int, n_p: int, name: str = "tdgpm",
             jit: bool = False) -> Assembled:
    """Build the NLP Functions of ``blocks`` over a decision vector of ``n_w`` entries; with
    ``jit`` the kernels are compiled C (cached on disk, see :func:`jit_cache_dir`) where a C
    compiler is found, else SX Functions."""
    w = ca.MX.sym("x", n_w)
    p = ca.MX.sym("p", n_p)
    lam_f = ca.MX.sym("lam_f")
    cons = [b for b in blocks if not b.objective]
    offsets, row = [], 0
    for b in cons:
        offsets.append(row)
        row += b.n_out * b.n_inst
    n_g = row
    lam_g = ca.MX.sym("lam_g", n_g)

    kern = {id(b): _Kernel(b, n_p, jit) for b in blocks}
    _compile_all([u for K in kern.values() for u in K.units])  # jit: compile what is missing
    g_parts, f_parts = [], []
    jac_vals, jac_rows, jac_cols = [], [], []
    grad_vals, grad_slots = [], []
    hess_vals, hess_rows, hess_cols, hess_wts = [], [], [], []
    f_total: ca.MX = ca.MX(0)
    g_out = []
    for b in blocks:
        K = kern[id(b)]
        n = b.n_inst
        if n == 0:
            continue
        idx = np.asarray(b.idx, dtype=np.int64).reshape(n, K.nv)
        V = ca.reshape(w[idx.ravel().tolist()], K.nv, n)
        D = ca.DM(np.asarray(b.data, dtype=float).reshape(n, -1).T)
        fmap = K.fn.map(n)
        jmap = K.jac.map(n)
        hmap = K.hess.map(n)
        out = fmap(V, D, p)
        out_j, J = jmap(V, D, p)
        # local Jacobian nonzeros: instance-major, each in spJ's CSC order
        jr, jc = (np.asarray(a, dtype=np.int64) for a in K.spJ.get_triplet())
        if b.objective:
            f_parts.append(ca.sum2(out))
            f_total = f_total + ca.sum2(out)
            grad_vals.append(_nz(J))
            grad_slots.append(idx[:, jc].ravel())
            lam = ca.repmat(lam_f, 1, n)
        else:
            r0 = offsets[cons.index(b)]
            g_out.append(ca.vec(out))
            g_parts.append(ca.vec(out_j))
            jac_vals.append(_nz(J))
            inst = np.arange(n)[:, None]
            jac_rows.append((r0 + inst * K.k + jr[None, :]).ravel())
            jac_cols.append(idx[:, jc].ravel())
            lam = ca.reshape(lam_g[r0:r0 + n * K.k], K.k, n)
        if K.hv is None:
            H = hmap(V, D, p, lam)
        else:  # the Hessian of the smaller kernel on its local variables and data
            H = hmap(V[K.hv.tolist(), :], D[K.hd.tolist(), :], p, lam)
        hr, hc = (np.asarray(a, dtype=np.int64) for a in K.spH.get_triplet())
        if K.hv is not None:
            hr, hc = K.hv[hr], K.hv[hc]
        gr, gc = idx[:, hr].ravel(), idx[:, hc].ravel()
        hess_vals.append(_nz(H))
        hess_rows.append(np.minimum(gr, gc))
        hess_cols.append(np.maximum(gr, gc))
        # a local off-diagonal entry (r < c) stands for H_rc and H_cr; when both name the same
        # variable they land on one global diagonal entry: count it twice
        hess_wts.append(np.where((gr == gc) & (np.tile(hr, n) != np.tile(hc, n)), 2.0, 1.0))

    def cat(parts, empty):
        return ca.vertcat(*parts) if parts else empty

    g_expr = cat(g_out, ca.MX(0, 1))
    g_from_jac = cat(g_parts, ca.MX(0, 1))
    # Jacobian: local entries summed per global slot (an index row may name a variable twice,
    # e.g. a node's own state among the points of its segment)
    rows = np.concatenate(jac_rows) if jac_rows else np.zeros(0, np.int64)
    cols = np.concatenate(jac_cols) if jac_cols else np.zeros(0, np.int64)
    spJ, slots, nnz = _csc(n_g, n_w, rows, cols)
    if nnz:
        jsum = ca.mtimes(_summing(nnz, slots), ca.vertcat(*jac_vals))
        jac = ca.MX(spJ, ca.densify(jsum))
    else:
        jac = ca.MX(n_g, n_w)
    # gradient: entries summed per variable
    if grad_vals:
        gs = np.concatenate(grad_slots)
        grad = ca.densify(ca.mtimes(_summing(n_w, gs), ca.vertcat(*grad_vals)))
    else:
        grad = ca.MX.zeros(n_w, 1)
    # Hessian (upper triangle): entries summed per global (row <= col) slot
    hr_all = np.concatenate(hess_rows)
    hc_all = np.concatenate(hess_cols)
    spH, hslots, hnnz = _csc(n_w, n_w, hr_all, hc_all)
    hsum = ca.mtimes(_summing(hnnz, hslots, np.concatenate(hess_wts)), ca.vertcat(*hess_vals))
    hess = ca.MX(spH, ca.densify(hsum))

    f_fn = ca.Function(f"{name}_f", [w, p], [f_total], ["x", "p"], ["f"])
    g_fn = ca.Function(f"{name}_g", [w, p], [g_expr], ["x", "p"], ["g"])
    grad_fn = ca.Function("nlp_grad_f", [w, p], [f_total, grad], ["x", "p"], ["f", "grad_f_x"])
    jac_fn = ca.Function("nlp_jac_g", [w, p], [g_from_jac, jac], ["x", "p"], ["g", "jac_g_x"])
    hess_fn = ca.Function("nlp_hess_l", [w, p, lam_f, lam_g], [hess],
                          ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
    return Assembled(f=f_fn, g=g_fn, grad_f=grad_fn, jac_g=jac_fn, hess_lag=hess_fn, n_g=n_g,
                     row_offsets=tuple(offsets),
                     n_compiled=sum(K.compiled for K in kern.values()))
