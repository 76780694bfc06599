"""Tensegrity topologies: the paper's multi-layer spine and the twisted n-prism (single or stacked).

Design: :func:`spine` and :func:`prism` are pure functions from parameters
to a :class:`~.model.Structure` (the ``tensegrity.*`` nodes in :mod:`.nodes`
call them once, at load).  :func:`spine` runs named steps: check the
parameters, fill in the design (:mod:`.spine_design`: ring angles and the
balanced overlap and stagger), place the nodes, add the members group by
group, and attach the interior's force densities, the plates and the
symmetry that form-finding uses.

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
within each prism (``struts: same``, the default).  The other pattern that
gives every node one strut, X_{i-0} - X_{(i+1)-1}, is ``struts: next``; its
design is laid out as the mirror image of the ``same`` design
(:mod:`.spine_design`).  For n = 3 the ``next`` spine *is* the mirror image
of the ``same`` one, and its equilibria are the mirror images, super-stable
alike (the tests check both).  For n > 3 it is a different tensegrity (each
prism's vertical cable ends two nodes from its strut's top); where
form-finding finds no valid tensegrity near its design it says so.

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
layer_height``, node i of it at angle ``a_k + 2 pi i / n + j * tau``
(``struts: same``).  ``tau`` is the strut's twist; the prism's *twist* in the
usual sense (the angle from a bottom node to the top node its vertical cable
reaches) is ``tau - 360 / n``.  ``a_{k+1} = a_k + tau + stagger * 360 / n``
places the next prism's bottom ring between the top ring's nodes (stagger
0.5 is half-way).  With an overlap the saddle 2n-gon zig-zags up and down: a
saddle.  ``struts: next`` lays the same parameters out as the mirror image
(every angle negated, each ring renumbered so that i still counts
anticlockwise), so its struts turn by -tau.

The default design is **balanced** (:func:`.spine_design.balanced_design`).
Every such design's interior is an exact equilibrium of the infinitely long
spine, with one force density per member type
(:func:`.spine_design.periodic_cell`).  But a finite spine is a free body, so the members joining two prisms must carry zero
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
alternating in chirality.  With one force density per class the
self-equilibrium nearest such a column has members of the wrong sign (for
n = 3 the last stage's ring, vertical cables and struts), so
``formfinding.adaptive_force_density`` reports that it has no valid
tensegrity there (``formfinding.force_density`` takes any force densities).

Materials default to the paper's Table 2: rubber-thread cables and carbon
fibre tube struts, with typical values (the paper gives no numbers): a 1.5 mm
rubber thread with E = 2 MPa (EA = 3.5 N) and an 8/6 mm carbon tube with
E = 70 GPa (EA = 1.54 MN).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from .model import Structure, material_EA
from .spine_design import STRUT_PATTERNS, Layout, balanced_design, default_layout, periodic_cell

__all__ = ["spine", "prism", "prism_letter", "CABLE_EA", "STRUT_EA", "STRUT_PATTERNS", "balanced_design",
           "periodic_cell"]

CABLE_EA = material_EA(2e6, diameter=1.5e-3)            # rubber thread, 1.5 mm
STRUT_EA = material_EA(70e9, diameter=8e-3, inner_diameter=6e-3)  # carbon fibre tube 8/6 mm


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


def spine(n: int = 3, m: int = 3, *, radius: float = 0.05, layer_height: float = 0.05,
          overlap: float | None = None, twist: float | None = None, stagger: float | None = None,
          cable_EA: float = CABLE_EA, strut_EA: float = STRUT_EA, paper_layers: bool = False,
          struts: str = "same") -> Structure:
    """The paper's multi-layer tensegrity spine: n-fold, m layers (m - 1 prisms).

    Lengths in metres, twist in degrees, EA in newtons.  By default the
    twist is 90 - 180/n + 60/n degrees and the overlap and stagger are those
    of :func:`.spine_design.balanced_design` (see the module docstring).
    ``paper_layers`` enforces the paper's rule m = 3p + 3 and n odd.
    ``struts`` picks the strut pattern: ``same`` (X_{i-0} - X_{i-1}, the
    default) or ``next`` (X_{i-0} - X_{(i+1)-1}, laid out as the mirror image).

    >>> s = spine(3, 3)
    >>> s.counts()
    {'nodes': 12, 'members': 30, 'horizontal': 6, 'saddle': 6, 'vertical': 6, 'diagonal': 6, 'strut': 6}
    >>> [name for name, g in zip(spine(3, 2, struts="next").member_names(), spine(3, 2).groups) if g == "strut"]
    ['A00-A11', 'A10-A21', 'A20-A01']
    """
    n, m = _check_spine(n, m, radius, layer_height, overlap, stagger, cable_EA, strut_EA, paper_layers, struts)
    lay = default_layout(n, radius, layer_height, twist, overlap, stagger, struts)
    prisms = m - 1
    letters = [prism_letter(k) for k in range(prisms)]
    positions, names = _spine_nodes(lay, prisms, letters)
    members, groups, classes = _spine_members(n, prisms, letters, lay.strut_offset)
    kinds = ["strut" if g == "strut" else "cable" for g in groups]
    ea = np.where(np.array(kinds) == "strut", strut_EA, cable_EA)
    i = np.arange(n)
    fixed = np.zeros(len(positions), bool)
    fixed[_node(n, 0, i, 0)] = True
    k_, j_, i_ = (a.ravel() for a in np.meshgrid(np.arange(prisms), np.arange(2), i, indexing="ij"))
    rotate = _node(n, k_, i_ + 1, j_).tolist()      # node map of one 360/n rotation
    meta = dict(generator="tensegrity.spine", cyclic_symmetry={"order": n, "node_map": rotate}, n=n, m=m,
                radius=radius, layer_height=layer_height, overlap=lay.overlap, twist=lay.twist,
                stagger=lay.stagger, struts=struts, balanced=lay.balanced, prisms=prisms,
                force_density_hint=_interior_hint(lay, groups, classes),
                end_plate=[names[x] for x in _node(n, prisms - 1, i, 1)],
                base_plate=[names[x] for x in _node(n, 0, i, 0)])
    return Structure(positions=positions, members=members, names=names, kinds=kinds, groups=groups,
                     classes=classes, EA=ea, fixed=fixed, plates=_spine_plates(n, prisms), meta=meta)


def _whole(value: Any, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value != int(value):
        raise ValueError(f"{what}, got {value!r}")
    return int(value)


def _check_spine(n: Any, m: Any, radius: float, layer_height: float, overlap: float | None, stagger: float | None,
                 cable_EA: float, strut_EA: float, paper_layers: bool, struts: str) -> tuple[int, int]:
    """Refuse parameters that make no spine (messages quote the valid range); returns (n, m)."""
    n = _check_common(n, radius, layer_height, "layer_height")
    m = _whole(m, "m must be a whole number of layers")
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
    if struts not in STRUT_PATTERNS:
        raise ValueError(f"struts must be 'same' (X_i0 - X_i1) or 'next' (X_i0 - X_(i+1)1), got {struts!r}")
    return n, m


def _node(n: int, k: int, i: Any, j: int) -> Any:
    """Index of node i (any integer, taken mod n) of prism k's ring j: k 2n + j n + i."""
    return k * 2 * n + j * n + np.asarray(i) % n


def _spine_nodes(lay: Layout, prisms: int, letters: list[str]) -> tuple[np.ndarray, list[str]]:
    """Design positions and names ``<prism><i><j>``, in index order (see :func:`_node`)."""
    n = lay.n
    k_, j_, i_ = (a.ravel() for a in np.meshgrid(np.arange(prisms), np.arange(2), np.arange(n), indexing="ij"))
    ang = k_ * lay.psi + 2 * math.pi * i_ / n + j_ * lay.top
    z = k_ * lay.step + j_ * lay.layer_height
    positions = np.stack([lay.radius * np.cos(ang), lay.radius * np.sin(ang), z], axis=1)
    return positions, [f"{letters[k]}{i}{j}" for k, i, j in zip(k_, i_, j_)]


def _spine_members(n: int, prisms: int, letters: list[str],
                   strut_offset: int) -> tuple[np.ndarray, list[str], list[str]]:
    """(members, groups, classes), group by group in the paper's order, then the struts.

    Member classes are the orbits of the n-fold rotation about the axis;
    form-finding gives each one force density.  The design also has a
    half-turn symmetry swapping its two ends, but imposing it on the force
    densities leaves fewer super-stable equilibria near the design (n = 5,
    m = 3 collapses, for one), so the two ends may differ.
    """
    i, last = np.arange(n), prisms - 1
    node = lambda k, i_, j: _node(n, k, i_, j)  # noqa: E731
    members: list[np.ndarray] = []
    groups: list[str] = []
    classes: list[str] = []

    def add(a: Any, b: Any, group: str, cls: str) -> None:
        pairs = np.stack(np.broadcast_arrays(a, b), axis=1).reshape(-1, 2)
        members.append(pairs)
        groups.extend([group] * len(pairs))
        classes.extend([cls] * len(pairs))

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
        add(node(k, i, 0), node(k, i + strut_offset, 1), "strut", f"strut:{letters[k]}")
    return np.concatenate(members), groups, classes


def _interior_hint(lay: Layout, groups: list[str], classes: list[str]) -> dict[str, float]:
    """The force densities that hold the design's interior in equilibrium (none if it is not one).

    They start form-finding, so only the ends need correcting (locally, when
    the design is balanced).
    """
    cell = periodic_cell(lay)
    hint: dict[str, float] = {}
    if cell["imbalance"] < 1e-9:
        for c, g in zip(classes, groups):
            if g == "diagonal":
                hint[c] = cell["diagonal_" + c.rsplit(":", 1)[1]]
            elif g != "horizontal":
                hint[c] = cell[g]
    return hint


def _spine_plates(n: int, prisms: int) -> list[tuple[str, tuple[int, ...]]]:
    """The base, one 2n-gon per middle layer, and the top."""
    i = np.arange(n)
    plates = [("base", tuple(int(x) for x in _node(n, 0, i, 0)))]
    for k in range(prisms - 1):
        ring = np.stack([_node(n, k, i, 1), _node(n, k + 1, i, 0)], 1).ravel()
        plates.append((f"layer {k + 1}", tuple(int(x) for x in ring)))
    plates.append(("top", tuple(int(x) for x in _node(n, prisms - 1, i, 1))))
    return plates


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
    meta = dict(generator="tensegrity.prism", cyclic_symmetry={"order": n, "node_map": rotate}, n=n, stages=stages,
                radius=radius, height=height, twist=twist,
                alternate=alternate, end_plate=[names[x] for x in range(stages * n, (stages + 1) * n)],
                base_plate=[names[x] for x in range(n)])
    return Structure(positions=positions, members=mem, names=names, kinds=kinds, groups=groups, classes=classes,
                     EA=ea, fixed=fixed, plates=plates, meta=meta)
