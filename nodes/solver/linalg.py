"""Newton's linear solves: (H + mu I) d = rhs over the free coordinates, or "not positive definite".

Two paths, chosen by the Hessian's pattern (:mod:`flowgraph_nodes.solver.pattern`):

* **banded Cholesky** (LAPACK ``pbsv``) when the bandwidth after a reverse Cuthill-McKee ordering
  is small; ``pbsv`` also detects an indefinite matrix;
* else **conjugate gradients preconditioned by a single-precision SuperLU factorisation**, kept
  across Newton iterations until it needs more than a few iterations.  Factorising is what
  costs; an older factor of a nearby Hessian converges in a few iterations, and single precision
  halves the factor and solve times (what makes a 10,000-particle net take one factorisation
  instead of five).  ``eta`` is the inexact-Newton forcing term.

A matrix that is not positive definite (slack cables, compressed struts away from equilibrium)
gives None: the caller shifts it (Levenberg) and tries again.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from .pattern import Pattern

__all__ = ["ShiftedSolver"]


class ShiftedSolver:
    """Solves (H + mu I) d = rhs from the Hessian's blocks; keeps the sparse path's factor between calls."""

    def __init__(self) -> None:
        self._lu: Any = None
        self._lu_mu = 0.0

    def forget(self) -> None:
        """Drop the kept factor (the goals or the pattern changed)."""
        self._lu = None

    def solve(self, B: np.ndarray, rhs: np.ndarray, pat: Pattern, mu: float, eta: float) -> np.ndarray | None:
        """The solution over free coordinates, or None if H + mu I is not positive definite."""
        if pat.banded:
            return _banded(B, rhs, pat, mu)
        return self._sparse(B, rhs, pat, mu, eta)

    def _sparse(self, B: np.ndarray, rhs: np.ndarray, pat: Pattern, mu: float, eta: float) -> np.ndarray | None:
        from scipy.sparse import csc_matrix

        data = B.reshape(-1)[pat.src]
        if mu:
            data[pat.diag_pos] += mu
        A = csc_matrix((data, pat.indices, pat.indptr), shape=(pat.nfree, pat.nfree))
        for fresh in (self._lu is None or self._lu_mu != mu, True):
            if fresh:
                self._lu = _factor32(A)
                self._lu_mu = mu
                if self._lu is None:
                    return None
            d, its = _pcg(A, rhs, self._lu, rtol=eta, maxiter=40)
            if d is not None:
                if its > 4:
                    self._lu = None              # getting stale: refactorise next time
                return d
            if fresh:
                break
        self._lu = None
        return None                              # not positive definite: the caller shifts


def _banded(B: np.ndarray, rhs: np.ndarray, pat: Pattern, mu: float) -> np.ndarray | None:
    from scipy.linalg.lapack import dpbsv

    n, u = pat.nfree, pat.u
    ab = np.zeros((u + 1) * n)
    ab[pat.ab_idx] = B.reshape(-1)[pat.ab_src]
    ab = ab.reshape(u + 1, n)
    if mu:
        ab[u] += mu
    _, d, info = dpbsv(ab, rhs[pat.perm], lower=0, overwrite_ab=1, overwrite_b=0)
    if info != 0:
        return None
    out = np.empty(n)
    out[pat.perm] = d
    return out


def _factor32(A: Any) -> Any:
    """Single-precision SuperLU of a symmetric matrix (symmetric mode, minimum degree on A + A^T)."""
    from scipy.sparse.linalg import splu

    try:
        return splu(A.astype(np.float32), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                    options={"SymmetricMode": True})
    except RuntimeError:                          # exactly singular
        return None


def _pcg(A: Any, b: np.ndarray, lu: Any, rtol: float, maxiter: int) -> tuple[np.ndarray | None, int]:
    """Preconditioned conjugate gradients on A x = b; (None, its) on negative curvature or no convergence."""
    def M(r: np.ndarray) -> np.ndarray:
        return lu.solve(r.astype(np.float32)).astype(np.float64)

    bn = float(np.linalg.norm(b))
    x = np.zeros_like(b)
    if bn == 0.0:
        return x, 0
    r = b.copy()
    z = M(r)
    p = z.copy()
    rz = float(r @ z)
    for it in range(1, maxiter + 1):
        Ap = A @ p
        pAp = float(p @ Ap)
        if not pAp > 0.0:
            return None, it                   # not positive definite (or a broken preconditioner)
        alpha = rz / pAp
        x += alpha * p
        r -= alpha * Ap
        if float(np.linalg.norm(r)) <= rtol * bn:
            return x, it
        z = M(r)
        rz_new = float(r @ z)
        p = z + (rz_new / rz) * p
        rz = rz_new
    return None, maxiter
