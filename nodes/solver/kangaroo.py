"""Kangaroo 2's solver: the momentum step over every goal, faithfully.

Per iteration (as verified against Kangaroo to machine precision by T. Oberbichler's
reimplementation): advance every particle by its velocity, evaluate all goals, move each
particle by ``MoveSum / WeightSum``, add that move to the velocity and multiply the velocity by
``damping`` (0.9) when the move opposes it; a particle with zero total move stops.  Converged
when the mean squared velocity, tested at every 10th iteration, is below ``threshold``
(Kangaroo's 1e-15).  That is a kinetic-energy test: on a slow oscillating mode it can stop near
a turning point before the forces balance, exactly as Kangaroo does; the ``residual`` says how
far from balance the result is, and the static mode is the exact answer.  Without momentum it
is Kangaroo's plain projection step.

The loop runs compiled over the compiled families (a driver generated for them,
:mod:`~flowgraph_nodes.solver.drivers`),
in chunks sized from the measured time per iteration when there is a time budget.  With a
family evaluated in Python (colliders), the same step runs one iteration at a time.
"""
from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

import numpy as np

from .errors import DivergenceError
from .goal import NO_ROWS

if TYPE_CHECKING:
    from .relax import Relaxation

__all__ = ["kangaroo"]


def kangaroo(r: "Relaxation", max_iterations: int, deadline: float | None) -> int:
    """Run Kangaroo iterations on r for at most max_iterations or until the deadline; the iterations done."""
    if r.system.python or r.system.driver is None:
        return _stepwise(r, max_iterations, deadline)
    return _compiled(r, max_iterations, deadline)


def _stepwise(r: "Relaxation", max_iterations: int, deadline: float | None) -> int:
    """One iteration at a time: goals that need Python per evaluation."""
    from .kernels import kangaroo_advance, kangaroo_apply

    s = r.system
    done = 0
    while done < max_iterations:
        if r.momentum:
            kangaroo_advance(r.x, r.v)
        _, _, f, w, _ = r._evaluate(r.x)
        vsum = kangaroo_apply(r.x, r.v, f, w, s.pinned, s.pin_target, r.damping, r.momentum)
        done += 1
        if not math.isfinite(vsum):
            r._check("kangaroo", r.iterations + done)
            raise DivergenceError(f"kangaroo: velocities are not finite at iteration {r.iterations + done}")
        if (r.iterations + done) % 10 == 0 and vsum / max(r.n, 1) < r.threshold:
            r.converged = True        # tested at every 10th iteration, as Kangaroo does
            break
        if deadline is not None and done % 8 == 0 and time.perf_counter() > deadline:
            break
    r.iterations += done
    r._check("kangaroo", r.iterations)
    return done


def _compiled(r: "Relaxation", max_iterations: int, deadline: float | None) -> int:
    """The compiled loop; with a time budget, in chunks sized from the measured time per iteration."""
    from .kernels import CONVERGED, NOT_FINITE, RUNAWAY

    s = r.system
    module, arrays = s.driver
    done = 0
    chunk = max_iterations if deadline is None else min(max_iterations, 8)
    while done < max_iterations:
        n_it = min(chunk, max_iterations - done)
        t_chunk = time.perf_counter()
        it, status, _, bad, _, _ = module.kangaroo_run(r.x, r.v, s.pinned, s.pin_target, *arrays, r.f, r.w, _NO_ABS,
                                                       NO_ROWS, n_it, r.threshold, r.damping, r.momentum, r.x0,
                                                       r.bound, r.iterations + done)
        done += it
        if status == NOT_FINITE:
            raise DivergenceError(f"kangaroo: particle {bad} has a non-finite position or velocity at iteration "
                                  f"{r.iterations + done}")
        if status == RUNAWAY:
            dist = float(np.linalg.norm(r.x[bad] - r.x0[bad]))
            raise DivergenceError(f"kangaroo: particle {bad} ran away ({dist:.3g} m from its start) at iteration "
                                  f"{r.iterations + done}: the energy decreases without bound (an unrestrained load?)")
        if status == CONVERGED:
            r.converged = True
            break
        if deadline is not None:
            now = time.perf_counter()
            if now > deadline:
                break
            per = (now - t_chunk) / max(it, 1)
            chunk = int(max(1, min(4 * chunk, 0.9 * (deadline - now) / max(per, 1e-9))))
    r.iterations += done
    return done


_NO_ABS = np.zeros((0, 3))
