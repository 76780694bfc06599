"""Anchors: hold particles at targets, on all or chosen axes (Kangaroo's Anchor and AnchorXYZ).

Move ``target - x`` on the held axes with weight ``strength`` (N/m for a support spring); energy
``1/2 strength |move|^2``, Hessian ``strength`` on the held diagonal entries.  An infinite
strength is an exact support: the family packs it as *pins*, coordinates the solvers hold on
their targets (Kangaroo keeps them there, Newton eliminates them).  Targets NaN: the particles'
positions when the solve starts.  Soft anchors report the force they exert as reactions.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from flowgraph.node import Input, node

from .. import ports
from ..goal import (CONSTANT, HESSIAN_SIGNATURE, VARYING, Goal, GoalMoves, Kernel, Pack, Pins, freeze, index_array,
                    per_goal, vectors)

__all__ = ["Anchor"]


def _kernel(x, I, P, mode, f, w, fabs, rows):  # noqa: ANN001 - numba kernel, see goal.KERNEL_SIGNATURE
    want_abs = fabs.shape[0] > 0
    energy = 0.0
    for a in range(I.shape[0]):
        p = I[a, 0]
        wa = P[a, 6]
        if mode != VARYING:
            w[p] += wa
        if mode == CONSTANT:
            continue
        for d in range(3):
            if P[a, 3 + d] != 0.0:
                dd = P[a, d] - x[p, d]
                f[p, d] += wa * dd
                energy += 0.5 * wa * dd * dd
                if want_abs:
                    fabs[p, d] += abs(wa * dd)
    return energy, energy


def _hessian(x, I, P, S, B):  # noqa: ANN001 - numba kernel, see goal.HESSIAN_SIGNATURE
    for a in range(I.shape[0]):
        s = S[a, 0]
        for d in range(3):
            if P[a, 3 + d] != 0.0:
                B[s, d, d] += P[a, 6]


class Anchor(Goal):
    """Hold particles at targets: move = target - x on the masked axes (``axes`` (k, 3) or (3,) bool).

    ``strength`` is the weight (N/m); ``inf`` makes an exact support.  Targets NaN: the
    particles' initial positions.  Energy ``0.5 * strength * |move|^2``.
    """

    kernel = Kernel(_kernel)
    hessian = Kernel(_hessian, HESSIAN_SIGNATURE)
    arity, width = 1, 7
    kind = "anchor"

    def __init__(self, indices: Any, targets: Any = None, strength: Any = math.inf, axes: Any = (True, True, True)):
        self.indices = index_array(indices, "indices")
        k = len(self.indices)
        self.targets = vectors(np.full((k, 3), np.nan) if targets is None else targets, "targets", k, allow_nan=True)
        self.strength = per_goal(strength, "strength", k, nonnegative=True, allow_inf=True)
        ax = np.array(axes, dtype=bool)
        if ax.shape == (3,):
            ax = np.broadcast_to(ax, (k, 3))
        if ax.shape != (k, 3):
            raise ValueError(f"input 'axes': expected 3 flags or a ({k}, 3) array, got shape {ax.shape}")
        self.axes = np.ascontiguousarray(ax)
        freeze(self.indices, self.targets, self.strength, self.axes)

    def __len__(self) -> int:
        return len(self.indices)

    def particles(self) -> np.ndarray:
        return self.indices

    def _key(self) -> tuple:
        return (self.indices, self.targets, self.strength, self.axes)

    def resolved_targets(self, x0: np.ndarray) -> np.ndarray:
        return np.where(np.isnan(self.targets), x0[self.indices], self.targets)

    def packed_rows(self, x0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Rows of the soft anchors (exact ones are pins); NaN targets taken from x0."""
        t = self.targets if x0 is None else self.resolved_targets(x0)
        soft = ~np.isinf(self.strength) & (self.strength > 0)
        par = np.column_stack([t[soft], self.axes[soft].astype(float), self.strength[soft]])
        return self.indices[soft].reshape(-1, 1), par

    @classmethod
    def pack(cls, batches: Any, x0: np.ndarray) -> Pack:
        idx, par, pin_i, pin_a, pin_t, spans = [], [], [], [], [], []
        for g in batches:
            i, p = g.packed_rows(x0)
            spans.append((g, sum(len(v) for v in idx), len(i)))
            idx.append(i)
            par.append(p)
            hard = np.isinf(g.strength)
            pin_i.append(g.indices[hard])
            pin_a.append(g.axes[hard])
            pin_t.append(g.resolved_targets(x0)[hard])
        pins = Pins(np.concatenate(pin_i), np.concatenate(pin_a), np.concatenate(pin_t)) if batches else None
        index = np.ascontiguousarray(np.concatenate(idx) if idx else np.zeros((0, 1), np.int64), np.int64)
        params = np.ascontiguousarray(np.concatenate(par) if par else np.zeros((0, 7)), float)
        return Pack(cls, index, params, tuple(spans), pins=pins)

    @classmethod
    def support_forces(cls, pack: Pack, x: np.ndarray, out: np.ndarray) -> None:
        if len(pack):
            p = pack.index[:, 0]
            d = (pack.params[:, :3] - x[p]) * pack.params[:, 3:6]
            np.add.at(out, p, pack.params[:, 6:7] * d)

    def moves(self, x: np.ndarray) -> GoalMoves:
        t = np.where(np.isnan(self.targets), x[self.indices], self.targets)
        return GoalMoves(self.indices, np.where(self.axes, t - x[self.indices], 0.0), self.strength.copy())


@node("goals.anchor", outputs={"goal": ports.GOAL_OUTPUT})
def anchor(indices: Any = Input([], access="list", doc="particles to hold"),
           points: np.ndarray | None = ports.POINTS_INPUT,
           targets: Any = Input(None, access="list", doc="target positions (k x 3); default: the points"),
           strength: float = Input(math.inf, unit="N/m", doc="weight; inf = an exact support (Kangaroo: 10000)")) -> Goal:
    """Hold particles at target positions (Kangaroo's Anchor); infinite strength is an exact support."""
    idx = ports.indices(indices, "indices")
    return Anchor(idx, ports.anchor_targets(idx, points, targets), strength)


@node("goals.anchor_xyz", outputs={"goal": ports.GOAL_OUTPUT})
def anchor_xyz(indices: Any = Input([], access="list", doc="particles to hold"),
               points: np.ndarray | None = ports.POINTS_INPUT,
               targets: Any = Input(None, access="list", doc="target positions (k x 3); default: the points"),
               x: bool = Input(True, doc="hold the x coordinate"),
               y: bool = Input(True, doc="hold the y coordinate"),
               z: bool = Input(True, doc="hold the z coordinate"),
               strength: float = Input(math.inf, unit="N/m", doc="weight; inf = an exact support")) -> Goal:
    """Hold chosen coordinates of particles (Kangaroo's AnchorXYZ): a roller or a sliding support."""
    idx = ports.indices(indices, "indices")
    return Anchor(idx, ports.anchor_targets(idx, points, targets), strength, axes=(x, y, z))
