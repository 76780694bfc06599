"""The relaxation behind ``solver.relax``: particles under goals, by Kangaroo 2's iteration or Newton's method.

Design
------
A :class:`Relaxation` holds the state of one solve: the particles (and Kangaroo's velocities),
the goals packed into a :class:`~flowgraph_nodes.solver.system.System` (one pack per goal family),
and, for Newton, the Hessian's pattern and the linear solver's kept factor.  It runs either
algorithm in budgets (iterations, seconds) and continues where it stopped, so a live graph can
animate a solve the way Kangaroo's bouncy solver does.  The two algorithms are modules of their
own: :mod:`~flowgraph_nodes.solver.kangaroo` (the momentum step) and
:mod:`~flowgraph_nodes.solver.newton` (the static solve).

Neither knows any goal family: every family, in its own file of ``solver/goals/``, declares its
energy, forces, Hessian blocks and result rows through the interface of
:mod:`~flowgraph_nodes.solver.goal`, written so that ``weight * move = -dE/dx``.  So the weighted
average that Kangaroo applies and the energy that Newton minimises have the same stationary
points: ``sum(weight * move) = 0`` at each free particle is force balance, and the two modes
reach the same equilibrium.  Exact supports (infinite anchors) are *pinned* coordinates:
Kangaroo keeps them on target, Newton eliminates them.

Small dense and banded solves run with one BLAS thread (:func:`single_threaded_blas`, scoped to
each run): on matrices of a few hundred rows a thread per core costs more than the arithmetic.

Divergence (non-finite values, particles running away) raises :class:`DivergenceError` naming
what diverged and at which iteration.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .blas import single_threaded_blas
from .errors import DivergenceError
from .goal import NO_FABS, Goal, flatten_goals
from .goals.anchor import Anchor  # noqa: F401  (the docstring example)
from .goals.load import Load  # noqa: F401
from .goals.members import Members  # noqa: F401
from .linalg import ShiftedSolver
from .pattern import Pattern, full_matrix, pattern
from .system import System, pack

__all__ = ["Relaxation", "RelaxResult", "relax", "DivergenceError", "pack"]

MODES = ("kangaroo", "static")


@dataclass
class RelaxResult:
    """Positions and member results of a relaxation (SI units: m, N, Pa)."""

    points: np.ndarray
    lengths: np.ndarray
    forces: np.ndarray
    strains: np.ndarray
    stresses: np.ndarray
    reactions: np.ndarray
    energy: float
    iterations: int
    converged: bool
    residual: float
    step: float
    mode: str
    packed: System = field(repr=False)

    @property
    def labels(self) -> list[str]:
        """A name per entry of lengths/forces/strains (goal labels, or 'kind i-j')."""
        return self.packed.labels

    @property
    def kinds(self) -> list[str]:
        return self.packed.kinds


class Relaxation:
    """A stateful relaxation: particles, velocities and packed goals; runs either solver in budgets.

    >>> goals = [Anchor([0]), Members.spring([[0, 1]], rest=1.0, stiffness=100.0), Load([1], [0, 0, -10.0])]
    >>> r = Relaxation(np.array([[0., 0, 0], [0, 0, -1]]), goals, mode="static")
    >>> res = r.run()
    >>> res.converged, round(float(res.points[1, 2]), 8), round(float(res.forces[0]), 6)
    (True, -1.1, 10.0)
    """

    def __init__(self, points: Any, goals: Any, *, mode: str = "kangaroo", threshold: float = 1e-15,
                 damping: float = 0.9, momentum: bool = True, rtol: float = 1e-9, xtol: float = 1e-10):
        if mode not in MODES:
            raise ValueError(f"mode must be 'kangaroo' or 'static', got {mode!r}")
        if not 0.0 <= damping <= 1.0:
            raise ValueError(f"damping must be within [0, 1], got {damping}")
        if threshold < 0 or rtol <= 0 or xtol <= 0:
            raise ValueError("threshold must be >= 0, rtol and xtol > 0")
        self.mode = mode
        self.threshold = float(threshold)
        self.damping = float(damping)
        self.momentum = bool(momentum)
        self.rtol = float(rtol)
        self.xtol = float(xtol)
        self.linear = ShiftedSolver()
        self._goals: list[Goal] = []
        self._goal_ids: tuple[int, ...] | None = None
        self._pattern: Pattern | None = None
        self._pattern_key: tuple | None = None
        self.reset(points)
        self.set_goals(goals)

    # -- state ---------------------------------------------------------------------------
    def reset(self, points: Any) -> None:
        """Start again from these positions (velocities zero, counters cleared)."""
        x = np.array(points, dtype=float)
        if x.ndim != 2 or x.shape[1] != 3:
            raise ValueError(f"input 'points': expected an N x 3 array, got shape {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError("input 'points': positions contain NaN or infinite values")
        self.x0 = x.copy()
        self.x = np.ascontiguousarray(x)
        self.v = np.zeros_like(self.x)
        self.iterations = 0
        self.converged = False
        self.residual = math.nan
        self.step_size = math.nan
        self.linear.forget()
        size = float(np.linalg.norm(x.max(0) - x.min(0))) if len(x) else 0.0
        self.length_scale = max(size, 1e-9)
        if self._goal_ids is not None:      # same goals, new particles: anchors re-resolve their targets
            goals, self._goal_ids = self._goals, None
            self.set_goals(goals)

    @property
    def n(self) -> int:
        return len(self.x)

    @property
    def packed(self) -> System:
        """The packed goals (kept under this name for callers of earlier versions)."""
        return self.system

    def warm_start(self, points: Any) -> None:
        """Start the next run from these positions (N x 3, same particles); goals and settings kept."""
        x = np.asarray(points, dtype=float)
        if x.shape != self.x.shape:
            raise ValueError(f"warm start: expected {self.x.shape} positions, got shape {x.shape}")
        self.x[...] = x
        s = self.system
        self.x[s.pinned] = s.pin_target[s.pinned]
        self.v[...] = 0.0
        self.converged = False

    def set_goals(self, goals: Any) -> None:
        """Use these goals from now on (positions kept); repacks only if the goal objects changed."""
        goals = flatten_goals(goals)
        ids = tuple(id(g) for g in goals)
        if ids == self._goal_ids:
            return
        self.system = pack(goals, self.n, self.x0)
        self._goals, self._goal_ids = goals, ids
        self.length_scale = max(self.length_scale, self.system.length_scale)
        self.converged = False
        self.linear.forget()
        s = self.system                      # pinned coordinates take their targets at once
        self.x[s.pinned] = s.pin_target[s.pinned]
        self.v[s.pinned] = 0.0
        self.f = np.zeros((self.n, 3))
        self.w = np.zeros(self.n)

    @property
    def bound(self) -> float:
        """Distance from the start beyond which a particle counts as running away."""
        return 1e6 * self.length_scale

    # -- evaluation ----------------------------------------------------------------------
    def _evaluate(self, x: np.ndarray, want_abs: bool = False) -> tuple[float, float, np.ndarray, np.ndarray, np.ndarray]:
        """(energy, sum of |energies|, forces, Kangaroo weights, absolute force sums) at x."""
        f = np.empty((self.n, 3))
        w = np.empty(self.n)
        fabs = np.zeros((self.n, 3)) if want_abs else NO_FABS
        E, Eabs = self.system.evaluate(x, f, w, fabs)
        return E, Eabs, f, w, fabs

    def _check(self, where: str, it: int) -> None:
        bad = ~np.isfinite(self.x).all(1)
        if bad.any():
            p = int(np.flatnonzero(bad)[0])
            raise DivergenceError(f"{where}: particle {p} has a non-finite position at iteration {it}")
        far = np.linalg.norm(self.x - self.x0, axis=1)
        if np.any(far > self.bound):
            p = int(np.argmax(far))
            raise DivergenceError(f"{where}: particle {p} ran away ({far[p]:.3g} m from its start) at iteration {it}: "
                                  "the energy decreases without bound (an unrestrained load?)")

    def pattern(self) -> Pattern:
        """The Hessian's pattern, found once per connectivity."""
        key = self.system.connectivity_key()
        if self._pattern is None or key != self._pattern_key:
            self._pattern = pattern(self.system)
            self._pattern_key = key
            self.linear.forget()
        return self._pattern

    def _hessian_blocks(self, x: np.ndarray, pat: Pattern) -> np.ndarray:
        B = pat.blocks()
        for p, slots in zip(self.system.packs, pat.slots):
            if len(p) or p.family.kernel is None:
                p.family.add_hessian(p, x, slots, B)
        return B

    # -- public --------------------------------------------------------------------------
    def stiffness(self, x: np.ndarray | None = None) -> tuple[Any, np.ndarray]:
        """The tangent stiffness (the energy's Hessian, material + geometric) at x, over free coordinates.

        Returns a scipy CSR matrix (F x F) and the flat indices (into x.ravel()) of the F free
        coordinates.  At a stable equilibrium it is symmetric positive definite; its inverse is
        the compliance.
        """
        x = self.x if x is None else np.ascontiguousarray(x, dtype=float)
        pat = self.pattern()
        H = full_matrix(pat, self._hessian_blocks(x, pat), self.n)
        return H[pat.free][:, pat.free], pat.free

    def run(self, max_iterations: int | None = None, time_budget: float | None = None) -> RelaxResult:
        """Continue relaxing for at most ``max_iterations`` or ``time_budget`` seconds; return the state."""
        from .kangaroo import kangaroo
        from .newton import newton

        deadline = None if not time_budget else time.perf_counter() + time_budget
        with single_threaded_blas():
            if self.mode == "kangaroo":
                kangaroo(self, 100_000 if max_iterations is None else max_iterations, deadline)
            else:
                newton(self, 200 if max_iterations is None else max_iterations, deadline)
        return self.result()

    def result(self) -> RelaxResult:
        """Member lengths, forces, strains and stresses in goal order, reactions, energy, residual."""
        s = self.system
        x = self.x
        E, _, f, _, _ = self._evaluate(x)
        free = ~s.pinned
        residual = float(np.abs(f[free]).max()) if free.any() else 0.0
        if self.mode == "kangaroo":
            self.residual = residual
            self.step_size = float(np.abs(self.v).max()) if self.n else 0.0   # the last iteration's move
        L, F, S, P = s.member_rows(x)
        return RelaxResult(points=x.copy(), lengths=L, forces=F, strains=S, stresses=P,
                           reactions=s.support_forces(x, f), energy=float(E), iterations=self.iterations,
                           converged=self.converged, residual=residual, step=self.step_size, mode=self.mode,
                           packed=s)


def relax(points: Any, goals: Any, *, mode: str = "static", max_iterations: int | None = None,
          time_budget: float | None = None, **options: Any) -> RelaxResult:
    """Relax ``points`` under ``goals`` from scratch and return the result (a one-shot :class:`Relaxation`)."""
    return Relaxation(points, goals, mode=mode, **options).run(max_iterations, time_budget)
