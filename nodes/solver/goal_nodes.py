"""Goal nodes (``goals.*``): Kangaroo-style goals as values that flow along wires into ``solver.relax``.

Each node outputs one goal batch (a :class:`flowgraph_nodes.solver.relax.Goal`): many goals of
one kind over particle indices, with per-goal parameters.  Indices refer to
the rows of the points array the solver relaxes (for a ``Structure``, its
node order; ``goals.tendon`` and ``goals.from_structure`` also take node
names).  Units are SI: metres, newtons, pascals; angles in radians.

Where a rest length is not given (NaN), it is the current length in
``points`` divided by ``1 + prestrain``: a member made in place is unstressed,
and a positive prestrain makes it pull.

Physical goals follow K2Engineering: a cable or bar of axial stiffness EA and
rest length L0 is a spring ``k = EA / L0``, force ``k (L - L0)`` in newtons,
stress force / A.  Kangaroo's own goals keep Kangaroo's strength:
``goals.length`` with strength s is a spring of stiffness s (N/m, Kangaroo
weighting 2s), ``goals.clamp_length`` one of s / 2 (weighting s), as in
Kangaroo 2's goal sources.  ``goals.merge`` joins several goal wires into one
list (a port takes one wire).
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from flowgraph.node import Input, Node, Output, Param, node

from .relax import Anchor, Angle, Collide, Goal, Load, Members, Plane, Tendon, flatten_goals
from ..structure.model import Structure

__all__: list[str] = []


# ---------------------------------------------------------------------------------------- helpers
def _positions(points: Any, structure: Structure | None = None, port: str = "points") -> np.ndarray | None:
    if points is not None and not (isinstance(points, (list, tuple)) and len(points) == 0):
        x = np.asarray(points, dtype=float)
        if x.ndim != 2 or x.shape[1] != 3:
            raise ValueError(f"input '{port}': expected an N x 3 array of positions, got shape {x.shape}")
        return x
    if structure is not None:
        return np.asarray(structure.positions)
    return None


def _indices(value: Any, port: str, structure: Structure | None = None, n: int | None = None) -> np.ndarray:
    """Particle indices from integers or (with a structure) node names."""
    if isinstance(value, str):
        value = [value]
    if isinstance(value, (list, tuple)) and value and all(isinstance(v, str) for v in value):
        if structure is None:
            raise ValueError(f"input '{port}': node names need a 'structure' input to look them up")
        try:
            value = [structure.index(v) for v in value]
        except KeyError as exc:
            raise ValueError(f"input '{port}': {exc.args[0]}") from None
    arr = np.asarray(value)
    if arr.size and arr.dtype.kind == "f" and np.any(arr != np.round(arr)):
        raise ValueError(f"input '{port}': particle indices must be whole numbers")
    if arr.size and arr.dtype.kind not in "iuf":
        raise ValueError(f"input '{port}': expected particle indices, got {arr.dtype} values")
    arr = arr.astype(np.int64).reshape(-1) if arr.size else np.zeros(0, np.int64)
    if n is not None and arr.size and (arr.min() < 0 or arr.max() >= n):
        bad = int(arr[(arr < 0) | (arr >= n)][0])
        raise ValueError(f"input '{port}': particle {bad} does not exist (there are {n})")
    return arr


def _pairs(value: Any, port: str = "pairs") -> np.ndarray:
    arr = np.asarray(value)
    if arr.size == 0:
        return np.zeros((0, 2), np.int64)
    if arr.ndim == 1 and arr.size == 2:
        arr = arr.reshape(1, 2)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"input '{port}': expected a (k, 2) array of particle index pairs, got shape {arr.shape}")
    if arr.dtype.kind not in "iuf" or (arr.dtype.kind == "f" and np.any(arr != np.round(arr))):
        raise ValueError(f"input '{port}': particle indices must be whole numbers")
    return arr.astype(np.int64)


def _rest(rest: Any, pairs: np.ndarray, x: np.ndarray | None, prestrain: float, port: str = "rest_length") -> np.ndarray:
    """Rest lengths: given values, NaN -> current length / (1 + prestrain)."""
    k = len(pairs)
    r = np.asarray(rest, dtype=float)
    r = np.full(k, float(r)) if r.ndim == 0 else r.reshape(-1)
    if r.shape != (k,):
        raise ValueError(f"input '{port}': expected one value or {k} (one per pair), got {r.size}")
    missing = np.isnan(r)
    if missing.any():
        if x is None:
            raise ValueError(f"input '{port}': not given, and there are no 'points' to measure the current lengths")
        if prestrain <= -1:
            raise ValueError(f"input 'prestrain': must be > -1, got {prestrain}")
        _check_range(pairs, len(x), "pairs")
        L = np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1)
        r = np.where(missing, L / (1.0 + prestrain), r)
    return r


def _check_range(idx: np.ndarray, n: int, port: str) -> None:
    if idx.size and (idx.min() < 0 or idx.max() >= n):
        bad = int(idx[(idx < 0) | (idx >= n)].reshape(-1)[0])
        raise ValueError(f"input '{port}': particle {bad} does not exist (the points have {n})")


_GOAL = Output(type=Goal, doc="the goal batch; wire into solver.relax goals")
_POINTS = Input(None, type=np.ndarray, access="list", doc="particle positions, N x 3 (for rest lengths and targets)")


def _anchor_targets(idx: np.ndarray, points: Any, targets: Any) -> Any:
    """The given targets, else the anchored particles' own positions (None: the solver's)."""
    if targets is not None and len(targets):
        return targets
    if points is None:
        return None
    x = _positions(points)
    _check_range(idx, len(x), "indices")
    return x[idx]


# ------------------------------------------------------------------------------------------ nodes
@node("goals.anchor", outputs={"goal": _GOAL})
def anchor(indices: Any = Input([], access="list", doc="particles to hold"),
           points: np.ndarray | None = _POINTS,
           targets: Any = Input(None, access="list", doc="target positions (k x 3); default: the points"),
           strength: float = Input(math.inf, unit="N/m", doc="weight; inf = an exact support (Kangaroo: 10000)")) -> Goal:
    """Hold particles at target positions (Kangaroo's Anchor); infinite strength is an exact support."""
    idx = _indices(indices, "indices")
    return Anchor(idx, _anchor_targets(idx, points, targets), strength)


@node("goals.anchor_xyz", outputs={"goal": _GOAL})
def anchor_xyz(indices: Any = Input([], access="list", doc="particles to hold"),
               points: np.ndarray | None = _POINTS,
               targets: Any = Input(None, access="list", doc="target positions (k x 3); default: the points"),
               x: bool = Input(True, doc="hold the x coordinate"),
               y: bool = Input(True, doc="hold the y coordinate"),
               z: bool = Input(True, doc="hold the z coordinate"),
               strength: float = Input(math.inf, unit="N/m", doc="weight; inf = an exact support")) -> Goal:
    """Hold chosen coordinates of particles (Kangaroo's AnchorXYZ): a roller or a sliding support."""
    idx = _indices(indices, "indices")
    return Anchor(idx, _anchor_targets(idx, points, targets), strength, axes=(x, y, z))


@node("goals.length", outputs={"goal": _GOAL})
def length(pairs: Any = Input([], access="list", doc="particle index pairs (k x 2)"),
           points: np.ndarray | None = _POINTS,
           rest_length: Any = Input(math.nan, access="list", unit="m", doc="rest lengths; NaN: current length"),
           strength: Any = Input(1.0, access="list", unit="N/m", doc="Kangaroo strength: the spring stiffness (weighting 2 * strength)")) -> Goal:
    """Kangaroo's Length goal: a spring to a rest length, in tension and compression."""
    pr = _pairs(pairs)
    return Members.length(pr, _rest(rest_length, pr, _positions(points), 0.0), strength)


@node("goals.clamp_length", outputs={"goal": _GOAL})
def clamp_length(pairs: Any = Input([], access="list", doc="particle index pairs (k x 2)"),
                 lower: Any = Input(0.0, access="list", unit="m", doc="no force above this length"),
                 upper: Any = Input(math.inf, access="list", unit="m", doc="no force below this length"),
                 strength: Any = Input(1.0, access="list", doc="Kangaroo strength (weighting; stiffness / 2)")) -> Goal:
    """Kangaroo's ClampLength: a spring that only acts when the length leaves [lower, upper]."""
    return Members.clamp(_pairs(pairs), lower, upper, strength)


@node("goals.cable", outputs={"goal": _GOAL})
def cable(pairs: Any = Input([], access="list", doc="particle index pairs (k x 2)"),
          points: np.ndarray | None = _POINTS,
          EA: Any = Input(1.0, access="list", unit="N", doc="axial stiffness E * A"),
          rest_length: Any = Input(math.nan, access="list", unit="m", doc="unstressed lengths; NaN: current / (1 + prestrain)"),
          prestrain: float = Input(0.0, doc="for missing rest lengths: L0 = L / (1 + prestrain)"),
          area: Any = Input(math.nan, access="list", unit="m^2", doc="section area, for stresses")) -> Goal:
    """A tension-only cable (rubber thread, tendon): pulls with EA / L0 * (L - L0) when taut, nothing when slack."""
    pr = _pairs(pairs)
    rest = _rest(rest_length, pr, _positions(points), prestrain)
    EA = np.broadcast_to(np.asarray(EA, float), (len(pr),)) if np.ndim(EA) == 0 else np.asarray(EA, float)
    if np.any(np.asarray(EA) < 0):
        raise ValueError("input 'EA': axial stiffness must be >= 0")
    return Members.cable(pr, rest, np.asarray(EA, float) / rest, area=area)


@node("goals.bar", outputs={"goal": _GOAL})
def bar(pairs: Any = Input([], access="list", doc="particle index pairs (k x 2)"),
        points: np.ndarray | None = _POINTS,
        E: float = Input(math.nan, unit="Pa", doc="Young's modulus (with A); or give EA"),
        A: Any = Input(math.nan, access="list", unit="m^2", doc="section area"),
        EA: Any = Input(math.nan, access="list", unit="N", doc="axial stiffness (instead of E and A)"),
        rest_length: Any = Input(math.nan, access="list", unit="m", doc="unstressed lengths; NaN: current / (1 + prestrain)"),
        prestrain: float = Input(0.0, doc="for missing rest lengths: L0 = L / (1 + prestrain)")) -> Goal:
    """K2Engineering's Bar: axial stiffness EA / L0 in tension and compression; reports force and stress."""
    pr = _pairs(pairs)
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
    return Members.bar(pr, _rest(rest_length, pr, _positions(points), prestrain), ea, area=area)


@node("goals.load", outputs={"goal": _GOAL})
def load(indices: Any = Input([], access="list", doc="particles the force acts on"),
         force: Any = Input([0.0, 0.0, -1.0], access="list", unit="N", doc="force vector, or one per particle (k x 3)")) -> Goal:
    """A force in newtons on each particle (Kangaroo's Load; e.g. gravity m * g)."""
    return Load(_indices(indices, "indices"), force)


@node("goals.floor", outputs={"goal": _GOAL})
def floor(indices: Any = Input([], access="list", doc="particles kept above the floor"),
          height: float = Input(0.0, unit="m", doc="floor height z"),
          strength: float = Input(1.0, doc="weight")) -> Goal:
    """Keep particles above z = height (Kangaroo's Floor): no effect above, a projection below."""
    return Plane.floor(_indices(indices, "indices"), height, strength)


@node("goals.on_plane", outputs={"goal": _GOAL})
def on_plane(indices: Any = Input([], access="list", doc="particles kept on the plane"),
             origin: Any = Input([0.0, 0.0, 0.0], access="list", unit="m", doc="a point of the plane"),
             normal: Any = Input([0.0, 0.0, 1.0], access="list", doc="plane normal (any length)"),
             strength: float = Input(1.0, doc="weight")) -> Goal:
    """Keep particles on a plane (Kangaroo's OnPlane)."""
    return Plane(_indices(indices, "indices"), np.asarray(origin, float), np.asarray(normal, float), strength)


@node("goals.angle", outputs={"goal": _GOAL})
def angle(segments: Any = Input([], access="list",
                                doc="k x 4 [p0, p1, p2, p3]: segments p0->p1 and p2->p3; or k x 3 [p0, p1, p2] sharing p1"),
          points: np.ndarray | None = _POINTS,
          rest_angle: Any = Input(math.nan, access="list", unit="rad", doc="rest angle; NaN: current angle"),
          strength: Any = Input(1.0, access="list", unit="N m/rad", doc="rotational stiffness")) -> Goal:
    """The angle between two segments held at a rest angle (Kangaroo's Angle); energy 0.5 k (theta - rest)^2."""
    seg = np.asarray(segments)
    if seg.ndim == 1 and seg.size in (3, 4):
        seg = seg.reshape(1, -1)
    if seg.size and (seg.ndim != 2 or seg.shape[1] not in (3, 4)):
        raise ValueError(f"input 'segments': expected k x 4 or k x 3 particle indices, got shape {seg.shape}")
    if seg.size and seg.shape[1] == 3:
        seg = seg[:, [0, 1, 1, 2]]
    seg = seg.reshape(-1, 4) if seg.size else np.zeros((0, 4), np.int64)
    rest = np.asarray(rest_angle, float)
    rest = np.full(len(seg), float(rest)) if rest.ndim == 0 else rest.reshape(-1)
    if np.any(np.isnan(rest)):
        x = _positions(points)
        if x is None:
            raise ValueError("input 'rest_angle': not given, and there are no 'points' to measure the current angles")
        _check_range(seg.astype(np.int64), len(x), "segments")
        current = Angle(seg, 0.0, 0.0).angles(x)
        rest = np.where(np.isnan(rest), current, rest)
    return Angle(seg, rest, strength)


class CollideNode(Node):
    """Keep particles a radius away from obstacle meshes (trimesh objects or mesh files)."""

    type_name = "goals.collide"
    indices = Input([], access="list", doc="particles that collide")
    meshes = Input([], access="list", doc="trimesh.Trimesh objects or mesh file paths (relative to the graph file)")
    radius = Input(0.0, type=float, unit="m", doc="clearance kept from the surface")
    strength = Input(1.0, type=float, doc="weight")
    goal = _GOAL

    def compute(self, indices: Any, meshes: Any, radius: float, strength: float) -> Goal:
        return Collide(_indices(indices, "indices"), meshes, radius, strength, base_dir=self.base_dir)


@node("goals.tendon", outputs={"goal": _GOAL,
                               "rest_lengths": Output(type=np.ndarray, unit="m", doc="the tendons' rest lengths (after dL)"),
                               "paths": Output(type=list, doc="particle indices of each tendon")})
def tendon(structure: Structure | None = Input(None, type=Structure, doc="names and positions (optional)"),
           points: np.ndarray | None = _POINTS,
           paths: Any = Input([], access="list",
                              doc="tendon paths: lists of node names or indices, start to end through the eyelets; "
                                  "default: the structure's tendon members, chained"),
           dL: Any = Input(0.0, access="list", unit="m", doc="length change of each tendon's rest length (negative: shorter)"),
           rest_length: Any = Input(math.nan, access="list", unit="m",
                                    doc="absolute rest length per tendon (instead of current length + dL)"),
           EA: float = Input(math.nan, unit="N", doc="axial stiffness; default: the structure's tendon EA"),
           prestrain: float = Input(0.0, doc="base rest length = current length / (1 + prestrain)"),
           area: float = Input(math.nan, unit="m^2", doc="section area, for stresses")) -> dict[str, Any]:
    """Actuated tendons: tension-only cables whose rest length is driven by dL, sliding through eyelets.

    A tendon runs along a path of particles (from its anchor to its end,
    through each plate's eyelet); its length is the polyline's, and it pulls
    with EA / L0 * (L - L0) when taut.  The rest length is the path's length
    in the input positions (or the sum of the structure's rest lengths along
    it) divided by 1 + prestrain, plus dL; or ``rest_length`` when given.
    """
    x = _positions(points, structure)
    if x is None:
        raise ValueError("inputs 'points' / 'structure': the tendons need positions to measure their lengths")
    n = len(x)
    from_structure = not len(paths)
    if from_structure:
        if structure is None:
            raise ValueError("input 'paths': give the tendon paths, or a 'structure' with tendon members")
        plist, ea_s, rest_s = _structure_tendons(structure)
        if not plist:
            raise ValueError("input 'paths': the structure has no tendon members; give the paths")
    else:
        raw = list(paths)
        if raw and (isinstance(raw[0], (str, int, np.integer)) or np.ndim(raw[0]) == 0):
            raw = [raw]                                    # a single flat path
        plist = [_indices(p, "paths", structure, n) for p in raw]
        ea_s = rest_s = None
    t = len(plist)
    dl = np.asarray(dL, float).reshape(-1)
    if dl.size == 1:
        dl = np.full(t, float(dl[0]))
    if dl.shape != (t,):
        raise ValueError(f"input 'dL': expected one value or {t} (one per tendon), got {dl.size}")
    rl = np.asarray(rest_length, float).reshape(-1)
    if rl.size == 1:
        rl = np.full(t, float(rl[0]))
    if rl.shape != (t,):
        raise ValueError(f"input 'rest_length': expected one value or {t} (one per tendon), got {rl.size}")
    if prestrain <= -1:
        raise ValueError(f"input 'prestrain': must be > -1, got {prestrain}")
    ptr = np.concatenate([[0], np.cumsum([len(p) for p in plist])]).astype(np.int64)
    flat = np.concatenate(plist) if plist else np.zeros(0, np.int64)
    base = Tendon.path_lengths(x, ptr, flat) / (1.0 + prestrain)
    if rest_s is not None:
        base = np.where(np.isfinite(rest_s), rest_s, base)
    rest = np.where(np.isnan(rl), base + dl, rl)
    if np.any(rest <= 0):
        bad = int(np.flatnonzero(rest <= 0)[0])
        raise ValueError(f"input 'dL': tendon {bad} would get a rest length of {rest[bad]:.4g} m (must stay > 0)")
    ea = np.full(t, EA)
    if math.isnan(EA):
        if ea_s is None or np.any(np.isnan(ea_s)):
            raise ValueError("input 'EA': give the tendons' axial stiffness (the structure has none for them)")
        ea = ea_s
    if np.any(ea < 0):
        raise ValueError("input 'EA': axial stiffness must be >= 0")
    labels = None
    if structure is not None:
        labels = [f"tendon {structure.names[int(p[0])]}-{structure.names[int(p[-1])]}" for p in plist]
    goal = Tendon(plist, rest, ea, area=area, labels=labels)
    return {"goal": goal, "rest_lengths": rest, "paths": [p.tolist() for p in plist]}


def _structure_tendons(structure: Structure) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """Chain the structure's tendon members into paths (each a simple chain), start at the fixed or lowest end."""
    mask = structure.mask(kind="tendon")
    mem = structure.members[mask]
    ea = structure.EA[mask]
    rest = structure.rest_lengths[mask]
    if not len(mem):
        return [], np.zeros(0), np.zeros(0)
    adj: dict[int, list[tuple[int, int]]] = {}
    for k, (a, b) in enumerate(mem.tolist()):
        adj.setdefault(a, []).append((b, k))
        adj.setdefault(b, []).append((a, k))
    if any(len(v) > 2 for v in adj.values()):
        node = next(structure.names[a] for a, v in adj.items() if len(v) > 2)
        raise ValueError(f"the structure's tendons branch at node {node}: give the paths explicitly")
    seen: set[int] = set()
    paths, eas, rests = [], [], []
    ends = sorted((a for a, v in adj.items() if len(v) == 1),
                  key=lambda a: (not structure.fixed[a], structure.positions[a, 2], a))
    for start in ends:
        if start in seen:
            continue
        path, used, cur, prev_k = [start], [], start, -1
        seen.add(start)
        while True:
            nxt = [(b, k) for b, k in adj[cur] if k != prev_k]
            if not nxt:
                break
            b, k = nxt[0]
            used.append(k)
            path.append(b)
            seen.add(b)
            cur, prev_k = b, k
        paths.append(np.array(path, np.int64))
        eas.append(float(np.mean(ea[used])))
        r = rest[used]
        rests.append(float(r.sum()) if np.all(np.isfinite(r)) else math.nan)
    if len(seen) < len(adj):
        raise ValueError("the structure's tendons form a closed loop: give the paths explicitly")
    order = sorted(range(len(paths)), key=lambda i: int(paths[i][0]))
    return [paths[i] for i in order], np.array([eas[i] for i in order]), np.array([rests[i] for i in order])


_OVERRIDE_KEYS = ("EA", "prestrain", "rest_length", "area", "active", "tension_only")


@node("goals.from_structure", outputs={
    "goals": Output(type=list[Goal], doc="[members, anchors]: wire into solver.relax goals"),
    "members": Output(type=Goal, doc="all members, in the structure's member order"),
    "anchors": Output(type=Goal, doc="the fixed nodes (may be empty)"),
    "points": Output(type=np.ndarray, unit="m", doc="the structure's node positions"),
})
def from_structure(structure: Structure = Input(doc="the structure to simulate"),
                   overrides: dict = Input({}, type=dict,
                                           doc="per group (or kind or class): {EA, prestrain, rest_length, area, "
                                               "active, tension_only}, e.g. {saddle: {EA: 10, prestrain: 0.05}}"),
                   EA: float = Input(math.nan, unit="N", doc="axial stiffness for members the structure gives none"),
                   anchor_strength: float = Input(math.inf, unit="N/m",
                                                  doc="support stiffness of fixed nodes (inf: exact)")) -> dict[str, Any]:
    """All goals of a Structure: cables and tendons as tension-only cables, struts as bars, fixed nodes as anchors.

    Members keep the structure's order (so the solver's lengths, forces and
    strains line up with ``structure.members``), the structure's rest lengths
    (NaN: current length / (1 + prestrain)) and EA.  ``overrides`` changes
    properties per group, kind or symmetry class (the most specific wins:
    class over group over kind); ``active: false`` keeps a member in the
    reports but without stiffness (e.g. tendons driven by ``goals.tendon``).
    """
    if not isinstance(structure, Structure):
        raise ValueError(f"input 'structure': expected a Structure, got {type(structure).__name__}")
    b = structure.member_count
    EA_ = structure.EA.copy()
    rest = structure.rest_lengths.copy()
    area = np.full(b, np.nan)
    prestrain = np.zeros(b)
    force_prestrain = np.zeros(b, bool)
    active = np.ones(b, bool)
    tension = np.array([k != "strut" for k in structure.kinds])
    if not isinstance(overrides, Mapping):
        raise ValueError(f"input 'overrides': expected a mapping of group to properties, got {type(overrides).__name__}")
    kinds, groups, classes = np.array(structure.kinds), np.array(structure.groups), np.array(structure.classes)
    for level in (kinds, groups, classes):                     # the most specific wins: applied last
        for key, props in overrides.items():
            sel = level == str(key)
            if not sel.any():
                continue
            if not isinstance(props, Mapping):
                raise ValueError(f"input 'overrides': {key}: expected a mapping of properties, got {props!r}")
            for prop, val in props.items():
                if prop not in _OVERRIDE_KEYS:
                    raise ValueError(f"input 'overrides': {key}: unknown property {prop!r} (known: {', '.join(_OVERRIDE_KEYS)})")
                if prop == "EA":
                    EA_[sel] = float(val)
                elif prop == "prestrain":
                    prestrain[sel] = float(val)
                    force_prestrain[sel] = True
                elif prop == "rest_length":
                    rest[sel] = float(val)
                elif prop == "area":
                    area[sel] = float(val)
                elif prop == "active":
                    active[sel] = bool(val)
                elif prop == "tension_only":
                    tension[sel] = bool(val)
    known = set(kinds) | set(groups) | set(classes)
    unknown = [k for k in overrides if str(k) not in known]
    if unknown:
        raise ValueError(f"input 'overrides': no group, kind or class named {unknown[0]!r} "
                         f"(has: {', '.join(sorted(known))})")
    L = structure.lengths()
    if np.any(prestrain <= -1):
        raise ValueError("input 'overrides': prestrain must be > -1")
    rest = np.where(np.isnan(rest) | force_prestrain, L / (1.0 + prestrain), rest)
    EA_ = np.where(np.isnan(EA_), EA, EA_)
    if np.any(np.isnan(EA_) & active):
        g = sorted({structure.groups[i] for i in np.flatnonzero(np.isnan(EA_) & active)})
        raise ValueError(f"input 'EA': members of group {', '.join(g)} have no EA: set it in the structure, "
                         "in 'overrides' or in 'EA'")
    if np.any(EA_ < 0) or np.any(rest <= 0) or np.any(~np.isfinite(rest)):
        raise ValueError("input 'overrides': EA must be >= 0 and rest lengths > 0")
    k = np.where(active, np.nan_to_num(EA_) / rest, 0.0)
    members = Members(structure.members, np.where(tension, 0.0, rest), rest, k, rest=rest, area=area,
                      kind="structure", labels=structure.member_names(), kinds=structure.kinds)
    fixed = np.flatnonzero(structure.fixed)
    anchors = Anchor(fixed, structure.positions[fixed], anchor_strength)
    return {"goals": [members, anchors], "members": members, "anchors": anchors,
            "points": np.array(structure.positions)}


class Merge(Node):
    """Join several goal wires into one list for solver.relax (a port takes one wire)."""

    type_name = "goals.merge"
    count = Param(2, type=int, doc="number of goal inputs: goals1, goals2, ...")

    @classmethod
    def ports(cls, params: Mapping[str, Any]) -> tuple[dict[str, Input], dict[str, Output]]:
        count = int(params.get("count", 2))
        if count < 1:
            raise ValueError(f"count must be >= 1, got {count}")
        ins = {f"goals{i}": Input([], type=list[Goal], name=f"goals{i}", doc=f"goals ({i})")
               for i in range(1, count + 1)}
        return ins, {"goals": Output(type=list[Goal], name="goals", doc="all goals, in input order")}

    def compute(self, *groups: Any) -> list[Goal]:
        return flatten_goals(list(groups))
