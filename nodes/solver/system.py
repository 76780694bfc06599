"""A solve's goals as one system: per-family packs, the exact supports, and what the solvers ask of them.

:func:`pack` groups goal batches by family (their class), asks each family to pack its batches
(:meth:`Goal.pack`), merges the pins (exact supports) of all families and checks that they agree,
and records, in goal order, where every reporting goal's rows are.  :class:`System` then answers
the solvers' questions without knowing any family: evaluate everything at x (each family's
kernel in turn; Kangaroo's compiled loop through a driver generated for them), the result rows in goal order, the
support forces, the step limit, a length scale.  Families are looked at only through the goal
interface of :mod:`flowgraph_nodes.solver.goal`.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from types import ModuleType
from typing import Sequence

import numpy as np

from .goal import FULL, NO_FABS, Goal, Pack

__all__ = ["System", "pack"]


@dataclass(eq=False)
class System:
    """All goals of a solve, packed per family (see the module docstring)."""

    n: int
    pinned: np.ndarray                 # (N, 3) bool: coordinates held exactly
    pin_target: np.ndarray             # (N, 3)
    packs: list[Pack]
    goals: list[Goal]
    step_limit: tuple[np.ndarray, float] | None
    length_scale: float

    @functools.cached_property
    def compiled(self) -> list[Pack]:
        return [p for p in self.packs if p.family.kernel is not None and len(p)]

    @functools.cached_property
    def evaluated(self) -> list[Pack]:
        """The packs an evaluation visits: compiled ones with goals (exact anchors alone have none), Python ones."""
        return [p for p in self.packs if len(p) or p.family.kernel is None]

    @functools.cached_property
    def python(self) -> list[Pack]:
        return [p for p in self.packs if p.family.kernel is None]

    @functools.cached_property
    def driver(self) -> tuple[ModuleType, tuple[np.ndarray, ...]] | None:
        """(compiled driver module, its flat (index, params) arrays) for Kangaroo's loop, or None."""
        if not self.compiled:
            return None
        from .drivers import driver_for

        module = driver_for([p.family for p in self.compiled])
        if module is None:
            return None
        return module, tuple(a for p in self.compiled for a in (p.index, p.params))

    # -- evaluation -------------------------------------------------------------------------------
    def evaluate(self, x: np.ndarray, f: np.ndarray, w: np.ndarray, fabs: np.ndarray = NO_FABS) -> tuple[float, float]:
        """Forces f, weights w (and fabs) of every goal at x, zeroed first; returns (energy, sum of |energies|).

        Each family's kernel is called from here: for one evaluation that costs the same as one
        call of the compiled driver (a few microseconds of argument checks either way), and a
        static solve then never compiles the driver, whose linking re-optimises every kernel it
        calls.  Kangaroo's loop, which evaluates thousands of times per call, uses the driver.
        """
        f[:] = 0.0
        w[:] = 0.0
        E = Eabs = 0.0
        for p in self.evaluated:
            e, ea = p.family.evaluate(p, x, FULL, f, w, fabs)
            E += e
            Eabs += ea
        return E, Eabs

    def evaluate_python(self, x: np.ndarray, mode: int, f: np.ndarray, w: np.ndarray) -> None:
        """Add the Python families' contributions (Kangaroo's loop, one iteration at a time)."""
        for p in self.python:
            p.family.evaluate(p, x, mode, f, w)

    def support_forces(self, x: np.ndarray, f: np.ndarray) -> np.ndarray:
        """Reactions: what the supports push with (minus the rest at pinned coordinates, plus soft supports)."""
        out = np.where(self.pinned, -f, 0.0)
        for p in self.packs:
            p.family.support_forces(p, x, out)
        return out

    # -- reports --------------------------------------------------------------------------------
    @functools.cached_property
    def reporting(self) -> list[tuple[Pack, slice]]:
        """(pack, rows) of every reporting goal batch, in goal order."""
        by_family = {p.family: p for p in self.packs}
        out = []
        for g in self.goals:
            fam = type(g)
            if fam.reports:
                out.append((by_family[fam], by_family[fam].rows_of(g)))
        return out

    def member_rows(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(lengths, forces, strains, stresses) of every reporting goal, in goal order, from the kernels."""
        per_pack: dict[int, tuple] = {}
        f, w = np.zeros((self.n, 3)), np.zeros(self.n)
        cols: list[list[np.ndarray]] = [[], [], [], []]
        for p, rows in self.reporting:
            if id(p) not in per_pack:
                raw = np.zeros((len(p), 4))
                p.family.evaluate(p, x, FULL, f, w, NO_FABS, raw)
                per_pack[id(p)] = p.family.report(p, raw)
            for c, arr in zip(cols, per_pack[id(p)]):
                c.append(arr[rows])
        return tuple(np.concatenate(c) if c else np.zeros(0) for c in cols)   # type: ignore[return-value]

    @functools.cached_property
    def labels(self) -> list[str]:
        """A name per reporting goal entry, in goal order (made on demand: nets have many)."""
        return [s for g in self.goals if type(g).reports for s in g.row_labels()]

    @functools.cached_property
    def kinds(self) -> list[str]:
        return [s for g in self.goals if type(g).reports for s in g.row_kinds()]

    def connectivity_key(self) -> tuple:
        """Equal for two systems whose Hessians have the same pattern (so it is found once)."""
        return (self.n, self.pinned.tobytes(),
                tuple((p.family.__qualname__, p.index.shape, p.index.tobytes()) for p in self.packs))


def pack(goals: Sequence[Goal], n: int, x0: np.ndarray) -> System:
    """Pack goals per family; resolve targets from x0; merge exact supports into pins.

    Raises ValueError when a goal refers to a particle that does not exist or two exact
    supports disagree on a target.
    """
    for gi, g in enumerate(goals):
        p = g.particles()
        if len(p) and (p.max() >= n):
            raise ValueError(f"goal {gi} ({g.kind or type(g).__name__.lower()}) refers to particle {int(p.max())}, "
                             f"but there are {n} particles (input 'points')")
    families: dict[type, list[Goal]] = {}
    for g in goals:
        families.setdefault(type(g), []).append(g)
    packs = [fam.pack(batches, x0) for fam, batches in families.items()]
    pinned, pin_target = _merge_pins(packs, n)
    return System(n=n, pinned=pinned, pin_target=pin_target, packs=packs, goals=list(goals),
                  step_limit=_merge_step_limits(packs),
                  length_scale=max((p.family.length_scale(p) for p in packs if len(p)), default=0.0))


def _merge_pins(packs: Sequence[Pack], n: int) -> tuple[np.ndarray, np.ndarray]:
    pinned = np.zeros((n, 3), bool)
    pin_target = np.zeros((n, 3))
    for p in packs:
        if p.pins is None or not len(p.pins.indices):
            continue
        idx, mask, tt = p.pins.indices, p.pins.axes, p.pins.targets
        # all at once, unless a particle is pinned twice here: then row by row, so that the
        # second is compared with the first
        groups = [slice(None)] if len(np.unique(idx)) == len(idx) else [slice(i, i + 1) for i in range(len(idx))]
        for i in groups:
            ii, mm, t = idx[i], mask[i], tt[i]
            prev = pinned[ii] & mm
            clash = prev & ~np.isclose(pin_target[ii], t, rtol=0, atol=1e-12)
            if np.any(clash):
                bad = int(ii[np.flatnonzero(clash.any(1))[0]])
                raise ValueError(f"particle {bad} is held by two exact anchors at different targets")
            rows = np.repeat(ii, 3)
            cols = np.tile(np.arange(3), len(ii))
            sel = mm.reshape(-1)
            pinned[rows[sel], cols[sel]] = True
            pin_target[rows[sel], cols[sel]] = t.reshape(-1)[sel]
    return pinned, pin_target


def _merge_step_limits(packs: Sequence[Pack]) -> tuple[np.ndarray, float] | None:
    limits = [p.step_limit for p in packs if p.step_limit is not None and len(p.step_limit[0])]
    if not limits:
        return None
    return np.concatenate([idx for idx, _ in limits]), min(r for _, r in limits)

