"""The IK surrogate and kinematics.realtime_ik, checked against the physics IK (ground truth here)."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

import flowgraph
from flowgraph_nodes.robot.equilibrium import RobotSolver
from flowgraph_nodes.robot.ik import inverse
from flowgraph_nodes.robot.surrogate import IKSurrogate, SurrogateSettings, build, load_or_build, surrogate_key

SETTINGS = SurrogateSettings(max_tilt=12.0, rings=3, directions=8, checks=8)
ROBOT_NODES = {
    "spine": {"type": "tensegrity.spine", "params": {"n": 3, "m": 3}},
    "form": {"type": "formfinding.adaptive_force_density", "params": {"prestress": 1.0},
             "in": {"structure": "spine.structure"}},
    "robot": {"type": "kinematics.robot", "params": {"travel": [-0.05, 0.05], "pretension": 0.01},
              "in": {"structure": "form.result"}},
}


@pytest.fixture(scope="module")
def robot():
    g = flowgraph.load({"flowgraph": 1, "nodes": ROBOT_NODES})
    g.solve()
    return g.get("robot.robot")


@pytest.fixture(scope="module")
def surrogate(robot):
    return build(robot, SETTINGS)


def pose_error(robot, dL, alpha, beta) -> float:
    """Degrees between the relaxed pose under dL and the target (alpha, beta) deg."""
    q = RobotSolver(robot).solve(dL).pose
    return math.degrees(math.hypot(q.alpha - math.radians(alpha), q.beta - math.radians(beta)))


def test_the_surrogate_is_the_physics_at_its_samples(robot, surrogate):
    solver = RobotSolver(robot)
    within = [k for k, (a, b) in enumerate(surrogate.samples) if math.hypot(a, b) <= SETTINGS.max_tilt]
    for k in (within[0], within[len(within) // 2], within[-1]):
        a, b = surrogate.samples[k]
        dL, inside, reached = surrogate.command(a, b)
        assert inside and np.allclose(dL, surrogate.dL[k], atol=1e-12)
        res = inverse(solver, angles=[math.radians(a), math.radians(b)], start=dL,
                      angle_tolerance=math.radians(SETTINGS.angle_tolerance))
        # the physics, started from the sample, has nothing left to do
        assert res.iterations <= 1


def test_the_surrogates_pose_error_between_samples_is_what_it_reports(robot, surrogate):
    assert 0 < surrogate.max_error < 1.0 and surrogate.rms_error <= surrogate.max_error
    rng = np.random.default_rng(3)
    errors = []
    for _ in range(8):   # targets it was not measured at
        r, phi = SETTINGS.max_tilt * math.sqrt(rng.random()), 2 * math.pi * rng.random()
        a, b = r * math.cos(phi), r * math.sin(phi)
        dL, inside, reached = surrogate.command(a, b)
        assert inside and reached
        errors.append(pose_error(robot, dL, a, b))
    # the check points are a sample: allow the stated bound twice over, never more than 1 deg
    assert max(errors) <= min(1.0, 2 * surrogate.max_error + 0.05)


def test_targets_beyond_the_workspace_go_to_its_edge(surrogate):
    dL, inside, _ = surrogate.command(30.0, 40.0)          # 50 deg, beyond 12
    edge, inside_edge, _ = surrogate.command(12.0 * 0.6, 12.0 * 0.8)
    assert not inside and inside_edge
    assert np.allclose(dL, edge)


def test_the_disk_cache_keys_on_the_robot_and_survives_a_damaged_file(robot, surrogate, tmp_path, monkeypatch):
    monkeypatch.setenv("FLOWGRAPH_CACHE_DIR", str(tmp_path))
    first, cached = load_or_build(robot, SETTINGS)
    assert not cached
    again, cached = load_or_build(robot, SETTINGS)
    assert cached and np.array_equal(again.dL, first.dL) and again.max_error == first.max_error
    assert surrogate_key(robot, SETTINGS) != surrogate_key(robot, SurrogateSettings(max_tilt=11.0, rings=3,
                                                                                     directions=8, checks=8))
    (path,) = (tmp_path / "ik").glob("*.npz")
    path.write_bytes(b"not an npz file")
    rebuilt, cached = load_or_build(robot, SETTINGS)
    assert not cached and np.allclose(rebuilt.dL, first.dL)
    assert IKSurrogate.load(path, "another key", SETTINGS) is None


def realtime_graph(refine: str, alpha: float, beta: float, **params) -> flowgraph.Graph:
    nodes = dict(ROBOT_NODES)
    nodes["a"] = {"type": "core.value", "params": {"value": alpha}}
    nodes["b"] = {"type": "core.value", "params": {"value": beta}}
    nodes["ik"] = {"type": "kinematics.realtime_ik",
                   "params": {"max_tilt": 12.0, "rings": 3, "directions": 8, "checks": 8, "refine": refine,
                              "cache": False, **params},
                   "in": {"robot": "robot.robot", "alpha": "a.value", "beta": "b.value"}}
    return flowgraph.load({"flowgraph": 1, "nodes": nodes})


def test_refine_wait_commands_the_physics_ik(robot):
    g = realtime_graph("wait", 7.0, -3.0)
    try:
        g.solve()
        assert g.get("ik.source") == "physics" and g.get("ik.reachable")
        assert pose_error(robot, g.get("ik.dL"), 7.0, -3.0) <= 0.05 + 1e-6
        assert g.get("ik.error_bound") == 0.05
        assert g.get("ik.target_alpha") == 7.0 and g.get("ik.target_beta") == -3.0
    finally:
        g.close()


def test_refine_off_is_the_surrogate_within_its_bound(robot):
    g = realtime_graph("off", 5.0, 5.0)
    try:
        g.solve()
        assert g.get("ik.source") == "surrogate"
        assert pose_error(robot, g.get("ik.dL"), 5.0, 5.0) <= 2 * g.get("ik.error_bound") + 0.05
        assert "IK surrogate" in g.get("ik.report")
    finally:
        g.close()


def test_bad_and_far_targets_stay_on_the_node():
    g = realtime_graph("off", float("nan"), 0.0)
    try:
        g.solve()
        st = g.status("ik")
        assert st.state == "error" and "finite" in st.message
        g.set("a.value", 40.0)
        g.solve()
        st = g.status("ik")
        assert st.state == "ok" and not g.get("ik.reachable")
        assert any("beyond the workspace" in w for w in st.warnings)
        assert math.hypot(g.get("ik.target_alpha"), g.get("ik.target_beta")) == pytest.approx(12.0)
    finally:
        g.close()


def test_a_surrogate_worse_than_asked_is_refused():
    g = realtime_graph("off", 1.0, 1.0, max_error=1e-6)
    try:
        g.solve()
        st = g.status("ik")
        assert st.state == "error" and "worse than max_error" in st.message
    finally:
        g.close()


@pytest.mark.slow
def test_background_refinement_converges_to_the_physics_when_the_target_holds(robot):
    g = realtime_graph("background", 6.0, 4.0)
    try:
        g.solve()
        assert g.get("ik.source") in ("surrogate", "physics")
        deadline = time.monotonic() + 120
        while g.get("ik.source") != "physics" and time.monotonic() < deadline:
            time.sleep(0.05)
            g.tick(0.05)        # tick() expires the node when the worker's answer has arrived
        assert g.get("ik.source") == "physics", "no physics answer within 120 s"
        assert pose_error(robot, g.get("ik.dL"), 6.0, 4.0) <= 0.05 + 1e-6
        assert g.get("ik.physics_solves") >= 1
        # a new target: answered at once from the surrogate (or corrected), then refined again
        g.set("a.value", 6.5)
        g.solve()
        assert g.get("ik.source") in ("surrogate", "corrected", "physics")
    finally:
        g.close()


@pytest.mark.slow
def test_a_new_robot_mid_run_never_stalls_the_tick_and_gets_its_own_table():
    """A stiffness state changed while running (a pretension slider): the answer comes within the
    tick from the previous table shifted, the physics takes over, and the new robot's own table is
    built in the background and used when it comes."""
    g = realtime_graph("background", 6.0, 4.0, settle=0.2)
    try:
        g.solve()
        assert g.get("ik.pose").robot is g.get("robot.robot")
        g.set("robot.pretension", 0.013)     # rebuilds the robot node: a new robot value
        t0 = time.perf_counter()
        g.solve()
        took = time.perf_counter() - t0
        new = g.get("robot.robot")
        assert took < 1.0, f"the tick waited {took:.2f} s for the new robot"
        assert g.get("ik.source") in ("shifted", "corrected", "physics")
        assert any("mid-run" in w for w in g.status("ik").warnings)
        assert g.get("ik.pose").robot is new
        # the shifted answer is near the new robot's physics (the pretension moved 3 mm)
        assert pose_error(new, g.get("ik.dL"), 6.0, 4.0) < 3.0
        deadline = time.monotonic() + 180
        ik = g.scheduler.instances[g.scheduler.position["ik"]]
        while (ik._shift is not None or g.get("ik.source") != "physics") and time.monotonic() < deadline:
            time.sleep(0.05)
            g.tick(0.05)
        assert ik._shift is None, "the new robot's table never came"
        assert ik._table_robot is new
        assert g.get("ik.source") == "physics"
        assert pose_error(new, g.get("ik.dL"), 6.0, 4.0) <= 0.05 + 1e-6
        assert not any("mid-run" in w for w in g.status("ik").warnings)
        posed = g.get("ik.pose")
        geom = posed.flowgraph_preview()
        assert sum(s["kind"] == "tendon" for s in geom["segments"]) >= new.tendon_count
    finally:
        g.close()
