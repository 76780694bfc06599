"""The static solver: Newton's method on the total energy of the goals.

Each iteration, at the current positions x with forces f = -grad E:

1. **Converged?** The force residual at the free coordinates is below ``rtol`` times the largest
   force sum at a coordinate (or round-off: a force that moves the stiffest coordinate by 1e-14
   of the structure's size) *and* the Newton step is below ``xtol`` times the structure's size.
2. **Direction**: the exact sparse Hessian (3 x 3 node blocks from each family, into the
   pattern found once per connectivity), solved shifted by a Levenberg term mu when it is not
   positive definite (slack cables, compressed struts away from equilibrium; mu grows tenfold
   until it is, and relaxes tenfold per success).  (Dropping the compressive geometric stiffness
   instead was measured slower on stiff-strut columns: 2-3x the iterations.)
3. **Step length**: a trust radius of the structure's size that doubles while steps keep hitting
   it (so an unbounded descent still runs away and is reported); particles a family limits
   (colliders: at most their radius) move no farther per iteration; then a backtracking Armijo
   line search on the energy, whose tolerance covers round-off in E near the minimum.  A failed
   search leans towards gradient steps (mu x 1000) and tries again, six times at most.

It stops at ``max_iterations`` or the deadline, raising :class:`DivergenceError` on a
non-finite energy, a direction that cannot be made to descend, a failed line search, or
particles running away.
"""
from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

import numpy as np

from .errors import DivergenceError

if TYPE_CHECKING:
    from .relax import Relaxation

__all__ = ["newton"]

_ATTEMPTS = 6          # line searches per iteration, each after a larger shift
_SHIFTS = 60           # Levenberg shifts tried for one direction
_HALVINGS = 30         # backtracking steps of one line search


class _Iterate:
    """Energy, forces and force scale at the current positions."""

    __slots__ = ("E", "Eabs", "f", "fabs")

    def __init__(self, E: float, Eabs: float, f: np.ndarray, fabs: np.ndarray) -> None:
        self.E, self.Eabs, self.f, self.fabs = E, Eabs, f, fabs


class _Newton:
    """The working state of one static solve of a :class:`~flowgraph_nodes.solver.relax.Relaxation`."""

    def __init__(self, r: "Relaxation") -> None:
        self.r = r
        self.pat = r.pattern()
        self.free = self.pat.free
        self.x = r.x.reshape(-1)                      # a view: steps write the relaxation's positions
        self.cap = self._step_cap()
        self.mu = 0.0
        self.trust = r.length_scale
        self._last_t = 1.0

    def _step_cap(self) -> tuple[np.ndarray, float] | None:
        """(positions in the free vector, largest move) of the coordinates a family limits per step."""
        limit = self.r.system.step_limit
        if limit is None:
            return None
        idx, radius = limit
        where = np.full(3 * self.r.n, -1, np.int64)
        where[self.free] = np.arange(len(self.free))
        sel = where[(3 * idx[:, None] + np.arange(3)).reshape(-1)]
        return sel[sel >= 0], radius if radius > 0 else 0.01 * self.r.length_scale

    def evaluate(self) -> _Iterate:
        E, Eabs, f, _, fabs = self.r._evaluate(self.r.x, want_abs=True)
        return _Iterate(E, Eabs, f, fabs)

    def run(self, max_iterations: int, deadline: float | None) -> int:
        r = self.r
        cur = self.evaluate()
        done = 0
        r.converged = False
        while done < max_iterations:
            if not math.isfinite(cur.E):
                raise DivergenceError(f"static: the energy is not finite at iteration {r.iterations + done}")
            nxt = self.iteration(cur, r.iterations + done)
            if nxt is None:
                break                                  # converged
            cur = nxt
            done += 1
            r._check("static", r.iterations + done)
            if deadline is not None and time.perf_counter() > deadline:
                break
        r.iterations += done
        return done

    def iteration(self, cur: _Iterate, it: int) -> _Iterate | None:
        """One Newton iteration from cur; None when converged (the relaxation's flags set)."""
        r, free = self.r, self.free
        g = cur.f.reshape(-1)[free]                    # force = -gradient
        r.residual = float(np.abs(g).max()) if len(free) else 0.0
        if not len(free):
            r.converged, r.step_size = True, 0.0
            return None
        fscale = float(cur.fabs.reshape(-1)[free].max())
        B = r._hessian_blocks(r.x, self.pat)
        diag_scale = float(np.abs(B[:, [0, 1, 2], [0, 1, 2]]).max()) or 1.0
        # inexact Newton: the linear solve (iterative path) only needs the accuracy the residual can use
        eta = min(0.05, max(math.sqrt(r.residual / max(fscale, 1e-300)), 1e-3))
        ftol = max(r.rtol * fscale, 1e-14 * diag_scale * r.length_scale)
        small = r.residual <= ftol
        for _ in range(_ATTEMPTS):
            d = self.direction(B, g, eta, diag_scale, small, it)
            if d is None:                              # at round-off level no direction descends: done
                r.converged, r.step_size = True, 0.0
                return None
            step = float(np.abs(d).max())
            r.step_size = step
            if small and step <= r.xtol * r.length_scale:
                r.converged = True
                return None
            t = self.step_length(d, step)
            nxt = self.line_search(cur, g, d, t)
            if nxt is not None:
                self.trust = 2.0 * self.trust if t < 1.0 else r.length_scale
                r.step_size = self._last_t * step
                self.mu = self.mu / 10.0 if self.mu > 1e-9 * diag_scale else 0.0
                return nxt
            self.mu = max(1e3 * self.mu, 1e-6 * diag_scale)   # a poor model: lean towards gradient steps
        raise DivergenceError(f"static: the line search failed at iteration {it} (residual {r.residual:.3g} N)")

    def direction(self, B: np.ndarray, g: np.ndarray, eta: float, diag_scale: float, small: bool,
                  it: int) -> np.ndarray | None:
        """A descent direction of the (shifted) Newton system; None at round-off level."""
        for _ in range(_SHIFTS):
            d = self.r.linear.solve(B, g, self.pat, self.mu, eta)
            if d is not None and float(g @ d) > 0.0:
                return d
            if small:
                return None
            self.mu = max(10.0 * self.mu, 1e-10 * diag_scale)   # not positive definite: Levenberg shift
        if small:
            return None
        raise DivergenceError(f"static: no descent direction at iteration {it} "
                              "(the Hessian cannot be made positive definite)")

    def step_length(self, d: np.ndarray, step: float) -> float:
        """The trust radius, and the families' per-step limit (no tunnelling through obstacles)."""
        t = min(1.0, self.trust / step)
        if self.cap is not None and len(self.cap[0]):
            dc = float(np.abs(d[self.cap[0]]).max())
            if dc * t > self.cap[1]:
                t = self.cap[1] / dc
        return t

    def line_search(self, cur: _Iterate, g: np.ndarray, d: np.ndarray, t: float) -> _Iterate | None:
        """Backtracking Armijo on the energy from step t; the accepted iterate, or None (positions restored)."""
        free, x = self.free, self.x
        slope = float(g @ d)
        noise = 64 * np.finfo(float).eps * max(cur.Eabs, abs(cur.E))
        x_old = x[free].copy()
        for _ in range(_HALVINGS):
            x[free] = x_old + t * d
            nxt = self.evaluate()
            if math.isfinite(nxt.E) and nxt.E <= cur.E - 1e-4 * t * slope + noise:
                self._last_t = t
                return nxt
            t *= 0.5
        x[free] = x_old
        return None


def newton(r: "Relaxation", max_iterations: int, deadline: float | None) -> int:
    """Run the static solve of r for at most max_iterations or until the deadline; the iterations done."""
    return _Newton(r).run(max_iterations, deadline)

