"""Kinematics benchmark: simulated IK (the static solver in the loop) at live-loop rate.

Run:  python bench/kinematics.py          (about a minute; --quick for fewer targets)

The n = 3, m = 3 spine of the paper (form-found, pretension 5 mm).  The end
plate follows a target moving as the live loop would move it, at the step sizes the loops use:

* a cone of 12 deg tilt swept once around the axis in 100 targets (about 0.75 deg apart: a
  2 s sweep at 50 Hz);
* ``graphs/live_strain.yaml``'s sweep: a cone of 15 deg in 2 s at 25 Hz, 50 targets about
  1.9 deg apart (orientations only);

each solved warm-started from the previous tick's solution: once as positions of the end plate's
centre (every one reached to 10 um), once as orientations (yaw, pitch; reached to 0.05 deg, the
state's mean tendon command held).  Beside the orientation sweeps, ``kinematics.realtime_ik``'s
answer for the same targets: the IK table's query time and its pose error (by forward physics).

Measured in the same run (the kernels compiled first; BLAS on one thread during each
IK call, as the library scopes it itself; each figure the median over the targets,
best of 3 sweeps):

* **ours**: analytic Jacobian (implicit function theorem) and the
  predictor-corrector warm start of the equilibria;
* **baseline A**: the same, with a finite-difference Jacobian (one more
  equilibrium solve per tendon per iteration), what a black-box IK around a
  physics solver does;
* **baseline B**: ours, but every target solved cold (a new solver, starting
  from the robot's neutral equilibrium as every solver of a robot from
  ``kinematics.robot`` does), what a stateless IK call costs.

Target: one warm-started target within 20 ms (so the live loop can run it every
tick at 50 Hz).
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from flowgraph_nodes.robot.equilibrium import RobotSolver, equilibrate  # noqa: E402
from flowgraph_nodes.robot.ik import inverse  # noqa: E402
from flowgraph_nodes.robot.model import TendonRobot  # noqa: E402
from flowgraph_nodes.structure.formfinding import adaptive_force_density  # noqa: E402
from flowgraph_nodes.structure.tensegrity import spine  # noqa: E402

TARGET_MS = 20.0
TOL = 1e-5
ANGLE_TOL = math.radians(0.05)


def targets(robot: TendonRobot, count: int, tilt: float = 12.0) -> np.ndarray:
    """End-plate positions on the tilt cone: made by forward solves, so each is known reachable."""
    s = RobotSolver(robot)
    out = []
    for k in range(count):
        psi = 2 * math.pi * k / count
        r = inverse(s, angles=[math.radians(tilt) * math.cos(psi), math.radians(tilt) * math.sin(psi)],
                    angle_tolerance=1e-6)
        out.append(r.state.pose.position)
    return np.array(out)


def sweep(robot: TendonRobot, pts: np.ndarray, *, jacobian: str = "analytic", cold: bool = False,
          angles: bool = False) -> tuple[np.ndarray, int]:
    """Per-target times (s) and the equilibrium solves used (targets: positions, or (alpha, beta))."""
    def ik(solver: RobotSolver, p: np.ndarray, last: np.ndarray | None):
        if angles:
            return inverse(solver, angles=p, start=last, angle_tolerance=ANGLE_TOL, jacobian=jacobian)
        return inverse(solver, position=p, start=last, position_tolerance=TOL, jacobian=jacobian)

    solver = RobotSolver(robot)
    ik(solver, pts[0], None)                                          # start on the path
    times, solves, last = [], 0, None
    for p in pts:
        if cold:
            solver = RobotSolver(robot)
            last = None
        t0 = time.perf_counter()
        r = ik(solver, p, last)
        times.append(time.perf_counter() - t0)
        if not r.reachable:
            raise SystemExit(f"target {p} not reached: {r.message}")
        solves += r.solves
        last = r.dL
    return np.array(times), solves


def realtime(robot: TendonRobot, cone: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """kinematics.realtime_ik's table for the same targets: per-target query times (s), pose errors (deg)."""
    from flowgraph_nodes.robot.surrogate import SurrogateSettings, load_or_build

    table, _ = load_or_build(robot, SurrogateSettings(max_tilt=20.0))
    solver = RobotSolver(robot)
    times, errors = [], []
    for a, b in np.degrees(cone):
        t0 = time.perf_counter()
        dL, _, _ = table.command(a, b)
        times.append(time.perf_counter() - t0)
        q = solver.solve(dL).pose
        errors.append(math.degrees(math.hypot(q.alpha - math.radians(a), q.beta - math.radians(b))))
    return np.array(times), np.array(errors)


def best_of(runs: int, fn, *args, **kw) -> tuple[np.ndarray, int]:
    best = None
    for _ in range(runs):
        t, s = fn(*args, **kw)
        if best is None or np.median(t) < np.median(best[0]):
            best = (t, s)
    return best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="25 targets, one repeat")
    a = ap.parse_args(argv)
    count, runs = (25, 1) if a.quick else (100, 3)
    structure = adaptive_force_density(spine(3, 3), prestress=1.0).structure
    robot = equilibrate(TendonRobot.build(structure, pretension=0.005, travel=(-0.03, 0.03)))   # as kinematics.robot
    pts = targets(robot, count)

    def cone_of(tilt: float, n: int) -> np.ndarray:
        psi = 2 * np.pi * np.arange(n) / n
        return np.radians(tilt) * np.column_stack([np.cos(psi), np.sin(psi)])
    strain_count = 50 if not a.quick else 13        # live_strain: 2 s around at 25 Hz
    sweep(robot, pts[:3])                                            # compile and warm up
    ms = lambda t: 1e3 * float(np.median(t))  # noqa: E731
    ok = True
    for title, targets_, kw in (
            (f"{count} position targets (end plate centre) on a 12 deg cone, "
             f"{12 * 2 * math.pi / count:.2f} deg apart", pts, {}),
            (f"{count} orientation targets (yaw, pitch; the state's mean command held) on a 12 deg cone, "
             f"{12 * 2 * math.pi / count:.2f} deg apart", cone_of(12, count), {"angles": True}),
            (f"live_strain's sweep: {strain_count} orientation targets on a 15 deg cone, "
             f"{15 * 2 * math.pi / strain_count:.2f} deg apart", cone_of(15, strain_count), {"angles": True})):
        ours, s_ours = best_of(runs, sweep, robot, targets_, **kw)
        fd, s_fd = best_of(runs, sweep, robot, targets_, jacobian="finite_difference", **kw)
        cold, s_cold = best_of(1, sweep, robot, targets_, cold=True, **kw)
        print(f"simulated IK, n = 3 spine, {title}")
        print(f"  {'':<34} {'median ms':>10} {'p95 ms':>8} {'max ms':>8} {'solves/target':>14} {'vs ours':>8}")
        for label, t, s in (("ours (analytic J, warm)", ours, s_ours), ("A: finite-difference J, warm", fd, s_fd),
                            ("B: analytic J, cold", cold, s_cold)):
            print(f"  {label:<34} {ms(t):>10.2f} {1e3 * np.percentile(t, 95):>8.2f} {1e3 * t.max():>8.2f} "
                  f"{s / count:>14.1f} {ms(t) / ms(ours):>7.1f}x")
        if kw.get("angles"):
            t_rt, err = realtime(robot, targets_)
            print(f"  {'realtime_ik (IK table, no solve)':<34} {ms(t_rt):>10.2f} {1e3 * np.percentile(t_rt, 95):>8.2f} "
                  f"{1e3 * t_rt.max():>8.2f} {0:>14.1f} {ms(t_rt) / ms(ours):>7.3f}x   pose error max "
                  f"{err.max():.2f} deg, median {np.median(err):.2f} deg")
        passed = ms(ours) <= TARGET_MS
        ok &= passed
        print(f"  one warm-started target: median {ms(ours):.2f} ms (target <= {TARGET_MS:.0f} ms): "
              f"{'PASS' if passed else 'FAIL'}\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
