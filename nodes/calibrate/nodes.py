"""The ``calibrate.*`` nodes: a robot fitted to a recorded log, and to the paper's range of motion.

* ``calibrate.fit``: reads a log (:mod:`~flowgraph_nodes.calibrate.log`) in ``setup``, fits the forward
  model's parameters to it (:mod:`~flowgraph_nodes.calibrate.model`, :func:`~flowgraph_nodes.calibrate.fit.fit_log`)
  for each robot that arrives, and gives the values, standard errors, correlations, residuals, a
  table, the calibrated robot (with its neutral equilibrium) and a figure
  (:mod:`~flowgraph_nodes.calibrate.figure`).  The forward model and its warm starts are kept while
  the same robot value arrives.
* ``calibrate.range_of_motion``: fits a low and a high stiffness robot's shared and per-state
  parameters to the paper's (or given) reach, working radius and angle
  (:mod:`~flowgraph_nodes.calibrate.range_fit`), and gives the table beside the target, the values
  and the two calibrated robots and their workspaces (for ``plot.workspace``).

Lengths at the ports are in metres and EAs in newtons (the tables show mm); the fits run in the
node's compute (seconds: a graph runs them once, ``run: {ticks: 1}``).
"""
from __future__ import annotations

import os
from typing import Any

import numpy as np

from flowgraph.node import Input, Node, Output, Param

from ..plot.output import check_formats, resolve_path, save_figure
from ..robot.equilibrium import equilibrate
from ..robot.model import TendonRobot
from .fit import LOSSES, fit_log
from .log import read_log
from .model import ForwardModel
from .range_fit import DEFAULT_RANGE_FIT, fit_range

__all__ = ["Fit", "RangeOfMotion"]

DEFAULT_FIT = ["winder_radius", "pretension", "offsets", "cable_EA"]


def _mapping(value: Any, param: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ValueError(f"param '{param}': expected a mapping of parameter name to value, got {value!r}")
    return dict(value)


class Fit(Node):
    """Calibrate a robot to a recorded log: fit winder radius, pretension, routing offsets, cable EA by least squares.

    The log (``log``, CSV: ``time, steps0.., yaw, pitch`` and/or ``x, y, z``; see
    :mod:`flowgraph_nodes.calibrate.log`) gives each row's motor steps and measured pose.  The model:
    ``dL_i = steps_i 2 pi r_w / (steps_per_rev microsteps) - p + o_i`` (routing offsets of zero mean:
    tendon 0's is minus the others'), relaxed through the physics with the trial cable and tendon EA.
    ``fit`` names the parameters (``winder_radius``, ``pretension``, ``offsets`` or ``offset1``..,
    ``cable_EA``, ``tendon_EA``); the rest keep ``initial`` or the robot's values.  The residual is
    measured - model, position in mm times ``position_weight``, angles in degrees times
    ``angle_weight`` (1 / the instrument's sigma: the weighted RMS is then about 1 at a good fit).
    Standard errors from the Jacobian at the solution, ``s^2 (J^T J)^-1``; a warning names parameters
    the log cannot tell apart.
    """

    type_name = "calibrate.fit"
    log = Param(type=str, doc="the recorded run, CSV (relative to the graph file)")
    fit = Param(DEFAULT_FIT, type=list[str],
                doc="parameters to fit: winder_radius, pretension, offsets (or offset1, ...), cable_EA, tendon_EA")
    initial = Param({}, type=dict, doc="initial (or fixed) values, SI (m, N); default: the robot's (pretension: "
                                       "0 with zero: taut), the param winder_radius")
    bounds = Param({}, type=dict, doc="{name: [lower, upper]} in SI; default: radius x0.5..2, pretension within "
                                      "the travel, offsets +-20 mm, EA x0.1..10")
    winder_radius = Param(0.01, type=float, unit="m", doc="the nominal drum radius (the initial value)")
    steps_per_rev = Param(200, type=int, doc="full steps per motor revolution")
    microsteps = Param(16, type=int, doc="microsteps per step")
    zero = Param("neutral", type=str, choices=("neutral", "taut"),
                 doc="where the motors were zeroed: at the stiffness state (p is its pretension) or at taut "
                     "(p a common length error); sets how the calibrated robot reads the log's commands")
    position_weight = Param(1.0, type=float, unit="1/mm", doc="weight of a position residual per mm")
    angle_weight = Param(1.0, type=float, unit="1/deg", doc="weight of a yaw / pitch residual per degree")
    loss = Param("linear", type=str, choices=LOSSES, doc="least squares loss (robust: soft_l1, huber, cauchy, arctan)")
    f_scale = Param(1.0, type=float, doc="robust loss: the weighted residual beyond which it down-weights")
    condition_limit = Param(1e4, type=float,
                            doc="warn of unidentifiable parameters above this condition number of the scaled J^T J")
    truth = Param({}, type=dict, doc="known values (a synthetic log), SI: shown beside the fit in the table")
    path = Param("", type=str, doc="figure file, measured vs model (relative to the graph file); empty: none")
    formats = Param(["png"], type=list[str], doc="image formats, one file each")

    robot = Input(type=TendonRobot, doc="the nominal robot (kinematics.robot), at the log's stiffness state")

    fitted = Output(type=dict, doc="every parameter's value, SI (m, N), offset0 included")
    stderr = Output(type=dict, doc="standard error of each fitted parameter (and offset0), SI")
    correlation = Output(type=np.ndarray, doc="correlation matrix of the fitted parameters (order: parameters)")
    parameters = Output(type=list, doc="the fitted parameters' names, in the correlation's order")
    residual_before = Output(type=float, doc="weighted residual RMS at the initial values")
    residual_after = Output(type=float, doc="weighted residual RMS at the fitted values")
    table = Output(type=str, doc="the fit as a table: initial, fitted, stderr (and truth); residuals before/after")
    calibrated = Output(type=TendonRobot,
                        doc="the robot with the fitted values (cable / tendon EA, offsets, pretension)")
    winder = Output(type=float, unit="m", doc="the fitted drum radius (for actuator.winder)")
    files = Output(type=list[str], doc="the figure's files (empty without a path)")

    def setup(self) -> None:
        p = self.params
        for name in ("initial", "bounds", "truth"):
            _mapping(p[name], name)
        if p["steps_per_rev"] < 1 or p["microsteps"] < 1:
            raise ValueError("params 'steps_per_rev' and 'microsteps' must be >= 1")
        if not p["winder_radius"] > 0:
            raise ValueError(f"param 'winder_radius' must be > 0 (m), got {p['winder_radius']}")
        self._formats = check_formats(p["formats"]) if p["path"] else []
        self._log = read_log(os.path.join(self.base_dir, os.path.expanduser(p["log"])))
        self._model: ForwardModel | None = None

    def compute(self, robot: TendonRobot) -> dict[str, Any]:
        p = self.params
        if not isinstance(robot, TendonRobot):
            raise ValueError(f"input 'robot': expected a robot from kinematics.robot, got {type(robot).__name__}")
        log = self._log
        if log.tendons != robot.tendon_count:
            raise ValueError(f"input 'robot': it has {robot.tendon_count} tendons, the log {log.path} commands "
                             f"{log.tendons}")
        if self._model is None or self._model.robot is not robot:
            self._model = ForwardModel(robot, log.commands, kind=log.kind,
                                       steps_per_turn=p["steps_per_rev"] * p["microsteps"],
                                       winder_radius=p["winder_radius"])
        initial = dict(p["initial"])
        if p["zero"] == "taut":
            initial.setdefault("pretension", 0.0)       # a common length error: none, to begin with
        fit = fit_log(self._model, log, p["fit"], initial=initial, bounds=p["bounds"],
                      position_weight=p["position_weight"], angle_weight=p["angle_weight"], loss=p["loss"],
                      f_scale=p["f_scale"], condition_limit=p["condition_limit"])
        for w in fit.result.warnings:
            self.warn(w)
        calibrated = equilibrate(self._model.calibrated_robot(fit.values, zero=p["zero"]))
        files: list[str] = []
        if p["path"]:
            from .figure import calibration_figure

            files = save_figure(calibration_figure(fit), resolve_path(self.base_dir, p["path"]), self._formats)
        r = fit.result
        return {"fitted": dict(fit.values), "stderr": dict(fit.stderr), "correlation": r.correlation,
                "parameters": list(r.names), "residual_before": r.rms_before, "residual_after": r.rms_after,
                "table": fit.table(p["truth"]), "calibrated": calibrated, "winder": fit.values["winder_radius"],
                "files": files}


class RangeOfMotion(Node):
    """Calibrate the range of motion: fit pretensions, travel, tool offset so a low and a high stiffness state
    match the paper's reach, working radius and angle (least squares on relative errors).

    The model's numbers are ``analysis.workspace``'s (sample_workspace, coarse: ``directions`` x
    ``steps``); the default target the paper's (low stiffness 310 mm, 175 mm, 74 deg; high 220 mm,
    70 mm, 38 deg), or ``target`` ({low: {reach, radius, angle}, high: ...}, m and deg).  ``fit``
    from pretension_low, pretension_high, travel, tool_offset, cable_EA (the last is not identifiable
    from these numbers: see :mod:`flowgraph_nodes.calibrate.range_fit`).  Each evaluation samples both
    workspaces: about 0.1 to 0.6 s at the default sampling; the fit about 30 evaluations.
    """

    type_name = "calibrate.range_of_motion"
    fit = Param(list(DEFAULT_RANGE_FIT), type=list[str],
                doc="parameters: pretension_low, pretension_high, travel, tool_offset, cable_EA")
    target = Param({}, type=dict, doc="{low|high: {reach, radius, angle}} (m, deg); default: the paper's")
    initial = Param({}, type=dict, doc="initial values, SI; default: the robots' (travel: its half-width)")
    bounds = Param({}, type=dict, doc="{name: [lower, upper]}, SI")
    directions = Param(2, type=int, doc="workspace rays (2: along and between the tendons, enough for a "
                                        "3-fold symmetric spine)")
    steps = Param(1, type=int, doc="samples along each ray (1: its end, where the extremes are)")
    condition_limit = Param(1e4, type=float, doc="warn of unidentifiable parameters above this condition number")

    low = Input(type=TendonRobot, doc="the low stiffness robot (kinematics.robot)")
    high = Input(type=TendonRobot, doc="the high stiffness robot")

    table = Output(type=str, doc="per state and number: paper, model before, after, error %; the parameters")
    fitted = Output(type=dict, doc="the parameters' values, SI")
    stderr = Output(type=dict, doc="standard errors of the fitted ones (from the misfit left), SI")
    errors = Output(type=dict, doc="{low|high: {reach, radius, angle}}: the calibrated model's error, percent")
    calibrated_low = Output(type=TendonRobot, doc="the low stiffness robot with the fitted values")
    calibrated_high = Output(type=TendonRobot, doc="the high stiffness robot with the fitted values")
    workspaces = Output(type=list, doc="[high, low] calibrated workspaces, for plot.workspace")

    def setup(self) -> None:
        p = self.params
        for name in ("initial", "bounds", "target"):
            _mapping(p[name], name)
        if p["directions"] < 1 or p["steps"] < 1:
            raise ValueError("params 'directions' and 'steps' must be >= 1")

    def compute(self, low: TendonRobot, high: TendonRobot) -> dict[str, Any]:
        p = self.params
        res = fit_range(low, high, fit=p["fit"], target=p["target"] or None, initial=p["initial"], bounds=p["bounds"],
                        directions=p["directions"], steps=p["steps"], condition_limit=p["condition_limit"])
        for w in res.warnings:
            self.warn(w)
        return {"table": res.table(), "fitted": dict(res.values), "stderr": dict(res.result.stderr),
                "errors": res.errors(), "calibrated_low": res.robots["low"], "calibrated_high": res.robots["high"],
                "workspaces": [res.workspaces["high"].as_dict(), res.workspaces["low"].as_dict()]}
