"""The Structure value: validation, immutability, networkx and JSON round trips, mesh export."""
from __future__ import annotations

import json

import networkx as nx
import numpy as np
import pytest
import trimesh

import flowgraph
from flowgraph_nodes.structure.formfinding import adaptive_force_density
from flowgraph_nodes.structure.model import Structure, load_json, material_EA
from flowgraph_nodes.structure.tensegrity import spine


@pytest.fixture(scope="module")
def found() -> Structure:
    return adaptive_force_density(spine(3, 3)).structure


def same(a: Structure, b: Structure) -> None:
    assert np.allclose(a.positions, b.positions)
    assert a.members.tolist() == b.members.tolist()
    assert (a.names, a.kinds, a.groups, a.classes, a.plates) == (b.names, b.kinds, b.groups, b.classes, b.plates)
    assert np.allclose(a.rest_lengths, b.rest_lengths, equal_nan=True)
    assert np.allclose(a.EA, b.EA, equal_nan=True)
    assert a.fixed.tolist() == b.fixed.tolist()
    assert (a.force_density is None) == (b.force_density is None)
    if a.force_density is not None:
        assert np.allclose(a.force_density, b.force_density)


def test_arrays_are_read_only_and_replace_makes_a_copy(found):
    with pytest.raises(ValueError):
        found.positions[0, 0] = 1.0
    moved = found.with_positions(found.positions + 1.0)
    assert np.allclose(moved.positions - found.positions, 1.0)
    assert moved.members is not None and found.positions[0, 2] == pytest.approx(found.positions[0, 2])


@pytest.mark.parametrize("kwargs,match", [
    (dict(positions=np.zeros((3, 2)), members=[]), "N x 3"),
    (dict(positions=np.zeros((2, 3)), members=[(0, 2)]), "there are 2 nodes"),
    (dict(positions=np.zeros((2, 3)), members=[(1, 1)]), "to itself"),
    (dict(positions=np.zeros((2, 3)), members=[(0, 1)], kinds=["rope"]), "not one of cable, strut, tendon"),
    (dict(positions=np.zeros((2, 3)), members=[(0, 1)], names=["a", "a"]), "used twice"),
    (dict(positions=np.zeros((2, 3)), members=[(0, 1)], EA=[-1.0]), "EA must be positive"),
    (dict(positions=[[0, 0, np.nan], [1, 0, 0]], members=[(0, 1)]), "NaN"),
])
def test_bad_structures_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Structure(**kwargs)


def test_networkx_round_trip(found):
    g = found.to_networkx()
    assert isinstance(g, nx.MultiGraph)
    assert g.number_of_nodes() == 12 and g.number_of_edges() == 30
    assert g.nodes["A00"]["fixed"] is True
    kinds = {d["kind"] for _, _, d in g.edges(data=True)}
    assert kinds == {"cable", "strut"}
    same(found, Structure.from_networkx(g))


def test_from_a_plain_networkx_graph():
    g = nx.Graph()
    g.add_node("a", position=(0, 0, 0))
    g.add_node("b", position=(1, 0, 0), fixed=True)
    g.add_edge("a", "b", kind="strut")
    s = Structure.from_networkx(g)
    assert s.kinds == ("strut",) and s.fixed.tolist() == [False, True]
    with pytest.raises(ValueError, match="no 'position'"):
        Structure.from_networkx(nx.path_graph(3))


def test_json_round_trip_and_errors(found, tmp_path):
    path = found.save_json(tmp_path / "s.json")
    same(found, load_json(path))
    data = json.loads(path.read_text())
    assert data["format"] == "flowgraph.structure" and data["members"][0]["nodes"] == ["A00", "A10"]
    (tmp_path / "bad.json").write_text('{"format": "flowgraph.structure", "version": 1,\n "nodes": [}')
    with pytest.raises(ValueError, match=r"bad.json:2:\d+: not valid JSON"):
        load_json(tmp_path / "bad.json")
    data["version"] = 99
    (tmp_path / "v.json").write_text(json.dumps(data))
    with pytest.raises(ValueError, match="version 99 is not supported"):
        load_json(tmp_path / "v.json")
    data["version"] = 1
    data["members"][3]["nodes"] = ["A00", "Z9"]
    (tmp_path / "m.json").write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"members\[3\]"):
        load_json(tmp_path / "m.json")


@pytest.mark.parametrize("fmt", ["stl", "obj", "ply", "glb"])
def test_mesh_export_loads_back(found, tmp_path, fmt):
    path = found.export_mesh(tmp_path / f"spine.{fmt}")
    mesh = trimesh.load(path, force="mesh")
    assert len(mesh.faces) > 100
    lo, hi = found.positions.min(0), found.positions.max(0)
    assert np.all(mesh.bounds[0] >= lo - 0.01) and np.all(mesh.bounds[1] <= hi + 0.01)


def test_mesh_parts_are_closed_cylinders(found):
    mesh = found.to_mesh(plates=False, sections=8)
    # one closed cylinder per member: 4 * sections faces each, watertight pieces
    assert len(mesh.faces) == found.member_count * 4 * 8
    pieces = mesh.split(only_watertight=True)
    assert len(pieces) == found.member_count


def test_unsupported_mesh_format(found, tmp_path):
    with pytest.raises(ValueError, match="unsupported mesh format"):
        found.export_mesh(tmp_path / "x.dxf")


def test_material_EA():
    assert material_EA(70e9, diameter=8e-3, inner_diameter=6e-3) == pytest.approx(70e9 * np.pi / 4 * 28e-6)
    with pytest.raises(ValueError):
        material_EA(1e9, diameter=1e-3, inner_diameter=2e-3)


def test_structure_nodes_write_files_relative_to_the_graph(tmp_path):
    (tmp_path / "g.yaml").write_text("""
flowgraph: 1
nodes:
  s: {type: tensegrity.prism}
  save: {type: structure.save, params: {path: out/p.json}, in: {structure: s.structure}}
  mesh: {type: structure.export_mesh, params: {path: out/p.ply}, in: {structure: s.structure}}
  info: {type: structure.info, in: {structure: s.structure}}
outputs: {json: save.file, ply: mesh.file, members: info.members}
""")
    g = flowgraph.load(tmp_path / "g.yaml")
    g.solve()
    assert g.outputs["members"] == 12
    assert (tmp_path / "out" / "p.json").exists() and (tmp_path / "out" / "p.ply").exists()
    (tmp_path / "h.yaml").write_text("""
flowgraph: 1
nodes:
  load: {type: structure.load, params: {path: out/p.json}}
  info: {type: structure.info, in: {structure: load.structure}}
outputs: {counts: info.counts}
""")
    h = flowgraph.load(tmp_path / "h.yaml")
    h.solve()
    assert h.outputs["counts"]["strut"] == 3 and not h.problems
    bad = flowgraph.load({"flowgraph": 1, "nodes": {
        "s": {"type": "tensegrity.prism"},
        "mesh": {"type": "structure.export_mesh", "params": {"path": "x.step"}, "in": {"structure": "s.structure"}}}})
    bad.solve()
    assert bad.problems["mesh"].state == "error" and "unsupported mesh format" in bad.problems["mesh"].message
