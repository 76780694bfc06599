"""The matrices of form-finding and the linear algebra they share.

Design: every form-finding module (force density, adaptive force density,
the symmetry reduction, stability) builds on the same few matrices, defined
once here, and on the same eigenvalue helpers, so that "zero", "positive
semi-definite" and "residual" mean one thing everywhere.

Notation (Schek; Zhang and Ohsaki, *Tensegrity Structures*, 2015):

* C (B x N), the connectivity: row k has +1 at member k's second node and -1
  at its first, so C X are the member vectors;
* E = C^T diag(q) C (N x N), the force density matrix for force densities q
  (force / length, tension positive);
* A (3N x B), the equilibrium matrix at positions X: A q = vec(E X);
* G (B x g), the class matrix: q = G t for one force density t_c per member
  class.

Eigenvalues: :func:`smallest_eigen` (the few smallest pairs, dense up to
``DENSE_LIMIT`` nodes, shift-invert Lanczos above) and :func:`spectrum` (all
of them, through a banded reduction after a reverse Cuthill-McKee ordering
when the matrix is banded, as a spine's is).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .model import Structure

__all__ = ["FormFindingError", "DENSE_LIMIT", "connectivity", "force_density_matrix", "class_matrix",
           "equilibrium_matrix", "smallest_eigen", "spectrum", "positive_definite", "affine_fit",
           "geometry_rank", "residual", "twist_angles"]

#: node count up to which eigenproblems are solved densely
DENSE_LIMIT = 1200
#: bandwidth (after RCM ordering) up to which a banded eigen- or Cholesky solver is used
BANDED_LIMIT = 3000


class FormFindingError(ValueError):
    """The requested equilibrium does not exist (or was not found); the message says why."""


def connectivity(structure: Structure) -> sp.csr_matrix:
    """C (B x N): C @ X gives member vectors (second node minus first).

    >>> from flowgraph_nodes.structure.model import Structure
    >>> connectivity(Structure(positions=[(0, 0, 0), (1, 0, 0)], members=[(0, 1)])).toarray()
    array([[-1.,  1.]])
    """
    b, n = structure.member_count, structure.node_count
    rows = np.repeat(np.arange(b), 2)
    cols = structure.members[:, ::-1].ravel()
    vals = np.tile([1.0, -1.0], b)
    return sp.csr_matrix((vals, (rows, cols)), shape=(b, n))


def force_density_matrix(C: sp.spmatrix, q: np.ndarray) -> sp.csr_matrix:
    """E = C^T diag(q) C (N x N, sparse, symmetric)."""
    return (C.T @ sp.diags(q) @ C).tocsr()


def class_matrix(classes: Sequence[str]) -> tuple[list[str], sp.csr_matrix]:
    """Class labels in first-seen order and G (B x g) with q = G @ t.

    >>> labels, G = class_matrix(["a", "b", "a"])
    >>> labels, G.toarray().tolist()
    (['a', 'b'], [[1.0, 0.0], [0.0, 1.0], [1.0, 0.0]])
    """
    labels = list(dict.fromkeys(classes))
    index = {c: k for k, c in enumerate(labels)}
    col = np.fromiter((index[c] for c in classes), dtype=np.int64, count=len(classes))
    return labels, sp.csr_matrix((np.ones(len(col)), (np.arange(len(col)), col)), shape=(len(col), len(labels)))


def equilibrium_matrix(C: sp.spmatrix, X: np.ndarray) -> sp.csr_matrix:
    """A (3N x B), coordinate-major: A @ q = vec(E X) (x rows, then y, then z)."""
    U = C @ X
    return sp.vstack([C.T @ sp.diags(U[:, d]) for d in range(3)]).tocsr()


def smallest_eigen(E: sp.spmatrix, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The k algebraically smallest eigenpairs of a symmetric matrix, ascending.

    Raises :class:`FormFindingError` when the sparse eigensolver does not converge.
    """
    n = E.shape[0]
    if n <= DENSE_LIMIT or k >= n - 1:
        return sla.eigh(E.toarray() if sp.issparse(E) else E, subset_by_index=[0, min(k, n) - 1])
    E = sp.csc_matrix(E)
    scale = abs(E).sum(axis=1).max()
    sigma = -1e-7 * scale
    # shift-invert just below zero finds the eigenvalues nearest it: the smallest ones when
    # E - sigma I is positive definite; when it is not, E has a clearly negative eigenvalue,
    # which Lanczos finds at the lower end of the spectrum
    v0 = np.linspace(1.0, 2.0, n)          # a fixed start: the same answer on every run
    try:
        if positive_definite(E - sigma * sp.identity(n, format="csc")):
            w, V = spla.eigsh(E, k=k, sigma=sigma, which="LM", v0=v0)
        else:
            w, V = spla.eigsh(E, k=k, which="SA", maxiter=50 * n, tol=1e-10, v0=v0)
    except spla.ArpackNoConvergence as exc:
        raise FormFindingError(f"the eigenvalue solver did not converge on the {n} x {n} force density "
                               f"matrix ({exc})") from None
    order = np.argsort(w)
    return w[order], V[:, order]


def _banded(M: sp.spmatrix) -> tuple[np.ndarray, int] | None:
    """M (symmetric) in upper banded storage after a reverse Cuthill-McKee ordering, or None if too wide."""
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    M = sp.csr_matrix(M)
    p = reverse_cuthill_mckee(M, symmetric_mode=True)
    B = M[p][:, p].tocoo()
    upper = B.col >= B.row
    bw = int((B.col - B.row)[upper].max()) if upper.any() else 0
    if bw > BANDED_LIMIT:
        return None
    ab = np.zeros((bw + 1, M.shape[0]))
    ab[bw + B.row[upper] - B.col[upper], B.col[upper]] = B.data[upper]
    return ab, bw


def positive_definite(M: sp.spmatrix) -> bool:
    """Whether a sparse symmetric matrix is positive definite: a banded Cholesky after RCM ordering."""
    band = _banded(M)
    if band is None:
        return bool(sla.eigh(sp.csr_matrix(M).toarray(), eigvals_only=True, subset_by_index=[0, 0])[0] > 0)
    try:
        sla.cholesky_banded(band[0], overwrite_ab=True, check_finite=False)
    except np.linalg.LinAlgError:
        return False
    return True


def spectrum(E: sp.spmatrix) -> np.ndarray:
    """Every eigenvalue of a symmetric matrix, ascending.

    Dense up to ``DENSE_LIMIT`` rows; above, through LAPACK's banded solver
    after a reverse Cuthill-McKee ordering (a spine's E has a bandwidth of a
    few prisms' nodes, so this costs N^2 times the bandwidth, not N^3),
    dense again when the bandwidth exceeds ``BANDED_LIMIT``.

    >>> import scipy.sparse as sp
    >>> spectrum(sp.csr_matrix([[2.0, -1.0], [-1.0, 2.0]])).tolist()
    [1.0, 3.0]
    """
    n = E.shape[0]
    band = None if n <= DENSE_LIMIT else _banded(E)
    if band is None:
        return sla.eigh(sp.csr_matrix(E).toarray(), eigvals_only=True)
    return np.sort(sla.eig_banded(band[0], lower=False, eigvals_only=True, check_finite=False))


def affine_fit(basis: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The combination of the basis columns closest to target (least squares)."""
    W, *_ = np.linalg.lstsq(basis, target, rcond=None)
    return basis @ W


def geometry_rank(X: np.ndarray, members: np.ndarray) -> int:
    """Rank of the B x 6 geometry matrix of member direction products (Zhang and Ohsaki's condition)."""
    U = X[members[:, 1]] - X[members[:, 0]]
    U = U / np.linalg.norm(U, axis=1).max()
    G = np.stack([U[:, 0] ** 2, U[:, 1] ** 2, U[:, 2] ** 2, 2 * U[:, 0] * U[:, 1],
                  2 * U[:, 1] * U[:, 2], 2 * U[:, 0] * U[:, 2]], axis=1)
    return int(np.linalg.matrix_rank(G, tol=1e-9))


def residual(C: sp.spmatrix, q: np.ndarray, X: np.ndarray) -> float:
    """Largest nodal force imbalance over the largest member force (dimensionless)."""
    U = C @ X
    member_force = np.abs(q) * np.linalg.norm(U, axis=1)
    imbalance = np.linalg.norm(C.T @ (q[:, None] * U), axis=1)
    return float(imbalance.max() / max(member_force.max(), 1e-300))


def twist_angles(structure: Structure, bottom: Sequence[int], top: Sequence[int]) -> np.ndarray:
    """Angles (degrees, about the bottom ring's centre axis) from each bottom node to the given top node."""
    X = structure.positions
    b, t = X[list(bottom)], X[list(top)]
    c_b, c_t = b.mean(0), t.mean(0)
    axis = c_t - c_b
    axis /= np.linalg.norm(axis)
    e1 = b[0] - c_b
    e1 -= axis * (e1 @ axis)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    ang = lambda p, c: np.arctan2((p - c) @ e2, (p - c) @ e1)  # noqa: E731
    d = np.degrees(ang(t, c_t) - ang(b, c_b))
    return (d + 180.0) % 360.0 - 180.0
