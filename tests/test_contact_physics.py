"""Contact in the physics: a box in the scene blocks exactly the configurations whose end plate would enter it.

The chain under test is the one the graphs use: the robot's physics with ``goals.collide``
against the scene's meshes (what the motors' positions imply), the free physics (what the model
predicts), ``control.adaptive_stiffness``'s tension mismatch as the contact signal, and
``explore.map``'s configuration map.  Ground truth is geometric and independent of all of it:
whether an end-plate node of the *free* equilibrium lies inside the box.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import trimesh

import flowgraph
from flowgraph_nodes.control.stiffness import relative_mismatch
from flowgraph_nodes.explore.configmap import BLOCKED, REACHABLE, ConfigurationMap
from flowgraph_nodes.robot.equilibrium import RobotSolver
from flowgraph_nodes.solver.goals.collide import Collide

SPINE = """
flowgraph: 1
nodes:
  spine: {type: tensegrity.spine, params: {n: 3, m: 3}}
  form: {type: formfinding.adaptive_force_density, params: {prestress: 1.0}, in: {structure: spine.structure}}
  robot: {type: kinematics.robot, params: {travel: [-0.05, 0.05], pretension: 0.01}, in: {structure: form.result}}
outputs: {robot: robot.robot}
"""


@pytest.fixture(scope="module")
def robot():
    with flowgraph.load(SPINE) as g:
        g.solve()
        return g.outputs["robot"]


def _inside(box: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    lo, hi = box.bounds
    return np.all((points > lo) & (points < hi), axis=1)


def _depth(box: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Signed distance of each point to an axis-aligned box's surface (negative inside)."""
    lo, hi = box.bounds
    c, h = (lo + hi) / 2, (hi - lo) / 2
    q = np.abs(points - c) - h
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)


@pytest.mark.slow
def test_a_box_blocks_exactly_the_configurations_whose_end_plate_would_enter_it(robot):
    box = trimesh.creation.box((0.06, 0.08, 0.06))
    box.apply_translation([0.06, 0.0, 0.095])          # beside the end plate, toward +x (tendon 0)
    nodes = np.arange(len(robot.structure.positions))
    touching = dataclasses.replace(robot, goals=robot.goals + (Collide(nodes, [box], 0.0, 1000.0),))
    free, contact = RobotSolver(robot), RobotSolver(touching)
    cmap = ConfigurationMap(yaw_range=(-40, 40), pitch_range=(-40, 40), bin=4)
    truth: dict[tuple[int, int], bool] = {}
    marginal = set()
    sigma = robot.anchors[0]
    for psi in np.radians(np.arange(0, 360, 15)):
        c = -np.cos(psi - sigma)
        free.solve(robot.neutral)
        contact.solve(robot.neutral)
        for m in np.linspace(0.004, 0.032, 8):
            dL = robot.neutral + m * c
            a, b = free.solve(dL), contact.solve(dL)
            yaw, pitch = math.degrees(a.pose.alpha), math.degrees(a.pose.beta)
            end = a.points[robot.end_plate]
            others = np.delete(a.points, robot.end_plate, axis=0)
            assert not _inside(box, others).any(), "the box must be met by the end plate only"
            mismatch = relative_mismatch(b.tendon_tensions, a.tendon_tensions, 0.1)
            # the mismatch grows with the depth the free end plate would reach (about 25 per metre), and is 0 free
            cmap.add("10mm", [yaw], [pitch], [mismatch > 0.005])
            k = tuple(int(v[0]) for v in cmap.bin_of(yaw, pitch)[:2])
            enters = bool(_inside(box, end).any())
            truth[k] = truth.get(k, False) or enters
            if np.abs(_depth(box, end)).min() < 1e-3:        # within a millimetre of a face: either way
                marginal.add(k)
    states = cmap.states("10mm")
    blocked = {k for k in truth if states[k] == BLOCKED}
    should = {k for k, v in truth.items() if v}
    assert should, "the box must be reachable by some configurations"
    assert blocked - marginal == should - marginal
    assert all(states[k] == REACHABLE for k, v in truth.items() if not v and k not in marginal)
