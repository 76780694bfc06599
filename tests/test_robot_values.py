"""The robot is an immutable value and its solvers belong to the nodes that use them
(flowgraph_nodes.robot.model, .equilibrium): solving with a robot changes nothing in it, two nodes given
the same robot never share a solver or a warm start, the neutral equilibrium is computed once when the
robot is made, and solves run with one BLAS thread only while they run."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from threadpoolctl import threadpool_info

import flowgraph
from flowgraph_nodes.robot.analysis import sample_workspace, stiffness_report, strain_sweep
from flowgraph_nodes.robot.equilibrium import RobotSolver, SolverCache, equilibrate
from flowgraph_nodes.robot.ik import inverse
from flowgraph_nodes.robot.kinematics import Forward, SimulatedIK
from flowgraph_nodes.robot.model import TendonRobot
from flowgraph_nodes.structure.formfinding import adaptive_force_density
from flowgraph_nodes.structure.tensegrity import spine

IK_PARAMS = {"position_tolerance": 1e-5, "angle_tolerance": 0.1, "max_iterations": 30, "jacobian": "analytic",
             "damping": 1e-3, "on_unreachable": "nearest"}


@pytest.fixture(scope="module")
def structure():
    return adaptive_force_density(spine(3, 3), prestress=1.0).structure


@pytest.fixture(scope="module")
def robot(structure):
    return equilibrate(TendonRobot.build(structure, pretension=0.005, travel=(-0.03, 0.03)))


def snapshot(robot: TendonRobot) -> dict:
    """Every attribute of the value, arrays copied."""
    def copy(v):
        if isinstance(v, np.ndarray):
            return v.copy()
        if isinstance(v, tuple):
            return tuple(copy(e) for e in v)
        return v
    return {k: copy(v) for k, v in vars(robot).items()}


def same(a, b) -> bool:
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.shape == b.shape and np.array_equal(a, b)
    if isinstance(a, tuple):
        return isinstance(b, tuple) and len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    return a is b or a == b


def test_solving_with_a_robot_changes_nothing_in_it(robot):
    before = snapshot(robot)
    s = RobotSolver(robot)
    st = s.solve(robot.neutral + np.array([-0.004, 0.002, 0.001]))
    s.jacobian(st)
    s.jacobian(st, "finite_difference")
    s.compliance(st)
    s.tension_jacobian(st)
    inverse(s, angles=[math.radians(5), 0.0])
    inverse(RobotSolver(robot), position=st.pose.position)
    strain_sweep(RobotSolver(robot), np.array([-5.0, 5.0]), np.array([0.0]))
    sample_workspace(RobotSolver(robot), directions=2, steps=2)
    stiffness_report(s, st)
    after = snapshot(robot)
    assert after.keys() == before.keys()              # nothing added (no cache kept on the value)
    changed = [k for k in before if not same(before[k], after[k])]
    assert changed == []


def test_a_robot_is_frozen_and_its_arrays_read_only(robot):
    with pytest.raises(dataclasses.FrozenInstanceError):
        robot.pretension = 0.01                         # type: ignore[misc]
    arrays = [robot.rest0, robot.EA, robot.end_plate, robot.base_plate, robot.origin, robot.axes,
              robot.neutral_points, robot.anchors[0], *robot.paths]
    for a in arrays:
        assert not a.flags.writeable
        with pytest.raises(ValueError):
            a[0] = a[0]
    # derived values follow a changed copy: they are computed when a value is made
    moved = dataclasses.replace(robot, tool_offset=0.01)
    assert moved.height == pytest.approx(robot.height + 0.01, rel=1e-9)
    assert robot.tool_offset == 0.0


def test_the_neutral_equilibrium_is_solved_once_when_the_robot_is_made(structure, robot):
    bare = TendonRobot.build(structure, pretension=0.005, travel=(-0.03, 0.03))
    assert bare.neutral_points is None                  # build is geometry only
    cold = RobotSolver(bare)
    st = cold.solve(bare.neutral)
    assert st.converged and cold.iterations > 2
    np.testing.assert_allclose(robot.neutral_points, st.points, atol=1e-9)
    warm = RobotSolver(robot)                           # every solver of the equilibrated robot starts there
    assert warm.solve(robot.neutral).converged and warm.iterations <= 1
    # equilibrate returns a new value; the one it was given keeps no equilibrium
    assert equilibrate(bare) is not bare and bare.neutral_points is None
    with pytest.raises(ValueError, match="neutral_points"):
        dataclasses.replace(bare, neutral_points=np.zeros((2, 3)))


def test_the_robot_node_outputs_an_equilibrated_robot():
    g = flowgraph.load("""
flowgraph: 1
nodes:
  spine: {type: tensegrity.spine, params: {n: 3, m: 3}}
  form: {type: formfinding.adaptive_force_density, params: {prestress: 1.0}, in: {structure: spine.structure}}
  robot: {type: kinematics.robot, params: {pretension: 0.005, travel: [-0.03, 0.03]}, in: {structure: form.result}}
  a: {type: kinematics.forward, in: {robot: robot.robot}}
  b: {type: kinematics.forward, in: {robot: robot.robot, dL: d.value}}
  d: {type: core.value, params: {value: [-0.009, -0.003, -0.003]}}
outputs: {robot: robot.robot, pa: a.position, pb: b.position}
""")
    g.run(ticks=1)
    assert g.problems == {}
    rob = g.outputs["robot"]
    assert rob.neutral_points is not None and not rob.neutral_points.flags.writeable
    before = snapshot(rob)
    g.run(ticks=2)
    assert g.outputs["robot"] is rob
    assert all(same(before[k], v) for k, v in snapshot(rob).items())
    np.testing.assert_allclose(g.outputs["pa"], RobotSolver(rob).solve(rob.neutral).pose.position, atol=1e-9)
    g.close()


def test_two_nodes_given_one_robot_keep_their_own_solvers(robot):
    a, b = Forward("a", {}), Forward("b", {})
    a.setup()
    b.setup()
    d1, d2 = robot.neutral + np.array([-0.006, 0.003, 0.003]), robot.neutral + np.array([0.003, -0.006, 0.003])
    pa = a.compute(robot, list(d1))["position"]
    pb = b.compute(robot, list(d2))["position"]
    assert a.solvers.solver is not b.solvers.solver
    assert a.solvers.solver.robot is robot and b.solvers.solver.robot is robot
    np.testing.assert_array_equal(a.solvers.solver.solve(d1).dL, d1)   # a's solver still holds a's state
    assert a.solvers.solver.solves == 1 and b.solvers.solver.solves == 1
    np.testing.assert_allclose(pa, RobotSolver(robot).solve(d1).pose.position, atol=1e-9)
    np.testing.assert_allclose(pb, RobotSolver(robot).solve(d2).pose.position, atol=1e-9)


def test_two_ik_nodes_given_one_robot_warm_start_from_their_own_solutions(robot):
    """Interleaved targets: each node's repeat of its own target costs no solve, which it could not if the
    other node's solve had moved a shared solver."""
    probe = RobotSolver(robot)
    ta = probe.solve(robot.neutral + np.array([-0.008, 0.004, 0.004])).pose.position
    tb = probe.solve(robot.neutral + np.array([0.004, 0.004, -0.008])).pose.position
    ik_a, ik_b = SimulatedIK("a", IK_PARAMS), SimulatedIK("b", IK_PARAMS)
    ik_a.setup()
    ik_b.setup()
    assert ik_a.compute(robot, list(ta), None, None)["reachable"]
    assert ik_b.compute(robot, list(tb), None, None)["reachable"]
    again = ik_a.compute(robot, list(ta), None, None)
    assert again["reachable"] and again["solves"] == 0 and again["iterations"] == 0


def test_a_solver_cache_keeps_its_solver_for_the_same_robot_only(structure, robot):
    cache = SolverCache()
    s = cache.get(robot)
    assert cache.get(robot) is s
    other = TendonRobot.build(structure, pretension=0.005, travel=(-0.03, 0.03))
    assert cache.get(other) is not s and cache.get(other).robot is other
    with pytest.raises(ValueError, match="input 'robot'"):
        cache.get("not a robot")


def test_solves_run_with_one_blas_thread_and_restore_it(robot):
    def blas_threads() -> int:
        return max(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")

    outside = blas_threads()
    s = RobotSolver(robot)
    seen = []
    run = s.relaxation.run

    def spy(*args, **kwargs):
        seen.append(blas_threads())
        return run(*args, **kwargs)

    s.relaxation.run = spy                               # type: ignore[method-assign]
    s.solve(robot.neutral + np.array([-0.003, 0.001, 0.001]))
    inverse(s, angles=[math.radians(4), math.radians(-2)])
    strain_sweep(s, np.array([0.0, 3.0]), np.array([0.0]))
    assert seen and set(seen) == {1}
    assert blas_threads() == outside
