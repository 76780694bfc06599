"""Tensegrity topologies: the paper's multi-layer spine and the twisted n-prism (single or stacked).

The spine: what the paper gives, what is derived here, what was corrected
-------------------------------------------------------------------------
**From the paper** (Hsieh and Hou, Table 1, n = 3, m = 3): node names
``A_{i-j}`` and ``B_{i-j}``; four cable groups and their member lists:

* horizontal: A00-A10, A10-A20, A20-A00, B01-B11, B11-B21, B21-B01
* saddle:     A01-B00, B00-A11, A11-B10, B10-A21, A21-B20, B20-A01
* vertical:   A00-A21, A10-A01, A20-A11, B00-B21, B10-B01, B20-B11
* diagonal:   A00-B00, A10-B10, A20-B20, A01-B01, A11-B11, A21-B21

the counts h = 2n, s = 2n(m - 2), v = n(m - 1), d = n(m - 1), "n odd >= 3" and
"m = 3p + 3 layers", and the description: n-gons at both ends, a 2n-gon
("hexagonal plate" for n = 3) in each middle layer, struts not listed.

**Derived** (reading the listing): ``A`` and ``B`` are two twisted n-prisms.
``X_{i-0}`` is the bottom ring of prism X, ``X_{i-1}`` its top ring, i counts
around the axis.  The vertical cables X_{i-0} - X_{(i-1)-1} are each prism's
side cables; the bottom of A and the top of B carry the horizontal n-gons; the
top ring of A and the bottom ring of B lie in the middle layer and are joined
by the saddle zig-zag A_{i-1} - B_{i-0} - A_{(i+1)-1}; the diagonal cables tie
the two prisms' bottom rings (A_{i-0} - B_{i-0}) and top rings (A_{i-1} -
B_{i-1}).  So m layers are m - 1 prisms, stacked so that consecutive prisms
share a layer (not nodes), and the general spine for any m repeats the A-B
pattern between every pair of consecutive prisms (named A, B, C, ..., Z, AA,
AB, ... with names ``<prism><i><j>``; j is always one digit, so ``A100`` is
i = 10, j = 0).  Struts: every node carries exactly one strut (a "class 1"
tensegrity, the paper's "discontinuous set of struts"), X_{i-0} - X_{i-1},
within each prism.  Of the two patterns that give every node one strut
(X_{i-0} - X_{i-1} and X_{i-0} - X_{(i+1)-1}), the first is the one whose
equilibria are super-stable from the default design below (the second is its
mirror image up to the rotation between prisms; it is super-stable for a
different stagger, see the tests).

**Corrected**: for m - 1 prisms there are n(m - 1) vertical cables (as printed)
and n(m - 1) struts, but the diagonals join *every pair* of consecutive prisms
with 2n cables, so d = 2n(m - 2), not n(m - 1): both formulas agree only at
m = 3, the listed case.  h = 2n and s = 2n(m - 2) hold as printed.  Nodes:
2n(m - 1); members: 2n + 2n(m - 2) + n(m - 1) + 2n(m - 2) + n(m - 1).

**Other n and m**: the connectivity is valid for any n >= 3 and m >= 2 (m = 2
is the single prism).  Form-finding (``formfinding.adaptive_force_density``)
from the default design lands on a super-stable equilibrium for every
n = 3..9 (odd *and* even) and m = 2..12 and 30 that the tests cover, so
neither "n odd" nor "m = 3p + 3" is needed for a stable structure: they are
the paper's design choices (``paper_layers: true`` enforces them).

Design geometry
---------------
Prism k's ring j sits at height ``k * (layer_height - overlap) + j *
layer_height``, node i of it at angle ``a_k + 2 pi i / n + j * tau``.
``tau`` is the strut's twist; the prism's *twist* in the usual sense (the
angle from a bottom node to the top node its vertical cable reaches) is
``tau - 360 / n``.  ``a_{k+1} = a_k + tau + stagger * 360 / n`` places the
next prism's bottom ring between the top ring's nodes (stagger 0.5 is
half-way).  With an overlap the saddle 2n-gon zig-zags up and down: a saddle.

The default design is **balanced** (:func:`balanced_design`).  Every such
design's interior is an exact equilibrium of the infinitely long spine, with
one force density per member type (:func:`periodic_cell`).  But a finite
spine is a free body, so the members joining two prisms must carry zero
resultant axial force and torque, and in general they do not: with no
overlap the diagonals pull the prisms together and nothing pushes back.
Such a spine's equilibrium then needs a correction along its whole length:
a waist that pinches (10 % at 30 layers, 30 % at 100), and a Gauss-Newton
that needs hundreds of iterations at 300 layers.  The overlap and stagger
are therefore solved for zero resultant force and torque, at a twist of
90 - 180/n + 60/n degrees (the lone prism's 90 - 180/n plus a margin that
keeps every cable in tension; smaller margins are tried where that has no
solution).  Only the two ends are then out of balance, and form-finding
corrects them locally: 4 iterations at 3, 30 or 300 layers.  For n = 3 the
overlap is 14 % of the layer height.  Give ``overlap`` and ``stagger`` to
override it: that design is form-found too, only not as well.
The generator hands form-finding the interior's force densities
(``meta["force_density_hint"]``).

The twisted n-prism
-------------------
Bottom and top n-gons of horizontal cables, n vertical cables from bottom node
i to top node i - 1, n struts from bottom node i to top node i.  Its
equilibrium twist (bottom node to its vertical cable's top node) is
90 - 180/n degrees and its force densities are horizontal : vertical : strut
= 1 : 2 sin(pi/n) : -2 sin(pi/n) (Zhang and Ohsaki; the tests check both).
``stages: k`` stacks k prisms sharing rings (classic stacked-prism column),
alternating in chirality so the ring cables between stages balance; such
columns are not super-stable (each shared ring adds a mechanism), which the
stability report shows.

Materials default to the paper's Table 2: rubber-thread cables and carbon
fibre tube struts, with typical values (the paper gives no numbers): a 1.5 mm
rubber thread with E = 2 MPa (EA = 3.5 N) and an 8/6 mm carbon tube with
E = 70 GPa (EA = 1.54 MN).
"""
from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

from flowgraph.node import Node, Output, Param

from .model import Structure, material_EA

__all__ = ["spine", "prism", "prism_letter", "CABLE_EA", "STRUT_EA", "SpineNode", "PrismNode"]

CABLE_EA = material_EA(2e6, diameter=1.5e-3)            # rubber thread, 1.5 mm
STRUT_EA = material_EA(70e9, diameter=8e-3, inner_diameter=6e-3)  # carbon fibre tube 8/6 mm

# the design when no balanced one exists (or overlap and stagger are given): close to an equilibrium
DEFAULT_TWIST_EXTRA = 10.0   # degrees added to the lone prism's equilibrium twist
DEFAULT_STAGGER = 0.6


def prism_letter(k: int) -> str:
    """Spreadsheet-style letters: 0 -> A, 25 -> Z, 26 -> AA, 27 -> AB, ...

    >>> [prism_letter(k) for k in (0, 1, 25, 26, 27, 701, 702)]
    ['A', 'B', 'Z', 'AA', 'AB', 'ZZ', 'AAA']
    """
    out = ""
    k += 1
    while k:
        k, r = divmod(k - 1, 26)
        out = chr(65 + r) + out
    return out


def _check_common(n: Any, radius: float, height: float, what: str) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n != int(n):
        raise ValueError(f"n must be a whole number of polygon sides, got {n!r}")
    if n < 3:
        raise ValueError(f"n must be >= 3 (a polygon needs three sides), got {n}")
    if not radius > 0:
        raise ValueError(f"radius must be positive, got {radius}")
    if not height > 0:
        raise ValueError(f"{what} must be positive, got {height}")
    return int(n)


def _cell_matrix(n: int, radius: float, height: float, step: float, tau: float, psi: float) -> np.ndarray:
    """Equilibrium of an infinitely long spine's periodic cell: 6 x 5, force densities -> imbalance.

    The interior of a long spine repeats one cell (prism k = prism 0 turned by
    k psi and raised by k step), so force balance at one bottom-ring and one
    top-ring node is all of its equilibrium.  Columns: vertical, strut,
    saddle, bottom diagonal, top diagonal force densities; rows: the force on
    the bottom node, then on the top node.
    """
    def at(k: int, i: int, top: bool) -> np.ndarray:
        a = k * psi + 2 * np.pi * i / n + (tau if top else 0.0)
        return np.array([radius * np.cos(a), radius * np.sin(a), k * step + (height if top else 0.0)])

    b, t = at(0, 0, False), at(0, 0, True)
    M = np.zeros((6, 5))
    M[:3, 0] = at(0, -1, True) - b
    M[:3, 1] = t - b
    M[:3, 2] = (at(-1, 0, True) - b) + (at(-1, 1, True) - b)
    M[:3, 3] = (at(-1, 0, False) - b) + (at(1, 0, False) - b)
    M[3:, 0] = at(0, 1, False) - t
    M[3:, 1] = b - t
    M[3:, 2] = (at(1, 0, False) - t) + (at(1, -1, False) - t)
    M[3:, 4] = (at(-1, 0, True) - t) + (at(1, 0, True) - t)
    return M


def periodic_cell(n: int, radius: float, height: float, step: float, tau: float, psi: float) -> dict[str, float]:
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
    M = _cell_matrix(n, radius, height, step, tau, psi)
    rest = [0, 1, 3, 4]
    q4, *_ = np.linalg.lstsq(M[:, rest], -M[:, 2], rcond=None)
    q = np.insert(q4, 2, 1.0)
    lo_b, lo_t = np.array([radius, 0.0, 0.0]), np.array([radius * math.cos(tau), radius * math.sin(tau), height])

    def at(k: int, i: int, top: bool) -> np.ndarray:
        a = k * psi + 2 * np.pi * i / n + (tau if top else 0.0)
        return np.array([radius * np.cos(a), radius * np.sin(a), k * step + (height if top else 0.0)])

    # members from prism 0 to prism 1 (one orbit each): two saddles, a bottom and a top diagonal
    crossing = [(lo_t, at(1, 0, False), q[2]), (at(0, 1, True), at(1, 0, False), q[2]),
                (lo_b, at(1, 0, False), q[3]), (lo_t, at(1, 0, True), q[4])]
    force = sum(qq * (b - a) for a, b, qq in crossing)
    torque = sum(qq * np.cross(a, b - a) for a, b, qq in crossing)
    names = ("vertical", "strut", "saddle", "diagonal_bottom", "diagonal_top")
    out: dict[str, float] = dict(zip(names, map(float, q)))
    out["imbalance"] = float(np.abs(M @ q).max() / radius)
    out["axial_force"] = float(n * force[2])
    out["torque"] = float(n * torque[2])
    return out


def balanced_design(n: int, radius: float, layer_height: float, twist: float) -> tuple[float, float] | None:
    """Overlap and stagger for which a long spine's interior carries no force or torque (see periodic_cell).

    Solved with scipy's ``fsolve`` from a few starts; only designs with every
    cable in tension and every strut in compression count; the smallest
    overlap wins.  None when there is none (n >= 7 for most twists).
    """
    from scipy.optimize import fsolve

    tau = math.radians(twist) + 2 * math.pi / n

    def resultants(v: np.ndarray) -> list[float]:
        cell = periodic_cell(n, radius, layer_height, layer_height - v[0], tau, tau + v[1] * 2 * math.pi / n)
        return [cell["axial_force"] / radius, cell["torque"] / radius ** 2]

    best: tuple[float, float] | None = None
    for o0 in (0.02, 0.08, 0.16, 0.3):
        for st0 in (0.3, 0.45, 0.6, 0.75, 0.9):
            sol, _, ok, _ = fsolve(resultants, (o0 * layer_height, st0), full_output=True)
            o, st = float(sol[0]), float(sol[1])
            if ok != 1 or not (0 <= o < 0.5 * layer_height and 0 < st < 1):
                continue
            cell = periodic_cell(n, radius, layer_height, layer_height - o, tau, tau + st * 2 * math.pi / n)
            signs = (cell["vertical"] > 0 and cell["strut"] < 0 and cell["diagonal_bottom"] > 0
                     and cell["diagonal_top"] > 0)
            if signs and cell["imbalance"] < 1e-12 and (best is None or o < best[0]):
                best = (o, st)
    return best


def spine(n: int = 3, m: int = 3, *, radius: float = 0.05, layer_height: float = 0.05,
          overlap: float | None = None, twist: float | None = None, stagger: float | None = None,
          cable_EA: float = CABLE_EA, strut_EA: float = STRUT_EA, paper_layers: bool = False) -> Structure:
    """The paper's multi-layer tensegrity spine: n-fold, m layers (m - 1 prisms).

    Lengths in metres, twist in degrees, EA in newtons.  By default the
    twist is 90 - 180/n + 60/n degrees and the overlap and stagger are those
    of :func:`balanced_design` (see the module docstring).
    ``paper_layers`` enforces the paper's rule m = 3p + 3 and n odd.

    >>> s = spine(3, 3)
    >>> s.counts()
    {'nodes': 12, 'members': 30, 'horizontal': 6, 'saddle': 6, 'vertical': 6, 'diagonal': 6, 'strut': 6}
    """
    n = _check_common(n, radius, layer_height, "layer_height")
    if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or m != int(m):
        raise ValueError(f"m must be a whole number of layers, got {m!r}")
    m = int(m)
    if m < 2:
        raise ValueError(f"m must be >= 2 layers (2 is a single prism), got {m}")
    if paper_layers:
        if m % 3 or m < 3:
            raise ValueError(f"m = {m} is not allowed by the paper (m = 3p + 3: 3, 6, 9, ...); "
                             "set paper_layers: false for any m >= 2")
        if n % 2 == 0:
            raise ValueError(f"n = {n} is not allowed by the paper (n odd >= 3); set paper_layers: false")
    if overlap is not None and not 0 <= overlap < layer_height:
        raise ValueError(f"overlap must be in [0, layer_height) = [0, {layer_height}), got {overlap}")
    if stagger is not None and not 0 < stagger < 1:
        raise ValueError(f"stagger must be in (0, 1) (a fraction of 360/n), got {stagger}")
    if cable_EA <= 0 or strut_EA <= 0:
        raise ValueError(f"EA must be positive, got cable_EA={cable_EA}, strut_EA={strut_EA}")
    twist, overlap, stagger, balanced = _design(n, radius, layer_height, twist, overlap, stagger)
    tau = math.radians(twist) + 2 * math.pi / n   # strut twist: bottom i -> top i
    prisms = m - 1
    letters = [prism_letter(k) for k in range(prisms)]

    # node (k, i, j) -> index k*2n + j*n + i
    k_, j_, i_ = np.meshgrid(np.arange(prisms), np.arange(2), np.arange(n), indexing="ij")
    k_, j_, i_ = k_.ravel(), j_.ravel(), i_.ravel()
    alpha = np.arange(prisms) * (tau + stagger * 2 * math.pi / n)
    ang = alpha[k_] + 2 * math.pi * i_ / n + j_ * tau
    z = k_ * (layer_height - overlap) + j_ * layer_height
    positions = np.stack([radius * np.cos(ang), radius * np.sin(ang), z], axis=1)
    names = [f"{letters[k]}{i}{j}" for k, i, j in zip(k_, i_, j_)]

    def node(k: int, i: Any, j: int) -> Any:
        return k * 2 * n + j * n + np.asarray(i) % n

    i = np.arange(n)
    members: list[np.ndarray] = []
    groups: list[str] = []
    classes: list[str] = []

    def add(a: Any, b: Any, group: str, cls: str) -> None:
        pairs = np.stack(np.broadcast_arrays(a, b), axis=1).reshape(-1, 2)
        members.append(pairs)
        groups.extend([group] * len(pairs))
        classes.extend([cls] * len(pairs))

    # Member classes are the orbits of the n-fold rotation about the axis; form-finding gives each
    # one force density.  The design also has a half-turn symmetry swapping its two ends, but
    # imposing it on the force densities leaves fewer super-stable equilibria near the design
    # (n = 5, m = 3 collapses, for one), so the two ends may differ.
    last = prisms - 1
    add(node(0, i, 0), node(0, i + 1, 0), "horizontal", "horizontal:bottom")
    add(node(last, i, 1), node(last, i + 1, 1), "horizontal", "horizontal:top")
    for k in range(prisms - 1):   # middle layer k + 1: zig-zag A_{i-1} - B_{i-0} - A_{(i+1)-1}
        zig = np.stack([np.stack([node(k, i, 1), node(k + 1, i, 0)], 1),
                        np.stack([node(k + 1, i, 0), node(k, i + 1, 1)], 1)], 1).reshape(-1, 2)
        add(zig[:, 0], zig[:, 1], "saddle", f"saddle:{k + 1}")
    for k in range(prisms):
        add(node(k, i, 0), node(k, i - 1, 1), "vertical", f"vertical:{letters[k]}")
    for k in range(prisms - 1):
        pair = letters[k] + letters[k + 1]
        add(node(k, i, 0), node(k + 1, i, 0), "diagonal", f"diagonal:{pair}:bottom")
        add(node(k, i, 1), node(k + 1, i, 1), "diagonal", f"diagonal:{pair}:top")
    for k in range(prisms):
        add(node(k, i, 0), node(k, i, 1), "strut", f"strut:{letters[k]}")

    mem = np.concatenate(members)
    kinds = ["strut" if g == "strut" else "cable" for g in groups]
    ea = np.where(np.array(kinds) == "strut", strut_EA, cable_EA)
    # the force densities that hold the design's interior in equilibrium start form-finding, so
    # only the ends need correcting (locally, when the design is balanced)
    cell = periodic_cell(n, radius, layer_height, layer_height - overlap, tau, tau + stagger * 2 * math.pi / n)
    hint: dict[str, float] = {}
    if cell["imbalance"] < 1e-9:
        for c, g in zip(classes, groups):
            if g == "diagonal":
                hint[c] = cell["diagonal_" + c.rsplit(":", 1)[1]]
            elif g != "horizontal":
                hint[c] = cell[g]
    fixed = np.zeros(len(positions), bool)
    fixed[node(0, i, 0)] = True
    plates = [("base", tuple(int(x) for x in node(0, i, 0)))]
    for k in range(prisms - 1):
        ring = np.stack([node(k, i, 1), node(k + 1, i, 0)], 1).ravel()
        plates.append((f"layer {k + 1}", tuple(int(x) for x in ring)))
    plates.append(("top", tuple(int(x) for x in node(last, i, 1))))
    rotate = (k_ * 2 * n + j_ * n + (i_ + 1) % n).tolist()     # node map of one 360/n rotation
    meta = dict(generator="tensegrity.spine", cyclic_symmetry={"order": n, "node_map": rotate}, n=n, m=m, radius=radius, layer_height=layer_height,
                overlap=overlap, twist=twist, stagger=stagger, balanced=balanced, prisms=prisms,
                force_density_hint=hint,
                end_plate=[names[x] for x in node(last, i, 1)], base_plate=[names[x] for x in node(0, i, 0)])
    return Structure(positions=positions, members=mem, names=names, kinds=kinds, groups=groups, classes=classes,
                     EA=ea, fixed=fixed, plates=plates, meta=meta)


@functools.lru_cache(maxsize=256)
def _balanced_cached(n: int, radius: float, layer_height: float, twist: float) -> tuple[float, float] | None:
    return balanced_design(n, radius, layer_height, twist)


def _design(n: int, radius: float, layer_height: float, twist: float | None, overlap: float | None,
            stagger: float | None) -> tuple[float, float, float, bool]:
    """Fill in the defaults: (twist, overlap, stagger, balanced)."""
    if overlap is not None and stagger is not None:
        tw = 90.0 - 180.0 / n + DEFAULT_TWIST_EXTRA if twist is None else float(twist)
        return tw, float(overlap), float(stagger), False
    # the default twist, or the given one; without a balanced design at the default, smaller extras
    extras = [60.0 / n - d for d in range(0, int(60.0 / n))] if twist is None else [float(twist) - 90 + 180.0 / n]
    for extra in extras:
        tw = 90.0 - 180.0 / n + extra
        found = _balanced_cached(n, radius, layer_height, tw)
        if found is not None:
            o, st = found
            if overlap is None and stagger is None:
                return tw, o, st, True
            break
    tw = 90.0 - 180.0 / n + (DEFAULT_TWIST_EXTRA if twist is None else float(twist) - 90 + 180.0 / n)
    return (tw, 0.0 if overlap is None else float(overlap), DEFAULT_STAGGER if stagger is None else float(stagger),
            False)


def prism(n: int = 3, stages: int = 1, *, radius: float = 0.05, height: float = 0.08, twist: float | None = None,
          alternate: bool = True, cable_EA: float = CABLE_EA, strut_EA: float = STRUT_EA) -> Structure:
    """A twisted n-prism (``stages`` = 1) or a column of prisms sharing rings.

    ``twist`` (degrees, default the equilibrium 90 - 180/n) is the angle from a
    bottom node to the top node its vertical cable reaches.  With ``alternate``
    consecutive stages have opposite chirality.

    >>> prism(3).counts()
    {'nodes': 6, 'members': 12, 'horizontal': 6, 'vertical': 3, 'strut': 3}
    """
    n = _check_common(n, radius, height, "height")
    if isinstance(stages, bool) or not isinstance(stages, (int, np.integer)) or stages < 1:
        raise ValueError(f"stages must be a whole number >= 1, got {stages!r}")
    if cable_EA <= 0 or strut_EA <= 0:
        raise ValueError(f"EA must be positive, got cable_EA={cable_EA}, strut_EA={strut_EA}")
    stages = int(stages)
    twist = 90.0 - 180.0 / n if twist is None else float(twist)
    tau = math.radians(twist) + 2 * math.pi / n
    hand = np.array([(-1.0 if alternate and s % 2 else 1.0) for s in range(stages)])
    ring_angle = np.concatenate([[0.0], np.cumsum(hand * tau)])
    i = np.arange(n)
    rings = np.arange(stages + 1)
    ang = ring_angle[:, None] + 2 * math.pi * i[None, :] / n
    positions = np.stack([radius * np.cos(ang), radius * np.sin(ang),
                          np.broadcast_to(rings[:, None] * height, ang.shape)], axis=-1).reshape(-1, 3)
    # a lone prism is named like one prism of the spine; a column by ring and position
    names = [f"A{i}{j}" if stages == 1 else f"R{j}.{i}" for j in rings for i in range(n)]
    members, groups, classes = [], [], []

    def add(a: Any, b: Any, group: str, cls: str) -> None:
        members.append(np.stack([a, b], 1))
        groups.extend([group] * n)
        classes.extend([cls] * n)

    for j in rings:
        # a lone prism's half-turn symmetry swaps its two rings: one class
        label = "horizontal" if stages == 1 else f"horizontal:{j}"
        add(j * n + i, j * n + (i + 1) % n, "horizontal", label)
    for s in range(stages):
        h = int(hand[s])
        add(s * n + i, (s + 1) * n + (i - h) % n, "vertical", f"vertical:{s}")
    for s in range(stages):
        add(s * n + i, (s + 1) * n + i, "strut", f"strut:{s}")
    mem = np.concatenate(members)
    kinds = ["strut" if g == "strut" else "cable" for g in groups]
    ea = np.where(np.array(kinds) == "strut", strut_EA, cable_EA)
    fixed = np.zeros(len(positions), bool)
    fixed[:n] = True
    plates = [("base", tuple(range(n))), ("top", tuple(range(stages * n, (stages + 1) * n)))]
    rotate = [j * n + (i + 1) % n for j in rings for i in range(n)]
    meta = dict(generator="tensegrity.prism", cyclic_symmetry={"order": n, "node_map": rotate}, n=n, stages=stages, radius=radius, height=height, twist=twist,
                alternate=alternate, end_plate=[names[x] for x in range(stages * n, (stages + 1) * n)],
                base_plate=[names[x] for x in range(n)])
    return Structure(positions=positions, members=mem, names=names, kinds=kinds, groups=groups, classes=classes,
                     EA=ea, fixed=fixed, plates=plates, meta=meta)


def _number(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} must be a number or 'auto', got {value!r}")
    return float(value)


class _Generator(Node):
    """A node that builds its structure once, from its params (so bad params fail at load)."""

    built: Structure

    def compute(self) -> dict[str, Any]:
        return {"structure": self.built, "counts": self.built.counts()}


class SpineNode(_Generator):
    """The paper's multi-layer tensegrity spine (design geometry; form-find it for equilibrium)."""

    type_name = "tensegrity.spine"
    n = Param(3, type=int, doc="polygon sides (the paper: odd, >= 3; any n >= 3 is accepted)")
    m = Param(3, type=int, doc="layers: m - 1 stacked prisms (the paper: 3, 6, 9, ...; any m >= 2)")
    radius = Param(0.05, type=float, unit="m", doc="ring radius")
    layer_height = Param(0.05, type=float, unit="m", doc="height of each prism")
    overlap = Param("auto", doc="m: how far each prism's bottom ring sits below the previous top ring "
                                "('auto': the balanced design)")
    twist = Param(0.0, type=float, unit="deg", doc="design twist of each prism (0: 90 - 180/n + 60/n)")
    stagger = Param("auto", doc="rotation between consecutive prisms, in units of 360/n ('auto': balanced)")
    cable_EA = Param(CABLE_EA, type=float, unit="N", doc="axial stiffness of the cables")
    strut_EA = Param(STRUT_EA, type=float, unit="N", doc="axial stiffness of the struts")
    paper_layers = Param(False, type=bool, doc="enforce the paper's rules: m = 3p + 3 and n odd")
    structure = Output(type=Structure, doc="the spine")
    counts = Output(type=dict, doc="nodes, members and members per group")

    def setup(self) -> None:
        p = self.params
        # built once: the params are the only inputs, so errors show at load time
        auto = {k: None if p[k] == "auto" else _number(p[k], k) for k in ("overlap", "stagger")}
        self.built = spine(p["n"], p["m"], radius=p["radius"], layer_height=p["layer_height"], overlap=auto["overlap"],
                           twist=p["twist"] or None, stagger=auto["stagger"], cable_EA=p["cable_EA"],
                           strut_EA=p["strut_EA"], paper_layers=p["paper_layers"])


class PrismNode(_Generator):
    """A twisted tensegrity n-prism, or a column of ``stages`` prisms sharing rings."""

    type_name = "tensegrity.prism"
    n = Param(3, type=int, doc="polygon sides, >= 3")
    stages = Param(1, type=int, doc="number of stacked prisms")
    radius = Param(0.05, type=float, unit="m", doc="ring radius")
    height = Param(0.08, type=float, unit="m", doc="height of each prism")
    twist = Param(0.0, type=float, unit="deg", doc="design twist (0: the equilibrium 90 - 180/n)")
    alternate = Param(True, type=bool, doc="alternate chirality between stages")
    cable_EA = Param(CABLE_EA, type=float, unit="N", doc="axial stiffness of the cables")
    strut_EA = Param(STRUT_EA, type=float, unit="N", doc="axial stiffness of the struts")
    structure = Output(type=Structure, doc="the prism or column")
    counts = Output(type=dict, doc="nodes, members and members per group")

    def setup(self) -> None:
        p = self.params
        self.built = prism(p["n"], p["stages"], radius=p["radius"], height=p["height"], twist=p["twist"] or None,
                           alternate=p["alternate"], cable_EA=p["cable_EA"], strut_EA=p["strut_EA"])
