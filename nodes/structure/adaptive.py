"""The adaptive force density method: self-equilibrium with one force density per member class.

Design.  Force densities shared by each member class (``Structure.classes``:
members related by symmetry) are sought such that E has rank deficiency 4
and is positive semi-definite, and the geometry is taken from E's null space.
:func:`adaptive_force_density` runs named steps:

1. *normalise*: centre the design (on the symmetry axis, if it declares one)
   and scale it to unit size, so tolerances are relative;
2. *start*: the class force densities to begin from: a generator's hint
   (``meta["force_density_hint"]``, completed at the out-of-balance nodes),
   the least-squares best at the design, or (``start: force_density``) Zhang
   and Ohsaki's iteration in force-density space (2006): eigen-decompose E,
   set its four smallest eigenvalues to zero, fit the class force densities
   to that matrix, until the rank deficiency is reached; the geometry is
   then E's null space fitted affinely to the design;
3. *solve*: Gauss-Newton (Levenberg-Marquardt damped, sparse) on the joint
   equilibrium equations E(q) X = 0 in both the class force densities and
   the coordinates (:mod:`.gauss_newton`; on one node per orbit when the
   design declares a rotational symmetry, :mod:`.symmetry`), which converges
   quadratically to the self-equilibrium nearest the design;
4. *check*: converged, cables in tension and struts in compression, 3D;
   otherwise a :class:`FormFindingError` that says which;
5. *null space*: the final geometry is E's null space fitted to the
   Gauss-Newton result (when E is positive semi-definite), so both
   definitions agree to rounding;
6. *prestress*: the force densities are scaled so that the largest cable
   force is ``prestress`` newtons, and rest lengths follow from each
   member's EA (L0 = L EA / (EA + F)).

Every loop is bounded: ``stage1_iterations`` for step 2, ``max_iterations``
Gauss-Newton steps in all for step 3.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .gauss_newton import gauss_newton, reference_class
from .matrices import (DENSE_LIMIT, FormFindingError, affine_fit, class_matrix, connectivity, equilibrium_matrix,
                       force_density_matrix, residual, smallest_eigen)
from .model import Structure
from .symmetry import cyclic_reduction, gauss_newton_reduced

__all__ = ["AdaptiveResult", "adaptive_force_density", "zhang_ohsaki"]

STARTS = ("geometry", "force_density")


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


def adaptive_force_density(structure: Structure, *, class_force_densities: Mapping[str, float] | None = None,
                           start: str = "geometry", prestress: float = 1.0, tol: float = 1e-12,
                           max_iterations: int = 100, stage1_iterations: int = 2000) -> AdaptiveResult:
    """Self-equilibrium of a tensegrity with one force density per member class.

    Parameters
    ----------
    structure : Structure
        The design: topology, classes, design positions, EA.
    class_force_densities : mapping, optional
        Start force densities per class (``start: force_density``; default
        cables 1, struts -1).
    start : ``"geometry"`` or ``"force_density"``
        Gauss-Newton from the design (default), or Zhang and Ohsaki's
        iteration first.
    prestress : float
        Force in the most tensioned cable, N.
    tol : float
        Force imbalance / largest member force to reach.
    max_iterations, stage1_iterations : int
        The Gauss-Newton and Zhang-Ohsaki budgets.

    Raises
    ------
    FormFindingError
        No 3D self-equilibrium with cables in tension and struts in
        compression found within the budget.

    Examples
    --------
    >>> from flowgraph_nodes.structure.tensegrity import prism
    >>> r = adaptive_force_density(prism(3, twist=40.0))
    >>> q = r.class_force_densities
    >>> round(q["vertical:0"] / q["horizontal"], 9)      # 2 sin(pi/3) = sqrt(3)
    1.732050808
    """
    # (long only by its numpydoc docstring: the body is the six steps of the module docstring)
    if start not in STARTS:
        raise ValueError(f"start must be 'geometry' or 'force_density', got {start!r}")
    if not prestress > 0:
        raise ValueError(f"prestress must be positive (newtons of the largest cable force), got {prestress}")
    if structure.member_count == 0:
        raise FormFindingError("the structure has no members")
    C = connectivity(structure)
    labels, G = class_matrix(structure.classes)
    signs = _sign_pattern(structure, G)
    design, centre, size = _normalised(structure)
    if start == "force_density":
        X, t, stage1 = _start_from_force_densities(C, G, labels, signs, design, class_force_densities,
                                                   stage1_iterations)
    else:
        X, t, stage1 = design.copy(), _start_from_geometry(structure, C, G, labels, signs, design), 0
    red = cyclic_reduction(structure, X)
    if red is not None:
        X, t, iterations, res = gauss_newton_reduced(red, G, X, t, tol, max_iterations, C)
    else:
        X, t, iterations, res = gauss_newton(C, G, X, t, tol, max_iterations)
    _check_found(G @ t, t, X, labels, signs, res, tol, iterations)
    X, deficiency = _null_space_geometry(C, G @ t, X)
    positions = _placed(structure, X * size + centre)
    q, forces, lengths, rest, scale = _prestressed(structure, C, G @ t, positions, prestress)
    result = structure.replace(positions=positions, force_density=q, rest_lengths=rest,
                               meta={**structure.meta, "form_finding": "adaptive_force_density",
                                     "prestress": prestress})
    return AdaptiveResult(structure=result, class_force_densities={c: float(v * scale) for c, v in zip(labels, t)},
                          forces=forces, lengths=lengths, residual=residual(C, q, positions),
                          iterations=iterations + stage1, stage1_iterations=stage1, rank_deficiency=deficiency)


# ------------------------------------------------------------------ steps
def _sign_pattern(structure: Structure, G: sp.csr_matrix) -> np.ndarray:
    """+1 per cable class, -1 per strut class."""
    kind_sign = np.where(np.array(structure.kinds) == "strut", -1.0, 1.0)
    first = np.asarray(G.argmax(axis=0)).ravel()   # a member of each class
    return kind_sign[first]


def _normalised(structure: Structure) -> tuple[np.ndarray, np.ndarray, float]:
    """(design, centre, size): the positions centred (on the symmetry axis, if declared) and of unit size."""
    centre = structure.positions.mean(0)
    if structure.meta.get("cyclic_symmetry"):
        centre = np.array([0.0, 0.0, centre[2]])   # keep the symmetry axis (z) where it is
    size = float(np.abs(structure.positions - centre).max()) or 1.0
    return (structure.positions - centre) / size, centre, size


def _start_from_geometry(structure: Structure, C: sp.csr_matrix, G: sp.csr_matrix, labels: list[str],
                         signs: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Start class force densities at the design: the generator's hint, or the least-squares best."""
    hint = structure.meta.get("force_density_hint") or {}
    if hint and set(hint) <= set(labels):
        return _complete_hint(C, G, X, labels, hint, signs)
    return _initial_class_densities(C, G, X, signs)


def _start_from_force_densities(C: sp.csr_matrix, G: sp.csr_matrix, labels: list[str], signs: np.ndarray,
                                design: np.ndarray, given: Mapping[str, float] | None,
                                iterations: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Zhang and Ohsaki's iteration from the given class force densities, then E's null space fitted to the design."""
    given = dict(given or {})
    unknown = sorted(set(given) - set(labels))
    if unknown:
        raise ValueError(f"unknown member class(es) {', '.join(unknown)}; the structure's classes are "
                         + ", ".join(labels))
    t = np.array([float(given.get(c, s)) for c, s in zip(labels, signs)])
    t, used = zhang_ohsaki(C, G, t, iterations, 1e-6)
    w, V = smallest_eigen(force_density_matrix(C, G @ t), 4)
    X = affine_fit(V, design)
    if np.linalg.matrix_rank(X - X.mean(0), tol=1e-6) < 3:
        raise FormFindingError("Zhang-Ohsaki iteration reached a flat or collapsed null space; "
                               "try start: geometry")
    return X, t, used


def zhang_ohsaki(C: sp.csr_matrix, G: sp.csr_matrix, t: np.ndarray,
                 max_iterations: int, tol: float) -> tuple[np.ndarray, int]:
    """Zhang and Ohsaki's iteration in class force densities; returns (t, iterations used).

    Stops when E's four smallest eigenvalues are zero to ``tol`` (relative)
    and the fifth is not, or after ``max_iterations`` (the Gauss-Newton that
    follows judges the result).
    """
    g = G.shape[1]
    # E(t) = sum_c t_c E_c; Gram matrix <E_c, E_d> and <E_c, E_bar> need only sparse products
    Ec = [force_density_matrix(C, G[:, c].toarray().ravel()) for c in range(g)]
    gram = np.array([[Ec[a].multiply(Ec[b]).sum() for b in range(g)] for a in range(g)])
    ref = reference_class(t)
    for it in range(1, max_iterations + 1):
        E = sum((tc * e for tc, e in zip(t, Ec)), sp.csr_matrix(Ec[0].shape))
        w, V = smallest_eigen(E, 5)
        scale = abs(E).sum(axis=1).max()
        if np.all(np.abs(w[:4]) < tol * scale) and w[4] > tol * scale:
            return t, it
        # E_bar = E - sum_{i<4} w_i v_i v_i^T; <E_c, E_bar> = <E_c, E> - sum_i w_i v_i^T E_c v_i
        rhs = gram @ t - np.array([sum(w[i] * (V[:, i] @ (e @ V[:, i])) for i in range(4)) for e in Ec])
        t_new = np.linalg.lstsq(gram, rhs, rcond=None)[0]
        t = t_new * (t[ref] / t_new[ref])
    return t, max_iterations


def _initial_class_densities(C: sp.csr_matrix, G: sp.csr_matrix, X: np.ndarray, signs: np.ndarray) -> np.ndarray:
    """Class force densities closest to equilibrium at the design: min |A G t| with |t| = 1."""
    AG = (equilibrium_matrix(C, X) @ G).tocsc()
    if AG.shape[1] <= DENSE_LIMIT:
        _, V = sla.eigh((AG.T @ AG).toarray(), subset_by_index=[0, 0])
    else:
        K = (AG.T @ AG).tocsc()
        scale = abs(K).sum(axis=1).max()
        _, V = spla.eigsh(K, k=1, sigma=-1e-9 * scale, which="LM")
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
    A = equilibrium_matrix(C, X)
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


def _check_found(q: np.ndarray, t: np.ndarray, X: np.ndarray, labels: list[str], signs: np.ndarray, res: float,
                 tol: float, iterations: int) -> None:
    """Raise unless Gauss-Newton found a 3D equilibrium with the right signs."""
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


def _null_space_geometry(C: sp.csr_matrix, q: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, int]:
    """(X, rank deficiency of E): X replaced by E's null space fitted to it when E is PSD and they agree.

    E X = 0 with a 3D X: E has rank deficiency >= 4.  When E is also positive
    semi-definite its four smallest eigenvectors span that null space.
    """
    E = force_density_matrix(C, q)
    w, V = smallest_eigen(E, 5)
    top = abs(E).sum(axis=1).max()
    deficiency = int(np.sum(np.abs(w) < 1e-8 * top))
    if w[0] > -1e-8 * top and deficiency >= 4:
        Xn = affine_fit(V[:, :4], X)
        if np.abs(Xn - X).max() < 1e-6:
            X = Xn
    return X, deficiency


def _placed(structure: Structure, positions: np.ndarray) -> np.ndarray:
    """Shifted so the base (fixed nodes, or every node) keeps its design centre and height."""
    anchor = structure.fixed if structure.fixed.any() else np.ones(structure.node_count, bool)
    return positions + (structure.positions[anchor].mean(0) - positions[anchor].mean(0))


def _prestressed(structure: Structure, C: sp.csr_matrix, q: np.ndarray, positions: np.ndarray,
                 prestress: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """(q, forces, lengths, rest lengths, scale) with the largest cable force equal to the prestress."""
    lengths = np.linalg.norm(C @ positions, axis=1)
    forces = q * lengths
    cable = np.array(structure.kinds) != "strut"
    scale = prestress / np.abs(forces[cable]).max() if cable.any() else prestress / np.abs(forces).max()
    q, forces = q * scale, forces * scale
    ea = structure.EA
    rest = np.where(np.isfinite(ea), lengths * ea / (ea + forces), np.nan)
    if np.any(rest[np.isfinite(rest)] <= 0):
        bad = int(np.flatnonzero(rest <= 0)[0])
        raise FormFindingError(f"member {structure.member_names()[bad]}: prestress {forces[bad]:.3g} N exceeds "
                               f"its EA {ea[bad]:.3g} N (no positive rest length); lower the prestress")
    return q, forces, lengths, rest, scale
