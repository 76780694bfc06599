"""Every iterative solver of the structure subpackage ends, with a result or a clear error, within its budget.

Inputs at, near (imbalance between the tolerance 1e-12 and the active-set threshold 1e-9, where
``adaptive_force_density`` used to double its active set forever) and far from equilibrium.  Each
call runs under a wall-clock guard (a daemon thread joined with a generous timeout) and, for the
Gauss-Newton loops, under a count of Levenberg-Marquardt rounds that raises inside the loop, so a
regression fails instead of hanging the suite.
"""
from __future__ import annotations

import threading

import numpy as np
import pytest
import scipy.sparse as sp

import flowgraph_nodes.structure.symmetry as symmetry
from flowgraph_nodes.structure.adaptive import adaptive_force_density, zhang_ohsaki
from flowgraph_nodes.structure.gauss_newton import levenberg_marquardt
from flowgraph_nodes.structure.matrices import FormFindingError, class_matrix, connectivity, residual
from flowgraph_nodes.structure.spine_design import balanced_design
from flowgraph_nodes.structure.tensegrity import prism, spine

TIMEOUT = 120.0      # seconds: generous on a shared, loaded machine; a hang never ends


def within(seconds, fn, *args, **kwargs):
    """fn(*args, **kwargs), failing the test if it has not returned after ``seconds``."""
    box = {}

    def run():
        try:
            box["value"] = fn(*args, **kwargs)
        except BaseException as exc:  # handed back to the test below
            box["error"] = exc

    worker = threading.Thread(target=run, daemon=True)
    worker.start()
    worker.join(seconds)
    if worker.is_alive():
        pytest.fail(f"{getattr(fn, '__name__', fn)} did not return within {seconds} s")
    if "error" in box:
        raise box["error"]
    return box["value"]


@pytest.fixture
def round_limit(monkeypatch):
    """Count the reduced Gauss-Newton's rounds; more than ``limit`` raises inside the loop."""
    calls = {"n": 0}

    def limited(limit):
        real = symmetry.levenberg_marquardt

        def counted(*args, **kwargs):
            calls["n"] += 1
            if calls["n"] > limit:
                raise RuntimeError(f"more than {limit} active-set rounds: the loop does not end")
            return real(*args, **kwargs)

        monkeypatch.setattr(symmetry, "levenberg_marquardt", counted)
        return calls

    return limited


@pytest.fixture(scope="module")
def equilibrium():
    """The n = 3, m = 3 spine at its equilibrium (the input of the reported hang)."""
    return adaptive_force_density(spine(3, 3)).structure


def stretched(structure, eps):
    """The equilibrium with its upper half raised by a relative eps: symmetric, imbalance about eps."""
    X = structure.positions.copy()
    X[:, 2] *= 1 + eps * (X[:, 2] > X[:, 2].mean())
    return structure.replace(positions=X)


def imbalance(structure):
    return residual(connectivity(structure), structure.force_density, structure.positions)


def no_symmetry(structure):
    return structure.replace(meta={k: v for k, v in structure.meta.items() if k != "cyclic_symmetry"})


# ------------------------------------------------------------------ adaptive force density
@pytest.mark.parametrize("eps,where", [(0.0, "at"), (1e-13, "at"), (1e-11, "near"), (3e-11, "near"),
                                       (1e-10, "near"), (1e-6, "far"), (1e-2, "far")])
@pytest.mark.parametrize("reduced", [True, False], ids=["symmetry-reduced", "all nodes"])
def test_adaptive_ends_at_near_and_far_from_equilibrium(equilibrium, round_limit, eps, where, reduced):
    s = stretched(equilibrium, eps)
    if where == "near":
        assert 1e-12 < imbalance(s) < 1e-9      # between the tolerance and the active-set threshold
    if not reduced:
        s = no_symmetry(s)
    rounds = round_limit(10)
    res = within(TIMEOUT, adaptive_force_density, s, max_iterations=40)
    assert res.residual < 1e-11 and res.iterations <= 40
    assert rounds["n"] <= 10
    if where != "far":
        assert res.iterations <= 3
        assert np.abs(res.structure.positions - equilibrium.positions).max() < 1e-8


def test_the_reported_hang_ends_in_one_round_of_everything(equilibrium, round_limit):
    # every node balanced to within 1e-9 but the whole not within 1e-12: no active node to grow from
    rounds = round_limit(3)
    res = within(TIMEOUT, adaptive_force_density, stretched(equilibrium, 1e-11))
    assert res.residual < 1e-12 and rounds["n"] == 1


@pytest.mark.parametrize("reduced", [True, False], ids=["symmetry-reduced", "all nodes"])
def test_adaptive_budget_is_the_whole_budget(reduced, round_limit):
    # far from equilibrium with a tiny budget: a clear error that counts no more than the budget
    round_limit(10)
    design = spine(3, 12, overlap=0.0, stagger=0.6)        # unbalanced: the correction spans the spine
    design = design if reduced else no_symmetry(design)
    with pytest.raises(FormFindingError, match=r"no self-equilibrium found .* after [0-2] iterations"):
        within(TIMEOUT, adaptive_force_density, design, max_iterations=2)


def test_a_design_with_no_valid_tensegrity_ends_with_an_error():
    s = prism(3)
    for start in ("geometry", "force_density"):
        with pytest.raises(FormFindingError):
            within(TIMEOUT, adaptive_force_density, s.replace(kinds=["cable"] * s.member_count), start=start,
                   stage1_iterations=50)


@pytest.mark.parametrize("stages", [2, 3])
def test_a_stacked_column_ends_with_an_error(stages):
    with pytest.raises(FormFindingError, match="cables in compression or struts in tension"):
        within(TIMEOUT, adaptive_force_density, prism(3, stages=stages))


# ------------------------------------------------------------------ Zhang and Ohsaki's iteration
def prism_classes(n):
    s = prism(n)
    labels, G = class_matrix(s.classes)
    ratio = 2 * np.sin(np.pi / n)
    exact = np.array([{"horizontal": 1.0, "vertical:0": ratio, "strut:0": -ratio}[c] for c in labels])
    return s, connectivity(s), G, exact


@pytest.mark.parametrize("n", [3, 5])
@pytest.mark.parametrize("offset,where", [(0.0, "at"), (1e-9, "near"), (0.4, "far")])
def test_zhang_ohsaki_ends_at_near_and_far(n, offset, where):
    s, C, G, exact = prism_classes(n)
    start = exact * np.array([1.0, 1.0 + offset, 1.0 - offset])
    t, used = within(TIMEOUT, zhang_ohsaki, C, G, start, 500, 1e-6)
    assert 1 <= used <= 500
    if where != "far":
        assert used == 1
    assert t[1] / t[0] == pytest.approx(exact[1], rel=1e-5)


def test_zhang_ohsaki_stops_at_its_budget():
    s, C, G, exact = prism_classes(3)
    cables_only = np.array([1.0, 1.0, 1.0])     # E positive definite: never reaches rank deficiency 4
    t, used = within(TIMEOUT, zhang_ohsaki, C, G, cables_only, 7, 1e-6)
    assert used == 7 and np.all(np.isfinite(t))


# ------------------------------------------------------------------ the Levenberg-Marquardt loop
@pytest.mark.parametrize("x0,where", [(np.sqrt(2.0), "at"), (np.sqrt(2.0) + 1e-9, "near"), (40.0, "far")])
def test_levenberg_marquardt_ends_at_near_and_far(x0, where):
    f = lambda x: x ** 2 - 2.0  # noqa: E731
    jac = lambda x: sp.csr_matrix([[2.0 * x[0]]])  # noqa: E731
    x, its, ok = within(TIMEOUT, levenberg_marquardt, np.array([x0]), f, jac, lambda x: abs(f(x)[0]) < 1e-14, 30)
    assert ok and its <= 30 and x[0] == pytest.approx(np.sqrt(2.0), rel=1e-14)
    if where == "at":
        assert its <= 1


def test_levenberg_marquardt_without_a_solution_returns_unconverged():
    f = lambda x: x ** 2 + 1.0  # noqa: E731  (no real root: the damping grows until it gives up)
    jac = lambda x: sp.csr_matrix([[2.0 * x[0]]])  # noqa: E731
    x, its, ok = within(TIMEOUT, levenberg_marquardt, np.array([3.0]), f, jac, lambda x: False, 200)
    assert not ok and its <= 200 and abs(x[0]) < 0.1        # towards the least-squares minimum at 0


def test_levenberg_marquardt_with_nothing_to_move():
    x, its, ok = levenberg_marquardt(np.zeros(0), lambda x: np.ones(2), lambda x: sp.csr_matrix((2, 0)),
                                     lambda x: False, 50)
    assert (its, ok) == (0, False)


# ------------------------------------------------------------------ the balanced-design solve
@pytest.mark.parametrize("n,twist,where", [
    (3, 50.0, "at"),             # the default design: balanced
    (3, 50.5, "near"),
    (5, 75.0, "far"),            # another twist: still solvable
    (7, 90 - 180 / 7 + 60 / 7, "none"),   # no balanced design at this twist
    (6, 75.0, "none"),
    (12, 50.0, "none"),
])
def test_balanced_design_ends(n, twist, where):
    found = within(TIMEOUT, balanced_design, n, 0.05, 0.05, twist)
    assert (found is None) == (where == "none")
    if found is not None:
        overlap, stagger = found
        assert 0 <= overlap < 0.025 and 0 < stagger < 1


@pytest.mark.parametrize("n,struts", [(7, "same"), (9, "same"), (12, "same"), (5, "next")])
def test_spine_default_design_search_ends(n, struts):
    # where no balanced design exists at the default twist, smaller margins are tried, then a fallback
    s = within(TIMEOUT, spine, n, 3, struts=struts)
    assert s.node_count == 4 * n
