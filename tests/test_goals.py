"""Goals: every goal's move/weight is the gradient of its documented energy, kernels match the numpy
reference, Hessians match finite differences, conventions match Kangaroo 2 / K2Engineering, the goal
nodes build what they say and report bad input on the node and port."""
from __future__ import annotations

import math

import numpy as np
import pytest

import flowgraph
from flowgraph_nodes.solver import Anchor, Angle, Collide, Load, Members, Plane, Relaxation, Tendon, flatten_goals, pack
from flowgraph_nodes.structure.model import Structure

RNG = np.random.default_rng(7)
X6 = np.array([[0.0, 0.0, 0.0], [1.1, 0.1, -0.2], [2.0, 0.9, 0.3], [2.7, 2.1, 0.1], [1.2, 2.5, 1.4],
               [0.3, 1.4, -0.7]])


def goal_cases():
    """One batch of every goal family, in states where it acts (and some where it does not)."""
    return {
        "spring": Members.spring([[0, 1], [1, 2], [3, 4]], rest=[1.0, 1.5, 0.8], stiffness=[10.0, 3.0, 7.0]),
        "length": Members.length([[0, 2], [4, 5]], rest=[1.7, 2.0], strength=4.0),
        "clamp": Members.clamp([[0, 3], [1, 4], [2, 5]], lower=[1.0, 3.0, 0.5], upper=[3.0, 4.0, 1.0], strength=2.0),
        "cable": Members.cable([[1, 3], [2, 4], [0, 5]], rest=[1.5, 3.0, 1.0], stiffness=5.0),
        "bar": Members.bar([[0, 4], [1, 5]], rest=[2.0, 2.2], EA=100.0),
        "anchor": Anchor([0, 3], [[0.1, 0.2, 0.3], [2.5, 2.0, 0.0]], strength=[50.0, 20.0]),
        "anchor_xyz": Anchor([2, 4], [[2.2, 1.0, 0.0], [1.0, 2.0, 1.0]], strength=30.0, axes=(False, True, True)),
        "load": Load([1, 2, 5], [[0.0, 0.0, -2.0], [1.0, 0.5, 0.0], [0.0, 3.0, 1.0]]),
        "plane": Plane([1, 4], (0.0, 0.0, 0.5), (0.2, 0.1, 1.0), strength=8.0),
        "floor": Plane.floor([1, 2, 5], height=0.0, strength=6.0),
        "angle": Angle([[0, 1, 1, 2], [3, 4, 5, 0]], rest=[2.0, 0.5], stiffness=[3.0, 1.5]),
        "tendon": Tendon([[0, 1, 2, 3], [5, 4]], rest=[2.5, 1.0], EA=[20.0, 5.0]),
    }


def kernel_forces(goals, x):
    r = Relaxation(x, goals, mode="static")
    E, _, f, w, _ = r._evaluate(np.ascontiguousarray(x))
    return E, f, w


@pytest.mark.parametrize("name", list(goal_cases()))
def test_kernel_matches_the_numpy_reference(name):
    """The compiled kernel sums exactly what the goal's own moves() proposes (weight * move and weight)."""
    g = goal_cases()[name]
    _, f, w = kernel_forces([g], X6)
    mv = g.moves(X6)
    ref_w = np.zeros(len(X6))
    np.add.at(ref_w, mv.index, mv.weight)
    np.testing.assert_allclose(f, mv.forces(len(X6)), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(w, ref_w, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", list(goal_cases()))
def test_weight_times_move_is_minus_the_energy_gradient(name):
    """weight * move = -dE/dx: what makes Kangaroo's fixed point and Newton's minimum the same."""
    g = goal_cases()[name]
    _, f, _ = kernel_forces([g], X6)
    h = 1e-6
    grad = np.zeros_like(X6)
    for p in range(len(X6)):
        for d in range(3):
            xp, xm = X6.copy(), X6.copy()
            xp[p, d] += h
            xm[p, d] -= h
            grad[p, d] = (kernel_forces([g], xp)[0] - kernel_forces([g], xm)[0]) / (2 * h)
    np.testing.assert_allclose(f, -grad, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("name", list(goal_cases()) + ["all"])
def test_hessian_blocks_match_finite_differences_of_the_forces(name):
    goals = list(goal_cases().values()) if name == "all" else [goal_cases()[name]]
    r = Relaxation(X6, goals, mode="static")
    assert not r.packed.pinned.any()
    H, free = r.stiffness()
    assert free.tolist() == list(range(18))
    H = H.toarray()
    h = 1e-6
    num = np.zeros_like(H)
    for c in range(3 * len(X6)):
        xp, xm = X6.copy().reshape(-1), X6.copy().reshape(-1)
        xp[c] += h
        xm[c] -= h
        fp = kernel_forces(goals, xp.reshape(-1, 3))[1].reshape(-1)
        fm = kernel_forces(goals, xm.reshape(-1, 3))[1].reshape(-1)
        num[:, c] = -(fp - fm) / (2 * h)
    np.testing.assert_allclose(H, num, rtol=1e-5, atol=1e-5 * max(1.0, np.abs(num).max()))
    np.testing.assert_allclose(H, H.T, atol=1e-9 * max(1.0, np.abs(H).max()))


# ------------------------------------------------------------------------ conventions
def test_kangaroo_length_and_clamp_conventions():
    """Kangaroo 2: each end moves half the error; Length weighs 2 * strength, ClampLength strength."""
    x = np.array([[0.0, 0, 0], [3.0, 0, 0]])
    g = Members.length([[0, 1]], rest=2.0, strength=6.0)
    mv = g.moves(x)
    np.testing.assert_allclose(mv.move, [[0.5, 0, 0], [-0.5, 0, 0]])
    np.testing.assert_allclose(mv.weight, [12.0, 12.0])
    np.testing.assert_allclose(mv.forces(2)[0], [6.0, 0, 0])       # the spring: force = strength * error
    c = Members.clamp([[0, 1]], lower=0.0, upper=2.0, strength=6.0).moves(x)
    np.testing.assert_allclose(c.move, mv.move)
    np.testing.assert_allclose(c.weight, [6.0, 6.0])


def test_bar_is_k2engineering_bar():
    """Weight 2 EA / L0 per end, force EA / L0 (L - L0) tension positive, stress force / A."""
    x = np.array([[0.0, 0, 0], [0.999, 0, 0]])
    g = Members.bar([[0, 1]], rest=1.0, EA=2e5, area=1e-4)
    np.testing.assert_allclose(g.moves(x).weight, [4e5, 4e5])
    r = Relaxation(x, [g, Anchor([0, 1])], mode="static").result()
    assert r.forces[0] == pytest.approx(-200.0, rel=1e-9)
    assert r.stresses[0] == pytest.approx(-2e6, rel=1e-9)
    assert r.strains[0] == pytest.approx(-1e-3, rel=1e-9)


def test_cable_is_slack_when_short_and_pulls_when_long():
    c = Members.cable([[0, 1]], rest=1.0, stiffness=10.0)
    short = c.moves(np.array([[0.0, 0, 0], [0.5, 0, 0]]))
    assert np.all(short.move == 0)
    long_ = c.moves(np.array([[0.0, 0, 0], [1.2, 0, 0]]))
    np.testing.assert_allclose(long_.forces(2), [[2.0, 0, 0], [-2.0, 0, 0]])


def test_load_and_anchor_conventions():
    ld = Load([0], [1.0, 2.0, 3.0]).moves(np.zeros((1, 3)))
    np.testing.assert_allclose(ld.move, [[1, 2, 3]])
    assert ld.weight.tolist() == [1.0]
    a = Anchor([0], [[1.0, 1.0, 1.0]], strength=5.0, axes=(True, False, True)).moves(np.zeros((1, 3)))
    np.testing.assert_allclose(a.move, [[1.0, 0.0, 1.0]])
    assert a.weight.tolist() == [5.0]


def test_floor_only_acts_below_and_weighs_nothing_above():
    f = Plane.floor([0, 1], height=0.5, strength=3.0).moves(np.array([[0.0, 0, 1.0], [0.0, 0, 0.2]]))
    np.testing.assert_allclose(f.move, [[0, 0, 0], [0, 0, 0.3]], atol=1e-15)
    assert f.weight.tolist() == [0.0, 3.0]


def test_tendon_pulls_along_its_polyline_and_slides_through_eyelets():
    """Force T * (u_in - u_out) at the eyelet: the bisector pull of a frictionless sheave."""
    x = np.array([[0.0, 0, 0], [1.0, 1.0, 0], [2.0, 0, 0]])
    t = Tendon([[0, 1, 2]], rest=[2.0], EA=4.0)
    L, T = t.state(x)
    assert L[0] == pytest.approx(2 * math.sqrt(2))
    assert T[0] == pytest.approx(2.0 * (2 * math.sqrt(2) - 2.0))
    f = t.moves(x).forces(3)
    u = np.array([1.0, 1.0, 0]) / math.sqrt(2)
    np.testing.assert_allclose(f[1], [0.0, -math.sqrt(2) * T[0], 0.0], atol=1e-12)   # toward the chord
    np.testing.assert_allclose(f[0], T[0] * u, atol=1e-12)
    slack = Tendon([[0, 1, 2]], rest=[3.0], EA=4.0).moves(x)
    assert np.all(slack.move == 0)


def test_two_point_tendon_is_a_cable():
    x = RNG.normal(size=(2, 3))
    t = Tendon([[0, 1]], rest=[0.5], EA=3.0).moves(x)
    c = Members.cable([[0, 1]], rest=0.5, stiffness=6.0).moves(x)
    np.testing.assert_allclose(t.forces(2), c.forces(2), atol=1e-12)
    np.testing.assert_allclose(t.weight, c.weight)


def test_angle_reaches_its_rest_angle():
    x = np.array([[1.0, 0, 0], [0.0, 0, 0], [0.0, 1.0, 0]])
    g = Angle([[0, 1, 1, 2]], rest=[2 * math.pi / 3], stiffness=1.0)
    # segments (p0 -> p1) and (p1 -> p2): the angle between the directions, 90 degrees here
    assert g.angles(x)[0] == pytest.approx(math.pi / 2)
    arm = Members.spring([[1, 2]], rest=1.0, stiffness=10.0)
    for mode in ("static", "kangaroo"):
        res = Relaxation(x, [g, arm, Anchor([1]), Anchor([0])], mode=mode, threshold=1e-28).run()
        assert res.converged, mode
        assert g.angles(res.points)[0] == pytest.approx(2 * math.pi / 3, abs=1e-9), mode
        assert np.linalg.norm(res.points[2] - res.points[1]) == pytest.approx(1.0, abs=1e-9), mode


# ------------------------------------------------------------------------ collide
def _box(half=1.0):
    import trimesh

    return trimesh.creation.box(extents=(2 * half,) * 3)


def test_collide_pushes_particles_out_of_a_closed_mesh():
    c = Collide([0, 1, 2], [_box()], radius=0.1, strength=2.0)
    x = np.array([[0.0, 0.0, 0.7], [0.0, 0.0, 1.05], [0.0, 0.0, 3.0]])
    mv = c.moves(x)
    target = x + mv.move
    np.testing.assert_allclose(target[:2], [[0, 0, 1.1], [0, 0, 1.1]], atol=1e-12)   # inside, too close
    assert np.all(mv.move[2] == 0) and mv.weight.tolist() == [2.0, 2.0, 0.0]          # far outside: nothing


def test_collide_with_an_open_surface_keeps_the_side():
    tri = (np.array([[-5.0, -5, 0], [5, -5, 0], [0, 5, 0]]), np.array([[0, 1, 2]]))
    c = Collide([0, 1], [tri], radius=0.2)
    mv = c.moves(np.array([[0.0, 0, 0.05], [0.0, 0, -0.05]]))
    np.testing.assert_allclose(mv.move, [[0, 0, 0.15], [0, 0, -0.15]], atol=1e-12)


def test_collide_in_the_solver_rests_on_the_obstacle():
    """A particle hung from a soft spring over a box settles at the box top + radius."""
    x = np.array([[0.0, 0, 3.0], [0.0, 0, 1.5]])
    goals = [Anchor([0]), Members.spring([[0, 1]], rest=1.0, stiffness=50.0), Load([1], [0, 0, -60.0]),
             Collide([1], [_box()], radius=0.05, strength=1e4)]
    for mode in ("static", "kangaroo"):
        res = Relaxation(x, goals, mode=mode, threshold=1e-24).run(max_iterations=20000)
        assert res.converged, mode
        # contact force balances load minus spring (free hanging it would rest at z = 0.8, in the box):
        # penetration = that force / strength
        f_contact = 60.0 - 50.0 * (3.0 - res.points[1, 2] - 1.0)
        assert f_contact > 10
        assert res.points[1, 2] == pytest.approx(1.05 - f_contact / 1e4, abs=1e-7), mode


def test_collide_reads_mesh_files(tmp_path):
    path = tmp_path / "box.stl"
    _box(0.5).export(str(path))
    c = Collide([0], ["box.stl"], radius=0.0, base_dir=str(tmp_path))
    assert c.closed == (True,)
    with pytest.raises(ValueError, match="input 'meshes': cannot read"):
        Collide([0], ["missing.stl"], base_dir=str(tmp_path))


# ------------------------------------------------------------------------ validation
@pytest.mark.parametrize("make, message", [
    (lambda: Members.spring([[0, 1]], rest=1.0, stiffness=-1.0), r"input 'stiffness': must be >= 0"),
    (lambda: Members.spring([[0, 0]], rest=1.0, stiffness=1.0), r"joins particle 0 to itself"),
    (lambda: Members.spring([0, 1, 2], rest=1.0, stiffness=1.0), r"input 'pairs': expected a \(k, 2\) array"),
    (lambda: Members.clamp([[0, 1]], lower=2.0, upper=1.0, strength=1.0), r"upper bound 1.0 of goal 0 is below"),
    (lambda: Members.bar([[0, 1]], rest=0.0, EA=1.0), r"input 'rest_length': must be > 0"),
    (lambda: Members.cable([[0, 1]], rest=[1.0, 2.0], stiffness=1.0), r"expected one value or 1"),
    (lambda: Anchor([-1]), r"input 'indices': particle indices must be >= 0"),
    (lambda: Anchor([0], strength=math.nan), r"input 'strength': value of goal 0 is nan"),
    (lambda: Load([0, 1], [[1.0, 2.0]]), r"input 'force': expected one 3-vector"),
    (lambda: Plane([0], (0, 0, 0), (0, 0, 0)), r"input 'normal': the plane normal must not be zero"),
    (lambda: Tendon([[0]], rest=[1.0], EA=1.0), r"tendon 0 needs at least 2 particles"),
    (lambda: Angle([[0, 1, 1, 2]], rest=[4.0], stiffness=1.0), r"within \[0, pi\]"),
])
def test_bad_goal_parameters_are_refused_with_the_input_named(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_pack_refuses_particles_that_do_not_exist():
    with pytest.raises(ValueError, match=r"goal 1 \(spring\) refers to particle 5, but there are 3 particles"):
        pack([Anchor([0]), Members.spring([[0, 5]], rest=1.0, stiffness=1.0)], 3, np.zeros((3, 3)))


def test_two_exact_anchors_must_agree():
    with pytest.raises(ValueError, match="particle 0 is held by two exact anchors at different targets"):
        pack([Anchor([0], [[0, 0, 0]]), Anchor([0], [[1, 0, 0]])], 1, np.zeros((1, 3)))


def test_goals_are_values():
    a = Members.spring([[0, 1]], rest=1.0, stiffness=2.0)
    b = Members.spring([[0, 1]], rest=1.0, stiffness=2.0)
    assert a == b and a is not b and a != Members.spring([[0, 1]], rest=1.0, stiffness=3.0)
    with pytest.raises(ValueError):
        a.pairs[0, 0] = 3                   # frozen
    assert flatten_goals([a, [b, None, [a]]]) == [a, b, a]


# ------------------------------------------------------------------------ nodes
def run_graph(text: str):
    g = flowgraph.load(text)
    g.run(ticks=1)
    return g


def _two_stage() -> Structure:
    pos = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [0, 1, 1]]
    return Structure(positions=pos, members=[[0, 3], [1, 4], [2, 5], [3, 4], [4, 5], [5, 3], [0, 4]],
                     kinds=["cable", "cable", "cable", "cable", "cable", "cable", "strut"],
                     groups=["vertical"] * 3 + ["ring"] * 3 + ["strut"], names=["a", "b", "c", "d", "e", "f"],
                     EA=[10.0] * 6 + [1000.0], fixed=[True, True, True, False, False, False])


def test_from_structure_aligns_with_the_members_and_applies_overrides():
    from flowgraph_nodes.solver.goal_nodes import from_structure

    s = _two_stage()
    out = from_structure.function(s, {"ring": {"prestrain": 0.25, "EA": 5.0}, "strut": {"area": 1e-6}},
                                  math.nan, math.inf)
    m = out["members"]
    assert m.labels == tuple(s.member_names()) and m.kinds == s.kinds
    np.testing.assert_array_equal(m.pairs, s.members)
    L = s.lengths()
    np.testing.assert_allclose(m.rest[3:6], L[3:6] / 1.25)
    np.testing.assert_allclose(m.stiffness[3:6], 5.0 / (L[3:6] / 1.25))
    np.testing.assert_allclose(m.stiffness[:3], 10.0 / L[:3])        # NaN rest -> current length
    assert m.lower[6] == m.upper[6] == pytest.approx(L[6])          # the strut is a bar
    assert np.all(m.lower[:6] == 0)                                 # cables are tension only
    assert out["anchors"].indices.tolist() == [0, 1, 2] and np.all(np.isinf(out["anchors"].strength))
    inactive = from_structure.function(s, {"vertical": {"active": False}}, math.nan, math.inf)["members"]
    assert inactive.stiffness[:3].tolist() == [0.0, 0.0, 0.0]


@pytest.mark.parametrize("overrides, message", [
    ({"nope": {"EA": 1.0}}, r"no group, kind or class named 'nope' \(has: cable, ring, strut, vertical\)"),
    ({"ring": {"colour": 1}}, r"ring: unknown property 'colour'"),
    ({"ring": 3}, r"ring: expected a mapping of properties"),
])
def test_from_structure_overrides_errors(overrides, message):
    from flowgraph_nodes.solver.goal_nodes import from_structure

    with pytest.raises(ValueError, match=message):
        from_structure.function(_two_stage(), overrides, math.nan, math.inf)


def test_from_structure_needs_EA():
    from flowgraph_nodes.solver.goal_nodes import from_structure

    s = _two_stage().replace(EA=None)
    with pytest.raises(ValueError, match="input 'EA': members of group ring, strut, vertical have no EA"):
        from_structure.function(s, {}, math.nan, math.inf)


def test_tendon_node_chains_the_structures_tendons_and_applies_dL():
    from flowgraph_nodes.solver.goals.tendon import tendon

    s = Structure(positions=[[0, 0, 0], [0, 0, 1], [0, 0.5, 2], [1, 0, 0], [1, 0, 1]],
                  members=[[1, 2], [0, 1], [3, 4]], kinds=["tendon", "tendon", "tendon"], names=list("pqrst"),
                  EA=[7.0, 7.0, 9.0], fixed=[True, False, False, True, False])
    out = tendon.function(s, None, [], [-0.1, 0.2], math.nan, math.nan, 0.0, math.nan)
    assert out["paths"] == [[0, 1, 2], [3, 4]]                       # from the fixed end, by first node
    L0 = 1.0 + math.hypot(0.5, 1.0)
    np.testing.assert_allclose(out["rest_lengths"], [L0 - 0.1, 1.2])
    g = out["goal"]
    np.testing.assert_allclose(g.EA, [7.0, 9.0])
    assert g.labels == ("tendon p-r", "tendon s-t")
    named = tendon.function(s, None, [["p", "q", "r"]], -0.1, math.nan, 5.0, 0.0, math.nan)
    assert named["paths"] == [[0, 1, 2]]
    with pytest.raises(ValueError, match="input 'paths': no node named 'zz'"):
        tendon.function(s, None, [["p", "zz"]], 0.0, math.nan, 5.0, 0.0, math.nan)
    with pytest.raises(ValueError, match="tendon 0 would get a rest length of"):
        tendon.function(s, None, [["p", "q"]], -2.0, math.nan, 5.0, 0.0, math.nan)


GRAPH_ERRORS = """\
flowgraph: 1
nodes:
  pts: {type: core.value, params: {value: [[0, 0, 0], [1, 0, 0]]}}
  bad_ea: {type: goals.cable, params: {pairs: [[0, 1]], EA: -5.0}, in: {points: pts.value}}
  bad_pairs: {type: goals.length, params: {pairs: [0, 1, 2]}, in: {points: pts.value}}
  bad_rest: {type: goals.length, params: {pairs: [[0, 1]]}}
  ok: {type: goals.load, params: {indices: [1], force: [0, 0, -1]}}
  bad_merge_down: {type: goals.merge, params: {count: 2}, in: {goals1: bad_ea.goal, goals2: ok.goal}}
"""


def test_goal_node_errors_stay_on_the_node_and_name_the_port():
    g = run_graph(GRAPH_ERRORS)
    assert "input 'EA'" in g.status("bad_ea").message
    assert "input 'pairs': expected a (k, 2) array" in g.status("bad_pairs").message
    assert "input 'rest_length': not given, and there are no 'points'" in g.status("bad_rest").message
    assert g.status("ok").state == "ok"
    assert g.status("bad_merge_down").state == "skipped"


def test_goal_nodes_in_a_graph():
    text = """\
flowgraph: 1
nodes:
  pts: {type: core.value, params: {value: [[0, 0, 0], [1, 0, 0], [2, 0, 0], [1, 1, 0]]}}
  a: {type: goals.anchor, params: {indices: [0, 2]}, in: {points: pts.value}}
  axz: {type: goals.anchor_xyz, params: {indices: [3], x: false, y: true, z: false}, in: {points: pts.value}}
  l: {type: goals.length, params: {pairs: [[0, 1], [1, 2]], strength: 2.0}, in: {points: pts.value}}
  c: {type: goals.clamp_length, params: {pairs: [[1, 3]], lower: 0.5, upper: 2.0}}
  b: {type: goals.bar, params: {pairs: [[0, 3]], E: 2.0e9, A: 1.0e-6}, in: {points: pts.value}}
  ld: {type: goals.load, params: {indices: [1], force: [0, 0, -1]}}
  fl: {type: goals.floor, params: {indices: [1], height: -5}}
  pl: {type: goals.on_plane, params: {indices: [3], origin: [0, 0, 0], normal: [0, 0, 1]}}
  an: {type: goals.angle, params: {segments: [[0, 1, 2]]}, in: {points: pts.value}}
  m: {type: goals.merge, params: {count: 4}, in: {goals1: a.goal, goals2: l.goal, goals3: [ld.goal], goals4: b.goal}}
"""
    text = text.replace("goals3: [ld.goal]", "goals3: ld.goal")
    g = run_graph(text)
    assert not g.problems, {k: v.message for k, v in g.problems.items()}
    merged = g.get("m.goals")
    assert [type(x).__name__ for x in merged] == ["Anchor", "Members", "Load", "Members"]
    assert g.get("b.goal").stiffness[0] == pytest.approx(2e9 * 1e-6 / math.sqrt(2))
    assert g.get("axz.goal").axes.tolist() == [[False, True, False]]
    assert g.get("an.goal").rest[0] == pytest.approx(0.0)          # straight: the current angle
    assert g.get("l.goal").rest.tolist() == [1.0, 1.0]


def test_collide_node_reads_a_mesh_file_next_to_the_graph(tmp_path):
    _box(0.5).export(str(tmp_path / "box.stl"))
    (tmp_path / "g.yaml").write_text("""\
flowgraph: 1
nodes:
  c: {type: goals.collide, params: {indices: [0, 1], meshes: box.stl, radius: 0.1}}
""")
    g = flowgraph.load(tmp_path / "g.yaml")
    g.run(ticks=1)
    assert not g.problems, {k: v.message for k, v in g.problems.items()}
    goal = g.get("c.goal")
    assert goal.closed == (True,) and len(goal.triangles[0]) == 12
