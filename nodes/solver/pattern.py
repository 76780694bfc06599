"""The Hessian's fixed pattern: which 3 x 3 node blocks exist, where each goal adds its blocks, and how
the blocks map to the matrix the linear solver takes.

Found once per connectivity (vectorised numpy).  Every goal couples the particles of its index
row; each ordered pair (a, b) of them gets a *slot*: the diagonal block of P when P == Q, the
shared upper block (P, Q) when P < Q, and none (-1) when P > Q, since its transpose is the
(b, a) block.  Families add their blocks into those slots (``slots[pack][g, a * arity + b]``).

Then the blocks map either to a banded matrix (upper form, after a reverse Cuthill-McKee
ordering of the nodes, when the bandwidth is at most :data:`BANDED_MAX_U`: LAPACK's banded
Cholesky is then fastest) or to a CSC matrix over the free coordinates (SuperLU and
conjugate gradients).  Pinned coordinates are left out of both.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .system import System

__all__ = ["Pattern", "pattern", "BANDED_MAX_U"]

_E_INT = np.zeros(0, np.int64)

BANDED_MAX_U = 96        # measured on cable strips: banded Cholesky beats the SuperLU path up to ~96 superdiagonals


@dataclass
class Pattern:
    """The block slots of every pack and the map from blocks to a CSC or banded matrix."""

    nslots: int
    slots: list[np.ndarray]      # per pack: (k, arity * arity) slot of each ordered particle pair, -1: none
    free: np.ndarray             # flat indices of free coordinates
    nfree: int
    banded: bool
    slot_p: np.ndarray           # the node pair (P <= Q) of every slot
    slot_q: np.ndarray
    # CSC (full symmetric) over free coordinates
    indptr: np.ndarray = field(default_factory=lambda: _E_INT)
    indices: np.ndarray = field(default_factory=lambda: _E_INT)
    src: np.ndarray = field(default_factory=lambda: _E_INT)        # data = Bflat[src]
    diag_pos: np.ndarray = field(default_factory=lambda: _E_INT)   # positions of diagonal entries in data
    # banded (upper form, u superdiagonals) over the RCM order of free coordinates
    u: int = 0
    ab_idx: np.ndarray = field(default_factory=lambda: _E_INT)
    ab_src: np.ndarray = field(default_factory=lambda: _E_INT)
    perm: np.ndarray = field(default_factory=lambda: _E_INT)       # banded position -> free index

    def blocks(self) -> np.ndarray:
        """Zeroed block storage for the families to add into: (nslots, 3, 3)."""
        return np.zeros((self.nslots, 3, 3))


def _pair_keys(index: np.ndarray, n: int) -> np.ndarray:
    """Per goal and ordered pair (a, b) of its particles: P*n+Q if P < Q, -2-P if P == Q, -1 otherwise."""
    a = index.shape[1]
    P = np.repeat(index, a, axis=1)
    Q = np.tile(index, (1, a))
    keys = np.where(P < Q, P * n + Q, np.where(P == Q, -2 - P, -1))
    return np.where((P >= 0) & (Q >= 0), keys, -1)


def pattern(system: System) -> Pattern:
    """Find the Hessian's block pattern of a system once per connectivity."""
    n = system.n
    keys = [_pair_keys(p.index, n) for p in system.packs]
    upper = [k[k >= 0] for k in keys]
    allk = np.unique(np.concatenate(upper)) if any(len(k) for k in upper) else _E_INT

    def slots(k: np.ndarray) -> np.ndarray:
        out = np.full(k.shape, -1, np.int64)
        diag = k <= -2
        out[diag] = -2 - k[diag]
        up = k >= 0
        out[up] = n + np.searchsorted(allk, k[up])
        return np.ascontiguousarray(out)

    nslots = n + len(allk)
    P = np.concatenate([np.arange(n), allk // n]).astype(np.int64)
    Q = np.concatenate([np.arange(n), allk % n]).astype(np.int64)
    free_mask = ~system.pinned.reshape(-1)
    pat = Pattern(nslots=nslots, slots=[slots(k) for k in keys], free=np.flatnonzero(free_mask),
                  nfree=int(free_mask.sum()), banded=False, slot_p=P, slot_q=Q)
    rows_all, cols_all, src_all = _coordinate_entries(P, Q, n)
    node_perm, node_bw = _node_ordering(allk, n)
    if 3 * node_bw + 2 <= BANDED_MAX_U:
        _banded_map(pat, node_perm, free_mask, rows_all, cols_all, src_all)
    else:
        _csc_map(pat, free_mask, rows_all, cols_all, src_all)
    return pat


def _coordinate_entries(P: np.ndarray, Q: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(row, col, source index into B.ravel()) of every coordinate entry of every slot, both triangles."""
    nslots = len(P)
    s = np.arange(nslots)
    r3, c3 = np.meshgrid(np.arange(3), np.arange(3), indexing="ij")
    rows = (3 * P[:, None] + r3.reshape(1, 9))
    cols = (3 * Q[:, None] + c3.reshape(1, 9))
    srcs = s[:, None] * 9 + (r3 * 3 + c3).reshape(1, 9)
    off = np.arange(nslots) >= n
    return (np.concatenate([rows.reshape(-1), cols[off].reshape(-1)]),
            np.concatenate([cols.reshape(-1), rows[off].reshape(-1)]),
            np.concatenate([srcs.reshape(-1), srcs[off].reshape(-1)]))


def _node_ordering(allk: np.ndarray, n: int) -> tuple[np.ndarray, int]:
    """Reverse Cuthill-McKee on the node graph (9x smaller than the coordinate graph) and its bandwidth."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    Pn, Qn = allk // n, allk % n
    G = csr_matrix((np.ones(2 * len(allk)), (np.concatenate([Pn, Qn]), np.concatenate([Qn, Pn]))), shape=(n, n))
    node_perm = reverse_cuthill_mckee(G, symmetric_mode=True).astype(np.int64)
    node_rank = np.empty(n, np.int64)
    node_rank[node_perm] = np.arange(n)
    return node_perm, int(np.abs(node_rank[Pn] - node_rank[Qn]).max()) if len(allk) else 0


def _banded_map(pat: Pattern, node_perm: np.ndarray, free_mask: np.ndarray, rows_all: np.ndarray,
                cols_all: np.ndarray, src_all: np.ndarray) -> None:
    """The upper banded form over free coordinates in node-RCM order."""
    nf = pat.nfree
    fidx = np.full(len(free_mask), -1, np.int64)
    order = (3 * node_perm[:, None] + np.arange(3)[None, :]).reshape(-1)
    order = order[free_mask[order]]
    fidx[order] = np.arange(nf)
    fr, fc = fidx[rows_all], fidx[cols_all]
    keep = (fr >= 0) & (fc >= 0) & (fr <= fc)
    fr, fc = fr[keep], fc[keep]
    u = int((fc - fr).max()) if len(fr) else 0
    pat.banded = True
    pat.u = u
    pat.ab_idx = ((u + fr - fc) * nf + fc).astype(np.int64)
    pat.ab_src = src_all[keep]
    natural = np.full(len(free_mask), -1, np.int64)       # banded position -> free index in natural order
    natural[free_mask] = np.arange(nf)
    pat.perm = natural[order]


def _csc_map(pat: Pattern, free_mask: np.ndarray, rows_all: np.ndarray, cols_all: np.ndarray,
             src_all: np.ndarray) -> None:
    """The full symmetric CSC matrix over free coordinates."""
    nf = pat.nfree
    fidx = np.full(len(free_mask), -1, np.int64)
    fidx[free_mask] = np.arange(nf)
    fr, fc = fidx[rows_all], fidx[cols_all]
    keep = (fr >= 0) & (fc >= 0)
    fr, fc, src = fr[keep], fc[keep], src_all[keep]
    order = np.argsort(fc * nf + fr, kind="stable")
    fr, fc, src = fr[order], fc[order], src[order]
    pat.indptr = np.concatenate([[0], np.cumsum(np.bincount(fc, minlength=nf))]).astype(np.int64)
    pat.indices = fr.astype(np.int32)
    pat.src = src
    pat.diag_pos = np.flatnonzero(fr == fc)


def full_matrix(pat: Pattern, B: np.ndarray, n: int) -> Any:
    """The whole symmetric Hessian (3N x 3N CSR, pinned coordinates included) from its blocks."""
    from scipy.sparse import coo_matrix

    r3, c3 = np.meshgrid(np.arange(3), np.arange(3), indexing="ij")
    rows = (3 * pat.slot_p[:, None] + r3.reshape(1, 9)).reshape(-1)
    cols = (3 * pat.slot_q[:, None] + c3.reshape(1, 9)).reshape(-1)
    vals = B.reshape(-1)
    off = np.repeat(np.arange(pat.nslots) >= n, 9)
    return coo_matrix((np.concatenate([vals, vals[off]]), (np.concatenate([rows, cols[off]]),
                                                           np.concatenate([cols, rows[off]]))),
                      shape=(3 * n, 3 * n)).tocsr()
