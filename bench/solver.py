"""Solver benchmark: ``solver.relax``'s two modes against a pure-Python Kangaroo loop and a scipy Newton.

Run:  python bench/solver.py            (about a minute; --quick for a shorter run)

BLAS is pinned to one thread and the compiled kernels are warmed up before
anything is timed.  Every figure is measured in the same run as its baselines,
each the best of several repeats (the least disturbed by other load):

* **baseline A**, a straightforward per-goal pure-Python Kangaroo 2 loop written
  here (goal objects with a calculate method, plain floats): per-iteration time
  and goal evaluations per second; its time to equilibrium is *estimated* as
  its per-iteration time times the iterations the compiled Kangaroo loop needs
  (running it would take minutes to hours);
* **baseline B**, a plain sparse Newton written here with numpy assembly and
  ``scipy.sparse.linalg.spsolve``, on the same energy, with backtracking and a
  diagonal shift when the Hessian is indefinite.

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
and >= 100 million goal evaluations per second on the net; the net to static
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

from flowgraph_nodes.solver.relax import Anchor, Load, Members, Relaxation  # noqa: E402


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
    def goal_count(self) -> int:
        """Goals Kangaroo evaluates per iteration: members, loads and anchors.

        (The compiled loop adds the loads' constant forces and applies the
        exact anchors as pinned coordinates every iteration, without a call.)
        """
        return len(self.pairs) + len(self.load_idx) + len(self.fixed)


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
def scipy_newton(p: Problem, x0: np.ndarray, rtol: float = 1e-9, max_iter: int = 200):
    """Newton on the energy: numpy-vectorised gradient and Hessian (COO -> CSR), spsolve, backtracking."""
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
            return x, it                      # the same force criterion as ours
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
    return x, max_iter


# ---------------------------------------------------------------------------------------- running
def best_of(fn, repeats: int) -> tuple[float, object]:
    t_best, out = math.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        t_best = min(t_best, time.perf_counter() - t0)
    return t_best, out


def ours_static(p: Problem, x0: np.ndarray):
    r = Relaxation(x0, p.goals, mode="static")
    res = r.run()
    assert res.converged, (res.iterations, res.residual)
    return res


def py_iteration_time(p: Problem, x0: np.ndarray, iterations: int) -> float:
    k = PyKangaroo(p, x0)
    t0 = time.perf_counter()
    for _ in range(iterations):
        k.step()
    return (time.perf_counter() - t0) / iterations


ROWS: list[tuple[str, str, str, bool, str]] = []


def row(name: str, ours: str, target: str, ok: bool, baselines: str) -> None:
    ROWS.append((name, ours, target, ok, baselines))
    print(f"{name}\n    ours: {ours}   target: {target}   {'PASS' if ok else 'MISS'}\n    {baselines}", flush=True)


def ms(t: float) -> str:
    return f"{t * 1e3:.2f} ms" if t < 10 else f"{t:.0f} s"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats")
    args = ap.parse_args(argv)
    R = 3 if args.quick else 7

    # warm up every compiled kernel (numba) and scipy before timing anything
    w = column(2)
    ours_static(w, perturbed(w, w.x))
    Relaxation(w.x, w.goals, mode="kangaroo").run(max_iterations=100)
    print("(kernels warmed up; BLAS threads pinned to 1)\n", flush=True)

    # -- 1, 2: the column to static equilibrium --------------------------------------------
    for stages, target in ((30, 0.010), (300, 0.150)):
        p = column(stages)
        eq = ours_static(p, p.x).points                       # its equilibrium, found once
        x0 = perturbed(p, eq)
        t_ours, res = best_of(lambda: ours_static(p, x0), R)
        t_sci, (x_sci, it_sci) = best_of(lambda: scipy_newton(p, x0), max(1, R // 3))
        err = float(np.abs(res.points - x_sci).max())
        kr = Relaxation(x0, p.goals, mode="kangaroo")
        t0 = time.perf_counter()
        kres = kr.run(max_iterations=2_000_000)
        t_k2 = time.perf_counter() - t0
        t_py = py_iteration_time(p, x0, 20 if stages == 30 else 3)
        t_py_est = t_py * kres.iterations
        H, _ = Relaxation(res.points, p.goals, mode="static").stiffness()
        ev = np.linalg.eigvalsh(H.toarray()) if H.shape[0] <= 3000 else None
        cond = f", condition number {ev[-1] / ev[0]:.1e}" if ev is not None else ""
        row(f"[{stages}-stage column] static equilibrium from a perturbed start ({len(p.x)} particles, "
            f"{len(p.pairs)} members{cond})",
            f"{ms(t_ours)} ({res.iterations} Newton iterations, residual {res.residual:.1e} N)",
            f"<= {target * 1e3:.0f} ms", t_ours <= target,
            f"B scipy Newton: {ms(t_sci)} ({it_sci} iterations; x{t_sci / t_ours:.1f} ours), positions agree to {err:.1e} m\n"
            f"    compiled Kangaroo (ours, K2 stopping rule): {ms(t_k2)}, {kres.iterations} iterations, "
            f"stops {np.abs(kres.points - res.points).max():.1e} m from equilibrium (residual {kres.residual:.1e} N)\n"
            f"    A pure-Python Kangaroo: {t_py * 1e3:.2f} ms/iteration, estimated {ms(t_py_est)} for those "
            f"{kres.iterations} iterations (x{t_py_est / t_ours:.0f} ours)")

    # -- 3: Kangaroo per iteration, <= 100 particles -------------------------------------------
    p = column(30)
    kr = Relaxation(p.x, p.goals, mode="kangaroo", threshold=0.0)
    iters = 20_000

    def k2_run():
        kr.reset(p.x)
        kr.run(max_iterations=iters)

    t_k, _ = best_of(k2_run, R)
    per = t_k / iters
    t_py = py_iteration_time(p, p.x, 50)
    row(f"[Kangaroo] time per iteration, {len(p.x)} particles, {p.goal_count} goals (30-stage column)",
        f"{per * 1e6:.2f} us/iteration", "<= 3 us", per <= 3e-6,
        f"A pure-Python Kangaroo: {t_py * 1e6:.0f} us/iteration (x{t_py / per:.0f} ours)")

    # -- 4: goal evaluations per second on the 100 x 100 net ---------------------------------
    p = net(100)
    kr = Relaxation(p.x, p.goals, mode="kangaroo", threshold=0.0)
    iters = 300

    def k2_net():
        kr.reset(p.x)
        kr.run(max_iterations=iters)

    t_k, _ = best_of(k2_net, max(2, R // 2))
    rate = p.goal_count * iters / t_k
    t_py = py_iteration_time(p, p.x, 2)
    rate_py = p.goal_count / t_py
    row(f"[Kangaroo] goal evaluations per second, 100 x 100 net ({len(p.x)} particles, {p.goal_count} goals: "
        f"{len(p.pairs)} cables, {len(p.load_idx)} loads, {len(p.fixed)} anchors)",
        f"{rate / 1e6:.0f} million/s ({t_k / iters * 1e3:.3f} ms/iteration; counting the cables alone "
        f"{len(p.pairs) * iters / t_k / 1e6:.0f} million/s)", ">= 100 million/s", rate >= 1e8,
        f"A pure-Python Kangaroo: {rate_py / 1e6:.2f} million/s (x{rate / rate_py:.0f} ours)")

    # -- 5: the net to static equilibrium ---------------------------------------------------------
    t_ours, res = best_of(lambda: ours_static(p, p.x), max(2, R // 2))
    t_sci, (x_sci, it_sci) = best_of(lambda: scipy_newton(p, p.x), 1)
    err = float(np.abs(res.points - x_sci).max())
    kr = Relaxation(p.x, p.goals, mode="kangaroo")
    t0 = time.perf_counter()
    kres = kr.run(max_iterations=1_000_000)
    t_k2 = time.perf_counter() - t0
    row("[100 x 100 net] prestressed, under load, to static equilibrium (sag "
        f"{-res.points[:, 2].min():.2f} m)",
        f"{ms(t_ours)} ({res.iterations} Newton iterations, residual {res.residual:.1e} N)", "<= 500 ms",
        t_ours <= 0.5,
        f"B scipy Newton: {ms(t_sci)} ({it_sci} iterations; x{t_sci / t_ours:.1f} ours), positions agree to {err:.1e} m\n"
        f"    compiled Kangaroo (ours, K2 stopping rule): {ms(t_k2)}, {kres.iterations} iterations, "
        f"{np.abs(kres.points - res.points).max():.1e} m from equilibrium\n"
        f"    A pure-Python Kangaroo: estimated {ms(t_py * kres.iterations)} for those iterations "
        f"(x{t_py * kres.iterations / t_ours:.0f} ours)")

    passed = sum(r[3] for r in ROWS)
    print(f"\n{passed} of {len(ROWS)} figures within target")
    return 0


if __name__ == "__main__":
    sys.exit(main())
