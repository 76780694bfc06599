"""The family-independent pieces of Kangaroo's compiled loop (numba): the particle update, the
momentum step, and the divergence checks.  The loop itself, which calls the families' kernels,
is generated per set of families by :mod:`flowgraph_nodes.solver.drivers`.
"""
from __future__ import annotations

import math

import numba

__all__ = ["kangaroo_apply", "kangaroo_advance", "diverged", "runaway", "RUNNING", "CONVERGED", "NOT_FINITE",
           "RUNAWAY"]

# status codes returned by kangaroo_run
RUNNING, CONVERGED, NOT_FINITE, RUNAWAY = 0, 1, 2, 3


@numba.njit(cache=True, fastmath={"contract", "arcp", "nsz"})
def kangaroo_apply(x, v, f, w, pinned, pin_target, damping, momentum):
    """Kangaroo's particle update after the goals were summed; returns the sum of |v|^2.

    a = MoveSum / WeightSum; v += a; x += a; damping when the correction opposes
    the velocity (a . v < 0).  A particle with zero total move stops (v = 0).
    Pinned coordinates sit on their target with zero velocity (so that
    :func:`kangaroo_advance` needs no test).
    """
    vsum = 0.0
    for p in range(x.shape[0]):
        wp = w[p]
        ax = ay = az = 0.0
        if wp > 0.0:
            inv = 1.0 / wp
            ax, ay, az = f[p, 0] * inv, f[p, 1] * inv, f[p, 2] * inv
        if pinned[p, 0] | pinned[p, 1] | pinned[p, 2]:
            if pinned[p, 0]:
                ax = 0.0
                x[p, 0] = pin_target[p, 0]
            if pinned[p, 1]:
                ay = 0.0
                x[p, 1] = pin_target[p, 1]
            if pinned[p, 2]:
                az = 0.0
                x[p, 2] = pin_target[p, 2]
        if ax == 0.0 and ay == 0.0 and az == 0.0:
            v[p, 0] = v[p, 1] = v[p, 2] = 0.0
            continue
        x[p, 0] += ax
        x[p, 1] += ay
        x[p, 2] += az
        if momentum:
            vx, vy, vz = v[p, 0] + ax, v[p, 1] + ay, v[p, 2] + az
            if ax * vx + ay * vy + az * vz < 0.0:
                vx *= damping
                vy *= damping
                vz *= damping
        else:
            vx, vy, vz = ax, ay, az       # no momentum: the "velocity" is this step's move
        v[p, 0], v[p, 1], v[p, 2] = vx, vy, vz
        vsum += vx * vx + vy * vy + vz * vz
    return vsum


@numba.njit(cache=True)
def kangaroo_advance(x, v):
    """The momentum half of a Kangaroo step: x += v (pinned coordinates have v = 0)."""
    xf = x.reshape(-1)
    vf = v.reshape(-1)
    for q in range(xf.shape[0]):
        xf[q] += vf[q]


@numba.njit(cache=True)
def diverged(x, v, vsum, it, vmean):
    """The status of a step whose velocity sum is not finite: the first non-finite or the fastest particle."""
    n = x.shape[0]
    for p in range(n):
        if not (math.isfinite(x[p, 0]) and math.isfinite(x[p, 1]) and math.isfinite(x[p, 2])
                and math.isfinite(v[p, 0]) and math.isfinite(v[p, 1]) and math.isfinite(v[p, 2])):
            return it + 1, NOT_FINITE, vmean, p, 0.0, 0.0
    big = -1.0
    worst = -1
    for p in range(n):
        for d in range(3):
            if abs(v[p, d]) > big:
                big = abs(v[p, d])
                worst = p
    return it + 1, NOT_FINITE, vmean, worst, 0.0, 0.0


@numba.njit(cache=True)
def runaway(x, x_ref, bound):
    b2 = bound * bound
    for p in range(x.shape[0]):
        dx, dy, dz = x[p, 0] - x_ref[p, 0], x[p, 1] - x_ref[p, 1], x[p, 2] - x_ref[p, 2]
        if dx * dx + dy * dy + dz * dz > b2:
            return p
    return -1
