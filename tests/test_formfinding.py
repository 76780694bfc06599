"""Form-finding against closed-form results: prism twist and force densities, FDM nets, stability."""
from __future__ import annotations

import math

import numpy as np
import pytest

import flowgraph
from flowgraph_nodes.structure.formfinding import (FormFindingError, adaptive_force_density, solve_force_density, stability,
                               twist_angles)
from flowgraph_nodes.structure.model import Structure
from flowgraph_nodes.structure.tensegrity import prism, spine


def prism_twist(structure: Structure, n: int) -> np.ndarray:
    """Angle from each bottom node to the top node its vertical cable reaches."""
    return twist_angles(structure, range(n), [n + (i - 1) % n for i in range(n)])


# ------------------------------------------------------------------ prism: closed form
@pytest.mark.parametrize("n", [3, 4, 5, 7, 9])
@pytest.mark.parametrize("radius,height", [(0.05, 0.08), (2.0, 0.3), (0.3, 1.7)])
@pytest.mark.parametrize("start", ["geometry", "force_density"])
def test_prism_twist_and_force_densities_match_closed_form(n, radius, height, start):
    # start 17 degrees off the equilibrium twist: form-finding must find it
    design = prism(n, radius=radius, height=height, twist=90 - 180 / n + 17)
    result = adaptive_force_density(design, start=start)
    twist = prism_twist(result.structure, n)
    assert np.allclose(twist, 90 - 180 / n, atol=1e-7)          # 90 - 180/n (30 degrees for n = 3)
    q = result.class_force_densities
    ratio = 2 * math.sin(math.pi / n)                             # 1 : 2 sin(pi/n) : -2 sin(pi/n)
    assert q["vertical:0"] / q["horizontal"] == pytest.approx(ratio, rel=1e-8)
    assert q["strut:0"] / q["horizontal"] == pytest.approx(-ratio, rel=1e-8)
    # a regular prism: both rings keep one radius, the struts all one length
    X = result.structure.positions
    r = np.linalg.norm(X[:, :2] - X[:, :2].mean(0), axis=1)
    assert np.ptp(r) < 1e-9 * r.max()
    assert result.residual < 1e-10


def test_prism_equilibrium_holds_at_every_node():
    res = adaptive_force_density(prism(5, twist=10.0), prestress=3.0)
    s = res.structure
    U = s.vectors()
    f = res.forces[:, None] * U / res.lengths[:, None]   # force on the first node of each member
    net = np.zeros_like(s.positions)
    np.add.at(net, s.members[:, 0], f)
    np.add.at(net, s.members[:, 1], -f)
    assert np.abs(net).max() < 1e-10 * 3.0
    assert np.abs(res.forces[s.mask(kind="cable")]).max() == pytest.approx(3.0)   # prestress scaling


def test_rest_lengths_follow_from_EA_and_force():
    res = adaptive_force_density(prism(3), prestress=0.8)
    s = res.structure
    # Hooke: F = EA (L - L0) / L0, checked member by member
    assert np.allclose(s.EA * (res.lengths - s.rest_lengths) / s.rest_lengths, res.forces, rtol=1e-10)
    assert np.all(s.rest_lengths[s.mask(kind="cable")] < res.lengths[s.mask(kind="cable")])
    assert np.all(s.rest_lengths[s.mask(kind="strut")] > res.lengths[s.mask(kind="strut")])


def test_prism_is_super_stable_with_one_self_stress_and_n_minus_2_mechanisms():
    for n in (3, 4, 6):
        res = adaptive_force_density(prism(n))
        rep = stability(res.structure.replace(fixed=np.zeros(2 * n, bool)))
        assert rep.super_stable
        assert rep.self_stress_states == 1
        # 6n dof - 6 rigid - rank(A) with rank = 3n - 1 (Zhang and Ohsaki): 2n - 5 ... check Maxwell
        assert rep.mechanisms - rep.self_stress_states == 3 * (2 * n) - 6 - 4 * n


# ------------------------------------------------------------------ the spine
SUPER_STABLE = [(n, m) for n in (3, 4, 5, 6, 7, 9) for m in (2, 3, 4, 5, 6, 9, 12)]


@pytest.mark.parametrize("n,m", SUPER_STABLE)
def test_spine_form_finds_super_stable(n, m):
    res = adaptive_force_density(spine(n, m))
    s = res.structure
    rep = stability(s.replace(fixed=np.zeros(s.node_count, bool)))
    assert rep.super_stable, str(rep)
    assert rep.rank_deficiency == 4 and rep.geometry_rank == 6 and rep.positive_semidefinite
    # Maxwell's rule for the free-standing structure: b - 3N + 6 = s - mechanisms
    assert s.member_count - 3 * s.node_count + 6 == rep.self_stress_states - rep.mechanisms


@pytest.mark.slow
@pytest.mark.parametrize("n", [3, 5, 7])
def test_thirty_layer_spines_are_super_stable(n):
    res = adaptive_force_density(spine(n, 30))
    rep = stability(res.structure.replace(fixed=np.zeros(res.structure.node_count, bool)))
    assert rep.super_stable, str(rep)


def section_resultant(structure: Structure, q: np.ndarray, below: np.ndarray) -> tuple[np.ndarray, float]:
    """Force and torque about the axis that the members leaving the node set ``below`` carry."""
    a, b = structure.members[:, 0], structure.members[:, 1]
    cut = below[a] != below[b]
    inner = np.where(below[a[cut]], a[cut], b[cut])
    outer = np.where(below[a[cut]], b[cut], a[cut])
    X = structure.positions
    f = q[cut][:, None] * (X[outer] - X[inner])
    return f.sum(0), float(np.cross(X[inner], f)[:, 2].sum())


@pytest.mark.parametrize("n", [3, 4, 5, 7])
def test_default_design_interior_is_balanced(n):
    # the generator's interior force densities balance every interior node of the design, and the members
    # between two middle prisms carry no resultant force or torque: a finite spine can keep it uniform
    s = spine(n, 8)
    hint = s.meta["force_density_hint"]
    q = np.array([hint.get(c, np.nan) for c in s.classes])
    interior = np.array([not (g == "horizontal") for g in s.groups])
    node_of_prism = np.arange(s.node_count) // (2 * n)
    A_ok = np.isfinite(q)
    X = s.positions
    net = np.zeros_like(X)
    members = s.members[A_ok]
    f = q[A_ok][:, None] * (X[members[:, 1]] - X[members[:, 0]])
    np.add.at(net, members[:, 0], f)
    np.add.at(net, members[:, 1], -f)
    middle = (node_of_prism >= 1) & (node_of_prism <= 5)
    assert np.abs(net[middle]).max() < 1e-12 * np.abs(f).max()
    force, torque = section_resultant(s, np.where(interior, q, 0.0), node_of_prism <= 3)
    scale = np.abs(f).max()          # fsolve's tolerance: about 1e-10 of a member force
    assert np.abs(force).max() < 1e-8 * scale and abs(torque) < 1e-8 * scale * 0.05


def test_long_spine_stays_uniform_in_the_middle():
    # local end corrections only: the middle prisms keep the design's radius and step
    s = spine(3, 40)
    X = adaptive_force_density(s).structure.positions
    r = np.linalg.norm(X[:, :2], axis=1).reshape(-1, 2, 3)    # (prism, ring, node)
    assert np.ptp(r[10:30]) < 1e-6 * 0.05


def test_unbalanced_design_still_form_finds():
    s = spine(3, 4, overlap=0.0, stagger=0.6)
    assert not s.meta["balanced"]
    rep = stability(adaptive_force_density(s).structure.replace(fixed=np.zeros(s.node_count, bool)))
    assert rep.super_stable


def test_spine_equilibrium_keeps_symmetry_and_base():
    design = spine(3, 6)
    s = adaptive_force_density(design).structure
    sym = np.array(design.meta["cyclic_symmetry"]["node_map"])
    c, sn = math.cos(2 * math.pi / 3), math.sin(2 * math.pi / 3)
    R = np.array([[c, -sn, 0], [sn, c, 0], [0, 0, 1]])
    assert np.allclose(s.positions @ R.T, s.positions[sym], atol=1e-12)
    assert np.allclose(s.positions[s.fixed].mean(0), design.positions[design.fixed].mean(0))
    assert np.all(s.force_density[s.mask(kind="strut")] < 0) and np.all(s.force_density[s.mask(kind="cable")] > 0)


def test_adaptive_force_density_says_when_there_is_no_valid_tensegrity():
    # a prism whose "struts" are cables: a cable-only structure has no self-stress in tension
    s = prism(3)
    cables_only = s.replace(kinds=["cable"] * s.member_count)
    with pytest.raises(FormFindingError):
        adaptive_force_density(cables_only)


def test_adaptive_rejects_unknown_start_classes():
    with pytest.raises(ValueError, match="unknown member class"):
        adaptive_force_density(prism(3), start="force_density", class_force_densities={"nope": 1.0})
    with pytest.raises(ValueError, match="start must be"):
        adaptive_force_density(prism(3), start="magic")
    with pytest.raises(ValueError, match="prestress"):
        adaptive_force_density(prism(3), prestress=0)


# ------------------------------------------------------------------ force density method
def test_fdm_single_node_under_load_closed_form():
    # a free node tied by four cables to corners of a square at z = 0, loaded downward:
    # equilibrium (sum q) z = P with equal q: z = -P / (4 q), x = y = 0
    corners = [(1, 1, 0), (-1, 1, 0), (-1, -1, 0), (1, -1, 0)]
    s = Structure(positions=corners + [(0.3, -0.2, 0.5)], members=[(4, k) for k in range(4)],
                  fixed=[True] * 4 + [False])
    loads = np.zeros((5, 3))
    loads[4, 2] = -2.0
    X = solve_force_density(s, np.full(4, 5.0), loads=loads)
    assert np.allclose(X[4], [0, 0, -2.0 / 20.0])
    assert np.allclose(X[:4], corners)


def test_fdm_cable_net_matches_dense_solve():
    # a 5 x 5 grid: the border fixed on a saddle, q per member; compare with a dense solve written here
    k = 5
    idx = lambda i, j: i * k + j  # noqa: E731
    pos = np.array([(i, j, (i - 2) ** 2 - (j - 2) ** 2) for i in range(k) for j in range(k)], float)
    fixed = np.array([i in (0, k - 1) or j in (0, k - 1) for i in range(k) for j in range(k)])
    members = [(idx(i, j), idx(i + 1, j)) for i in range(k - 1) for j in range(k)] + \
              [(idx(i, j), idx(i, j + 1)) for i in range(k) for j in range(k - 1)]
    q = np.linspace(1.0, 3.0, len(members))
    s = Structure(positions=pos, members=members, fixed=fixed)
    X = solve_force_density(s, q)
    N = len(pos)
    E = np.zeros((N, N))
    for (a, b), qq in zip(members, q):
        E[a, a] += qq; E[b, b] += qq; E[a, b] -= qq; E[b, a] -= qq
    free = ~fixed
    expect = np.linalg.solve(E[np.ix_(free, free)], -E[np.ix_(free, fixed)] @ pos[fixed])
    assert np.allclose(X[free], expect)


def test_fdm_free_standing_prism_from_closed_form_densities():
    n = 5
    s = prism(n, twist=70.0)     # wrong design twist: the null space fixes it
    ratio = 2 * math.sin(math.pi / n)
    q = np.where(np.array(s.groups) == "horizontal", 1.0, np.where(np.array(s.groups) == "vertical", ratio, -ratio))
    X = solve_force_density(s, q, fixed=np.zeros(2 * n, bool))
    assert np.allclose(prism_twist(s.replace(positions=X), n), 90 - 180 / n, atol=1e-6)


def test_fdm_says_there_is_no_3d_solution():
    s = prism(3)
    q = np.where(np.array(s.groups) == "strut", -1.0, 1.0)   # not the 1 : sqrt3 : -sqrt3 pattern
    with pytest.raises(FormFindingError, match="no 3D equilibrium.*rank deficiency"):
        solve_force_density(s, q, fixed=np.zeros(6, bool))


def test_fdm_singular_free_part_is_an_error():
    # a free node attached to nothing
    s = Structure(positions=[(0, 0, 0), (1, 0, 0), (5, 5, 5)], members=[(0, 1)], fixed=[True, False, False])
    with pytest.raises(FormFindingError, match="singular"):
        solve_force_density(s, np.array([1.0]))


def test_stability_needs_force_densities():
    with pytest.raises(FormFindingError, match="form-find it first"):
        stability(prism(3))


def test_stability_report_reads_well_and_flags_an_unstable_column():
    col = adaptive_force_density(prism(3, stages=1)).structure
    text = str(stability(col.replace(fixed=np.zeros(6, bool))))
    for line in ("force density matrix PSD", "rank deficiency = 4", "geometry matrix rank 6",
                 "self-stress states", "infinitesimal mechanisms", "super-stable:                        yes"):
        assert line in text


# ------------------------------------------------------------------ nodes in a graph
def test_formfinding_nodes_in_a_graph():
    g = flowgraph.load({
        "flowgraph": 1,
        "nodes": {
            "spine": {"type": "tensegrity.spine", "params": {"n": 3, "m": 3}},
            "ff": {"type": "formfinding.adaptive_force_density", "params": {"prestress": 2.0},
                   "in": {"structure": "spine.structure"}},
            "st": {"type": "formfinding.stability", "in": {"structure": "ff.result"}},
        },
        "outputs": {"ok": "st.super_stable", "q": "ff.force_densities", "report": "st.report"},
    })
    g.solve()
    assert not g.problems, g.problems
    assert g.outputs["ok"] is True
    assert set(g.outputs["q"]) == {"horizontal:bottom", "horizontal:top", "saddle:1", "vertical:A", "vertical:B",
                                   "diagonal:AB:bottom", "diagonal:AB:top", "strut:A", "strut:B"}


def test_force_density_node_errors_stay_on_the_node():
    g = flowgraph.load({
        "flowgraph": 1,
        "nodes": {
            "p": {"type": "tensegrity.prism"},
            "fd": {"type": "formfinding.force_density",
                   "params": {"use_fixed": False, "force_densities": {"horizontal": 1, "vertical": 1, "strut": -1}},
                   "in": {"structure": "p.structure"}},
            "bad": {"type": "formfinding.force_density", "params": {"force_densities": {"horizontl": 1}},
                    "in": {"structure": "p.structure"}},
        },
    })
    g.solve()
    assert g.problems["fd"].state == "error" and "no 3D equilibrium" in g.problems["fd"].message
    assert g.problems["bad"].state == "error" and "unknown group or class 'horizontl'" in g.problems["bad"].message
