"""Gauss-Newton on the joint equilibrium equations E(G t) X = 0 (stage 2 of the adaptive method).

Design: one damped least-squares loop (:func:`levenberg_marquardt`) that
knows nothing of structures, and the problem it is given, built here for all
nodes (:func:`gauss_newton`) or in :mod:`.symmetry` for one node per orbit.
The unknowns are the coordinates and the class force densities together.

Gauge: E X = 0 is homogeneous in X (a shrinking geometry "reduces" the
residual) and in t, so the three lowest nodes and the height of the next one
up are held, and so is the largest class force density (a normalisation row
t0 . t = 1 would couple every class and make the normal matrix dense).

Budget: every loop here stops after ``max_iterations`` Gauss-Newton steps,
and the damping of one step is raised at most from 1e-15 to 1e12 (28 tries),
so a call always returns, converged or not; the caller turns "not converged"
into a clear error.
"""
from __future__ import annotations

from typing import Callable

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .matrices import equilibrium_matrix, force_density_matrix, residual as relative_residual

__all__ = ["levenberg_marquardt", "gauss_newton", "reference_class", "MU_MAX"]

#: the damping at which a step that still does not reduce the residual gives up
MU_MAX = 1e12


def reference_class(t: np.ndarray) -> int:
    """The class whose force density is held: the first of the largest in magnitude.

    "Largest" to 1e-9: classes that a symmetry of the design makes equal (the
    spine's two ends) tie, and rounding must not pick between them, or two
    mirror-image designs would be solved in different gauges and land on
    different equilibria.

    >>> reference_class(np.array([0.5, -2.0, 2.0 + 1e-15]))
    1
    """
    mag = np.abs(t)
    return int(np.flatnonzero(mag >= mag.max() * (1 - 1e-9))[0])


def levenberg_marquardt(x: np.ndarray, residual: Callable[[np.ndarray], np.ndarray],
                        jacobian: Callable[[np.ndarray], sp.spmatrix], converged: Callable[[np.ndarray], bool],
                        max_iterations: int) -> tuple[np.ndarray, int, bool]:
    """Minimise |residual(x)|^2 from x: sparse Levenberg-Marquardt with identity damping.

    Identity damping (not Marquardt's diagonal) makes each step the smallest
    move that reduces the residual, so on an underdetermined system (a
    tensegrity has many equilibria) the iteration ends near where it started.
    Returns (x, iterations, converged), after at most ``max_iterations`` steps.

    >>> import scipy.sparse as sp
    >>> x, its, ok = levenberg_marquardt(np.array([3.0]), lambda x: x ** 2 - 2.0,
    ...                                  lambda x: sp.csr_matrix([[2 * x[0]]]),
    ...                                  lambda x: abs(x[0] ** 2 - 2) < 1e-12, 50)
    >>> ok, round(float(x[0]), 12)
    (True, 1.414213562373)
    """
    if x.size == 0:                       # nothing to move: the answer is the start
        return x, 0, converged(x)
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
            if mu > MU_MAX:
                return x, it + 1, False
    return x, max_iterations, converged(x)


def gauss_newton(C: sp.csr_matrix, G: sp.csr_matrix, X: np.ndarray, t: np.ndarray, tol: float,
                 max_iterations: int) -> tuple[np.ndarray, np.ndarray, int, float]:
    """Minimise |E(Gt) X|^2 over X and t on every node; returns (X, t, iterations, relative residual)."""
    n = X.shape[0]
    keep = np.arange(len(t)) != reference_class(t)
    Gk = G[:, keep].tocsc()
    free = _free_coordinates(X)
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
        return sp.hstack([sp.block_diag([E, E, E], format="csc")[:, free], equilibrium_matrix(C, X) @ Gk])

    def converged(z: np.ndarray) -> bool:
        X, t = unpack(z)
        return relative_residual(C, G @ t, X) < tol

    z0 = np.concatenate([base_x[free], base_t[keep]])
    z, its, _ = levenberg_marquardt(z0, residual, jacobian, converged, max_iterations)
    X, t = unpack(z)
    return X, t, its, relative_residual(C, G @ t, X)


def _free_coordinates(X: np.ndarray) -> np.ndarray:
    """Coordinate-major mask (3N,) of the coordinates that move: all but the gauge (see the module docstring)."""
    n = X.shape[0]
    order = np.argsort(X[:, 2], kind="stable")
    above = next((k for k in order[3:] if X[k, 2] > X[order[2], 2] + 1e-9 * np.abs(X).max()), order[-1])
    free = np.ones((3, n), bool)   # coordinate-major, like the residual
    free[:, order[:3]] = False
    free[2, above] = False
    return free.ravel()
