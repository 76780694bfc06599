"""Collide: particles kept at least a radius outside triangle meshes (obstacles), open or closed.

A particle inside a closed mesh (generalized winding number > 1/2) or closer than the radius to
its surface moves to ``closest surface point + radius * outward normal`` with weight
``strength``; energy ``1/2 strength |move|^2``.  An open mesh is a surface: particles are kept a
radius away on their side.  The family is evaluated in Python (it queries meshes); the closest
point query is a compiled brute-force kernel with a bounding-box cull (Ericson, Real-Time
Collision Detection 5.1.5; the winding number by Van Oosterom and Strackee's solid angle), fine
for obstacle meshes of up to a few thousand faces.  Newton's Hessian block is the Gauss-Newton
``strength n n^T`` along the move (exact for flat faces), and colliding particles move at most
their radius per Newton step so none tunnels through a face.
"""
from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from flowgraph.node import Input, Node

from .. import ports
from ..goal import CONSTANT, Goal, GoalMoves, Kernel, Pack, freeze, index_array, kernel_helper, per_goal

__all__ = ["Collide"]


@kernel_helper
def closest_on_triangle(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Closest point of triangle abc to p (Ericson, Real-Time Collision Detection, 5.1.5)."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        t = d1 / (d1 - d3)
        return ax + t * abx, ay + t * aby, az + t * abz
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        t = d2 / (d2 - d6)
        return ax + t * acx, ay + t * acy, az + t * acz
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return bx + t * (cx - bx), by + t * (cy - by), bz + t * (cz - bz)
    den = 1.0 / (va + vb + vc)
    v_ = vb * den
    w_ = vc * den
    return ax + abx * v_ + acx * w_, ay + aby * v_ + acy * w_, az + abz * v_ + acz * w_


def _mesh_closest(points, tri, reach, closest, normal, winding):
    """Closest point on a triangle mesh, the face normal there and the winding number, per point.

    tri (T, 3, 3) holds the triangles.  Points farther than ``reach`` from the
    mesh's bounding box get winding 0 and closest = NaN (they cannot touch).
    The generalized winding number (sum of signed solid angles / 4 pi, Van
    Oosterom and Strackee's formula) is ~1 inside a closed mesh, ~0 outside.
    """
    lo = np.empty(3)
    hi = np.empty(3)
    for d in range(3):
        lo[d] = tri[:, :, d].min() - reach
        hi[d] = tri[:, :, d].max() + reach
    for q in range(points.shape[0]):
        px, py, pz = points[q, 0], points[q, 1], points[q, 2]
        winding[q] = 0.0
        if px < lo[0] or py < lo[1] or pz < lo[2] or px > hi[0] or py > hi[1] or pz > hi[2]:
            closest[q, :] = np.nan
            normal[q, :] = np.nan
            continue
        best = np.inf
        omega = 0.0
        for t in range(tri.shape[0]):
            ax, ay, az = tri[t, 0, 0], tri[t, 0, 1], tri[t, 0, 2]
            bx, by, bz = tri[t, 1, 0], tri[t, 1, 1], tri[t, 1, 2]
            cx, cy, cz = tri[t, 2, 0], tri[t, 2, 1], tri[t, 2, 2]
            qx, qy, qz = closest_on_triangle(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz)
            d2 = (qx - px) ** 2 + (qy - py) ** 2 + (qz - pz) ** 2
            if d2 < best:
                best = d2
                closest[q, 0], closest[q, 1], closest[q, 2] = qx, qy, qz
                nx = (by - ay) * (cz - az) - (bz - az) * (cy - ay)
                ny = (bz - az) * (cx - ax) - (bx - ax) * (cz - az)
                nz = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
                nl = math.sqrt(nx * nx + ny * ny + nz * nz)
                if nl > 0.0:
                    normal[q, 0], normal[q, 1], normal[q, 2] = nx / nl, ny / nl, nz / nl
            # solid angle of the triangle seen from p
            ax, ay, az = ax - px, ay - py, az - pz
            bx, by, bz = bx - px, by - py, bz - pz
            cx, cy, cz = cx - px, cy - py, cz - pz
            la = math.sqrt(ax * ax + ay * ay + az * az)
            lb = math.sqrt(bx * bx + by * by + bz * bz)
            lc = math.sqrt(cx * cx + cy * cy + cz * cz)
            det = ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx) + az * (bx * cy - by * cx)
            den = (la * lb * lc + (ax * bx + ay * by + az * bz) * lc + (ax * cx + ay * cy + az * cz) * lb
                   + (bx * cx + by * cy + bz * cz) * la)
            omega += 2.0 * math.atan2(det, den)
        winding[q] = omega / (4.0 * math.pi)


mesh_closest = Kernel(_mesh_closest, signature=None)


class Collide(Goal):
    """Particles kept at least ``radius`` outside triangle meshes (obstacles).

    A particle inside a closed mesh (winding number > 1/2) or closer than the
    radius to its surface moves to ``closest surface point + radius * outward
    normal``, weight ``strength``; energy ``0.5 * strength * |move|^2``.  An
    open mesh is a surface: particles are kept ``radius`` away on their side.
    ``meshes``: trimesh.Trimesh objects, paths trimesh can load, or (vertices,
    faces) pairs.  Closest points are computed by a compiled brute-force
    kernel with a bounding-box cull (fine for obstacle meshes of up to a few
    thousand faces).
    """

    kernel = None                          # queries meshes: evaluated in Python (the mesh query is compiled)
    arity, width = 1, 2
    kind = "collide"

    def __init__(self, indices: Any, meshes: Any, radius: Any = 0.0, strength: Any = 1.0, base_dir: str = "."):
        self.indices = index_array(indices, "indices")
        k = len(self.indices)
        self.radius = per_goal(radius, "radius", k, nonnegative=True)
        self.strength = per_goal(strength, "strength", k, nonnegative=True)
        if not isinstance(meshes, (list, tuple)) or (len(meshes) == 2 and isinstance(meshes, tuple)
                                                      and np.ndim(meshes[1]) == 2):
            meshes = [meshes]
        tris, closed = [], []
        for m in meshes:
            tri, is_closed = _load_mesh(m, base_dir)
            tris.append(tri)
            closed.append(is_closed)
        if not tris:
            raise ValueError("input 'meshes': no obstacle mesh given")
        self.triangles = tuple(tris)
        self.closed = tuple(closed)
        freeze(self.indices, self.radius, self.strength, *self.triangles)

    def __len__(self) -> int:
        return len(self.indices)

    def packed_rows(self) -> tuple[np.ndarray, np.ndarray]:
        return self.indices.reshape(-1, 1), np.column_stack([self.radius, self.strength])

    @classmethod
    def pack(cls, batches: Any, x0: np.ndarray) -> Pack:
        pack = super().pack(batches, x0)
        r = float(pack.params[:, 0].min()) if len(pack) else 0.0
        # colliding particles move at most their radius per Newton step (no tunnelling); 0: the solver's choice
        return Pack(cls, pack.index, pack.params, pack.batches, step_limit=(pack.index[:, 0].copy(), r))

    @classmethod
    def evaluate_python(cls, pack: Pack, x: np.ndarray, mode: int, f: np.ndarray, w: np.ndarray,
                        fabs: np.ndarray, rows: np.ndarray) -> tuple[float, float]:
        energy = 0.0
        if mode == CONSTANT:
            return energy, energy
        for g, _, _ in pack.batches:
            mv = g.moves(x)
            fw = mv.weight[:, None] * mv.move
            np.add.at(f, mv.index, fw)
            np.add.at(w, mv.index, mv.weight)
            energy += 0.5 * float((mv.weight * (mv.move ** 2).sum(1)).sum())
            if fabs.shape[0]:
                np.add.at(fabs, mv.index, np.abs(fw))
        return energy, energy

    @classmethod
    def hessian_python(cls, pack: Pack, x: np.ndarray, slots: np.ndarray, B: np.ndarray) -> None:
        # projection goals: the Gauss-Newton block weight * n n^T along the move (exact for flat faces)
        for g, start, count in pack.batches:
            mv = g.moves(x)
            m = np.linalg.norm(mv.move, axis=1)
            act = (mv.weight > 0) & (m > 0)
            nrm = mv.move[act] / m[act, None]
            s = slots[start:start + count, 0][act]
            np.add.at(B, s, mv.weight[act, None, None] * nrm[:, :, None] * nrm[:, None, :])

    def particles(self) -> np.ndarray:
        return self.indices

    def _key(self) -> tuple:
        return (self.indices, self.radius, self.strength, len(self.triangles), *self.triangles, self.closed)

    def moves(self, x: np.ndarray) -> GoalMoves:
        p = np.ascontiguousarray(x[self.indices])
        k = len(p)
        move = np.zeros((k, 3))
        weight = np.zeros(k)
        depth = np.full(k, -np.inf)                       # how far each particle must move; deepest mesh wins
        reach = float(self.radius.max()) if k else 0.0
        for tri, closed in zip(self.triangles, self.closed):
            cp = np.empty((k, 3))
            nrm = np.empty((k, 3))
            wind = np.empty(k)
            mesh_closest(p, tri, reach, cp, nrm, wind)
            ok = np.isfinite(cp[:, 0])
            d = p - cp
            dist = np.linalg.norm(d, axis=1)
            inside = closed & (wind > 0.5)
            # outward direction: from the surface to an outside particle, reversed inside; on the
            # surface itself, the face normal
            unit = d / np.where(dist > 1e-12, dist, 1.0)[:, None]
            out = np.where((dist > 1e-12)[:, None], np.where(inside[:, None], -unit, unit), nrm)
            signed = np.where(inside, -dist, dist)
            need = self.radius - signed
            hit = ok & (need > 0) & (need > depth)
            move[hit] = (cp + self.radius[:, None] * out - p)[hit]
            weight[hit] = self.strength[hit]
            depth[hit] = need[hit]
        return GoalMoves(self.indices, move, weight)


def _load_mesh(m: Any, base_dir: str) -> tuple[np.ndarray, bool]:
    import trimesh

    if isinstance(m, (str, os.PathLike)):
        path = os.path.join(base_dir, os.path.expanduser(str(m)))
        try:
            m = trimesh.load(path, force="mesh")
        except Exception as exc:
            raise ValueError(f"input 'meshes': cannot read {path}: {exc}") from None
    if isinstance(m, trimesh.Trimesh):
        v, f, closed = np.asarray(m.vertices, float), np.asarray(m.faces, np.int64), bool(m.is_watertight)
    elif isinstance(m, (tuple, list)) and len(m) == 2:
        v, f = np.asarray(m[0], float), np.asarray(m[1], np.int64)
        closed = bool(trimesh.Trimesh(v, f, process=False).is_watertight) if len(f) else False
    else:
        raise ValueError(f"input 'meshes': expected a trimesh.Trimesh, a file path or (vertices, faces), got {type(m).__name__}")
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise ValueError("input 'meshes': a mesh needs (V, 3) vertices and at least one (F, 3) face")
    if f.min() < 0 or f.max() >= len(v):
        raise ValueError("input 'meshes': a face refers to a vertex that does not exist")
    return np.ascontiguousarray(v[f]), closed


class CollideNode(Node):
    """Keep particles a radius away from obstacle meshes (trimesh objects or mesh files)."""

    type_name = "goals.collide"
    indices = Input([], access="list", doc="particles that collide")
    meshes = Input([], access="list", doc="trimesh.Trimesh objects or mesh file paths (relative to the graph file)")
    radius = Input(0.0, type=float, unit="m", doc="clearance kept from the surface")
    strength = Input(1.0, type=float, doc="weight")
    goal = ports.GOAL_OUTPUT

    def compute(self, indices: Any, meshes: Any, radius: float, strength: float) -> Goal:
        return Collide(ports.indices(indices, "indices"), meshes, radius, strength, base_dir=self.base_dir)
