"""Every goal family in solver/goals/ passes the shared conformance tests (tests/goal_conformance.py),
at random states and degenerate ones: forces are minus the gradient of the energy the solver
minimises, reported forces are the energy's derivative of the reported measure, Hessians are the
derivative of the forces, the kernels sum what the numpy reference of Kangaroo's Calculate
proposes, and Kangaroo's constant/varying split adds up to the full evaluation."""
from __future__ import annotations

import importlib
import importlib.util
import inspect
import pkgutil
from pathlib import Path

import numpy as np
import pytest
from goal_conformance import Case, FamilyConformance

import flowgraph_nodes.solver.goals as goals_pkg
from flowgraph_nodes.solver import Anchor, Angle, Collide, Goal, Load, Members, Plane, Tendon

RNG = np.random.default_rng(2024)


def rand(n: int, scale: float = 1.0) -> np.ndarray:
    return RNG.normal(scale=scale, size=(n, 3))


class TestMembers(FamilyConformance):
    family = Members

    def cases(self):
        x = rand(6)
        L01 = float(np.linalg.norm(x[1] - x[0]))
        same = x.copy()
        same[1] = same[0]                              # coincident particles: zero length
        return [
            Case("springs", Members.spring([[0, 1], [1, 2], [3, 4]], rest=[1.0, 1.5, 0.8], stiffness=[10, 3, 7]), x),
            Case("one spring", Members.spring([[0, 1]], rest=0.7 * L01, stiffness=4.0), x),
            Case("clamp inside/outside", Members.clamp([[0, 3], [1, 4], [2, 5]], [1.0, 3.0, 0.5], [3.0, 4.0, 1.0], 2.0), x),
            Case("slack cable", Members.cable([[0, 1]], rest=2.0 * L01, stiffness=5.0), x),
            Case("taut cable", Members.cable([[0, 1]], rest=0.5 * L01, stiffness=5.0), x),
            Case("cable exactly at rest", Members.cable([[0, 1]], rest=L01, stiffness=5.0), x, kink=True),
            Case("bar", Members.bar([[0, 4], [1, 5]], rest=[2.0, 2.2], EA=100.0), x),
            # zero length: E is differentiable (symmetric), the forces are not (a cone): kink
            Case("zero-length spring", Members.spring([[0, 1]], rest=0.5, stiffness=3.0), same, kink=True),
            Case("zero-length clamp", Members.clamp([[0, 1]], lower=1.0, upper=2.0, strength=1.0), same, kink=True),
        ]

    def test_zero_length_member_keeps_its_energy_and_axial_force_but_pushes_nowhere(self):
        """One physics: state(), the kernel and the solver's result agree at zero length (-k * lower)."""
        x = np.zeros((2, 3))
        g = Members.clamp([[0, 1]], lower=1.0, upper=2.0, strength=1.0)     # k = 0.5
        L, e, T = g.state(x)
        assert (L[0], e[0], T[0]) == (0.0, -1.0, -0.5)
        assert g.energy(x) == pytest.approx(0.25)
        assert np.all(g.forces(x) == 0)
        res = Relaxation(x, [g, Anchor([0, 1])], mode="static").result()
        assert res.forces[0] == -0.5 and res.lengths[0] == 0.0


class TestAnchor(FamilyConformance):
    family = Anchor
    has_measure = False

    def cases(self):
        x = rand(4)
        return [
            Case("soft anchors", Anchor([0, 3], [[0.1, 0.2, 0.3], [2.5, 2.0, 0.0]], strength=[50.0, 20.0]), x),
            Case("anchor_xyz", Anchor([1, 2], [[2.2, 1.0, 0.0], [1.0, 2.0, 1.0]], strength=30.0,
                                      axes=(False, True, True)), x),
            Case("on its target", Anchor([2], x[2:3], strength=7.0), x),
        ]

    def test_reaction_is_the_force_on_the_particle(self):
        x = rand(3)
        g = Anchor([1], [[0.0, 0.0, 0.0]], strength=5.0)
        res = Relaxation(x, [g], mode="static").result()
        np.testing.assert_allclose(res.reactions[1], g.forces(x)[1])
        np.testing.assert_allclose(res.reactions[1], 5.0 * (0 - x[1]))


class TestLoad(FamilyConformance):
    family = Load
    has_measure = False

    def cases(self):
        x = rand(6)
        return [Case("loads", Load([1, 2, 5], [[0.0, 0.0, -2.0], [1.0, 0.5, 0.0], [0.0, 3.0, 1.0]]), x),
                Case("two loads on one particle", Load([3, 3], [[1.0, 0, 0], [0, 2.0, 0]]), x)]


class TestPlane(FamilyConformance):
    family = Plane
    has_measure = False

    def cases(self):
        x = rand(6)
        on = x.copy()
        on[1, 2] = 0.0                                  # exactly on the floor: the boundary of one-sidedness
        return [
            Case("plane", Plane([1, 4], (0.0, 0.0, 0.5), (0.2, 0.1, 1.0), strength=8.0), x),
            Case("floor", Plane.floor([1, 2, 5], height=0.0, strength=6.0), x),
            Case("on the floor", Plane.floor([1], height=0.0, strength=6.0), on, kink=True),
        ]


class TestAngle(FamilyConformance):
    family = Angle

    def cases(self):
        x = rand(6)
        straight = np.array([[0.0, 0, 0], [1.0, 0.1, 0.2], [2.0, 0.2, 0.4], [0.5, 1.0, 0.0]])
        straight[2] = 2 * straight[1] - straight[0]     # exactly collinear: theta = 0
        coincident = x.copy()
        coincident[1] = coincident[0]                   # a zero-length segment: no angle, no energy
        return [
            Case("angles", Angle([[0, 1, 1, 2], [3, 4, 5, 0]], rest=[2.0, 0.5], stiffness=[3.0, 1.5]), x),
            Case("one angle", Angle([[0, 1, 1, 2]], rest=1.0, stiffness=2.0), x),
            Case("zero-length segment", Angle([[0, 1, 2, 3]], rest=1.0, stiffness=2.0), coincident, smooth=False),
        ] + [Case("collinear", Angle([[0, 1, 1, 2]], rest=0.0, stiffness=2.0), straight, smooth=False)]

    def test_degenerate_angles_add_nothing(self):
        x = rand(4)
        x[1] = x[0]
        g = Angle([[0, 1, 2, 3]], rest=1.0, stiffness=2.0)
        assert g.energy(x) == 0.0 and np.all(g.forces(x) == 0)


class TestTendon(FamilyConformance):
    family = Tendon

    def cases(self):
        x = rand(6)
        L = float(np.linalg.norm(x[1] - x[0]) + np.linalg.norm(x[2] - x[1]))
        eyelet_on_anchor = x.copy()
        eyelet_on_anchor[1] = eyelet_on_anchor[0]      # two path particles at one place: a zero-length segment
        return [
            Case("tendons", Tendon([[0, 1, 2, 3], [5, 4]], rest=[2.5, 1.0], EA=[20.0, 5.0]), x),
            Case("taut tendon", Tendon([[0, 1, 2]], rest=0.8 * L, EA=20.0), x),
            Case("slack tendon", Tendon([[0, 1, 2]], rest=1.5 * L, EA=20.0), x),
            Case("zero-length segment", Tendon([[0, 1, 2]], rest=0.1, EA=20.0), eyelet_on_anchor, smooth=False),
        ]


def _box():
    import trimesh

    return trimesh.creation.box(extents=(2.0, 2.0, 2.0))


class TestCollide(FamilyConformance):
    family = Collide
    has_measure = False
    exact_hessian = False          # Gauss-Newton blocks along the move (exact only for flat faces)

    def cases(self):
        x = np.array([[0.1, 0.2, 0.7], [0.3, -0.2, 1.05], [0.0, 0.0, 3.0], [0.2, 0.1, -0.96]])
        return [Case("box", Collide([0, 1, 2, 3], [_box()], radius=0.1, strength=2.0), x)]


# ------------------------------------------------------------------------------------- coverage
def discovered_families() -> set[type[Goal]]:
    found = set()
    for info in pkgutil.iter_modules(goals_pkg.__path__, prefix=goals_pkg.__name__ + "."):
        mod = importlib.import_module(info.name)
        found |= {v for v in vars(mod).values()
                  if inspect.isclass(v) and issubclass(v, Goal) and v is not Goal and v.__module__ == mod.__name__}
    return found


def conformance_classes() -> set[type[Goal]]:
    """The families with a conformance test class in any tests/test_goal*.py file."""
    tested = set()
    for path in sorted(Path(__file__).parent.glob("test_goal*.py")):
        spec = importlib.util.spec_from_file_location(f"_conformance_{path.stem}", path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        tested |= {v.family for v in vars(mod).values()
                   if inspect.isclass(v) and issubclass(v, FamilyConformance) and v is not FamilyConformance}
    return tested


def test_every_family_has_a_conformance_test():
    families = discovered_families()
    assert {f.__name__ for f in families} >= {"Members", "Anchor", "Load", "Plane", "Angle", "Tendon", "Collide"}
    missing = {f.__name__ for f in families} - {f.__name__ for f in conformance_classes()}
    assert not missing, f"goal families without a FamilyConformance test: {sorted(missing)}"


def test_the_solver_names_no_family():
    """relax, newton, kangaroo, system, pattern, drivers and kernels know families only through the interface."""
    here = Path(goals_pkg.__file__).parent.parent
    names = {f.__name__ for f in discovered_families()}
    for module in ("relax", "newton", "kangaroo", "system", "pattern", "linalg", "drivers", "kernels"):
        text = (here / f"{module}.py").read_text()
        code = "\n".join(line for line in text.splitlines() if "noqa: F401" not in line and ">>>" not in line)
        used = {n for n in names if f"{n}(" in code or f"isinstance(g, {n})" in code or f" {n}]" in code}
        assert not used, f"{module}.py names goal families {sorted(used)}"


from flowgraph_nodes.solver import Relaxation  # noqa: E402  (used by the member test above)
