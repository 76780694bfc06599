"""Angles: the angle between segments (p0 -> p1) and (p2 -> p3) held at a rest angle (p1 may equal p2).

Energy ``E = 1/2 k (theta - rest)^2`` with k a rotational stiffness (N m / rad).  Move: the
linearised projection ``-(theta - rest) g / |g|^2`` (g = d theta / dx), weight ``k |g|^2``, so
``weight * move = -k (theta - rest) g = -dE/dx``.  (Kangaroo's Angle uses a sin-based move with
a constant weight; the equilibrium of an angle spring alone is the same, its strength scale is
not.)  theta = atan2(|a x b|, a . b) is smooth through 0 and pi: for (anti)parallel segments any
common normal gives the same one-sided derivative.  A zero-length segment has no angle: the
goal then has no energy and no force.  The Hessian is the central difference of the analytic
gradient (symmetrised).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from flowgraph.node import Input, node

from .. import ports
from ..goal import CONSTANT, FULL, HESSIAN_SIGNATURE, Goal, GoalMoves, Kernel, freeze, index_array, kernel_helper, per_goal

__all__ = ["Angle"]


@kernel_helper
def angle_geometry(ax, ay, az, bx, by, bz):
    """Angle between vectors a and b and the unit directions that increase it.

    Returns theta, (tax, tay, taz), (tbx, tby, tbz) with d theta / d a = -t_a / |a|
    and d theta / d b = -t_b / |b|: t_a is the unit component of b normal to a
    (rotating a toward b closes the angle).  For (anti)parallel vectors any
    common normal is used, with the signs that keep the formula continuous.
    """
    la = math.sqrt(ax * ax + ay * ay + az * az)
    lb = math.sqrt(bx * bx + by * by + bz * bz)
    cx = ay * bz - az * by
    cy = az * bx - ax * bz
    cz = ax * by - ay * bx
    sinl = math.sqrt(cx * cx + cy * cy + cz * cz)
    dot = ax * bx + ay * by + az * bz
    theta = math.atan2(sinl, dot)
    if sinl > 1e-12 * la * lb:
        # b - (b.a^) a^  and  a - (a.b^) b^, normalised
        pa = dot / (la * la)
        tax, tay, taz = bx - pa * ax, by - pa * ay, bz - pa * az
        n = math.sqrt(tax * tax + tay * tay + taz * taz)
        tax, tay, taz = tax / n, tay / n, taz / n
        pb = dot / (lb * lb)
        tbx, tby, tbz = ax - pb * bx, ay - pb * by, az - pb * bz
        n = math.sqrt(tbx * tbx + tby * tby + tbz * tbz)
        tbx, tby, tbz = tbx / n, tby / n, tbz / n
    else:
        # any unit normal p of a: cross with the axis a is least aligned with
        if abs(ax) <= abs(ay) and abs(ax) <= abs(az):
            px, py, pz = 0.0, -az, ay
        elif abs(ay) <= abs(az):
            px, py, pz = az, 0.0, -ax
        else:
            px, py, pz = -ay, ax, 0.0
        n = math.sqrt(px * px + py * py + pz * pz)
        px, py, pz = px / n, py / n, pz / n
        tax, tay, taz = px, py, pz
        s = -1.0 if dot > 0 else 1.0
        tbx, tby, tbz = s * px, s * py, s * pz
    return theta, la, lb, tax, tay, taz, tbx, tby, tbz


@kernel_helper
def angle_gradient(q, rest, k, out):
    """dE/dq of one angle goal, q = the four points (4, 3); writes out (4, 3); returns E, c, |g|^2."""
    ax, ay, az = q[1, 0] - q[0, 0], q[1, 1] - q[0, 1], q[1, 2] - q[0, 2]
    bx, by, bz = q[3, 0] - q[2, 0], q[3, 1] - q[2, 1], q[3, 2] - q[2, 2]
    theta, la, lb, tax, tay, taz, tbx, tby, tbz = angle_geometry(ax, ay, az, bx, by, bz)
    c = theta - rest
    # dtheta/da = -t_a / |a|: a = q1 - q0
    ga = -1.0 / la
    gb = -1.0 / lb
    kc = k * c
    out[0, 0], out[0, 1], out[0, 2] = -kc * ga * tax, -kc * ga * tay, -kc * ga * taz
    out[1, 0], out[1, 1], out[1, 2] = kc * ga * tax, kc * ga * tay, kc * ga * taz
    out[2, 0], out[2, 1], out[2, 2] = -kc * gb * tbx, -kc * gb * tby, -kc * gb * tbz
    out[3, 0], out[3, 1], out[3, 2] = kc * gb * tbx, kc * gb * tby, kc * gb * tbz
    return 0.5 * k * c * c, c, 2.0 / (la * la) + 2.0 / (lb * lb)


def _kernel(x, I, P, mode, f, w, fabs, rows):  # noqa: ANN001 - numba kernel, see goal.KERNEL_SIGNATURE
    want_abs = fabs.shape[0] > 0
    want_rows = rows.shape[0] > 0
    energy = 0.0
    if mode == CONSTANT:
        return energy, energy             # the weights k |g|^2 depend on the positions
    q = np.empty((4, 3))
    g = np.empty((4, 3))
    for a in range(I.shape[0]):
        for r in range(4):
            for d in range(3):
                q[r, d] = x[I[a, r], d]
        if (q[1, 0] == q[0, 0] and q[1, 1] == q[0, 1] and q[1, 2] == q[0, 2]) or \
           (q[3, 0] == q[2, 0] and q[3, 1] == q[2, 1] and q[3, 2] == q[2, 2]):
            if want_rows:                 # a zero-length segment has no angle: no energy, no force
                rows[a, 0] = math.nan
                rows[a, 1] = 0.0
                rows[a, 2] = math.nan
                rows[a, 3] = 0.0
            continue
        en, c, gg = angle_gradient(q, P[a, 0], P[a, 1], g)
        if want_rows:
            rows[a, 0] = c + P[a, 0]
            rows[a, 1] = P[a, 1] * c
            rows[a, 2] = math.nan
            rows[a, 3] = c
        if mode == FULL:
            energy += en
        wg = P[a, 1] * gg                 # weight k |dtheta/dx|^2: move = -c g / |g|^2
        for r in range(4):
            p = I[a, r]
            w[p] += wg
            for d in range(3):
                f[p, d] -= g[r, d]
                if want_abs:
                    fabs[p, d] += abs(g[r, d])
    return energy, energy


def _hessian(x, I, P, S, B):  # noqa: ANN001 - numba kernel, see goal.HESSIAN_SIGNATURE
    q = np.empty((4, 3))
    gp = np.empty((4, 3))
    gm = np.empty((4, 3))
    Hg = np.empty((12, 12))
    for a in range(I.shape[0]):
        for r in range(4):
            for d in range(3):
                q[r, d] = x[I[a, r], d]
        la = math.sqrt((q[1, 0] - q[0, 0]) ** 2 + (q[1, 1] - q[0, 1]) ** 2 + (q[1, 2] - q[0, 2]) ** 2)
        lb = math.sqrt((q[3, 0] - q[2, 0]) ** 2 + (q[3, 1] - q[2, 1]) ** 2 + (q[3, 2] - q[2, 2]) ** 2)
        if la == 0.0 or lb == 0.0:
            continue
        h = 1e-5 * min(la, lb)
        for col in range(12):
            r0 = col // 3
            d0 = col % 3
            keep = q[r0, d0]
            q[r0, d0] = keep + h
            angle_gradient(q, P[a, 0], P[a, 1], gp)
            q[r0, d0] = keep - h
            angle_gradient(q, P[a, 0], P[a, 1], gm)
            q[r0, d0] = keep
            for rr in range(4):
                for d in range(3):
                    Hg[rr * 3 + d, col] = (gp[rr, d] - gm[rr, d]) / (2.0 * h)
        for ra in range(4):
            for rb in range(4):
                s = S[a, ra * 4 + rb]
                if s < 0:
                    continue
                for r in range(3):
                    for c in range(3):
                        # symmetrised: the difference quotient is only symmetric to O(h^2)
                        B[s, r, c] += 0.5 * (Hg[ra * 3 + r, rb * 3 + c] + Hg[rb * 3 + c, ra * 3 + r])


class Angle(Goal):
    """The angle between segments (p0 -> p1) and (p2 -> p3) held at a rest angle (p1 may equal p2).

    Energy ``0.5 * k * (theta - rest)^2`` with k a rotational stiffness (N m / rad).  Move: the
    linearised projection ``-(theta - rest) g / |g|^2`` (g = d theta / dx), weight ``k |g|^2``.
    """

    kernel = Kernel(_kernel)
    hessian = Kernel(_hessian, HESSIAN_SIGNATURE)
    arity, width = 4, 2
    kind = "angle"

    def __init__(self, quads: Any, rest: Any, stiffness: Any):
        self.quads = index_array(quads, "segments", 4)
        k = len(self.quads)
        self.rest = per_goal(rest, "rest_angle", k)
        if np.any((self.rest < 0) | (self.rest > math.pi)):
            raise ValueError("input 'rest_angle': angles must be within [0, pi] radians")
        self.stiffness = per_goal(stiffness, "strength", k, nonnegative=True)
        freeze(self.quads, self.rest, self.stiffness)

    def __len__(self) -> int:
        return len(self.quads)

    def particles(self) -> np.ndarray:
        return self.quads.reshape(-1)

    def _key(self) -> tuple:
        return (self.quads, self.rest, self.stiffness)

    def packed_rows(self) -> tuple[np.ndarray, np.ndarray]:
        return self.quads, np.column_stack([self.rest, self.stiffness])

    def angles(self, x: np.ndarray) -> np.ndarray:
        a = x[self.quads[:, 1]] - x[self.quads[:, 0]]
        b = x[self.quads[:, 3]] - x[self.quads[:, 2]]
        return np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.einsum("ij,ij->i", a, b))

    def moves(self, x: np.ndarray) -> GoalMoves:
        a = x[self.quads[:, 1]] - x[self.quads[:, 0]]
        b = x[self.quads[:, 3]] - x[self.quads[:, 2]]
        la = np.linalg.norm(a, axis=1)
        lb = np.linalg.norm(b, axis=1)
        c = self.angles(x) - self.rest
        ta = b - (np.einsum("ij,ij->i", a, b) / la ** 2)[:, None] * a
        tb = a - (np.einsum("ij,ij->i", a, b) / lb ** 2)[:, None] * b
        nta = np.linalg.norm(ta, axis=1)
        ntb = np.linalg.norm(tb, axis=1)
        if np.any(nta <= 1e-12 * la * lb):
            raise ValueError("Angle.moves: (anti)parallel segments; use the solver's kernel")
        ga = -(ta / nta[:, None]) / la[:, None]        # d theta / d a
        gb = -(tb / ntb[:, None]) / lb[:, None]
        g = np.stack([-ga, ga, -gb, gb], axis=1)        # (k, 4, 3)
        gg = 2 / la ** 2 + 2 / lb ** 2
        move = -(c / gg)[:, None, None] * g
        w = np.repeat((self.stiffness * gg)[:, None], 4, axis=1)
        return GoalMoves(self.quads.reshape(-1), move.reshape(-1, 3), w.reshape(-1))


@node("goals.angle", outputs={"goal": ports.GOAL_OUTPUT})
def angle(segments: Any = Input([], access="list",
                                doc="k x 4 [p0, p1, p2, p3]: segments p0->p1 and p2->p3; or k x 3 [p0, p1, p2] sharing p1"),
          points: np.ndarray | None = ports.POINTS_INPUT,
          rest_angle: Any = Input(math.nan, access="list", unit="rad", doc="rest angle; NaN: current angle"),
          strength: Any = Input(1.0, access="list", unit="N m/rad", doc="rotational stiffness")) -> Goal:
    """The angle between two segments held at a rest angle (Kangaroo's Angle); energy 0.5 k (theta - rest)^2."""
    seg = np.asarray(segments)
    if seg.ndim == 1 and seg.size in (3, 4):
        seg = seg.reshape(1, -1)
    if seg.size and (seg.ndim != 2 or seg.shape[1] not in (3, 4)):
        raise ValueError(f"input 'segments': expected k x 4 or k x 3 particle indices, got shape {seg.shape}")
    if seg.size and seg.shape[1] == 3:
        seg = seg[:, [0, 1, 1, 2]]
    seg = seg.reshape(-1, 4) if seg.size else np.zeros((0, 4), np.int64)
    rest = np.asarray(rest_angle, float)
    rest = np.full(len(seg), float(rest)) if rest.ndim == 0 else rest.reshape(-1)
    if np.any(np.isnan(rest)):
        x = ports.positions(points)
        if x is None:
            raise ValueError("input 'rest_angle': not given, and there are no 'points' to measure the current angles")
        ports.check_range(seg.astype(np.int64), len(x), "segments")
        current = Angle(seg, 0.0, 0.0).angles(x)
        rest = np.where(np.isnan(rest), current, rest)
    return Angle(seg, rest, strength)
