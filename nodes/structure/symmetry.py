"""Gauss-Newton on one node per symmetry orbit, corrected locally first (stage 2 for symmetric designs).

Design.  A structure that declares an n-fold rotational symmetry about the z
axis (``meta["cyclic_symmetry"]``: its order and the node map of one turn, as
the tensegrity generators write it) and has one force density per member
class (classes are the symmetry orbits of members) has a force density
matrix that commutes with the rotation: the equilibrium equations at one
node per orbit imply all the others.  :class:`CyclicReduction` holds that
reduction: the unknowns are the representatives' coordinates Y, with
X_v = R^s(v) Y_rep(v), n times fewer, and the result is exactly symmetric.

:func:`gauss_newton_reduced` then moves only the unknowns near the
out-of-balance nodes at first: an *active set* of nodes within a number of
rings (graph distance) of them, doubled after each round that does not
converge, until it is everything.  A design already in equilibrium except
locally (a balanced spine's two ends) is corrected there, in a few
iterations whatever its length, instead of by a correction spread over the
whole structure.

Termination: the rounds share one budget of ``max_iterations`` Gauss-Newton
steps; a round that cannot grow the set (an empty start, when every node is
already balanced to within the activity threshold but the whole is not
within the tolerance; or a part not connected to the rest) goes straight to
everything, so the loop ends after at most log2(diameter) + 2 rounds.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import scipy.sparse as sp

from .gauss_newton import levenberg_marquardt, reference_class
from .matrices import residual as relative_residual
from .model import Structure

__all__ = ["CyclicReduction", "cyclic_reduction", "gauss_newton_reduced", "ACTIVE_THRESHOLD", "LOCAL_BUDGET"]

#: a node starts the active set when its force imbalance exceeds this fraction of the force scale
ACTIVE_THRESHOLD = 1e-9
#: Gauss-Newton steps a local round may take before its set is grown
LOCAL_BUDGET = 12


class CyclicReduction:
    """Orbit representatives of a structure with n-fold rotational symmetry about the z axis.

    With one force density per class (classes are the symmetry orbits of
    members), E commutes with the rotation, so the equilibrium equations at
    one node per orbit imply all the others: the unknowns are the
    representatives' coordinates Y (X_v = R^s(v) Y_rep(v)), n times fewer.
    """

    def __init__(self, structure: Structure, order: int, node_map: Sequence[int], centre: np.ndarray) -> None:
        sigma = np.asarray(node_map, dtype=np.int64)
        n_nodes = structure.node_count
        if sigma.shape != (n_nodes,) or sorted(sigma.tolist()) != list(range(n_nodes)):
            raise ValueError("cyclic_symmetry.node_map must be a permutation of the nodes")
        self.order, self.centre = order, centre
        self._orbits(sigma)
        ang = 2 * np.pi * np.arange(order) / order
        c, s = np.cos(ang), np.sin(ang)
        R = np.zeros((order, 3, 3))
        R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
        self.R = R
        self._incidences(structure)

    def _orbits(self, sigma: np.ndarray) -> None:
        """rep[v] (orbit index), shift[v] (turns from its representative) and the representatives."""
        n_nodes = len(sigma)
        rep = np.full(n_nodes, -1)
        shift = np.zeros(n_nodes, dtype=np.int64)
        reps: list[int] = []
        for v in range(n_nodes):
            if rep[v] >= 0:
                continue
            u, s_ = v, 0
            while rep[u] < 0:         # at most n_nodes steps: sigma is a permutation
                rep[u], shift[u] = len(reps), s_
                u, s_ = sigma[u], s_ + 1
            reps.append(v)
        self.rep, self.shift, self.reps = rep, shift % self.order, np.array(reps)
        self.size = len(reps)

    def _incidences(self, structure: Structure) -> None:
        """Members at representative nodes: (row rep index, other node's orbit and turn, member)."""
        a, b = structure.members[:, 0], structure.members[:, 1]
        is_rep = np.zeros(structure.node_count, bool)
        is_rep[self.reps] = True
        rows, others, mems = [], [], []
        for end, other in ((a, b), (b, a)):
            sel = is_rep[end]
            rows.append(self.rep[end[sel]])
            others.append(other[sel])
            mems.append(np.flatnonzero(sel))
        self.rows = np.concatenate(rows)
        self.other_rep = self.rep[np.concatenate(others)]
        self.other_rot = self.R[self.shift[np.concatenate(others)]]          # (k, 3, 3)
        self.members = np.concatenate(mems)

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

    def adjacency(self) -> sp.csr_matrix:
        """Which representatives share a member (or are the same), as a 0/1 matrix."""
        adj = sp.csr_matrix((np.ones(len(self.rows)), (self.rows, self.other_rep)), shape=(self.size, self.size))
        return ((adj + adj.T + sp.identity(self.size)) > 0).astype(float).tocsr()


def cyclic_reduction(structure: Structure, X: np.ndarray) -> CyclicReduction | None:
    """The structure's declared reduction, if it has one and X has that symmetry."""
    sym = structure.meta.get("cyclic_symmetry")
    if not sym:
        return None
    try:
        red = CyclicReduction(structure, int(sym["order"]), sym["node_map"], np.zeros(3))
    except (KeyError, TypeError, ValueError):
        return None
    return red if red.symmetric(X) else None


def _pinned(Y: np.ndarray) -> np.ndarray:
    """The gauge (3R,): the lowest representative's position and the height of the next one up."""
    by_height = np.argsort(Y[:, 2], kind="stable")
    low = int(by_height[0])
    high = int(next((k for k in by_height[1:] if Y[k, 2] > Y[low, 2] + 1e-9 * np.abs(Y).max()), by_height[-1]))
    pinned = np.zeros(3 * len(Y), bool)
    pinned[3 * low:3 * low + 3] = True
    pinned[3 * high + 2] = True
    return pinned


def _solve_on(red: CyclicReduction, G: sp.csr_matrix, C: sp.csr_matrix, Y: np.ndarray, t: np.ndarray,
              free: np.ndarray, classes: np.ndarray, tol: float,
              budget: int) -> tuple[np.ndarray, np.ndarray, int, bool]:
    """One round: Levenberg-Marquardt in the free coordinates and classes, the rest held."""
    Gc = G.tocsc()
    nfree = int(free.sum())
    base_y, base_t = Y.ravel().copy(), t.copy()

    def unpack(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        y = base_y.copy()
        y[free] = z[:nfree]
        tt = base_t.copy()
        tt[classes] = z[nfree:]
        return y.reshape(-1, 3), tt

    def residual(z: np.ndarray) -> np.ndarray:
        Y, t = unpack(z)
        return red.matrix(G @ t) @ Y.ravel()

    def jacobian(z: np.ndarray) -> sp.spmatrix:
        Y, t = unpack(z)
        return sp.hstack([red.matrix(G @ t)[:, free], red.class_jacobian(Y, Gc)[:, classes]])

    def converged(z: np.ndarray) -> bool:
        Y, t = unpack(z)
        return relative_residual(C, G @ t, red.expand(Y)) < tol

    z, its, ok = levenberg_marquardt(np.concatenate([base_y[free], base_t[classes]]), residual, jacobian,
                                     converged, budget)
    Y, t = unpack(z)
    return Y, t, its, ok


def gauss_newton_reduced(red: CyclicReduction, G: sp.csr_matrix, X: np.ndarray, t: np.ndarray, tol: float,
                         max_iterations: int, C: sp.csr_matrix) -> tuple[np.ndarray, np.ndarray, int, float]:
    """Stage 2 on the orbit representatives, active set first; returns (X, t, iterations, relative residual).

    At most ``max_iterations`` Gauss-Newton steps in all (see the module docstring).
    """
    Y = X[red.reps].copy()
    ref = reference_class(t)
    pinned = _pinned(Y)
    member_class = np.asarray(G.argmax(axis=1)).ravel()
    adjacency = red.adjacency()
    node_force = np.linalg.norm((red.matrix(G @ t) @ Y.ravel()).reshape(-1, 3), axis=1)
    seed = node_force > ACTIVE_THRESHOLD * float(np.abs(G @ t).max() * np.abs(Y).max())
    rings, total, previous = 2, 0, np.zeros(red.size, bool)
    while True:
        grown = seed.astype(float)
        for _ in range(rings):
            grown = adjacency @ grown
        nodes = grown > 0
        # everything: reached, or the set cannot grow (nothing out of balance by the threshold, or a part
        # not connected to it), or the budget left is no more than a local round's
        everything = bool(nodes.all() or not nodes.any() or np.array_equal(nodes, previous)
                          or max_iterations - total <= LOCAL_BUDGET)
        if everything:
            nodes = np.ones(red.size, bool)
        classes = np.zeros(len(t), bool)
        classes[member_class[red.members[nodes[red.rows]]]] = True
        classes[ref] = False
        budget = max_iterations - total if everything else LOCAL_BUDGET
        Y, t, its, ok = _solve_on(red, G, C, Y, t, np.repeat(nodes, 3) & ~pinned, classes, tol, budget)
        total += its
        if ok or everything:
            X = red.expand(Y)
            return X, t, total, relative_residual(C, G @ t, X)
        previous, rings = nodes, rings * 2
