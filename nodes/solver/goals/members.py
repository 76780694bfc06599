"""Members: two-particle springs that act when their length leaves [lower, upper] (springs, Kangaroo's
Length and ClampLength, tension-only cables, K2Engineering's bars).

Energy ``E = 1/2 k e^2`` with the length error ``e = L - upper`` above the band, ``L - lower``
below it, else 0; the axial force ``T = dE/dL = k e`` (N, tension positive) acts along the
member, ``f_j = -T u``, ``f_i = T u`` (u from i to j).  Kangaroo's move: each end by ``e / 2``
along the member with weight ``2k`` (K2Engineering's Bar and Cable goals: weighting 2 EA / L0),
so ``weight * move`` is the member force.  Kangaroo's Length with strength s is ``k = s``, its
ClampLength ``k = s / 2`` (as Kangaroo 2's goal sources write them).

Degenerate states: a member of zero length with a non-zero error keeps its energy and its axial
force ``k e`` (the derivative along any direction it could open in) but pushes its particles
nowhere: the force vector has no direction (the minimum-norm subgradient of E there is 0).  At
a bound exactly, the error is 0 (no force) and the Hessian takes the stiff side: a spring at
its rest length is stiff.

Hessian (Crisfield's geometric stiffness): ``k u u^T + (T / L)(I - u u^T)`` on (i, i) and
(j, j), minus that on (i, j).
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from flowgraph.node import Input, node

from .. import ports
from ..goal import (CONSTANT, FULL, HESSIAN_SIGNATURE, VARYING, Goal, GoalMoves, Kernel, freeze, index_array,
                    kernel_helper, per_goal)

__all__ = ["Members"]


# ------------------------------------------------------------------------------------ physics
@kernel_helper(inline="always")   # in the hot loop: inlined at numba's level (measured 5% on Kangaroo's loop)
def member_error(L: float, lower: float, upper: float) -> float:
    """The length error the energy acts on: L - upper above the band, L - lower below, else 0."""
    if L > upper:
        return L - upper
    if L < lower:
        return L - lower
    return 0.0


@kernel_helper
def member_strain(L: float, e: float, lower: float, upper: float, rest: float) -> float:
    """(L - rest) / rest; with no rest length, the error over the violated bound (0 inside the band)."""
    if not math.isnan(rest):
        return (L - rest) / rest if rest > 0.0 else math.nan
    if L > upper:
        return e / upper if upper > 0.0 else math.nan
    if L < lower:
        return e / lower if lower > 0.0 else math.nan
    return 0.0


def _kernel(x, I, P, mode, f, w, fabs, rows):  # noqa: ANN001 - numba kernel, see goal.KERNEL_SIGNATURE
    want_abs = fabs.shape[0] > 0
    want_rows = rows.shape[0] > 0
    energy = 0.0
    for m in range(I.shape[0]):
        i = I[m, 0]
        j = I[m, 1]
        lo, hi, k = P[m, 0], P[m, 1], P[m, 2]
        if mode != VARYING:
            w[i] += 2.0 * k               # Kangaroo weight per end (K2Engineering: 2 EA / L0)
            w[j] += 2.0 * k
        if mode == CONSTANT:
            continue
        dx = x[j, 0] - x[i, 0]
        dy = x[j, 1] - x[i, 1]
        dz = x[j, 2] - x[i, 2]
        L = math.sqrt(dx * dx + dy * dy + dz * dz)
        e = member_error(L, lo, hi)
        if want_rows:
            rows[m, 0] = L
            rows[m, 1] = k * e
            rows[m, 2] = member_strain(L, e, lo, hi, P[m, 3])
            rows[m, 3] = e
        if e == 0.0:
            continue
        if mode == FULL:
            energy += 0.5 * k * e * e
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
    return energy, energy             # every term is >= 0: the sum of |E| is E


def _hessian(x, I, P, S, B):  # noqa: ANN001 - numba kernel, see goal.HESSIAN_SIGNATURE
    H = np.empty((3, 3))
    for m in range(I.shape[0]):
        i = I[m, 0]
        j = I[m, 1]
        dx = x[j, 0] - x[i, 0]
        dy = x[j, 1] - x[i, 1]
        dz = x[j, 2] - x[i, 2]
        L = math.sqrt(dx * dx + dy * dy + dz * dz)
        lo, hi, k = P[m, 0], P[m, 1], P[m, 2]
        if L >= hi:                       # at a bound itself the stiff side counts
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
        off = S[m, 1] if S[m, 1] >= 0 else S[m, 2]    # the stored one of (i, j) and (j, i)
        for r in range(3):
            for c in range(3):
                B[S[m, 0], r, c] += H[r, c]
                B[S[m, 3], r, c] += H[r, c]
                B[off, r, c] -= H[r, c]


# ------------------------------------------------------------------------------------- family
class Members(Goal):
    """Two-particle springs that act when the length L leaves [lower, upper].

    ``rest`` is the length strains are measured from (NaN: from the violated bound).  Use the
    constructors: :meth:`spring`, :meth:`length`, :meth:`clamp`, :meth:`cable`, :meth:`bar`.

    >>> m = Members.spring([[0, 1]], rest=1.0, stiffness=10.0)
    >>> mv = m.moves(np.array([[0., 0, 0], [1.5, 0, 0]]))
    >>> mv.move[0].tolist(), float(mv.weight[0]), mv.forces(2)[0].tolist()
    ([0.25, 0.0, 0.0], 20.0, [5.0, 0.0, 0.0])
    """

    kernel = Kernel(_kernel, fastmath={"contract", "arcp", "nsz"})
    hessian = Kernel(_hessian, HESSIAN_SIGNATURE)
    reports = True
    arity, width = 2, 4

    def __init__(self, pairs: Any, lower: Any, upper: Any, stiffness: Any, *, rest: Any = np.nan,
                 area: Any = np.nan, kind: str = "spring", labels: Sequence[str] | None = None,
                 kinds: Sequence[str] | None = None,
                 names: Sequence[str] = ("pairs", "lower", "upper", "stiffness")):
        pairs = index_array(pairs, names[0], 2)
        k = len(pairs)
        if k and np.any(pairs[:, 0] == pairs[:, 1]):
            g = int(np.flatnonzero(pairs[:, 0] == pairs[:, 1])[0])
            raise ValueError(f"input '{names[0]}': goal {g} joins particle {pairs[g, 0]} to itself")
        lower = per_goal(lower, names[1], k, nonnegative=True)
        upper = per_goal(upper, names[2], k, allow_inf=True)
        if np.any(upper < lower):
            g = int(np.flatnonzero(upper < lower)[0])
            raise ValueError(f"input '{names[2]}': upper bound {upper[g]} of goal {g} is below the lower bound {lower[g]}")
        self.pairs = pairs
        self.lower = lower
        self.upper = upper
        self.stiffness = per_goal(stiffness, names[3], k, nonnegative=True)
        self.rest = per_goal(rest, "rest", k, allow_nan=True, allow_inf=True)
        self.area = per_goal(area, "area", k, allow_nan=True)
        self.kind = kind
        self.labels = tuple(labels) if labels is not None else None
        if self.labels is not None and len(self.labels) != k:
            raise ValueError(f"{len(self.labels)} labels for {k} members")
        self.kinds = tuple(kinds) if kinds is not None else None
        if self.kinds is not None and len(self.kinds) != k:
            raise ValueError(f"{len(self.kinds)} kinds for {k} members")
        freeze(self.pairs, self.lower, self.upper, self.stiffness, self.rest, self.area)

    # -- constructors, one per physical meaning ---------------------------------------------
    @classmethod
    def spring(cls, pairs: Any, rest: Any, stiffness: Any, **kw: Any) -> "Members":
        """A linear spring of stiffness k (N/m) to a rest length (tension and compression)."""
        k = len(index_array(pairs, "pairs", 2))
        rest = per_goal(rest, "rest_length", k, nonnegative=True)
        return cls(pairs, rest, rest, stiffness, rest=rest, kind=kw.pop("kind", "spring"),
                   names=("pairs", "rest_length", "rest_length", "stiffness"), **kw)

    @classmethod
    def length(cls, pairs: Any, rest: Any, strength: Any, **kw: Any) -> "Members":
        """Kangaroo's Length goal: a spring of stiffness ``strength`` (N/m), weighting 2 * strength."""
        k = len(index_array(pairs, "pairs", 2))
        s = per_goal(strength, "strength", k, nonnegative=True)
        return cls.spring(pairs, rest, s, kind="length", **kw)

    @classmethod
    def clamp(cls, pairs: Any, lower: Any, upper: Any, strength: Any, **kw: Any) -> "Members":
        """Kangaroo's ClampLength: no force while lower <= L <= upper; weighting ``strength`` (stiffness / 2)."""
        k = len(index_array(pairs, "pairs", 2))
        s = per_goal(strength, "strength", k, nonnegative=True)
        return cls(pairs, lower, upper, s / 2.0, kind="clamp_length",
                   names=("pairs", "lower", "upper", "strength"), **kw)

    @classmethod
    def cable(cls, pairs: Any, rest: Any, stiffness: Any, *, area: Any = np.nan, **kw: Any) -> "Members":
        """Tension only: a spring that pulls when longer than its rest length and is slack (no force) otherwise."""
        k = len(index_array(pairs, "pairs", 2))
        rest = per_goal(rest, "rest_length", k, positive=True)
        return cls(pairs, 0.0, rest, stiffness, rest=rest, area=area, kind=kw.pop("kind", "cable"),
                   names=("pairs", "rest_length", "rest_length", "stiffness"), **kw)

    @classmethod
    def bar(cls, pairs: Any, rest: Any, EA: Any, *, area: Any = np.nan, **kw: Any) -> "Members":
        """K2Engineering's Bar: axial stiffness EA / L0 in tension and compression."""
        k = len(index_array(pairs, "pairs", 2))
        rest = per_goal(rest, "rest_length", k, positive=True)
        EA = per_goal(EA, "EA", k, nonnegative=True)
        return cls(pairs, rest, rest, EA / rest, rest=rest, area=area, kind=kw.pop("kind", "bar"),
                   names=("pairs", "rest_length", "rest_length", "EA"), **kw)

    # -- the family's interface ----------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.pairs)

    def particles(self) -> np.ndarray:
        return self.pairs.reshape(-1)

    def packed_rows(self) -> tuple[np.ndarray, np.ndarray]:
        return self.pairs, np.column_stack([self.lower, self.upper, self.stiffness, self.rest])

    def _key(self) -> tuple:
        return (self.pairs, self.lower, self.upper, self.stiffness, self.rest, self.area, self.kind, self.labels,
                self.kinds)

    def row_labels(self) -> list[str]:
        if self.labels is not None:
            return list(self.labels)
        return [f"{self.kind} {a}-{b}" for a, b in self.pairs.tolist()]

    def row_kinds(self) -> list[str]:
        return list(self.kinds) if self.kinds is not None else [self.kind] * len(self)

    @classmethod
    def length_scale(cls, pack: Any) -> float:
        rest = pack.params[:, 3]
        rest = rest[np.isfinite(rest)]
        return float(rest.max()) if len(rest) else 0.0

    def state(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Lengths L, errors e and axial forces k e at positions x (from the kernel)."""
        rows = self.report_rows(x)
        return rows[:, 0], rows[:, 3], rows[:, 1]

    def moves(self, x: np.ndarray) -> GoalMoves:
        d = x[self.pairs[:, 1]] - x[self.pairs[:, 0]]
        L, e, _ = self.state(x)
        u = d / np.where(L > 0, L, np.inf)[:, None]      # no direction at zero length: no move
        half = 0.5 * e[:, None] * u
        w = 2.0 * self.stiffness
        return GoalMoves(self.pairs.T.reshape(-1), np.concatenate([half, -half]), np.concatenate([w, w]))


# -------------------------------------------------------------------------------------- nodes
@node("goals.length", outputs={"goal": ports.GOAL_OUTPUT})
def length(pairs: Any = Input([], access="list", doc="particle index pairs (k x 2)"),
           points: np.ndarray | None = ports.POINTS_INPUT,
           rest_length: Any = Input(math.nan, access="list", unit="m", doc="rest lengths; NaN: current length"),
           strength: Any = Input(1.0, access="list", unit="N/m", doc="Kangaroo strength: the spring stiffness (weighting 2 * strength)")) -> Goal:
    """Kangaroo's Length goal: a spring to a rest length, in tension and compression."""
    pr = ports.pairs(pairs)
    return Members.length(pr, ports.rest_lengths(rest_length, pr, ports.positions(points), 0.0), strength)


@node("goals.clamp_length", outputs={"goal": ports.GOAL_OUTPUT})
def clamp_length(pairs: Any = Input([], access="list", doc="particle index pairs (k x 2)"),
                 lower: Any = Input(0.0, access="list", unit="m", doc="no force above this length"),
                 upper: Any = Input(math.inf, access="list", unit="m", doc="no force below this length"),
                 strength: Any = Input(1.0, access="list", doc="Kangaroo strength (weighting; stiffness / 2)")) -> Goal:
    """Kangaroo's ClampLength: a spring that only acts when the length leaves [lower, upper]."""
    return Members.clamp(ports.pairs(pairs), lower, upper, strength)


@node("goals.cable", outputs={"goal": ports.GOAL_OUTPUT})
def cable(pairs: Any = Input([], access="list", doc="particle index pairs (k x 2)"),
          points: np.ndarray | None = ports.POINTS_INPUT,
          EA: Any = Input(1.0, access="list", unit="N", doc="axial stiffness E * A"),
          rest_length: Any = Input(math.nan, access="list", unit="m", doc="unstressed lengths; NaN: current / (1 + prestrain)"),
          prestrain: float = Input(0.0, doc="for missing rest lengths: L0 = L / (1 + prestrain)"),
          area: Any = Input(math.nan, access="list", unit="m^2", doc="section area, for stresses")) -> Goal:
    """A tension-only cable (rubber thread, tendon): pulls with EA / L0 * (L - L0) when taut, nothing when slack."""
    pr = ports.pairs(pairs)
    rest = ports.rest_lengths(rest_length, pr, ports.positions(points), prestrain)
    EA = np.broadcast_to(np.asarray(EA, float), (len(pr),)) if np.ndim(EA) == 0 else np.asarray(EA, float)
    if np.any(np.asarray(EA) < 0):
        raise ValueError("input 'EA': axial stiffness must be >= 0")
    return Members.cable(pr, rest, np.asarray(EA, float) / rest, area=area)


@node("goals.bar", outputs={"goal": ports.GOAL_OUTPUT})
def bar(pairs: Any = Input([], access="list", doc="particle index pairs (k x 2)"),
        points: np.ndarray | None = ports.POINTS_INPUT,
        E: float = Input(math.nan, unit="Pa", doc="Young's modulus (with A); or give EA"),
        A: Any = Input(math.nan, access="list", unit="m^2", doc="section area"),
        EA: Any = Input(math.nan, access="list", unit="N", doc="axial stiffness (instead of E and A)"),
        rest_length: Any = Input(math.nan, access="list", unit="m", doc="unstressed lengths; NaN: current / (1 + prestrain)"),
        prestrain: float = Input(0.0, doc="for missing rest lengths: L0 = L / (1 + prestrain)")) -> Goal:
    """K2Engineering's Bar: axial stiffness EA / L0 in tension and compression; reports force and stress."""
    pr = ports.pairs(pairs)
    k = len(pr)
    area = np.broadcast_to(np.asarray(A, float), (k,)) if np.ndim(A) == 0 else np.asarray(A, float)
    ea = np.broadcast_to(np.asarray(EA, float), (k,)) if np.ndim(EA) == 0 else np.asarray(EA, float)
    if np.any(np.isnan(ea)):
        if math.isnan(E) or np.any(np.isnan(area)):
            raise ValueError("inputs 'E' and 'A', or 'EA': give the axial stiffness (E in Pa and A in m^2, or EA in N)")
        if E <= 0 or np.any(area <= 0):
            raise ValueError("inputs 'E' and 'A': must be > 0")
        ea = np.where(np.isnan(ea), E * area, ea)
    if np.any(ea < 0):
        raise ValueError("input 'EA': axial stiffness must be >= 0")
    return Members.bar(pr, ports.rest_lengths(rest_length, pr, ports.positions(points), prestrain), ea, area=area)
