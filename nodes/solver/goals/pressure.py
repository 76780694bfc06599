"""Pressure: a gas at pressure p inside a triangulated surface pushes on its faces (balloons, cushions, pneus).

Energy ``E = -p V`` (work of the gas), with the enclosed volume by the divergence theorem as a
sum of signed tetrahedra over a reference point r:
``V = sum_t 1/6 (a - r) . ((b - r) x (c - r))`` for each triangle (a, b, c), counter-clockwise
seen from outside.  For a closed surface V does not depend on r and the force on a vertex,
``f = -dE/dx = p dV/dx``, is p times a third of the area normals of its faces: the classical
pressure load, normal to the surface and following it as it deforms.  For an open surface the
energy is that of the gas in the cone from r to the surface (r defaults to the vertices'
centroid when the solve starts), a definite, conservative choice.  Per-triangle pressures are
allowed.

Gradient: ``dV/da = 1/6 b' x c'`` (cyclic in a, b, c; primes relative to r).  Hessian of E:
``-p/6`` times ``d(b' x c')/db = -[c']_x``, i.e. blocks ``(a, b) = p/6 [c']_x``,
``(b, c) = p/6 [a']_x``, ``(c, a) = p/6 [b']_x``, their transposes for the reverse order, and zero
diagonal blocks.  Kangaroo: move = force, weight 1 per vertex (as a load that follows the
surface), so ``weight * move = -dE/dx``.

This family was added as one file (and its test) with no edit elsewhere: the proof that the
solver is open to new goals.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from flowgraph.node import Input, node

from .. import ports
from ..goal import (CONSTANT, FULL, HESSIAN_SIGNATURE, VARYING, Goal, GoalMoves, Kernel, Pack, freeze, index_array,
                    per_goal, vectors)

__all__ = ["Pressure"]


def _kernel(x, I, P, mode, f, w, fabs, rows):  # noqa: ANN001 - numba kernel, see goal.KERNEL_SIGNATURE
    want_abs = fabs.shape[0] > 0
    want_rows = rows.shape[0] > 0
    energy = 0.0
    eabs = 0.0
    for t in range(I.shape[0]):
        i, j, k = I[t, 0], I[t, 1], I[t, 2]
        if mode != VARYING:
            w[i] += 1.0                   # Kangaroo weight 1 per vertex (a load that follows the surface)
            w[j] += 1.0
            w[k] += 1.0
        if mode == CONSTANT:
            continue
        p = P[t, 0]
        ax, ay, az = x[i, 0] - P[t, 1], x[i, 1] - P[t, 2], x[i, 2] - P[t, 3]
        bx, by, bz = x[j, 0] - P[t, 1], x[j, 1] - P[t, 2], x[j, 2] - P[t, 3]
        cx, cy, cz = x[k, 0] - P[t, 1], x[k, 1] - P[t, 2], x[k, 2] - P[t, 3]
        # b' x c', c' x a', a' x b': 6 dV/da, 6 dV/db, 6 dV/dc
        ga = (by * cz - bz * cy, bz * cx - bx * cz, bx * cy - by * cx)
        gb = (cy * az - cz * ay, cz * ax - cx * az, cx * ay - cy * ax)
        gc = (ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx)
        V = (ax * ga[0] + ay * ga[1] + az * ga[2]) / 6.0
        if want_rows:
            rows[t, 0] = V
            rows[t, 1] = -p
            rows[t, 2] = math.nan
            rows[t, 3] = 0.0
        if mode == FULL:
            energy -= p * V
            eabs += abs(p * V)
        s = p / 6.0
        for d in range(3):
            f[i, d] += s * ga[d]
            f[j, d] += s * gb[d]
            f[k, d] += s * gc[d]
            if want_abs:
                fabs[i, d] += abs(s * ga[d])
                fabs[j, d] += abs(s * gb[d])
                fabs[k, d] += abs(s * gc[d])
    return energy, eabs


def _hessian(x, I, P, S, B):  # noqa: ANN001 - numba kernel, see goal.HESSIAN_SIGNATURE
    for t in range(I.shape[0]):
        s = P[t, 0] / 6.0
        for ra in range(3):
            rb = (ra + 1) % 3
            opp = (ra + 2) % 3                 # block (a, b) = p/6 [c']_x with c the third vertex
            q = I[t, opp]
            vx, vy, vz = x[q, 0] - P[t, 1], x[q, 1] - P[t, 2], x[q, 2] - P[t, 3]
            # skew [v]_x: [[0, -vz, vy], [vz, 0, -vx], [-vy, vx, 0]]
            up = S[t, ra * 3 + rb]
            if up >= 0:
                B[up, 0, 1] -= s * vz
                B[up, 0, 2] += s * vy
                B[up, 1, 0] += s * vz
                B[up, 1, 2] -= s * vx
                B[up, 2, 0] -= s * vy
                B[up, 2, 1] += s * vx
            down = S[t, rb * 3 + ra]           # block (b, a): the transpose
            if down >= 0:
                B[down, 0, 1] += s * vz
                B[down, 0, 2] -= s * vy
                B[down, 1, 0] -= s * vz
                B[down, 1, 2] += s * vx
                B[down, 2, 0] += s * vy
                B[down, 2, 1] -= s * vx


class Pressure(Goal):
    """A pressure p (Pa) on triangles (k x 3 particle indices, counter-clockwise seen from outside).

    ``reference``: the point the enclosed volume is measured from (irrelevant for a closed
    surface); NaN: the centroid of the triangles' vertices when the solve starts.

    >>> tet = [[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]]
    >>> x = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> g = Pressure(tet, pressure=6.0)
    >>> round(g.volume(x), 12), np.round(g.forces(x).sum(0), 12).tolist()
    (0.166666666667, [0.0, 0.0, 0.0])
    """

    kernel = Kernel(_kernel, fastmath={"contract", "arcp", "nsz"})
    hessian = Kernel(_hessian, HESSIAN_SIGNATURE)
    arity, width = 3, 4
    kind = "pressure"

    def __init__(self, triangles: Any, pressure: Any, reference: Any = None):
        self.triangles = index_array(triangles, "triangles", 3)
        k = len(self.triangles)
        bad = (self.triangles[:, 0] == self.triangles[:, 1]) | (self.triangles[:, 1] == self.triangles[:, 2]) | \
              (self.triangles[:, 0] == self.triangles[:, 2])
        if np.any(bad):
            raise ValueError(f"input 'triangles': triangle {int(np.flatnonzero(bad)[0])} repeats a particle")
        self.pressure = per_goal(pressure, "pressure", k)
        ref = np.full(3, np.nan) if reference is None else np.asarray(reference, float)
        self.reference = vectors(ref, "reference", 1, allow_nan=True)[0]
        if np.isnan(self.reference).any() and not np.isnan(self.reference).all():
            raise ValueError("input 'reference': give all three coordinates, or none")
        freeze(self.triangles, self.pressure, self.reference)

    def __len__(self) -> int:
        return len(self.triangles)

    def particles(self) -> np.ndarray:
        return self.triangles.reshape(-1)

    def _key(self) -> tuple:
        return (self.triangles, self.pressure, self.reference)

    def resolved_reference(self, x0: np.ndarray) -> np.ndarray:
        if not np.isnan(self.reference).any():
            return self.reference
        return x0[np.unique(self.triangles)].mean(0) if len(self.triangles) else np.zeros(3)

    def packed_rows(self, x0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        r = self.resolved_reference(x0) if x0 is not None else np.nan_to_num(self.reference)
        return self.triangles, np.column_stack([self.pressure, np.broadcast_to(r, (len(self), 3))])

    @classmethod
    def pack(cls, batches: Any, x0: np.ndarray) -> Pack:
        rows = [g.packed_rows(x0) for g in batches]
        spans, start = [], 0
        for g, (i, _) in zip(batches, rows):
            spans.append((g, start, len(i)))
            start += len(i)
        index = np.ascontiguousarray(np.concatenate([i for i, _ in rows]) if rows else np.zeros((0, 3)), np.int64)
        params = np.ascontiguousarray(np.concatenate([p for _, p in rows]) if rows else np.zeros((0, 4)), float)
        return Pack(cls, index, params, tuple(spans))

    def volume(self, x: np.ndarray) -> float:
        """The enclosed volume (m^3) at positions x, measured from the reference (from x if NaN)."""
        return float(self.report_rows(x)[:, 0].sum())

    def moves(self, x: np.ndarray) -> GoalMoves:
        """Move = the pressure force on each triangle's vertices, weight 1 (numpy reference)."""
        r = self.resolved_reference(x)
        a, b, c = (x[self.triangles[:, q]] - r for q in range(3))
        s = (self.pressure / 6.0)[:, None]
        move = np.concatenate([s * np.cross(b, c), s * np.cross(c, a), s * np.cross(a, b)])
        index = np.concatenate([self.triangles[:, 0], self.triangles[:, 1], self.triangles[:, 2]])
        return GoalMoves(index, move, np.ones(len(index)))


@node("goals.pressure", outputs={"goal": ports.GOAL_OUTPUT})
def pressure(triangles: Any = Input([], access="list", doc="k x 3 particle indices, counter-clockwise seen from outside"),
             pressure: Any = Input(0.0, access="list", unit="Pa", doc="gas pressure (one, or one per triangle)"),
             reference: Any = Input(None, access="list", unit="m",
                                    doc="point the volume is measured from (closed surfaces: any); default: the centroid")) -> Goal:
    """A gas pressure inside a triangulated surface: energy -p V, the force p times a third of the area normals."""
    tri = np.asarray(triangles)
    if tri.size and tri.ndim == 1 and tri.size == 3:
        tri = tri.reshape(1, 3)
    return Pressure(tri if tri.size else np.zeros((0, 3), np.int64), pressure,
                    None if reference is None or (isinstance(reference, (list, tuple)) and not reference) else reference)
