"""Compiled kernels of the relaxation solver (numba): goal evaluation, the Kangaroo loop, Hessian blocks.

Everything here works on *packed* goal arrays, one pair of arrays per goal
family, never on Python goal objects (see :mod:`flowgraph_nodes.solver.relax` for the packing):

==========  =====================  ===================================================
family      integer array          float parameters per goal
==========  =====================  ===================================================
members     ``mij``  (km, 2)       ``mpar`` (km, 3): lower, upper, stiffness k (N/m)
anchors     ``aidx`` (ka,)         ``apar`` (ka, 7): target xyz, axis mask xyz, weight
loads       ``lidx`` (kl,)         ``lpar`` (kl, 3): force xyz (N)
planes      ``pidx`` (kp,)         ``ppar`` (kp, 8): origin xyz, unit normal xyz,
                                   weight, one-sided flag
angles      ``gidx`` (kg, 4)       ``gpar`` (kg, 2): rest angle (rad), stiffness (N m/rad)
tendons     ``tptr`` (nt + 1,),    ``tpar`` (nt, 2): rest length, stiffness k (N/m)
            ``tidx`` (sum of path lengths,)  (a polyline through eyelets)
==========  =====================  ===================================================

One evaluation (:func:`evaluate`) gives, per particle, the sum of the goals'
forces ``f = sum(weight * move)`` (Kangaroo's MoveSum), the sum of weights
(Kangaroo's WeightSum) and the total energy.  The same numbers serve both
solvers: Kangaroo moves each particle by ``f / w``; Newton uses ``-f`` as the
gradient of the energy.  That is why every goal's move and weight are chosen
with ``weight * move = -dE/dx`` (see the goal classes in :mod:`flowgraph_nodes.solver.relax`).

Kernels are compiled on first use and cached on disk (``cache=True``), so a
process pays the compile only once per machine.
"""
from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["evaluate", "kangaroo_run", "hessian_blocks", "mesh_closest"]

# status codes returned by kangaroo_run
RUNNING, CONVERGED, NOT_FINITE, RUNAWAY = 0, 1, 2, 3


@numba.njit(cache=True)
def _angle_geometry(ax, ay, az, bx, by, bz):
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


@numba.njit(cache=True)
def _angle_gradient(q, rest, k, out):
    """dE/dq of one angle goal, q = the four points (4, 3); writes out (4, 3); returns E, c, |g|^2."""
    ax, ay, az = q[1, 0] - q[0, 0], q[1, 1] - q[0, 1], q[1, 2] - q[0, 2]
    bx, by, bz = q[3, 0] - q[2, 0], q[3, 1] - q[2, 1], q[3, 2] - q[2, 2]
    theta, la, lb, tax, tay, taz, tbx, tby, tbz = _angle_geometry(ax, ay, az, bx, by, bz)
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


@numba.njit(cache=True, fastmath={"contract", "arcp", "nsz"})
def evaluate(x, mij, mpar, aidx, apar, lidx, lpar, pidx, ppar, gidx, gpar, tptr, tidx, tpar,
             f, w, fabs, full=True):
    """Add every goal's force (weight * move) to f (N, 3) and weight to w (N,); return (energy, |energy| sum).

    ``fabs`` (N, 3) or (0, 3): if not empty, the sum of the absolute force
    contributions per coordinate is added to it (the force scale a residual is
    measured against).  ``full`` False is the Kangaroo loop's evaluation: it
    leaves out what never changes (the weights of members, anchors and loads,
    and the loads' forces; the loop adds those once) and the energies.
    """
    want_abs = fabs.shape[0] > 0
    energy = 0.0
    eabs = 0.0
    # -- members: a spring that acts outside [lower, upper]; moves each end by half the error
    for m in range(mij.shape[0]):
        i = mij[m, 0]
        j = mij[m, 1]
        k = mpar[m, 2]
        if full:
            wk = 2.0 * k                  # Kangaroo weight per end (K2Engineering: 2 EA / L0)
            w[i] += wk
            w[j] += wk
        dx = x[j, 0] - x[i, 0]
        dy = x[j, 1] - x[i, 1]
        dz = x[j, 2] - x[i, 2]
        L = math.sqrt(dx * dx + dy * dy + dz * dz)
        if L > mpar[m, 1]:
            e = L - mpar[m, 1]
        elif L < mpar[m, 0]:
            e = L - mpar[m, 0]
        else:
            continue
        if full:
            en = 0.5 * k * e * e
            energy += en
            eabs += en
        if L == 0.0:
            continue                      # no direction: a zero-length member pushes nowhere
        s = k * e / L                     # force density, tension positive
        fx, fy, fz = s * dx, s * dy, s * dz
        f[i, 0] += fx
        f[i, 1] += fy
        f[i, 2] += fz
        f[j, 0] -= fx
        f[j, 1] -= fy
        f[j, 2] -= fz
        if want_abs:
            fabs[i, 0] += abs(fx)
            fabs[i, 1] += abs(fy)
            fabs[i, 2] += abs(fz)
            fabs[j, 0] += abs(fx)
            fabs[j, 1] += abs(fy)
            fabs[j, 2] += abs(fz)
    # -- anchors (soft, per-axis mask): move = target - x on the masked axes
    for a in range(aidx.shape[0]):
        p = aidx[a]
        wa = apar[a, 6]
        if full:
            w[p] += wa
        for d in range(3):
            if apar[a, 3 + d] != 0.0:
                dd = apar[a, d] - x[p, d]
                f[p, d] += wa * dd
                en = 0.5 * wa * dd * dd
                energy += en
                eabs += en
                if want_abs:
                    fabs[p, d] += abs(wa * dd)
    # -- loads: move = F with weight 1 (Kangaroo's Load), energy -F.x
    for a in range(lidx.shape[0] if full else 0):
        p = lidx[a]
        w[p] += 1.0
        for d in range(3):
            f[p, d] += lpar[a, d]
            en = lpar[a, d] * x[p, d]
            energy -= en
            eabs += abs(en)
            if want_abs:
                fabs[p, d] += abs(lpar[a, d])
    # -- planes: project onto the plane (one-sided: only from below, weight 0 when free)
    for a in range(pidx.shape[0]):
        p = pidx[a]
        s = ((x[p, 0] - ppar[a, 0]) * ppar[a, 3] + (x[p, 1] - ppar[a, 1]) * ppar[a, 4]
             + (x[p, 2] - ppar[a, 2]) * ppar[a, 5])
        if ppar[a, 7] != 0.0 and s >= 0.0:
            continue
        wp = ppar[a, 6]
        w[p] += wp
        en = 0.5 * wp * s * s
        energy += en
        eabs += en
        for d in range(3):
            fd = -wp * s * ppar[a, 3 + d]
            f[p, d] += fd
            if want_abs:
                fabs[p, d] += abs(fd)
    # -- angles between two segments
    if gidx.shape[0]:
        q = np.empty((4, 3))
        g = np.empty((4, 3))
        for a in range(gidx.shape[0]):
            for r in range(4):
                for d in range(3):
                    q[r, d] = x[gidx[a, r], d]
            if (q[1, 0] == q[0, 0] and q[1, 1] == q[0, 1] and q[1, 2] == q[0, 2]) or \
               (q[3, 0] == q[2, 0] and q[3, 1] == q[2, 1] and q[3, 2] == q[2, 2]):
                continue                  # a zero-length segment has no angle
            en, c, gg = _angle_gradient(q, gpar[a, 0], gpar[a, 1], g)
            energy += en
            eabs += en
            wg = gpar[a, 1] * gg          # weight k |dtheta/dx|^2: move = -c g / |g|^2
            for r in range(4):
                p = gidx[a, r]
                w[p] += wg
                for d in range(3):
                    f[p, d] -= g[r, d]
                    if want_abs:
                        fabs[p, d] += abs(g[r, d])
    # -- tendons: a tension-only cable along a polyline, sliding freely through its eyelets
    for t in range(tptr.shape[0] - 1):
        s0 = tptr[t]
        s1 = tptr[t + 1]
        L = 0.0
        for s in range(s0, s1 - 1):
            p = tidx[s]
            r = tidx[s + 1]
            dx = x[r, 0] - x[p, 0]
            dy = x[r, 1] - x[p, 1]
            dz = x[r, 2] - x[p, 2]
            L += math.sqrt(dx * dx + dy * dy + dz * dz)
        k = tpar[t, 1]
        e = L - tpar[t, 0]
        # gradient of the length: g_p = u_(p-1) - u_p; |g|^2 sets the Kangaroo weight
        gg = 0.0
        T = k * e if e > 0.0 else 0.0
        if e > 0.0:
            en = 0.5 * k * e * e
            energy += en
            eabs += en
        for s in range(s0, s1):
            p = tidx[s]
            gx = gy = gz = 0.0
            if s > s0:
                o = tidx[s - 1]
                dx, dy, dz = x[p, 0] - x[o, 0], x[p, 1] - x[o, 1], x[p, 2] - x[o, 2]
                l = math.sqrt(dx * dx + dy * dy + dz * dz)
                if l > 0.0:
                    gx += dx / l
                    gy += dy / l
                    gz += dz / l
            if s < s1 - 1:
                o = tidx[s + 1]
                dx, dy, dz = x[o, 0] - x[p, 0], x[o, 1] - x[p, 1], x[o, 2] - x[p, 2]
                l = math.sqrt(dx * dx + dy * dy + dz * dz)
                if l > 0.0:
                    gx -= dx / l
                    gy -= dy / l
                    gz -= dz / l
            gg += gx * gx + gy * gy + gz * gz
            if T != 0.0:
                f[p, 0] -= T * gx
                f[p, 1] -= T * gy
                f[p, 2] -= T * gz
                if want_abs:
                    fabs[p, 0] += abs(T * gx)
                    fabs[p, 1] += abs(T * gy)
                    fabs[p, 2] += abs(T * gz)
        wt = k * gg
        for s in range(s0, s1):
            w[tidx[s]] += wt
    return energy, eabs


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


@numba.njit(cache=True, fastmath={"contract", "arcp", "nsz"})
def kangaroo_run(x, v, pinned, pin_target, mij, mpar, aidx, apar, lidx, lpar, pidx, ppar, gidx, gpar,
                 tptr, tidx, tpar, f, w, fabs, n_iter, threshold, damping, momentum, x_ref, bound, it0):
    """Up to n_iter Kangaroo iterations; returns (iterations, status, mean |v|^2, bad particle, E, |E| sum).

    Stops when the mean squared velocity is below ``threshold`` (converged),
    tested as Kangaroo does at every 10th iteration counted from the reset
    (``it0`` iterations were done before this call); when a coordinate is not
    finite; or when a particle is farther than ``bound`` from ``x_ref`` (runaway).

    ``n_iter`` 0: one evaluation of the goals at x into f, w and fabs (see
    :func:`evaluate`), returning its energies.  (One compiled entry point for
    both uses halves the compile time of a fresh machine.)
    """
    n = x.shape[0]
    vmean = 0.0
    # the weights of members, anchors and loads and the loads' forces never change: sum them once
    w0 = np.zeros(n)
    f0 = np.zeros((n, 3))
    full = n_iter == 0
    if not full:
        for m in range(mij.shape[0]):
            w0[mij[m, 0]] += 2.0 * mpar[m, 2]
            w0[mij[m, 1]] += 2.0 * mpar[m, 2]
        for a in range(aidx.shape[0]):
            w0[aidx[a]] += apar[a, 6]
        for a in range(lidx.shape[0]):
            w0[lidx[a]] += 1.0
            for d in range(3):
                f0[lidx[a], d] += lpar[a, d]
    # a single call site of evaluate: each call site would be compiled (inlined) anew
    for it in range(max(n_iter, 1)):
        if momentum and not full:
            kangaroo_advance(x, v)
        f[:] = f0
        w[:] = w0
        e, ea = evaluate(x, mij, mpar, aidx, apar, lidx, lpar, pidx, ppar, gidx, gpar, tptr, tidx, tpar, f, w,
                         fabs, full)
        if full:
            return 0, RUNNING, 0.0, -1, e, ea
        vsum = kangaroo_apply(x, v, f, w, pinned, pin_target, damping, momentum)
        vmean = vsum / n
        if not math.isfinite(vsum):
            for p in range(n):
                if not (math.isfinite(x[p, 0]) and math.isfinite(x[p, 1]) and math.isfinite(x[p, 2])
                        and math.isfinite(v[p, 0]) and math.isfinite(v[p, 1]) and math.isfinite(v[p, 2])):
                    return it + 1, NOT_FINITE, vmean, p, 0.0, 0.0
            # finite but overflowing: the fastest particle
            big = -1.0
            worst = -1
            for p in range(n):
                for d in range(3):
                    if abs(v[p, d]) > big:
                        big = abs(v[p, d])
                        worst = p
            return it + 1, NOT_FINITE, vmean, worst, 0.0, 0.0
        if (it & 15) == 15:
            b2 = bound * bound
            for p in range(n):
                dx, dy, dz = x[p, 0] - x_ref[p, 0], x[p, 1] - x_ref[p, 1], x[p, 2] - x_ref[p, 2]
                if dx * dx + dy * dy + dz * dz > b2:
                    return it + 1, RUNAWAY, vmean, p, 0.0, 0.0
        if (it0 + it) % 10 == 9 and vmean < threshold:
            return it + 1, CONVERGED, vmean, -1, 0.0, 0.0
    return n_iter, RUNNING, vmean, -1, 0.0, 0.0


# ---------------------------------------------------------------------------------------- Hessian
@numba.njit(cache=True)
def _add_block(B, slot, sign, H):
    """B[slot] += sign * H (3 x 3)."""
    for r in range(3):
        for c in range(3):
            B[slot, r, c] += sign * H[r, c]


@numba.njit(cache=True)
def hessian_blocks(x, mij, mpar, mslot, aidx, apar, aslot, pidx, ppar, pslot, gidx, gpar, gslot,
                   tptr, tidx, tpar, tsptr, tslot, B):
    """Add the energy's Hessian, as 3 x 3 node blocks, into B (nslots, 3, 3).

    Only the upper block triangle is stored: a goal's block (a, b) between
    particles P = idx[a] and Q = idx[b] goes to its slot when P < Q, to the
    diagonal slot of P when P == Q, and is skipped when P > Q (its transpose is
    the (b, a) block).  Slots were found once by :func:`flowgraph_nodes.solver.relax.symbolic`.
    Members: k u u^T + (T / L)(I - u u^T) while active; angles by central
    differences of their analytic gradient.
    """
    H = np.empty((3, 3))
    for m in range(mij.shape[0]):
        i = mij[m, 0]
        j = mij[m, 1]
        dx = x[j, 0] - x[i, 0]
        dy = x[j, 1] - x[i, 1]
        dz = x[j, 2] - x[i, 2]
        L = math.sqrt(dx * dx + dy * dy + dz * dz)
        lo = mpar[m, 0]
        hi = mpar[m, 1]
        k = mpar[m, 2]
        # at a bound itself the stiff side counts: a spring exactly at rest length is stiff
        if L >= hi:
            e = L - hi
        elif L <= lo:
            e = L - lo
        else:
            continue
        if L == 0.0:
            continue
        u = (dx / L, dy / L, dz / L)
        g = k * e / L
        for r in range(3):
            for c in range(3):
                H[r, c] = (k - g) * u[r] * u[c]
            H[r, r] += g
        _add_block(B, mslot[m, 0], 1.0, H)
        _add_block(B, mslot[m, 1], 1.0, H)
        _add_block(B, mslot[m, 2], -1.0, H)
    for a in range(aidx.shape[0]):
        s = aslot[a]
        for d in range(3):
            if apar[a, 3 + d] != 0.0:
                B[s, d, d] += apar[a, 6]
    for a in range(pidx.shape[0]):
        p = pidx[a]
        sd = ((x[p, 0] - ppar[a, 0]) * ppar[a, 3] + (x[p, 1] - ppar[a, 1]) * ppar[a, 4]
              + (x[p, 2] - ppar[a, 2]) * ppar[a, 5])
        if ppar[a, 7] != 0.0 and sd >= 0.0:
            continue
        s = pslot[a]
        for r in range(3):
            for c in range(3):
                B[s, r, c] += ppar[a, 6] * ppar[a, 3 + r] * ppar[a, 3 + c]
    if gidx.shape[0]:
        q = np.empty((4, 3))
        gp = np.empty((4, 3))
        gm = np.empty((4, 3))
        Hg = np.empty((12, 12))
        for a in range(gidx.shape[0]):
            for r in range(4):
                for d in range(3):
                    q[r, d] = x[gidx[a, r], d]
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
                _angle_gradient(q, gpar[a, 0], gpar[a, 1], gp)
                q[r0, d0] = keep - h
                _angle_gradient(q, gpar[a, 0], gpar[a, 1], gm)
                q[r0, d0] = keep
                for rr in range(4):
                    for d in range(3):
                        Hg[rr * 3 + d, col] = (gp[rr, d] - gm[rr, d]) / (2.0 * h)
            for ra in range(4):
                for rb in range(4):
                    s = gslot[a, ra * 4 + rb]
                    if s < 0:
                        continue
                    for r in range(3):
                        for c in range(3):
                            # symmetrised: the difference quotient is only symmetric to O(h^2)
                            B[s, r, c] += 0.5 * (Hg[ra * 3 + r, rb * 3 + c] + Hg[rb * 3 + c, ra * 3 + r])
    for t in range(tptr.shape[0] - 1):
        s0 = tptr[t]
        s1 = tptr[t + 1]
        m = s1 - s0
        L = 0.0
        for s in range(s0, s1 - 1):
            p = tidx[s]
            r = tidx[s + 1]
            L += math.sqrt((x[r, 0] - x[p, 0]) ** 2 + (x[r, 1] - x[p, 1]) ** 2 + (x[r, 2] - x[p, 2]) ** 2)
        k = tpar[t, 1]
        e = L - tpar[t, 0]
        if e < 0.0:
            continue                      # slack; exactly at rest length the taut side counts
        T = k * e
        g = np.zeros((m, 3))
        for s in range(m - 1):
            p = tidx[s0 + s]
            r = tidx[s0 + s + 1]
            dx, dy, dz = x[r, 0] - x[p, 0], x[r, 1] - x[p, 1], x[r, 2] - x[p, 2]
            l = math.sqrt(dx * dx + dy * dy + dz * dz)
            if l == 0.0:
                continue
            u = (dx / l, dy / l, dz / l)
            for d in range(3):
                g[s, d] -= u[d]
                g[s + 1, d] += u[d]
            # T d2L: (I - u u^T) / l on (s, s), (s+1, s+1), minus on (s, s+1)
            for r_ in range(3):
                for c in range(3):
                    H[r_, c] = -T * u[r_] * u[c] / l
                H[r_, r_] += T / l
            base = tsptr[t]
            for (ra, rb, sign) in ((s, s, 1.0), (s + 1, s + 1, 1.0), (s, s + 1, -1.0), (s + 1, s, -1.0)):
                sl = tslot[base + ra * m + rb]
                if sl >= 0:
                    _add_block(B, sl, sign, H)
        base = tsptr[t]
        for ra in range(m):
            for rb in range(m):
                sl = tslot[base + ra * m + rb]
                if sl < 0:
                    continue
                for r_ in range(3):
                    for c in range(3):
                        B[sl, r_, c] += k * g[ra, r_] * g[rb, c]


# ---------------------------------------------------------------------------------------- meshes
@numba.njit(cache=True)
def _closest_on_triangle(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Closest point of triangle abc to p (Ericson, Real-Time Collision Detection, 5.1.5)."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        t = d1 / (d1 - d3)
        return ax + t * abx, ay + t * aby, az + t * abz
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        t = d2 / (d2 - d6)
        return ax + t * acx, ay + t * acy, az + t * acz
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return bx + t * (cx - bx), by + t * (cy - by), bz + t * (cz - bz)
    den = 1.0 / (va + vb + vc)
    v_ = vb * den
    w_ = vc * den
    return ax + abx * v_ + acx * w_, ay + aby * v_ + acy * w_, az + abz * v_ + acz * w_


@numba.njit(cache=True)
def mesh_closest(points, tri, reach, closest, normal, winding):
    """Closest point on a triangle mesh, the face normal there and the winding number, per point.

    tri (T, 3, 3) holds the triangles.  Points farther than ``reach`` from the
    mesh's bounding box get winding 0 and closest = NaN (they cannot touch).
    The generalized winding number (sum of signed solid angles / 4 pi, Van
    Oosterom and Strackee's formula) is ~1 inside a closed mesh, ~0 outside.
    """
    lo = np.empty(3)
    hi = np.empty(3)
    for d in range(3):
        lo[d] = tri[:, :, d].min() - reach
        hi[d] = tri[:, :, d].max() + reach
    for q in range(points.shape[0]):
        px, py, pz = points[q, 0], points[q, 1], points[q, 2]
        winding[q] = 0.0
        if px < lo[0] or py < lo[1] or pz < lo[2] or px > hi[0] or py > hi[1] or pz > hi[2]:
            closest[q, :] = np.nan
            normal[q, :] = np.nan
            continue
        best = np.inf
        omega = 0.0
        for t in range(tri.shape[0]):
            ax, ay, az = tri[t, 0, 0], tri[t, 0, 1], tri[t, 0, 2]
            bx, by, bz = tri[t, 1, 0], tri[t, 1, 1], tri[t, 1, 2]
            cx, cy, cz = tri[t, 2, 0], tri[t, 2, 1], tri[t, 2, 2]
            qx, qy, qz = _closest_on_triangle(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz)
            d2 = (qx - px) ** 2 + (qy - py) ** 2 + (qz - pz) ** 2
            if d2 < best:
                best = d2
                closest[q, 0], closest[q, 1], closest[q, 2] = qx, qy, qz
                nx = (by - ay) * (cz - az) - (bz - az) * (cy - ay)
                ny = (bz - az) * (cx - ax) - (bx - ax) * (cz - az)
                nz = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
                nl = math.sqrt(nx * nx + ny * ny + nz * nz)
                if nl > 0.0:
                    normal[q, 0], normal[q, 1], normal[q, 2] = nx / nl, ny / nl, nz / nl
            # solid angle of the triangle seen from p
            ax, ay, az = ax - px, ay - py, az - pz
            bx, by, bz = bx - px, by - py, bz - pz
            cx, cy, cz = cx - px, cy - py, cz - pz
            la = math.sqrt(ax * ax + ay * ay + az * az)
            lb = math.sqrt(bx * bx + by * by + bz * bz)
            lc = math.sqrt(cx * cx + cy * cy + cz * cz)
            det = ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx) + az * (bx * cy - by * cx)
            den = (la * lb * lc + (ax * bx + ay * by + az * bz) * lc + (ax * cx + ay * cy + az * cz) * lb
                   + (bx * cx + by * cy + bz * cz) * la)
            omega += 2.0 * math.atan2(det, den)
        winding[q] = omega / (4.0 * math.pi)
