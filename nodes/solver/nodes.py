"""The relaxation solver node ``solver.relax``: Kangaroo 2's iteration, or an exact Newton static solve.

It is stateful, like Kangaroo's solver component: it keeps its particles (and
velocities) between computes and warm-starts from its last solution whenever
the goals change (a tendon's dL, a load); ``reset`` or a change in the number
of particles restarts it from the input points.  Each compute runs at most
``max_iterations`` iterations and ``time_budget`` seconds; a tick continues
where the previous one stopped, so with a small budget a live graph animates
the way Kangaroo's bouncy solver does, and with none it solves fully every
tick.  While it has not converged the node expires itself every tick.

Two modes on the same goals (see :mod:`flowgraph_nodes.solver.kangaroo` and :mod:`flowgraph_nodes.solver.newton`):

* ``kangaroo``: Kangaroo 2's momentum step with its defaults (damping 0.9,
  kinetic-energy threshold 1e-15), compiled with numba;
* ``static``: Newton's method on the total energy with the sparse Hessian, a
  line search and a Levenberg shift; converged when the force residual and
  the step are both tiny.  For analysis and stiff structures (struts a
  thousand times stiffer than cables) where Kangaroo's averaging crawls.

Outputs per member-like goal (members, cables, bars, tendons) in goal order;
with the goals of one ``goals.from_structure`` they line up with the
structure's members.  Forces are axial, in newtons, tension positive; strains
``(L - L0) / L0``; reactions are the forces the supports (anchors) exert, per
particle (N x 3, zero where nothing is anchored).  Divergence (non-finite
positions, particles running away under an unrestrained load) is an error on
the node, never garbage downstream.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from flowgraph.node import Input, Node, Output, Param

from .errors import DivergenceError
from .goal import Goal, flatten_goals
from .relax import Relaxation, RelaxResult
from ..structure.model import Structure
from .preview import RelaxedView

__all__ = ["Relax"]

DEFAULT_ITERATIONS = {"kangaroo": 100_000, "static": 200}


class _Inputs(Node):
    """The inputs of solver.relax (a base class: its outputs ``points`` and ``structure`` share their names)."""

    points = Input(None, type=np.ndarray, access="list", unit="m", doc="initial positions, N x 3 (or give a structure)")
    structure = Input(None, type=Structure, doc="its positions are the initial points; output with relaxed ones")
    goals = Input([], type=list[Goal], doc="goal batches (merge several wires with goals.merge)")
    reset = Input(False, type=bool, doc="restart from the input points")


class Relax(_Inputs):
    """Relax particles under goals: Kangaroo 2's solver (mode kangaroo) or an exact static Newton solve."""

    type_name = "solver.relax"
    mode = Param("kangaroo", type=str, choices=("kangaroo", "static"),
                 doc="kangaroo: Kangaroo 2's momentum iteration; static: Newton on the energy")
    max_iterations = Param(0, type=int, doc="per compute (0: 100000 for kangaroo, 200 for static)")
    time_budget = Param(0.0, type=float, unit="s", doc="per compute; 0: no limit (solve fully every tick)")
    threshold = Param(1e-15, type=float, doc="kangaroo: converged when the mean squared velocity is below this")
    damping = Param(0.9, type=float, doc="kangaroo: velocity factor when a move opposes the velocity")
    momentum = Param(True, type=bool, doc="kangaroo: keep velocities (off: plain projection steps)")
    tolerance = Param(1e-9, type=float, doc="static: force residual relative to the largest force at a node")
    step_tolerance = Param(1e-10, type=float, doc="static: Newton step relative to the structure's size")

    points = Output(type=np.ndarray, unit="m", doc="relaxed positions, N x 3")  # type: ignore[assignment]
    lengths = Output(type=np.ndarray, unit="m", doc="member lengths, in goal order")
    forces = Output(type=np.ndarray, unit="N", doc="axial forces, tension positive")
    strains = Output(type=np.ndarray, doc="(L - L0) / L0 per member")
    stresses = Output(type=np.ndarray, unit="Pa", doc="force / area (NaN where no area is known)")
    reactions = Output(type=np.ndarray, unit="N", doc="support forces per particle, N x 3")
    energy = Output(type=float, unit="J", doc="total energy (elastic + goals - loads . x)")
    iterations = Output(type=int, doc="iterations since the last reset")
    converged = Output(type=bool, doc="whether the solver has converged")
    residual = Output(type=float, unit="N", doc="largest force imbalance at a free coordinate")
    step = Output(type=float, unit="m", doc="largest coordinate change of the last iteration (Newton step; kangaroo: velocity)")
    table = Output(type=str, doc="members as a text table: label, kind, length, force, strain")
    structure = Output(type=Structure, doc="the input structure with relaxed positions (None without one)")  # type: ignore[assignment]
    view = Output(type=RelaxedView, doc="the relaxed points, members, supports and loads: for previews")

    def setup(self) -> None:
        p = self.params
        if p["mode"] not in DEFAULT_ITERATIONS:
            raise ValueError(f"mode must be 'kangaroo' or 'static', got {p['mode']!r}")
        if p["max_iterations"] < 0 or p["time_budget"] < 0:
            raise ValueError("max_iterations and time_budget must be >= 0")
        if not 0.0 <= p["damping"] <= 1.0:
            raise ValueError(f"damping must be within [0, 1], got {p['damping']}")
        self.solver: Relaxation | None = None
        self.done = False

    def tick(self, dt: float) -> bool:
        # keep animating (expire every tick) until converged
        return self.solver is not None and not self.done

    def compute(self, points: Any, structure: Structure | None, goals: Any, reset: bool) -> dict[str, Any]:
        p = self.params
        if points is not None and not (isinstance(points, (list, tuple)) and len(points) == 0):
            x0 = np.asarray(points, dtype=float)
            if x0.ndim != 2 or x0.shape[1] != 3:
                raise ValueError(f"input 'points': expected an N x 3 array, got shape {x0.shape}")
        elif structure is not None:
            if not isinstance(structure, Structure):
                raise ValueError(f"input 'structure': expected a Structure, got {type(structure).__name__}")
            x0 = np.asarray(structure.positions, dtype=float)
        else:
            raise ValueError("input 'points': give the initial positions (or a 'structure')")
        goal_list = flatten_goals(goals)
        try:
            if self.solver is None or reset or self.solver.n != len(x0):
                self.solver = Relaxation(x0, goal_list, mode=p["mode"], threshold=p["threshold"],
                                         damping=p["damping"], momentum=p["momentum"], rtol=p["tolerance"],
                                         xtol=p["step_tolerance"])
            else:
                self.solver.set_goals(goal_list)
            res = self.solver.run(p["max_iterations"] or DEFAULT_ITERATIONS[p["mode"]], p["time_budget"] or None)
        except DivergenceError:
            self.solver = None            # garbage state: the next try starts again from the inputs
            raise
        self.done = res.converged
        if not res.converged and not p["time_budget"]:
            self.warn(f"not converged after {res.iterations} iterations (residual {res.residual:.3g} N); "
                      "raise max_iterations" + (" or use mode static" if p["mode"] == "kangaroo" else ""))
        relaxed = structure.with_positions(res.points) if structure is not None else None
        return {
            "points": res.points, "lengths": res.lengths, "forces": res.forces, "strains": res.strains,
            "stresses": res.stresses, "reactions": res.reactions, "energy": res.energy,
            "iterations": res.iterations, "converged": res.converged, "residual": res.residual,
            "step": res.step, "table": member_table(res),
            "structure": relaxed,
            "view": RelaxedView(res.points, relaxed, goal_list),
        }


def member_table(res: RelaxResult, limit: int = 200) -> str:
    """A readable table of member results (the first ``limit`` rows)."""
    n = len(res.lengths)
    if not n:
        return "(no members)"
    labels = res.labels
    kinds = res.kinds
    width = max(8, min(28, max(len(s) for s in labels[:limit])))
    lines = [f"{'member':<{width}} {'kind':<8} {'length m':>10} {'force N':>11} {'strain':>10}"]
    for i in range(min(n, limit)):
        lines.append(f"{labels[i]:<{width}} {kinds[i]:<8} {res.lengths[i]:10.5f} {res.forces[i]:11.4f} "
                     f"{res.strains[i]:10.6f}")
    if n > limit:
        lines.append(f"... {n - limit} more")
    return "\n".join(lines)
