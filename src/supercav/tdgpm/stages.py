"""The stage-structured layout of a transcription's NLP and the FATROP backend.

FATROP (Vanroye et al., "FATROP: a fast constrained optimal control problem solver for robot
trajectory optimization and control", IROS 2023; CasADi's nlpsol plugin "fatrop") solves NLPs
of optimal-control form: variables [x_0, u_0, x_1, u_1, ..., x_N], constraints per stage k the
gap-closing rows x_{k+1} - F_k(x_k, u_k) = 0 followed by path rows G_k(x_k, u_k), a Lagrangian
Hessian that is block-diagonal in the stages [x_k, u_k], by a Riccati recursion whose cost is
linear in N. The GPM transcription is not of that form as it stands: a segment's LG nodes are
coupled to all its points, a delayed value reads the segments of its window, the times T are
global. This module lays the same NLP out by stages without changing it:

* stage k = segment k: x_k = [the segment's start point X_0 (n), the phase boundary times T
  (a copy per stage), a *shift register*: copies of the points (start and LG nodes, the rows
  the delayed values read) and LG controls of the previous segments that this stage's delayed
  values read]; u_k = [the segment's LG-node states, its LG controls, its lifted delayed values];
  the last stage x_N = [the final point, T];
* the gap-closing rows of stage k: the segment's quadrature row (eq. 16, X_end - X_0 - X D^T w,
  already of the form x_{k+1} - F(x_k, u_k)), T_{k+1} - T_k = 0 and one copy row per register
  entry (the register of stage k + 1 = this segment's own points and the part of this stage's
  register still needed), so every delayed read becomes stage-local: an exact device (the
  copies are equal at every feasible point), the optimum of the NLP is unchanged;
* the path rows of stage k: the collocation defects, the delayed-value rows, the bound rows of
  the segment; the objective terms of the segment's nodes; the terminal cost with the last
  stage's copy of T.

Every kernel instance of the transcription is kept; only its index row is re-pointed at the
stage-local copies, and :func:`supercav.tdgpm.kernels.assemble` builds the derivatives as for
IPOPT. Where the structure does not fit (a row reads a variable that is neither in its stage nor
in the register, a Hessian entry couples two stages, e.g. a terminal cost of both the initial and
the final state), :func:`stage_layout` returns the reason and the solver falls back to IPOPT.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .kernels import Block, assemble

__all__ = ["StageLayout", "stage_layout"]


class StructureError(ValueError):
    """The NLP does not take the stage structure (the message says why)."""


@dataclass
class StageLayout:
    """The staged NLP: ``home`` (n_w) the position in v of every original variable, ``n_v``,
    ``nx``, ``nu``, ``ng`` (per stage, length N + 1), ``perm`` the original constraint row of each
    staged row (-1: a copy row), ``copy_src`` / ``copy_dst`` the v positions of the copies,
    ``nlp`` the assembled staged Functions."""

    home: np.ndarray
    n_v: int
    nx: list
    nu: list
    ng: list
    perm: np.ndarray
    nlp: object
    n_copies: int

    @property
    def N(self) -> int:
        return len(self.nx) - 1

    def to_v(self, w: np.ndarray, fill_copies: bool = True) -> np.ndarray:
        """The staged vector of an original vector w (copies equal to their sources)."""
        v = np.zeros(self.n_v)
        v[self.home] = w
        if fill_copies:
            v[self.copy_dst] = w[self.copy_orig]
        return v

    def bounds_v(self, lbw, ubw):
        lo = np.full(self.n_v, -np.inf)
        hi = np.full(self.n_v, np.inf)
        lo[self.home], hi[self.home] = lbw, ubw
        return lo, hi

    def g_bounds(self, lbg, ubg):
        lo = np.zeros(self.perm.size)
        hi = np.zeros(self.perm.size)
        orig = self.perm >= 0
        lo[orig], hi[orig] = lbg[self.perm[orig]], ubg[self.perm[orig]]
        return lo, hi


def _used_columns(fn: ca.Function) -> np.ndarray:
    """Local inputs a kernel output depends on structurally (its Jacobian's columns)."""
    v = ca.SX.sym("v", fn.size1_in(0))
    d = ca.SX.sym("d", fn.size1_in(1))
    p = ca.SX.sym("p", fn.size1_in(2))
    J = ca.jacobian(fn(v, d, p), v)
    _r, c = J.sparsity().get_triplet()
    return np.unique(np.asarray(c, dtype=np.int64))


def stage_layout(tr) -> StageLayout:
    """The stage layout of ``tr`` (a built Transcription); StructureError with the reason when
    the NLP does not take it."""
    if tr.blocks is None:
        raise StructureError("the transcription is not built")
    S = len(tr.segs)
    n, m, nT = tr.n, tr.m, tr.nT
    idx = tr.point_index()
    # the home stage of every original variable and what it is
    home_stage = np.full(tr.n_w, -1, dtype=np.int64)  # -1: a time T
    kind = np.zeros(tr.n_w, dtype=np.int64)  # 0 T, 1 segment start point, 2 node point, 3 U, 4 Z
    seg_of_point = {}
    for k, (start, nodes, _end, _lgi) in enumerate(idx):
        seg_of_point[start] = (k, 1)
        for q in nodes:
            seg_of_point[q] = (k, 2)
    seg_of_point[idx[-1][2]] = (S, 1)  # the final point is the last stage's state
    for p_ in range(tr.n_points):
        k, kd = seg_of_point[p_]
        home_stage[tr.ix[:, p_]] = k
        kind[tr.ix[:, p_]] = kd
    for i in range(tr.n_lg):
        k = int(tr.node_seg[i])
        if m:
            home_stage[tr.iu[:, i]] = k
            kind[tr.iu[:, i]] = 3
        home_stage[tr.iz[i]] = k
        kind[tr.iz[i]] = 4
    # pass 1: the stage of every instance and the register entries each stage needs
    blocks = [b for b in tr.blocks if b.n_inst]
    used = {id(b): _used_columns(b.fn) for b in blocks}
    inst_stage = {}
    need = [set() for _ in range(S + 1)]  # per stage: original indices read from earlier stages
    for b in blocks:
        cols = used[id(b)]
        st = np.zeros(b.n_inst, dtype=np.int64)
        for r in range(b.n_inst):
            j = b.idx[r, cols]
            hs = home_stage[j]
            s = int(hs.max()) if hs.size and hs.max() >= 0 else 0
            if b.name.startswith("quadrature"):
                s -= 1  # the gap-closing rows of the segment: its end is the next stage's state
            st[r] = s
            if not b.objective:
                for jj, h in zip(j, hs, strict=True):
                    if 0 <= h < s:
                        if kind[jj] == 4:
                            raise StructureError(f"{b.name}: a row of stage {s} reads a lifted "
                                                 f"delayed value of stage {h}")
                        need[s].add(int(jj))
        inst_stage[id(b)] = st
    # register of every stage: the needed entries, closed backwards (stage k + 1's register is
    # stage k's own points plus entries of stage k's register)
    reg = [set(nd) for nd in need]
    for k in range(S, 0, -1):
        for jj in reg[k]:
            if home_stage[jj] < k - 1:
                reg[k - 1].add(jj)
    # the staged layout
    home = np.full(tr.n_w, -1, dtype=np.int64)
    tcopy, regpos = [], []
    nx, nu = [], []
    pos = 0
    copy_dst, copy_orig = [], []
    for k in range(S + 1):
        if k < S:
            start, nodes, _end, lgi = idx[k]
        else:
            start, nodes, lgi = idx[-1][2], [], []
        x0 = pos
        home[tr.ix[:, start]] = pos + np.arange(n)
        pos += n
        tk = pos + np.arange(nT)
        if k == 0:
            home[:nT] = tk
        else:
            copy_dst.extend(tk.tolist())
            copy_orig.extend(range(nT))
        tcopy.append(tk)
        pos += nT
        rp = {}
        for jj in sorted(reg[k], key=lambda j: (home_stage[j], j)):
            rp[jj] = pos
            copy_dst.append(pos)
            copy_orig.append(jj)
            pos += 1
        regpos.append(rp)
        nx.append(pos - x0)
        u0 = pos
        if k < S:
            for q in nodes:
                home[tr.ix[:, q]] = pos + np.arange(n)
                pos += n
            for i in lgi:
                if m:
                    home[tr.iu[:, i]] = pos + np.arange(m)
                    pos += m
            for i in lgi:
                nz = tr.iz[i].size
                home[tr.iz[i]] = pos + np.arange(nz)
                pos += nz
        nu.append(pos - u0)
    if np.any(home < 0):
        raise StructureError("a variable has no place in the stage layout")
    n_v = pos
    copy_dst = np.asarray(copy_dst, dtype=np.int64)
    copy_orig = np.asarray(copy_orig, dtype=np.int64)

    def src_in_stage(k, jj, objective=False):
        """The v position of original variable jj as seen from stage k (an objective term may
        read any stage: only its Hessian must stay in one, checked below)."""
        h = home_stage[jj]
        if h < 0:
            return int(tcopy[k][jj])
        if h == k or objective:
            return int(home[jj])
        if jj in regpos[k]:
            return regpos[k][jj]
        raise StructureError(f"a row of stage {k} reads a variable of stage {h} outside the "
                             f"shift register")

    # pass 2: re-pointed blocks, their rows' stages
    new_blocks, row_stage, row_kind = [], [], []
    g_row = 0
    for b in tr.blocks:
        if not b.n_inst:
            new_blocks.append(b)
            continue
        cols = used[id(b)]
        st = inst_stage[id(b)]
        nidx = np.array(b.idx, dtype=np.int64)
        quad = b.name.startswith("quadrature")
        for r in range(b.n_inst):
            s = int(st[r])
            for c in cols:
                jj = int(b.idx[r, c])
                if quad and home_stage[jj] == s + 1:
                    nidx[r, c] = int(home[jj])  # x_{k+1}: the identity block
                else:
                    nidx[r, c] = src_in_stage(s, jj, b.objective)
            unused = np.setdiff1d(np.arange(nidx.shape[1]), cols)
            nidx[r, unused] = home[b.idx[r, unused]]
        new_blocks.append(Block(b.name, b.fn, nidx, b.data, b.objective, b.hess_part))
        if not b.objective:
            k_out = b.n_out
            for r in range(b.n_inst):
                row_stage.extend([int(st[r])] * k_out)
                row_kind.extend([0 if quad else 1] * k_out)
            g_row += k_out * b.n_inst
    # the copy rows: dst (stage k + 1) - src (stage k)
    cp_rows, cp_stage = [], []
    for k in range(S):
        for t_, dst in enumerate(tcopy[k + 1]):
            cp_rows.append((int(dst), int(tcopy[k][t_])))
            cp_stage.append(k)
        for jj, dst in regpos[k + 1].items():
            cp_rows.append((int(dst), src_in_stage(k, jj) if home_stage[jj] != k
                            else int(home[jj])))
            cp_stage.append(k)
    if cp_rows:
        vv, dd, pp = ca.SX.sym("v", 2), ca.SX.sym("d", 0), ca.SX.sym("p", tr.ocp.n_parameters)
        fcopy = ca.Function("k_copy", [vv, dd, pp], [vv[0] - vv[1]])
        cons = [b for b in new_blocks if not b.objective]
        objs = [b for b in new_blocks if b.objective]
        new_blocks = cons + [Block("copy", fcopy, np.array(cp_rows, dtype=np.int64),
                                   np.zeros((len(cp_rows), 0)))] + objs
    n_orig = g_row
    del g_row
    row_stage = np.array(row_stage + cp_stage, dtype=np.int64)
    row_kind = np.array(row_kind + [0] * len(cp_rows), dtype=np.int64)
    orig_id = np.concatenate([np.arange(n_orig), -np.ones(len(cp_rows), dtype=np.int64)])
    # gap-closing rows of stage k in the order of x_{k+1}'s entries, then its path rows
    perm, ng = [], []
    nlp = assemble(new_blocks, n_v, tr.ocp.n_parameters, jit=tr.jit)
    jac = nlp.jac_g.sparsity_out(1)
    rows, cols = (np.asarray(a) for a in jac.get_triplet())
    # the x_{k+1} column each gap-closing row names (its right-most entry in x_{k+1})
    xstart = np.cumsum([0] + [a + b for a, b in zip(nx, nu, strict=True)])
    for k in range(S + 1):
        gap = np.flatnonzero((row_stage == k) & (row_kind == 0))
        if k < S:
            lo, hi = xstart[k + 1], xstart[k + 1] + nx[k + 1]
            key = {}
            for r_ in gap:
                c_ = cols[(rows == r_) & (cols >= lo) & (cols < hi)]
                if c_.size != 1:
                    raise StructureError(f"a gap-closing row of stage {k} names "
                                         f"{c_.size} next-stage states")
                key[int(r_)] = int(c_[0])
            gap = np.array(sorted(gap, key=lambda r_: key[int(r_)]), dtype=np.int64)
            if gap.size != nx[k + 1] or sorted(key.values()) != list(range(lo, hi)):
                raise StructureError(f"stage {k}: {gap.size} gap-closing rows for "
                                     f"{nx[k + 1]} next-stage states")
        path = np.flatnonzero((row_stage == k) & (row_kind == 1))
        perm.extend(gap.tolist())
        perm.extend(path.tolist())
        ng.append(int(path.size))
    perm = np.asarray(perm, dtype=np.int64)
    # the Lagrangian Hessian must be block-diagonal in the stages
    hr, hc = (np.asarray(a) for a in nlp.hess_lag.sparsity_out(0).get_triplet())
    stage_of_v = np.searchsorted(xstart, np.arange(n_v), side="right") - 1
    bad = stage_of_v[hr] != stage_of_v[hc]
    if np.any(bad):
        r_, c_ = int(hr[bad][0]), int(hc[bad][0])
        raise StructureError(f"the Lagrangian Hessian couples stages {stage_of_v[r_]} and "
                             f"{stage_of_v[c_]} (e.g. a terminal cost of the initial and the "
                             f"final state)")
    lay = StageLayout(home=home, n_v=n_v, nx=nx, nu=nu, ng=ng, perm=orig_id[perm], nlp=nlp,
                      n_copies=int(copy_dst.size))
    lay.copy_dst, lay.copy_orig, lay.row_perm = copy_dst, copy_orig, perm
    return lay
