"""The force density method's singular and ill-conditioned cases (``flowgraph_nodes.structure.force_density``).

Ground truth.  A twisted n-prism at its equilibrium force densities 1 : 2 sin(pi/n) : -2 sin(pi/n)
(horizontal : vertical : strut) with its bottom ring fixed has a free height: the free-standing
force density matrix E has the null vector z (the height of every node), which vanishes on the
fixed ring, so the free nodes' matrix E_ff is exactly singular for every n.  More plainly still,
E_ff = q_h L_ring + (q_v + q_s) I for a prism (L_ring the top ring's Laplacian), singular whenever
q_v = -q_s.  Before, the LU noticed at n = 3, 5, 6 and silently returned a flat prism at n = 4.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

import flowgraph
from flowgraph_nodes.structure.force_density import DENSE_CHECK_LIMIT, RCOND_MIN, solve_force_density
from flowgraph_nodes.structure.matrices import FormFindingError
from flowgraph_nodes.structure.model import Structure
from flowgraph_nodes.structure.tensegrity import prism


def prism_q(s: Structure, n: int, vertical: float | None = None) -> np.ndarray:
    r = 2 * math.sin(math.pi / n)
    v = r if vertical is None else vertical
    g = np.array(s.groups)
    return np.where(g == "horizontal", 1.0, np.where(g == "vertical", v, -r))


@pytest.mark.parametrize("n", [3, 4, 5, 6, 7, 8])
def test_prism_with_its_ring_fixed_is_singular_for_every_n(n):
    s = prism(n)
    with pytest.raises(FormFindingError, match=r"force density matrix \(%d free nodes\) is singular "
                                               r"\(rank deficiency 1, reciprocal condition number" % n) as err:
        solve_force_density(s, prism_q(s, n))
    assert "no unique equilibrium" in str(err.value) and "A01" in str(err.value)


@pytest.mark.parametrize("n", [3, 4, 5, 6, 7, 8])
def test_prism_force_density_node_reports_it_for_every_n(n):
    r = 2 * math.sin(math.pi / n)
    g = flowgraph.load({"flowgraph": 1, "nodes": {
        "p": {"type": "tensegrity.prism", "params": {"n": n}},
        "fd": {"type": "formfinding.force_density",
               "params": {"use_fixed": True, "force_densities": {"horizontal": 1, "vertical": r, "strut": -r}},
               "in": {"structure": "p.structure"}}}})
    g.solve()
    assert g.problems["fd"].state == "error" and "is singular" in g.problems["fd"].message


@pytest.mark.parametrize("n", [3, 4, 5, 6, 7, 8])
def test_prism_free_standing_gives_the_closed_form_twist(n):
    # the same force densities without the supports: the null space, twist 90 - 180/n
    s = prism(n, twist=90 - 180 / n + 11)
    X = solve_force_density(s, prism_q(s, n), fixed=np.zeros(2 * n, bool))
    top = X[n:] - X[n:].mean(0)
    bottom = X[:n] - X[:n].mean(0)
    a = np.degrees(np.arctan2(top[:, 1], top[:, 0]) - np.arctan2(bottom[(np.arange(n) + 1) % n, 1],
                                                                 bottom[(np.arange(n) + 1) % n, 0]))
    assert np.allclose((a + 180) % 360 - 180, 90 - 180 / n, atol=1e-6)


@pytest.mark.parametrize("n", [3, 4, 5, 6, 7, 8])
def test_prism_off_the_singular_pattern_solves(n):
    # q_v + q_s > 0: E_ff = q_h L + (q_v + q_s) I is positive definite; no load: the top ring lies in the base plane
    s = prism(n)
    X = solve_force_density(s, prism_q(s, n, vertical=4.0))
    assert np.allclose(X[n:, 2], 0.0, atol=1e-12)
    # and with a load it is the closed form: each top node carries P_z / (q_v + q_s) below the ring
    loads = np.zeros((2 * n, 3))
    loads[n:, 2] = -1.0
    X = solve_force_density(s, prism_q(s, n, vertical=4.0), loads=loads)
    assert np.allclose(X[n:, 2], -1.0 / (4.0 - 2 * math.sin(math.pi / n)), rtol=1e-12)


def test_threshold_is_the_stated_reciprocal_condition_number():
    # E_ff = q_h L + d I for the prism: its eigenvalues are d + 4 q_h sin^2(pi k / n), so the reciprocal
    # condition number is d / (d + 4) for even n; set it just either side of RCOND_MIN
    n = 4
    s = prism(n)
    r = 2 * math.sin(math.pi / n)
    for rcond, ok in ((3 * RCOND_MIN, True), (RCOND_MIN / 3, False)):
        d = 4 * rcond / (1 - rcond)
        q = prism_q(s, n, vertical=r + d)
        if ok:
            assert np.all(np.isfinite(solve_force_density(s, q)))
        else:
            with pytest.raises(FormFindingError, match=r"ill-conditioned|rank deficiency"):
                solve_force_density(s, q)
    # the threshold can be lowered on purpose
    d = 4 * (RCOND_MIN / 3)
    assert np.all(np.isfinite(solve_force_density(s, prism_q(s, n, vertical=r + d), rcond_min=RCOND_MIN / 10)))


def test_a_node_held_by_nothing_is_named():
    s = Structure(positions=[(0, 0, 0), (1, 0, 0), (5, 5, 5)], members=[(0, 1)], names=["a", "b", "loose"],
                  fixed=[True, False, False])
    with pytest.raises(FormFindingError, match=r"singular .* the free nodes loose can move"):
        solve_force_density(s, np.array([1.0]))


def test_large_structures_are_checked_too():
    # a cable chain of more free nodes than the dense check handles, fixed at both ends: well posed;
    # then a node tied by a cable and a strut in parallel whose force densities cancel
    k = DENSE_CHECK_LIMIT + 50
    pos = [(i, 0.0, 0.0) for i in range(k + 2)]
    members = [(i, i + 1) for i in range(k + 1)]
    fixed = [True] + [False] * k + [True]
    s = Structure(positions=pos, members=members, fixed=fixed)
    X = solve_force_density(s, np.ones(k + 1), loads=np.tile([0.0, 0.0, -1.0], (k + 2, 1)))
    # a uniformly loaded chain: z = -x (L - x) / 2 with unit q and load
    x = np.arange(k + 2, dtype=float)
    assert np.allclose(X[:, 2], -x * (k + 1 - x) / 2, rtol=1e-9)
    # a node tied to the chain by two members whose force densities cancel: held by nothing
    cancelling = Structure(positions=pos + [(k / 2 + 0.5, 1.0, 0.0)],
                           members=members + [(k // 2 + 1, k + 2), (k // 2 + 1, k + 2)],
                           fixed=fixed + [False])
    for strut in (-2.0, -2.0 + 1e-12):       # exactly (the LU fails) and nearly (the LU succeeds) cancelling
        with pytest.raises(FormFindingError, match=f"singular .* the free nodes N{k + 2} can move"):
            solve_force_density(cancelling, np.concatenate([np.ones(k + 1), [2.0, strut]]))
