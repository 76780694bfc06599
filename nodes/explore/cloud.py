"""The occupied voxels as files a viewer opens: a PLY point cloud and a GLB scene.

* **PLY** (binary little-endian, written here with numpy): one vertex per occupied voxel at its
  centre, with ``red green blue`` (uchar, the colour by height), ``probability`` (float, the
  voxel's occupancy probability) and, when the map keeps one, ``temperature`` (float, degC, nan
  where no warm reading).  trimesh, CloudCompare, MeshLab and Open3D read it.
* **GLB** through trimesh: a box per voxel (so any glTF viewer shows solid voxels) while there
  are at most :data:`MAX_BOXES` of them, else one point per voxel (a glTF ``POINTS`` primitive).
  glTF cannot hold an empty scene: with no occupied voxel, no GLB is written (and an old one at
  the path is removed, so no stale map is left beside the new state).

Colours by height use matplotlib's ``viridis`` from the lowest to the highest occupied voxel
(:func:`height_range`; the figure's colour bar is the same scale), recorded in the PLY's comments.  Both writes are atomic
(:func:`.store.atomic_write`).  matplotlib and trimesh are imported only when writing.
"""
from __future__ import annotations

import os
from typing import Any, Sequence

import numpy as np

from .store import atomic_write

__all__ = ["height_range", "height_colours", "write_ply", "read_ply_vertices", "write_glb", "MAX_BOXES"]

#: above this many voxels, the GLB holds points instead of boxes (12 triangles a box)
MAX_BOXES = 20_000


def height_range(z: Any, voxel: float) -> tuple[float, float]:
    """The colour scale's heights: the voxels' lowest and highest centre (at least a voxel apart)."""
    z = np.asarray(z, dtype=float).reshape(-1)
    if z.size == 0:
        return 0.0, float(voxel)
    lo, hi = float(z.min()), float(z.max())
    return (lo, hi) if hi - lo >= voxel else (0.5 * (lo + hi) - 0.5 * voxel, 0.5 * (lo + hi) + 0.5 * voxel)


def height_colours(z: Any, z_range: Sequence[float], cmap: str = "viridis") -> np.ndarray:
    """RGBA colours (K, 4) uint8 of heights ``z`` on the colour map over ``z_range`` (clipped)."""
    from matplotlib import colormaps

    z = np.asarray(z, dtype=float).reshape(-1)
    lo, hi = float(z_range[0]), float(z_range[1])
    scale = (z - lo) / (hi - lo) if hi > lo else np.zeros_like(z)
    return (colormaps[cmap](np.clip(scale, 0.0, 1.0)) * 255).round().astype(np.uint8)


def write_ply(path: str, points: Any, colours: Any, probability: Any,
              temperature: Any = None, comment: str = "") -> str:
    """Write points (K, 3) with RGB(A) colours, a probability and optionally a temperature; return the path."""
    p = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    k = len(p)
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1"),
              ("probability", "<f4")]
    if temperature is not None:
        fields.append(("temperature", "<f4"))
    rows = np.empty(k, dtype=fields)
    rows["x"], rows["y"], rows["z"] = p[:, 0], p[:, 1], p[:, 2]
    c = np.asarray(colours, dtype=np.uint8).reshape(k, 4 if k == 0 else -1)
    rows["red"], rows["green"], rows["blue"] = c[:, 0], c[:, 1], c[:, 2]
    rows["probability"] = np.asarray(probability, dtype=np.float32).reshape(k)
    if temperature is not None:
        rows["temperature"] = np.asarray(temperature, dtype=np.float32).reshape(k)
    names = {"<f4": "float", "u1": "uchar"}
    header = ["ply", "format binary_little_endian 1.0"]
    header += [f"comment {line}" for line in comment.splitlines() if line.strip()]
    header.append(f"element vertex {k}")
    header += [f"property {names[t]} {n}" for n, t in fields]
    header.append("end_header")
    data = ("\n".join(header) + "\n").encode("ascii") + rows.tobytes()
    return atomic_write(path, lambda fh: fh.write(data))


def _boxes(centres: np.ndarray, size: float, colours: np.ndarray) -> Any:
    """One axis-aligned cube per centre, as a single trimesh (8 vertices and 12 faces a cube)."""
    import trimesh

    unit = trimesh.creation.box((1.0, 1.0, 1.0))
    corners = np.asarray(unit.vertices)          # (8, 3), +-0.5
    faces = np.asarray(unit.faces)               # (12, 3)
    k = len(centres)
    vertices = (centres[:, None, :] + size * corners[None, :, :]).reshape(-1, 3)
    all_faces = (faces[None, :, :] + 8 * np.arange(k)[:, None, None]).reshape(-1, 3)
    vertex_colours = np.repeat(colours, 8, axis=0)
    return trimesh.Trimesh(vertices=vertices, faces=all_faces, vertex_colors=vertex_colours, process=False)


def write_glb(path: str, points: Any, colours: Any, voxel: float | None = None) -> str | None:
    """Write a GLB of the voxels (boxes of edge ``voxel`` while few, else points); return the path.

    With no points nothing is written, any file at ``path`` is removed, and None is returned.
    """
    import trimesh

    p = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(p) == 0:
        try:
            os.remove(path)
        except FileNotFoundError:
            pass
        return None
    c = np.asarray(colours, dtype=np.uint8).reshape(len(p), -1)
    if voxel is not None and len(p) <= MAX_BOXES:
        geometry = _boxes(p, float(voxel), c)
    else:
        geometry = trimesh.PointCloud(p, colors=c)
    data = trimesh.Scene(geometry).export(file_type="glb")
    return atomic_write(path, lambda fh: fh.write(data))


def read_ply_vertices(path: str) -> np.ndarray:
    """The vertex rows of a PLY written by :func:`write_ply` (a structured array), without trimesh."""
    raw = open(path, "rb").read()
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    header = raw[:end].decode("ascii").splitlines()
    types = {"float": "<f4", "uchar": "u1"}
    fields = [(line.split()[2], types[line.split()[1]]) for line in header if line.startswith("property ")]
    count = int(next(line.split()[2] for line in header if line.startswith("element vertex")))
    return np.frombuffer(raw, dtype=fields, count=count, offset=end)
