"""goals.pressure, the family added in one file: the shared conformance tests, and ground truth.

Ground truth, computed here without the solver: the volume of a convex hull (scipy's Qhull), the
classical pressure load (p times a third of the area normals at each vertex of a closed surface),
zero resultant force and moment on a closed surface, and the equilibrium radius of a pressurised
icosahedron of springs from the scalar virtual-work equation dE/ds = 0 of its uniform scaling.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from goal_conformance import Case, FamilyConformance
from scipy.optimize import brentq
from scipy.spatial import ConvexHull

import flowgraph
from flowgraph_nodes.solver import Members, Relaxation
from flowgraph_nodes.solver.goals.pressure import Pressure

PHI = (1 + math.sqrt(5)) / 2


def outward(points: np.ndarray) -> np.ndarray:
    """The convex hull's triangles, counter-clockwise seen from outside."""
    hull = ConvexHull(points)
    tri = hull.simplices.copy()
    c = points.mean(0)
    for t in tri:
        a, b, d = points[t]
        if np.cross(b - a, d - a) @ (a - c) < 0:
            t[[1, 2]] = t[[2, 1]]
    return tri


def icosahedron() -> np.ndarray:
    v = []
    for s1 in (-1, 1):
        for s2 in (-1, 1):
            v += [(0, s1, s2 * PHI), (s1, s2 * PHI, 0), (s2 * PHI, 0, s1)]
    return np.array(v, float)


class TestPressure(FamilyConformance):
    family = Pressure

    def cases(self):
        rng = np.random.default_rng(5)
        blob = rng.normal(size=(10, 3))
        tri = outward(blob)
        flat = blob.copy()
        flat[[0, 1, 2]] = [[0, 0, 0], [1, 0, 0], [2, 0, 0]]             # a zero-area (collinear) triangle
        return [
            Case("closed hull", Pressure(tri, pressure=3.0), blob),
            Case("open patch, reference given", Pressure(tri[:4], pressure=[1.0, 2.0, -1.0, 0.5],
                                                         reference=[0.1, 0.2, 0.3]), blob),
            Case("one triangle", Pressure([[0, 1, 2]], pressure=2.0, reference=[0.0, 0.0, 1.0]), blob),
            Case("zero-area triangle", Pressure([[0, 1, 2]], pressure=2.0, reference=[0.0, 1.0, 1.0]), flat),
        ]


def test_volume_is_the_convex_hull_volume_from_any_reference():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(20, 3))
    tri = outward(x)
    for ref in (None, [5.0, -3.0, 2.0]):
        assert Pressure(tri, 1.0, reference=ref).volume(x) == pytest.approx(ConvexHull(x).volume, rel=1e-12)


def test_force_on_a_closed_surface_is_the_classical_pressure_load():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(16, 3))
    tri = outward(x)
    p = 2.5
    f = Pressure(tri, p).forces(x)
    expected = np.zeros_like(x)
    for t in tri:
        a, b, c = x[t]
        area_normal = 0.5 * np.cross(b - a, c - a)
        expected[t] += p * area_normal / 3
    np.testing.assert_allclose(f, expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(f.sum(0), 0.0, atol=1e-12)                     # no resultant
    np.testing.assert_allclose(np.cross(x, f).sum(0), 0.0, atol=1e-12)        # no moment


def test_pressurised_icosahedron_of_springs_reaches_the_virtual_work_radius():
    """Springs k, rest L0 on the 30 edges, pressure p: by symmetry a scaled icosahedron; s from dE/ds = 0."""
    x0 = icosahedron()                                        # edge 2
    tri = outward(x0)
    edges = sorted({tuple(sorted((int(t[i]), int(t[(i + 1) % 3])))) for t in tri for i in range(3)})
    assert len(edges) == 30 and len(tri) == 20
    k, L0, p = 50.0, 2.0, 8.0
    V0 = 5 / 12 * (3 + math.sqrt(5)) * 2.0 ** 3             # volume at edge 2
    s = brentq(lambda s: 30 * k * (2 * s - L0) * 2 - 3 * p * V0 * s ** 2, 1.0, 1.5)
    goals = [Members.spring(edges, rest=L0, stiffness=k), Pressure(tri, p)]
    for mode, opts in (("static", {}), ("kangaroo", {"threshold": 1e-30})):
        res = Relaxation(x0, goals, mode=mode, **opts).run(max_iterations=200 if mode == "static" else 200_000)
        assert res.converged, mode
        np.testing.assert_allclose(res.lengths, 2 * s, rtol=1e-7, err_msg=mode)
        assert Pressure(tri, p).volume(res.points) == pytest.approx(V0 * s ** 3, rel=1e-6)


def test_pressure_node_in_a_graph():
    x = icosahedron().tolist()
    tri = outward(np.array(x)).tolist()
    g = flowgraph.load({"flowgraph": 1, "nodes": {
        "pts": {"type": "core.value", "params": {"value": x}},
        "gas": {"type": "goals.pressure", "params": {"triangles": tri, "pressure": 4.0}},
    }})
    g.solve()
    assert not g.problems
    goal = g.get("gas.goal")
    assert isinstance(goal, Pressure) and len(goal) == 20
    bad = flowgraph.load({"flowgraph": 1, "nodes": {
        "gas": {"type": "goals.pressure", "params": {"triangles": [[0, 0, 1]], "pressure": 1.0}}}})
    bad.solve()
    assert "input 'triangles': triangle 0 repeats a particle" in bad.status("gas").message
    g.close()
    bad.close()
