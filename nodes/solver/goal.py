"""The goal interface: what a goal family declares, in its one file, for the solver to use it.

Design
------
A **goal** is a vectorised batch of identical goals over particle indices (Kangaroo 2's IGoal,
one object for many goals).  A **family** is one :class:`Goal` subclass in one file of
``solver/goals/`` (Kangaroo's K2Goals: one class per file, positions in, moves and weights out).
The file declares everything about the family, and nothing else has to know it exists:

* its parameters: the constructor validates them, naming the input (``input 'EA': ...``);
* its **rows**: :meth:`Goal.packed_rows` gives, per goal, the particles it couples (an int row,
  padded with -1) and its float parameters; :meth:`Goal.pack` concatenates a family's batches
  into one :class:`Pack` (the default suits most; anchors also turn exact supports into pins);
* its **energy and forces**: one numba kernel ``kernel`` (signature :data:`KERNEL_SIGNATURE`)
  that, for every goal, adds ``weight * move = -dE/dx`` to the force sums ``f``, Kangaroo's
  weight to ``w``, optionally the absolute force contributions to ``fabs`` (the force scale a
  residual is measured against) and the **result rows** (measure such as a length, the
  generalised force ``dE/d(measure)`` such as an axial force, the strain, and the error the
  energy acts on, such as L - L0 of a taut cable), and returns the
  energy and the sum of absolute energies.  The same kernel serves Kangaroo (move ``f / w``),
  Newton (gradient ``-f``), the reports and the Python-side ``state()``: the physics is written
  once;
* its **Hessian blocks**: a numba kernel ``hessian`` (signature :data:`HESSIAN_SIGNATURE`) that adds
  the energy's second derivative, as 3 x 3 blocks between the particles of each goal, into the
  slots the solver found for that pair (``S[g, a * arity + b]``, -1: not stored);
* optionally: how it reports (:meth:`Goal.report`), its length scale, a per-iteration step limit
  (colliders: no tunnelling), its support forces (anchors' reactions).

A family that needs Python per evaluation (meshes) sets ``kernel = None`` and implements
:meth:`Goal.evaluate_python` and :meth:`Goal.hessian_python` with the same meaning.

Every family is written so that ``weight * move = -dE/dx`` for a documented energy E, which is
why Kangaroo's weighted average and Newton's minimum have the same fixed points.

Kernel modes (the ``mode`` argument): :data:`FULL` adds everything and the energy;
:data:`CONSTANT` adds only what does not depend on the positions (constant weights, constant
forces), which Kangaroo's loop sums once; :data:`VARYING` adds the rest, without energies.

Kernels are plain Python functions here, compiled with numba the first time a solve uses the
family (:class:`Kernel`), so importing the library and solving graphs that use few families
compiles only those.  Helpers that kernels call are marked with :func:`kernel_helper`; they
become numba functions when the first kernel of their file compiles.  Compiled code is cached
on disk by numba.
"""
from __future__ import annotations

import functools
import threading
from dataclasses import dataclass
from typing import Any, Callable, ClassVar, Sequence

import numpy as np

__all__ = ["Goal", "GoalMoves", "Pack", "Pins", "Kernel", "kernel_helper", "flatten_goals", "FULL", "CONSTANT",
           "VARYING", "index_array", "per_goal", "vectors", "freeze", "NO_ROWS", "NO_FABS"]

FULL, CONSTANT, VARYING = 0, 1, 2

#: empty arrays meaning "not wanted" for the kernels' optional outputs (writable: numba types a
#: read-only array differently, and the kernels' signature takes writable ones)
NO_FABS = np.zeros((0, 3))
NO_ROWS = np.zeros((0, 4))


# ------------------------------------------------------------------------------------ kernels
def _signatures() -> tuple[Any, Any]:
    from numba import types

    x = types.float64[:, ::1]
    kernel = types.UniTuple(types.float64, 2)(x, types.int64[:, ::1], types.float64[:, ::1], types.int64,
                                               types.float64[:, ::1], types.float64[::1], types.float64[:, ::1],
                                               types.float64[:, ::1])
    hessian = types.void(x, types.int64[:, ::1], types.float64[:, ::1], types.int64[:, ::1],
                         types.float64[:, :, ::1])
    return kernel, hessian


#: kernel(x (N,3), index (k,a), params (k,p), mode, f (N,3), w (N,), fabs (N,3)|(0,3), rows (k,4)|(0,4)) -> (E, sum |E|)
#: rows: measure (a length, an angle), generalised force dE/d(measure), strain, and the error the energy acts on
KERNEL_SIGNATURE = "kernel"
#: hessian(x (N,3), index (k,a), params (k,p), slots (k, a*a), B (slots, 3, 3)) -> None
HESSIAN_SIGNATURE = "hessian"

_compile_lock = threading.Lock()


def kernel_helper(fn: Callable | None = None, **options: Any) -> Any:
    """Mark a function that kernels call; it is compiled (numba ``njit``) with the first kernel of its file."""
    def mark(f: Callable) -> Callable:
        f._kernel_helper = options            # type: ignore[attr-defined]
        return f
    return mark(fn) if fn is not None else mark


class Kernel:
    """A family's kernel: a plain function, compiled for its signature on first use (cached on disk).

    ``fastmath`` options may be given (as numba's); the signature is :data:`KERNEL_SIGNATURE`,
    :data:`HESSIAN_SIGNATURE`, or None for a helper of a Python family compiled for whatever
    types it is first called with.
    """

    def __init__(self, function: Callable, signature: str | None = KERNEL_SIGNATURE, **options: Any) -> None:
        if signature not in (KERNEL_SIGNATURE, HESSIAN_SIGNATURE, None):
            raise ValueError(f"unknown kernel signature {signature!r}")
        self.function = function
        self.signature = signature
        self.options = options
        self._compiled: Any = None
        functools.update_wrapper(self, function)   # type: ignore[arg-type]

    @property
    def compiled(self) -> Any:
        """The numba dispatcher (compiled now, or loaded from numba's cache, the first time)."""
        if self._compiled is None:
            with _compile_lock:
                if self._compiled is None:
                    self._compiled = self._compile()
        return self._compiled

    def _compile(self) -> Any:
        import numba

        namespace = self.function.__globals__
        for name, obj in list(namespace.items()):        # this file's helpers become numba functions
            opts = getattr(obj, "_kernel_helper", None)
            if opts is not None and callable(obj) and not hasattr(obj, "py_func"):   # not compiled yet
                namespace[name] = numba.njit(cache=True, **opts)(obj)
        if self.signature is None:
            return numba.njit(cache=True, **self.options)(self.function)
        sig = _signatures()[0 if self.signature == KERNEL_SIGNATURE else 1]
        return numba.njit(sig, cache=True, **self.options)(self.function)

    def __call__(self, *args: Any) -> Any:
        return self.compiled(*args)

    def __repr__(self) -> str:
        return f"<Kernel {self.function.__module__}.{self.function.__qualname__}>"


# --------------------------------------------------------------------------------- validation
def index_array(value: Any, name: str, arity: int | None = None) -> np.ndarray:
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


def per_goal(value: Any, name: str, k: int, *, positive: bool = False, nonnegative: bool = False,
             allow_inf: bool = False, allow_nan: bool = False) -> np.ndarray:
    """A scalar or one value per goal, as a float array (k,)."""
    try:
        arr = np.array(value, dtype=float)          # a copy: goals freeze their arrays
    except (TypeError, ValueError, OverflowError):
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


def vectors(value: Any, name: str, k: int, *, allow_nan: bool = False) -> np.ndarray:
    """One 3-vector for all goals or one per goal, as (k, 3)."""
    try:
        arr = np.array(value, dtype=float)          # a copy: goals freeze their arrays
    except (TypeError, ValueError, OverflowError):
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


def freeze(*arrays: np.ndarray) -> None:
    """Make arrays read-only (goals are values)."""
    for a in arrays:
        a.setflags(write=False)


# ------------------------------------------------------------------------------------- packs
@dataclass(frozen=True)
class Pins:
    """Exact supports a family imposes: coordinates held at targets (the solver eliminates them)."""

    indices: np.ndarray     # (k,) particles
    axes: np.ndarray        # (k, 3) bool: which coordinates
    targets: np.ndarray     # (k, 3)


@dataclass(frozen=True, eq=False)
class Pack:
    """One family's goals as flat arrays: what its kernels take.

    ``batches`` maps each goal object to its rows: (goal, first row, row count).  ``extra`` is a
    Python family's own data (meshes); ``area`` the section areas of reporting families.
    """

    family: type["Goal"]
    index: np.ndarray                              # (k, arity) int64, -1 = unused
    params: np.ndarray                             # (k, p) float64
    batches: tuple[tuple["Goal", int, int], ...]
    pins: Pins | None = None
    step_limit: tuple[np.ndarray, float] | None = None   # particles moving at most this far per Newton step
    area: np.ndarray | None = None
    extra: Any = None

    def __len__(self) -> int:
        return len(self.index)

    def rows_of(self, goal: "Goal") -> slice:
        for g, start, count in self.batches:
            if g is goal:
                return slice(start, start + count)
        raise KeyError(goal)


def _concat_rows(parts: Sequence[tuple[np.ndarray, np.ndarray]], arity: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Stack (index, params) parts, padding index rows with -1 to the widest."""
    a = max([arity] + [p[0].shape[1] for p in parts if p[0].ndim == 2])
    idx = [np.pad(i, ((0, 0), (0, a - i.shape[1])), constant_values=-1) for i, _ in parts]
    par = [p for _, p in parts]
    index = np.concatenate(idx) if idx else np.zeros((0, a), np.int64)
    params = np.concatenate(par) if par else np.zeros((0, width))
    return np.ascontiguousarray(index, np.int64), np.ascontiguousarray(params, float)


# ------------------------------------------------------------------------------------- goals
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
    """A batch of identical goals over particle indices; subclasses are goal families (see the module docstring).

    Goals are immutable values: two batches with equal arrays compare equal, so a recomputed but
    unchanged goal does not re-trigger the solver.
    """

    #: the kernels (kernel None: a family evaluated in Python, see evaluate_python; hessian None
    #: with a kernel: the energy is linear in the positions, no second derivative)
    kernel: ClassVar[Kernel | None] = None
    hessian: ClassVar[Kernel | None] = None
    #: the family contributes result rows (lengths, forces, strains, stresses), in goal order
    reports: ClassVar[bool] = False
    #: the index row width and parameter count of a pack with no goals
    arity: ClassVar[int] = 1
    width: ClassVar[int] = 1
    kind: str = ""

    # -- per batch ---------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.packed_rows()[0])

    def particles(self) -> np.ndarray:
        """Every particle index the batch refers to."""
        index = self.packed_rows()[0]
        return index[index >= 0]

    def packed_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """(index (k, arity) int64 padded with -1, params (k, p) float64): this batch's kernel rows."""
        raise NotImplementedError

    def moves(self, x: np.ndarray) -> GoalMoves:
        """Kangaroo's Calculate for all goals of the batch at positions x (N, 3): the reference in numpy."""
        raise NotImplementedError

    def row_labels(self) -> list[str]:
        """A name per goal of a reporting family (for tables)."""
        return [f"{self.kind} {i}" for i in range(len(self))]

    def row_kinds(self) -> list[str]:
        return [self.kind] * len(self)

    def forces(self, x: np.ndarray) -> np.ndarray:
        """The batch's force on every particle (N, 3) at positions x, from its kernel: -dE/dx."""
        x = np.ascontiguousarray(x, dtype=float)
        pack = type(self).pack([self], x)
        f, w = np.zeros_like(x), np.zeros(len(x))
        type(self).evaluate(pack, x, FULL, f, w)
        return f

    def energy(self, x: np.ndarray) -> float:
        """The batch's energy at positions x (J), from its kernel."""
        x = np.ascontiguousarray(x, dtype=float)
        pack = type(self).pack([self], x)
        return type(self).evaluate(pack, x, FULL, np.zeros_like(x), np.zeros(len(x)))[0]

    def report_rows(self, x: np.ndarray) -> np.ndarray:
        """(k, 4): measure, generalised force, strain and acting error per goal at x, from the kernel."""
        x = np.ascontiguousarray(x, dtype=float)
        pack = type(self).pack([self], x)
        rows = np.zeros((len(pack), 4))
        type(self).evaluate(pack, x, FULL, np.zeros_like(x), np.zeros(len(x)), rows=rows)
        return rows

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
        n = len(self)
        return f"<{type(self).__name__} {self.kind or type(self).__name__.lower()}: {n} goal{'s' if n != 1 else ''}>"

    # -- per family ----------------------------------------------------------------------------
    @classmethod
    def pack(cls, batches: Sequence["Goal"], x0: np.ndarray) -> Pack:
        """All batches of this family as one :class:`Pack` (x0: initial positions, for targets)."""
        rows, spans, start = [], [], 0
        for g in batches:
            idx, par = g.packed_rows()
            rows.append((idx, par))
            spans.append((g, start, len(idx)))
            start += len(idx)
        index, params = _concat_rows(rows, cls.arity, cls.width)
        area = None
        if cls.reports:
            area = np.concatenate([getattr(g, "area", np.full(len(g), np.nan)) for g in batches]) \
                if batches else np.zeros(0)
        return Pack(cls, index, params, tuple(spans), area=area)

    @classmethod
    def evaluate(cls, pack: Pack, x: np.ndarray, mode: int, f: np.ndarray, w: np.ndarray,
                 fabs: np.ndarray = NO_FABS, rows: np.ndarray = NO_ROWS) -> tuple[float, float]:
        """Add the family's forces and weights (and fabs, rows) at x; return (energy, sum of |energies|)."""
        if cls.kernel is None:
            return cls.evaluate_python(pack, x, mode, f, w, fabs, rows)
        if not len(pack):
            return 0.0, 0.0
        return cls.kernel.compiled(x, pack.index, pack.params, mode, f, w, fabs, rows)

    @classmethod
    def add_hessian(cls, pack: Pack, x: np.ndarray, slots: np.ndarray, B: np.ndarray) -> None:
        """Add the family's Hessian blocks at x into B (the slots come from the solver's pattern)."""
        if cls.kernel is None:
            cls.hessian_python(pack, x, slots, B)
        elif cls.hessian is not None and len(pack):      # a compiled family without one: E is linear
            cls.hessian.compiled(x, pack.index, pack.params, slots, B)

    @classmethod
    def evaluate_python(cls, pack: Pack, x: np.ndarray, mode: int, f: np.ndarray, w: np.ndarray,
                        fabs: np.ndarray, rows: np.ndarray) -> tuple[float, float]:
        """A Python family's evaluation (same meaning as the kernel)."""
        raise NotImplementedError(f"{cls.__name__}: a goal family needs a kernel or evaluate_python")

    @classmethod
    def hessian_python(cls, pack: Pack, x: np.ndarray, slots: np.ndarray, B: np.ndarray) -> None:
        raise NotImplementedError(f"{cls.__name__}: a goal family needs a hessian kernel or hessian_python")

    @classmethod
    def report(cls, pack: Pack, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(lengths, forces, strains, stresses) of a reporting family from its kernel's rows."""
        area = pack.area if pack.area is not None else np.full(len(rows), np.nan)
        return rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 1] / area

    @classmethod
    def length_scale(cls, pack: Pack) -> float:
        """A length typical of the goals (m; 0: none), for the solver's size-relative tolerances."""
        return 0.0

    @classmethod
    def support_forces(cls, pack: Pack, x: np.ndarray, out: np.ndarray) -> None:
        """Add the forces the family's supports exert on particles (reactions) into out (N, 3)."""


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

