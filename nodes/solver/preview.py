"""What a relaxation looks like, for viewers: :class:`RelaxedView` (``solver.relax``'s ``view``).

The relaxed points; the structure's members where the relaxation put them, coloured by strain (when
the relaxation was given a structure; else the member goals' pairs, by their own rest lengths);
supports (anchors) as fixed nodes; loads as segments from
their node along the force, scaled so that the largest is a fifth of the structure's size.
``flowgraph studio`` draws it; nothing here depends on the studio.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from ..structure.model import Structure

__all__ = ["RelaxedView"]


@dataclass(frozen=True, eq=False)
class RelaxedView:
    """The relaxed points, the structure at them (or None) and the goals; compared by identity."""

    points: np.ndarray
    structure: Structure | None
    goals: Sequence[Any]

    def flowgraph_preview(self) -> dict[str, Any]:
        x = np.asarray(self.points, float)
        if self.structure is not None:
            geom = self.structure.with_positions(x).flowgraph_preview()
        else:
            geom = {"points": x.tolist(), "segments": [], "fixed": [], "plates": [], "rays": [], "meshes": [],
                    "value_name": None, "units": ""}
        fixed = set(geom["fixed"])
        at, force = [], []
        members = self.structure is None       # without a structure, the member goals draw the members
        for goal in self.goals:
            kind = getattr(goal, "kind", "")
            pairs = getattr(goal, "pairs", None)
            if members and pairs is not None:
                # a member goal's own strain against its rest length, where that is known
                p = np.asarray(pairs, np.int64).reshape(-1, 2)
                rest = np.asarray(getattr(goal, "rest", np.full(len(p), np.nan)), float).reshape(-1)
                length = np.linalg.norm(x[p[:, 1]] - x[p[:, 0]], axis=1)
                strain = length / rest - 1.0 if len(rest) == len(p) else np.full(len(p), np.nan)
                geom["segments"] += [{"a": a, "b": b, "kind": "strut" if kind in ("bar", "strut") else kind,
                                      "value": float(v) if np.isfinite(v) else None}
                                     for (a, b), v in zip(p.tolist(), strain.tolist())]
                if any(np.isfinite(strain)):
                    geom["value_name"] = "strain"
            if kind == "anchor":
                fixed.update(int(i) for i in np.asarray(goal.indices).tolist())
            elif kind == "load":
                at.append(np.asarray(goal.indices, np.int64))
                force.append(np.asarray(goal.force, float).reshape(-1, 3))
        geom["fixed"] = sorted(fixed)
        loads: list[dict[str, list[float]]] = []
        if at:
            idx, f = np.concatenate(at), np.concatenate(force)
            size = float(np.ptp(x, axis=0).max()) if len(x) > 1 else 1.0
            biggest = float(np.linalg.norm(f, axis=1).max())
            scale = 0.2 * (size or 1.0) / biggest if biggest > 0 else 0.0
            start = x[idx]
            loads = [{"from": a, "to": b} for a, b in zip(start.tolist(), (start + scale * f).tolist())]
        geom["loads"] = loads
        return geom
