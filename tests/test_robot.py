"""The physical robot model (flowgraph_nodes.robot.model, .equilibrium, .ik) and the analysis nodes, against
independent ground truth: finite differences of full nonlinear solves, the n-fold symmetry of the spine, the
linear response to an actual load, the definition of an equilibrium, and targets known reachable because a
command within the limits produced them."""
from __future__ import annotations

import math

import numpy as np
import pytest

from flowgraph_nodes.solver import Load
from flowgraph_nodes.robot.analysis import sample_workspace, stiffness_report, strain_sweep
from flowgraph_nodes.robot.equilibrium import RobotSolver
from flowgraph_nodes.robot.ik import inverse
from flowgraph_nodes.robot.model import TendonRobot, newell_normal
from flowgraph_nodes.structure.formfinding import adaptive_force_density
from flowgraph_nodes.structure.tensegrity import spine


@pytest.fixture(scope="module")
def structure():
    return adaptive_force_density(spine(3, 3), prestress=1.0).structure


@pytest.fixture(scope="module")
def robot(structure):
    return TendonRobot.build(structure, pretension=0.005, travel=(-0.03, 0.03))


def test_frames_and_paths_of_the_paper_spine(structure, robot):
    names = structure.names
    # every tendon starts on the base plate and ends on the end plate, one eyelet per plate between
    assert [[names[i] for i in p] for p in robot.paths] == [["A00", "B10", "B01"], ["A10", "B20", "B11"],
                                                             ["A20", "B00", "B21"]]
    np.testing.assert_allclose(robot.axes, np.eye(3), atol=1e-12)      # the generator's frame is the base frame
    pose = robot.pose(structure.positions)
    assert pose.tilt == pytest.approx(0.0, abs=1e-9)
    assert pose.position[2] == pytest.approx(np.asarray(structure.positions)[9:, 2].mean())
    np.testing.assert_allclose(pose.frame.T @ pose.frame, np.eye(3), atol=1e-12)
    # Newell's normal follows the ring order
    sq = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.0]])
    np.testing.assert_allclose(newell_normal(sq), [0, 0, 1])
    np.testing.assert_allclose(newell_normal(sq[::-1]), [0, 0, -1])


def test_equilibrium_and_pull_direction(robot):
    s = RobotSolver(robot)
    st = s.solve(robot.neutral + np.array([-0.006, 0.003, 0.003]))
    assert st.converged and st.result.residual < 1e-8
    # pulling tendon 1 (anchored at +x) tilts the end plate toward it and shortens its path by about dL
    assert st.pose.alpha > 0.05 and abs(st.pose.beta) < st.pose.alpha
    assert st.tendon_tensions[0] > st.tendon_tensions[1] > 0
    # forces balance: the base plate's reactions carry everything (no load: they sum to zero)
    np.testing.assert_allclose(st.result.reactions.sum(0), 0.0, atol=1e-8)


def test_cyclic_symmetry_permuting_the_tendons_rotates_the_pose(robot):
    """The spine has 3-fold symmetry: a cyclic permutation of the commands rotates the pose by 120 deg."""
    s = RobotSolver(robot)
    d = robot.neutral + np.array([-0.007, 0.002, 0.004])
    p0 = s.solve(d).pose
    p1 = s.solve(np.roll(d, 1)).pose
    c, si = math.cos(2 * math.pi / 3), math.sin(2 * math.pi / 3)
    R = np.array([[c, -si, 0], [si, c, 0], [0, 0, 1]])
    np.testing.assert_allclose(p1.position, R @ p0.position, atol=1e-9)
    np.testing.assert_allclose(p1.normal, R @ p0.normal, atol=1e-9)


def test_analytic_jacobian_matches_finite_differences_of_full_solves(robot):
    s = RobotSolver(robot)
    rng = np.random.default_rng(3)
    for _ in range(3):
        st = s.solve(robot.neutral + rng.uniform(-0.004, 0.004, 3))
        Ja = s.jacobian(st, "analytic")
        Jc = np.zeros_like(Ja)                       # central differences of converged equilibria
        h = 1e-6
        for t in range(3):
            e = np.zeros(3)
            e[t] = h
            Jc[:, t] = (robot.pose_vector(s.solve(st.dL + e).points) - robot.pose_vector(s.solve(st.dL - e).points)) / (2 * h)
        assert np.abs(Ja - Jc).max() <= 1e-4 * np.abs(Jc).max()


def test_tension_jacobian_matches_finite_differences_of_full_solves(robot):
    s = RobotSolver(robot)
    st = s.solve(robot.neutral + np.array([-0.004, 0.001, 0.002]))
    assert np.all(st.tendon_tensions > 0)
    D = s.tension_jacobian(st)
    h = 1e-7
    for t in range(3):
        e = np.zeros(3)
        e[t] = h
        fd = (s.solve(st.dL + e).tendon_tensions - s.solve(st.dL - e).tendon_tensions) / (2 * h)
        np.testing.assert_allclose(D[:, t], fd, rtol=1e-4, atol=1e-6 * np.abs(D).max())


def test_orientation_ik_holds_the_state_and_lets_a_released_tendon_go(robot):
    """Bending far at a low pretension releases one tendon entirely: it carries nothing and the state's
    mean command is made up by paying it out; a small bend keeps all three pulling."""
    s = RobotSolver(robot)
    small = inverse(s, angles=[math.radians(3), 0.0])
    assert small.reachable and np.all(small.state.tendon_tensions > 0)
    assert small.dL.mean() == pytest.approx(-robot.pretension, abs=1e-7)
    far = inverse(s, angles=[math.radians(-15), math.radians(-10)])
    assert far.reachable and far.dL.mean() == pytest.approx(-robot.pretension, abs=1e-7)
    T = far.state.tendon_tensions
    assert T.min() <= 1e-9 * T.max() < T.max()


def test_tangent_stiffness_symmetric_psd_and_the_derivative_of_the_forces(robot):
    s = RobotSolver(robot)
    st = s.solve(robot.neutral + np.array([-0.004, 0.001, 0.002]))
    K, free = s.stiffness(st)
    Kd = K.toarray()
    assert np.abs(Kd - Kd.T).max() <= 1e-12 * np.abs(Kd).max()
    w = np.linalg.eigvalsh(Kd)
    assert w[0] > 0                                  # a stable equilibrium: positive definite
    # K v = -(f(x + h v) - f(x - h v)) / 2h, f the force from an independent evaluation of every goal
    r = s.relaxation
    rng = np.random.default_rng(5)
    x = st.points
    for _ in range(3):
        v = np.zeros(x.size)
        v[free] = rng.normal(size=len(free))
        h = 1e-7
        fp = r._evaluate(x + h * v.reshape(x.shape))[2].reshape(-1)[free]
        fm = r._evaluate(x - h * v.reshape(x.shape))[2].reshape(-1)[free]
        fd = -(fp - fm) / (2 * h)
        np.testing.assert_allclose(Kd @ v[free], fd, rtol=0, atol=1e-5 * np.abs(fd).max())


def test_compliance_predicts_the_response_to_an_actual_load(structure):
    """A 10 mN load shared by the end plate's nodes moves its centroid by C F (a full nonlinear solve)."""
    rob0 = TendonRobot.build(structure, pretension=0.005)
    s = RobotSolver(rob0)
    st = s.solve(rob0.neutral)
    C = s.compliance(st)
    np.testing.assert_allclose(C, C.T, rtol=1e-6, atol=1e-12)       # Maxwell-Betti reciprocity
    F = np.array([0.01, -0.004, 0.006])
    ep = rob0.end_plate
    loaded = TendonRobot.build(structure, list(rob0.goals) + [Load(ep, np.tile(F / len(ep), (len(ep), 1)))],
                               pretension=0.005)
    moved = RobotSolver(loaded).solve(loaded.neutral).pose.position - st.pose.position
    np.testing.assert_allclose(moved, C @ F, rtol=0.02, atol=1e-7)


def test_more_pretension_is_stiffer(structure):
    ks = []
    for pre in (0.002, 0.01, 0.02):
        rob = TendonRobot.build(structure, pretension=pre)
        s = RobotSolver(rob)
        rep = stiffness_report(s, s.solve(rob.neutral))
        assert rep.stable and rep.asymmetry < 1e-12
        ks.append(rep.end_stiffness[:2].mean())        # lateral stiffness at the end plate
    assert ks[0] < ks[1] < ks[2]


def test_ik_reaches_targets_made_by_commands_within_the_limits(robot):
    s = RobotSolver(robot)
    rng = np.random.default_rng(11)
    for _ in range(6):
        d = robot.neutral + rng.uniform(-0.012, 0.012, 3)
        target = s.solve(d).pose
        s.solve(robot.neutral)                       # start the IK elsewhere
        res = inverse(s, position=target.position, position_tolerance=1e-5)
        assert res.reachable, res.message
        assert res.position_error <= 1e-5
        assert np.all(res.dL >= robot.travel[0]) and np.all(res.dL <= robot.travel[1])
        ang = inverse(s, angles=[target.alpha, target.beta], angle_tolerance=math.radians(0.05))
        assert ang.reachable and math.degrees(ang.angle_error) <= 0.05
        # an orientation target keeps the stiffness state: the mean command stays the pretension's
        assert ang.dL.mean() == pytest.approx(-robot.pretension, abs=1e-6)


def test_ik_reports_unreachable_targets(robot):
    s = RobotSolver(robot)
    far = inverse(s, position=[0.0, 0.0, 0.3])          # three times the robot's height
    assert not far.reachable and "unreachable" in far.message and far.position_error > 0.1
    steep = inverse(s, angles=[math.radians(80), 0.0])   # beyond the tendons' travel
    assert not steep.reachable and steep.limit in ("travel", "no progress", "strain")
    assert np.all(steep.dL >= robot.travel[0] - 1e-12)
    with pytest.raises(ValueError, match="target"):
        inverse(s)


def test_strain_limit_stops_the_ik(structure):
    base = TendonRobot.build(structure, pretension=0.005)
    s0 = RobotSolver(base)
    neutral = s0.solve(base.neutral).max_cable_strain
    limited = TendonRobot.build(structure, pretension=0.005, strain_limit=neutral * 1.02)
    res = inverse(RobotSolver(limited), angles=[math.radians(25), 0.0])
    assert not res.reachable and res.limit == "strain"
    assert res.state.max_cable_strain <= neutral * 1.02


def test_strain_sweep_definitions(robot):
    s = RobotSolver(robot)
    res = strain_sweep(s, np.array([-10.0, 0.0, 10.0]), np.array([0.0, 5.0]))
    assert res.strains.shape == (6, 3 + 24) and res.labels[:3] == ["L1", "L2", "L3"]
    assert res.reachable.all()
    # eps = dL / L against the form-found lengths: recompute one row from its command independently
    k = 4
    st = RobotSolver(robot).solve(res.dL[k])
    L = st.tendon_lengths
    np.testing.assert_allclose(res.strains[k, :3], (L - robot.rest0) / robot.rest0, atol=1e-9)
    # members='groups': each cable group's mean, equal to the mean of that group's columns
    grouped = strain_sweep(RobotSolver(robot), np.array([-10.0, 0.0, 10.0]), np.array([0.0, 5.0]), members="groups")
    assert grouped.labels == ["L1", "L2", "L3", "horizontal", "saddle", "vertical", "diagonal"]
    saddle = [i for i, lab in enumerate(res.labels) if lab.startswith("saddle ")]
    np.testing.assert_allclose(grouped.strains[:, 4], res.strains[:, saddle].mean(1), atol=1e-9)
    # bending toward tendon 1 (alpha > 0) shortens it: its strain is the most negative
    row = np.flatnonzero((res.alpha == 10.0) & (res.beta == 0.0))[0]
    assert res.strains[row, 0] < res.strains[row, 1] and res.strains[row, 0] < res.strains[row, 2]


def test_workspace_of_a_stiffer_state_is_smaller(structure):
    out = {}
    for pre in (0.002, 0.02):
        rob = TendonRobot.build(structure, pretension=pre, travel=(-0.03, 0.03))
        out[pre] = sample_workspace(RobotSolver(rob), directions=6, steps=4)
    lo, hi = out[0.002], out[0.02]
    assert hi.reach < lo.reach                          # contracted by the pretension
    assert hi.angle < lo.angle                          # less travel left to bend with
    for ws in (lo, hi):
        assert ws.radius <= ws.reach and 0 < ws.angle < 90
        assert np.all(np.hypot(ws.tips[:, 0], ws.tips[:, 1]) <= ws.radius + 1e-12)


def test_bad_robot_input_names_the_port(structure):
    with pytest.raises(ValueError, match="'travel'"):
        TendonRobot.build(structure, travel=(0.01, -0.01))
    with pytest.raises(ValueError, match="'pretension'"):
        TendonRobot.build(structure, pretension=0.2, travel=(-0.05, 0.05))
    with pytest.raises(ValueError, match="'paths'"):
        TendonRobot.build(structure, paths=[["A00", "NOPE"]])
    rob = TendonRobot.build(structure)
    with pytest.raises(ValueError, match="'dL'"):
        rob.command([0.0, 0.0])


@pytest.mark.parametrize("where", ["at", "near", "far", "unreachable"])
@pytest.mark.parametrize("kind", ["position", "angles"])
def test_ik_ends_within_its_iteration_budget(robot, where, kind):
    """The IK returns (reached or not, with the reason) within max_iterations reach steps, at, near and far."""
    s = RobotSolver(robot)
    st = s.solve([-0.008, -0.002, -0.002])
    pose = st.pose_vector
    target = {"at": pose, "near": pose * (1 + 1e-6), "far": pose * np.array([3, 3, 0.95, 3, 3]),
              "unreachable": pose * np.array([40, 40, 2.0, 40, 40])}[where]
    args = {"position": target[:3]} if kind == "position" else {"angles": target[3:]}
    start = st.dL if where == "at" else None        # "at": starting from the commands that make the target
    for budget in (1, 3, 30):
        res = inverse(s, max_iterations=budget, start=start, **args)
        assert res.iterations <= budget + 12        # reach steps, then at most 12 steps holding the state's mean
        assert res.reachable or res.message.startswith("unreachable")
        if where == "at" and kind == "position":
            assert res.reachable and res.iterations == 0
