"""Kinematics nodes (``kinematics.*``): from bend, angles, tendons or a tip target to pose and tendon lengths.

- ``kinematics.constant_curvature``: the constant-curvature model of a 3-tendon segment
  (Webster and Jones 2010; :mod:`flowgraph_nodes.robot.curvature`, where every sign convention is written
  down).  One mode per kind of input (``bend``, ``angles``, ``tendons``, ``target``); every mode
  gives every output.
- ``kinematics.learned``: model-free inverse kinematics, a polynomial regression from yaw and
  pitch to tendon length changes fitted to the model-free-robotics samples
  (:mod:`flowgraph_nodes.robot.learned`, ``nodes/robot/data/README.md``).
- ``kinematics.robot``, ``kinematics.forward`` and ``kinematics.simulated_ik``: the physical
  robot (a form-found structure, its tendons, stiffness state and limits; :mod:`flowgraph_nodes.robot.model`),
  tendon commands to its relaxed pose (:mod:`flowgraph_nodes.robot.equilibrium`), and the inverse through
  the static solver (:mod:`flowgraph_nodes.robot.ik`).  The robot is an immutable value that carries its
  neutral equilibrium; each node that solves it keeps its own warm-started solver (a
  :class:`~flowgraph_nodes.robot.equilibrium.SolverCache` made in ``setup()``).

Angles at node ports are in degrees (declared on each port); lengths in metres.  Inputs that
take angles or targets accept one value or a list (a batch), and the outputs then carry the
batch as leading array axes.
"""
from __future__ import annotations

import math
import os
from dataclasses import replace
from typing import Any, Mapping

import numpy as np

from flowgraph.node import Input, Node, Output, Param

from ..solver import Goal
from ..structure.model import Structure
from .curvature import Configuration, ConstantCurvature
from .equilibrium import RobotSolver, RobotState, SolverCache, equilibrate
from .ik import inverse
from .learned import DATA_FILE, PolynomialModel, load_training
from .model import TendonRobot

__all__ = ["ConstantCurvatureNode", "Learned", "RobotNode", "Forward", "SimulatedIK"]


def _plain(x: Any) -> Any:
    """numpy scalars to Python ones (readable in logs and JSON); arrays unchanged."""
    return x.item() if isinstance(x, np.generic) else x


def _angle_input(name: str, doc: str) -> Input:
    return Input(0.0, name=name, type=np.ndarray, access="list", unit="deg", doc=doc + " (one or a list)")


# ------------------------------------------------------------------------------ constant curvature
_CC_INPUTS = {
    "bend": ("bend", "direction"),
    "angles": ("alpha", "beta"),
    "tendons": ("dL",),
    "target": ("target",),
}


class _CCInputs(Node):
    """The inputs of kinematics.constant_curvature, of all modes (a base class: outputs share their names)."""

    bend = _angle_input("bend", "bend angle theta, the tilt of the tip tangent from z")
    direction = _angle_input("direction", "bend direction phi, from +x (tendon 0) toward +y")
    alpha = _angle_input("alpha", "yaw: tilt toward +x")
    beta = _angle_input("beta", "pitch: tilt toward +y")
    dL = Input([0.0, 0.0, 0.0], type=np.ndarray, access="list", unit="m",
               doc="tendon length changes, one per tendon, negative = shorter (or k x n)")
    target = Input([0.0, 0.0, 0.15], type=np.ndarray, access="list", unit="m",
                   doc="tip target (x, y, z) (or k x 3); default: the straight tip")


class _CCOutputs(_CCInputs):
    """The outputs of kinematics.constant_curvature (a base class: the param ``length`` shares a name)."""

    position = Output(type=np.ndarray, unit="m", doc="tip position (x, y, z)")
    frame = Output(type=np.ndarray, doc="tip frame, 3 x 3: columns are the tip's x, y, z axes (z: the tangent)")
    dL = Output(type=np.ndarray, unit="m", doc="tendon length changes, negative = shorter")  # type: ignore[assignment]
    bend = Output(type=float, unit="deg", doc="bend angle theta")  # type: ignore[assignment]
    direction = Output(type=float, unit="deg", doc="bend direction phi, from +x toward +y")  # type: ignore[assignment]
    alpha = Output(type=float, unit="deg", doc="yaw: bend * cos(direction)")  # type: ignore[assignment]
    beta = Output(type=float, unit="deg", doc="pitch: bend * sin(direction)")  # type: ignore[assignment]
    length = Output(type=float, unit="m", doc="arc length")
    reachable = Output(type=bool, doc="whether the configuration (or target) is reachable")
    error = Output(type=float, unit="m", doc="target: distance from target to tip; tendons: fit residual; else 0")
    reason = Output(type=str, doc="why it is unreachable ('' when reachable)")


class ConstantCurvatureNode(_CCOutputs):
    """Constant-curvature segment: pose and tendon length changes from a bend, yaw/pitch, tendons or a tip target.

    ``mode`` picks the inputs: ``bend`` (``bend`` theta and ``direction`` phi, deg: the tip tilts
    by ``bend`` toward ``direction``, measured from tendon 0 toward tendon 1), ``angles``
    (``alpha`` toward +x and ``beta`` toward +y, deg), ``tendons`` (``dL``, m, negative =
    shorter; a least squares fit) or ``target`` (tip position, m: the arc through it, or the
    nearest reachable one with ``reachable`` false, a warning and the distance as ``error``).
    ``dL_i = -tendon_radius * bend * cos(direction - angle_i) + (arc length - length)``.
    An inextensible segment keeps its length: the tendons' common mode (pretension) does not
    move it, and a target must lie on its reachable surface.  Outputs carry a batch (lists in)
    as leading axes; ``bend``, ``alpha``, ... are then arrays.
    """

    type_name = "kinematics.constant_curvature"
    mode = Param("bend", type=str, choices=tuple(_CC_INPUTS),
                 doc="bend: bend + direction; angles: alpha + beta; tendons: dL; target: tip position")
    length = Param(0.15, type=float, unit="m", doc="rest arc length of the segment")  # type: ignore[assignment]
    tendon_radius = Param(0.05, type=float, unit="m", doc="distance of the tendons from the backbone")
    tendon_angles = Param([0.0, 120.0, 240.0], type=list[float], unit="deg",
                          doc="tendon angles about the backbone, from +x (tendon 0) toward +y")
    extensible = Param(False, type=bool, doc="whether the arc length follows the tendons' common mode")
    max_bend = Param(180.0, type=float, unit="deg", doc="largest reachable bend")
    tolerance = Param(1e-6, type=float, unit="m",
                      doc="target mode, inextensible: how far off the reachable surface still counts as on it")

    @classmethod
    def ports(cls, params: Mapping[str, Any]) -> tuple[dict[str, Input], dict[str, Output]]:
        inputs, outputs = super().ports(params)
        n = len(params.get("tendon_angles", [0.0, 120.0, 240.0]))
        inputs["dL"] = replace(inputs["dL"], default=[0.0] * n)
        inputs["target"] = replace(inputs["target"], default=[0.0, 0.0, float(params.get("length", 0.15))])
        names = _CC_INPUTS.get(params.get("mode", "bend"), _CC_INPUTS["bend"])
        return {k: inputs[k] for k in names}, outputs

    def setup(self) -> None:
        p = self.params
        if p["mode"] not in _CC_INPUTS:
            raise ValueError(f"mode must be one of {', '.join(_CC_INPUTS)}, got {p['mode']!r}")
        if not p["tolerance"] >= 0:
            raise ValueError(f"tolerance must be >= 0 (m), got {p['tolerance']}")
        self.model = ConstantCurvature(length=p["length"], tendon_radius=p["tendon_radius"],
                                       tendon_angles=tuple(np.radians(p["tendon_angles"])),
                                       extensible=p["extensible"], max_bend=math.radians(p["max_bend"]))

    def compute(self, *inputs: Any) -> dict[str, Any]:
        m, mode = self.model, self.params["mode"]
        if mode == "bend":
            c = m.forward(np.radians(inputs[0]), np.radians(inputs[1]))
        elif mode == "angles":
            c = m.from_angles(np.radians(inputs[0]), np.radians(inputs[1]))
        elif mode == "tendons":
            c = m.from_tendons(inputs[0])
        else:
            c = m.from_target(inputs[0], tol=self.params["tolerance"])
        self._warn_unreachable(c, mode)
        return {"position": c.position, "frame": c.frame, "dL": c.dL,
                "bend": _plain(np.degrees(c.theta)), "direction": _plain(np.degrees(c.phi)),
                "alpha": _plain(np.degrees(c.alpha)), "beta": _plain(np.degrees(c.beta)),
                "length": _plain(c.s), "reachable": _plain(c.reachable), "error": _plain(c.error),
                "reason": _plain(c.reason) if np.ndim(c.reason) == 0 else c.reason}

    def _warn_unreachable(self, c: Configuration, mode: str) -> None:
        bad = ~np.asarray(c.reachable)
        if not bad.any():
            return
        first = str(np.asarray(c.reason)[bad].ravel()[0])
        err = float(np.asarray(c.error)[bad].ravel()[0])
        what = "target" if mode == "target" else "configuration"
        count = "" if bad.ndim == 0 else f"{int(bad.sum())} of {bad.size} "
        tail = f"; the nearest reachable tip is {err:.4g} m away" if mode == "target" else ""
        self.warn(f"{count}{what}{'s' if count else ''} unreachable: {first}{tail}")


# ------------------------------------------------------------------------------------------ learned
class Learned(Node):
    """Model-free IK: tendon length changes for a yaw and pitch, from a polynomial fitted to recorded samples.

    Fits ``(alpha, beta) -> (L1, L2, L3)`` once (in setup) on the model-free-robotics samples
    (``nodes/robot/data/model_free_training.csv``, or ``data``), holding out ``test_fraction`` of the
    rows (shuffled with ``seed``) to measure it.  ``degree`` 3 is the default: on the shipped data
    its held-out RMSE is 29.18 data units (5-fold cross-validated 29.42 +- 0.48), degree 1 30.59,
    degrees 4 and 5 at most 0.25 lower (within one standard error), and the repository's linear map
    43.70, worse than predicting zero (34.37); see :mod:`flowgraph_nodes.robot.learned` for every degree.  The
    inputs explain only part of the data's spread: expect errors of about 29 units.

    ``dL = L * scale``: the data's units are not stated; ``scale`` 0.001 takes them to be
    millimetres, an assumption.  The signs and order are the data's (L1, L2, L3 as tendons 0, 1,
    2; its linear map lengthens tendon 1 for a positive alpha, where ``kinematics.constant_curvature``
    shortens tendon 0 when tilting toward it).  Inputs outside the samples' range are
    extrapolated, with a warning.
    """

    type_name = "kinematics.learned"
    data = Param("", type=str, doc="training CSV (header + alpha, beta, L1, L2, L3; relative to the graph file); "
                                   "empty: the shipped model-free-robotics samples")
    degree = Param(3, type=int, doc="total degree of the polynomial in (alpha, beta)")
    test_fraction = Param(0.2, type=float, doc="fraction of the rows held out to measure the model (0: fit all)")
    seed = Param(0, type=int, doc="seed of the shuffle that picks the held-out rows")
    scale = Param(0.001, type=float, unit="m", doc="metres per data unit (0.001: the data taken as mm)")
    ridge = Param(0.0, type=float, doc="ridge penalty on the scaled monomials' coefficients")

    alpha = Input(0.0, type=np.ndarray, access="list", unit="deg", doc="yaw (one or a list)")
    beta = Input(0.0, type=np.ndarray, access="list", unit="deg", doc="pitch (one or a list)")

    dL = Output(type=np.ndarray, unit="m", doc="tendon length changes, (3,) or (k, 3)")
    L = Output(type=np.ndarray, doc="the model's L1, L2, L3 in data units, (3,) or (k, 3)")
    rmse_test = Output(type=float, doc="held-out RMSE over L1, L2, L3, data units (NaN without held-out rows)")
    rmse_train = Output(type=float, doc="RMSE on the fitted rows, data units")
    rmse_linear_map = Output(type=float, doc="the repository's linear map's RMSE on the held-out rows, data units")
    report = Output(type=str, doc="the model's errors per output and against the baselines, as a table")

    def setup(self) -> None:
        p = self.params
        if not (math.isfinite(p["scale"]) and p["scale"] > 0):
            raise ValueError(f"scale must be > 0 (m per data unit), got {p['scale']}")
        path = os.path.join(self.base_dir, os.path.expanduser(p["data"])) if p["data"] else str(DATA_FILE)
        self.model = PolynomialModel.train(load_training(path), p["degree"], test_fraction=p["test_fraction"],
                                           seed=p["seed"], ridge=p["ridge"])

    def compute(self, alpha: Any, beta: Any) -> dict[str, Any]:
        model = self.model
        a, b = np.asarray(alpha, dtype=float), np.asarray(beta, dtype=float)
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            raise ValueError(f"alpha and beta must be finite, got {a.tolist()!r}, {b.tolist()!r}")
        out = model.outside(a, b)
        if np.any(out):
            (a_lo, b_lo), (a_hi, b_hi) = model.lo, model.hi
            self.warn(f"extrapolating: {int(np.sum(out))} input(s) outside the fitted range alpha "
                      f"[{a_lo:.4g}, {a_hi:.4g}] deg, beta [{b_lo:.4g}, {b_hi:.4g}] deg")
        L = model.predict(a, b)
        e = model.evaluation
        assert e is not None
        return {"dL": L * self.params["scale"], "L": L, "rmse_test": e.rmse_test_all,
                "rmse_train": e.rmse_train_all, "rmse_linear_map": e.rmse_linear_map_all, "report": model.report}


# --- physics-based kinematics (robot, forward, simulated_ik) ----------------------------------------
# The robot value is flowgraph_nodes.robot.model's, its solves flowgraph_nodes.robot.equilibrium's and .ik's;
# these nodes wrap them (angles in degrees here).
class RobotNode(Node):
    """A tendon-driven robot: a form-found structure, its tendons, its stiffness state and its limits.

    The robot it outputs carries its neutral equilibrium (solved here, once), where the solver of every
    node it goes to starts.
    """

    type_name = "kinematics.robot"
    structure = Input(type=Structure, doc="the form-found structure (rest lengths set)")
    goals = Input([], type=list[Goal], doc="goals simulating it; default: its members and supports (goals.from_structure)")
    paths = Input([], access="list", doc="tendon paths (node names or indices, base to end plate); "
                                         "default: anchors 120 deg apart routed straight up through every plate")
    pretension = Input(0.0, type=float, unit="m",
                       doc="the stiffness state: every tendon shortened by this much from taut (more: stiffer)")
    EA = Input(500.0, type=float, unit="N", doc="tendon axial stiffness (0.5 mm nylon line: about 500 N)")
    travel = Input([-0.05, 0.05], access="list", unit="m", doc="tendon command limits [min, max] (winder travel)")
    strain_limit = Input(math.inf, type=float, doc="largest elastic strain a cable may take (rubber)")
    tool_offset = Input(0.0, type=float, unit="m", doc="end effector (sensor) distance above the end plate")
    tendons = Param(3, type=int, doc="number of tendons when the paths are not given")
    name = Param("", type=str, doc="name of this state in reports (e.g. 'high stiffness')")

    robot = Output(type=TendonRobot, doc="the robot, for kinematics.forward / simulated_ik and analysis.*")
    tendon_paths = Output(type=list, doc="node names of each tendon's path")
    rest_lengths = Output(type=np.ndarray, unit="m", doc="tendon lengths in the form-found structure (dL = 0)")
    neutral = Output(type=np.ndarray, unit="m", doc="the stiffness state's tendon command (-pretension each)")
    summary = Output(type=str, doc="a readable description")

    def compute(self, structure: Structure, goals: Any, paths: Any, pretension: float, EA: float, travel: Any,
                strain_limit: float, tool_offset: float) -> dict[str, Any]:
        tr = np.asarray(travel, float).reshape(-1)
        if tr.shape != (2,):
            raise ValueError(f"input 'travel': expected [min, max] in metres, got {list(np.ravel(travel))}")
        robot = TendonRobot.build(structure, goals or None, paths=list(paths) or None, tendons=self.params["tendons"],
                                  EA=EA, pretension=pretension, travel=tuple(tr), strain_limit=strain_limit,
                                  tool_offset=tool_offset, name=self.params["name"])
        robot = equilibrate(robot)
        if robot.neutral_points is None:
            self.warn("the neutral equilibrium did not converge: every solve of this robot starts from the "
                      "form-found positions")
        names = structure.names
        tp = [[names[int(i)] for i in p] for p in robot.paths]
        summary = "\n".join([f"robot {robot.name or '-'}: {robot.tendon_count} tendons, pretension "
                             f"{pretension * 1000:.3g} mm, travel [{tr[0] * 1000:.3g}, {tr[1] * 1000:.3g}] mm, "
                             f"height {robot.height * 1000:.1f} mm"]
                            + [f"  L{t + 1}: {' -> '.join(p)} ({robot.rest0[t] * 1000:.2f} mm)" for t, p in enumerate(tp)])
        return {"robot": robot, "tendon_paths": tp, "rest_lengths": np.array(robot.rest0), "neutral": robot.neutral,
                "summary": summary}


def _state_outputs(robot: TendonRobot, state: RobotState) -> dict[str, Any]:
    q = state.pose
    return {"position": q.position, "alpha": math.degrees(q.alpha), "beta": math.degrees(q.beta),
            "tilt": math.degrees(q.tilt), "direction": math.degrees(q.direction), "frame": q.frame,
            "points": state.points, "structure": robot.structure.with_positions(state.points),
            "tensions": state.tendon_tensions, "tendon_strains": state.tendon_strains,
            "strains": state.member_strains, "converged": state.converged}


class _PoseOutputs(Node):
    """The pose outputs that kinematics.forward and kinematics.simulated_ik share (not a node type)."""

    position = Output(type=np.ndarray, unit="m", doc="end effector position (base frame)")
    alpha = Output(type=float, unit="deg", doc="yaw: tilt toward +x (tendon 1)")
    beta = Output(type=float, unit="deg", doc="pitch: tilt toward +y")
    tilt = Output(type=float, unit="deg", doc="angle of the end plate from the primary axis")
    direction = Output(type=float, unit="deg", doc="direction of the tilt, from +x")
    frame = Output(type=np.ndarray, doc="3 x 3 end plate axes (columns) in the base frame")
    points = Output(type=np.ndarray, unit="m", doc="relaxed node positions")
    structure = Output(type=Structure, doc="the structure in its relaxed pose")
    tensions = Output(type=np.ndarray, unit="N", doc="tendon tensions")
    tendon_strains = Output(type=np.ndarray, doc="eps = dL / L of each tendon path (vs form-found)")
    strains = Output(type=np.ndarray, doc="eps = dL / L of each member (vs form-found)")
    converged = Output(type=bool, doc="the equilibrium converged")


class Forward(_PoseOutputs):
    """Tendon commands -> the relaxed robot's pose (static equilibrium, warm-started tick to tick)."""

    type_name = "kinematics.forward"
    robot = Input(type=TendonRobot, doc="the robot (kinematics.robot)")
    dL = Input(None, access="list", unit="m", doc="tendon commands from the form-found rest lengths; default: neutral")

    def setup(self) -> None:
        self.solvers = SolverCache()

    def compute(self, robot: TendonRobot, dL: Any) -> dict[str, Any]:
        solver = self.solvers.get(robot)
        command = robot.command_or_neutral(dL)
        why = robot.travel_violation(command)
        if why:
            self.warn(why)
        state = solver.solve(command)
        if not state.converged:
            self.warn(f"equilibrium not converged (residual {state.result.residual:.3g} N)")
        return _state_outputs(robot, state)


class SimulatedIK(_PoseOutputs):
    """Inverse kinematics through the physics: tendon commands whose relaxed end plate reaches the target.

    Give ``target`` (a position, m, base frame), or ``alpha`` and ``beta``
    (an orientation, deg), or both.  Damped least squares on the analytic
    Jacobian (implicit function theorem at each equilibrium; or finite
    differences), warm-started from the last tick's solution, within the
    tendon travel and the cable strain limit.  An unreachable target gives the
    nearest pose, ``reachable`` false and a warning saying why.
    """

    type_name = "kinematics.simulated_ik"
    robot = Input(type=TendonRobot, doc="the robot (kinematics.robot)")
    target = Input(None, access="list", unit="m", doc="end effector position (base frame)")
    alpha = Input(None, unit="deg", doc="target yaw")
    beta = Input(None, unit="deg", doc="target pitch")
    position_tolerance = Param(1e-4, type=float, unit="m", doc="reached when the position error is below this")
    angle_tolerance = Param(0.1, type=float, unit="deg", doc="reached when the orientation error is below this")
    max_iterations = Param(30, type=int, doc="damped least-squares iterations per target")
    jacobian = Param("analytic", type=str, choices=("analytic", "finite_difference"),
                     doc="analytic: implicit function theorem; finite_difference: one solve per tendon")
    damping = Param(1e-3, type=float, doc="initial damping, relative to the robot's height")
    on_unreachable = Param("nearest", type=str, choices=("nearest", "error"),
                           doc="nearest: output the nearest pose and warn; error: fail the node")

    dL = Output(type=np.ndarray, unit="m", doc="tendon commands (from the form-found rest lengths: for actuator.winder)")
    bend = Output(type=np.ndarray, unit="m", doc="dL relative to the stiffness state's neutral command")
    reachable = Output(type=bool, doc="the target was reached within the tolerances and limits")
    error = Output(type=float, unit="m", doc="position error (NaN without a position target)")
    angle_error = Output(type=float, unit="deg", doc="orientation error (NaN without an orientation target)")
    iterations = Output(type=int, doc="least-squares iterations")
    solves = Output(type=int, doc="equilibrium solves")
    message = Output(type=str, doc="how it ended")


    def setup(self) -> None:
        self.solvers = SolverCache()
        self._last: tuple[RobotSolver, np.ndarray] | None = None     # the last solution, and whose

    def compute(self, robot: TendonRobot, target: Any, alpha: Any, beta: Any) -> dict[str, Any]:
        p = self.params
        solver = self.solvers.get(robot)
        # warm: from this node's last solution; a new robot (a new solver) starts from its neutral command
        start = self._last[1] if self._last is not None and self._last[0] is solver else None
        has_target = target is not None and not (isinstance(target, (list, tuple)) and not target)
        if (alpha is None) != (beta is None):
            raise ValueError(f"input '{'beta' if beta is None else 'alpha'}': give both alpha and beta (deg)")
        if not has_target and alpha is None:
            raise ValueError("input 'target': give a target position (m), or alpha and beta (deg)")
        angles = None if alpha is None else [math.radians(float(alpha)), math.radians(float(beta))]
        res = inverse(solver, position=target if has_target else None, angles=angles, start=start,
                      position_tolerance=p["position_tolerance"], angle_tolerance=math.radians(p["angle_tolerance"]),
                      max_iterations=p["max_iterations"], damping=p["damping"], jacobian=p["jacobian"])
        if not res.reachable:
            if p["on_unreachable"] == "error":
                raise ValueError(f"input 'target': {res.message}")
            self.warn(res.message)
        self._last = (solver, res.dL)
        out = _state_outputs(robot, res.state)
        out.update({"dL": res.dL, "bend": res.dL - robot.neutral, "reachable": res.reachable,
                    "error": res.position_error, "angle_error": math.degrees(res.angle_error),
                    "iterations": res.iterations, "solves": res.solves, "message": res.message})
        return out
