"""Form-finding of cable-strut structures: force density, adaptive force density, stability checks.

Notation (Schek; Zhang and Ohsaki, *Tensegrity Structures*, 2015): C is the
B x N connectivity matrix (row k has +1 at member k's second node and -1 at
its first, so C X are the member vectors), q the force densities (force /
length, tension positive), E = C^T diag(q) C the force density matrix.  A
structure with no external load is in equilibrium exactly when E X = 0: the
three coordinate columns and the all-ones vector lie in E's null space, so a
non-degenerate 3D equilibrium needs a rank deficiency of at least d + 1 = 4.

``formfinding.force_density`` (the classical method): with fixed nodes,
E_ff X_f = P_f - E_fx X_x is one sparse linear solve; without, the geometry
is E's null space, which exists only when the force densities have rank
deficiency 4 (otherwise a clear error, never a collapsed shape).

``formfinding.adaptive_force_density``: force densities shared by each
member class (``Structure.classes``: members related by symmetry) are sought
such that E has rank deficiency 4 and is positive semi-definite, and the
geometry is taken from E's null space.  Two stages:

1. optional (``start: force_density``): Zhang and Ohsaki's adaptive
   iteration in force-density space (2006): eigen-decompose E, set its four
   smallest eigenvalues to zero, and fit the class force densities to that
   matrix in least squares, until the rank deficiency is reached; the
   geometry is then E's null space, fitted affinely to the design;
2. always: Gauss-Newton (Levenberg-Marquardt damped, sparse) on the joint
   equilibrium equations E(q) X = 0 in both the class force densities and the
   coordinates, started from the stage 1 result or directly from the design
   (``start: geometry``, the default).  It converges quadratically to the
   self-equilibrium nearest the design, where stage 1 alone converges
   linearly and, for multi-layer spines, towards degenerate null spaces.

Stage 2 details.  E X = 0 is homogeneous in X, so the lowest node and the
height of the next one up are held (otherwise shrinking the geometry would
"reduce" the residual); the scale of q is fixed by holding its largest class.
Structures that declare an n-fold rotational symmetry (``meta
["cyclic_symmetry"]``: order and node map, as the tensegrity generators do)
are solved on one node per orbit: n times fewer unknowns, and the result
is exactly symmetric.  A generator's ``meta["force_density_hint"]`` (the
spine's: the force densities that hold its interior in equilibrium) is the
start, with the missing classes fitted at the out-of-balance nodes; Gauss-
Newton then moves only the unknowns near those nodes first (an active set
grown until it converges).  For a balanced spine design that is a local
correction at the two ends: about 4 iterations at any length (see
``bench/formfinding.py``).

The final geometry is the null space of E(q) fitted to the Gauss-Newton
result (when E is positive semi-definite), so both definitions agree; the force densities are then scaled so
that the largest cable force is ``prestress`` newtons, and rest lengths follow
from each member's EA (L0 = L EA / (EA + F)).

``formfinding.stability``: Zhang and Ohsaki's super-stability conditions (E
positive semi-definite, rank N - 4, the geometry matrix of member direction
products of rank 6), and from the equilibrium matrix A (3N x B) the number of
self-stress states B - rank A and of infinitesimal mechanisms 3N - 6 - rank A
(free-standing) or 3 N_free - rank A_free (with fixed nodes).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from flowgraph.node import Input, Node, Output, Param

from .model import Structure

__all__ = ["FormFindingError", "AdaptiveResult", "StabilityReport", "connectivity", "force_density_matrix",
           "class_matrix", "solve_force_density", "adaptive_force_density", "stability", "twist_angles"]

DENSE_LIMIT = 1200


class FormFindingError(ValueError):
    """The requested equilibrium does not exist (or was not found); the message says why."""


# ---------------------------------------------------------------- matrices
def connectivity(structure: Structure) -> sp.csr_matrix:
    """C (B x N): C @ X gives member vectors (second node minus first)."""
    b, n = structure.member_count, structure.node_count
    rows = np.repeat(np.arange(b), 2)
    cols = structure.members[:, ::-1].ravel()
    vals = np.tile([1.0, -1.0], b)
    return sp.csr_matrix((vals, (rows, cols)), shape=(b, n))


def force_density_matrix(C: sp.spmatrix, q: np.ndarray) -> sp.csr_matrix:
    """E = C^T diag(q) C (N x N, sparse, symmetric)."""
    return (C.T @ sp.diags(q) @ C).tocsr()


def class_matrix(classes: Sequence[str]) -> tuple[list[str], sp.csr_matrix]:
    """Class labels in first-seen order and G (B x g) with q = G @ t."""
    labels = list(dict.fromkeys(classes))
    index = {c: k for k, c in enumerate(labels)}
    col = np.fromiter((index[c] for c in classes), dtype=np.int64, count=len(classes))
    return labels, sp.csr_matrix((np.ones(len(col)), (np.arange(len(col)), col)), shape=(len(col), len(labels)))


def _equilibrium_matrix(C: sp.spmatrix, X: np.ndarray) -> sp.csr_matrix:
    """A (3N x B), coordinate-major: A @ q = vec(E X) (x rows, then y, then z)."""
    U = C @ X
    return sp.vstack([C.T @ sp.diags(U[:, d]) for d in range(3)]).tocsr()


def _smallest_eigen(E: sp.spmatrix, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The k algebraically smallest eigenpairs of a symmetric matrix."""
    n = E.shape[0]
    if n <= DENSE_LIMIT or k >= n - 1:
        w, V = sla.eigh(E.toarray() if sp.issparse(E) else E, subset_by_index=[0, min(k, n) - 1])
        return w, V
    E = sp.csc_matrix(E)
    scale = abs(E).sum(axis=1).max()
    sigma = -1e-7 * scale
    # shift-invert just below zero finds the eigenvalues nearest it: the smallest ones when
    # E - sigma I is positive definite; when it is not, E has a clearly negative eigenvalue,
    # which Lanczos finds at the lower end of the spectrum
    definite = _positive_definite(E - sigma * sp.identity(n, format="csc"))
    if definite:
        w, V = spla.eigsh(E, k=k, sigma=sigma, which="LM")
    else:
        w, V = spla.eigsh(E, k=k, which="SA", maxiter=50 * n, tol=1e-10)
    order = np.argsort(w)
    return w[order], V[:, order]


def _positive_definite(M: sp.spmatrix) -> bool:
    """Whether a sparse symmetric matrix is positive definite: a banded Cholesky after RCM ordering."""
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    M = sp.csr_matrix(M)
    p = reverse_cuthill_mckee(M, symmetric_mode=True)
    B = M[p][:, p].tocoo()
    upper = B.col >= B.row
    bw = int((B.col - B.row)[upper].max()) if upper.any() else 0
    if bw > 3000:
        return bool(sla.eigh(M.toarray(), eigvals_only=True, subset_by_index=[0, 0])[0] > 0)
    ab = np.zeros((bw + 1, M.shape[0]))
    ab[bw + B.row[upper] - B.col[upper], B.col[upper]] = B.data[upper]
    try:
        sla.cholesky_banded(ab, overwrite_ab=True, check_finite=False)
    except np.linalg.LinAlgError:
        return False
    return True


def _affine_fit(basis: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The combination of the basis columns closest to target (least squares)."""
    W, *_ = np.linalg.lstsq(basis, target, rcond=None)
    return basis @ W


def _geometry_rank(X: np.ndarray, members: np.ndarray) -> int:
    U = X[members[:, 1]] - X[members[:, 0]]
    U = U / np.linalg.norm(U, axis=1).max()
    G = np.stack([U[:, 0] ** 2, U[:, 1] ** 2, U[:, 2] ** 2, 2 * U[:, 0] * U[:, 1],
                  2 * U[:, 1] * U[:, 2], 2 * U[:, 0] * U[:, 2]], axis=1)
    return int(np.linalg.matrix_rank(G, tol=1e-9))


def _residual(C: sp.spmatrix, q: np.ndarray, X: np.ndarray) -> float:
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


# ---------------------------------------------------------- force density
def solve_force_density(structure: Structure, q: np.ndarray, *, fixed: np.ndarray | None = None,
                        loads: np.ndarray | None = None) -> np.ndarray:
    """Equilibrium positions for given force densities (Schek's force density method).

    With fixed nodes (``fixed`` or the structure's), one sparse solve for the
    free ones; without, the geometry from E's null space (affinely closest to
    the current positions), which exists only for rank deficiency >= 4.
    """
    q = np.asarray(q, float)
    if q.shape != (structure.member_count,):
        raise FormFindingError(f"need one force density per member ({structure.member_count}), got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        raise FormFindingError("force densities contain NaN or infinite values")
    C = connectivity(structure)
    E = force_density_matrix(C, q)
    X0 = structure.positions
    fixed = structure.fixed if fixed is None else np.asarray(fixed, bool)
    P = np.zeros_like(X0) if loads is None else np.broadcast_to(np.asarray(loads, float), X0.shape)
    if fixed.any():
        free = ~fixed
        if not free.any():
            return X0.copy()
        Eff = E[free][:, free].tocsc()
        rhs = P[free] - E[free][:, fixed] @ X0[fixed]
        with warnings.catch_warnings():
            warnings.simplefilter("error", spla.MatrixRankWarning)
            try:
                lu = spla.splu(Eff)
                Xf = lu.solve(np.ascontiguousarray(rhs))
            except (RuntimeError, spla.MatrixRankWarning):
                raise FormFindingError(
                    "the free nodes' force density matrix is singular: these force densities and fixed nodes "
                    "have no unique equilibrium (a node or part held by nothing, or tension and compression "
                    "cancelling)") from None
        if not np.all(np.isfinite(Xf)):
            raise FormFindingError("the equilibrium solve produced non-finite positions (singular system)")
        X = X0.copy()
        X[free] = Xf
        return X
    if loads is not None and np.any(P):
        raise FormFindingError("a free-standing structure cannot carry loads: fix some nodes")
    w, V = _smallest_eigen(E, min(8, structure.node_count))
    scale = max(np.abs(w).max(), abs(E).sum(axis=1).max())
    zero = np.abs(w) < 1e-9 * scale
    deficiency = int(zero.sum())
    if deficiency < 4:
        raise FormFindingError(
            f"these force densities have no 3D equilibrium: the force density matrix has rank deficiency "
            f"{deficiency}, a 3D structure needs 4 (its smallest eigenvalues: "
            + ", ".join(f"{v:.3g}" for v in w[:5]) + ")")
    X = _affine_fit(V[:, zero], X0)
    if np.linalg.matrix_rank(X - X.mean(0), tol=1e-9 * np.abs(X).max()) < 3:
        raise FormFindingError("the force densities' null space gives a flat or collapsed geometry, not a 3D one")
    return X


# ------------------------------------------------- adaptive force density
@dataclass(frozen=True)
class AdaptiveResult:
    """What ``adaptive_force_density`` found."""

    structure: Structure                 # equilibrium positions, force densities, rest lengths
    class_force_densities: dict[str, float]
    forces: np.ndarray                   # N, tension positive
    lengths: np.ndarray                  # m
    residual: float                      # largest nodal imbalance / largest member force
    iterations: int                      # Gauss-Newton iterations (plus stage 1 ones, if run)
    stage1_iterations: int
    rank_deficiency: int


def _sign_pattern(structure: Structure, G: sp.csr_matrix) -> np.ndarray:
    kind_sign = np.where(np.array(structure.kinds) == "strut", -1.0, 1.0)
    first = np.asarray(G.argmax(axis=0)).ravel()   # a member of each class
    return kind_sign[first]


def _zhang_ohsaki(C: sp.csr_matrix, G: sp.csr_matrix, t: np.ndarray,
                  max_iterations: int, tol: float) -> tuple[np.ndarray, int]:
    """Stage 1: Zhang and Ohsaki's iteration in class force densities."""
    g = G.shape[1]
    # E(t) = sum_c t_c E_c; Gram matrix <E_c, E_d> and <E_c, E_bar> need only sparse products
    Ec = [force_density_matrix(C, G[:, c].toarray().ravel()) for c in range(g)]
    gram = np.array([[Ec[a].multiply(Ec[b]).sum() for b in range(g)] for a in range(g)])
    ref = int(np.argmax(np.abs(t)))
    for it in range(1, max_iterations + 1):
        E = sum((tc * e for tc, e in zip(t, Ec)), sp.csr_matrix(Ec[0].shape))
        w, V = _smallest_eigen(E, 5)
        scale = abs(E).sum(axis=1).max()
        if np.all(np.abs(w[:4]) < tol * scale) and w[4] > tol * scale:
            return t, it
        # E_bar = E - sum_{i<4} w_i v_i v_i^T; <E_c, E_bar> = <E_c, E> - sum_i w_i v_i^T E_c v_i
        rhs = gram @ t - np.array([sum(w[i] * (V[:, i] @ (e @ V[:, i])) for i in range(4)) for e in Ec])
        t_new = np.linalg.lstsq(gram, rhs, rcond=None)[0]
        t = t_new * (t[ref] / t_new[ref])
    return t, max_iterations


def _levenberg_marquardt(x: np.ndarray, residual: Callable[[np.ndarray], np.ndarray],
                         jacobian: Callable[[np.ndarray], sp.spmatrix], converged: Callable[[np.ndarray], bool],
                         max_iterations: int) -> tuple[np.ndarray, int, bool]:
    """Minimise |residual(x)|^2 from x: sparse Levenberg-Marquardt with identity damping.

    Identity damping (not Marquardt's diagonal) makes each step the smallest
    move that reduces the residual, so on an underdetermined system (a
    tensegrity has many equilibria) the iteration ends near where it started.
    Returns (x, iterations, converged).
    """
    r = residual(x)
    mu = 1e-6
    for it in range(max_iterations):
        if converged(x):
            return x, it, True
        J = jacobian(x).tocsr()
        JTJ = (J.T @ J).tocsc()
        grad = J.T @ r
        eye = sp.identity(JTJ.shape[0], format="csc")
        base = float(r @ r)
        while True:
            try:
                step = spla.splu((JTJ + mu * eye).tocsc()).solve(-grad)
            except RuntimeError:
                step = None
            if step is not None and np.all(np.isfinite(step)):
                xn = x + step
                rn = residual(xn)
                if float(rn @ rn) < base:
                    x, r = xn, rn
                    mu = max(mu / 10.0, 1e-15)
                    break
            mu *= 10.0
            if mu > 1e12:
                return x, it + 1, False
    return x, max_iterations, converged(x)


def _gauss_newton(C: sp.csr_matrix, G: sp.csr_matrix, X: np.ndarray, t: np.ndarray, tol: float,
                  max_iterations: int) -> tuple[np.ndarray, np.ndarray, int, float]:
    """Stage 2: minimise |E(Gt) X|^2 over X and t (all nodes).

    The scale of t is fixed by holding its largest entry (a normalisation row
    t0 . t = 1 would couple every class and make the normal matrix dense).
    """
    n = X.shape[0]
    keep = np.arange(len(t)) != int(np.argmax(np.abs(t)))
    Gk = G[:, keep].tocsc()
    # pin the three lowest nodes and the z of the next node up: E X = 0 is homogeneous in X, and
    # an unpinned geometry would shrink to reduce the residual (see _gauss_newton_reduced)
    order = np.argsort(X[:, 2], kind="stable")
    above = next((k for k in order[3:] if X[k, 2] > X[order[2], 2] + 1e-9 * np.abs(X).max()), order[-1])
    free = np.ones((3, n), bool)   # coordinate-major, like the residual
    free[:, order[:3]] = False
    free[2, above] = False
    free = free.ravel()
    nfree = int(free.sum())
    base_x, base_t = X.T.ravel().copy(), t.copy()

    def unpack(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = base_x.copy()
        x[free] = z[:nfree]
        tt = base_t.copy()
        tt[keep] = z[nfree:]
        return x.reshape(3, n).T, tt

    def residual(z: np.ndarray) -> np.ndarray:
        X, t = unpack(z)
        return (force_density_matrix(C, G @ t) @ X).T.ravel()

    def jacobian(z: np.ndarray) -> sp.spmatrix:
        X, t = unpack(z)
        E = force_density_matrix(C, G @ t)
        return sp.hstack([sp.block_diag([E, E, E], format="csc")[:, free], _equilibrium_matrix(C, X) @ Gk])

    z0 = np.concatenate([base_x[free], base_t[keep]])
    z, its, _ = _levenberg_marquardt(z0, residual, jacobian, lambda z: _residual(C, G @ unpack(z)[1], unpack(z)[0]) < tol,
                                     max_iterations)
    X, t = unpack(z)
    return X, t, its, _residual(C, G @ t, X)


class _CyclicReduction:
    """Orbit representatives of a structure with n-fold rotational symmetry about the z axis.

    With one force density per class (classes are the symmetry orbits of
    members), E commutes with the rotation, so the equilibrium equations at
    one node per orbit imply all the others: the unknowns are the
    representatives' coordinates Y (X_v = R^s(v) Y_rep(v)), n times fewer.
    """

    def __init__(self, structure: Structure, order: int, node_map: Sequence[int], centre: np.ndarray) -> None:
        n_nodes = structure.node_count
        sigma = np.asarray(node_map, dtype=np.int64)
        if sigma.shape != (n_nodes,) or sorted(sigma.tolist()) != list(range(n_nodes)):
            raise ValueError("cyclic_symmetry.node_map must be a permutation of the nodes")
        rep = np.full(n_nodes, -1)
        shift = np.zeros(n_nodes, dtype=np.int64)
        reps: list[int] = []
        for v in range(n_nodes):
            if rep[v] >= 0:
                continue
            u, s_ = v, 0
            while rep[u] < 0:
                rep[u], shift[u] = len(reps), s_
                u, s_ = sigma[u], s_ + 1
            reps.append(v)
        self.order, self.centre = order, centre
        self.rep, self.shift, self.reps = rep, shift % order, np.array(reps)
        ang = 2 * np.pi * np.arange(order) / order
        c, s = np.cos(ang), np.sin(ang)
        R = np.zeros((order, 3, 3))
        R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
        self.R = R
        # incidences at representative nodes: (row rep index, other node, member)
        a, b = structure.members[:, 0], structure.members[:, 1]
        is_rep = np.zeros(n_nodes, bool)
        is_rep[self.reps] = True
        rows, others, mems = [], [], []
        for end, other in ((a, b), (b, a)):
            sel = is_rep[end]
            rows.append(rep[end[sel]])
            others.append(other[sel])
            mems.append(np.flatnonzero(sel))
        self.rows = np.concatenate(rows)
        self.other_rep = rep[np.concatenate(others)]
        self.other_rot = R[self.shift[np.concatenate(others)]]          # (k, 3, 3)
        self.members = np.concatenate(mems)
        self.size = len(reps)

    def symmetric(self, X: np.ndarray, tol: float = 1e-9) -> bool:
        Y = X - self.centre
        pred = np.einsum("kij,kj->ki", self.R[self.shift], Y[self.reps[self.rep]])
        return bool(np.abs(pred - Y).max() <= tol * max(np.abs(Y).max(), 1e-300))

    def expand(self, Y: np.ndarray) -> np.ndarray:
        return np.einsum("kij,kj->ki", self.R[self.shift], Y[self.rep]) + self.centre

    def matrix(self, q: np.ndarray) -> sp.csr_matrix:
        """Reduced E (3R x 3R): residual at the representatives = matrix @ Y (node-major)."""
        qk = q[self.members]
        blocks = qk[:, None, None] * self.other_rot
        r3 = 3 * self.rows[:, None, None] + np.arange(3)[None, :, None]
        c3 = 3 * self.other_rep[:, None, None] + np.arange(3)[None, None, :]
        diag_rows = 3 * self.rows[:, None] + np.arange(3)[None, :]
        data = np.concatenate([blocks.ravel(), -np.repeat(qk, 3)])
        ri = np.concatenate([np.broadcast_to(r3, blocks.shape).ravel(), diag_rows.ravel()])
        ci = np.concatenate([np.broadcast_to(c3, blocks.shape).ravel(), diag_rows.ravel()])
        return sp.csr_matrix((data, (ri, ci)), shape=(3 * self.size, 3 * self.size))

    def class_jacobian(self, Y: np.ndarray, G: sp.csc_matrix) -> sp.csr_matrix:
        """d(residual)/dt (3R x g): the member vectors at the representatives, summed per class."""
        vec = np.einsum("kij,kj->ki", self.other_rot, Y[self.other_rep]) - Y[self.rows]
        c = np.asarray(G.argmax(axis=1)).ravel()[self.members]   # G has one 1 per row: the class
        ri = (3 * self.rows[:, None] + np.arange(3)[None, :]).ravel()
        ci = np.repeat(c, 3)
        return sp.csr_matrix((vec.ravel(), (ri, ci)), shape=(3 * self.size, G.shape[1]))


def _cyclic_reduction(structure: Structure, X: np.ndarray) -> _CyclicReduction | None:
    sym = structure.meta.get("cyclic_symmetry")
    if not sym:
        return None
    try:
        red = _CyclicReduction(structure, int(sym["order"]), sym["node_map"], np.zeros(3))
    except (KeyError, TypeError, ValueError):
        return None
    return red if red.symmetric(X) else None


def _gauss_newton_reduced(red: _CyclicReduction, G: sp.csr_matrix, X: np.ndarray, t: np.ndarray, tol: float,
                          max_iterations: int, C: sp.csr_matrix) -> tuple[np.ndarray, np.ndarray, int, float]:
    """Stage 2 on the orbit representatives (see :class:`_CyclicReduction`).

    Only the unknowns near the out-of-balance nodes move at first (an active
    set grown ring by ring until it converges, at worst to everything): a
    design that is already in equilibrium except locally is corrected there,
    instead of by a correction spread over the whole structure.
    """
    Y = X[red.reps].copy()
    ref = int(np.argmax(np.abs(t)))
    # E X = 0 is homogeneous in X: shrinking the geometry would reduce the residual, so pin the
    # lowest representative (position: scale, rotation and height) and the z of the next one up
    by_height = np.argsort(Y[:, 2], kind="stable")
    low = int(by_height[0])
    high = int(next((k for k in by_height[1:] if Y[k, 2] > Y[low, 2] + 1e-9 * np.abs(Y).max()), by_height[-1]))
    pinned = np.zeros(3 * red.size, bool)
    pinned[3 * low:3 * low + 3] = True
    pinned[3 * high + 2] = True
    Gc = G.tocsc()
    member_class = np.asarray(G.argmax(axis=1)).ravel()
    adjacency = sp.csr_matrix((np.ones(len(red.rows)), (red.rows, red.other_rep)), shape=(red.size, red.size))
    adjacency = ((adjacency + adjacency.T + sp.identity(red.size)) > 0).astype(float).tocsr()
    r0 = red.matrix(G @ t) @ Y.ravel()
    force_scale = float(np.abs(G @ t).max() * np.abs(Y).max())
    active = np.linalg.norm(r0.reshape(-1, 3), axis=1) > 1e-9 * force_scale
    rings, total = 2, 0
    while True:
        grown = active.astype(float)
        for _ in range(rings):
            grown = adjacency @ grown
        act_nodes = grown > 0
        everything = bool(act_nodes.all())
        free = np.repeat(act_nodes, 3) & ~pinned
        act_classes = np.zeros(len(t), bool)
        act_classes[member_class[red.members[act_nodes[red.rows]]]] = True
        act_classes[ref] = False
        nfree = int(free.sum())
        base_y, base_t = Y.ravel().copy(), t.copy()

        def unpack(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            y = base_y.copy()
            y[free] = z[:nfree]
            tt = base_t.copy()
            tt[act_classes] = z[nfree:]
            return y.reshape(-1, 3), tt

        def residual(z: np.ndarray) -> np.ndarray:
            Y, t = unpack(z)
            return red.matrix(G @ t) @ Y.ravel()

        def jacobian(z: np.ndarray) -> sp.spmatrix:
            Y, t = unpack(z)
            return sp.hstack([red.matrix(G @ t)[:, free], red.class_jacobian(Y, Gc)[:, act_classes]])

        def converged(z: np.ndarray) -> bool:
            Y, t = unpack(z)
            return _residual(C, G @ t, red.expand(Y)) < tol

        z0 = np.concatenate([base_y[free], base_t[act_classes]])
        budget = max_iterations if everything else min(max_iterations, 12)
        z, its, ok = _levenberg_marquardt(z0, residual, jacobian, converged, budget)
        Y, t = unpack(z)
        total += its
        if ok or everything:
            X = red.expand(Y)
            return X, t, total, _residual(C, G @ t, X)
        rings *= 2


def _initial_class_densities(C: sp.csr_matrix, G: sp.csr_matrix, X: np.ndarray, signs: np.ndarray) -> np.ndarray:
    """Class force densities closest to equilibrium at the design: min |A G t| with |t| = 1."""
    AG = (_equilibrium_matrix(C, X) @ G).tocsc()
    K = (AG.T @ AG).toarray() if AG.shape[1] <= DENSE_LIMIT else None
    if K is not None:
        w, V = sla.eigh(K, subset_by_index=[0, 0])
        t = V[:, 0]
    else:
        K = (AG.T @ AG).tocsc()
        scale = abs(K).sum(axis=1).max()
        w, V = spla.eigsh(K, k=1, sigma=-1e-9 * scale, which="LM")
        t = V[:, 0]
    return t * (np.sign(t @ signs) or 1.0)


def _complete_hint(C: sp.csr_matrix, G: sp.csr_matrix, X: np.ndarray, labels: list[str],
                   hint: Mapping[str, float], signs: np.ndarray) -> np.ndarray:
    """Start force densities from a generator's hint (``meta["force_density_hint"]``).

    The spine's generator knows the force densities that hold its interior in
    equilibrium.  Classes the hint leaves out (the end rings) and classes at
    nodes still out of balance are fitted by least squares with the others
    held, so only the ends start out of balance and Gauss-Newton corrects
    them locally.
    """
    t = np.array([float(hint.get(c, 0.0)) for c in labels])
    known = np.array([c in hint for c in labels])
    A = _equilibrium_matrix(C, X)
    node_res = np.linalg.norm((A @ (G @ t)).reshape(3, -1), axis=0)
    scale = np.abs(G @ t).max() * np.abs(X).max()
    unbalanced = node_res > 1e-9 * scale
    ends = C.indices.reshape(-1, 2)          # C has exactly two entries per row
    touches = unbalanced[ends].any(axis=1).astype(float)
    local = ~known | (np.asarray(G.T @ touches).ravel() > 0)
    if local.all():
        return _initial_class_densities(C, G, X, signs)
    AG = (A @ G).tocsc()
    t[local] = np.linalg.lstsq(AG[:, local].toarray(), -(AG[:, ~local] @ t[~local]), rcond=None)[0]
    return t / np.linalg.norm(t)


def adaptive_force_density(structure: Structure, *, class_force_densities: Mapping[str, float] | None = None,
                           start: str = "geometry", prestress: float = 1.0, tol: float = 1e-12,
                           max_iterations: int = 100, stage1_iterations: int = 2000) -> AdaptiveResult:
    """Self-equilibrium of a tensegrity with one force density per member class.

    ``start``: ``geometry`` (Gauss-Newton from the design, default) or
    ``force_density`` (Zhang and Ohsaki's iteration from
    ``class_force_densities``, default cables 1 and struts -1, then
    Gauss-Newton).  Raises :class:`FormFindingError` when no 3D
    self-equilibrium with cables in tension and struts in compression is found.
    """
    if start not in ("geometry", "force_density"):
        raise ValueError(f"start must be 'geometry' or 'force_density', got {start!r}")
    if not prestress > 0:
        raise ValueError(f"prestress must be positive (newtons of the largest cable force), got {prestress}")
    if structure.member_count == 0:
        raise FormFindingError("the structure has no members")
    C = connectivity(structure)
    labels, G = class_matrix(structure.classes)
    signs = _sign_pattern(structure, G)
    centre = structure.positions.mean(0)
    if structure.meta.get("cyclic_symmetry"):
        centre = np.array([0.0, 0.0, centre[2]])   # keep the symmetry axis (z) where it is
    size = float(np.abs(structure.positions - centre).max()) or 1.0
    design = (structure.positions - centre) / size
    stage1 = 0
    if start == "force_density":
        given = dict(class_force_densities or {})
        unknown = sorted(set(given) - set(labels))
        if unknown:
            raise ValueError(f"unknown member class(es) {', '.join(unknown)}; the structure's classes are "
                             + ", ".join(labels))
        t = np.array([float(given.get(c, s)) for c, s in zip(labels, signs)])
        t, stage1 = _zhang_ohsaki(C, G, t, stage1_iterations, 1e-6)
        w, V = _smallest_eigen(force_density_matrix(C, G @ t), 4)
        X = _affine_fit(V, design)
        if np.linalg.matrix_rank(X - X.mean(0), tol=1e-6) < 3:
            raise FormFindingError("Zhang-Ohsaki iteration reached a flat or collapsed null space; "
                                   "try start: geometry")
    else:
        X = design.copy()
        hint = structure.meta.get("force_density_hint") or {}
        if hint and set(hint) <= set(labels):
            t = _complete_hint(C, G, X, labels, hint, signs)
        else:
            t = _initial_class_densities(C, G, X, signs)
    red = _cyclic_reduction(structure, X)
    if red is not None:
        X, t, iterations, res = _gauss_newton_reduced(red, G, X, t, tol, max_iterations, C)
    else:
        X, t, iterations, res = _gauss_newton(C, G, X, t, tol, max_iterations)
    q = G @ t
    if not np.all(np.isfinite(q)) or res > max(1e3 * tol, 1e-9):
        raise FormFindingError(f"no self-equilibrium found near this design (force imbalance {res:.2e} of the "
                               f"largest member force after {iterations} iterations)")
    wrong = [labels[c] for c in range(len(labels)) if np.sign(t[c]) != signs[c]]
    if wrong:
        raise FormFindingError(
            "the self-equilibrium nearest this design has cables in compression or struts in tension "
            f"(classes {', '.join(wrong[:6])}{'...' if len(wrong) > 6 else ''}); no valid tensegrity "
            "here: change the design (twist, stagger, overlap)")
    if np.linalg.matrix_rank(X - X.mean(0), tol=1e-8 * np.abs(X).max()) < 3:
        raise FormFindingError("the self-equilibrium nearest this design is flat or collapsed, not 3D")
    # E X = 0 with a 3D X: E has rank deficiency >= 4.  When E is also positive semi-definite its four
    # smallest eigenvectors span that null space, and the geometry is taken from there (fitted to
    # the Gauss-Newton coordinates, which agree to rounding)
    E = force_density_matrix(C, q)
    w, V = _smallest_eigen(E, 5)
    top = abs(E).sum(axis=1).max()
    deficiency = int(np.sum(np.abs(w) < 1e-8 * top))
    if w[0] > -1e-8 * top and deficiency >= 4:
        Xn = _affine_fit(V[:, :4], X)
        if np.abs(Xn - X).max() < 1e-6:
            X = Xn
    positions = X * size + centre
    # shift so the base (fixed nodes, or the lowest node) keeps its design height and centre
    anchor = structure.fixed if structure.fixed.any() else np.ones(structure.node_count, bool)
    positions = positions + (structure.positions[anchor].mean(0) - positions[anchor].mean(0))
    lengths = np.linalg.norm(C @ positions, axis=1)
    forces = q * lengths
    cable = np.array(structure.kinds) != "strut"
    scale_q = prestress / np.abs(forces[cable]).max() if cable.any() else prestress / np.abs(forces).max()
    q = q * scale_q
    forces = forces * scale_q
    ea = structure.EA
    rest = np.where(np.isfinite(ea), lengths * ea / (ea + forces), np.nan)
    if np.any(rest[np.isfinite(rest)] <= 0):
        bad = int(np.flatnonzero(rest <= 0)[0])
        raise FormFindingError(f"member {structure.member_names()[bad]}: prestress {forces[bad]:.3g} N exceeds "
                               f"its EA {ea[bad]:.3g} N (no positive rest length); lower the prestress")
    result = structure.replace(positions=positions, force_density=q, rest_lengths=rest,
                               meta={**structure.meta, "form_finding": "adaptive_force_density",
                                     "prestress": prestress})
    return AdaptiveResult(structure=result, class_force_densities={c: float(v * scale_q) for c, v in zip(labels, t)},
                          forces=forces, lengths=lengths, residual=_residual(C, q, positions),
                          iterations=iterations + stage1, stage1_iterations=stage1, rank_deficiency=deficiency)


# ---------------------------------------------------------------- stability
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
    signs_ok: bool                # cables in tension, struts in compression
    notes: tuple[str, ...] = field(default=())

    @property
    def super_stable(self) -> bool:
        return (self.positive_semidefinite and self.rank_deficiency == 4 and self.geometry_rank == 6
                and self.signs_ok and self.residual < 1e-6)

    def to_dict(self) -> dict[str, Any]:
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        out["notes"] = list(self.notes)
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
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)


def _rank_dense(A: np.ndarray) -> int:
    s = np.linalg.svd(A, compute_uv=False)
    return int(np.sum(s > max(A.shape) * np.finfo(float).eps * 1e3 * (s[0] if len(s) else 0)))


def _nullity_sparse(M: sp.spmatrix) -> int:
    """Dimension of the null space of a sparse matrix, from the small eigenvalues of M^T M."""
    K = (M.T @ M).tocsc()
    scale = abs(K).sum(axis=1).max()
    k = 16
    while True:
        k = min(k, K.shape[0] - 2)
        w = spla.eigsh(K, k=k, sigma=-1e-8 * scale, which="LM", return_eigenvectors=False)
        zero = int(np.sum(np.abs(w) < 1e-10 * scale))
        if zero < k or k >= K.shape[0] - 2:
            return zero
        k *= 2


def stability(structure: Structure, *, force_density: np.ndarray | None = None) -> StabilityReport:
    """Check a structure's force densities (its own, or given) against the stability conditions."""
    q = structure.force_density if force_density is None else np.asarray(force_density, float)
    if q is None:
        raise FormFindingError("the structure has no force densities: form-find it first "
                               "(formfinding.adaptive_force_density or formfinding.force_density)")
    n, b = structure.node_count, structure.member_count
    C = connectivity(structure)
    X = structure.positions
    E = force_density_matrix(C, q)
    if n <= DENSE_LIMIT:
        w = sla.eigh(E.toarray(), eigvals_only=True)
        top = np.abs(w).max()
        psd = bool(w[0] > -1e-9 * top)
    else:
        w, _ = _smallest_eigen(E, 8)
        top = spla.eigsh(E, k=1, which="LA", return_eigenvectors=False)[0]
        psd = bool(w[0] > -1e-9 * top)
    deficiency = int(np.sum(np.abs(w) < 1e-8 * top))
    fifth = float(w[4] / top) if len(w) > 4 else float("nan")
    notes: list[str] = []
    fixed = structure.fixed
    free_standing = not fixed.any()
    A = _equilibrium_matrix(C, X)
    # rows of A are coordinate-major (all x, all y, all z); the free-node rows when nodes are fixed
    rows = np.tile(~fixed, 3) if not free_standing else np.ones(3 * n, bool)
    A_use = A[rows]
    if A_use.shape[0] * b <= 6_000_000:
        rank = _rank_dense(A_use.toarray())
    else:
        rank = b - _nullity_sparse(A_use)
        notes.append("ranks from sparse eigenvalue counts (large structure)")
    dof = 3 * n - 6 if free_standing else 3 * int((~fixed).sum())
    if not free_standing:
        notes.append("self-stress states and mechanisms counted with the fixed nodes held")
    kinds = np.array(structure.kinds)
    signs_ok = bool(np.all(q[kinds == "strut"] < 0) and np.all(q[kinds != "strut"] > 0))
    return StabilityReport(
        nodes=n, members=b, free_standing=free_standing, rank_deficiency=deficiency, positive_semidefinite=psd,
        min_eigenvalue=float(w[0] / top), fifth_eigenvalue=fifth, geometry_rank=_geometry_rank(X, structure.members),
        equilibrium_rank=rank, self_stress_states=b - rank, mechanisms=max(dof - rank, 0),
        residual=_residual(C, q, X), signs_ok=signs_ok, notes=tuple(notes))


# ------------------------------------------------------------------- nodes
def _per_member(structure: Structure, values: Any, what: str) -> np.ndarray:
    """Force densities from a number, a list (one per member) or a mapping by group/class."""
    b = structure.member_count
    if isinstance(values, Mapping):
        out = np.full(b, np.nan)
        known = set(structure.groups) | set(structure.classes)
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"{what}: unknown group or class {', '.join(map(repr, unknown))}; groups are "
                             + ", ".join(dict.fromkeys(structure.groups)))
        for key, v in values.items():       # groups first, classes override
            if key in structure.groups:
                out[np.array([g == key for g in structure.groups])] = float(v)
        for key, v in values.items():
            if key in structure.classes and key not in structure.groups:
                out[np.array([c == key for c in structure.classes])] = float(v)
        if np.isnan(out).any():
            missing = sorted({g for g, x in zip(structure.groups, out) if np.isnan(x)})
            raise ValueError(f"{what}: no value for group(s) {', '.join(missing)}")
        return out
    arr = np.asarray(values, float)
    if arr.ndim == 0:
        return np.full(b, float(arr))
    if arr.shape != (b,):
        raise ValueError(f"{what}: need one value per member ({b}) or a mapping by group, got {arr.size} values")
    return arr


class ForceDensityNode(Node):
    """Equilibrium geometry for given force densities (per member, or per group/class)."""

    type_name = "formfinding.force_density"
    structure = Input(type=Structure, doc="topology, fixed nodes and the positions of fixed nodes")
    force_densities = Input(doc="N/m: a number, one per member, or {group or class: value}")
    loads = Input(None, doc="N: optional (N x 3) nodal loads (needs fixed nodes)")
    use_fixed = Param(True, type=bool, doc="hold the structure's fixed nodes (false: free-standing null space)")
    result = Output(type=Structure, doc="the structure at equilibrium, with its force densities")
    positions = Output(doc="(N x 3) equilibrium positions, m")
    forces = Output(doc="member forces, N (tension positive)")

    def compute(self, structure: Structure, force_densities: Any, loads: Any) -> dict[str, Any]:
        q = _per_member(structure, force_densities, "force_densities")
        fixed = structure.fixed if self.params["use_fixed"] else np.zeros(structure.node_count, bool)
        if loads is not None:
            loads = np.asarray(loads, float)
            if loads.shape not in ((3,), (structure.node_count, 3)):
                raise ValueError(f"loads must be (N x 3) = ({structure.node_count} x 3) or one 3-vector, "
                                 f"got shape {loads.shape}")
        X = solve_force_density(structure, q, fixed=fixed, loads=loads)
        result = structure.replace(positions=X, force_density=q)
        return {"result": result, "positions": X, "forces": q * result.lengths()}


class AdaptiveForceDensityNode(Node):
    """Self-equilibrium with one force density per member class (Zhang-Ohsaki AFDM + Gauss-Newton)."""

    type_name = "formfinding.adaptive_force_density"
    structure = Input(type=Structure, doc="the design (topology, classes, design positions, EA)")
    prestress = Input(1.0, type=float, unit="N", doc="force in the most tensioned cable")
    start = Param("geometry", type=str, choices=("geometry", "force_density"),
                  doc="geometry: Gauss-Newton from the design; force_density: Zhang-Ohsaki iteration first")
    initial = Param({}, type=dict, doc="start force densities per class (start: force_density)")
    tolerance = Param(1e-12, type=float, doc="force imbalance / largest member force to reach")
    result = Output(type=Structure, doc="equilibrium positions, force densities and rest lengths")
    force_densities = Output(type=dict, doc="N/m per member class")
    forces = Output(doc="member forces, N")
    lengths = Output(doc="member lengths, m")
    iterations = Output(type=int)
    residual = Output(type=float, doc="force imbalance / largest member force")

    def compute(self, structure: Structure, prestress: float) -> dict[str, Any]:
        p = self.params
        r = adaptive_force_density(structure, class_force_densities=p["initial"], start=p["start"],
                                   prestress=prestress, tol=p["tolerance"])
        return {"result": r.structure, "force_densities": r.class_force_densities, "forces": r.forces,
                "lengths": r.lengths, "iterations": r.iterations, "residual": r.residual}


class StabilityNode(Node):
    """Super-stability, self-stress states and mechanisms of a form-found structure."""

    type_name = "formfinding.stability"
    structure = Input(type=Structure, doc="a structure with force densities")
    free_standing = Param(True, type=bool, doc="ignore fixed nodes (tensegrity self-equilibrium)")
    report = Output(type=StabilityReport, doc="readable report (print it)")
    super_stable = Output(type=bool)
    self_stress_states = Output(type=int)
    mechanisms = Output(type=int)

    def compute(self, structure: Structure) -> dict[str, Any]:
        if self.params["free_standing"] and structure.fixed.any():
            structure = structure.replace(fixed=np.zeros(structure.node_count, bool))
        rep = stability(structure)
        return {"report": rep, "super_stable": rep.super_stable, "self_stress_states": rep.self_stress_states,
                "mechanisms": rep.mechanisms}
