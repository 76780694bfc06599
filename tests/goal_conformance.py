"""The conformance tests every goal family passes (STYLE.md item 10: one shared test class for
interchangeable parts).  A family's test file subclasses :class:`FamilyConformance`, names the
family and gives its cases: random states and degenerate ones (zero length, slack, coincident
particles, exactly at a bound).  The checks are against ground truth the family cannot fake:
finite differences of its own energy, the numpy reference of Kangaroo's Calculate, and the
algebra that Kangaroo's constant/varying split must sum to the full evaluation.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flowgraph_nodes.solver import Relaxation
from flowgraph_nodes.solver.goal import CONSTANT, FULL, VARYING, Goal


@dataclass
class Case:
    """A goal batch at positions x.

    ``smooth``: the energy is differentiable there (finite differences of it apply);
    ``kink``: the forces are not differentiable there (exactly at a bound: the Hessian is one of
    the one-sided derivatives, the stiff one, so only its symmetry is checked).
    """

    name: str
    goal: Goal
    x: np.ndarray
    smooth: bool = True
    kink: bool = False


def fd_gradient(energy, x: np.ndarray, h: float) -> tuple[np.ndarray, float]:
    """Central differences of the energy, and the largest second difference (a curvature, N/m).

    The curvature bounds the truncation error where the energy is only once differentiable (a
    cable exactly at its rest length: 1/2 k max(e, 0)^2 has an error of k h / 4 there).
    """
    grad = np.zeros_like(x)
    curvature = 0.0
    E0 = energy(x)
    for p in range(x.shape[0]):
        for d in range(3):
            xp, xm = x.copy(), x.copy()
            xp[p, d] += h
            xm[p, d] -= h
            Ep, Em = energy(xp), energy(xm)
            grad[p, d] = (Ep - Em) / (2 * h)
            curvature = max(curvature, abs(Ep - 2 * E0 + Em) / h ** 2)
    return grad, curvature


class FamilyConformance:
    """Mixin: set ``family`` and implement ``cases()``; every check runs on every case."""

    family: type[Goal]
    #: relative step of the finite differences (times the state's size)
    step = 1e-6
    rtol = 1e-5

    def cases(self) -> list[Case]:
        raise NotImplementedError

    def _all(self) -> list[Case]:
        cases = self.cases()
        assert cases, "a family needs test cases"
        for c in cases:
            assert type(c.goal) is self.family, f"{c.name}: not a {self.family.__name__}"
        return cases

    @staticmethod
    def _scale(x: np.ndarray) -> float:
        return max(float(np.ptp(x)) if x.size else 1.0, 1e-3)

    def test_forces_are_minus_the_gradient_of_the_energy(self):
        for c in self._all():
            f = c.goal.forces(c.x)
            assert np.all(np.isfinite(f)), c.name
            assert np.isfinite(c.goal.energy(c.x)), c.name
            if not c.smooth:
                continue
            h = self.step * self._scale(c.x)
            grad, curvature = fd_gradient(c.goal.energy, c.x, h)
            tol = 1e-6 * max(1.0, float(np.abs(f).max())) + h * curvature
            np.testing.assert_allclose(f, -grad, rtol=self.rtol, atol=tol, err_msg=c.name)

    #: the kernel reports a measure per goal (a length, an angle, a volume) and dE/d(measure)
    has_measure = True

    def test_reported_force_is_the_energy_derivative_of_the_measure(self):
        """For one-goal cases: rows' generalised force = dE/d(measure), along a random direction."""
        rng = np.random.default_rng(11)
        for c in self._all():
            if len(c.goal) != 1 or not self.has_measure or not c.smooth:
                continue
            rows = c.goal.report_rows(c.x)
            assert rows.shape == (1, 4) and np.isfinite(rows[0, 0]), c.name
            h = 1e-5 * self._scale(c.x)
            for _ in range(3):
                delta = rng.normal(size=c.x.shape)
                xp = c.x + h * delta
                dm = c.goal.report_rows(xp)[0, 0] - rows[0, 0]
                if abs(dm) < 1e-3 * h:
                    continue                                   # the direction hardly changes the measure
                dE = c.goal.energy(xp) - c.goal.energy(c.x)
                force = rows[0, 1]
                np.testing.assert_allclose(dE / dm, force, rtol=1e-3, atol=1e-4 * max(1.0, abs(force)),
                                           err_msg=c.name)
                break

    def test_hessian_is_the_derivative_of_the_forces(self):
        for c in self._all():
            if not c.smooth:
                continue
            r = Relaxation(c.x, [c.goal], mode="static")
            if r.system.pinned.any():
                continue
            H, free = r.stiffness()
            assert free.tolist() == list(range(c.x.size)), c.name
            H = H.toarray()
            h = self.step * self._scale(c.x)
            num = np.zeros_like(H)
            for col in range(c.x.size):
                xp, xm = c.x.copy().reshape(-1), c.x.copy().reshape(-1)
                xp[col] += h
                xm[col] -= h
                num[:, col] = -(c.goal.forces(xp.reshape(-1, 3)) - c.goal.forces(xm.reshape(-1, 3))).reshape(-1) / (2 * h)
            if c.kink:
                np.testing.assert_allclose(H, H.T, atol=1e-9 * max(1.0, float(np.abs(H).max())), err_msg=c.name)
                continue
            if not self.exact_hessian:              # Gauss-Newton: symmetric positive semi-definite at least
                assert np.all(np.linalg.eigvalsh(0.5 * (H + H.T)) >= -1e-9 * max(1.0, np.abs(H).max())), c.name
                continue
            tol = 1e-5 * max(1.0, float(np.abs(num).max()))
            np.testing.assert_allclose(H, num, rtol=1e-4, atol=tol, err_msg=c.name)
            np.testing.assert_allclose(H, H.T, atol=1e-9 * max(1.0, float(np.abs(H).max())), err_msg=c.name)

    #: False for a family whose Hessian is an approximation (Gauss-Newton); then only its existence is checked
    exact_hessian = True

    def test_kernel_sums_what_kangaroo_moves_propose(self):
        """The numpy reference of Kangaroo's Calculate (weight * move, weight) sums to the kernel's f and w."""
        for c in self._all():
            if not c.smooth:
                continue
            mv = c.goal.moves(c.x)
            pack = self.family.pack([c.goal], c.x)
            f, w = np.zeros_like(c.x), np.zeros(len(c.x))
            self.family.evaluate(pack, np.ascontiguousarray(c.x), FULL, f, w)
            ref_w = np.zeros(len(c.x))
            np.add.at(ref_w, mv.index, mv.weight)
            np.testing.assert_allclose(f, mv.forces(len(c.x)), rtol=1e-10, atol=1e-10, err_msg=c.name)
            np.testing.assert_allclose(w, ref_w, rtol=1e-10, atol=1e-10, err_msg=c.name)

    def test_kangaroo_split_is_exact(self):
        """Kangaroo's loop sums the constant part once and the varying part per iteration: together, the full one."""
        for c in self._all():
            x = np.ascontiguousarray(c.x)
            pack = self.family.pack([c.goal], x)
            full = np.zeros_like(x), np.zeros(len(x))
            split = np.zeros_like(x), np.zeros(len(x))
            self.family.evaluate(pack, x, FULL, *full)
            self.family.evaluate(pack, x, CONSTANT, *split)
            self.family.evaluate(pack, x, VARYING, *split)
            np.testing.assert_allclose(split[0], full[0], rtol=1e-12, atol=1e-12, err_msg=c.name)
            np.testing.assert_allclose(split[1], full[1], rtol=1e-12, atol=1e-12, err_msg=c.name)

    def test_goals_are_immutable_values(self):
        for c in self._all():
            assert c.goal == c.goal and not (c.goal != c.goal), c.name
            for name, value in vars(c.goal).items():
                if isinstance(value, np.ndarray) and value.size:
                    assert not value.flags.writeable, f"{c.name}: {name} is writable"
