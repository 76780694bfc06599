"""solver.relax and the two solvers, against ground truth computed independently in the tests:
closed forms, the funicular polygon of a hanging chain, the prism twist 90 - 180/n, a scipy.optimize
minimisation of the same energy, and a plain per-goal re-statement of Kangaroo 2's step."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import optimize

import flowgraph
from flowgraph_nodes.solver import Anchor, DivergenceError, Load, Members, Relaxation, Tendon, relax
from flowgraph_nodes.structure.model import Structure

MODES = ("static", "kangaroo")
TIGHT = dict(threshold=1e-30)          # Kangaroo run to machine precision (its default stops at 1e-15)


def solve(x, goals, mode, **kw):
    opts = dict(TIGHT) if mode == "kangaroo" else {}
    opts.update(kw)
    res = relax(x, goals, mode=mode, max_iterations=400_000 if mode == "kangaroo" else None, **opts)
    assert res.converged, (mode, res.iterations, res.residual)
    return res


# ------------------------------------------------------------------------ closed forms
@pytest.mark.parametrize("mode", MODES)
def test_single_spring_under_load_moves_F_over_k(mode):
    """Anchor - spring - particle, load along the spring: the end moves by exactly F / k."""
    k, F, L0 = 250.0, 7.5, 1.3
    x = np.array([[0.0, 0, 0], [0.2, 0.1, -L0]])                       # start off the axis
    goals = [Anchor([0]), Members.spring([[0, 1]], rest=L0, stiffness=k), Load([1], [0, 0, -F])]
    res = solve(x, goals, mode)
    np.testing.assert_allclose(res.points[1], [0, 0, -(L0 + F / k)], rtol=0, atol=1e-9 * F / k)
    assert res.forces[0] == pytest.approx(F, rel=1e-9)
    np.testing.assert_allclose(res.reactions[0], [0, 0, F], atol=1e-9 * F)
    d = F / k
    assert res.energy == pytest.approx(0.5 * k * d * d - F * (L0 + d), rel=1e-9)


@pytest.mark.parametrize("mode", MODES)
def test_particle_between_two_anchored_springs(mode):
    """Springs k1, k2 in parallel on one particle between two anchors: displacement F / (k1 + k2)."""
    k1, k2, F = 40.0, 160.0, 3.0
    x = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])
    goals = [Anchor([0, 2]), Members.spring([[0, 1], [1, 2]], rest=1.0, stiffness=[k1, k2]), Load([1], [F, 0, 0])]
    res = solve(x, goals, mode)
    assert res.points[1, 0] - 1.0 == pytest.approx(F / (k1 + k2), rel=1e-9)
    np.testing.assert_allclose(res.forces, [F * k1 / (k1 + k2), -F * k2 / (k1 + k2)], rtol=1e-9)


def test_kangaroo_default_threshold_is_kangaroos_accuracy():
    """With Kangaroo's own stopping rule (mean v^2 < 1e-15) the answer is close, not exact."""
    k, F = 250.0, 7.5
    x = np.array([[0.0, 0, 0], [0.0, 0, -1.0]])
    goals = [Anchor([0]), Members.spring([[0, 1]], rest=1.0, stiffness=k), Load([1], [0, 0, -F])]
    res = relax(x, goals, mode="kangaroo")
    assert res.converged
    assert abs(res.points[1, 2] + 1.0 + F / k) < 1e-6


def kangaroo_reference(x, springs, anchors, loads, iterations, damping=0.9):
    """Kangaroo 2's momentum step, written out per goal in plain Python (independent of the solver).

    springs: (i, j, rest, k) with Kangaroo's Spring weighting 2k; anchors: (i, target, strength);
    loads: (i, force).  Per iteration: x += v; sum weight * move and weight over goals; a = sum / weight;
    v += a; x += a; v *= damping if a . v < 0; zero move stops the particle.
    """
    x = [np.array(p, float) for p in x]
    v = [np.zeros(3) for _ in x]
    for _ in range(iterations):
        for p in range(len(x)):
            x[p] = x[p] + v[p]
        ms = [np.zeros(3) for _ in x]
        ws = [0.0 for _ in x]
        for i, j, rest, k in springs:
            d = x[j] - x[i]
            L = math.sqrt(d @ d)
            m = 0.5 * (L - rest) * d / L
            ms[i] += 2 * k * m
            ms[j] -= 2 * k * m
            ws[i] += 2 * k
            ws[j] += 2 * k
        for i, target, strength in anchors:
            ms[i] += strength * (np.asarray(target) - x[i])
            ws[i] += strength
        for i, force in loads:
            ms[i] += np.asarray(force, float)
            ws[i] += 1.0
        for p in range(len(x)):
            if not ms[p].any():
                v[p] = np.zeros(3)
                continue
            a = ms[p] / ws[p]
            v[p] = v[p] + a
            x[p] = x[p] + a
            if a @ v[p] < 0:
                v[p] = v[p] * damping
    return np.array(x)


@pytest.mark.parametrize("momentum_iterations", [1, 7, 60])
def test_kangaroo_mode_follows_kangaroos_step_exactly(momentum_iterations):
    """Not only the fixed point: the iterates themselves are Kangaroo 2's, to round-off."""
    rng = np.random.default_rng(3)
    x = rng.normal(size=(5, 3))
    springs = [(0, 1, 1.0, 3.0), (1, 2, 0.7, 10.0), (2, 3, 1.5, 1.0), (3, 4, 1.0, 4.0), (4, 0, 2.0, 2.0), (1, 3, 1.2, 5.0)]
    anchors = [(0, [0.0, 0.0, 0.0], 100.0), (2, [1.0, 1.0, 0.0], 50.0)]
    loads = [(3, [0.0, 0.0, -2.0]), (4, [0.5, 0.0, 0.0])]
    goals = [Members.spring([s[:2] for s in springs], rest=[s[2] for s in springs], stiffness=[s[3] for s in springs]),
             Anchor([a[0] for a in anchors], [a[1] for a in anchors], strength=[a[2] for a in anchors]),
             Load([ld[0] for ld in loads], [ld[1] for ld in loads])]
    r = Relaxation(x, goals, mode="kangaroo", threshold=0.0)
    r.run(max_iterations=momentum_iterations)
    np.testing.assert_allclose(r.x, kangaroo_reference(x, springs, anchors, loads, momentum_iterations),
                               rtol=1e-12, atol=1e-12)


# ------------------------------------------------------------------------ hanging chain
def funicular(span, dz, rest, k, P):
    """Exact equilibrium of an elastic chain under vertical point loads, from statics alone.

    The horizontal tension H is the same in every link; the vertical component jumps by the load at
    each joint: t_k = (H, V0 + sum_{i <= k} P_i).  Link k stretches to rest_k + |t_k| / k_k along t_k.
    H and V0 are found so that the chain ends at the second support (scipy root finding).
    """
    cum = np.concatenate([[0.0], np.cumsum(P)])

    def ends(params):
        H, V0 = params
        t = np.stack([np.full(len(rest), H), V0 + cum], axis=1)
        T = np.linalg.norm(t, axis=1)
        seg = (rest + T / k)[:, None] * t / T[:, None]
        return seg.sum(0) - [span, dz], seg

    sol = optimize.root(lambda p: ends(p)[0], [sum(P), -sum(P) / 2], tol=1e-15)
    assert sol.success and np.abs(ends(sol.x)[0]).max() < 1e-12
    seg = ends(sol.x)[1]
    xz = np.concatenate([[[0.0, 0.0]], np.cumsum(seg, axis=0)])
    return np.column_stack([xz[:, 0], np.zeros(len(xz)), xz[:, 1]]), sol.x


def chain_problem(n=12):
    rng = np.random.default_rng(11)
    span, dz = 10.0, 1.5
    rest = np.full(n, 1.0)
    k = rng.uniform(2e3, 1e4, n)
    P = rng.uniform(1.0, 5.0, n - 1)
    s = np.linspace(0, 1, n + 1)
    start = np.column_stack([span * s, np.zeros(n + 1), dz * s - 3.0 * np.sin(math.pi * s)])
    goals = [Anchor([0, n], [[0, 0, 0], [span, 0, dz]]),
             Members.cable(np.column_stack([np.arange(n), np.arange(1, n + 1)]), rest=rest, stiffness=k),
             Load(np.arange(1, n), np.column_stack([np.zeros((n - 1, 2)), -P]))]
    return start, goals, (span, dz, rest, k, P)


@pytest.mark.parametrize("mode", MODES)
def test_hanging_chain_matches_the_funicular_polygon(mode):
    start, goals, (span, dz, rest, k, P) = chain_problem()
    exact, (H, V0) = funicular(span, dz, rest, k, P)
    res = solve(start, goals, mode)
    np.testing.assert_allclose(res.points, exact, rtol=0, atol=1e-9 * span)
    # force balance at every free particle, scaled by the loads
    assert res.residual < 1e-9 * P.max()
    # the supports carry the loads: reactions equal the end links' tensions
    np.testing.assert_allclose(res.reactions[0], [-H, 0, -V0], rtol=1e-8, atol=1e-9)   # minus the first link's pull
    np.testing.assert_allclose(res.reactions.sum(0), [0, 0, P.sum()], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(res.forces, np.hypot(H, V0 + np.concatenate([[0], np.cumsum(P)])), rtol=1e-8)
    np.testing.assert_allclose(res.strains, res.forces / k / rest, rtol=1e-9)


# ------------------------------------------------------------------------ slack cables
@pytest.mark.parametrize("mode", MODES)
def test_a_slack_cable_has_no_force_and_no_effect(mode):
    x = np.array([[0.0, 0, 0], [0.0, 0, -1.0], [1.0, 0, 0]])
    base = [Anchor([0, 2]), Load([1], [0, 0, -20.0])]
    taut = Members.cable([[0, 1]], rest=1.0, stiffness=100.0)
    slack = Members.cable([[2, 1]], rest=3.0, stiffness=100.0)             # far longer than its span
    alone = solve(x, base + [taut], mode)
    both = solve(x, base + [taut, slack], mode)
    np.testing.assert_allclose(both.points, alone.points, atol=1e-12)
    assert both.forces[1] == 0.0 and both.strains[1] < 0
    np.testing.assert_allclose(both.points[1], [0, 0, -1.2], atol=1e-9)


def slack_net(n=6):
    """A cable net whose cables are all longer than the grid: the load pulls most taut, a few stay slack."""
    idx = np.arange(n * n).reshape(n, n)
    pairs = np.concatenate([np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], 1),
                            np.stack([idx[:-1, :].ravel(), idx[1:, :].ravel()], 1)])
    g = np.stack(np.meshgrid(np.arange(n), np.arange(n), indexing="ij"), -1).reshape(-1, 2).astype(float)
    x = np.column_stack([g, np.zeros(n * n)])
    edge = np.zeros((n, n), bool)
    edge[0] = edge[-1] = edge[:, 0] = edge[:, -1] = True
    rest = np.where(np.arange(len(pairs)) % 7 == 3, 1.3, 1.05)           # every 7th much longer
    inner = np.flatnonzero(~edge.ravel())
    force = np.zeros((len(inner), 3))
    force[:, 2] = -np.where(inner == idx[2, 2], 30.0, 2.0)
    goals = [Anchor(np.flatnonzero(edge.ravel())), Members.cable(pairs, rest=rest, stiffness=200.0),
             Load(inner, force)]
    return x, goals, pairs, rest


def net_energy(z, x0, free, pairs, rest, k, loads):
    """Independent energy of a tension-only net (numpy), for scipy.optimize."""
    x = x0.copy().reshape(-1)
    x[free] = z
    x = x.reshape(-1, 3)
    d = x[pairs[:, 1]] - x[pairs[:, 0]]
    L = np.linalg.norm(d, axis=1)
    e = np.maximum(L - rest, 0.0)
    E = 0.5 * (k * e * e).sum() - sum(float(f @ x[i]) for i, f in loads)
    g = np.zeros_like(x)
    t = (k * e / L)[:, None] * d
    np.add.at(g, pairs[:, 1], t)
    np.add.at(g, pairs[:, 0], -t)
    for i, f in loads:
        g[i] -= f
    return E, g.reshape(-1)[free]


def test_tension_only_net_both_modes_and_scipy_agree():
    x, goals, pairs, rest = slack_net()
    st = solve(x, goals, "static")
    kg = solve(x, goals, "kangaroo")
    np.testing.assert_allclose(kg.points, st.points, atol=1e-9)
    assert np.all(st.forces >= 0) and np.any(st.forces == 0) and np.any(st.forces > 0)
    L = st.lengths
    assert np.all(L[st.forces == 0] <= rest[st.forces == 0] + 1e-12)
    free = np.flatnonzero(~np.repeat(np.isin(np.arange(len(x)), goals[0].indices), 3))
    loads = [(int(i), f) for i, f in zip(goals[2].indices, goals[2].force)]
    z0 = st.points.reshape(-1)[free] + 0.05 * np.random.default_rng(0).normal(size=len(free))
    ref = optimize.minimize(net_energy, z0, args=(x, free, pairs, rest, 200.0, loads), jac=True, method="BFGS",
                            options={"gtol": 1e-11, "maxiter": 10000})
    np.testing.assert_allclose(st.points.reshape(-1)[free], ref.x, atol=1e-7)


# ------------------------------------------------------------------------ tensegrity prism
def prism_problem(n, twist_deg, *, ratio=1000.0, seed=0):
    """A twisted n-prism (bottom ring exact supports), closed-form geometry at a chosen twist.

    Top node j sits at angle 2 pi j / n + twist; the vertical cable runs from bottom j to top j, the strut
    from bottom j - 1 to top j, top and bottom n-gons of ring cables.  Rest lengths come from the
    ideal prism (twist 90 - 180/n): cables 15 % short (prestress), struts at length, struts `ratio` times
    stiffer than cables.
    """
    R, h = 1.0, 1.4
    j = np.arange(n)

    def geometry(tw):
        a = 2 * np.pi * j / n
        bottom = np.column_stack([R * np.cos(a), R * np.sin(a), np.zeros(n)])
        top = np.column_stack([R * np.cos(a + tw), R * np.sin(a + tw), np.full(n, h)])
        return np.concatenate([bottom, top])

    ring = np.concatenate([np.stack([j, (j + 1) % n], 1), np.stack([n + j, n + (j + 1) % n], 1)])
    vertical = np.stack([j, n + j], 1)
    strut = np.stack([(j - 1) % n, n + j], 1)
    ideal = geometry(math.radians(90 - 180 / n))
    cables = np.concatenate([ring, vertical])
    Lc = np.linalg.norm(ideal[cables[:, 1]] - ideal[cables[:, 0]], axis=1) * 0.85
    Ls = np.linalg.norm(ideal[strut[:, 1]] - ideal[strut[:, 0]], axis=1)
    EA = 100.0
    goals = [Anchor(j), Members.cable(cables, rest=Lc, stiffness=EA / Lc), Members.bar(strut, rest=Ls, EA=EA * ratio)]
    x = geometry(math.radians(twist_deg))
    x[n:] += 0.02 * np.random.default_rng(seed).normal(size=(n, 3))
    return x, goals


def twist_of(x, n):
    """Mean angle from each bottom node to the top node its vertical cable reaches, in degrees."""
    a_b = np.arctan2(x[:n, 1], x[:n, 0])
    a_t = np.arctan2(x[n:, 1], x[n:, 0])
    return math.degrees(np.mean(np.angle(np.exp(1j * (a_t - a_b)))))


@pytest.mark.parametrize("n", [3, 4, 5])
def test_prism_relaxes_to_the_classical_twist(n):
    """Twist 90 - 180/n, whatever the stiffness or the prestress.

    Derivation: at a top node the ring cables pull radially inward (symmetry).  Strut and vertical
    cable rise by the same height, so vertical balance gives them equal force densities q (the strut
    pushing, the cable pulling): their sum is q (b_c - b_s), the chord from the strut's bottom node
    (angle -2 pi / n relative to the cable's) to the cable's.  That chord points at angle pi/2 - pi/n
    and must be radial at the top node to balance the ring: the top node sits pi/2 - pi/n from the
    bottom node of its vertical cable.
    """
    x, goals = prism_problem(n, twist_deg=0.0)                  # untwisted (and perturbed) start
    assert abs(twist_of(x, n) - (90 - 180 / n)) > 25
    res = solve(x, goals, "static")
    assert twist_of(res.points, n) == pytest.approx(90 - 180 / n, abs=1e-7)
    np.testing.assert_allclose(res.points[n:, :2].mean(0), 0, atol=1e-9)             # top stays centred
    assert np.all(res.forces[: 3 * n] > 0) and np.all(res.forces[3 * n:] < 0)         # cables pull, struts push
    # a stable equilibrium: the tangent stiffness is positive definite
    H, _ = Relaxation(res.points, goals, mode="static").stiffness()
    assert np.linalg.eigvalsh(H.toarray()).min() > 0


@pytest.mark.parametrize("n", [3, 4])
def test_both_modes_agree_on_a_prism(n):
    x, goals = prism_problem(n, twist_deg=20.0, ratio=20.0, seed=n)
    st = solve(x, goals, "static")
    kg = solve(x, goals, "kangaroo")
    np.testing.assert_allclose(kg.points, st.points, atol=1e-8)
    assert twist_of(kg.points, n) == pytest.approx(90 - 180 / n, abs=1e-6)


# ------------------------------------------------------------------------ stiff column vs scipy
def column(stages, ratio=1000.0):
    """Stacked 3-prisms sharing rings, alternating twist, bottom ring fixed; cables prestrained 2 %."""
    n = 3
    tw = math.radians(30.0)
    ang = np.concatenate([[0.0], np.cumsum([tw if s % 2 == 0 else -tw for s in range(stages)])])
    th = ang[:, None] + 2 * np.pi * np.arange(n)[None, :] / n
    x = np.stack([np.cos(th), np.sin(th), np.arange(stages + 1)[:, None] * np.ones(n)], -1).reshape(-1, 3)
    node = lambda s, i: s * n + i % n  # noqa: E731
    struts, cables = [], []
    for s in range(stages):
        hand = 1 if s % 2 == 0 else -1
        for i in range(n):
            struts.append((node(s, i - hand), node(s + 1, i)))
            cables.append((node(s, i), node(s + 1, i)))
            cables.append((node(s + 1, i), node(s + 1, i + 1)))
    struts, cables = np.array(struts), np.array(cables)
    Lc = np.linalg.norm(x[cables[:, 1]] - x[cables[:, 0]], axis=1) / 1.02
    Ls = np.linalg.norm(x[struts[:, 1]] - x[struts[:, 0]], axis=1)
    goals = [Anchor(np.arange(n), x[:n]), Members.cable(cables, rest=Lc, stiffness=1e3 / Lc),
             Members.bar(struts, rest=Ls, EA=1e3 * ratio)]
    return x, goals, (cables, Lc, 1e3 / Lc, struts, Ls, 1e3 * ratio / Ls)


def column_energy(z, x0, free, parts):
    """Independent energy, gradient and Hessian of the column (numpy): cables tension only, bars both."""
    cables, Lc, kc, struts, Ls, ks = parts
    x = x0.copy().reshape(-1)
    x[free] = z
    x = x.reshape(-1, 3)
    E = 0.0
    g = np.zeros(x.size)
    H = np.zeros((x.size, x.size))
    for pairs, rest, k, tension_only in ((cables, Lc, kc, True), (struts, Ls, ks, False)):
        for (i, j), r, kk in zip(pairs, rest, k):
            d = x[j] - x[i]
            L = np.linalg.norm(d)
            e = L - r
            if tension_only and e <= 0:
                continue
            E += 0.5 * kk * e * e
            u = d / L
            gi = kk * e * u
            K = kk * np.outer(u, u) + kk * e / L * (np.eye(3) - np.outer(u, u))
            si, sj = slice(3 * i, 3 * i + 3), slice(3 * j, 3 * j + 3)
            g[sj] += gi
            g[si] -= gi
            H[si, si] += K
            H[sj, sj] += K
            H[si, sj] -= K
            H[sj, si] -= K
    return E, g[free], H[np.ix_(free, free)]


def test_static_mode_on_a_stiff_column_matches_an_independent_minimisation():
    """Struts 1000 times stiffer than cables: a small residual alone would not prove the positions."""
    x, goals, parts = column(5)
    rng = np.random.default_rng(5)
    start = x.copy()
    start[3:] += 0.02 * rng.normal(size=start[3:].shape)
    res = solve(start, goals, "static")
    free = np.arange(9, x.size)
    ref = optimize.minimize(lambda z: column_energy(z, x, free, parts)[:2], res.points.reshape(-1)[free] + 1e-3,
                            jac=True, hess=lambda z: column_energy(z, x, free, parts)[2], method="trust-exact",
                            options={"gtol": 1e-13})
    H = column_energy(ref.x, x, free, parts)[2]
    cond = np.linalg.cond(H)
    assert cond > 1e5                                                    # badly conditioned indeed
    np.testing.assert_allclose(res.points.reshape(-1)[free], ref.x, atol=1e-9)
    # and from a different start the same equilibrium
    start2 = x.copy()
    start2[3:] += 0.02 * rng.normal(size=start2[3:].shape)
    np.testing.assert_allclose(solve(start2, goals, "static").points, res.points, atol=1e-9)


# ------------------------------------------------------------------------ divergence
@pytest.mark.parametrize("mode", MODES)
def test_unrestrained_load_is_reported_as_divergence(mode):
    x = np.array([[0.0, 0, 0], [1.0, 0, 0], [5.0, 0, 0]])
    goals = [Anchor([0]), Members.spring([[0, 1]], rest=1.0, stiffness=10.0), Load([2], [0, 0, -1.0])]
    with pytest.raises(DivergenceError, match=r"particle 2 ran away .* at iteration \d+"):
        relax(x, goals, mode=mode, max_iterations=1_000_000)


def test_overflow_is_reported_as_not_finite():
    x = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    goals = [Anchor([0]), Members.spring([[0, 1]], rest=1.0, stiffness=10.0), Load([1], [0, 0, -1e308])]
    with pytest.raises(DivergenceError, match=r"particle 1 has a non-finite position"):
        relax(x, goals, mode="kangaroo", max_iterations=100)


# ------------------------------------------------------------------------ the node
CHAIN = """\
flowgraph: 1
nodes:
  pts: {type: core.value, params: {value: [[0, 0, 0], [1, 0, -0.5], [2, 0, -0.5], [3, 0, 0]]}}
  sup: {type: goals.anchor, params: {indices: [0, 3]}, in: {points: pts.value}}
  links: {type: goals.cable, params: {pairs: [[0, 1], [1, 2], [2, 3]], EA: 1000.0, rest_length: 1.1}}
  w: {type: goals.load, params: {indices: [1, 2], force: [0, 0, -10.0]}}
  all: {type: goals.merge, params: {count: 3}, in: {goals1: sup.goal, goals2: links.goal, goals3: w.goal}}
  relax: {type: solver.relax, params: {mode: MODE, PARAMS}, in: {points: pts.value, goals: all.goals}}
  after: {type: core.expression, params: {expr: "len(f)"}, in: {f: relax.forces}}
"""


def chain_graph(mode="static", **params):
    extra = ", ".join(f"{k}: {v}" for k, v in params.items()) or "max_iterations: 0"
    return flowgraph.load(CHAIN.replace("MODE", mode).replace("PARAMS", extra))


@pytest.mark.parametrize("mode", MODES)
def test_node_solves_and_reports(mode):
    g = chain_graph(mode, threshold=1e-30) if mode == "kangaroo" else chain_graph(mode)
    g.run(ticks=1)
    assert not g.problems, {k: v.message for k, v in g.problems.items()}
    x = g.get("relax.points")
    assert g.get("relax.converged") is True
    assert np.allclose(x[1, [0, 2]], [3 - x[2, 0], x[2, 2]])             # symmetric
    f = g.get("relax.forces")
    np.testing.assert_allclose(g.get("relax.reactions").sum(0), [0, 0, 20.0], atol=1e-8)
    assert f[0] == pytest.approx(f[2]) and np.all(f > 0)
    assert "cable 0-1" in g.get("relax.table")
    assert g.get("after.result") == 3


def test_node_warm_starts_and_animates_with_a_budget():
    g = chain_graph("kangaroo", max_iterations=20)
    g.run(ticks=1)
    assert g.get("relax.iterations") == 20 and g.get("relax.converged") is False
    g.run(ticks=3)                                      # expires itself while not converged
    assert g.get("relax.iterations") == 80
    g.run(ticks=200)
    assert g.get("relax.converged") is True
    done = g.get("relax.iterations")
    g.run(ticks=5)                                      # converged: no more work
    assert g.get("relax.iterations") == done
    g.set("w.force", [0, 0, -12.0])                     # a change continues from the solution
    g.run(ticks=1)
    assert g.get("relax.iterations") == done + 20
    g.set("relax.reset", True)
    g.run(ticks=1)
    assert g.get("relax.iterations") == 20


def test_static_node_warm_start_needs_fewer_iterations():
    g = chain_graph("static")
    g.run(ticks=1)
    first = g.get("relax.iterations")
    g.set("w.force", [0, 0, -10.5])
    g.run(ticks=1)
    assert g.get("relax.iterations") - first < first


def test_node_takes_a_structure_and_gives_it_back_relaxed():
    s = Structure(positions=[[0, 0, 0], [0, 0, -1.0]], members=[[0, 1]], kinds=["cable"], EA=[100.0],
                  rest_lengths=[1.0], fixed=[True, False])
    text = """\
flowgraph: 1
nodes:
  s: {type: structure.load, params: {path: s.json}}
  g: {type: goals.from_structure, in: {structure: s.structure}}
  w: {type: goals.load, params: {indices: [1], force: [0, 0, -5.0]}}
  m: {type: goals.merge, in: {goals1: g.goals, goals2: w.goal}}
  r: {type: solver.relax, params: {mode: static}, in: {structure: s.structure, goals: m.goals}}
"""
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        s.save_json(Path(d) / "s.json")
        (Path(d) / "g.yaml").write_text(text)
        g = flowgraph.load(Path(d) / "g.yaml")
        g.run(ticks=1)
    out = g.get("r.structure")
    assert isinstance(out, Structure)
    np.testing.assert_allclose(out.positions[1], [0, 0, -1.05], atol=1e-12)
    assert g.get("r.strains")[0] == pytest.approx(0.05)


BAD = {
    "points shape": ("""\
flowgraph: 1
nodes:
  pts: {type: core.value, params: {value: [[0, 0], [1, 0]]}}
  sup: {type: goals.anchor, params: {indices: [0]}}
  relax: {type: solver.relax, in: {points: pts.value, goals: sup.goal}}
  after: {type: core.expression, params: {expr: "len(f)"}, in: {f: relax.forces}}
""", "relax", "input 'points': expected an N x 3 array"),
    "index out of range": ("""\
flowgraph: 1
nodes:
  pts: {type: core.value, params: {value: [[0, 0, 0], [1, 0, 0]]}}
  sup: {type: goals.anchor, params: {indices: [0]}}
  w: {type: goals.load, params: {indices: [7]}}
  m: {type: goals.merge, in: {goals1: sup.goal, goals2: w.goal}}
  relax: {type: solver.relax, in: {points: pts.value, goals: m.goals}}
  after: {type: core.expression, params: {expr: "len(f)"}, in: {f: relax.forces}}
""", "relax", "goal 1 (load) refers to particle 7, but there are 2 particles (input 'points')"),
    "negative stiffness": ("""\
flowgraph: 1
nodes:
  pts: {type: core.value, params: {value: [[0, 0, 0], [1, 0, 0]]}}
  c: {type: goals.cable, params: {pairs: [[0, 1]], EA: -3.0}, in: {points: pts.value}}
  relax: {type: solver.relax, in: {points: pts.value, goals: c.goal}}
  after: {type: core.expression, params: {expr: "len(f)"}, in: {f: relax.forces}}
""", "c", "input 'EA': axial stiffness must be >= 0"),
    "no points": ("""\
flowgraph: 1
nodes:
  sup: {type: goals.anchor, params: {indices: [0]}}
  relax: {type: solver.relax, in: {goals: sup.goal}}
  after: {type: core.expression, params: {expr: "len(f)"}, in: {f: relax.forces}}
""", "relax", "input 'points': give the initial positions"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_errors_stay_on_the_node_and_name_the_port(case):
    text, node, message = BAD[case]
    g = flowgraph.load(text)
    g.run(ticks=1)
    st = g.status(node)
    assert st.state == "error" and message in st.message, st.message
    assert g.status("after").state == "skipped"


def test_bad_params_are_refused_at_load():
    with pytest.raises(Exception, match="mode"):
        flowgraph.load("flowgraph: 1\nnodes:\n  r: {type: solver.relax, params: {mode: bouncy}}\n").solve()


def test_divergence_is_an_error_on_the_node():
    text = CHAIN.replace("MODE", "kangaroo").replace("PARAMS", "max_iterations: 100000").replace(
        "indices: [0, 3]}, in: {points: pts.value}", "indices: [0]}, in: {points: pts.value}").replace(
        "pairs: [[0, 1], [1, 2], [2, 3]]", "pairs: [[0, 1], [1, 2]]").replace(
        "indices: [1, 2], force", "indices: [3], force")
    g = flowgraph.load(text)
    g.run(ticks=1)
    st = g.status("relax")
    assert st.state == "error" and "DivergenceError" in st.message and "particle 3 ran away" in st.message
    assert "iteration" in st.message
    assert g.status("after").state == "skipped"


def test_tendon_shortening_lifts_the_load():
    """A tendon through an eyelet: shortening it by dL raises the hanging particle (and tension is shared)."""
    x = np.array([[0.0, 0, 0], [1.0, 0, -1.0], [2.0, 0, 0]])
    base = [Anchor([0, 2]), Load([1], [0, 0, -10.0])]
    L = 2 * math.sqrt(2)
    lo = solve(x, base + [Tendon([[0, 1, 2]], rest=[L], EA=1e4)], "static")
    hi = solve(x, base + [Tendon([[0, 1, 2]], rest=[L - 0.2], EA=1e4)], "static")
    assert hi.points[1, 2] > lo.points[1, 2] + 0.05
    # the eyelet slides to the middle; both halves make the same angle: T = 10 / (2 sin a)
    for r in (lo, hi):
        a = math.atan2(-r.points[1, 2], r.points[1, 0])
        assert r.points[1, 0] == pytest.approx(1.0, abs=1e-9)
        assert r.forces[0] == pytest.approx(10 / (2 * math.sin(a)), rel=1e-8)


def test_roller_support_reacts_only_along_its_held_axis():
    """Anchor_xyz holding z only: a roller; the reaction is vertical, the particle slides freely in x, y."""
    x = np.array([[0.0, 0, 0], [1.0, 0, 0.5]])
    goals = [Anchor([0]), Anchor([1], axes=(False, False, True)), Members.spring([[0, 1]], rest=1.0, stiffness=50.0),
             Load([1], [0, 0, -4.0])]
    res = solve(x, goals, "static")
    assert res.points[1, 2] == 0.5                                    # held exactly
    L = np.linalg.norm(res.points[1])
    assert L == pytest.approx(1.0, abs=1e-9)                          # slid until the spring is at rest
    np.testing.assert_allclose(res.reactions[1], [0, 0, 4.0], atol=1e-9)


@pytest.mark.parametrize("mode", MODES)
def test_zero_length_member_does_not_produce_nan(mode):
    x = np.array([[0.0, 0, 0], [0.0, 0, 0], [1.0, 0, 0]])
    goals = [Anchor([0, 2]), Members.spring([[0, 1]], rest=1.0, stiffness=5.0),
             Members.spring([[1, 2]], rest=0.5, stiffness=5.0)]
    res = relax(x, goals, mode=mode, max_iterations=50_000)
    assert np.all(np.isfinite(res.points))


def test_spine_bends_towards_the_shortened_tendon():
    """The paper's n = 3 spine: shortening one tendon tilts the top plate towards it, the other two slacken."""
    from flowgraph_nodes.structure.formfinding import adaptive_force_density
    from flowgraph_nodes.solver.goal_nodes import from_structure
    from flowgraph_nodes.solver.goals.tendon import tendon
    from flowgraph_nodes.structure.tensegrity import spine

    s = adaptive_force_density(spine(3, 3), prestress=1.0).structure
    goals = from_structure.function(s, {}, math.nan, math.inf)["goals"]
    paths = [["A00", "A21", "B01"], ["A10", "A01", "B11"], ["A20", "A11", "B21"]]
    top = [s.index(nm) for nm in s.meta["end_plate"]]

    def relaxed(dL):
        t = tendon.function(s, None, paths, dL, math.nan, 500.0, 0.0, math.nan)["goal"]
        return solve(s.positions, goals + [t], "static")

    rest = relaxed([0.0, 0.0, 0.0])
    assert np.abs(rest.points - s.positions).max() < 1e-6             # the form-found state is in equilibrium
    bent = relaxed([-0.004, 0.0, 0.0])
    shift = bent.points[top].mean(0) - rest.points[top].mean(0)
    toward = s.positions[s.index("A00")] - s.positions[[s.index(p) for p in ("A00", "A10", "A20")]].mean(0)
    assert shift[:2] @ toward[:2] > 0 and np.linalg.norm(shift[:2]) > 1e-4
    assert bent.forces[-3] > 0 and bent.lengths[-3] < rest.lengths[-3]


# ------------------------------------------------------------------------ termination
def _column(stages=4):
    """A small prestressed column of springs and tension-only cables on a fixed base ring."""
    n = 3
    th = np.arange(n) * 2 * np.pi / n
    x = np.concatenate([np.column_stack([np.cos(th + 0.4 * s), np.sin(th + 0.4 * s), np.full(n, float(s))])
                        for s in range(stages + 1)])
    pairs = [(s * n + i, (s + 1) * n + i) for s in range(stages) for i in range(n)]
    pairs += [((s + 1) * n + i, (s + 1) * n + (i + 1) % n) for s in range(stages) for i in range(n)]
    pairs += [(s * n + i, (s + 1) * n + (i + 1) % n) for s in range(stages) for i in range(n)]
    L = np.linalg.norm(x[[b for _, b in pairs]] - x[[a for a, _ in pairs]], axis=1)
    goals = [Anchor(range(n)), Members.spring(pairs, rest=L * 0.98, stiffness=50.0),
             Load(range(stages * n, (stages + 1) * n), [0.3, 0.0, -0.5])]
    return x, goals


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("start", ["at", "near", "far"])
def test_every_run_ends_within_its_budget_at_near_and_far_from_equilibrium(mode, start):
    """A run returns a result (converged or not) within max_iterations, or raises DivergenceError; never loops."""
    x, goals = _column()
    eq = relax(x, goals, mode="static").points
    rng = np.random.default_rng(4)
    x0 = {"at": eq, "near": eq + 1e-7 * rng.normal(size=eq.shape), "far": eq + 0.3 * rng.normal(size=eq.shape)}[start]
    for budget in (1, 5, 50):
        r = Relaxation(x0, goals, mode=mode, threshold=1e-30)
        try:
            res = r.run(max_iterations=budget)
        except DivergenceError:
            continue
        assert res.iterations <= budget
        if res.converged:
            np.testing.assert_allclose(res.points, eq, atol=1e-6)
    if start == "at":
        res = Relaxation(eq, goals, mode="static").run(max_iterations=3)
        assert res.converged and res.iterations <= 1


@pytest.mark.parametrize("mode", MODES)
def test_a_time_budget_bounds_a_run(mode):
    x, goals = _column(30)
    r = Relaxation(x + 0.2, goals, mode=mode, threshold=1e-30)
    t0 = __import__("time").perf_counter()
    r.run(max_iterations=10_000_000, time_budget=0.05)
    assert __import__("time").perf_counter() - t0 < 10.0       # the budget (0.05 s), one iteration, the result: ends
