"""The spine's design geometry: ring angles, the periodic cell, and the balanced overlap and stagger.

Design.  A :class:`Layout` is one spine design, everything the geometry
needs: ring j of prism k has its node i at angle ``k psi + 2 pi i / n + j
top`` and height ``k (layer_height - overlap) + j layer_height``.  For the
strut pattern ``same`` (struts X_{i-0} - X_{i-1}) ``top`` is the strut's
twist tau = twist + 360/n and ``psi = tau + stagger 360/n``.  The pattern
``next`` (struts X_{i-0} - X_{(i+1)-1}) is laid out as the mirror image of
that design (``top = -(tau + 360/n)``, ``psi = -(tau + stagger 360/n)``):
every strut then turns by -tau, so for n = 3, where the mirror image of the
``same`` spine *is* the ``next`` spine, the two designs (and their
equilibria) are exact mirror images; for n > 3 the vertical cable of a
``next`` prism ends two nodes away from the strut's top instead of one.

:func:`periodic_cell` is the equilibrium of the infinitely long spine's
repeating cell: the force densities that hold the interior in equilibrium,
and the resultant force and torque that the members joining two prisms
carry.  :func:`balanced_design` solves the overlap and stagger for zero
resultants (scipy's ``fsolve`` from 20 starts, each at most ``MAX_FEV``
evaluations), and :func:`default_layout` fills in a design's defaults: the
twist 90 - 180/n + 60/n degrees and the balanced overlap and stagger, with
smaller twist margins tried where that has no solution (at most 60/n of
them; ``next`` designs try the default twist only), else the unbalanced
fallback.  All of it is bounded: it returns a
layout or a fallback, never loops.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace

import numpy as np

__all__ = ["STRUT_PATTERNS", "Layout", "periodic_cell", "balanced_design", "default_layout",
           "DEFAULT_TWIST_EXTRA", "DEFAULT_STAGGER"]

STRUT_PATTERNS = ("same", "next")
# the design when no balanced one exists (or overlap and stagger are given): close to an equilibrium
DEFAULT_TWIST_EXTRA = 10.0   # degrees added to the lone prism's equilibrium twist
DEFAULT_STAGGER = 0.6
#: function evaluations per fsolve start in the balanced-design search
MAX_FEV = 200


@dataclass(frozen=True)
class Layout:
    """One spine design (see the module docstring); lengths in metres, twist in degrees."""

    n: int
    radius: float
    layer_height: float
    overlap: float
    twist: float
    stagger: float
    struts: str = "same"
    balanced: bool = False

    @property
    def tau(self) -> float:
        """The strut's twist (radians), from its bottom node to its top node."""
        return math.radians(self.twist) + 2 * math.pi / self.n

    @property
    def top(self) -> float:
        """Angle of a prism's top ring (node 0) from its bottom ring (node 0)."""
        return self.tau if self.struts == "same" else -(self.tau + 2 * math.pi / self.n)

    @property
    def psi(self) -> float:
        """Rotation from one prism to the next."""
        turn = self.tau + self.stagger * 2 * math.pi / self.n
        return turn if self.struts == "same" else -turn

    @property
    def strut_offset(self) -> int:
        """Index offset from a strut's bottom node to its top node."""
        return 0 if self.struts == "same" else 1

    @property
    def step(self) -> float:
        return self.layer_height - self.overlap

    def at(self, k: int, i: int, top: bool) -> np.ndarray:
        """Position of node i of prism k's bottom (top = False) or top ring."""
        a = k * self.psi + 2 * math.pi * i / self.n + (self.top if top else 0.0)
        return np.array([self.radius * math.cos(a), self.radius * math.sin(a),
                         k * self.step + (self.layer_height if top else 0.0)])


def _points(lay: Layout, spec: np.ndarray) -> np.ndarray:
    """Positions (len(spec), 3) of the nodes ``spec`` names as rows (prism k, node i, top ring 0/1)."""
    k, i, top = spec[:, 0], spec[:, 1], spec[:, 2]
    a = k * lay.psi + 2 * math.pi * i / lay.n + top * lay.top
    return np.stack([lay.radius * np.cos(a), lay.radius * np.sin(a), k * lay.step + top * lay.layer_height], 1)


def _cell_points(lay: Layout) -> np.ndarray:
    """The 13 nodes the periodic cell's equations touch (rows: see the names in ``_cell_matrix``)."""
    s = lay.strut_offset
    spec = np.array([(0, 0, 0), (0, 0, 1), (0, -1, 1), (0, s, 1), (-1, 0, 1), (-1, 1, 1), (-1, 0, 0),
                     (1, 0, 0), (0, 1, 0), (0, -s, 0), (1, -1, 0), (1, 0, 1), (0, 1, 1)], float)
    return _points(lay, spec)


def _cell_matrix(lay: Layout, P: np.ndarray | None = None) -> np.ndarray:
    """Equilibrium of an infinitely long spine's periodic cell: 6 x 5, force densities -> imbalance.

    The interior of a long spine repeats one cell (prism k = prism 0 turned by
    k psi and raised by k step), so force balance at one bottom-ring and one
    top-ring node is all of its equilibrium.  Columns: vertical, strut,
    saddle, bottom diagonal, top diagonal force densities; rows: the force on
    the bottom node, then on the top node.
    """
    b, t, t_prev, t_strut, tb_0, tb_1, bb_0, ba_0, b_next, b_strut, ba_prev, ta_0, _ = \
        _cell_points(lay) if P is None else P
    M = np.zeros((6, 5))
    M[:3, 0] = t_prev - b                              # vertical: bottom 0 -> top -1
    M[:3, 1] = t_strut - b                             # strut: bottom 0 -> top (0 or 1)
    M[:3, 2] = (tb_0 - b) + (tb_1 - b)                 # saddles to the prism below's top ring
    M[:3, 3] = (bb_0 - b) + (ba_0 - b)                 # bottom diagonals, prisms below and above
    M[3:, 0] = b_next - t                              # vertical: top 0 -> bottom 1
    M[3:, 1] = b_strut - t                             # strut: top 0 -> bottom (0 or -1)
    M[3:, 2] = (ba_0 - t) + (ba_prev - t)              # saddles to the prism above's bottom ring
    M[3:, 4] = (tb_0 - t) + (ta_0 - t)                 # top diagonals, prisms below and above
    return M


def periodic_cell(lay: Layout) -> dict[str, float]:
    """The force densities that hold a long spine's interior in equilibrium, and what they carry.

    Returns the five force densities (saddle = 1), the relative imbalance
    left (0 when the design's interior is an exact equilibrium, as it is for
    the spine's designs) and the resultant axial force and torque that the
    members joining two consecutive prisms carry through a cross-section.  A
    finite spine is a free body: every cross-section must carry zero force and
    torque, so only a design whose interior carries none can keep its
    interior uniform; any other needs a correction spread over its whole
    length (the slow, pinched equilibria of long spines).
    """
    P = _cell_points(lay)
    M = _cell_matrix(lay, P)
    rest = [0, 1, 3, 4]
    q4, *_ = np.linalg.lstsq(M[:, rest], -M[:, 2], rcond=None)
    q = np.insert(q4, 2, 1.0)
    # members from prism 0 to prism 1 (one orbit each): two saddles, a bottom and a top diagonal
    b, t, ba_0, ta_0, t_1 = P[0], P[1], P[7], P[11], P[12]
    start = np.array([t, t_1, b, t])
    end = np.array([ba_0, ba_0, ba_0, ta_0])
    qq = np.array([q[2], q[2], q[3], q[4]])
    force = qq @ (end - start)
    torque = qq @ (start[:, 0] * end[:, 1] - start[:, 1] * end[:, 0])      # about z: (a x (b - a))_z
    names = ("vertical", "strut", "saddle", "diagonal_bottom", "diagonal_top")
    out: dict[str, float] = dict(zip(names, map(float, q)))
    out["imbalance"] = float(np.abs(M @ q).max() / lay.radius)
    out["axial_force"] = float(lay.n * force[2])
    out["torque"] = float(lay.n * torque)
    return out


def balanced_design(n: int, radius: float, layer_height: float, twist: float,
                    struts: str = "same") -> tuple[float, float] | None:
    """Overlap and stagger for which a long spine's interior carries no force or torque (see periodic_cell).

    Solved with scipy's ``fsolve`` from a few starts (each at most
    ``MAX_FEV`` evaluations); only designs with every cable in tension and
    every strut in compression count; the smallest overlap wins.  None when
    there is none (n >= 7 for most twists).
    """
    from scipy.optimize import fsolve

    base = Layout(n, radius, layer_height, 0.0, twist, 0.5, struts)

    def resultants(v: np.ndarray) -> list[float]:
        cell = periodic_cell(replace(base, overlap=float(v[0]), stagger=float(v[1])))
        return [cell["axial_force"] / radius, cell["torque"] / radius ** 2]

    best: tuple[float, float] | None = None
    for o0 in (0.02, 0.08, 0.16, 0.3):
        for st0 in (0.3, 0.45, 0.6, 0.75, 0.9):
            sol, _, ok, _ = fsolve(resultants, (o0 * layer_height, st0), full_output=True, maxfev=MAX_FEV)
            o, st = float(sol[0]), float(sol[1])
            if ok != 1 or not (0 <= o < 0.5 * layer_height and 0 < st < 1):
                continue
            cell = periodic_cell(replace(base, overlap=o, stagger=st))
            signs = (cell["vertical"] > 0 and cell["strut"] < 0 and cell["diagonal_bottom"] > 0
                     and cell["diagonal_top"] > 0)
            if signs and cell["imbalance"] < 1e-12 and (best is None or o < best[0]):
                best = (o, st)
    return best


@functools.lru_cache(maxsize=256)
def _balanced_cached(n: int, radius: float, layer_height: float, twist: float,
                     struts: str) -> tuple[float, float] | None:
    return balanced_design(n, radius, layer_height, twist, struts)


def default_layout(n: int, radius: float, layer_height: float, twist: float | None, overlap: float | None,
                   stagger: float | None, struts: str = "same") -> Layout:
    """The design with its defaults filled in (see the module docstring)."""
    lone = 90.0 - 180.0 / n            # the lone prism's equilibrium twist
    if overlap is not None and stagger is not None:
        tw = lone + DEFAULT_TWIST_EXTRA if twist is None else float(twist)
        return Layout(n, radius, layer_height, float(overlap), tw, float(stagger), struts)
    # the default twist, or the given one; without a balanced design at the default, smaller extras
    extras = [60.0 / n - d for d in range(0, int(60.0 / n))] if twist is None else [float(twist) - lone]
    if struts == "next":
        # the default twist only: for n = 3 it is the mirror image of the same design's; for n = 4, 5, 6
        # no balanced next design exists at any twist from -85 to 85 degrees (a scan in steps of 5)
        extras = extras[:1]
    for extra in extras:
        found = _balanced_cached(n, radius, layer_height, lone + extra, struts)
        if found is not None:
            if overlap is None and stagger is None:
                return Layout(n, radius, layer_height, found[0], lone + extra, found[1], struts, balanced=True)
            break
    tw = lone + (DEFAULT_TWIST_EXTRA if twist is None else float(twist) - lone)
    return Layout(n, radius, layer_height, 0.0 if overlap is None else float(overlap), tw,
                  DEFAULT_STAGGER if stagger is None else float(stagger), struts)
