"""Meshes of a structure for any viewer: struts as cylinders, cables and tendons as tubes, plates as slabs.

Design: :func:`structure_mesh` builds one ``trimesh.Trimesh`` from vectorised
parts (all members of one kind in a single pass, :func:`_tubes`; one convex
slab per plate, :func:`_slab`), coloured by kind; :func:`export_mesh` writes
it atomically in the format its suffix names (``MESH_FORMATS``).  trimesh
is imported only here, and only when a mesh is made.  ``Structure.to_mesh``
and ``Structure.export_mesh`` are these two functions.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from flowgraph.atomic import atomic_path

if TYPE_CHECKING:
    from .model import Structure

__all__ = ["MESH_FORMATS", "structure_mesh", "export_mesh"]

MESH_FORMATS = ("stl", "obj", "ply", "glb")
COLOURS = {"strut": (60, 60, 60, 255), "cable": (230, 120, 30, 255), "tendon": (40, 90, 200, 255),
           "plate": (200, 200, 200, 255)}


def structure_mesh(structure: "Structure", *, strut_radius: float | None = None, cable_radius: float | None = None,
                   plate_thickness: float | None = None, sections: int = 12, plates: bool = True) -> Any:
    """A ``trimesh.Trimesh`` for viewing: struts as cylinders, cables as thin tubes, plates as slabs.

    Radii default to fractions of the median member length.  Each part is
    coloured by kind (struts dark grey, cables orange, tendons blue, plates
    light grey).
    """
    import trimesh

    s = structure
    scale = float(np.median(s.lengths())) if s.member_count else 1.0
    strut_radius = scale * 0.02 if strut_radius is None else strut_radius
    cable_radius = scale * 0.006 if cable_radius is None else cable_radius
    plate_thickness = scale * 0.02 if plate_thickness is None else plate_thickness
    parts = []
    for kind, radius in (("strut", strut_radius), ("cable", cable_radius), ("tendon", cable_radius)):
        m = s.mask(kind=kind)
        if m.any():
            parts.append(_tubes(s.positions[s.members[m, 0]], s.positions[s.members[m, 1]],
                                radius, sections, COLOURS[kind]))
    if plates:
        for _, idx in s.plates:
            parts.append(_slab(s.positions[list(idx)], plate_thickness, COLOURS["plate"]))
    if not parts:
        raise ValueError("the structure has no members or plates to draw")
    return trimesh.util.concatenate(parts)


def export_mesh(structure: "Structure", path: str | os.PathLike[str], **options: Any) -> Path:
    """Write the mesh to ``path``; the format comes from the suffix: .stl, .obj, .ply or .glb."""
    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in MESH_FORMATS:
        known = ", ".join("." + f for f in MESH_FORMATS)
        raise ValueError(f"{path}: unsupported mesh format {path.suffix!r} (use {known})")
    mesh = structure_mesh(structure, **options)
    with atomic_path(path) as tmp:      # a temporary beside it (with its suffix), renamed over it
        mesh.export(tmp, file_type=fmt)
    return path.resolve()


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
