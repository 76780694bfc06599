"""Solver benchmark: ``solver.relax``'s two modes against a pure-Python Kangaroo loop and a scipy Newton.

Run:  python bench/solver.py            (about a minute; --quick for a shorter run)

BLAS is pinned to one thread and the compiled kernels are warmed up before
anything is timed.  Every figure is measured in the same run as its baselines,
each the best of the same number of repeats for every contender (the least
disturbed by other load):

* **baseline A**, a straightforward per-goal pure-Python Kangaroo 2 loop written
  here (goal objects with a calculate method, plain floats): time per iteration
  (the same iterations as ours) and goal evaluations per second;
* **baseline B**, a plain sparse Newton written here with numpy assembly and
  ``scipy.sparse.linalg.spsolve``, on the same energy, with backtracking and a
  Levenberg shift when the Hessian is indefinite.  It must converge to the same
  force tolerance as ours (relative residual 1e-9), else the bench says so;
* **baseline C**, each goal family's numpy reference (Kangaroo's Calculate,
  ``Goal.moves``) against its compiled kernel, goal evaluations per second.

Kangaroo's own stopping rule (mean squared velocity below 1e-15) stops before
equilibrium on stiff structures; the bench reports how far from it, and times
the compiled Kangaroo loop to the same force tolerance as Newton, within a cap.

Problems (built here):

* a stacked tensegrity column: rings of 3 nodes, each stage 3 struts + 3
  vertical cables + 3 ring cables, alternating twist, struts 1000 times
  stiffer than cables, cables prestrained 2 %, the bottom ring fixed; its
  equilibrium is found once, then every solver starts from the same random
  1 cm perturbation of it.  30 stages: 93 particles, 270 members; 300 stages:
  903 particles, 2700 members;
* a 100 x 100 cable net (10,000 particles, 19,800 cables), edges fixed,
  cables prestrained 5 % (EA 10 kN), 5 N on every free node: it sags about 6 m
  over its 99 m span.

Figures and targets: column static equilibrium <= 10 ms (30 stages) and
<= 150 ms (300 stages); Kangaroo <= 3 us per iteration for <= 100 particles
and >= 100 million goal evaluations per second on the net, counting the cables
alone (the loads' constant forces are summed once and the exact supports are
pinned coordinates: neither is evaluated per iteration); the net to static
equilibrium <= 0.5 s.  Positions are checked against baseline B's (an
independent implementation), not only residuals.
"""
from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402
import scipy.sparse.linalg as spla  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from flowgraph_nodes.solver import Anchor, Angle, Load, Members, Plane, Relaxation, Tendon  # noqa: E402
from flowgraph_nodes.solver.goal import NO_FABS, NO_ROWS, VARYING  # noqa: E402
from flowgraph_nodes.solver.goals.pressure import Pressure  # noqa: E402

RTOL = 1e-9          # the force tolerance every static contender converges to (relative to the force scale)


# ---------------------------------------------------------------------------------------- problems
class Problem:
    """Goals for our solver plus the same data as plain arrays for the baselines."""

    def __init__(self, x, fixed, pairs, lower, upper, k, loads):
        self.x = np.asarray(x, float)
        self.fixed = np.asarray(fixed, np.int64)
        self.pairs, self.lower, self.upper, self.k = pairs, lower, upper, k
        self.load_idx, self.load_f = loads
        self.goals = [Anchor(self.fixed, self.x[self.fixed]), Members(pairs, lower, upper, k)]
        if len(self.load_idx):
            self.goals.append(Load(self.load_idx, self.load_f))

    @property
    def evaluated_goals(self) -> int:
        """Goals evaluated per Kangaroo iteration: the members.  (Loads add a constant force, summed
        once per run; exact anchors are pinned coordinates: neither is evaluated per iteration.)"""
        return len(self.pairs)


def column(stages: int) -> Problem:
    n = 3
    tw = math.radians(30.0)
    ang = np.concatenate([[0.0], np.cumsum([tw if s % 2 == 0 else -tw for s in range(stages)])])
    th = ang[:, None] + 2 * np.pi * np.arange(n)[None, :] / n
    x = np.stack([np.cos(th), np.sin(th), np.arange(stages + 1)[:, None] * np.ones(n)], -1).reshape(-1, 3)
    struts, cables = [], []
    for s in range(stages):
        hand = 1 if s % 2 == 0 else -1
        for i in range(n):
            struts.append((s * n + (i - hand) % n, (s + 1) * n + i))
            cables.append((s * n + i, (s + 1) * n + i))
            cables.append(((s + 1) * n + i, (s + 1) * n + (i + 1) % n))
    struts, cables = np.array(struts), np.array(cables)
    Lc = np.linalg.norm(x[cables[:, 1]] - x[cables[:, 0]], axis=1) / 1.02
    Ls = np.linalg.norm(x[struts[:, 1]] - x[struts[:, 0]], axis=1)
    EA = 1e3
    pairs = np.concatenate([cables, struts])
    lower = np.concatenate([np.zeros(len(cables)), Ls])
    upper = np.concatenate([Lc, Ls])
    k = np.concatenate([EA / Lc, 1000 * EA / Ls])
    return Problem(x, np.arange(n), pairs, lower, upper, k, (np.zeros(0, np.int64), np.zeros((0, 3))))


def net(n: int = 100) -> Problem:
    idx = np.arange(n * n).reshape(n, n)
    pairs = np.concatenate([np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], 1),
                            np.stack([idx[:-1, :].ravel(), idx[1:, :].ravel()], 1)])
    g = np.stack(np.meshgrid(np.arange(n), np.arange(n), indexing="ij"), -1).reshape(-1, 2).astype(float)
    x = np.column_stack([g, np.zeros(n * n)])
    edge = np.zeros((n, n), bool)
    edge[0] = edge[-1] = edge[:, 0] = edge[:, -1] = True
    rest = np.full(len(pairs), 1.0 / 1.05)
    inner = np.flatnonzero(~edge.ravel())
    f = np.zeros((len(inner), 3))
    f[:, 2] = -5.0
    return Problem(x, np.flatnonzero(edge.ravel()), pairs, np.zeros(len(pairs)), rest, 1e4 / rest, (inner, f))


def perturbed(p: Problem, x: np.ndarray, seed: int = 1, amp: float = 0.01) -> np.ndarray:
    out = x.copy()
    free = np.setdiff1d(np.arange(len(x)), p.fixed)
    out[free] += amp * np.random.default_rng(seed).normal(size=(len(free), 3))
    return out


# ------------------------------------------------------------------ baseline A: pure-Python Kangaroo
class PyMember:
    """Kangaroo-style goal: a spring acting outside [lower, upper], moving each end by half the error."""

    def __init__(self, i, j, lower, upper, k):
        self.i, self.j, self.lower, self.upper, self.w = i, j, lower, upper, 2.0 * k

    def calculate(self, pos):
        a, b = pos[self.i], pos[self.j]
        dx, dy, dz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
        L = math.sqrt(dx * dx + dy * dy + dz * dz)
        if L > self.upper:
            s = 0.5 * (L - self.upper) / L
        elif L < self.lower:
            s = 0.5 * (L - self.lower) / L
        else:
            s = 0.0
        m = (s * dx, s * dy, s * dz)
        return ((self.i, m, self.w), (self.j, (-m[0], -m[1], -m[2]), self.w))


class PyLoad:
    def __init__(self, i, f):
        self.i, self.f = i, tuple(float(c) for c in f)

    def calculate(self, pos):
        return ((self.i, self.f, 1.0),)


class PyAnchor:
    def __init__(self, i, target):
        self.i, self.t = i, tuple(float(c) for c in target)

    def calculate(self, pos):
        p = pos[self.i]
        return ((self.i, (self.t[0] - p[0], self.t[1] - p[1], self.t[2] - p[2]), 1e12),)


class PyKangaroo:
    """Kangaroo 2's momentum step, one Python object per goal."""

    def __init__(self, p: Problem, x: np.ndarray):
        self.pos = [list(map(float, r)) for r in x]
        self.vel = [[0.0, 0.0, 0.0] for _ in self.pos]
        self.goals = ([PyMember(int(i), int(j), lo, hi, k) for (i, j), lo, hi, k in zip(p.pairs, p.lower, p.upper, p.k)]
                      + [PyLoad(int(i), f) for i, f in zip(p.load_idx, p.load_f)]
                      + [PyAnchor(int(i), x[i]) for i in p.fixed])

    def step(self, damping=0.9):
        pos, vel = self.pos, self.vel
        for p, v in zip(pos, vel):
            p[0] += v[0]
            p[1] += v[1]
            p[2] += v[2]
        ms = [[0.0, 0.0, 0.0] for _ in pos]
        ws = [0.0] * len(pos)
        for g in self.goals:
            for i, m, w in g.calculate(pos):
                s = ms[i]
                s[0] += w * m[0]
                s[1] += w * m[1]
                s[2] += w * m[2]
                ws[i] += w
        for p, v, s, w in zip(pos, vel, ms, ws):
            if w == 0.0 or (s[0] == 0.0 and s[1] == 0.0 and s[2] == 0.0):
                v[0] = v[1] = v[2] = 0.0
                continue
            a = (s[0] / w, s[1] / w, s[2] / w)
            for d in range(3):
                v[d] += a[d]
                p[d] += a[d]
            if a[0] * v[0] + a[1] * v[1] + a[2] * v[2] < 0.0:
                for d in range(3):
                    v[d] *= damping


# ------------------------------------------------------------------- baseline B: scipy sparse Newton
def scipy_newton(p: Problem, x0: np.ndarray, rtol: float = RTOL, max_iter: int = 1000):
    """Newton on the energy: numpy-vectorised gradient and Hessian (COO -> CSR), spsolve, backtracking.

    Returns (positions, iterations, converged): converged when the force residual at the free
    coordinates is below rtol times the largest force sum at a coordinate (ours' criterion).
    """
    x = x0.copy()
    n = len(x)
    fixed = np.zeros(3 * n, bool)
    fixed[(3 * p.fixed[:, None] + np.arange(3)).ravel()] = True
    free = np.flatnonzero(~fixed)
    i, j = p.pairs[:, 0], p.pairs[:, 1]
    F = np.zeros((n, 3))
    F[p.load_idx] = p.load_f

    def energy(x):
        L = np.linalg.norm(x[j] - x[i], axis=1)
        e = np.where(L > p.upper, L - p.upper, np.where(L < p.lower, L - p.lower, 0.0))
        return 0.5 * float((p.k * e * e).sum()) - float((F * x).sum())

    def grad_hess(x):
        d = x[j] - x[i]
        L = np.linalg.norm(d, axis=1)
        e = np.where(L > p.upper, L - p.upper, np.where(L < p.lower, L - p.lower, 0.0))
        act = (L >= p.upper) | (L <= p.lower)
        u = d / L[:, None]
        t = (p.k * e)[:, None] * u
        g = np.zeros((n, 3))
        np.add.at(g, j, t)
        np.add.at(g, i, -t)
        g -= F
        fabs = np.abs(F).copy()
        np.add.at(fabs, j, np.abs(t))
        np.add.at(fabs, i, np.abs(t))
        gd = p.k * e / L
        K = ((p.k - gd)[:, None, None] * u[:, :, None] * u[:, None, :] + gd[:, None, None] * np.eye(3)) * act[:, None, None]
        r3 = np.arange(3)
        rows, cols, vals = [], [], []
        for a, sa in ((i, 1.0), (j, -1.0)):
            for b, sb in ((i, 1.0), (j, -1.0)):
                rows.append((3 * a[:, None, None] + r3[None, :, None]) + 0 * r3[None, None, :])
                cols.append((3 * b[:, None, None] + r3[None, None, :]) + 0 * r3[None, :, None])
                vals.append(sa * sb * K)
        H = sp.coo_matrix((np.concatenate([v.ravel() for v in vals]),
                           (np.concatenate([r.ravel() for r in rows]), np.concatenate([c.ravel() for c in cols]))),
                          shape=(3 * n, 3 * n)).tocsr()
        return g.reshape(-1), H, fabs.reshape(-1)

    E = energy(x)
    mu = 0.0
    for it in range(max_iter):
        g, H, fabs = grad_hess(x)
        gf = g[free]
        if np.abs(gf).max() <= rtol * fabs[free].max():
            return x, it, True                # the same force criterion as ours
        Hf = H[free][:, free].tocsc()
        scale = np.abs(Hf.diagonal()).max()
        # a Levenberg shift (remembered across iterations, as ours) when the direction does not
        # descend or has negative curvature; an LU solve cannot tell an indefinite Hessian otherwise
        while True:
            d = spla.spsolve(Hf + mu * sp.identity(len(free), format="csc"), -gf) if mu else spla.spsolve(Hf, -gf)
            if np.all(np.isfinite(d)) and gf @ d < 0 and d @ (Hf @ d) > 0:
                break
            mu = max(10 * mu, 1e-10 * scale)
        size = float(np.linalg.norm(x0.max(0) - x0.min(0)))
        t = min(1.0, size / np.abs(d).max())        # no step longer than the structure (as ours)
        xf = x.reshape(-1)
        x0f = xf[free].copy()
        while True:
            xf[free] = x0f + t * d
            E1 = energy(x)
            if E1 <= E + 1e-4 * t * (gf @ d) + 1e-12 * abs(E) or t < 1e-12:
                break
            t *= 0.5
        E = E1
        mu = mu / 10 if mu > 1e-9 * scale else 0.0
    return x, max_iter, False


# ---------------------------------------------------------------------------------------- running
def best_of(fn, repeats: int) -> tuple[float, object]:
    t_best, out = math.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        t_best = min(t_best, time.perf_counter() - t0)
    return t_best, out


def ours_static(p: Problem, x0: np.ndarray):
    r = Relaxation(x0, p.goals, mode="static", rtol=RTOL)
    res = r.run()
    assert res.converged, (res.iterations, res.residual)
    return res


def relative_residual(r: Relaxation) -> float:
    _, _, f, _, fabs = r._evaluate(r.x, want_abs=True)
    free = ~r.system.pinned
    return float(np.abs(f[free]).max() / max(fabs[free].max(), 1e-300))


def kangaroo_to_equilibrium(p: Problem, x0: np.ndarray, cap_iterations: int, cap_seconds: float):
    """The compiled Kangaroo loop until the force residual meets RTOL (checked every 1000 iterations), or a cap."""
    r = Relaxation(x0, p.goals, mode="kangaroo", threshold=0.0)
    t0 = time.perf_counter()
    while r.iterations < cap_iterations and time.perf_counter() - t0 < cap_seconds:
        r.run(max_iterations=1000)
        if relative_residual(r) <= RTOL:
            return time.perf_counter() - t0, r, True
    return time.perf_counter() - t0, r, False


def py_iteration_time(p: Problem, x0: np.ndarray, iterations: int, repeats: int) -> float:
    def run():
        k = PyKangaroo(p, x0)
        for _ in range(iterations):
            k.step()
    return best_of(run, repeats)[0] / iterations


ROWS: list[tuple[str, str, str, bool, str]] = []


def row(name: str, ours: str, target: str, ok: bool, baselines: str) -> None:
    ROWS.append((name, ours, target, ok, baselines))
    print(f"{name}\n    ours: {ours}   target: {target}   {'PASS' if ok else 'MISS'}\n    {baselines}", flush=True)


def ms(t: float) -> str:
    return f"{t * 1e3:.2f} ms" if t < 10 else f"{t:.0f} s"


def newton_baseline(p: Problem, x0: np.ndarray, R: int, res) -> str:
    t_sci, (x_sci, it_sci, ok) = best_of(lambda: scipy_newton(p, x0), R)
    err = float(np.abs(res.points - x_sci).max())
    verdict = "converged" if ok else f"NOT converged in {it_sci} iterations: the ratio compares with an unfinished run"
    return (f"B scipy Newton: {ms(t_sci)} ({it_sci} iterations, {verdict}; x{t_sci / best_of.last:.1f} ours), "
            f"positions agree to {err:.1e} m")


def column_rows(R: int, quick: bool) -> None:
    for stages, target in ((30, 0.010), (300, 0.150)):
        p = column(stages)
        eq = ours_static(p, p.x).points                       # its equilibrium, found once
        x0 = perturbed(p, eq)
        t_ours, res = best_of(lambda: ours_static(p, x0), R)
        best_of.last = t_ours
        b = newton_baseline(p, x0, R, res)
        k2 = Relaxation(x0, p.goals, mode="kangaroo").run(max_iterations=2_000_000)   # its own stopping rule
        t_eq, kr, reached = kangaroo_to_equilibrium(p, x0, 2_000_000, 5.0 if quick else 15.0)
        t_py = py_iteration_time(p, x0, 20 if stages == 30 else 3, R)
        t_k = t_eq / max(kr.iterations, 1)
        H, _ = Relaxation(res.points, p.goals, mode="static").stiffness()
        ev = np.linalg.eigvalsh(H.toarray()) if H.shape[0] <= 3000 else None
        cond = f", condition number {ev[-1] / ev[0]:.1e}" if ev is not None else ""
        eq_text = (f"reaches it in {ms(t_eq)} ({kr.iterations} iterations)" if reached else
                   f"after {kr.iterations} iterations ({ms(t_eq)}) still {np.abs(kr.x - res.points).max():.1e} m "
                   f"from equilibrium (relative residual {relative_residual(kr):.1e}): Kangaroo's averaging crawls "
                   f"on struts 1000x stiffer than cables, which is what the static mode is for")
        row(f"[{stages}-stage column] static equilibrium from a perturbed start ({len(p.x)} particles, "
            f"{len(p.pairs)} members{cond})",
            f"{ms(t_ours)} ({res.iterations} Newton iterations, residual {res.residual:.1e} N)",
            f"<= {target * 1e3:.0f} ms", t_ours <= target,
            f"{b}\n"
            f"    compiled Kangaroo with Kangaroo's stopping rule: stops after {k2.iterations} iterations, "
            f"{np.abs(k2.points - res.points).max():.1e} m from equilibrium\n"
            f"    compiled Kangaroo to the same force tolerance: {eq_text}\n"
            f"    A pure-Python Kangaroo: {t_py * 1e3:.2f} ms/iteration (x{t_py / t_k:.0f} the compiled loop)")


def kangaroo_iteration_row(R: int) -> None:
    p = column(30)
    kr = Relaxation(p.x, p.goals, mode="kangaroo", threshold=0.0)
    iters = 20_000

    def k2_run():
        kr.reset(p.x)
        kr.run(max_iterations=iters)

    t_k, _ = best_of(k2_run, R)
    per = t_k / iters
    t_py = py_iteration_time(p, p.x, 50, R)
    row(f"[Kangaroo] time per iteration, {len(p.x)} particles, {p.evaluated_goals} members (30-stage column)",
        f"{per * 1e6:.2f} us/iteration", "<= 3 us", per <= 3e-6,
        f"A pure-Python Kangaroo: {t_py * 1e6:.0f} us/iteration (x{t_py / per:.0f} ours)")


def net_rows(R: int, quick: bool) -> None:
    p = net(100)
    kr = Relaxation(p.x, p.goals, mode="kangaroo", threshold=0.0)
    iters = 300

    def k2_net():
        kr.reset(p.x)
        kr.run(max_iterations=iters)

    t_k, _ = best_of(k2_net, R)
    rate = p.evaluated_goals * iters / t_k
    t_py = py_iteration_time(p, p.x, 1, R)
    rate_py = p.evaluated_goals / t_py
    row(f"[Kangaroo] cable evaluations per second, 100 x 100 net ({len(p.x)} particles, {len(p.pairs)} cables; "
        f"its {len(p.load_idx)} loads are summed once and its {len(p.fixed)} exact anchors are pinned)",
        f"{rate / 1e6:.0f} million/s ({t_k / iters * 1e3:.3f} ms/iteration)", ">= 100 million/s", rate >= 1e8,
        f"A pure-Python Kangaroo: {rate_py / 1e6:.2f} million/s (x{rate / rate_py:.0f} ours)")
    t_ours, res = best_of(lambda: ours_static(p, p.x), R)
    best_of.last = t_ours
    b = newton_baseline(p, p.x, R, res)
    t_eq, kr, reached = kangaroo_to_equilibrium(p, p.x, 1_000_000, 10.0 if quick else 30.0)
    for _ in range(R - 1 if reached else 0):             # timed like every contender: best of R
        t_eq = min(t_eq, kangaroo_to_equilibrium(p, p.x, 1_000_000, 30.0)[0])
    k2 = Relaxation(p.x, p.goals, mode="kangaroo").run(max_iterations=1_000_000)
    eq_text = (f"reaches it in {ms(t_eq)} ({kr.iterations} iterations)" if reached else
               f"not within {kr.iterations} iterations ({ms(t_eq)}; relative residual {relative_residual(kr):.1e})")
    row("[100 x 100 net] prestressed, under load, to static equilibrium (sag "
        f"{-res.points[:, 2].min():.2f} m)",
        f"{ms(t_ours)} ({res.iterations} Newton iterations, residual {res.residual:.1e} N)", "<= 500 ms",
        t_ours <= 0.5,
        f"{b}\n"
        f"    compiled Kangaroo with Kangaroo's stopping rule: {k2.iterations} iterations, "
        f"{np.abs(k2.points - res.points).max():.1e} m from equilibrium\n"
        f"    compiled Kangaroo to the same force tolerance: {eq_text}")


def family_cases(rng: np.random.Generator, n: int = 20_000, k: int = 100_000) -> list[tuple[str, object, np.ndarray]]:
    """One batch of k goals of every compiled family on n random particles (all of them active)."""
    x = rng.normal(size=(n, 3))
    pairs = rng.integers(0, n, size=(k, 2))
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    L = np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1)
    tri = np.stack([np.arange(k) % n, (np.arange(k) + 1) % n, (np.arange(k) + 2) % n], 1)
    quads = np.stack([rng.permutation(n)[:4] for _ in range(2000)])
    quads = np.tile(quads, (k // 2000, 1))
    paths = np.stack([(np.arange(k // 5) * 7 + j) % n for j in range(5)], 1)
    return [
        ("members (taut cables)", Members.cable(pairs, rest=0.9 * L, stiffness=1.0), x),
        ("anchors (soft)", Anchor(rng.integers(0, n, k), rng.normal(size=(k, 3)), strength=10.0), x),
        ("planes (two-sided)", Plane(rng.integers(0, n, k), (0, 0, 0), (0.1, 0.2, 1.0), strength=2.0), x),
        ("angles", Angle(quads, rest=1.0, stiffness=1.0), x),
        ("tendons (5-point paths)", Tendon(paths, rest=0.1, EA=10.0), x),
        ("pressure (triangles)", Pressure(tri, pressure=1.0), x),
    ]


def family_rows(R: int) -> None:
    """Goal evaluations per second of every family's kernel (Kangaroo's per-iteration evaluation) vs its numpy reference."""
    rng = np.random.default_rng(3)
    lines = []
    slowest = math.inf
    for name, goal, x in family_cases(rng):
        fam = type(goal)
        pack = fam.pack([goal], x)
        f, w = np.zeros_like(x), np.zeros(len(x))
        fam.kernel.compiled(x, pack.index, pack.params, VARYING, f, w, NO_FABS, NO_ROWS)

        def kernel():
            for _ in range(10):
                fam.kernel.compiled(x, pack.index, pack.params, VARYING, f, w, NO_FABS, NO_ROWS)

        t_k, _ = best_of(kernel, R)
        t_np, _ = best_of(lambda: goal.moves(x), R)
        rate, rate_np = 10 * len(goal) / t_k, len(goal) / t_np
        slowest = min(slowest, rate)
        lines.append(f"{name:26s} {rate / 1e6:7.0f} million/s   C numpy reference {rate_np / 1e6:6.2f} million/s "
                     f"(x{rate / rate_np:.0f})")
    row("[goal families] evaluations per second of each family's kernel (100,000 goals on 20,000 random particles)",
        f"slowest family {slowest / 1e6:.0f} million/s", "(for reference)", True, "\n    ".join(lines))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats and shorter Kangaroo caps")
    args = ap.parse_args(argv)
    R = 3 if args.quick else 5           # repeats, the same for every contender

    # warm up every compiled kernel (numba) and scipy before timing anything
    w = column(2)
    ours_static(w, perturbed(w, w.x))
    Relaxation(w.x, w.goals, mode="kangaroo").run(max_iterations=100)
    for _, goal, x in family_cases(np.random.default_rng(0), n=50, k=100):
        goal.forces(x)
    print(f"(kernels warmed up; BLAS threads pinned to 1; best of {R} for every contender)\n", flush=True)

    column_rows(R, args.quick)
    kangaroo_iteration_row(R)
    net_rows(R, args.quick)
    family_rows(R)
    passed = sum(r[3] for r in ROWS)
    print(f"\n{passed} of {len(ROWS)} figures within target")
    return 0


if __name__ == "__main__":
    sys.exit(main())
