"""Goals and the two solvers behind ``solver.relax``: Kangaroo 2's iteration and a Newton static solver.

Design
------
A **goal** is a vectorised batch of identical goals over particle indices
(Kangaroo 2's IGoal, one object for many goals).  Given the positions it
proposes, for each particle it touches, a *move* and a *weight*
(:meth:`Goal.moves`, Kangaroo's ``Calculate``).  Every goal here is written so
that ``weight * move = -dE/dx`` for a documented energy E:

* goals defined by projection (anchor, plane, floor, collide) have
  ``E = sum 0.5 * weight * |move|^2``;
* physical members (spring, cable, bar, tendon) have the elastic energy
  ``0.5 * k * (L - L0)^2`` with ``k = EA / L0``; each end moves by half the
  error with weight ``2k`` (K2Engineering's Bar and Cable goals: weighting
  ``2 EA / L0``), so ``weight * move`` is the member force in newtons;
  Kangaroo's Length goal with strength ``s`` is the same spring with
  ``k = s`` (weighting ``2 s``, as Kangaroo's Spring and LengthMultiple goal
  sources write it), its ClampLength ``k = s / 2`` (weighting ``s``);
* a load F has move F and weight 1 (Kangaroo's and K2Engineering's Load) and
  energy ``-F . x``;
* goals on a scalar measure c(x) (angle, polyline tendon) move each particle by
  the linearised projection ``-c g / |g|^2`` (g = dc/dx) with weight
  ``k |g|^2``, so ``weight * move = -k c g = -dE/dx`` for ``E = 0.5 k c^2``.

So the weighted average that Kangaroo applies and the energy that Newton
minimises have the same stationary points: ``sum(weight * move) = 0`` at each
free particle is force balance.  The two modes reach the same equilibrium.

For speed the solvers never loop over goal objects: :func:`pack` concatenates
all goals of a family (members, anchors, loads, planes, angles, tendons) into
flat arrays once, and the compiled kernels of :mod:`flowgraph_nodes.solver.kernels` run
on those.  Anchors with infinite strength become *pinned* coordinates (exact
supports): Kangaroo keeps them on target, Newton eliminates them.  Goals that
need Python per evaluation (``Collide``, which queries meshes) are evaluated
outside the kernels and added to their sums.

Solvers
-------
* ``kangaroo``: Kangaroo 2's momentum step, faithfully (as verified against
  Kangaroo to machine precision by T. Oberbichler's reimplementation): per
  iteration, advance every particle by its velocity, evaluate all goals, move
  each particle by ``MoveSum / WeightSum``, add that move to the velocity and
  multiply the velocity by ``damping`` (0.9) when the move opposes it; a
  particle with zero total move stops.  Converged when the mean squared
  velocity, tested at every 10th iteration, is below ``threshold`` (Kangaroo's
  1e-15).  That is a kinetic-energy test: on a slow oscillating mode it can
  stop near a turning point before the forces balance, exactly as Kangaroo
  does; the ``residual`` says how far from balance the result is, and the
  static mode is the exact answer.  Without momentum it is Kangaroo's plain
  projection step.
* ``static``: Newton's method on the total energy with the exact sparse Hessian
  (3 x 3 node blocks, assembled by a compiled kernel into a fixed pattern found
  once per connectivity), a backtracking Armijo line search on the energy, a
  Levenberg shift (remembered, relaxed tenfold per success) when the Hessian is
  not positive definite (slack cables, compressed struts away from
  equilibrium), and a trust radius of the structure's size that doubles while
  steps hit it (so an unbounded descent still runs away and is reported).
  Linear solves: banded Cholesky (LAPACK ``pbsv``, which also detects an
  indefinite matrix) after a reverse Cuthill-McKee ordering when the bandwidth
  is at most ``BANDED_MAX_U`` (measured crossover); else conjugate gradients
  preconditioned by a single-precision SuperLU factorisation that is kept
  across Newton iterations until it needs more than a few iterations, with an
  inexact-Newton forcing term (what makes a 10,000-particle net take one
  factorisation instead of five).  Colliding particles move at most their
  radius per iteration (no tunnelling).  Converged when the force residual at
  free coordinates is below ``rtol`` times the largest force sum at a
  coordinate (or round-off) *and* the Newton step is below ``xtol`` times the
  structure's size.

Divergence (non-finite values, particles running away) raises
:class:`DivergenceError` naming what diverged and at which iteration.
"""
from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field
from typing import Any, ClassVar, Sequence

import numpy as np

__all__ = ["Goal", "Members", "Anchor", "Load", "Plane", "Angle", "Tendon", "Collide", "GoalMoves",
           "Packed", "pack", "Relaxation", "RelaxResult", "relax", "DivergenceError", "flatten_goals"]


class DivergenceError(RuntimeError):
    """The solver produced non-finite values or particles ran away."""


# ------------------------------------------------------------------------------------ validation
def _index_array(value: Any, name: str, arity: int | None = None) -> np.ndarray:
    """Particle indices as int64, (k,) or (k, arity); the message names the input."""
    try:
        arr = np.asarray(value)
    except Exception:  # pragma: no cover - numpy accepts nearly anything
        raise ValueError(f"input '{name}': expected particle indices, got {type(value).__name__}") from None
    if arr.size == 0:
        return np.zeros((0,) if arity is None else (0, arity), np.int64)
    if arr.dtype.kind == "f":
        if not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)):
            raise ValueError(f"input '{name}': particle indices must be whole numbers")
    elif arr.dtype.kind not in "iub":
        raise ValueError(f"input '{name}': expected particle indices (integers), got {arr.dtype} values")
    arr = arr.astype(np.int64)
    if arity is None:
        arr = arr.reshape(-1)
    else:
        if arr.ndim == 1 and arr.size == arity:
            arr = arr.reshape(1, arity)
        if arr.ndim != 2 or arr.shape[1] != arity:
            raise ValueError(f"input '{name}': expected a (k, {arity}) array of particle indices, got shape {arr.shape}")
    if np.any(arr < 0):
        raise ValueError(f"input '{name}': particle indices must be >= 0 (got {int(arr.min())})")
    return np.ascontiguousarray(arr)


def _per_goal(value: Any, name: str, k: int, *, positive: bool = False, nonnegative: bool = False,
              allow_inf: bool = False, allow_nan: bool = False) -> np.ndarray:
    """A scalar or one value per goal, as a float array (k,)."""
    try:
        arr = np.array(value, dtype=float)          # a copy: goals freeze their arrays
    except (TypeError, ValueError):
        raise ValueError(f"input '{name}': expected a number or one number per goal") from None
    if arr.ndim == 0:
        arr = np.full(k, float(arr))
    arr = arr.reshape(-1)
    if arr.shape != (k,):
        raise ValueError(f"input '{name}': expected one value or {k} (one per goal), got {arr.size}")
    bad_nan = np.isnan(arr) if not allow_nan else np.zeros(k, bool)
    bad_inf = np.isinf(arr) if not allow_inf else np.zeros(k, bool)
    if np.any(bad_nan | bad_inf):
        g = int(np.flatnonzero(bad_nan | bad_inf)[0])
        raise ValueError(f"input '{name}': value of goal {g} is {arr[g]}")
    if positive and np.any(arr <= 0):
        g = int(np.flatnonzero(arr <= 0)[0])
        raise ValueError(f"input '{name}': must be > 0, goal {g} has {arr[g]}")
    if nonnegative and np.any(arr < 0):
        g = int(np.flatnonzero(arr < 0)[0])
        raise ValueError(f"input '{name}': must be >= 0, goal {g} has {arr[g]}")
    return np.ascontiguousarray(arr)


def _vectors(value: Any, name: str, k: int, *, allow_nan: bool = False) -> np.ndarray:
    """One 3-vector for all goals or one per goal, as (k, 3)."""
    try:
        arr = np.array(value, dtype=float)          # a copy: goals freeze their arrays
    except (TypeError, ValueError):
        raise ValueError(f"input '{name}': expected 3-vectors") from None
    if arr.shape == (3,):
        arr = np.broadcast_to(arr, (k, 3))
    if arr.shape != (k, 3):
        raise ValueError(f"input '{name}': expected one 3-vector or a ({k}, 3) array, got shape {arr.shape}")
    bad = ~np.isfinite(arr) & ~(np.isnan(arr) if allow_nan else False)
    if np.any(bad):
        g = int(np.flatnonzero(bad.any(1))[0])
        raise ValueError(f"input '{name}': vector of goal {g} is not finite: {arr[g].tolist()}")
    return np.ascontiguousarray(arr, dtype=float)


def _frozen(*arrays: np.ndarray) -> None:
    for a in arrays:
        a.setflags(write=False)


# ------------------------------------------------------------------------------------------ goals
@dataclass(frozen=True)
class GoalMoves:
    """What a goal batch proposes: for each entry a particle, a move and a weight (flat)."""

    index: np.ndarray     # (m,) particle
    move: np.ndarray      # (m, 3)
    weight: np.ndarray    # (m,)

    def forces(self, n: int) -> np.ndarray:
        """Sum of weight * move per particle: the goals' force on each of n particles."""
        out = np.zeros((n, 3))
        np.add.at(out, self.index, self.weight[:, None] * np.where(self.weight[:, None] > 0, self.move, 0.0))
        return out


class Goal:
    """A batch of identical goals over particle indices.  See the module docstring.

    Subclasses set ``family`` (the packed array family the solver uses) and
    implement :meth:`moves` (the reference, in numpy) and :meth:`particles`.
    Goals are immutable values: two batches with equal arrays compare equal, so
    a recomputed but unchanged goal does not re-trigger the solver.
    """

    family: ClassVar[str] = ""
    member_like: ClassVar[bool] = False
    kind: str = ""

    def __len__(self) -> int:
        return len(self._key()[0])

    def particles(self) -> np.ndarray:
        """Every particle index the batch refers to."""
        raise NotImplementedError

    def moves(self, x: np.ndarray) -> GoalMoves:
        """Kangaroo's Calculate for all goals of the batch at positions x (N, 3)."""
        raise NotImplementedError

    def _key(self) -> tuple:
        raise NotImplementedError

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        a, b = self._key(), other._key()  # type: ignore[attr-defined]
        return len(a) == len(b) and all(
            (np.array_equal(x, y, equal_nan=True) if isinstance(x, np.ndarray) else x == y) for x, y in zip(a, b))

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.kind or self.family}: {len(self)} goal{'s' if len(self) != 1 else ''}>"


class Members(Goal):
    """Two-particle springs that act when the length L leaves [lower, upper].

    The error is ``e = L - upper`` above, ``L - lower`` below, else 0; the
    energy ``0.5 k e^2`` and the axial force ``k e`` (N, tension positive).
    Kangaroo move: each end by ``e / 2`` along the member, weight ``2k``
    (K2Engineering's Bar/Cable; Kangaroo's Length with strength s is
    ``k = s``, its ClampLength ``k = s / 2``).  ``rest`` is the length strains are measured from
    (NaN: from the violated bound).  Use the constructors: :meth:`spring`,
    :meth:`length`, :meth:`clamp`, :meth:`cable`, :meth:`bar`.

    >>> m = Members.spring([[0, 1]], rest=1.0, stiffness=10.0)
    >>> mv = m.moves(np.array([[0., 0, 0], [1.5, 0, 0]]))
    >>> mv.move[0].tolist(), float(mv.weight[0]), mv.forces(2)[0].tolist()
    ([0.25, 0.0, 0.0], 20.0, [5.0, 0.0, 0.0])
    """

    family = "members"
    member_like = True

    def __init__(self, pairs: Any, lower: Any, upper: Any, stiffness: Any, *, rest: Any = np.nan,
                 area: Any = np.nan, kind: str = "spring", labels: Sequence[str] | None = None,
                 kinds: Sequence[str] | None = None,
                 names: Sequence[str] = ("pairs", "lower", "upper", "stiffness")):
        pairs = _index_array(pairs, names[0], 2)
        k = len(pairs)
        if k and np.any(pairs[:, 0] == pairs[:, 1]):
            g = int(np.flatnonzero(pairs[:, 0] == pairs[:, 1])[0])
            raise ValueError(f"input '{names[0]}': goal {g} joins particle {pairs[g, 0]} to itself")
        lower = _per_goal(lower, names[1], k, nonnegative=True)
        upper = _per_goal(upper, names[2], k, allow_inf=True)
        if np.any(upper < lower):
            g = int(np.flatnonzero(upper < lower)[0])
            raise ValueError(f"input '{names[2]}': upper bound {upper[g]} of goal {g} is below the lower bound {lower[g]}")
        self.pairs = pairs
        self.lower = lower
        self.upper = upper
        self.stiffness = _per_goal(stiffness, names[3], k, nonnegative=True)
        self.rest = _per_goal(rest, "rest", k, allow_nan=True, allow_inf=True)
        self.area = _per_goal(area, "area", k, allow_nan=True)
        self.kind = kind
        self.labels = tuple(labels) if labels is not None else None
        if self.labels is not None and len(self.labels) != k:
            raise ValueError(f"{len(self.labels)} labels for {k} members")
        self.kinds = tuple(kinds) if kinds is not None else None
        if self.kinds is not None and len(self.kinds) != k:
            raise ValueError(f"{len(self.kinds)} kinds for {k} members")
        _frozen(self.pairs, self.lower, self.upper, self.stiffness, self.rest, self.area)

    # -- constructors, one per physical meaning ---------------------------------------------
    @classmethod
    def spring(cls, pairs: Any, rest: Any, stiffness: Any, **kw: Any) -> "Members":
        """A linear spring of stiffness k (N/m) to a rest length (tension and compression)."""
        k = len(_index_array(pairs, "pairs", 2))
        rest = _per_goal(rest, "rest_length", k, nonnegative=True)
        return cls(pairs, rest, rest, stiffness, rest=rest, kind=kw.pop("kind", "spring"),
                   names=("pairs", "rest_length", "rest_length", "stiffness"), **kw)

    @classmethod
    def length(cls, pairs: Any, rest: Any, strength: Any, **kw: Any) -> "Members":
        """Kangaroo's Length goal: a spring of stiffness ``strength`` (N/m), weighting 2 * strength."""
        k = len(_index_array(pairs, "pairs", 2))
        s = _per_goal(strength, "strength", k, nonnegative=True)
        return cls.spring(pairs, rest, s, kind="length", **kw)

    @classmethod
    def clamp(cls, pairs: Any, lower: Any, upper: Any, strength: Any, **kw: Any) -> "Members":
        """Kangaroo's ClampLength: no force while lower <= L <= upper; weighting ``strength`` (stiffness / 2)."""
        k = len(_index_array(pairs, "pairs", 2))
        s = _per_goal(strength, "strength", k, nonnegative=True)
        return cls(pairs, lower, upper, s / 2.0, kind="clamp_length",
                   names=("pairs", "lower", "upper", "strength"), **kw)

    @classmethod
    def cable(cls, pairs: Any, rest: Any, stiffness: Any, *, area: Any = np.nan, **kw: Any) -> "Members":
        """Tension only: a spring that pulls when longer than its rest length and is slack (no force) otherwise."""
        k = len(_index_array(pairs, "pairs", 2))
        rest = _per_goal(rest, "rest_length", k, positive=True)
        return cls(pairs, 0.0, rest, stiffness, rest=rest, area=area, kind=kw.pop("kind", "cable"),
                   names=("pairs", "rest_length", "rest_length", "stiffness"), **kw)

    @classmethod
    def bar(cls, pairs: Any, rest: Any, EA: Any, *, area: Any = np.nan, **kw: Any) -> "Members":
        """K2Engineering's Bar: axial stiffness EA / L0 in tension and compression."""
        k = len(_index_array(pairs, "pairs", 2))
        rest = _per_goal(rest, "rest_length", k, positive=True)
        EA = _per_goal(EA, "EA", k, nonnegative=True)
        return cls(pairs, rest, rest, EA / rest, rest=rest, area=area, kind=kw.pop("kind", "bar"),
                   names=("pairs", "rest_length", "rest_length", "EA"), **kw)

    def particles(self) -> np.ndarray:
        return self.pairs.reshape(-1)

    def _key(self) -> tuple:
        return (self.pairs, self.lower, self.upper, self.stiffness, self.rest, self.area, self.kind, self.labels,
                self.kinds)

    def state(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Lengths L, errors e and axial forces k e at positions x."""
        d = x[self.pairs[:, 1]] - x[self.pairs[:, 0]]
        L = np.linalg.norm(d, axis=1)
        e = np.where(L > self.upper, L - self.upper, np.where(L < self.lower, L - self.lower, 0.0))
        e = np.where(L > 0, e, 0.0)
        return L, e, self.stiffness * e

    def moves(self, x: np.ndarray) -> GoalMoves:
        d = x[self.pairs[:, 1]] - x[self.pairs[:, 0]]
        L, e, _ = self.state(x)
        u = d / np.where(L > 0, L, 1.0)[:, None]
        half = 0.5 * e[:, None] * u
        w = 2.0 * self.stiffness
        return GoalMoves(self.pairs.T.reshape(-1), np.concatenate([half, -half]), np.concatenate([w, w]))


class Anchor(Goal):
    """Hold particles at targets (Kangaroo's Anchor and AnchorXYZ): move = target - x on the masked axes.

    ``strength`` is the weight (N/m for a physical support spring); ``inf``
    makes an exact support (the solver pins those coordinates).  Targets NaN:
    the particles' initial positions.  ``axes`` (k, 3) or (3,) bool: which
    coordinates are held (AnchorXYZ).  Energy ``0.5 * strength * |move|^2``.
    """

    family = "anchors"
    kind = "anchor"

    def __init__(self, indices: Any, targets: Any = None, strength: Any = math.inf, axes: Any = (True, True, True)):
        self.indices = _index_array(indices, "indices")
        k = len(self.indices)
        self.targets = _vectors(np.full((k, 3), np.nan) if targets is None else targets, "targets", k, allow_nan=True)
        self.strength = _per_goal(strength, "strength", k, nonnegative=True, allow_inf=True)
        ax = np.array(axes, dtype=bool)
        if ax.shape == (3,):
            ax = np.broadcast_to(ax, (k, 3))
        if ax.shape != (k, 3):
            raise ValueError(f"input 'axes': expected 3 flags or a ({k}, 3) array, got shape {ax.shape}")
        self.axes = np.ascontiguousarray(ax)
        _frozen(self.indices, self.targets, self.strength, self.axes)

    def particles(self) -> np.ndarray:
        return self.indices

    def _key(self) -> tuple:
        return (self.indices, self.targets, self.strength, self.axes)

    def resolved_targets(self, x0: np.ndarray) -> np.ndarray:
        return np.where(np.isnan(self.targets), x0[self.indices], self.targets)

    def moves(self, x: np.ndarray) -> GoalMoves:
        t = np.where(np.isnan(self.targets), x[self.indices], self.targets)
        return GoalMoves(self.indices, np.where(self.axes, t - x[self.indices], 0.0), self.strength.copy())


class Load(Goal):
    """A force in newtons on particles (Kangaroo's Load): move = F, weight 1, energy -F . x."""

    family = "loads"
    kind = "load"

    def __init__(self, indices: Any, force: Any):
        self.indices = _index_array(indices, "indices")
        self.force = _vectors(force, "force", len(self.indices))
        _frozen(self.indices, self.force)

    def particles(self) -> np.ndarray:
        return self.indices

    def _key(self) -> tuple:
        return (self.indices, self.force)

    def moves(self, x: np.ndarray) -> GoalMoves:
        return GoalMoves(self.indices, self.force.copy(), np.ones(len(self.indices)))


class Plane(Goal):
    """Keep particles on a plane (OnPlane), or above it when one-sided (FloorPlane).

    Move: the projection onto the plane, weight ``strength``; a one-sided
    plane does nothing (weight 0, as Kangaroo's Floor) for particles on the
    normal's side.  Energy ``0.5 * strength * distance^2`` where active.
    """

    family = "planes"

    def __init__(self, indices: Any, origin: Any, normal: Any, strength: Any = 1.0, one_sided: bool = False):
        self.indices = _index_array(indices, "indices")
        k = len(self.indices)
        self.origin = _vectors(origin, "origin", k)
        n = _vectors(normal, "normal", k)
        ln = np.linalg.norm(n, axis=1)
        if np.any(ln == 0):
            raise ValueError("input 'normal': the plane normal must not be zero")
        self.normal = np.ascontiguousarray(n / ln[:, None])
        self.strength = _per_goal(strength, "strength", k, nonnegative=True)
        self.one_sided = bool(one_sided)
        self.kind = "floor" if one_sided else "on_plane"
        _frozen(self.indices, self.origin, self.normal, self.strength)

    @classmethod
    def floor(cls, indices: Any, height: float = 0.0, strength: Any = 1.0) -> "Plane":
        """z >= height."""
        return cls(indices, (0.0, 0.0, float(height)), (0.0, 0.0, 1.0), strength, one_sided=True)

    def particles(self) -> np.ndarray:
        return self.indices

    def _key(self) -> tuple:
        return (self.indices, self.origin, self.normal, self.strength, self.one_sided)

    def moves(self, x: np.ndarray) -> GoalMoves:
        s = np.einsum("ij,ij->i", x[self.indices] - self.origin, self.normal)
        active = ~(self.one_sided & (s >= 0))
        return GoalMoves(self.indices, -(s * active)[:, None] * self.normal, np.where(active, self.strength, 0.0))


class Angle(Goal):
    """The angle between segments (p0 -> p1) and (p2 -> p3) held at a rest angle (p1 may equal p2).

    Energy ``0.5 * k * (theta - rest)^2`` with k a rotational stiffness
    (N m / rad).  Move: the linearised projection ``-(theta - rest) g / |g|^2``
    (g = d theta / dx), weight ``k |g|^2``.  (Kangaroo's Angle uses a
    sin-based move with constant weight; the equilibrium of an angle spring
    alone is the same, its strength scale is not.)
    """

    family = "angles"
    kind = "angle"

    def __init__(self, quads: Any, rest: Any, stiffness: Any):
        self.quads = _index_array(quads, "segments", 4)
        k = len(self.quads)
        self.rest = _per_goal(rest, "rest_angle", k)
        if np.any((self.rest < 0) | (self.rest > math.pi)):
            raise ValueError("input 'rest_angle': angles must be within [0, pi] radians")
        self.stiffness = _per_goal(stiffness, "strength", k, nonnegative=True)
        _frozen(self.quads, self.rest, self.stiffness)

    def particles(self) -> np.ndarray:
        return self.quads.reshape(-1)

    def _key(self) -> tuple:
        return (self.quads, self.rest, self.stiffness)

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


class Tendon(Goal):
    """Tension-only cables along polylines that slide freely through their eyelets (the actuators).

    Each tendon is a path of particles; its length is the polyline's length L
    and it pulls with ``T = k (L - L0)`` when longer than its rest length L0
    (``k = EA / L0``), else nothing.  The force on particle p is ``-T dL/dp``:
    along the segment at the ends, the bisector pull at an eyelet.  A two-point
    tendon is exactly a cable.  Move: ``-(L - L0) g / |g|^2`` with g = dL/dx,
    weight ``k |g|^2`` (= 2k for two points).

    >>> t = Tendon([[0, 1, 2]], rest=[1.5], EA=10.0)
    >>> L, T = t.state(np.array([[0., 0, 0], [1, 0, 0], [1, 1, 0]]))
    >>> float(L[0]), round(float(T[0]), 6)
    (2.0, 3.333333)
    """

    family = "tendons"
    member_like = True
    kind = "tendon"

    def __init__(self, paths: Any, rest: Any, EA: Any, *, area: Any = np.nan, labels: Sequence[str] | None = None):
        if isinstance(paths, np.ndarray) and paths.ndim == 2:
            paths = list(paths)
        if len(paths) and np.ndim(paths[0]) == 0:
            paths = [paths]                                   # one flat path
        arrs = [_index_array(p, "paths") for p in paths]
        for t, p in enumerate(arrs):
            if len(p) < 2:
                raise ValueError(f"input 'paths': tendon {t} needs at least 2 particles, got {len(p)}")
            if np.any(p[1:] == p[:-1]):
                raise ValueError(f"input 'paths': tendon {t} visits particle {int(p[np.flatnonzero(p[1:] == p[:-1])[0]])} twice in a row")
        k = len(arrs)
        self.ptr = np.concatenate([[0], np.cumsum([len(p) for p in arrs])]).astype(np.int64)
        self.path = np.concatenate(arrs).astype(np.int64) if arrs else np.zeros(0, np.int64)
        self.rest = _per_goal(rest, "rest_length", k, positive=True)
        self.EA = _per_goal(EA, "EA", k, nonnegative=True)
        self.stiffness = self.EA / self.rest
        self.area = _per_goal(area, "area", k, allow_nan=True)
        self.labels = tuple(labels) if labels is not None else None
        _frozen(self.ptr, self.path, self.rest, self.EA, self.stiffness, self.area)

    def __len__(self) -> int:
        return len(self.rest)

    def paths(self) -> list[np.ndarray]:
        return [self.path[a:b] for a, b in zip(self.ptr[:-1], self.ptr[1:])]

    def particles(self) -> np.ndarray:
        return self.path

    def _key(self) -> tuple:
        return (self.ptr, self.path, self.rest, self.EA, self.area, self.labels)

    @staticmethod
    def path_lengths(x: np.ndarray, ptr: np.ndarray, path: np.ndarray) -> np.ndarray:
        seg = np.linalg.norm(x[path[1:]] - x[path[:-1]], axis=1)
        seg[ptr[1:-1] - 1] = 0.0                            # no segment between two tendons
        c = np.concatenate([[0.0], np.cumsum(seg)])
        return c[ptr[1:] - 1] - c[ptr[:-1]]

    def state(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lengths and tensions (N) at positions x."""
        L = self.path_lengths(x, self.ptr, self.path)
        return L, self.stiffness * np.maximum(L - self.rest, 0.0)

    def moves(self, x: np.ndarray) -> GoalMoves:
        L, _ = self.state(x)
        idx, mv, wt = [], [], []
        for t, p in enumerate(self.paths()):              # reference implementation: clarity over speed
            d = x[p[1:]] - x[p[:-1]]
            u = d / np.linalg.norm(d, axis=1)[:, None]
            g = np.zeros((len(p), 3))
            g[:-1] -= u
            g[1:] += u
            gg = float((g ** 2).sum())
            e = max(L[t] - self.rest[t], 0.0)
            idx.append(p)
            mv.append(-e * g / gg)
            wt.append(np.full(len(p), self.stiffness[t] * gg))
        return GoalMoves(np.concatenate(idx), np.concatenate(mv), np.concatenate(wt))


class Collide(Goal):
    """Particles kept at least ``radius`` outside triangle meshes (obstacles).

    A particle inside a closed mesh (winding number > 1/2) or closer than the
    radius to its surface moves to ``closest surface point + radius * outward
    normal``, weight ``strength``; energy ``0.5 * strength * |move|^2``.  An
    open mesh is a surface: particles are kept ``radius`` away on their side.
    ``meshes``: trimesh.Trimesh objects, paths trimesh can load, or (vertices,
    faces) pairs.  Closest points are computed by a compiled brute-force
    kernel with a bounding-box cull (fine for obstacle meshes of up to a few
    thousand faces).
    """

    family = "python"
    kind = "collide"

    def __init__(self, indices: Any, meshes: Any, radius: Any = 0.0, strength: Any = 1.0, base_dir: str = "."):
        self.indices = _index_array(indices, "indices")
        k = len(self.indices)
        self.radius = _per_goal(radius, "radius", k, nonnegative=True)
        self.strength = _per_goal(strength, "strength", k, nonnegative=True)
        if not isinstance(meshes, (list, tuple)) or (len(meshes) == 2 and isinstance(meshes, tuple)
                                                      and np.ndim(meshes[1]) == 2):
            meshes = [meshes]
        tris, closed = [], []
        for m in meshes:
            tri, is_closed = _load_mesh(m, base_dir)
            tris.append(tri)
            closed.append(is_closed)
        if not tris:
            raise ValueError("input 'meshes': no obstacle mesh given")
        self.triangles = tuple(tris)
        self.closed = tuple(closed)
        _frozen(self.indices, self.radius, self.strength, *self.triangles)

    def particles(self) -> np.ndarray:
        return self.indices

    def _key(self) -> tuple:
        return (self.indices, self.radius, self.strength, len(self.triangles), *self.triangles, self.closed)

    def moves(self, x: np.ndarray) -> GoalMoves:
        from .kernels import mesh_closest

        p = np.ascontiguousarray(x[self.indices])
        k = len(p)
        move = np.zeros((k, 3))
        weight = np.zeros(k)
        depth = np.full(k, -np.inf)                       # how far each particle must move; deepest mesh wins
        reach = float(self.radius.max()) if k else 0.0
        for tri, closed in zip(self.triangles, self.closed):
            cp = np.empty((k, 3))
            nrm = np.empty((k, 3))
            wind = np.empty(k)
            mesh_closest(p, tri, reach, cp, nrm, wind)
            ok = np.isfinite(cp[:, 0])
            d = p - cp
            dist = np.linalg.norm(d, axis=1)
            inside = closed & (wind > 0.5)
            # outward direction: from the surface to an outside particle, reversed inside; on the
            # surface itself, the face normal
            unit = d / np.where(dist > 1e-12, dist, 1.0)[:, None]
            out = np.where((dist > 1e-12)[:, None], np.where(inside[:, None], -unit, unit), nrm)
            signed = np.where(inside, -dist, dist)
            need = self.radius - signed
            hit = ok & (need > 0) & (need > depth)
            move[hit] = (cp + self.radius[:, None] * out - p)[hit]
            weight[hit] = self.strength[hit]
            depth[hit] = need[hit]
        return GoalMoves(self.indices, move, weight)


def _load_mesh(m: Any, base_dir: str) -> tuple[np.ndarray, bool]:
    import os

    import trimesh

    if isinstance(m, (str, os.PathLike)):
        path = os.path.join(base_dir, os.path.expanduser(str(m)))
        try:
            m = trimesh.load(path, force="mesh")
        except Exception as exc:
            raise ValueError(f"input 'meshes': cannot read {path}: {exc}") from None
    if isinstance(m, trimesh.Trimesh):
        v, f, closed = np.asarray(m.vertices, float), np.asarray(m.faces, np.int64), bool(m.is_watertight)
    elif isinstance(m, (tuple, list)) and len(m) == 2:
        v, f = np.asarray(m[0], float), np.asarray(m[1], np.int64)
        closed = bool(trimesh.Trimesh(v, f, process=False).is_watertight) if len(f) else False
    else:
        raise ValueError(f"input 'meshes': expected a trimesh.Trimesh, a file path or (vertices, faces), got {type(m).__name__}")
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise ValueError("input 'meshes': a mesh needs (V, 3) vertices and at least one (F, 3) face")
    if f.min() < 0 or f.max() >= len(v):
        raise ValueError("input 'meshes': a face refers to a vertex that does not exist")
    return np.ascontiguousarray(v[f]), closed


def flatten_goals(goals: Any) -> list[Goal]:
    """Goals from a goal, a list, or nested lists (what several wires merge into); None entries skipped."""
    out: list[Goal] = []
    stack = [goals]
    while stack:                       # iterative, order kept
        g = stack.pop()
        if g is None:
            continue
        if isinstance(g, Goal):
            out.append(g)
        elif isinstance(g, (list, tuple)):
            stack.extend(reversed(g))
        else:
            raise TypeError(f"input 'goals': expected goals, got {type(g).__name__}")
    return out


# ------------------------------------------------------------------------------------------ packing
_E_INT = np.zeros(0, np.int64)


@dataclass
class Packed:
    """All goals of a system as flat arrays per family (what the kernels take)."""

    n: int
    pinned: np.ndarray                  # (N, 3) bool
    pin_target: np.ndarray              # (N, 3)
    mij: np.ndarray
    mpar: np.ndarray
    aidx: np.ndarray
    apar: np.ndarray
    lidx: np.ndarray
    lpar: np.ndarray
    pidx: np.ndarray
    ppar: np.ndarray
    gidx: np.ndarray
    gpar: np.ndarray
    tptr: np.ndarray
    tidx: np.ndarray
    tpar: np.ndarray
    python: list[Goal]
    # for reports: member-like goals in goal order -> (family, start, count)
    member_order: list[tuple[str, int, int]]
    m_rest: np.ndarray
    m_area: np.ndarray
    t_area: np.ndarray
    member_goals: list[Goal]

    @functools.cached_property
    def labels(self) -> list[str]:
        """A name per member-like goal entry, in goal order (made on demand: nets have many)."""
        out: list[str] = []
        for g in self.member_goals:
            if g.labels is not None:                      # type: ignore[attr-defined]
                out.extend(g.labels)                      # type: ignore[attr-defined]
            elif isinstance(g, Members):
                out.extend(f"{g.kind} {a}-{b}" for a, b in g.pairs.tolist())
            elif isinstance(g, Tendon):
                out.extend(f"tendon {int(p[0])}-{int(p[-1])}" for p in g.paths())
        return out

    @functools.cached_property
    def kinds(self) -> list[str]:
        out: list[str] = []
        for g in self.member_goals:
            per = getattr(g, "kinds", None)
            out.extend(per if per is not None else [g.kind] * len(g))
        return out

    def kernel_args(self) -> tuple:
        return (self.mij, self.mpar, self.aidx, self.apar, self.lidx, self.lpar, self.pidx, self.ppar,
                self.gidx, self.gpar, self.tptr, self.tidx, self.tpar)

    def connectivity_key(self) -> tuple:
        return (self.n, self.mij.tobytes(), self.aidx.tobytes(), self.pidx.tobytes(), self.gidx.tobytes(),
                self.tptr.tobytes(), self.tidx.tobytes(), self.pinned.tobytes(),
                tuple(g.particles().tobytes() for g in self.python))


def pack(goals: Sequence[Goal], n: int, x0: np.ndarray) -> Packed:
    """Concatenate goals per family; resolve anchor targets from x0; infinite anchors become pins.

    Raises ValueError when a goal refers to a particle that does not exist or
    two exact anchors disagree on a target.
    """
    for gi, g in enumerate(goals):
        p = g.particles()
        if len(p) and (p.max() >= n):
            raise ValueError(f"goal {gi} ({g.kind or g.family}) refers to particle {int(p.max())}, "
                             f"but there are {n} particles (input 'points')")
    fam: dict[str, list[Goal]] = {}
    for g in goals:
        fam.setdefault(g.family, []).append(g)
    pinned = np.zeros((n, 3), bool)
    pin_target = np.zeros((n, 3))
    soft_i, soft_p = [], []
    for a in fam.get("anchors", []):
        assert isinstance(a, Anchor)
        t = a.resolved_targets(x0)
        hard = np.isinf(a.strength)
        if hard.any():
            idx = a.indices[hard]
            mask = a.axes[hard]
            tt = t[hard]
            prev = pinned[idx] & mask
            if np.any(prev & ~np.isclose(pin_target[idx], tt, rtol=0, atol=1e-12)):
                bad = int(idx[np.flatnonzero((prev & ~np.isclose(pin_target[idx], tt, rtol=0, atol=1e-12)).any(1))[0]])
                raise ValueError(f"particle {bad} is held by two exact anchors at different targets")
            rows = np.repeat(idx, 3)
            cols = np.tile(np.arange(3), len(idx))
            sel = mask.reshape(-1)
            pinned[rows[sel], cols[sel]] = True
            pin_target[rows[sel], cols[sel]] = tt.reshape(-1)[sel]
        soft = ~hard & (a.strength > 0)
        if soft.any():
            soft_i.append(a.indices[soft])
            soft_p.append(np.column_stack([t[soft], a.axes[soft].astype(float), a.strength[soft]]))
    members = [g for g in goals if isinstance(g, Members)]
    tendons = [g for g in goals if isinstance(g, Tendon)]
    mij = np.concatenate([m.pairs for m in members]) if members else np.zeros((0, 2), np.int64)
    mpar = (np.column_stack([np.concatenate([m.lower for m in members]), np.concatenate([m.upper for m in members]),
                             np.concatenate([m.stiffness for m in members])]) if members else np.zeros((0, 3)))
    loads = fam.get("loads", [])
    planes = fam.get("planes", [])
    angles = fam.get("angles", [])
    # member-like order for reports
    order: list[tuple[str, int, int]] = []
    ms = ts = 0
    for g in goals:
        if isinstance(g, Members):
            order.append(("members", ms, len(g)))
            ms += len(g)
        elif isinstance(g, Tendon):
            order.append(("tendons", ts, len(g)))
            ts += len(g)
    if tendons:
        ptrs, off = [np.zeros(1, np.int64)], 0
        for t in tendons:
            ptrs.append(t.ptr[1:] + off)
            off += len(t.path)
        tptr = np.concatenate(ptrs)
        tidx = np.concatenate([t.path for t in tendons])
        tpar = np.column_stack([np.concatenate([t.rest for t in tendons]), np.concatenate([t.stiffness for t in tendons])])
    else:
        tptr, tidx, tpar = np.zeros(1, np.int64), _E_INT, np.zeros((0, 2))
    c = np.ascontiguousarray
    return Packed(
        n=n, pinned=pinned, pin_target=pin_target, mij=c(mij, np.int64), mpar=c(mpar, float),
        aidx=c(np.concatenate(soft_i), np.int64) if soft_i else _E_INT,
        apar=c(np.concatenate(soft_p)) if soft_p else np.zeros((0, 7)),
        lidx=c(np.concatenate([g.indices for g in loads])) if loads else _E_INT,
        lpar=c(np.concatenate([g.force for g in loads])) if loads else np.zeros((0, 3)),
        pidx=c(np.concatenate([g.indices for g in planes])) if planes else _E_INT,
        ppar=c(np.concatenate([np.column_stack([g.origin, g.normal, g.strength, np.full(len(g), float(g.one_sided))])
                               for g in planes])) if planes else np.zeros((0, 8)),
        gidx=c(np.concatenate([g.quads for g in angles])) if angles else np.zeros((0, 4), np.int64),
        gpar=c(np.concatenate([np.column_stack([g.rest, g.stiffness]) for g in angles])) if angles else np.zeros((0, 2)),
        tptr=c(tptr, np.int64), tidx=c(tidx, np.int64), tpar=c(tpar, float),
        python=list(fam.get("python", [])), member_order=order,
        m_rest=np.concatenate([m.rest for m in members]) if members else np.zeros(0),
        m_area=np.concatenate([m.area for m in members]) if members else np.zeros(0),
        t_area=np.concatenate([t.area for t in tendons]) if tendons else np.zeros(0),
        member_goals=[g for g in goals if g.member_like])


# ------------------------------------------------------------------------------ Hessian structure
@dataclass
class Symbolic:
    """The Hessian's fixed pattern: block slots per goal and the map to a CSC or banded matrix."""

    nslots: int
    mslot: np.ndarray
    aslot: np.ndarray
    pslot: np.ndarray
    gslot: np.ndarray
    tsptr: np.ndarray
    tslot: np.ndarray
    free: np.ndarray             # flat indices of free coordinates
    nfree: int
    banded: bool
    # CSC (full symmetric) over free coordinates
    indptr: np.ndarray
    indices: np.ndarray
    src: np.ndarray              # data = Bflat[src]
    diag_pos: np.ndarray         # positions of diagonal entries in data
    slot_p: np.ndarray           # the node pair (P <= Q) of every slot
    slot_q: np.ndarray
    # banded (upper form, u superdiagonals) over the RCM order of free coordinates
    u: int = 0
    ab_idx: np.ndarray = field(default_factory=lambda: _E_INT)
    ab_src: np.ndarray = field(default_factory=lambda: _E_INT)
    perm: np.ndarray = field(default_factory=lambda: _E_INT)   # banded position -> free index


BANDED_MAX_U = 96        # measured on cable strips: banded Cholesky beats the SuperLU path up to ~96 superdiagonals


def symbolic(pk: Packed) -> Symbolic:
    """Find the Hessian's block pattern once per connectivity (numpy, vectorised)."""
    n = pk.n

    def pair_keys(P: np.ndarray, Q: np.ndarray) -> np.ndarray:
        # diagonal -> its own slot P; upper -> key; lower -> -1 (skipped by the kernel)
        return np.where(P < Q, P * n + Q, np.where(P == Q, -2 - P, -1))

    mk = pair_keys(np.minimum(pk.mij[:, 0], pk.mij[:, 1]), np.maximum(pk.mij[:, 0], pk.mij[:, 1]))
    q = pk.gidx
    gk = pair_keys(np.repeat(q, 4, axis=1), np.tile(q, (1, 4))) if len(q) else np.zeros((0, 16), np.int64)
    tsizes = np.diff(pk.tptr)
    tsptr = np.concatenate([[0], np.cumsum(tsizes ** 2)]).astype(np.int64)
    if len(pk.tidx):
        tp = [pk.tidx[a:b] for a, b in zip(pk.tptr[:-1], pk.tptr[1:])]
        tk = np.concatenate([pair_keys(np.repeat(p, len(p)), np.tile(p, len(p))) for p in tp])
    else:
        tk = _E_INT
    keys = [mk[mk >= 0], gk[gk >= 0], tk[tk >= 0]]
    allk = np.unique(np.concatenate(keys)) if any(len(k) for k in keys) else _E_INT

    def slots(k: np.ndarray) -> np.ndarray:
        out = np.full(k.shape, -1, np.int64)
        diag = k <= -2
        out[diag] = -2 - k[diag]
        up = k >= 0
        out[up] = n + np.searchsorted(allk, k[up])
        return out

    nslots = n + len(allk)
    mslot = np.ascontiguousarray(np.column_stack([pk.mij[:, 0], pk.mij[:, 1], slots(mk)]).astype(np.int64)) \
        if len(pk.mij) else np.zeros((0, 3), np.int64)
    gslot = np.ascontiguousarray(slots(gk)) if len(q) else np.zeros((0, 16), np.int64)
    tslot = np.ascontiguousarray(slots(tk)) if len(tk) else _E_INT
    # dof-level entries of every slot: (row, col, source index into B.ravel())
    P = np.concatenate([np.arange(n), allk // n]).astype(np.int64)
    Q = np.concatenate([np.arange(n), allk % n]).astype(np.int64)
    s = np.arange(nslots)
    r3, c3 = np.meshgrid(np.arange(3), np.arange(3), indexing="ij")
    rows = (3 * P[:, None] + r3.reshape(1, 9))
    cols = (3 * Q[:, None] + c3.reshape(1, 9))
    srcs = s[:, None] * 9 + (r3 * 3 + c3).reshape(1, 9)
    off = np.arange(nslots) >= n
    rows_all = np.concatenate([rows.reshape(-1), cols[off].reshape(-1)])
    cols_all = np.concatenate([cols.reshape(-1), rows[off].reshape(-1)])
    src_all = np.concatenate([srcs.reshape(-1), srcs[off].reshape(-1)])
    free_mask = ~pk.pinned.reshape(-1)
    nf = int(free_mask.sum())
    fidx = np.full(3 * n, -1, np.int64)
    sym = Symbolic(nslots=nslots, mslot=mslot, aslot=np.ascontiguousarray(pk.aidx), pslot=np.ascontiguousarray(pk.pidx),
                   gslot=gslot, tsptr=tsptr, tslot=tslot, free=np.flatnonzero(free_mask), nfree=nf, banded=False,
                   indptr=_E_INT, indices=_E_INT, src=_E_INT, diag_pos=_E_INT, slot_p=P, slot_q=Q)
    # Reverse Cuthill-McKee on the node graph (9x smaller than the coordinate graph)
    # decides between a banded Cholesky and the general sparse path.
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    Pn, Qn = allk // n, allk % n
    G = csr_matrix((np.ones(2 * len(allk)), (np.concatenate([Pn, Qn]), np.concatenate([Qn, Pn]))), shape=(n, n))
    node_perm = reverse_cuthill_mckee(G, symmetric_mode=True).astype(np.int64)
    node_rank = np.empty(n, np.int64)
    node_rank[node_perm] = np.arange(n)
    node_bw = int(np.abs(node_rank[Pn] - node_rank[Qn]).max()) if len(allk) else 0
    if 3 * node_bw + 2 <= BANDED_MAX_U:
        # free coordinates in node-RCM order
        order = (3 * node_perm[:, None] + np.arange(3)[None, :]).reshape(-1)
        order = order[free_mask[order]]
        fidx[order] = np.arange(nf)
        fr, fc = fidx[rows_all], fidx[cols_all]
        keep = (fr >= 0) & (fc >= 0) & (fr <= fc)
        fr, fc = fr[keep], fc[keep]
        u = int((fc - fr).max()) if len(fr) else 0
        sym.banded = True
        sym.u = u
        sym.ab_idx = ((u + fr - fc) * nf + fc).astype(np.int64)
        sym.ab_src = src_all[keep]
        # banded position -> index among free coordinates in natural order
        natural = np.full(3 * n, -1, np.int64)
        natural[free_mask] = np.arange(nf)
        sym.perm = natural[order]
        return sym
    fidx[free_mask] = np.arange(nf)
    fr, fc = fidx[rows_all], fidx[cols_all]
    keep = (fr >= 0) & (fc >= 0)
    fr, fc, src_all = fr[keep], fc[keep], src_all[keep]
    order = np.argsort(fc * nf + fr, kind="stable")
    fr, fc, src_all = fr[order], fc[order], src_all[order]
    sym.indptr = np.concatenate([[0], np.cumsum(np.bincount(fc, minlength=nf))]).astype(np.int64)
    sym.indices = fr.astype(np.int32)
    sym.src = src_all
    sym.diag_pos = np.flatnonzero(fr == fc)
    return sym


# ------------------------------------------------------------------------------------- the solver
@dataclass
class RelaxResult:
    """Positions and member results of a relaxation (SI units: m, N, Pa)."""

    points: np.ndarray
    lengths: np.ndarray
    forces: np.ndarray
    strains: np.ndarray
    stresses: np.ndarray
    reactions: np.ndarray
    energy: float
    iterations: int
    converged: bool
    residual: float
    step: float
    mode: str
    packed: Packed = field(repr=False)

    @property
    def labels(self) -> list[str]:
        """A name per entry of lengths/forces/strains (goal labels, or 'kind i-j')."""
        return self.packed.labels

    @property
    def kinds(self) -> list[str]:
        return self.packed.kinds


class Relaxation:
    """A stateful relaxation: particles, velocities and packed goals; runs either solver in budgets.

    >>> goals = [Anchor([0]), Members.spring([[0, 1]], rest=1.0, stiffness=100.0), Load([1], [0, 0, -10.0])]
    >>> r = Relaxation(np.array([[0., 0, 0], [0, 0, -1]]), goals, mode="static")
    >>> res = r.run()
    >>> res.converged, round(float(res.points[1, 2]), 8), round(float(res.forces[0]), 6)
    (True, -1.1, 10.0)
    """

    def __init__(self, points: Any, goals: Any, *, mode: str = "kangaroo", threshold: float = 1e-15,
                 damping: float = 0.9, momentum: bool = True, rtol: float = 1e-9, xtol: float = 1e-10):
        if mode not in ("kangaroo", "static"):
            raise ValueError(f"mode must be 'kangaroo' or 'static', got {mode!r}")
        if not 0.0 <= damping <= 1.0:
            raise ValueError(f"damping must be within [0, 1], got {damping}")
        if threshold < 0 or rtol <= 0 or xtol <= 0:
            raise ValueError("threshold must be >= 0, rtol and xtol > 0")
        self.mode = mode
        self.threshold = float(threshold)
        self.damping = float(damping)
        self.momentum = bool(momentum)
        self.rtol = float(rtol)
        self.xtol = float(xtol)
        self._goals: list[Goal] = []
        self._goal_ids: tuple[int, ...] | None = None
        self._sym: Symbolic | None = None
        self._sym_key: tuple | None = None
        self.reset(points)
        self.set_goals(goals)

    # -- state ---------------------------------------------------------------------------
    def reset(self, points: Any) -> None:
        x = np.array(points, dtype=float)
        if x.ndim != 2 or x.shape[1] != 3:
            raise ValueError(f"input 'points': expected an N x 3 array, got shape {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError("input 'points': positions contain NaN or infinite values")
        self.x0 = x.copy()
        self.x = np.ascontiguousarray(x)
        self.v = np.zeros_like(self.x)
        self.iterations = 0
        self.converged = False
        self.residual = math.nan
        self.step_size = math.nan
        self._lu: Any = None
        self._lu_mu = 0.0
        size = float(np.linalg.norm(x.max(0) - x.min(0))) if len(x) else 0.0
        self.length_scale = max(size, 1e-9)
        if self._goal_ids is not None:      # same goals, new particles: anchors re-resolve their targets
            goals, self._goal_ids = self._goals, None
            self.set_goals(goals)

    @property
    def n(self) -> int:
        return len(self.x)

    def warm_start(self, points: Any) -> None:
        """Start the next run from these positions (N x 3, same particles); goals and settings kept."""
        x = np.asarray(points, dtype=float)
        if x.shape != self.x.shape:
            raise ValueError(f"warm start: expected {self.x.shape} positions, got shape {x.shape}")
        self.x[...] = x
        pk = self.packed
        self.x[pk.pinned] = pk.pin_target[pk.pinned]
        self.v[...] = 0.0
        self.converged = False

    def set_goals(self, goals: Any) -> None:
        """Use these goals from now on (positions kept); repacks only if the goal objects changed."""
        goals = flatten_goals(goals)
        ids = tuple(id(g) for g in goals)
        if ids == self._goal_ids:
            return
        self.packed = pack(goals, self.n, self.x0)
        self._goals, self._goal_ids = goals, ids
        rest = [self.packed.m_rest[np.isfinite(self.packed.m_rest)], self.packed.tpar[:, 0]]
        rmax = max((float(r.max()) for r in rest if len(r)), default=0.0)
        self.length_scale = max(self.length_scale, rmax)
        self.converged = False
        self._lu = None
        # pinned coordinates take their targets at once
        pk = self.packed
        self.x[pk.pinned] = pk.pin_target[pk.pinned]
        self.v[pk.pinned] = 0.0
        self.f = np.zeros((self.n, 3))
        self.w = np.zeros(self.n)
        self._no_abs = np.zeros((0, 3))

    @property
    def bound(self) -> float:
        """Distance from the start beyond which a particle counts as running away."""
        return 1e6 * self.length_scale

    # -- evaluation ----------------------------------------------------------------------
    def _evaluate(self, x: np.ndarray, want_abs: bool = False) -> tuple[float, float, np.ndarray, np.ndarray, np.ndarray]:
        from .kernels import kangaroo_run

        pk = self.packed
        f = np.empty((self.n, 3))
        w = np.empty(self.n)
        fabs = np.zeros((self.n, 3)) if want_abs else np.zeros((0, 3))
        _, _, _, _, E, Eabs = kangaroo_run(x, self.v, pk.pinned, pk.pin_target, *pk.kernel_args(), f, w, fabs, 0,
                                           0.0, 0.0, False, x, 0.0, 0)
        for g in self.packed.python:
            mv = g.moves(x)
            fw = mv.weight[:, None] * mv.move
            np.add.at(f, mv.index, fw)
            np.add.at(w, mv.index, mv.weight)
            e = 0.5 * float((mv.weight * (mv.move ** 2).sum(1)).sum())
            E += e
            Eabs += e
            if want_abs:
                np.add.at(fabs, mv.index, np.abs(fw))
        return E, Eabs, f, w, fabs

    def _check(self, where: str, it: int) -> None:
        bad = ~np.isfinite(self.x).all(1)
        if bad.any():
            p = int(np.flatnonzero(bad)[0])
            raise DivergenceError(f"{where}: particle {p} has a non-finite position at iteration {it}")
        far = np.linalg.norm(self.x - self.x0, axis=1)
        if np.any(far > self.bound):
            p = int(np.argmax(far))
            raise DivergenceError(f"{where}: particle {p} ran away ({far[p]:.3g} m from its start) at iteration {it}: "
                                  "the energy decreases without bound (an unrestrained load?)")

    # -- Kangaroo ------------------------------------------------------------------------
    def _kangaroo(self, max_iterations: int, deadline: float | None) -> int:
        from .kernels import (CONVERGED, NOT_FINITE, RUNAWAY, kangaroo_advance, kangaroo_apply,
                                     kangaroo_run)

        pk = self.packed
        done = 0
        if pk.python:
            # goals that need Python per evaluation: the same step, one iteration at a time
            while done < max_iterations:
                if self.momentum:
                    kangaroo_advance(self.x, self.v)
                _, _, f, w, _ = self._evaluate(self.x)
                vsum = kangaroo_apply(self.x, self.v, f, w, pk.pinned, pk.pin_target, self.damping, self.momentum)
                done += 1
                if not math.isfinite(vsum):
                    self._check("kangaroo", self.iterations + done)
                    raise DivergenceError(f"kangaroo: velocities are not finite at iteration {self.iterations + done}")
                if (self.iterations + done) % 10 == 0 and vsum / max(self.n, 1) < self.threshold:
                    self.converged = True        # tested at every 10th iteration, as Kangaroo does
                    break
                if deadline is not None and done % 8 == 0 and time.perf_counter() > deadline:
                    break
            self.iterations += done
            self._check("kangaroo", self.iterations)
            return done
        # with a time budget: run in chunks sized from the measured time per iteration
        chunk = max_iterations if deadline is None else min(max_iterations, 8)
        while done < max_iterations:
            n_it = min(chunk, max_iterations - done)
            t_chunk = time.perf_counter()
            it, status, _, bad, _, _ = kangaroo_run(self.x, self.v, pk.pinned, pk.pin_target, *pk.kernel_args(),
                                                    self.f, self.w, self._no_abs, n_it, self.threshold, self.damping,
                                                    self.momentum, self.x0, self.bound, self.iterations + done)
            done += it
            if status == NOT_FINITE:
                raise DivergenceError(f"kangaroo: particle {bad} has a non-finite position or velocity at iteration "
                                      f"{self.iterations + done}")
            if status == RUNAWAY:
                dist = float(np.linalg.norm(self.x[bad] - self.x0[bad]))
                raise DivergenceError(f"kangaroo: particle {bad} ran away ({dist:.3g} m from its start) at iteration "
                                      f"{self.iterations + done}: the energy decreases without bound (an unrestrained load?)")
            if status == CONVERGED:
                self.converged = True
                break
            if deadline is not None:
                now = time.perf_counter()
                if now > deadline:
                    break
                per = (now - t_chunk) / max(it, 1)
                chunk = int(max(1, min(4 * chunk, 0.9 * (deadline - now) / max(per, 1e-9))))
        self.iterations += done
        return done

    # -- Newton --------------------------------------------------------------------------
    def _symbolic(self) -> Symbolic:
        key = self.packed.connectivity_key()
        if self._sym is None or key != self._sym_key:
            self._sym = symbolic(self.packed)
            self._sym_key = key
            self._lu = None
        return self._sym

    def _hessian_blocks(self, x: np.ndarray, sym: Symbolic) -> np.ndarray:
        from .kernels import hessian_blocks

        pk = self.packed
        B = np.zeros((sym.nslots, 3, 3))
        hessian_blocks(x, pk.mij, pk.mpar, sym.mslot, pk.aidx, pk.apar, sym.aslot, pk.pidx, pk.ppar, sym.pslot,
                       pk.gidx, pk.gpar, sym.gslot, pk.tptr, pk.tidx, pk.tpar, sym.tsptr, sym.tslot, B)
        for g in pk.python:
            # projection goals: Gauss-Newton block weight * n n^T along the move (exact for flat faces)
            mv = g.moves(x)
            m = np.linalg.norm(mv.move, axis=1)
            act = (mv.weight > 0) & (m > 0)
            nrm = mv.move[act] / m[act, None]
            np.add.at(B, mv.index[act], mv.weight[act, None, None] * nrm[:, :, None] * nrm[:, None, :])
        return B

    def _solve(self, B: np.ndarray, rhs: np.ndarray, sym: Symbolic, mu: float, eta: float) -> np.ndarray | None:
        """Solve (H + mu I) d = rhs over free coordinates; None if H + mu I is not positive definite."""
        Bf = B.reshape(-1)
        if sym.banded:
            from scipy.linalg.lapack import dpbsv

            n, u = sym.nfree, sym.u
            ab = np.zeros((u + 1) * n)
            ab[sym.ab_idx] = Bf[sym.ab_src]
            ab = ab.reshape(u + 1, n)
            if mu:
                ab[u] += mu
            _, d, info = dpbsv(ab, rhs[sym.perm], lower=0, overwrite_ab=1, overwrite_b=0)
            if info != 0:
                return None
            out = np.empty(n)
            out[sym.perm] = d
            return out
        from scipy.sparse import csc_matrix

        data = Bf[sym.src]
        if mu:
            data[sym.diag_pos] += mu
        A = csc_matrix((data, sym.indices, sym.indptr), shape=(sym.nfree, sym.nfree))
        # Large sparse systems: conjugate gradients preconditioned by a single-precision
        # SuperLU factorisation, kept across Newton iterations while it still works.
        # Factorising is what costs; an older factor of a nearby Hessian converges in a
        # few iterations, and single precision halves the factor and solve times.
        for fresh in (self._lu is None or self._lu_mu != mu, True):
            if fresh:
                self._lu = _factor32(A)
                self._lu_mu = mu
                if self._lu is None:
                    return None
            d, its = _pcg(A, rhs, self._lu, rtol=eta, maxiter=40)
            if d is not None:
                if its > 4:
                    self._lu = None              # getting stale: refactorise next time
                return d
            if fresh:
                break
        self._lu = None
        return None                              # not positive definite: the caller shifts

    def _newton(self, max_iterations: int, deadline: float | None) -> int:
        sym = self._symbolic()
        free = sym.free
        cap = None
        colliders = [g for g in self.packed.python if isinstance(g, Collide)]
        if colliders:
            # positions in the free vector of the colliding particles' coordinates
            where = np.full(3 * self.n, -1, np.int64)
            where[free] = np.arange(len(free))
            idx = np.concatenate([g.indices for g in colliders])
            sel = where[(3 * idx[:, None] + np.arange(3)).reshape(-1)]
            r = min(float(g.radius.min()) for g in colliders)
            cap = (sel[sel >= 0], r if r > 0 else 0.01 * self.length_scale)
        x = self.x.reshape(-1)
        E, Eabs, f, _, fabs = self._evaluate(self.x, want_abs=True)
        mu = 0.0
        done = 0
        trust = self.length_scale
        self.converged = False
        while done < max_iterations:
            if not math.isfinite(E):
                raise DivergenceError(f"static: the energy is not finite at iteration {self.iterations + done}")
            g = f.reshape(-1)[free]                    # force = -gradient
            fscale = float(fabs.reshape(-1)[free].max()) if len(free) else 0.0
            self.residual = float(np.abs(g).max()) if len(free) else 0.0
            if not len(free):
                self.converged, self.step_size = True, 0.0
                break
            B = self._hessian_blocks(self.x, sym)
            diag_scale = float(np.abs(B[:, [0, 1, 2], [0, 1, 2]]).max()) or 1.0
            # inexact Newton: the linear solve (iterative path) only needs the accuracy
            # the residual can use (forcing term sqrt(relative residual))
            eta = min(0.05, max(math.sqrt(self.residual / max(fscale, 1e-300)), 1e-3))
            # balanced when the residual is small against the forces at the nodes, or against
            # round-off (a force that moves the stiffest coordinate by 1e-14 of the size)
            ftol = max(self.rtol * fscale, 1e-14 * diag_scale * self.length_scale)
            small = self.residual <= ftol
            accepted = False
            for attempt in range(6):
                d = None
                for _ in range(60):
                    d = self._solve(B, g, sym, mu, eta)
                    if d is not None and float(g @ d) > 0.0:
                        break
                    d = None
                    if small:
                        break               # at round-off level no direction descends: done
                    # not positive definite (slack cables, compressed struts): Levenberg shift.
                    # (Dropping the compressive geometric stiffness instead was measured slower
                    # on stiff-strut columns: 2-3x the iterations.)
                    mu = max(10.0 * mu, 1e-10 * diag_scale)
                if d is None:
                    if small:
                        self.converged, self.step_size = True, 0.0
                        break
                    raise DivergenceError(f"static: no descent direction at iteration {self.iterations + done} "
                                          "(the Hessian cannot be made positive definite)")
                step = float(np.abs(d).max())
                self.step_size = step
                if small and step <= self.xtol * self.length_scale:
                    self.converged = True
                    break
                # a trust radius: no step longer than the structure's size, doubling while steps keep
                # hitting it (so an unbounded descent still runs away and is reported as such)
                t = min(1.0, trust / step)
                if cap is not None:
                    # colliding particles move at most their radius per iteration: no tunnelling
                    dc = float(np.abs(d[cap[0]]).max()) if len(cap[0]) else 0.0
                    if dc * t > cap[1]:
                        t = cap[1] / dc
                capped = t < 1.0
                # backtracking Armijo on the energy; the tolerance covers round-off in E near the minimum
                slope = float(g @ d)
                noise = 64 * np.finfo(float).eps * max(Eabs, abs(E))
                x_old = x[free].copy()
                for _ in range(30):
                    x[free] = x_old + t * d
                    E_new, Eabs_new, f_new, _, fabs_new = self._evaluate(self.x, want_abs=True)
                    if math.isfinite(E_new) and E_new <= E - 1e-4 * t * slope + noise:
                        accepted = True
                        break
                    t *= 0.5
                if accepted:
                    break
                x[free] = x_old
                mu = max(1e3 * mu, 1e-6 * diag_scale)   # a poor model: lean towards gradient steps
            if self.converged:
                break
            if not accepted:
                raise DivergenceError(f"static: the line search failed at iteration {self.iterations + done} "
                                      f"(residual {self.residual:.3g} N)")
            trust = 2.0 * trust if capped else self.length_scale
            E, Eabs, f, fabs = E_new, Eabs_new, f_new, fabs_new
            self.step_size = t * step
            done += 1
            mu = mu / 10.0 if mu > 1e-9 * diag_scale else 0.0
            self._check("static", self.iterations + done)
            if deadline is not None and time.perf_counter() > deadline:
                break
        self.iterations += done
        return done

    # -- public --------------------------------------------------------------------------
    def stiffness(self, x: np.ndarray | None = None) -> tuple[Any, np.ndarray]:
        """The tangent stiffness (the energy's Hessian, material + geometric) at x, over free coordinates.

        Returns a scipy CSR matrix (F x F) and the flat indices (into x.ravel())
        of the F free coordinates.  At a stable equilibrium it is symmetric
        positive definite; its inverse is the compliance.
        """
        from scipy.sparse import coo_matrix

        x = self.x if x is None else np.ascontiguousarray(x, dtype=float)
        sym = self._symbolic()
        B = self._hessian_blocks(x, sym)
        n = self.n
        slots = np.arange(sym.nslots)
        P, Q = sym.slot_p, sym.slot_q
        r3, c3 = np.meshgrid(np.arange(3), np.arange(3), indexing="ij")
        rows = (3 * P[:, None] + r3.reshape(1, 9)).reshape(-1)
        cols = (3 * Q[:, None] + c3.reshape(1, 9)).reshape(-1)
        vals = B.reshape(-1)
        off = np.repeat(slots >= n, 9)
        H = coo_matrix((np.concatenate([vals, vals[off]]), (np.concatenate([rows, cols[off]]),
                                                             np.concatenate([cols, rows[off]]))),
                       shape=(3 * n, 3 * n)).tocsr()
        free = sym.free
        return H[free][:, free], free

    def run(self, max_iterations: int | None = None, time_budget: float | None = None) -> RelaxResult:
        """Continue relaxing for at most ``max_iterations`` or ``time_budget`` seconds; return the state."""
        deadline = None if not time_budget else time.perf_counter() + time_budget
        if self.mode == "kangaroo":
            self._kangaroo(100_000 if max_iterations is None else max_iterations, deadline)
        else:
            self._newton(200 if max_iterations is None else max_iterations, deadline)
        return self.result()

    def result(self) -> RelaxResult:
        """Member lengths, forces, strains and stresses in goal order, reactions, energy, residual."""
        pk = self.packed
        x = self.x
        E, _, f, _, _ = self._evaluate(x)
        free = ~pk.pinned
        residual = float(np.abs(f[free]).max()) if free.any() else 0.0
        if self.mode == "kangaroo":
            self.residual = residual
            self.step_size = float(np.abs(self.v).max()) if self.n else 0.0   # the last iteration's move
        # reactions: what the supports push with: minus the rest at pinned coordinates, plus soft anchors
        reactions = np.where(pk.pinned, -f, 0.0)
        if len(pk.aidx):
            d = (pk.apar[:, :3] - x[pk.aidx]) * pk.apar[:, 3:6]
            np.add.at(reactions, pk.aidx, pk.apar[:, 6:7] * d)
        if len(pk.mij):
            d = x[pk.mij[:, 1]] - x[pk.mij[:, 0]]
            mL = np.linalg.norm(d, axis=1)
            lo, hi, k = pk.mpar[:, 0], pk.mpar[:, 1], pk.mpar[:, 2]
            e = np.where(mL > hi, mL - hi, np.where(mL < lo, mL - lo, 0.0))
            mF = k * e
            bound = np.where(mL > hi, hi, np.where(mL < lo, lo, np.nan))
            ref = np.where(np.isfinite(pk.m_rest), pk.m_rest, bound)
            mS = np.where(np.isfinite(pk.m_rest), (mL - pk.m_rest) / np.where(ref > 0, ref, np.nan),
                          np.where(np.isnan(bound), 0.0, e / np.where(ref > 0, ref, np.nan)))
            mP = mF / pk.m_area
        else:
            mL = mF = mS = mP = np.zeros(0)
        if len(pk.tpar):
            tL = Tendon.path_lengths(x, pk.tptr, pk.tidx)
            tF = pk.tpar[:, 1] * np.maximum(tL - pk.tpar[:, 0], 0.0)
            tS = (tL - pk.tpar[:, 0]) / pk.tpar[:, 0]
            tP = tF / pk.t_area
        else:
            tL = tF = tS = tP = np.zeros(0)
        parts = {"members": (mL, mF, mS, mP), "tendons": (tL, tF, tS, tP)}
        cols = [[], [], [], []]
        for fam, start, count in pk.member_order:
            for c, arr in zip(cols, parts[fam]):
                c.append(arr[start:start + count])
        L, F, S, P = (np.concatenate(c) if c else np.zeros(0) for c in cols)
        return RelaxResult(points=x.copy(), lengths=L, forces=F, strains=S, stresses=P, reactions=reactions,
                           energy=float(E), iterations=self.iterations, converged=self.converged,
                           residual=residual, step=self.step_size, mode=self.mode, packed=pk)


def _factor32(A: Any) -> Any:
    """Single-precision SuperLU of a symmetric matrix (symmetric mode, minimum degree on A + A^T)."""
    from scipy.sparse.linalg import splu

    try:
        return splu(A.astype(np.float32), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                    options={"SymmetricMode": True})
    except RuntimeError:                          # exactly singular
        return None


def _pcg(A: Any, b: np.ndarray, lu: Any, rtol: float, maxiter: int) -> tuple[np.ndarray | None, int]:
    """Preconditioned conjugate gradients on A x = b; (None, its) on negative curvature or no convergence."""
    def M(r: np.ndarray) -> np.ndarray:
        return lu.solve(r.astype(np.float32)).astype(np.float64)

    bn = float(np.linalg.norm(b))
    x = np.zeros_like(b)
    if bn == 0.0:
        return x, 0
    r = b.copy()
    z = M(r)
    p = z.copy()
    rz = float(r @ z)
    for it in range(1, maxiter + 1):
        Ap = A @ p
        pAp = float(p @ Ap)
        if not pAp > 0.0:
            return None, it                   # not positive definite (or a broken preconditioner)
        alpha = rz / pAp
        x += alpha * p
        r -= alpha * Ap
        if float(np.linalg.norm(r)) <= rtol * bn:
            return x, it
        z = M(r)
        rz_new = float(r @ z)
        p = z + (rz_new / rz) * p
        rz = rz_new
    return None, maxiter


def relax(points: Any, goals: Any, *, mode: str = "static", max_iterations: int | None = None,
          time_budget: float | None = None, **options: Any) -> RelaxResult:
    """Relax ``points`` under ``goals`` from scratch and return the result (a one-shot :class:`Relaxation`)."""
    return Relaxation(points, goals, mode=mode, **options).run(max_iterations, time_budget)
