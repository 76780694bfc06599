"""Topology of the paper's spine and of the twisted prism: names, counts, strut pattern, bad input."""
from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

import flowgraph
from flowgraph_nodes.structure.tensegrity import prism, prism_letter, spine

# Table 1 of Hsieh and Hou, n = 3, m = 3, typed in from the paper (not generated)
PAPER_TABLE_1 = {
    "horizontal": ["A00-A10", "A10-A20", "A20-A00", "B01-B11", "B11-B21", "B21-B01"],
    "saddle": ["A01-B00", "B00-A11", "A11-B10", "B10-A21", "A21-B20", "B20-A01"],
    "vertical": ["A00-A21", "A10-A01", "A20-A11", "B00-B21", "B10-B01", "B20-B11"],
    "diagonal": ["A00-B00", "A10-B10", "A20-B20", "A01-B01", "A11-B11", "A21-B21"],
}


def members_of(structure, group):
    return [name for name, g in zip(structure.member_names(), structure.groups) if g == group]


def test_paper_listing_name_by_name():
    s = spine(3, 3)
    for group, listed in PAPER_TABLE_1.items():
        assert members_of(s, group) == listed, group
    assert sorted(s.names) == sorted(f"{x}{i}{j}" for x in "AB" for i in range(3) for j in range(2))


@pytest.mark.parametrize("n", [3, 4, 5, 7, 9, 12])
@pytest.mark.parametrize("m", [2, 3, 4, 6, 9, 12])
def test_member_counts(n, m):
    counts = spine(n, m).counts()
    assert counts["nodes"] == 2 * n * (m - 1)
    assert counts["horizontal"] == 2 * n                       # h = 2n, as printed
    assert counts.get("saddle", 0) == 2 * n * (m - 2)          # s = 2n(m - 2), as printed
    assert counts["vertical"] == n * (m - 1)                   # v = n(m - 1), as printed
    assert counts.get("diagonal", 0) == 2 * n * (m - 2)        # corrected: d = 2n(m - 2)
    assert counts["strut"] == n * (m - 1)
    paper_d = n * (m - 1)
    assert (counts.get("diagonal", 0) == paper_d) == (m == 3)  # the printed d only holds at m = 3


@pytest.mark.parametrize("n,m", [(3, 3), (3, 6), (5, 4), (4, 9)])
def test_every_node_has_exactly_one_strut(n, m):
    s = spine(n, m)
    ends = s.members[s.mask(kind="strut")].ravel()
    assert Counter(ends.tolist()) == {i: 1 for i in range(s.node_count)}


def test_cables_form_the_described_polygons():
    s = spine(3, 6)
    # each middle layer's saddle cables form one closed 2n-gon
    for layer in range(1, 5):
        m = np.array([c == f"saddle:{layer}" for c in s.classes])
        degree = Counter(s.members[m].ravel().tolist())
        assert len(degree) == 6 and set(degree.values()) == {2}
    plates = dict(s.plates)
    assert len(plates["base"]) == 3 and len(plates["top"]) == 3 and len(plates["layer 1"]) == 6
    assert s.fixed.sum() == 3 and set(np.flatnonzero(s.fixed)) == set(plates["base"])


def test_design_geometry_layers_and_symmetry():
    n, m, h = 5, 4, 0.05
    s = spine(n, m, radius=0.04, layer_height=h, overlap=0.01)
    z = np.unique(np.round(s.positions[:, 2], 12))
    assert np.allclose(z, [0, 0.04, 0.05, 0.08, 0.09, 0.13])   # k (h - overlap) + j h
    assert np.allclose(np.linalg.norm(s.positions[:, :2], axis=1), 0.04)
    # the declared rotation maps the structure onto itself, members onto members of the same class
    sym = s.meta["cyclic_symmetry"]
    perm = np.array(sym["node_map"])
    c, sn = math.cos(2 * math.pi / n), math.sin(2 * math.pi / n)
    R = np.array([[c, -sn, 0], [sn, c, 0], [0, 0, 1]])
    assert np.allclose(s.positions @ R.T, s.positions[perm])
    key = {(min(a, b), max(a, b)): cls for (a, b), cls in zip(s.members.tolist(), s.classes)}
    for (a, b), cls in zip(s.members.tolist(), s.classes):
        pa, pb = perm[a], perm[b]
        assert key[(min(pa, pb), max(pa, pb))] == cls


def test_prism_letters_run_past_z():
    assert [prism_letter(k) for k in (0, 25, 26, 51, 52)] == ["A", "Z", "AA", "AZ", "BA"]
    s = spine(3, 30)
    assert "AB00" in s.names and "AC21" in s.names and len(set(s.names)) == s.node_count


def test_prism_topology():
    s = prism(5)
    assert s.counts() == {"nodes": 10, "members": 20, "horizontal": 10, "vertical": 5, "strut": 5}
    col = prism(3, stages=4)
    assert col.counts() == {"nodes": 15, "members": 39, "horizontal": 15, "vertical": 12, "strut": 12}


@pytest.mark.parametrize("kwargs,match", [
    (dict(n=2), "n must be >= 3"),
    (dict(n=3.5), "whole number"),
    (dict(m=1), "m must be >= 2"),
    (dict(m=0), "m must be >= 2"),
    (dict(m=2.5), "whole number of layers"),
    (dict(radius=-0.1), "radius must be positive"),
    (dict(layer_height=0), "layer_height must be positive"),
    (dict(overlap=-0.01), "overlap"),
    (dict(overlap=0.05), "overlap"),
    (dict(cable_EA=-1), "EA must be positive"),
    (dict(m=4, paper_layers=True), "not allowed by the paper"),
    (dict(n=4, paper_layers=True), "n odd"),
])
def test_spine_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        spine(**kwargs)


def test_paper_rules_accept_paper_values():
    for n in (3, 5, 7):
        for m in (3, 6, 9):
            spine(n, m, paper_layers=True)


def test_prism_bad_input():
    with pytest.raises(ValueError, match="n must be >= 3"):
        prism(2)
    with pytest.raises(ValueError, match="stages"):
        prism(3, stages=0)
    with pytest.raises(ValueError, match="height must be positive"):
        prism(3, height=-1)


def test_spine_node_in_a_graph_and_its_errors():
    g = flowgraph.load({"flowgraph": 1, "nodes": {"s": {"type": "tensegrity.spine", "params": {"n": 5, "m": 6}}},
                        "outputs": {"c": "s.counts"}})
    g.solve()
    assert g.outputs["c"]["diagonal"] == 40
    bad = flowgraph.load({"flowgraph": 1, "nodes": {"s": {"type": "tensegrity.spine", "params": {"n": 2}}}})
    bad.solve()
    status = bad.problems["s"]
    assert status.state == "error" and "n must be >= 3" in status.message
