"""The spine's two strut patterns: ``same`` (X_{i-0} - X_{i-1}, the default) and ``next`` (X_{i-0} - X_{(i+1)-1}).

Ground truth for ``next``: for n = 3 it is the mirror image of ``same``.  Reflect the ``same`` spine in
the xz plane (y -> -y) and renumber each prism's bottom ring i -> -i and top ring i -> 1 - i (mod 3):
horizontals, saddles, diagonals and verticals map onto themselves (the vertical X_{i-0} - X_{(i-1)-1}
becomes X_{i-0} - X_{(i+2)-1} = X_{i-0} - X_{(i-1)-1} for n = 3) and every strut becomes
X_{i-0} - X_{(i+1)-1}.  A mirror image of an equilibrium is an equilibrium with the same force
densities, so the ``next`` spine's design and form-found equilibrium must be the ``same`` ones,
reflected.  For n > 3 the vertical cable ends two nodes away from the strut's top: a different
tensegrity, which form-finds as a single prism and otherwise reports that it has no valid tensegrity.
"""
from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

import flowgraph
from flowgraph.errors import GraphValidationError
from flowgraph_nodes.structure.adaptive import adaptive_force_density
from flowgraph_nodes.structure.matrices import FormFindingError
from flowgraph_nodes.structure.stability import stability
from flowgraph_nodes.structure.tensegrity import spine

MIRROR = np.diag([1.0, -1.0, 1.0])


def mirror_index(n: int, m: int) -> np.ndarray:
    """For each node of the ``next`` spine, the node of the ``same`` spine it is the mirror image of."""
    return np.array([k * 2 * n + j * n + ((-i) % n if j == 0 else (1 - i) % n)
                     for k in range(m - 1) for j in range(2) for i in range(n)])


def strut_names(s):
    return [name for name, kind in zip(s.member_names(), s.kinds) if kind == "strut"]


@pytest.mark.parametrize("n", [3, 4, 5, 7])
@pytest.mark.parametrize("m", [2, 3, 4, 6])
def test_next_pattern_connectivity(n, m):
    same, nxt = spine(n, m), spine(n, m, struts="next")
    # the same counts, the same cables, only the struts differ
    assert nxt.counts() == same.counts()
    cables = lambda s: [nm for nm, k in zip(s.member_names(), s.kinds) if k == "cable"]  # noqa: E731
    assert cables(nxt) == cables(same)
    # every node carries exactly one strut, from a bottom ring node i to the top ring node i + 1
    ends = nxt.members[nxt.mask(kind="strut")]
    assert Counter(ends.ravel().tolist()) == {v: 1 for v in range(nxt.node_count)}
    for a, b in ends.tolist():              # node index k 2n + j n + i
        (ka, ja, ia), (kb, jb, ib) = (np.unravel_index(v, (m - 1, 2, n)) for v in (a, b))
        assert ka == kb and (ja, jb) == (0, 1) and ib == (ia + 1) % n      # one prism, bottom i to top i + 1
    assert strut_names(spine(3, 2, struts="next")) == ["A00-A11", "A10-A21", "A20-A01"]
    assert nxt.meta["struts"] == "next" and same.meta["struts"] == "same"


@pytest.mark.parametrize("m", [2, 3, 4, 5, 6, 9])
def test_next_design_is_the_mirror_image_for_n_3(m):
    same, nxt = spine(3, m), spine(3, m, struts="next")
    assert nxt.meta["balanced"] == same.meta["balanced"]
    assert np.allclose(nxt.positions, same.positions[mirror_index(3, m)] @ MIRROR, atol=1e-15)


@pytest.mark.parametrize("m", [2, 3, 4, 6, 12])
def test_next_equilibrium_is_the_mirror_image_for_n_3(m):
    same, nxt = adaptive_force_density(spine(3, m)), adaptive_force_density(spine(3, m, struts="next"))
    for c, q in same.class_force_densities.items():
        assert nxt.class_force_densities[c] == pytest.approx(q, rel=1e-8)
    X_same, X_next = same.structure.positions, nxt.structure.positions
    assert np.allclose(X_next, X_same[mirror_index(3, m)] @ MIRROR, atol=1e-9 * np.abs(X_same).max())
    rep = stability(nxt.structure.replace(fixed=np.zeros(nxt.structure.node_count, bool)))
    assert rep.super_stable, str(rep)


@pytest.mark.parametrize("n", [4, 5, 6])
def test_next_single_prism_form_finds_for_larger_n(n):
    res = adaptive_force_density(spine(n, 2, struts="next"))
    rep = stability(res.structure.replace(fixed=np.zeros(res.structure.node_count, bool)))
    assert rep.super_stable, str(rep)


@pytest.mark.parametrize("n,m", [(4, 3), (5, 4), (7, 3), (4, 6)])
def test_next_spine_reports_when_it_cannot_form_find(n, m):
    with pytest.raises(FormFindingError, match="no valid tensegrity here"):
        adaptive_force_density(spine(n, m, struts="next"))


def test_struts_param_in_a_graph_and_its_errors():
    g = flowgraph.load({"flowgraph": 1, "nodes": {
        "s": {"type": "tensegrity.spine", "params": {"n": 3, "m": 4, "struts": "next"}},
        "ff": {"type": "formfinding.adaptive_force_density", "in": {"structure": "s.structure"}},
        "st": {"type": "formfinding.stability", "in": {"structure": "ff.result"}}},
        "outputs": {"ok": "st.super_stable", "s": "s.structure"}})
    g.solve()
    assert not g.problems, g.problems
    assert g.outputs["ok"] is True and strut_names(g.outputs["s"])[0] == "A00-A11"
    with pytest.raises(ValueError, match="struts must be 'same'"):
        spine(3, 3, struts="diagonal")
    with pytest.raises(GraphValidationError, match="param 'struts': expected one of 'same', 'next'"):
        flowgraph.load({"flowgraph": 1, "nodes": {"s": {"type": "tensegrity.spine", "params": {"struts": "diagonal"}}}})
