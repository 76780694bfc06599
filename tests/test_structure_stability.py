"""The stability report's eigenvalue spectrum (``flowgraph_nodes.structure.stability``) against closed forms.

The twisted n-prism's force density matrix is block circulant.  In Fourier mode k (theta = 2 pi k / n)
each ring contributes 4 q_h sin^2(theta / 2) + q_v + q_s on the diagonal and the rings couple through
-(q_s + q_v e^{-i theta}); at the equilibrium q_v = -q_s = 2 q_h sin(pi / n) the 2 x 2 block has the
eigenvalues 4 q_h s_k (s_k +- s_1) with s_k = |sin(pi k / n)|: zero for k = 0 (twice) and k = 1, n - 1
(once each), so the rank deficiency is 4, and non-negative since s_k >= s_1 for k >= 1.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sla

import flowgraph
from flowgraph_nodes.structure.adaptive import adaptive_force_density
from flowgraph_nodes.structure.matrices import DENSE_LIMIT, connectivity, force_density_matrix, spectrum
from flowgraph_nodes.structure.stability import stability
from flowgraph_nodes.structure.tensegrity import prism, spine


def prism_spectrum(n: int, q_h: float) -> np.ndarray:
    s = np.abs(np.sin(np.pi * np.arange(n) / n))
    return np.sort(np.concatenate([4 * q_h * s * (s + s[1]), 4 * q_h * s * (s - s[1])]))


def free(structure):
    return structure.replace(fixed=np.zeros(structure.node_count, bool))


@pytest.mark.parametrize("n", [3, 4, 5, 6, 7, 9, 12])
def test_prism_spectrum_is_the_closed_form(n):
    res = adaptive_force_density(prism(n, twist=90 - 180 / n + 7), prestress=2.5)
    rep = stability(free(res.structure))
    q_h = res.class_force_densities["horizontal"]
    expect = prism_spectrum(n, q_h)
    assert rep.spectrum.shape == (2 * n,)
    assert np.allclose(rep.spectrum, expect, rtol=0, atol=1e-9 * expect.max())
    assert rep.rank_deficiency == 4 and rep.positive_semidefinite and rep.super_stable
    assert rep.fifth_eigenvalue == pytest.approx(expect[4] / expect.max(), abs=1e-9)


def test_spectrum_of_given_force_densities():
    # q only: a prism's E depends on neither its positions nor its twist
    n = 5
    s = free(prism(n, twist=3.0))
    r = 2 * math.sin(math.pi / n)
    q = np.array([{"horizontal": 1.0, "vertical": r, "strut": -r}[g] for g in s.groups])
    assert np.allclose(stability(s, force_density=q).spectrum, prism_spectrum(n, 1.0), atol=1e-12)


@pytest.mark.parametrize("n,m", [(3, 3), (4, 5), (5, 6), (3, 12)])
def test_super_stable_spine_spectrum(n, m):
    s = free(adaptive_force_density(spine(n, m)).structure)
    rep = stability(s)
    w = rep.spectrum
    assert w.shape == (s.node_count,) and np.all(np.diff(w) >= 0)       # every eigenvalue, ascending
    top = np.abs(w).max()
    assert np.all(np.abs(w[:4]) < 1e-8 * top)                            # rank deficiency 4 ...
    assert w[4] > 1e-6 * top                                             # ... exactly
    assert np.all(w >= -1e-9 * top)                                      # positive semi-definite
    assert w.sum() == pytest.approx(2 * s.force_density @ np.ones(s.member_count), rel=1e-9)   # the trace
    assert rep.super_stable
    with pytest.raises(ValueError):
        w[0] = 1.0                                                       # read-only, like the Structure's arrays


@pytest.mark.parametrize("q_v,q_s", [(1.0, -1.0), (0.7, -1.3), (2.0, -0.5), (1.0, 1.0)])
def test_prism_spectrum_for_any_force_densities(q_v, q_s):
    # mode k: 4 q_h s_k^2 + q_v + q_s +- |q_s + q_v e^{-i theta_k}|; off the equilibrium pattern the
    # rank deficiency is not 4, and the report says the structure is not super-stable
    n, q_h = 5, 1.0
    theta = 2 * np.pi * np.arange(n) / n
    a = 4 * q_h * np.sin(theta / 2) ** 2 + q_v + q_s
    c = np.sqrt(q_s ** 2 + q_v ** 2 + 2 * q_s * q_v * np.cos(theta))
    expect = np.sort(np.concatenate([a + c, a - c]))
    s = free(prism(n))
    q = np.array([{"horizontal": q_h, "vertical": q_v, "strut": q_s}[g] for g in s.groups])
    rep = stability(s, force_density=q)
    assert np.allclose(rep.spectrum, expect, atol=1e-12)
    assert not rep.super_stable and rep.rank_deficiency == int(np.sum(np.abs(expect) < 1e-8 * np.abs(expect).max()))
    assert rep.positive_semidefinite == bool(expect[0] > -1e-9 * np.abs(expect).max())


def test_banded_spectrum_of_a_large_spine_matches_dense():
    s = spine(3, 210)                                  # 1254 nodes: above the dense limit
    assert s.node_count > DENSE_LIMIT
    q = np.array([s.meta["force_density_hint"].get(c, 1.0) for c in s.classes])
    E = force_density_matrix(connectivity(s), q)
    assert np.allclose(spectrum(E), sla.eigvalsh(E.toarray()), atol=1e-11 * np.abs(q).max())


def test_report_carries_the_spectrum():
    res = adaptive_force_density(prism(4))
    rep = stability(free(res.structure))
    d = rep.to_dict()
    assert d["spectrum"] == rep.spectrum.tolist() and len(d["spectrum"]) == 8
    assert "eigenvalues of E (N/m)" in str(rep)


def test_stability_node_outputs_the_spectrum():
    g = flowgraph.load({"flowgraph": 1, "nodes": {
        "p": {"type": "tensegrity.prism", "params": {"n": 6}},
        "ff": {"type": "formfinding.adaptive_force_density", "in": {"structure": "p.structure"}},
        "st": {"type": "formfinding.stability", "in": {"structure": "ff.result"}}},
        "outputs": {"w": "st.spectrum", "q": "ff.force_densities", "ok": "st.super_stable"}})
    g.solve()
    assert not g.problems, g.problems
    assert g.outputs["ok"] is True
    assert np.allclose(g.outputs["w"], prism_spectrum(6, g.outputs["q"]["horizontal"]),
                       atol=1e-9 * g.outputs["q"]["horizontal"])
