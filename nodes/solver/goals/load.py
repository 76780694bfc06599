"""Loads: a force in newtons on particles (Kangaroo's and K2Engineering's Load).

Move ``F`` with weight 1; energy ``-F . x`` (a conservative, position-independent force), so
``weight * move = F = -dE/dx`` and the Hessian is zero.  Everything a load adds is constant:
Kangaroo's loop sums it once.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from flowgraph.node import Input, node

from .. import ports
from ..goal import VARYING, Goal, GoalMoves, Kernel, freeze, index_array, vectors

__all__ = ["Load"]


def _kernel(x, I, P, mode, f, w, fabs, rows):  # noqa: ANN001 - numba kernel, see goal.KERNEL_SIGNATURE
    want_abs = fabs.shape[0] > 0
    energy = 0.0
    eabs = 0.0
    if mode == VARYING:
        return energy, eabs              # nothing of a load depends on the positions
    for a in range(I.shape[0]):
        p = I[a, 0]
        w[p] += 1.0
        for d in range(3):
            f[p, d] += P[a, d]
            en = P[a, d] * x[p, d]
            energy -= en
            eabs += abs(en)
            if want_abs:
                fabs[p, d] += abs(P[a, d])
    return energy, eabs


class Load(Goal):
    """A force in newtons on particles (Kangaroo's Load): move = F, weight 1, energy -F . x."""

    kernel = Kernel(_kernel)
    hessian = None                        # a constant force has no stiffness
    arity, width = 1, 3
    kind = "load"

    def __init__(self, indices: Any, force: Any):
        self.indices = index_array(indices, "indices")
        self.force = vectors(force, "force", len(self.indices))
        freeze(self.indices, self.force)

    def __len__(self) -> int:
        return len(self.indices)

    def particles(self) -> np.ndarray:
        return self.indices

    def _key(self) -> tuple:
        return (self.indices, self.force)

    def packed_rows(self) -> tuple[np.ndarray, np.ndarray]:
        return self.indices.reshape(-1, 1), self.force

    def moves(self, x: np.ndarray) -> GoalMoves:
        return GoalMoves(self.indices, self.force.copy(), np.ones(len(self.indices)))


@node("goals.load", outputs={"goal": ports.GOAL_OUTPUT})
def load(indices: Any = Input([], access="list", doc="particles the force acts on"),
         force: Any = Input([0.0, 0.0, -1.0], access="list", unit="N", doc="force vector, or one per particle (k x 3)")) -> Goal:
    """A force in newtons on each particle (Kangaroo's Load; e.g. gravity m * g)."""
    return Load(ports.indices(indices, "indices"), force)
