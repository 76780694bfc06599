"""The ``Structure`` value (a pin-jointed cable-strut structure) and its file and mesh nodes.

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

Conversions: :meth:`Structure.to_networkx` / :meth:`Structure.from_networkx`
(node and edge attributes carry everything), :meth:`Structure.to_dict` /
:meth:`Structure.from_dict` and :meth:`Structure.save_json` /
:func:`load_json` (a versioned JSON document), and :meth:`Structure.to_mesh`
/ :meth:`Structure.export_mesh` through trimesh (struts as cylinders, cables
and tendons as thin tubes, plates as slabs) to STL, OBJ, PLY or GLB.

Nodes: ``structure.info`` (counts and a readable summary), ``structure.save``
(JSON), ``structure.load`` (JSON), ``structure.export_mesh`` (STL, OBJ, PLY,
GLB).  File paths are relative to the graph file's folder.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from flowgraph.node import Input, Node, Output, Param, node

__all__ = ["Structure", "load_json", "MEMBER_KINDS", "material_EA"]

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
        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731
        pos = np.array(self.positions, dtype=float)
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise ValueError(f"positions must be an N x 3 array, got shape {pos.shape}")
        if not np.all(np.isfinite(pos)):
            raise ValueError("positions contain NaN or infinite values")
        n = len(pos)
        mem = np.array(self.members, dtype=np.int64).reshape(-1, 2) if len(self.members) else np.zeros((0, 2), np.int64)
        b = len(mem)
        if b and (mem.min() < 0 or mem.max() >= n):
            bad = int(np.flatnonzero((mem < 0).any(1) | (mem >= n).any(1))[0])
            raise ValueError(f"member {bad} joins nodes {tuple(mem[bad])}, but there are {n} nodes")
        if b and np.any(mem[:, 0] == mem[:, 1]):
            bad = int(np.flatnonzero(mem[:, 0] == mem[:, 1])[0])
            raise ValueError(f"member {bad} joins node {mem[bad, 0]} to itself")
        set_("positions", _frozen(pos, float))
        set_("members", _frozen(mem, np.int64))
        names = _strings(self.names) if self.names else tuple(f"N{i}" for i in range(n))
        if len(names) != n:
            raise ValueError(f"{len(names)} names for {n} nodes")
        if len(set(names)) != n:
            dup = next(x for x in names if names.count(x) > 1)
            raise ValueError(f"node name {dup!r} is used twice")
        set_("names", names)
        kinds = _strings(self.kinds) if self.kinds else ("cable",) * b
        for label, seq in (("kinds", kinds),):
            if len(seq) != b:
                raise ValueError(f"{len(seq)} {label} for {b} members")
        bad_kind = next((k for k in kinds if k not in MEMBER_KINDS), None)
        if bad_kind is not None:
            raise ValueError(f"member kind {bad_kind!r} is not one of {', '.join(MEMBER_KINDS)}")
        set_("kinds", kinds)
        groups = _strings(self.groups) if self.groups else kinds
        classes = _strings(self.classes) if self.classes else groups
        for label, seq in (("groups", groups), ("classes", classes)):
            if len(seq) != b:
                raise ValueError(f"{len(seq)} {label} for {b} members")
        set_("groups", groups)
        set_("classes", classes)
        rest = np.full(b, np.nan) if self.rest_lengths is None else np.array(self.rest_lengths, dtype=float).reshape(-1)
        ea = np.full(b, np.nan) if self.EA is None else np.broadcast_to(np.array(self.EA, dtype=float), (b,))
        for label, arr in (("rest_lengths", rest), ("EA", ea)):
            if arr.shape != (b,):
                raise ValueError(f"{label} must have one value per member ({b}), got shape {arr.shape}")
        if np.any(rest <= 0):
            raise ValueError(f"rest lengths must be positive (member {int(np.flatnonzero(rest <= 0)[0])})")
        if np.any(ea <= 0):
            raise ValueError(f"EA must be positive (member {int(np.flatnonzero(ea <= 0)[0])})")
        set_("rest_lengths", _frozen(rest, float))
        set_("EA", _frozen(ea, float))
        fixed = np.zeros(n, bool) if self.fixed is None else np.array(self.fixed, dtype=bool).reshape(-1)
        if fixed.shape != (n,):
            raise ValueError(f"fixed must have one flag per node ({n}), got shape {fixed.shape}")
        set_("fixed", _frozen(fixed, bool))
        if self.force_density is not None:
            q = np.array(self.force_density, dtype=float).reshape(-1)
            if q.shape != (b,):
                raise ValueError(f"force_density must have one value per member ({b}), got shape {q.shape}")
            set_("force_density", _frozen(q, float))
        plates = tuple((str(name), tuple(int(i) for i in idx)) for name, idx in self.plates)
        for name, idx in plates:
            if len(idx) < 3 or min(idx) < 0 or max(idx) >= n:
                raise ValueError(f"plate {name!r} needs at least 3 valid node indices, got {idx}")
        set_("plates", plates)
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
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=1) + "\n")
        os.replace(tmp, path)
        return path.resolve()

    # ------------------------------------------------------------------ mesh
    def to_mesh(self, *, strut_radius: float | None = None, cable_radius: float | None = None,
                plate_thickness: float | None = None, sections: int = 12, plates: bool = True) -> Any:
        """A ``trimesh.Trimesh`` for viewing: struts as cylinders, cables as thin tubes, plates as slabs.

        Radii default to fractions of the median member length.  Each part is
        coloured by kind (struts dark grey, cables orange, tendons blue, plates
        light grey).
        """
        import trimesh

        scale = float(np.median(self.lengths())) if self.member_count else 1.0
        strut_radius = scale * 0.02 if strut_radius is None else strut_radius
        cable_radius = scale * 0.006 if cable_radius is None else cable_radius
        plate_thickness = scale * 0.02 if plate_thickness is None else plate_thickness
        colours = {"strut": (60, 60, 60, 255), "cable": (230, 120, 30, 255), "tendon": (40, 90, 200, 255)}
        parts = []
        for kind, radius in (("strut", strut_radius), ("cable", cable_radius), ("tendon", cable_radius)):
            m = self.mask(kind=kind)
            if m.any():
                parts.append(_tubes(self.positions[self.members[m, 0]], self.positions[self.members[m, 1]],
                                    radius, sections, colours[kind]))
        if plates:
            for _, idx in self.plates:
                parts.append(_slab(self.positions[list(idx)], plate_thickness, (200, 200, 200, 255)))
        if not parts:
            raise ValueError("the structure has no members or plates to draw")
        return trimesh.util.concatenate(parts)

    def export_mesh(self, path: str | os.PathLike[str], **options: Any) -> Path:
        """Write the mesh to ``path``; the format comes from the suffix: .stl, .obj, .ply or .glb."""
        path = Path(path)
        fmt = path.suffix.lower().lstrip(".")
        if fmt not in MESH_FORMATS:
            raise ValueError(f"{path}: unsupported mesh format {path.suffix!r} (use {', '.join('.' + f for f in MESH_FORMATS)})")
        mesh = self.to_mesh(**options)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        mesh.export(str(tmp), file_type=fmt)
        os.replace(tmp, path)
        return path.resolve()


MESH_FORMATS = ("stl", "obj", "ply", "glb")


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


def _tubes(a: np.ndarray, b: np.ndarray, radius: float, sections: int, colour: Sequence[int]) -> Any:
    """Closed cylinders from every a[k] to b[k], built in one vectorised pass."""
    import trimesh

    axis = b - a
    length = np.linalg.norm(axis, axis=1)
    keep = length > 0
    a, axis, length = a[keep], axis[keep], length[keep]
    u = axis / length[:, None]
    # any vector not parallel to u, then an orthonormal frame (u, e1, e2)
    helper = np.where(np.abs(u[:, [2]]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    e1 = np.cross(u, helper)
    e1 /= np.linalg.norm(e1, axis=1)[:, None]
    e2 = np.cross(u, e1)
    t = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    ring = radius * (np.cos(t)[None, :, None] * e1[:, None, :] + np.sin(t)[None, :, None] * e2[:, None, :])
    bottom = a[:, None, :] + ring
    top = bottom + axis[:, None, :]
    k = len(a)
    verts = np.concatenate([bottom, top, a[:, None, :], (a + axis)[:, None, :]], axis=1)  # (k, 2s+2, 3)
    s = sections
    j = np.arange(s)
    jn = (j + 1) % s
    side = np.concatenate([np.stack([j, jn, s + j], 1), np.stack([jn, s + jn, s + j], 1)])
    cap0 = np.stack([np.full(s, 2 * s), jn, j], 1)
    cap1 = np.stack([np.full(s, 2 * s + 1), s + j, s + jn], 1)
    local = np.concatenate([side, cap0, cap1])
    faces = (local[None, :, :] + (np.arange(k) * (2 * s + 2))[:, None, None]).reshape(-1, 3)
    mesh = trimesh.Trimesh(verts.reshape(-1, 3), faces, process=False)
    mesh.visual.face_colors = colour
    return mesh


def _slab(points: np.ndarray, thickness: float, colour: Sequence[int]) -> Any:
    """A convex polygonal slab through ``points`` (projected on their best-fit plane)."""
    import trimesh

    centre = points.mean(0)
    _, _, vt = np.linalg.svd(points - centre)
    normal = vt[2]
    e1, e2 = vt[0], vt[1]
    flat = np.stack([(points - centre) @ e1, (points - centre) @ e2], 1)
    order = np.argsort(np.arctan2(flat[:, 1], flat[:, 0]))
    ring = centre + flat[order, :1] * e1 + flat[order, 1:] * e2
    k = len(ring)
    verts = np.concatenate([ring - normal * thickness / 2, ring + normal * thickness / 2,
                            [centre - normal * thickness / 2, centre + normal * thickness / 2]])
    j = np.arange(k)
    jn = (j + 1) % k
    faces = np.concatenate([np.stack([np.full(k, 2 * k), jn, j], 1), np.stack([np.full(k, 2 * k + 1), k + j, k + jn], 1),
                            np.stack([j, jn, k + j], 1), np.stack([jn, k + jn, k + j], 1)])
    mesh = trimesh.Trimesh(verts, faces, process=False)
    mesh.visual.face_colors = colour
    return mesh


def load_json(path: str | os.PathLike[str]) -> Structure:
    """Read a structure written by :meth:`Structure.save_json`."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}:{exc.lineno}:{exc.colno}: not valid JSON: {exc.msg}") from None
    return Structure.from_dict(data, source=str(path))


# ------------------------------------------------------------------ nodes
@node("structure.info", outputs={"summary": Output(type=str), "nodes": Output(type=int),
                                 "members": Output(type=int), "counts": Output(type=dict)})
def info(structure: Structure = Input(doc="any structure")) -> dict[str, Any]:
    """Node and member counts per group, and a readable summary."""
    counts = structure.counts()
    return {"summary": structure.summary(), "nodes": counts["nodes"], "members": counts["members"],
            "counts": counts}


class Save(Node):
    """Write a structure as JSON whenever it changes (atomically); outputs the absolute path."""

    type_name = "structure.save"
    path = Param(type=str, doc="file to write, .json (relative to the graph file)")
    structure = Input(type=Structure, doc="the structure to save")
    file = Output(type=str, doc="absolute path of the file written")

    def compute(self, structure: Structure) -> str:
        return str(structure.save_json(os.path.join(self.base_dir, os.path.expanduser(self.params["path"]))))


class Load(Node):
    """Read a structure from a JSON file written by ``structure.save``."""

    type_name = "structure.load"
    path = Param(type=str, doc="file to read (relative to the graph file)")
    structure = Output(type=Structure)

    def compute(self) -> Structure:
        return load_json(os.path.join(self.base_dir, os.path.expanduser(self.params["path"])))


class ExportMesh(Node):
    """Write a viewable mesh of a structure: .stl, .obj, .ply or .glb (from the path's suffix)."""

    type_name = "structure.export_mesh"
    path = Param(type=str, doc="file to write; its suffix picks the format")
    strut_radius = Param(0.0, type=float, unit="m", doc="strut cylinder radius (0: 2 % of the median member length)")
    cable_radius = Param(0.0, type=float, unit="m", doc="cable tube radius (0: 0.6 % of the median member length)")
    plates = Param(True, type=bool, doc="draw the structure's plates")
    structure = Input(type=Structure, doc="the structure to draw")
    file = Output(type=str, doc="absolute path of the file written")

    def setup(self) -> None:
        fmt = Path(self.params["path"]).suffix.lower().lstrip(".")
        if fmt not in MESH_FORMATS:
            raise ValueError(f"unsupported mesh format {fmt!r} (use {', '.join(MESH_FORMATS)})")
        for p in ("strut_radius", "cable_radius"):
            if self.params[p] < 0:
                raise ValueError(f"{p} must be >= 0, got {self.params[p]}")

    def compute(self, structure: Structure) -> str:
        p = self.params
        path = os.path.join(self.base_dir, os.path.expanduser(p["path"]))
        return str(structure.export_mesh(path, strut_radius=p["strut_radius"] or None,
                                         cable_radius=p["cable_radius"] or None, plates=p["plates"]))
