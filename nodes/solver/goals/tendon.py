"""Tendons: tension-only cables along polylines that slide freely through their eyelets (the actuators).

A tendon is a path of particles (its anchor, the eyelets it runs through, its end).  Its length
is the polyline's, ``L = sum |x_(s+1) - x_s|``, and it pulls with ``T = dE/dL = k (L - L0)`` when
longer than its rest length L0 (``k = EA / L0``), else nothing: energy ``1/2 k (L - L0)^2`` when
taut.  The force on particle p is ``-T dL/dp``: along the segment at the ends, the bisector pull
of a frictionless sheave at an eyelet.  A two-point tendon is exactly a cable.  Kangaroo move:
``-(L - L0) g / |g|^2`` with g = dL/dx, weight ``k |g|^2`` (= 2k for two points).  Hessian:
``k g g^T + T d2L/dx2``, where each segment adds ``(I - u u^T) / l`` (taut side at L = L0
exactly).  The kernel and the Hessian share one helper for the path's geometry.  A zero-length segment has no direction and adds nothing to the gradient.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from flowgraph.node import Input, Output, node

from ...structure.model import Structure
from .. import ports
from ..goal import CONSTANT, FULL, HESSIAN_SIGNATURE, Goal, GoalMoves, Kernel, freeze, index_array, kernel_helper, per_goal

__all__ = ["Tendon"]


@kernel_helper
def path_geometry(x, I, t, g, seg):  # noqa: ANN001
    """Tendon t's particle count m, its length L, and per point the length gradient g (m, 3).

    g_s = u_(s-1) - u_s with u_s the unit vector of segment s (none for a zero-length segment);
    ``seg`` (m - 1, 4) receives each segment's unit vector and length.
    """
    m = I.shape[1]
    while m > 0 and I[t, m - 1] < 0:
        m -= 1
    L = 0.0
    for s in range(m):
        g[s, 0] = g[s, 1] = g[s, 2] = 0.0
    for s in range(m - 1):
        p, r = I[t, s], I[t, s + 1]
        l = 0.0
        for d in range(3):
            seg[s, d] = x[r, d] - x[p, d]
            l += seg[s, d] * seg[s, d]
        l = math.sqrt(l)
        seg[s, 3] = l
        L += l
        for d in range(3):
            seg[s, d] = seg[s, d] / l if l > 0.0 else 0.0
            g[s, d] -= seg[s, d]
            g[s + 1, d] += seg[s, d]
    return m, L


def _kernel(x, I, P, mode, f, w, fabs, rows):  # noqa: ANN001 - numba kernel, see goal.KERNEL_SIGNATURE
    want_abs = fabs.shape[0] > 0
    want_rows = rows.shape[0] > 0
    energy = 0.0
    if mode == CONSTANT:
        return energy, energy             # the weights k |g|^2 depend on the positions
    g = np.empty((I.shape[1], 3))
    seg = np.empty((I.shape[1], 4))
    for t in range(I.shape[0]):
        m, L = path_geometry(x, I, t, g, seg)
        rest, k = P[t, 0], P[t, 1]
        e = L - rest
        T = k * e if e > 0.0 else 0.0
        if want_rows:
            rows[t, 0] = L
            rows[t, 1] = T
            rows[t, 2] = e / rest
            rows[t, 3] = e if e > 0.0 else 0.0
        if mode == FULL and e > 0.0:
            energy += 0.5 * k * e * e
        gg = 0.0                          # |g|^2 sets the Kangaroo weight
        for s in range(m):
            p = I[t, s]
            for d in range(3):
                gg += g[s, d] * g[s, d]
                if T != 0.0:
                    f[p, d] -= T * g[s, d]
                    if want_abs:
                        fabs[p, d] += abs(T * g[s, d])
        for s in range(m):
            w[I[t, s]] += k * gg
    return energy, energy


def _hessian(x, I, P, S, B):  # noqa: ANN001 - numba kernel, see goal.HESSIAN_SIGNATURE
    A = I.shape[1]
    g = np.empty((A, 3))
    seg = np.empty((A, 4))
    for t in range(I.shape[0]):
        m, L = path_geometry(x, I, t, g, seg)
        k = P[t, 1]
        e = L - P[t, 0]
        if e < 0.0:
            continue                      # slack; exactly at rest length the taut side counts
        T = k * e
        for ra in range(m):               # k g g^T
            for rb in range(m):
                sl = S[t, ra * A + rb]
                if sl >= 0:
                    for r in range(3):
                        for c in range(3):
                            B[sl, r, c] += k * g[ra, r] * g[rb, c]
        for s in range(m - 1):            # T d2L: (I - u u^T) / l on (s, s), (s+1, s+1), minus on (s, s+1)
            l = seg[s, 3]
            if l == 0.0:
                continue
            for ra in range(s, s + 2):
                for rb in range(s, s + 2):
                    sl = S[t, ra * A + rb]
                    if sl < 0:
                        continue
                    sign = 1.0 if ra == rb else -1.0
                    for r in range(3):
                        for c in range(3):
                            B[sl, r, c] += sign * (T / l) * ((1.0 if r == c else 0.0) - seg[s, r] * seg[s, c])


class Tendon(Goal):
    """Tension-only cables along polylines that slide freely through their eyelets (the actuators).

    Each tendon is a path of particles; it pulls with ``T = k (L - L0)`` when longer than its
    rest length L0 (``k = EA / L0``), else nothing.

    >>> t = Tendon([[0, 1, 2]], rest=[1.5], EA=10.0)
    >>> L, T = t.state(np.array([[0., 0, 0], [1, 0, 0], [1, 1, 0]]))
    >>> float(L[0]), round(float(T[0]), 6)
    (2.0, 3.333333)
    """

    kernel = Kernel(_kernel, fastmath={"contract", "arcp", "nsz"})
    hessian = Kernel(_hessian, HESSIAN_SIGNATURE)
    reports = True
    arity, width = 2, 2
    kind = "tendon"

    def __init__(self, paths: Any, rest: Any, EA: Any, *, area: Any = np.nan, labels: Sequence[str] | None = None):
        if isinstance(paths, np.ndarray) and paths.ndim == 2:
            paths = list(paths)
        if len(paths) and np.ndim(paths[0]) == 0:
            paths = [paths]                                   # one flat path
        arrs = [index_array(p, "paths") for p in paths]
        for t, p in enumerate(arrs):
            if len(p) < 2:
                raise ValueError(f"input 'paths': tendon {t} needs at least 2 particles, got {len(p)}")
            if np.any(p[1:] == p[:-1]):
                raise ValueError(f"input 'paths': tendon {t} visits particle {int(p[np.flatnonzero(p[1:] == p[:-1])[0]])} twice in a row")
        k = len(arrs)
        self.ptr = np.concatenate([[0], np.cumsum([len(p) for p in arrs])]).astype(np.int64)
        self.path = np.concatenate(arrs).astype(np.int64) if arrs else np.zeros(0, np.int64)
        self.rest = per_goal(rest, "rest_length", k, positive=True)
        self.EA = per_goal(EA, "EA", k, nonnegative=True)
        self.stiffness = self.EA / self.rest
        self.area = per_goal(area, "area", k, allow_nan=True)
        self.labels = tuple(labels) if labels is not None else None
        freeze(self.ptr, self.path, self.rest, self.EA, self.stiffness, self.area)

    def __len__(self) -> int:
        return len(self.rest)

    def paths(self) -> list[np.ndarray]:
        return [self.path[a:b] for a, b in zip(self.ptr[:-1], self.ptr[1:])]

    def particles(self) -> np.ndarray:
        return self.path

    def _key(self) -> tuple:
        return (self.ptr, self.path, self.rest, self.EA, self.area, self.labels)

    def packed_rows(self) -> tuple[np.ndarray, np.ndarray]:
        sizes = np.diff(self.ptr)
        width = int(sizes.max()) if len(sizes) else 2
        index = np.full((len(sizes), width), -1, np.int64)
        for t, p in enumerate(self.paths()):               # per tendon, once per pack: not a hot path
            index[t, :len(p)] = p
        return index, np.column_stack([self.rest, self.stiffness])

    def row_labels(self) -> list[str]:
        if self.labels is not None:
            return list(self.labels)
        return [f"tendon {int(p[0])}-{int(p[-1])}" for p in self.paths()]

    @classmethod
    def length_scale(cls, pack: Any) -> float:
        return float(pack.params[:, 0].max()) if len(pack) else 0.0

    @staticmethod
    def path_lengths(x: np.ndarray, ptr: np.ndarray, path: np.ndarray) -> np.ndarray:
        """Polyline lengths of flat paths (``path[ptr[t]:ptr[t+1]]``) at positions x."""
        seg = np.linalg.norm(x[path[1:]] - x[path[:-1]], axis=1)
        seg[ptr[1:-1] - 1] = 0.0                            # no segment between two tendons
        c = np.concatenate([[0.0], np.cumsum(seg)])
        return c[ptr[1:] - 1] - c[ptr[:-1]]

    def state(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lengths and tensions (N) at positions x (from the kernel)."""
        rows = self.report_rows(x)
        return rows[:, 0], rows[:, 1]

    def moves(self, x: np.ndarray) -> GoalMoves:
        e = self.report_rows(x)[:, 3]
        idx, mv, wt = [], [], []
        for t, p in enumerate(self.paths()):              # reference implementation: clarity over speed
            d = x[p[1:]] - x[p[:-1]]
            u = d / np.linalg.norm(d, axis=1)[:, None]
            g = np.zeros((len(p), 3))
            g[:-1] -= u
            g[1:] += u
            gg = float((g ** 2).sum())
            idx.append(p)
            mv.append(-e[t] * g / gg)
            wt.append(np.full(len(p), self.stiffness[t] * gg))
        return GoalMoves(np.concatenate(idx), np.concatenate(mv), np.concatenate(wt))


@node("goals.tendon", outputs={"goal": ports.GOAL_OUTPUT,
                               "rest_lengths": Output(type=np.ndarray, unit="m", doc="the tendons' rest lengths (after dL)"),
                               "paths": Output(type=list, doc="particle indices of each tendon")})
def tendon(structure: Structure | None = Input(None, type=Structure, doc="names and positions (optional)"),
           points: np.ndarray | None = ports.POINTS_INPUT,
           paths: Any = Input([], access="list",
                              doc="tendon paths: lists of node names or indices, start to end through the eyelets; "
                                  "default: the structure's tendon members, chained"),
           dL: Any = Input(0.0, access="list", unit="m", doc="length change of each tendon's rest length (negative: shorter)"),
           rest_length: Any = Input(math.nan, access="list", unit="m",
                                    doc="absolute rest length per tendon (instead of current length + dL)"),
           EA: float = Input(math.nan, unit="N", doc="axial stiffness; default: the structure's tendon EA"),
           prestrain: float = Input(0.0, doc="base rest length = current length / (1 + prestrain)"),
           area: float = Input(math.nan, unit="m^2", doc="section area, for stresses")) -> dict[str, Any]:
    """Actuated tendons: tension-only cables whose rest length is driven by dL, sliding through eyelets.

    A tendon runs along a path of particles (from its anchor to its end,
    through each plate's eyelet); its length is the polyline's, and it pulls
    with EA / L0 * (L - L0) when taut.  The rest length is the path's length
    in the input positions (or the sum of the structure's rest lengths along
    it) divided by 1 + prestrain, plus dL; or ``rest_length`` when given.
    """
    x = ports.positions(points, structure)
    if x is None:
        raise ValueError("inputs 'points' / 'structure': the tendons need positions to measure their lengths")
    plist, ea_s, rest_s = _tendon_paths(structure, paths, len(x))
    if prestrain <= -1:
        raise ValueError(f"input 'prestrain': must be > -1, got {prestrain}")
    ptr = np.concatenate([[0], np.cumsum([len(p) for p in plist])]).astype(np.int64)
    flat = np.concatenate(plist) if plist else np.zeros(0, np.int64)
    base = Tendon.path_lengths(x, ptr, flat) / (1.0 + prestrain)
    if rest_s is not None:
        base = np.where(np.isfinite(rest_s), rest_s, base)
    t = len(plist)
    rl = _per_tendon(rest_length, "rest_length", t)
    rest = np.where(np.isnan(rl), base + _per_tendon(dL, "dL", t), rl)
    if np.any(rest <= 0):
        bad = int(np.flatnonzero(rest <= 0)[0])
        raise ValueError(f"input 'dL': tendon {bad} would get a rest length of {rest[bad]:.4g} m (must stay > 0)")
    ea = np.full(t, EA)
    if math.isnan(EA):
        if ea_s is None or np.any(np.isnan(ea_s)):
            raise ValueError("input 'EA': give the tendons' axial stiffness (the structure has none for them)")
        ea = ea_s
    if np.any(ea < 0):
        raise ValueError("input 'EA': axial stiffness must be >= 0")
    labels = None
    if structure is not None:
        labels = [f"tendon {structure.names[int(p[0])]}-{structure.names[int(p[-1])]}" for p in plist]
    goal = Tendon(plist, rest, ea, area=area, labels=labels)
    return {"goal": goal, "rest_lengths": rest, "paths": [p.tolist() for p in plist]}


def _per_tendon(value: Any, port: str, t: int) -> np.ndarray:
    """One value for every tendon, or one each, as (t,)."""
    v = np.asarray(value, float).reshape(-1)
    if v.size == 1:
        v = np.full(t, float(v[0]))
    if v.shape != (t,):
        raise ValueError(f"input '{port}': expected one value or {t} (one per tendon), got {v.size}")
    return v


def _tendon_paths(structure: Structure | None, paths: Any,
                  n: int) -> tuple[list[np.ndarray], np.ndarray | None, np.ndarray | None]:
    """The paths given (names or indices), or the structure's tendon members chained; with the structure's EA and rest."""
    if len(paths):
        raw = list(paths)
        if raw and (isinstance(raw[0], (str, int, np.integer)) or np.ndim(raw[0]) == 0):
            raw = [raw]                                    # a single flat path
        return [ports.indices(p, "paths", structure, n) for p in raw], None, None
    if structure is None:
        raise ValueError("input 'paths': give the tendon paths, or a 'structure' with tendon members")
    plist, ea_s, rest_s = _structure_tendons(structure)
    if not plist:
        raise ValueError("input 'paths': the structure has no tendon members; give the paths")
    return plist, ea_s, rest_s


def _structure_tendons(structure: Structure) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """Chain the structure's tendon members into paths (each a simple chain), start at the fixed or lowest end."""
    mask = structure.mask(kind="tendon")
    mem = structure.members[mask]
    ea = structure.EA[mask]
    rest = structure.rest_lengths[mask]
    if not len(mem):
        return [], np.zeros(0), np.zeros(0)
    adj: dict[int, list[tuple[int, int]]] = {}
    for k, (a, b) in enumerate(mem.tolist()):
        adj.setdefault(a, []).append((b, k))
        adj.setdefault(b, []).append((a, k))
    if any(len(v) > 2 for v in adj.values()):
        node = next(structure.names[a] for a, v in adj.items() if len(v) > 2)
        raise ValueError(f"the structure's tendons branch at node {node}: give the paths explicitly")
    seen: set[int] = set()
    paths, eas, rests = [], [], []
    ends = sorted((a for a, v in adj.items() if len(v) == 1),
                  key=lambda a: (not structure.fixed[a], structure.positions[a, 2], a))
    for start in ends:
        if start in seen:
            continue
        path, used, cur, prev_k = [start], [], start, -1
        seen.add(start)
        while True:
            nxt = [(b, k) for b, k in adj[cur] if k != prev_k]
            if not nxt:
                break
            b, k = nxt[0]
            used.append(k)
            path.append(b)
            seen.add(b)
            cur, prev_k = b, k
        paths.append(np.array(path, np.int64))
        eas.append(float(np.mean(ea[used])))
        r = rest[used]
        rests.append(float(r.sum()) if np.all(np.isfinite(r)) else math.nan)
    if len(seen) < len(adj):
        raise ValueError("the structure's tendons form a closed loop: give the paths explicitly")
    order = sorted(range(len(paths)), key=lambda i: int(paths[i][0]))
    return [paths[i] for i in order], np.array([eas[i] for i in order]), np.array([rests[i] for i in order])
