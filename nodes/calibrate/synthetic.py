"""A synthetic calibration log: the forward model run at known parameters, plus noise of known sigma.

``python -m flowgraph_nodes.calibrate.synthetic`` rewrites ``graphs/data/calibrate_log.csv`` (run it
from the repository's root, or give ``--out``); the same seed gives the same file.

Design
------
* **The robot** (:func:`nominal_robot`): the paper's spine as ``graphs/stiffness_states.yaml``
  builds it (``tensegrity.spine`` n = 3, m = 7, radius 50 mm, layers 60 mm apart, form-found with
  ``formfinding.adaptive_force_density`` at 1 N), its members and supports
  (``goals.from_structure``) plus the sensor's weight, :data:`TIP_LOAD` newtons down (-z) shared by
  the end plate's three nodes, at a medium stiffness state (20 mm of pretension, travel +-60 mm).
  The load matters: without one only the ratio of cable to tendon EA shapes an equilibrium reached
  by imposed tendon lengths (:mod:`flowgraph_nodes.calibrate.model`), and with 500 N tendons that
  ratio is hardly seen; the weight's sag is what shows the rubber's stiffness.
* **The run** (:func:`calibration_commands`): the motors zeroed at the stiffness state, then a
  calibration routine: three common pulls (0, 10 and 20 mm: stiffer states) and at each, bends in 8
  directions of 7.5 and 15 mm (the direction set turned by 15 degrees per level), planned as tendon
  lengths and sent as whole steps through the *nominal* winder (10 mm drum, 200 x 16 steps per turn):
  ``steps = round(dL / (2 pi 0.01 / 3200))``.  48 rows, one a second.
* **The truth** (:data:`TRUTH`): what the robot really has, unlike the nominal model: a 2.5 % larger
  drum, 1.5 mm more pretension, routing offsets of +0.8, -0.5 (and so -0.3) mm, cables 15 % softer.
  The poses are the forward model's at these values (the tendon EA is the nominal 500 N).
* **The measurement** (:data:`NOISE`): Gaussian noise of 0.2 mm on each coordinate of the end
  effector and 0.1 degree on yaw and pitch, seed 0; the file keeps 9 significant digits.
"""
from __future__ import annotations

import argparse
import math
import sys
from typing import Any, Mapping, Sequence

import numpy as np

from ..robot.equilibrium import equilibrate
from ..robot.model import TendonRobot
from ..solver import Load, from_structure
from ..structure.formfinding import adaptive_force_density
from ..structure.model import Structure
from ..structure.tensegrity import spine
from .log import CalibrationLog, write_log
from .model import ForwardModel

__all__ = ["TRUTH", "NOISE", "TIP_LOAD", "NOMINAL_PRETENSION", "paper_structure", "nominal_robot",
           "calibration_commands", "synthetic_log", "main"]

#: the parameters the synthetic log was made with (SI)
TRUTH = {"winder_radius": 0.01025, "pretension": 0.0215, "offset1": 0.0008, "offset2": -0.0005, "cable_EA": 3.0}
#: the measurement noise: sigma of each position coordinate (m) and of yaw and pitch (deg)
NOISE = {"position": 0.0002, "angle": 0.1}
#: the sensor's weight on the end plate (N, along -z)
TIP_LOAD = 0.1
#: the stiffness state the log was recorded at (m)
NOMINAL_PRETENSION = 0.02
DEFAULT_PATH = "graphs/data/calibrate_log.csv"


def paper_structure(layers: int = 7) -> Structure:
    """The spine of graphs/stiffness_states.yaml, form-found (``layers`` fewer for fast tests)."""
    return adaptive_force_density(spine(3, layers, radius=0.05, layer_height=0.06), prestress=1.0).structure


def nominal_robot(structure: Structure | None = None, *, pretension: float = NOMINAL_PRETENSION,
                  tip_load: float = TIP_LOAD, travel: Sequence[float] = (-0.06, 0.06)) -> TendonRobot:
    """The robot the calibration starts from: the structure's goals plus ``tip_load`` N down on the end
    plate, at ``pretension``; with its neutral equilibrium."""
    st = structure if structure is not None else paper_structure()
    probe = TendonRobot.build(st)
    ep = probe.end_plate
    goals = list(from_structure(st, {}, math.nan, math.inf)["goals"])
    if tip_load:
        goals.append(Load(ep, [[0.0, 0.0, -tip_load / len(ep)]] * len(ep)))
    return equilibrate(TendonRobot.build(st, goals, pretension=pretension, travel=tuple(travel)))


def calibration_commands(robot: TendonRobot, *, levels: Sequence[float] = (0.0, 0.01, 0.02),
                         magnitudes: Sequence[float] = (0.0075, 0.015), directions: int = 8,
                         winder_radius: float = 0.01, steps_per_turn: int = 3200) -> np.ndarray:
    """(rows, t) whole motor steps of the calibration routine (module docstring), planned with the nominal drum."""
    sig = robot.anchors[0]
    res = 2 * math.pi * winder_radius / steps_per_turn
    rows = []
    for k, level in enumerate(levels):
        for j in range(directions):
            psi = 2 * math.pi * j / directions + math.radians(15.0) * k
            for m in magnitudes:
                rows.append(-level - m * np.cos(psi - sig))
    return np.rint(np.array(rows) / res)


def synthetic_log(robot: TendonRobot, steps: np.ndarray, *, truth: Mapping[str, float] = TRUTH,
                  noise: Mapping[str, float] = NOISE, seed: int = 0, winder_radius: float = 0.01,
                  steps_per_turn: int = 3200, path: str = "synthetic") -> tuple[CalibrationLog, np.ndarray]:
    """(the log, the true poses (m, 5: m and deg)): the forward model at ``truth``, plus Gaussian noise."""
    model = ForwardModel(robot, steps, kind="steps", steps_per_turn=steps_per_turn, winder_radius=winder_radius)
    poses = model.poses(truth)
    bad = model.unconverged(truth)
    if bad:
        raise RuntimeError(f"the true equilibria of rows {bad[:5]} did not converge")
    true = np.column_stack([poses[:, :3], np.degrees(poses[:, 3:])])
    rng = np.random.default_rng(seed)
    positions = true[:, :3] + rng.normal(0.0, noise["position"], (len(steps), 3))
    angles = true[:, 3:] + rng.normal(0.0, noise["angle"], (len(steps), 2))
    log = CalibrationLog(path=path, kind="steps", commands=np.asarray(steps, float), angles=angles,
                         positions=positions, time=np.arange(len(steps), dtype=float))
    return log, true


def main(argv: Sequence[str] | None = None) -> int:
    """Write the synthetic log (module docstring)."""
    ap = argparse.ArgumentParser(prog="python -m flowgraph_nodes.calibrate.synthetic",
                                 description="Rewrite the synthetic calibration log (graphs/data/calibrate_log.csv).")
    ap.add_argument("--out", default=DEFAULT_PATH, help=f"file to write (default: {DEFAULT_PATH})")
    ap.add_argument("--seed", type=int, default=0, help="noise seed (default: 0)")
    args = ap.parse_args(argv)
    robot = nominal_robot()
    steps = calibration_commands(robot)
    log, _ = synthetic_log(robot, steps, seed=args.seed)
    out = write_log(args.out, log.commands, kind="steps", angles=log.angles, positions=log.positions, time=log.time)
    truth = ", ".join(f"{k} {v:g}" for k, v in TRUTH.items())
    print(f"wrote {out}: {log.rows} rows; truth {truth}; noise {NOISE['position'] * 1e3:g} mm, "
          f"{NOISE['angle']:g} deg (seed {args.seed})")
    return 0


def _entry() -> Any:          # pragma: no cover - the module's command line
    sys.exit(main())


if __name__ == "__main__":    # pragma: no cover
    _entry()
