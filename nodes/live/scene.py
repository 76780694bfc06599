"""The simulated world as a file: obstacles and warm targets, their poses and temperatures.

Design: one world model for every back-end and viewer.  A scene file (YAML) lists objects, each a
primitive (``box``, ``sphere``, ``cylinder``) or a ``mesh`` file, placed by a ``position`` (m) and
a ``rotation`` (deg about x, then y, then z, in the base frame), optionally warm (``temperature``,
degC: a target the thermometer sees).  :func:`load_scene` reads it into a :class:`Scene` (frozen;
meshes in the base frame, metres), which the mock board, the emulator's sensor feeder
(:mod:`.world` casts their rays against it), the host's physics (``goals.collide`` on its
``meshes``) and the studio's viewport all take.  A bad file is refused with its file, line and
field (``flowgraph.yamlsource`` keeps where each value was written).

Example (``graphs/scenes/explore.yaml``)::

    scene: 1
    ambient: 22.5
    objects:
      - {name: wall, box: [0.6, 0.02, 0.4], position: [0, 0.2, 0.2]}
      - {name: cup, cylinder: {radius: 0.04, height: 0.1}, position: [0.1, 0, 0.3], temperature: 55}
      - {name: shelf, mesh: wall.stl, scale: 1.0, rotation: [0, 90, 0]}

Ray queries are vectorised over rays and triangles (Moller and Trumbore 1997): the thermometer
casts a cone of rays every sensor update, so one call answers them all.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any, Optional, Sequence

import numba
import numpy as np

from flowgraph import Input, Node, Output, Param
from flowgraph.errors import GraphError, GraphValidationError, Location

__all__ = ["SceneObject", "Scene", "load_scene", "parse_scene", "default_scene", "scene_from_obstacles",
           "SceneError", "ray_triangles", "SceneLoad", "SCENE_DOC", "scene_path"]

#: the scene file format's version (the ``scene:`` key)
SCENE_VERSION = 1

_PRIMITIVES = ("box", "sphere", "cylinder", "mesh")
_OBJECT_KEYS = frozenset(_PRIMITIVES + ("name", "position", "rotation", "temperature", "scale", "sections"))


class SceneError(GraphValidationError):
    """A scene file that cannot be used: every problem with its file, line and field."""


@dataclass(frozen=True, eq=False)
class SceneObject:
    """One obstacle: a triangle mesh in the base frame (m) and its temperature (degC; None: ambient)."""

    name: str
    mesh: Any                      # trimesh.Trimesh
    temperature: Optional[float] = None

    @property
    def triangles(self) -> np.ndarray:
        return np.asarray(self.mesh.triangles, float)


@dataclass(frozen=True, eq=False)
class Scene:
    """Obstacles and warm targets around the robot, and the ambient temperature (a value on wires).

    Compared by identity (``eq=False``): a new file read is a new scene.
    """

    objects: tuple[SceneObject, ...] = ()
    ambient: float = 22.5
    source: str = ""

    def __post_init__(self) -> None:
        tris = [o.triangles for o in self.objects]
        owner = [np.full(len(t), i) for i, t in enumerate(tris)]
        object.__setattr__(self, "_tris", np.concatenate(tris) if tris else np.zeros((0, 3, 3)))
        object.__setattr__(self, "_owner", np.concatenate(owner) if owner else np.zeros(0, int))

    @property
    def meshes(self) -> list[Any]:
        """The objects' meshes (for ``goals.collide``)."""
        return [o.mesh for o in self.objects]

    @property
    def obstacles(self) -> list[tuple[Any, Optional[float]]]:
        """``[(mesh, temperature)]``: the older obstacle list form."""
        return [(o.mesh, o.temperature) for o in self.objects]

    def raycast(self, origins: Any, directions: Any, max_distance: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
        """Distance along each ray (``inf`` if it hits nothing within ``max_distance``) and the object hit (-1: none).

        ``origins`` and ``directions`` are (n, 3) or (3,) (unit directions).

        >>> import trimesh
        >>> s = Scene((SceneObject("plate", trimesh.creation.box((1, 1, 0.1))),))
        >>> d, i = s.raycast([0, 0, -1], [[0, 0, 1], [0, 0, -1]])
        >>> d.tolist(), i.tolist()
        ([0.95, inf], [0, -1])
        """
        o = np.atleast_2d(np.asarray(origins, float))
        d = np.atleast_2d(np.asarray(directions, float))
        o, d = np.broadcast_arrays(o, d)
        dist, tri = ray_triangles(self._tris, o, d, max_distance)
        return dist, np.where(tri >= 0, self._owner[np.maximum(tri, 0)] if len(self._owner) else -1, -1)

    def temperature_of(self, index: np.ndarray) -> np.ndarray:
        """Temperatures (degC) of the objects hit (``raycast``'s indices): the ambient where none or not warm."""
        temps = np.array([self.ambient if o.temperature is None else o.temperature for o in self.objects] + [self.ambient])
        return temps[np.where(np.asarray(index) >= 0, index, len(self.objects))]

    def segments_hit(self, points: Any) -> bool:
        """Whether the polyline through ``points`` (k, 3) crosses any object's surface."""
        p = np.asarray(points, float)
        seg = p[1:] - p[:-1]
        length = np.linalg.norm(seg, axis=1)
        ok = length > 0
        if not ok.any() or len(self._tris) == 0:
            return False
        dist, _ = ray_triangles(self._tris, p[:-1][ok], seg[ok] / length[ok, None], math.inf)
        return bool(np.any(dist <= length[ok]))

    def flowgraph_preview(self) -> dict[str, Any]:
        """The objects as meshes for ``flowgraph studio``'s viewport (base frame, m)."""
        meshes = [mesh_preview(o.mesh) for o in self.objects]
        return {"points": [], "segments": [], "fixed": [], "plates": [], "rays": [], "meshes": meshes,
                "value_name": None, "units": ""}


#: meshes with more faces than this are previewed as their bounding box
PREVIEW_FACES = 20_000


def mesh_preview(mesh: Any) -> dict[str, Any]:
    """A mesh as the studio's viewport draws it: vertices and faces (a big one as its bounding box)."""
    if len(mesh.faces) > PREVIEW_FACES:
        mesh = mesh.bounding_box
    return {"vertices": np.asarray(mesh.vertices, float).tolist(), "faces": np.asarray(mesh.faces).tolist()}


def ray_triangles(tris: np.ndarray, origins: np.ndarray, directions: np.ndarray,
                  max_distance: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hit of each ray on (t, 3, 3) triangles: distances (n,) (inf: none) and triangle indices (n,) (-1).

    Moller-Trumbore over all rays and triangles, compiled (numba): the thermometer's 160 rays
    against a few hundred triangles take well under a millisecond, where numpy's (n, t, 3)
    temporaries took some 10 ms.
    """
    o = np.ascontiguousarray(origins, dtype=np.float64).reshape(-1, 3)
    d = np.ascontiguousarray(directions, dtype=np.float64).reshape(-1, 3)
    t = np.ascontiguousarray(tris, dtype=np.float64).reshape(-1, 3, 3)
    best = np.full(len(o), math.inf)
    which = np.full(len(o), -1, dtype=np.int64)
    if len(t) and len(o):
        _moller_trumbore(t, o, d, float(max_distance), best, which)
    return np.round(best, 12), which


@numba.njit(cache=True)
def _moller_trumbore(tris, origins, dirs, max_distance, best, which):  # noqa: ANN001 - numba kernel
    for r in range(origins.shape[0]):
        ox, oy, oz = origins[r, 0], origins[r, 1], origins[r, 2]
        dx, dy, dz = dirs[r, 0], dirs[r, 1], dirs[r, 2]
        nearest = math.inf
        hit = -1
        for k in range(tris.shape[0]):
            ax, ay, az = tris[k, 0, 0], tris[k, 0, 1], tris[k, 0, 2]
            e1x, e1y, e1z = tris[k, 1, 0] - ax, tris[k, 1, 1] - ay, tris[k, 1, 2] - az
            e2x, e2y, e2z = tris[k, 2, 0] - ax, tris[k, 2, 1] - ay, tris[k, 2, 2] - az
            px, py, pz = dy * e2z - dz * e2y, dz * e2x - dx * e2z, dx * e2y - dy * e2x
            det = e1x * px + e1y * py + e1z * pz
            if abs(det) <= 1e-12:
                continue
            inv = 1.0 / det
            tx, ty, tz = ox - ax, oy - ay, oz - az
            u = (tx * px + ty * py + tz * pz) * inv
            if u < 0.0 or u > 1.0:
                continue
            qx, qy, qz = ty * e1z - tz * e1y, tz * e1x - tx * e1z, tx * e1y - ty * e1x
            v = (dx * qx + dy * qy + dz * qz) * inv
            if v < 0.0 or u + v > 1.0:
                continue
            dist = (e2x * qx + e2y * qy + e2z * qz) * inv
            if 1e-9 < dist <= max_distance and dist < nearest:
                nearest = dist
                hit = k
        best[r] = nearest
        which[r] = hit


# ------------------------------------------------------------------------------------------ reading
def _rotation(rpy_deg: Sequence[float]) -> np.ndarray:
    """Rotation about x, then y, then z (extrinsic, degrees) as a 3 x 3 matrix."""
    rx, ry, rz = (math.radians(float(a)) for a in rpy_deg)
    cx, sx, cy, sy, cz, sz = math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry), math.cos(rz), math.sin(rz)
    X = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Y = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Z = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Z @ Y @ X


class _Problems:
    def __init__(self, filename: str, where: Any):
        self.filename, self.where, self.errors = filename, where, []

    def add(self, message: str, path: tuple) -> None:
        loc = self.where.value(path) if self.where is not None else Location(self.filename)
        self.errors.append(GraphError(message, loc, ".".join(str(p) for p in path)))


def _vector(v: Any, n: int, what: str, path: tuple, bad: _Problems, *, positive: bool = False) -> np.ndarray | None:
    if isinstance(v, (int, float)) and not isinstance(v, bool) and n == 1:
        v = [v]
    if (not isinstance(v, list) or len(v) != n
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)):
        bad.add(f"{what}: expected {n} finite number{'s' if n > 1 else ''}, got {v!r}", path)
        return None
    a = np.array(v, float)
    if positive and not (a > 0).all():
        bad.add(f"{what}: must be > 0, got {v!r}", path)
        return None
    return a


def _shape(obj: dict, base_dir: str, path: tuple, bad: _Problems) -> Any:
    import trimesh
    kinds = [k for k in _PRIMITIVES if k in obj]
    if len(kinds) != 1:
        bad.add(f"an object needs exactly one of {', '.join(_PRIMITIVES)}" + (f" (has {', '.join(kinds)})" if kinds else ""),
                path)
        return None
    kind = kinds[0]
    spec, at = obj[kind], path + (kind,)
    if kind == "box":
        size = _vector(spec, 3, "box: size [x, y, z] in m", at, bad, positive=True)
        return None if size is None else trimesh.creation.box(size)
    if kind == "sphere":
        r = _vector(spec.get("radius") if isinstance(spec, dict) else spec, 1, "sphere: radius in m", at, bad, positive=True)
        return None if r is None else trimesh.creation.icosphere(subdivisions=2, radius=float(r[0]))
    if kind == "cylinder":
        if not isinstance(spec, dict) or set(spec) - {"radius", "height"}:
            bad.add(f"cylinder: expected {{radius: m, height: m}}, got {spec!r}", at)
            return None
        r = _vector(spec.get("radius"), 1, "cylinder: radius in m", at + ("radius",), bad, positive=True)
        h = _vector(spec.get("height"), 1, "cylinder: height in m", at + ("height",), bad, positive=True)
        sections = obj.get("sections", 32)
        return None if r is None or h is None else trimesh.creation.cylinder(float(r[0]), float(h[0]), sections=int(sections))
    if not isinstance(spec, str) or not spec:
        bad.add(f"mesh: expected a file path, got {spec!r}", at)
        return None
    file = os.path.join(base_dir, os.path.expanduser(spec))
    try:
        mesh = trimesh.load(file, force="mesh")
    except Exception as exc:
        bad.add(f"mesh: cannot read {file}: {type(exc).__name__}: {exc}", at)
        return None
    if len(getattr(mesh, "faces", ())) == 0:
        bad.add(f"mesh: {file} has no faces", at)
        return None
    return mesh


def parse_scene(data: Any, filename: str = "<scene>", where: Any = None) -> Scene:
    """A :class:`Scene` from parsed YAML data (``where``: its :class:`~flowgraph.yamlsource.SourceMap`).

    Raises
    ------
    SceneError
        Naming the file, line and field of every problem.
    """
    bad = _Problems(filename, where)
    base_dir = os.path.dirname(os.path.abspath(filename)) if not filename.startswith("<") else os.getcwd()
    if not isinstance(data, dict):
        bad.add("a scene file is a mapping with 'scene: 1' and 'objects'", ())
        raise SceneError(bad.errors)
    for key in sorted(set(data) - {"scene", "ambient", "objects", "description"}):
        bad.add(f"unknown key {key!r} (expected scene, ambient, objects, description)", (key,))
    if data.get("scene") != SCENE_VERSION:
        bad.add(f"'scene: {SCENE_VERSION}' is required (the format's version), got {data.get('scene')!r}", ("scene",))
    ambient = data.get("ambient", 22.5)
    if not isinstance(ambient, (int, float)) or isinstance(ambient, bool) or not -50 <= ambient <= 200:
        bad.add(f"ambient: expected a temperature in degC (-50..200), got {ambient!r}", ("ambient",))
        ambient = 22.5
    items = data.get("objects", [])
    if not isinstance(items, list):
        bad.add("objects: expected a list of objects", ("objects",))
        items = []
    objects, names = [], set()
    for i, obj in enumerate(items):
        path = ("objects", i)
        if not isinstance(obj, dict):
            bad.add(f"an object is a mapping (box/sphere/cylinder/mesh, position, ...), got {obj!r}", path)
            continue
        for key in sorted(set(obj) - _OBJECT_KEYS):
            bad.add(f"unknown key {key!r} (expected {', '.join(sorted(_OBJECT_KEYS))})", path + (key,))
        name = obj.get("name", f"object {i}")
        if not isinstance(name, str) or name in names:
            bad.add(f"name: expected a unique string, got {name!r}", path + ("name",))
            name = f"object {i}"
        names.add(name)
        mesh = _shape(obj, base_dir, path, bad)
        scale = _vector(obj.get("scale", 1.0), 1, "scale", path + ("scale",), bad, positive=True)
        pos = _vector(obj.get("position", [0, 0, 0]), 3, "position [x, y, z] in m", path + ("position",), bad)
        rot = _vector(obj.get("rotation", [0, 0, 0]), 3, "rotation [rx, ry, rz] in deg", path + ("rotation",), bad)
        temp = obj.get("temperature")
        if temp is not None and (not isinstance(temp, (int, float)) or isinstance(temp, bool) or not -50 <= temp <= 500):
            bad.add(f"temperature: expected degC (-50..500) or null, got {temp!r}", path + ("temperature",))
            temp = None
        if mesh is None or scale is None or pos is None or rot is None:
            continue
        T = np.eye(4)
        T[:3, :3] = _rotation(rot) * float(scale[0])
        T[:3, 3] = pos
        mesh = mesh.copy()
        mesh.apply_transform(T)
        objects.append(SceneObject(str(name), mesh, None if temp is None else float(temp)))
    if bad.errors:
        raise SceneError(bad.errors)
    return Scene(tuple(objects), float(ambient), filename)


def load_scene(path: str | os.PathLike[str]) -> Scene:
    """Read a scene file (see the module docstring).

    Raises
    ------
    SceneError
        The file is missing, not YAML, or has a bad field (each with its line).
    """
    from flowgraph.yamlsource import parse_yaml
    filename = os.fspath(path)
    try:
        with open(filename, encoding="utf-8") as f:
            text = f.read()
    except OSError as exc:
        raise SceneError([GraphError(f"cannot read the scene file: {exc.strerror or exc}", Location(filename))]) from None
    try:
        data, where = parse_yaml(text, filename)
    except GraphValidationError as exc:
        raise SceneError(exc.errors) from None
    return parse_scene(data, filename, where)


def default_scene() -> Scene:
    """A 1 m square plate, 20 mm thick, its underside 0.45 m above the base (no temperature)."""
    import trimesh
    plate = trimesh.creation.box((1.0, 1.0, 0.02))
    plate.apply_translation([0, 0, 0.46])
    return Scene((SceneObject("plate", plate),), 22.5, "<default>")


def scene_from_obstacles(obstacles: Sequence[tuple[Any, Optional[float]]], ambient: float = 22.5) -> Scene:
    """A scene from ``[(mesh, temperature or None)]`` (the older form)."""
    return Scene(tuple(SceneObject(f"obstacle {i}", m, None if t is None else float(t))
                       for i, (m, t) in enumerate(obstacles)), float(ambient), "<obstacles>")


#: the ``scene`` param of the live nodes (``sensor.in``, ``serial.out``)
SCENE_DOC = ("a simulated board's world (mock, sim): a scene file of obstacles and warm targets, relative to the "
             "graph file ('': a plate 0.45 m above the base); a real board ignores it")


def scene_path(node: Node) -> str | None:
    """The absolute path of a live node's ``scene`` param (None when empty)."""
    scene = str(node.params.get("scene") or "")
    return os.path.abspath(os.path.join(node.base_dir, os.path.expanduser(scene))) if scene else None


class SceneLoad(Node):
    """Read a scene file: the obstacles and warm targets around the robot, one world for every back-end.

    ``scene`` goes to a viewer; ``meshes`` to ``goals.collide`` (contact in the physics); ``path``
    (absolute) to the live nodes' ``scene`` param of a simulated board.
    """

    type_name = "scene.load"
    path = Param(type=str, doc="the scene file (YAML), relative to the graph file")
    scene = Output(type=Scene, doc="the scene (objects in the base frame, m)")
    meshes = Output(type=list, doc="the objects' meshes (trimesh), for goals.collide")
    names = Output(type=list, doc="the objects' names")
    file = Output(type=str, doc="the scene file's absolute path")

    def compute(self) -> dict[str, Any]:
        file = os.path.join(self.base_dir, os.path.expanduser(str(self.params["path"])))
        scene = load_scene(file)
        return {"scene": scene, "meshes": scene.meshes, "names": [o.name for o in scene.objects],
                "file": os.path.abspath(file)}
