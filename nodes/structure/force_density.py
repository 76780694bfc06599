"""The force density method (Schek 1974): equilibrium positions for given force densities.

Design: one function, :func:`solve_force_density`, with two cases.

* **Fixed nodes** (supports): the free nodes' equilibrium is the linear system
  E_ff X_f = P_f - E_fx X_x, one sparse LU solve.  Its matrix E_ff must be
  well conditioned for the answer to mean anything, and for a self-stressed
  tensegrity it often is not: the height (and scale) of a tensegrity whose
  fixed nodes lie in one plane is free, so E_ff is singular in exact
  arithmetic, and rounding decides whether the LU notices (for a twisted
  prism it did at n = 3, 5, 6 and silently returned a flat prism at n = 4).
  The conditioning is therefore measured, never inferred from the LU: the
  smallest and largest eigenvalue magnitudes of E_ff (exact dense eigenvalues
  up to ``DENSE_CHECK_LIMIT`` free nodes; above, shift-invert Lanczos on the
  solve's own LU and the largest eigenvalue), and a reciprocal condition number below
  ``RCOND_MIN`` is an error that says which nodes can move and why.
* **Free-standing**: the geometry is E's null space (affinely closest to the
  current positions), which exists only for a rank deficiency of at least 4
  (the three coordinates and the all-ones vector); otherwise, or when the
  null space is flat, a clear error, never a collapsed shape.
"""
from __future__ import annotations

import warnings

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .matrices import FormFindingError, affine_fit, connectivity, force_density_matrix, smallest_eigen
from .model import Structure

__all__ = ["solve_force_density", "RCOND_MIN"]

#: the smallest reciprocal condition number (|eigenvalue| min / max) of the free nodes' force density
#: matrix that is solved: below it more than 10 of the 16 digits of the positions are lost to rounding,
#: and a change in the last digit of a force density moves the nodes visibly
RCOND_MIN = 1e-10
#: free-node count up to which the condition number comes from every eigenvalue (dense, exact); above,
#: from the largest and the four smallest in magnitude (Lanczos, shift-invert on the solve's own LU)
DENSE_CHECK_LIMIT = 300


def solve_force_density(structure: Structure, q: np.ndarray, *, fixed: np.ndarray | None = None,
                        loads: np.ndarray | None = None, rcond_min: float = RCOND_MIN) -> np.ndarray:
    """Equilibrium positions for given force densities (Schek's force density method).

    Parameters
    ----------
    structure : Structure
        Topology, and the positions of the fixed nodes (free-standing: the
        positions the null space is fitted to).
    q : array (B,)
        Force densities, N/m, tension positive.
    fixed : array (N,) of bool, optional
        Nodes held in place (default: the structure's).  None fixed: the
        free-standing null space.
    loads : array (N, 3) or (3,), optional
        Nodal loads, N (needs fixed nodes).
    rcond_min : float
        The smallest reciprocal condition number of the free nodes' matrix
        that is solved (default ``RCOND_MIN``).

    Returns
    -------
    array (N, 3)
        Equilibrium positions; fixed nodes where they were.

    Raises
    ------
    FormFindingError
        Bad force densities; with fixed nodes, a singular or ill-conditioned
        free part (no unique equilibrium); free-standing, a rank deficiency
        below 4 or a flat null space.

    Examples
    --------
    A node hung between two supports by equal cables, loaded down by 1 N:

    >>> from flowgraph_nodes.structure.model import Structure
    >>> s = Structure(positions=[(0, 0, 0), (2, 0, 0), (1, 0, 0)], members=[(0, 2), (1, 2)],
    ...               fixed=[True, True, False])
    >>> solve_force_density(s, np.array([1.0, 1.0]), loads=[0, 0, -1.0])[2].tolist()
    [1.0, 0.0, -0.5]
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
        return _with_supports(structure, E, fixed, P, rcond_min)
    if loads is not None and np.any(P):
        raise FormFindingError("a free-standing structure cannot carry loads: fix some nodes")
    return _free_standing(structure, E)


def _with_supports(structure: Structure, E: sp.csr_matrix, fixed: np.ndarray, P: np.ndarray,
                   rcond_min: float) -> np.ndarray:
    """Solve E_ff X_f = P_f - E_fx X_x after checking that E_ff is well conditioned."""
    X0 = structure.positions
    free = ~fixed
    if not free.any():
        return X0.copy()
    Eff = E[free][:, free].tocsc()
    rhs = P[free] - E[free][:, fixed] @ X0[fixed]
    names = [nm for nm, f in zip(structure.names, free) if f]
    lu = None
    with warnings.catch_warnings():
        warnings.simplefilter("error", spla.MatrixRankWarning)
        try:
            lu = spla.splu(Eff)
        except (RuntimeError, spla.MatrixRankWarning):
            pass      # exactly singular: the conditioning check below says how
    _check_conditioning(Eff, lu, names, rcond_min)
    assert lu is not None                     # (the check raises when the factorisation failed)
    Xf = lu.solve(np.ascontiguousarray(rhs))
    if not np.all(np.isfinite(Xf)):
        raise FormFindingError("the equilibrium solve produced non-finite positions (singular system)")
    X = X0.copy()
    X[free] = Xf
    return X


def _conditioning(Eff: sp.csc_matrix, lu: object | None, rcond_min: float) -> tuple[float, int, np.ndarray]:
    """(reciprocal condition number, numerical rank deficiency, the most singular direction) of symmetric E_ff.

    The reciprocal condition number is |eigenvalue| smallest / largest (the
    2-norm one, exact for a symmetric matrix); the rank deficiency counts the
    eigenvalues below ``rcond_min`` of the largest (among the few computed,
    for a large matrix).
    """
    n = Eff.shape[0]
    if n <= DENSE_CHECK_LIMIT:
        w, V = sla.eigh(Eff.toarray())
        mag = np.abs(w)
        top = float(mag.max())
        low = int(np.argmin(mag))
        return (float(mag[low] / top) if top > 0 else 0.0), int(np.sum(mag <= rcond_min * top)), V[:, low]
    v0 = np.linspace(1.0, 2.0, n)          # a fixed start: the same answer on every run
    top = float(abs(spla.eigsh(Eff, k=1, which="LM", return_eigenvectors=False, v0=v0)[0]))
    if lu is not None:    # the eigenvalues nearest zero, by shift-invert on the LU already made
        inverse = spla.LinearOperator((n, n), matvec=lu.solve, dtype=float)   # type: ignore[attr-defined]
        w, V = spla.eigsh(Eff, k=4, sigma=0.0, which="LM", OPinv=inverse, v0=v0)
    else:                 # exactly singular: shift-invert just off zero
        w, V = spla.eigsh(Eff, k=4, sigma=-1e-9 * top, which="LM", v0=v0)
    mag = np.abs(w)
    low = int(np.argmin(mag))
    return float(mag[low] / top), int(np.sum(mag <= rcond_min * top)), V[:, low]


def _check_conditioning(Eff: sp.csc_matrix, lu: object | None, names: list[str], rcond_min: float) -> None:
    rcond, deficiency, direction = _conditioning(Eff, lu, rcond_min)
    if lu is not None and rcond >= rcond_min:     # (an LU that failed: singular whatever the estimate)
        return
    moving = np.argsort(-np.abs(direction))
    moving = [names[i] for i in moving if abs(direction[i]) > 0.1 * np.abs(direction).max()]
    shown = ", ".join(moving[:6]) + (", ..." if len(moving) > 6 else "")
    what = (f"rank deficiency {deficiency}" if deficiency else "ill-conditioned") + f", reciprocal condition number " \
        f"{rcond:.1e} < {rcond_min:.0e}"
    raise FormFindingError(
        f"the free nodes' force density matrix ({len(names)} free nodes) is singular ({what}): these force "
        f"densities and fixed nodes have no unique equilibrium: the free nodes {shown} can move without any "
        "change of force. Causes: a node or part held by nothing, or tension and compression cancelling, as "
        "in a self-stressed tensegrity whose fixed nodes lie in one plane (its height is then free); fix "
        "nodes off that plane, or form-find it free-standing (use_fixed: false)")


def _free_standing(structure: Structure, E: sp.csr_matrix) -> np.ndarray:
    """The geometry from E's null space (rank deficiency >= 4), affinely closest to the current positions."""
    X0 = structure.positions
    w, V = smallest_eigen(E, min(8, structure.node_count))
    scale = max(np.abs(w).max(), abs(E).sum(axis=1).max())
    zero = np.abs(w) < 1e-9 * scale
    deficiency = int(zero.sum())
    if deficiency < 4:
        raise FormFindingError(
            f"these force densities have no 3D equilibrium: the force density matrix has rank deficiency "
            f"{deficiency}, a 3D structure needs 4 (its smallest eigenvalues: "
            + ", ".join(f"{v:.3g}" for v in w[:5]) + ")")
    X = affine_fit(V[:, zero], X0)
    if np.linalg.matrix_rank(X - X.mean(0), tol=1e-9 * np.abs(X).max()) < 3:
        raise FormFindingError("the force densities' null space gives a flat or collapsed geometry, not a 3D one")
    return X
