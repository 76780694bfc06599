"""Stability of a prestressed pin-jointed structure: super-stability, self-stress states, mechanisms.

Design: one function, :func:`stability`, computes everything a
:class:`StabilityReport` holds from two matrices at the structure's force
densities q and positions X:

* the force density matrix E = C^T diag(q) C: its **full spectrum** (sorted,
  N/m; :func:`.matrices.spectrum`, banded after an RCM ordering for large
  spines), and from it Zhang and Ohsaki's conditions for super-stability: E
  positive semi-definite with rank N - 4 (a 3D null space and the all-ones
  vector), together with a geometry matrix of member direction products of
  rank 6 and cables in tension, struts in compression;
* the equilibrium matrix A (3N x B): the number of self-stress states
  B - rank A and of infinitesimal mechanisms 3N - 6 - rank A (free-standing)
  or 3 N_free - rank A_free (with fixed nodes).

"Zero" is relative: an eigenvalue of E below 1e-8 of the largest magnitude,
a singular value of A below 1e3 eps times the largest times its size.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .matrices import (FormFindingError, connectivity, equilibrium_matrix, force_density_matrix, geometry_rank,
                       residual, spectrum)
from .model import Structure

__all__ = ["StabilityReport", "stability"]

#: an eigenvalue of E counts as zero below this fraction of the largest magnitude
ZERO_EIGENVALUE = 1e-8
#: dense SVD for the equilibrium matrix's rank up to this many entries
DENSE_RANK_ENTRIES = 6_000_000


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class StabilityReport:
    """Zhang and Ohsaki's stability conditions for a prestressed structure."""

    nodes: int
    members: int
    free_standing: bool
    rank_deficiency: int          # of the force density matrix E
    positive_semidefinite: bool
    min_eigenvalue: float         # of E, relative to its largest
    fifth_eigenvalue: float       # smallest beyond the 4 of a 3D null space, relative
    geometry_rank: int            # of the B x 6 geometry matrix
    equilibrium_rank: int         # of the 3N x B equilibrium matrix
    self_stress_states: int
    mechanisms: int
    residual: float               # force imbalance / largest member force
    signs_ok: bool                # cables in tension, struts compressed
    notes: tuple[str, ...] = field(default=())
    #: every eigenvalue of E, ascending, N/m (read-only)
    spectrum: np.ndarray = field(default_factory=lambda: _frozen(np.zeros(0)), compare=False, repr=False)

    @property
    def super_stable(self) -> bool:
        return (self.positive_semidefinite and self.rank_deficiency == 4 and self.geometry_rank == 6
                and self.signs_ok and self.residual < 1e-6)

    def to_dict(self) -> dict[str, Any]:
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        out["notes"] = list(self.notes)
        out["spectrum"] = self.spectrum.tolist()
        out["super_stable"] = self.super_stable
        return out

    def __str__(self) -> str:
        yes = lambda ok: "yes" if ok else "NO"  # noqa: E731
        lines = [
            f"stability of {self.nodes} nodes, {self.members} members"
            + (" (free-standing)" if self.free_standing else " (with fixed nodes)"),
            f"  in self-equilibrium:                 {yes(self.residual < 1e-6)} (imbalance {self.residual:.1e})",
            f"  cables in tension, struts compressed: {yes(self.signs_ok)}",
            f"  force density matrix PSD:            {yes(self.positive_semidefinite)}"
            f" (smallest eigenvalue {self.min_eigenvalue:.2e}, relative)",
            f"  rank deficiency = 4 (rank N - 4):    {yes(self.rank_deficiency == 4)}"
            f" (deficiency {self.rank_deficiency}; next eigenvalue {self.fifth_eigenvalue:.2e})",
            f"  geometry matrix rank 6:              {yes(self.geometry_rank == 6)} (rank {self.geometry_rank})",
            f"  self-stress states:                  {self.self_stress_states}",
            f"  infinitesimal mechanisms:            {self.mechanisms}",
            f"  super-stable:                        {yes(self.super_stable)}",
        ]
        if len(self.spectrum):
            lines.append(f"  eigenvalues of E (N/m):              {self.spectrum[0]:.3g} .. {self.spectrum[-1]:.3g}"
                         f" ({len(self.spectrum)})")
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)


def stability(structure: Structure, *, force_density: np.ndarray | None = None) -> StabilityReport:
    """Check a structure's force densities (its own, or given) against the stability conditions.

    Raises
    ------
    FormFindingError
        The structure has no force densities.

    Examples
    --------
    The twisted 3-prism at its equilibrium force densities 1 : sqrt 3 : -sqrt 3:

    >>> from flowgraph_nodes.structure.tensegrity import prism
    >>> p = prism(3)
    >>> p = p.replace(fixed=[False] * 6)
    >>> q = [{"horizontal": 1.0, "vertical": 3 ** 0.5, "strut": -(3 ** 0.5)}[g] for g in p.groups]
    >>> rep = stability(p, force_density=q)
    >>> rep.super_stable, rep.rank_deficiency, (np.round(rep.spectrum, 9) + 0.0).tolist()
    (True, 4, [0.0, 0.0, 0.0, 0.0, 6.0, 6.0])
    """
    q = structure.force_density if force_density is None else np.asarray(force_density, float)
    if q is None:
        raise FormFindingError("the structure has no force densities: form-find it first "
                               "(formfinding.adaptive_force_density or formfinding.force_density)")
    n, b = structure.node_count, structure.member_count
    C = connectivity(structure)
    X = structure.positions
    w = spectrum(force_density_matrix(C, q))
    top = float(np.abs(w).max()) or 1.0
    fixed = structure.fixed
    free_standing = not fixed.any()
    rank, notes = _equilibrium_rank(equilibrium_matrix(C, X), fixed)
    if not free_standing:
        notes.append("self-stress states and mechanisms counted with the fixed nodes held")
    dof = 3 * n - 6 if free_standing else 3 * int((~fixed).sum())
    kinds = np.array(structure.kinds)
    return StabilityReport(
        nodes=n, members=b, free_standing=free_standing,
        rank_deficiency=int(np.sum(np.abs(w) < ZERO_EIGENVALUE * top)),
        positive_semidefinite=bool(w[0] > -1e-9 * top), min_eigenvalue=float(w[0] / top),
        fifth_eigenvalue=float(w[4] / top) if len(w) > 4 else float("nan"),
        geometry_rank=geometry_rank(X, structure.members), equilibrium_rank=rank, self_stress_states=b - rank,
        mechanisms=max(dof - rank, 0), residual=residual(C, q, X),
        signs_ok=bool(np.all(q[kinds == "strut"] < 0) and np.all(q[kinds != "strut"] > 0)),
        notes=tuple(notes), spectrum=_frozen(w))


def _equilibrium_rank(A: sp.csr_matrix, fixed: np.ndarray) -> tuple[int, list[str]]:
    """Rank of A's free-node rows (all rows when nothing is fixed), and notes on how it was found."""
    # rows of A are coordinate-major (all x, all y, all z)
    A_use = A[np.tile(~fixed, 3)] if fixed.any() else A
    if A_use.shape[0] * A_use.shape[1] <= DENSE_RANK_ENTRIES:
        return _rank_dense(A_use.toarray()), []
    return A_use.shape[1] - _nullity_sparse(A_use), ["ranks from sparse eigenvalue counts (large structure)"]


def _rank_dense(A: np.ndarray) -> int:
    s = np.linalg.svd(A, compute_uv=False)
    return int(np.sum(s > max(A.shape) * np.finfo(float).eps * 1e3 * (s[0] if len(s) else 0)))


def _nullity_sparse(M: sp.spmatrix) -> int:
    """Dimension of the null space of a sparse matrix, from the small eigenvalues of M^T M.

    The number of eigenvalues asked for doubles until one of them is not zero
    (or all but two are asked for): at most log2(columns) eigensolves.
    """
    K = (M.T @ M).tocsc()
    scale = abs(K).sum(axis=1).max()
    k = 16
    while True:
        k = min(k, K.shape[0] - 2)
        w = spla.eigsh(K, k=k, sigma=-1e-8 * scale, which="LM", return_eigenvectors=False,
                       v0=np.linspace(1.0, 2.0, K.shape[0]))
        zero = int(np.sum(np.abs(w) < 1e-10 * scale))
        if zero < k or k >= K.shape[0] - 2:
            return zero
        k *= 2
