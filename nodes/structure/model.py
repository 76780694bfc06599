"""The ``Structure`` value: a pin-jointed cable-strut structure, its validation, networkx and JSON.

A :class:`Structure` is what the topology nodes (``tensegrity.*``) produce and
what form-finding, the solver and the analysis nodes consume.  It is plain data,
immutable by convention: every method that "changes" it returns a new one
(:meth:`Structure.replace`), and its arrays are flagged read-only so that a node
cannot modify a value that another node also holds.

Fields (N nodes, B members; SI units throughout):

=================  ==========  =====================================================
``positions``      (N, 3)      node coordinates, metres
``names``          N str       node names (unique), e.g. the paper's ``A00``
``fixed``          (N,) bool   nodes held in place (the base plate)
``members``        (B, 2) int  node index pairs
``kinds``          B str       ``cable`` (tension only), ``strut`` (compression) or
                               ``tendon`` (an actuated cable)
``groups``         B str       the design category: ``horizontal``, ``saddle``, ...
``classes``        B str       symmetry class: members that a symmetry of the design
                               maps onto each other share a class (form-finding gives
                               each class one force density)
``rest_lengths``   (B,)        unstressed lengths, metres (NaN: not yet known)
``EA``             (B,)        axial stiffness E * A, newtons
``force_density``  (B,) | None force / length, N/m (from form-finding), signed:
                               positive in tension
``plates``         tuple       rigid plates for display: ``(name, node indices)``
``meta``           dict        how the structure was made (generator params)
=================  ==========  =====================================================

Design: a frozen dataclass whose ``__post_init__`` validates and freezes
the fields in order, one named step each (geometry, names, labels, per-member
numbers, fixed nodes, force densities, plates), so a bad structure fails
where it is made with a message that names the field and the member or node.

Conversions: :meth:`Structure.to_networkx` / :meth:`Structure.from_networkx`
(node and edge attributes carry everything), :meth:`Structure.to_dict` /
:meth:`Structure.from_dict` and :meth:`Structure.save_json` /
:func:`load_json` (a versioned JSON document), and :meth:`Structure.to_mesh`
/ :meth:`Structure.export_mesh`, which are :mod:`.mesh`'s (trimesh: struts
as cylinders, cables and tendons as thin tubes, plates as slabs; STL, OBJ,
PLY or GLB).  The ``structure.*`` nodes are in :mod:`.nodes`.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from flowgraph.atomic import write_atomic

from .mesh import MESH_FORMATS, export_mesh, structure_mesh

__all__ = ["Structure", "load_json", "MEMBER_KINDS", "MESH_FORMATS", "material_EA"]

MEMBER_KINDS = ("cable", "strut", "tendon")
JSON_FORMAT = "flowgraph.structure"
JSON_VERSION = 1


def material_EA(E: float, area: float | None = None, diameter: float | None = None,
                inner_diameter: float = 0.0) -> float:
    """Axial stiffness E * A in newtons from Young's modulus (Pa) and a section.

    Give the area (m^2), or a (tube) diameter in metres.

    >>> round(material_EA(2e6, diameter=0.002), 4)   # a 2 mm rubber thread
    6.2832
    """
    if E <= 0:
        raise ValueError(f"Young's modulus must be positive, got {E}")
    if area is None:
        if diameter is None:
            raise ValueError("give the section area or its diameter")
        if diameter <= 0 or inner_diameter < 0 or inner_diameter >= diameter:
            raise ValueError(f"bad section: diameter {diameter}, inner diameter {inner_diameter}")
        area = math.pi / 4 * (diameter ** 2 - inner_diameter ** 2)
    if area <= 0:
        raise ValueError(f"section area must be positive, got {area}")
    return float(E * area)


def _frozen(a: Any, dtype: Any) -> np.ndarray:
    arr = np.array(a, dtype=dtype)
    arr.setflags(write=False)
    return arr


def _strings(values: Iterable[Any]) -> tuple[str, ...]:
    return tuple(str(v) for v in values)


def _checked_geometry(positions: Any, members: Any) -> tuple[np.ndarray, np.ndarray]:
    """Positions (N x 3, finite) and members (B x 2 node indices, no self-loops)."""
    pos = np.array(positions, dtype=float)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"positions must be an N x 3 array, got shape {pos.shape}")
    if not np.all(np.isfinite(pos)):
        raise ValueError("positions contain NaN or infinite values")
    n = len(pos)
    mem = np.array(members, dtype=np.int64).reshape(-1, 2) if len(members) else np.zeros((0, 2), np.int64)
    if len(mem) and (mem.min() < 0 or mem.max() >= n):
        bad = int(np.flatnonzero((mem < 0).any(1) | (mem >= n).any(1))[0])
        raise ValueError(f"member {bad} joins nodes {tuple(mem[bad])}, but there are {n} nodes")
    if len(mem) and np.any(mem[:, 0] == mem[:, 1]):
        bad = int(np.flatnonzero(mem[:, 0] == mem[:, 1])[0])
        raise ValueError(f"member {bad} joins node {mem[bad, 0]} to itself")
    return pos, mem


def _checked_names(names: Iterable[Any], n: int) -> tuple[str, ...]:
    """Unique node names, ``N0``, ``N1``, ... when none are given."""
    out = _strings(names) if names else tuple(f"N{i}" for i in range(n))
    if len(out) != n:
        raise ValueError(f"{len(out)} names for {n} nodes")
    if len(set(out)) != n:
        dup = next(x for x in out if out.count(x) > 1)
        raise ValueError(f"node name {dup!r} is used twice")
    return out


def _checked_labels(kinds: Iterable[Any], groups: Iterable[Any], classes: Iterable[Any],
                    b: int) -> tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]:
    """Member kinds (default cable), groups (default the kind) and classes (default the group)."""
    kinds_ = _strings(kinds) if kinds else ("cable",) * b
    if len(kinds_) != b:
        raise ValueError(f"{len(kinds_)} kinds for {b} members")
    bad_kind = next((k for k in kinds_ if k not in MEMBER_KINDS), None)
    if bad_kind is not None:
        raise ValueError(f"member kind {bad_kind!r} is not one of {', '.join(MEMBER_KINDS)}")
    groups_ = _strings(groups) if groups else kinds_
    classes_ = _strings(classes) if classes else groups_
    for label, seq in (("groups", groups_), ("classes", classes_)):
        if len(seq) != b:
            raise ValueError(f"{len(seq)} {label} for {b} members")
    return kinds_, groups_, classes_


def _per_member(values: Any, b: int, label: str, *, broadcast: bool) -> np.ndarray:
    """One positive number (or NaN: unknown) per member; ``broadcast`` accepts a single value."""
    if values is None:
        arr = np.full(b, np.nan)
    elif broadcast:
        arr = np.broadcast_to(np.array(values, dtype=float), (b,))
    else:
        arr = np.array(values, dtype=float).reshape(-1)
    if arr.shape != (b,):
        raise ValueError(f"{label} must have one value per member ({b}), got shape {arr.shape}")
    if np.any(arr <= 0):
        what = "rest lengths" if label == "rest_lengths" else label
        raise ValueError(f"{what} must be positive (member {int(np.flatnonzero(arr <= 0)[0])})")
    return arr


def _checked_plates(plates: Iterable[tuple[Any, Iterable[Any]]], n: int) -> tuple[tuple[str, tuple[int, ...]], ...]:
    out = tuple((str(name), tuple(int(i) for i in idx)) for name, idx in plates)
    for name, idx in out:
        if len(idx) < 3 or min(idx) < 0 or max(idx) >= n:
            raise ValueError(f"plate {name!r} needs at least 3 valid node indices, got {idx}")
    return out


@dataclass(frozen=True, eq=False)
class Structure:
    """A pin-jointed structure of cables, struts and tendons.  See the module docstring."""

    positions: np.ndarray
    members: np.ndarray
    names: tuple[str, ...] = ()
    kinds: tuple[str, ...] = ()
    groups: tuple[str, ...] = ()
    classes: tuple[str, ...] = ()
    rest_lengths: np.ndarray | None = None
    EA: np.ndarray | None = None
    fixed: np.ndarray | None = None
    force_density: np.ndarray | None = None
    plates: tuple[tuple[str, tuple[int, ...]], ...] = ()
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # validated and frozen field by field, in order: each step may use the ones before
        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731
        pos, mem = _checked_geometry(self.positions, self.members)
        n, b = len(pos), len(mem)
        set_("positions", _frozen(pos, float))
        set_("members", _frozen(mem, np.int64))
        set_("names", _checked_names(self.names, n))
        kinds, groups, classes = _checked_labels(self.kinds, self.groups, self.classes, b)
        set_("kinds", kinds)
        set_("groups", groups)
        set_("classes", classes)
        set_("rest_lengths", _frozen(_per_member(self.rest_lengths, b, "rest_lengths", broadcast=False), float))
        set_("EA", _frozen(_per_member(self.EA, b, "EA", broadcast=True), float))
        fixed = np.zeros(n, bool) if self.fixed is None else np.array(self.fixed, dtype=bool).reshape(-1)
        if fixed.shape != (n,):
            raise ValueError(f"fixed must have one flag per node ({n}), got shape {fixed.shape}")
        set_("fixed", _frozen(fixed, bool))
        if self.force_density is not None:
            q = np.array(self.force_density, dtype=float).reshape(-1)
            if q.shape != (b,):
                raise ValueError(f"force_density must have one value per member ({b}), got shape {q.shape}")
            set_("force_density", _frozen(q, float))
        set_("plates", _checked_plates(self.plates, n))
        set_("meta", dict(self.meta))

    # ----------------------------------------------------------------- basics
    @property
    def node_count(self) -> int:
        return len(self.positions)

    @property
    def member_count(self) -> int:
        return len(self.members)

    def vectors(self, positions: np.ndarray | None = None) -> np.ndarray:
        """Member vectors (B, 3), from the first node to the second."""
        x = self.positions if positions is None else np.asarray(positions, float)
        return x[self.members[:, 1]] - x[self.members[:, 0]]

    def lengths(self, positions: np.ndarray | None = None) -> np.ndarray:
        """Current member lengths (B,), metres."""
        return np.linalg.norm(self.vectors(positions), axis=1)

    def mask(self, *, kind: str | None = None, group: str | None = None) -> np.ndarray:
        """Boolean mask of members with the given kind and/or group."""
        out = np.ones(self.member_count, bool)
        if kind is not None:
            out &= np.array([k == kind for k in self.kinds], bool)
        if group is not None:
            out &= np.array([g == group for g in self.groups], bool)
        return out

    def counts(self) -> dict[str, int]:
        """Member count per group (in first-seen order), plus ``nodes`` and ``members``."""
        out: dict[str, int] = {"nodes": self.node_count, "members": self.member_count}
        for g in self.groups:
            out[g] = out.get(g, 0) + 1
        return out

    def index(self, name: str) -> int:
        """Node index by name."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no node named {name!r}") from None

    def member_names(self) -> list[str]:
        """``"A00-A10"`` style labels of the members."""
        return [f"{self.names[i]}-{self.names[j]}" for i, j in self.members]

    def forces(self, positions: np.ndarray | None = None) -> np.ndarray | None:
        """Axial forces (N, tension positive) from the force densities: q * L."""
        if self.force_density is None:
            return None
        return self.force_density * self.lengths(positions)

    def replace(self, **changes: Any) -> "Structure":
        """A copy with some fields changed (validated again)."""
        current = {f.name: getattr(self, f.name) for f in fields(self)}
        current.update(changes)
        return Structure(**current)

    def with_positions(self, positions: np.ndarray) -> "Structure":
        return self.replace(positions=positions)

    def flowgraph_preview(self) -> dict[str, Any]:
        """The structure as a viewer's geometry (what ``flowgraph studio`` draws), metres.

        Segments carry their member kind and, where the rest length is known, the member's strain
        (L - L0) / L0 (else None); fixed node indices and plates (node index loops) come along.

        >>> s = Structure(positions=[[0, 0, 0], [0, 0, 1.1]], members=[[0, 1]], kinds=["cable"],
        ...               rest_lengths=[1.0], fixed=[True, False])
        >>> g = s.flowgraph_preview()
        >>> g["segments"], g["fixed"], g["value_name"]
        ([{'a': 0, 'b': 1, 'kind': 'cable', 'value': 0.1}], [0], 'strain')
        """
        strain = self.lengths() / self.rest_lengths - 1.0                 # NaN where L0 is unknown
        values = [None if not math.isfinite(v) else round(v, 12) for v in strain.tolist()]
        a, b = self.members[:, 0].tolist(), self.members[:, 1].tolist()
        return {"points": self.positions.tolist(),
                "segments": [{"a": i, "b": j, "kind": k, "value": v}
                             for i, j, k, v in zip(a, b, self.kinds, values)],
                "fixed": np.flatnonzero(self.fixed).tolist(),
                "plates": [list(idx) for _, idx in self.plates],
                "rays": [], "meshes": [], "value_name": "strain", "units": ""}

    def __repr__(self) -> str:
        groups = ", ".join(f"{g} {c}" for g, c in list(self.counts().items())[2:])
        return f"<Structure {self.node_count} nodes, {self.member_count} members ({groups})>"

    def summary(self) -> str:
        """A readable multi-line description (what ``structure.info`` prints)."""
        lines = [repr(self)]
        lengths = self.lengths()
        for g in dict.fromkeys(self.groups):
            m = self.mask(group=g)
            kind = self.kinds[int(np.flatnonzero(m)[0])]
            line = f"  {g:<12} {int(m.sum()):4d} {kind:<7} length {lengths[m].min():.4g}..{lengths[m].max():.4g} m"
            if self.force_density is not None:
                q = self.force_density[m]
                line += f"  q {q.min():.4g}..{q.max():.4g} N/m"
            lines.append(line)
        lines.append(f"  fixed nodes: {int(self.fixed.sum())}")
        lo, hi = self.positions.min(0), self.positions.max(0)
        lines.append("  bounding box: " + " x ".join(f"{d:.4g}" for d in hi - lo) + " m")
        return "\n".join(lines)

    # -------------------------------------------------------------- networkx
    def to_networkx(self) -> Any:
        """A ``networkx.MultiGraph``: nodes carry name, position and fixed; edges every member field.

        Graph attributes hold the plates and meta, so :meth:`from_networkx` gives the structure back.
        """
        import networkx as nx

        g = nx.MultiGraph(plates=[(n, list(i)) for n, i in self.plates], meta=dict(self.meta))
        for i, name in enumerate(self.names):
            g.add_node(name, index=i, position=tuple(float(c) for c in self.positions[i]),
                       fixed=bool(self.fixed[i]))
        for k, (i, j) in enumerate(self.members):
            attrs = dict(index=k, ends=(self.names[i], self.names[j]), kind=self.kinds[k], group=self.groups[k], cls=self.classes[k],
                         rest_length=float(self.rest_lengths[k]), EA=float(self.EA[k]))
            if self.force_density is not None:
                attrs["force_density"] = float(self.force_density[k])
            g.add_edge(self.names[i], self.names[j], **attrs)
        return g

    @classmethod
    def from_networkx(cls, graph: Any) -> "Structure":
        """Build a structure from a networkx graph with ``position`` node attributes.

        Missing attributes take defaults (kind ``cable``, no rest length, ...);
        node order follows the ``index`` attribute where present.
        """
        nodes = list(graph.nodes(data=True))
        if any("position" not in d for _, d in nodes):
            missing = next(n for n, d in nodes if "position" not in d)
            raise ValueError(f"graph node {missing!r} has no 'position' attribute")
        nodes.sort(key=lambda nd: nd[1].get("index", math.inf))
        order = {name: i for i, (name, _) in enumerate(nodes)}
        edges = list(graph.edges(data=True))
        edges.sort(key=lambda e: e[2].get("index", math.inf))
        # an undirected graph may hand an edge back reversed: 'ends' keeps the stored direction
        members = [(order[d["ends"][0]], order[d["ends"][1]]) if "ends" in d else (order[a], order[b])
                   for a, b, d in edges]
        get = lambda key, default: [d.get(key, default) for _, _, d in edges]  # noqa: E731
        q = get("force_density", None)
        return cls(
            positions=[d["position"] for _, d in nodes], names=[str(n) for n, _ in nodes],
            fixed=[d.get("fixed", False) for _, d in nodes], members=members,
            kinds=get("kind", "cable"), groups=get("group", None) if all(g is not None for g in get("group", None)) else (),
            classes=get("cls", None) if all(c is not None for c in get("cls", None)) else (),
            rest_lengths=[np.nan if v is None else v for v in get("rest_length", None)],
            EA=[np.nan if v is None else v for v in get("EA", None)],
            force_density=None if any(v is None for v in q) else q,
            plates=[(n, tuple(i)) for n, i in graph.graph.get("plates", [])], meta=graph.graph.get("meta", {}))

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready data (NaN as null)."""
        num = lambda a: [None if not math.isfinite(v) else float(v) for v in a]  # noqa: E731
        out: dict[str, Any] = {
            "format": JSON_FORMAT, "version": JSON_VERSION,
            "nodes": [{"name": n, "position": [float(c) for c in p], "fixed": bool(f)}
                      for n, p, f in zip(self.names, self.positions, self.fixed)],
            "members": [{"nodes": [self.names[i], self.names[j]], "kind": k, "group": g, "class": c,
                         "rest_length": r, "EA": e}
                        for (i, j), k, g, c, r, e in zip(self.members, self.kinds, self.groups, self.classes,
                                                         num(self.rest_lengths), num(self.EA))],
            "plates": [{"name": n, "nodes": [self.names[i] for i in idx]} for n, idx in self.plates],
            "meta": _jsonable(self.meta),
        }
        if self.force_density is not None:
            for m, q in zip(out["members"], num(self.force_density)):
                m["force_density"] = q
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "structure") -> "Structure":
        """The inverse of :meth:`to_dict`; errors name the source and the offending field."""
        if not isinstance(data, Mapping) or data.get("format") != JSON_FORMAT:
            raise ValueError(f"{source}: not a flowgraph structure (expected \"format\": \"{JSON_FORMAT}\")")
        if data.get("version") != JSON_VERSION:
            raise ValueError(f"{source}: structure format version {data.get('version')!r} is not supported "
                             f"(this flowgraph reads version {JSON_VERSION})")
        try:
            nodes = data["nodes"]
            names = [nd["name"] for nd in nodes]
            index = {nm: i for i, nm in enumerate(names)}
            members, where = [], "members"
            for k, m in enumerate(data["members"]):
                where = f"members[{k}].nodes"
                a, b = m["nodes"]
                members.append((index[a], index[b]))
            mem = data["members"]
            nan = lambda v: np.nan if v is None else v  # noqa: E731
            has_q = bool(mem) and all("force_density" in m for m in mem)
            return cls(
                positions=[nd["position"] for nd in nodes], names=names,
                fixed=[nd.get("fixed", False) for nd in nodes], members=members,
                kinds=[m.get("kind", "cable") for m in mem], groups=[m.get("group", m.get("kind", "cable")) for m in mem],
                classes=[m.get("class", m.get("group", m.get("kind", "cable"))) for m in mem],
                rest_lengths=[nan(m.get("rest_length")) for m in mem], EA=[nan(m.get("EA")) for m in mem],
                force_density=[nan(m["force_density"]) for m in mem] if has_q else None,
                plates=[(p["name"], tuple(index[x] for x in p["nodes"])) for p in data.get("plates", [])],
                meta=data.get("meta", {}))
        except KeyError as exc:
            raise ValueError(f"{source}: missing or unknown {exc} (in {where if 'where' in dir() else 'nodes'})") from None
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{source}: {exc}") from None

    def save_json(self, path: str | os.PathLike[str]) -> Path:
        """Write the structure as JSON (atomically: a failed write leaves an old file intact)."""
        path = Path(path)
        write_atomic(path, json.dumps(self.to_dict(), indent=1) + "\n")
        return path.resolve()

    # ------------------------------------------------------------------ mesh
    def to_mesh(self, **options: Any) -> Any:
        """A ``trimesh.Trimesh`` for viewing (see :func:`.mesh.structure_mesh` for the options)."""
        return structure_mesh(self, **options)

    def export_mesh(self, path: str | os.PathLike[str], **options: Any) -> Path:
        """Write the mesh to ``path``; the format comes from the suffix: .stl, .obj, .ply or .glb."""
        return export_mesh(self, path, **options)




def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    return value


def load_json(path: str | os.PathLike[str]) -> Structure:
    """Read a structure written by :meth:`Structure.save_json`."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}:{exc.lineno}:{exc.colno}: not valid JSON: {exc.msg}") from None
    return Structure.from_dict(data, source=str(path))
