"""Form-finding of cable-strut structures: the public interface of the modules that do it.

Design: one idea per module, this one only gathers their public names (the
``formfinding.*`` nodes are in :mod:`.nodes`).  Imports run downward:

==================  ======================================================================
:mod:`.matrices`    C, E = C^T diag(q) C, the equilibrium matrix A, class matrix G,
                    eigenvalue helpers (smallest pairs, full spectrum), residual,
                    :class:`FormFindingError`
:mod:`.force_density`  Schek's force density method: one sparse solve with fixed nodes
                    (the free part's conditioning checked), E's null space without
:mod:`.gauss_newton`   the Levenberg-Marquardt loop and Gauss-Newton on every node
:mod:`.symmetry`    the same on one node per symmetry orbit, corrected locally first
:mod:`.adaptive`    the adaptive force density method (Zhang and Ohsaki), in named steps
:mod:`.stability`   super-stability, self-stress states, mechanisms, E's spectrum
==================  ======================================================================

Notation (Schek; Zhang and Ohsaki, *Tensegrity Structures*, 2015): C is the
B x N connectivity matrix (row k has +1 at member k's second node and -1 at
its first, so C X are the member vectors), q the force densities (force /
length, tension positive), E = C^T diag(q) C the force density matrix.  A
structure with no external load is in equilibrium exactly when E X = 0: the
three coordinate columns and the all-ones vector lie in E's null space, so a
non-degenerate 3D equilibrium needs a rank deficiency of at least d + 1 = 4.

``formfinding.force_density`` (the classical method): with fixed nodes,
E_ff X_f = P_f - E_fx X_x is one sparse linear solve, refused when E_ff is
singular or ill-conditioned (reciprocal condition number below 1e-10);
without, the geometry is E's null space, which exists only when the force
densities have rank deficiency 4 (otherwise a clear error, never a collapsed
shape).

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
``bench/formfinding.py``).  Every loop has a budget (``max_iterations``
Gauss-Newton steps in all, ``stage1_iterations`` Zhang-Ohsaki steps) and
ends with a result or a :class:`FormFindingError`.

The final geometry is the null space of E(q) fitted to the Gauss-Newton
result (when E is positive semi-definite), so both definitions agree; the
force densities are then scaled so that the largest cable force is
``prestress`` newtons, and rest lengths follow from each member's EA
(L0 = L EA / (EA + F)).

``formfinding.stability``: Zhang and Ohsaki's super-stability conditions (E
positive semi-definite, rank N - 4, the geometry matrix of member direction
products of rank 6), E's full spectrum, and from the equilibrium matrix A
(3N x B) the number of self-stress states B - rank A and of infinitesimal
mechanisms 3N - 6 - rank A (free-standing) or 3 N_free - rank A_free (with
fixed nodes).
"""
from __future__ import annotations

from .adaptive import AdaptiveResult, adaptive_force_density, zhang_ohsaki
from .force_density import RCOND_MIN, solve_force_density
from .matrices import (DENSE_LIMIT, FormFindingError, class_matrix, connectivity, equilibrium_matrix,
                       force_density_matrix, residual, spectrum, twist_angles)
from .stability import StabilityReport, stability

__all__ = ["FormFindingError", "AdaptiveResult", "StabilityReport", "connectivity", "force_density_matrix",
           "class_matrix", "equilibrium_matrix", "solve_force_density", "adaptive_force_density", "zhang_ohsaki",
           "stability", "spectrum", "residual", "twist_angles", "DENSE_LIMIT", "RCOND_MIN"]
