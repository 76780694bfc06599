"""Planes: keep particles on a plane (Kangaroo's OnPlane), or above it when one-sided (its Floor).

Move: the projection onto the plane, ``-s n`` for a signed distance s along the unit normal n,
weight ``strength``; energy ``1/2 strength s^2``; Hessian ``strength n n^T``.  A one-sided plane
does nothing (weight 0, as Kangaroo's Floor) for particles on the normal's side, so its weight
depends on the positions.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from flowgraph.node import Input, node

from .. import ports
from ..goal import CONSTANT, FULL, HESSIAN_SIGNATURE, Goal, GoalMoves, Kernel, freeze, index_array, per_goal, vectors

__all__ = ["Plane"]


def _kernel(x, I, P, mode, f, w, fabs, rows):  # noqa: ANN001 - numba kernel, see goal.KERNEL_SIGNATURE
    want_abs = fabs.shape[0] > 0
    energy = 0.0
    if mode == CONSTANT:
        return energy, energy            # the weights depend on which side a particle is
    for a in range(I.shape[0]):
        p = I[a, 0]
        s = ((x[p, 0] - P[a, 0]) * P[a, 3] + (x[p, 1] - P[a, 1]) * P[a, 4] + (x[p, 2] - P[a, 2]) * P[a, 5])
        if P[a, 7] != 0.0 and s >= 0.0:
            continue                      # one-sided, on the free side
        wp = P[a, 6]
        w[p] += wp
        if mode == FULL:
            energy += 0.5 * wp * s * s
        for d in range(3):
            fd = -wp * s * P[a, 3 + d]
            f[p, d] += fd
            if want_abs:
                fabs[p, d] += abs(fd)
    return energy, energy


def _hessian(x, I, P, S, B):  # noqa: ANN001 - numba kernel, see goal.HESSIAN_SIGNATURE
    for a in range(I.shape[0]):
        p = I[a, 0]
        sd = ((x[p, 0] - P[a, 0]) * P[a, 3] + (x[p, 1] - P[a, 1]) * P[a, 4] + (x[p, 2] - P[a, 2]) * P[a, 5])
        if P[a, 7] != 0.0 and sd >= 0.0:
            continue
        s = S[a, 0]
        for r in range(3):
            for c in range(3):
                B[s, r, c] += P[a, 6] * P[a, 3 + r] * P[a, 3 + c]


class Plane(Goal):
    """Keep particles on a plane (OnPlane), or above it when one-sided (FloorPlane).

    Move: the projection onto the plane, weight ``strength``; a one-sided plane does nothing
    (weight 0, as Kangaroo's Floor) for particles on the normal's side.  Energy
    ``0.5 * strength * distance^2`` where active.
    """

    kernel = Kernel(_kernel)
    hessian = Kernel(_hessian, HESSIAN_SIGNATURE)
    arity, width = 1, 8

    def __init__(self, indices: Any, origin: Any, normal: Any, strength: Any = 1.0, one_sided: bool = False):
        self.indices = index_array(indices, "indices")
        k = len(self.indices)
        self.origin = vectors(origin, "origin", k)
        n = vectors(normal, "normal", k)
        ln = np.linalg.norm(n, axis=1)
        if np.any(ln == 0):
            raise ValueError("input 'normal': the plane normal must not be zero")
        self.normal = np.ascontiguousarray(n / ln[:, None])
        self.strength = per_goal(strength, "strength", k, nonnegative=True)
        self.one_sided = bool(one_sided)
        self.kind = "floor" if one_sided else "on_plane"
        freeze(self.indices, self.origin, self.normal, self.strength)

    @classmethod
    def floor(cls, indices: Any, height: float = 0.0, strength: Any = 1.0) -> "Plane":
        """z >= height."""
        return cls(indices, (0.0, 0.0, float(height)), (0.0, 0.0, 1.0), strength, one_sided=True)

    def __len__(self) -> int:
        return len(self.indices)

    def particles(self) -> np.ndarray:
        return self.indices

    def _key(self) -> tuple:
        return (self.indices, self.origin, self.normal, self.strength, self.one_sided)

    def packed_rows(self) -> tuple[np.ndarray, np.ndarray]:
        k = len(self.indices)
        return self.indices.reshape(-1, 1), np.column_stack([self.origin, self.normal, self.strength,
                                                              np.full(k, float(self.one_sided))])

    def moves(self, x: np.ndarray) -> GoalMoves:
        s = np.einsum("ij,ij->i", x[self.indices] - self.origin, self.normal)
        active = ~(self.one_sided & (s >= 0))
        return GoalMoves(self.indices, -(s * active)[:, None] * self.normal, np.where(active, self.strength, 0.0))


@node("goals.floor", outputs={"goal": ports.GOAL_OUTPUT})
def floor(indices: Any = Input([], access="list", doc="particles kept above the floor"),
          height: float = Input(0.0, unit="m", doc="floor height z"),
          strength: float = Input(1.0, doc="weight")) -> Goal:
    """Keep particles above z = height (Kangaroo's Floor): no effect above, a projection below."""
    return Plane.floor(ports.indices(indices, "indices"), height, strength)


@node("goals.on_plane", outputs={"goal": ports.GOAL_OUTPUT})
def on_plane(indices: Any = Input([], access="list", doc="particles kept on the plane"),
             origin: Any = Input([0.0, 0.0, 0.0], access="list", unit="m", doc="a point of the plane"),
             normal: Any = Input([0.0, 0.0, 1.0], access="list", doc="plane normal (any length)"),
             strength: float = Input(1.0, doc="weight")) -> Goal:
    """Keep particles on a plane (Kangaroo's OnPlane)."""
    return Plane(ports.indices(indices, "indices"), np.asarray(origin, float), np.asarray(normal, float), strength)
