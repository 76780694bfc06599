"""Inner-sweep benchmark: one 200-point strain sweep, serial, on worker processes and on dask.

Run:  python bench/sweep.py            (5 to 20 rounds, until converged: one to three minutes on 2 cores)
      python bench/sweep.py --quick    (a 100-point sweep, 3 to 12 rounds)

The sweep is ``analysis.strain_sweep``'s (:func:`flowgraph_nodes.robot.analysis.strain_sweep`): the
paper's spine (n = 3, m = 3, 5 mm pretension), a 20 x 10 grid of (alpha, beta) over +-20 deg, each
configuration reached by the simulated IK warm-started from its neighbour.  Contenders, in one run:

* ``serial``: the whole serpentine path in this process (the baseline; ``executor: serial``);
* ``processes``: the path in guided chunks (:mod:`flowgraph_nodes.robot.chunks`) on a ``processes``
  executor with a worker per core;
* ``dask``: the same chunks on a 2-worker dask ``LocalCluster`` (skipped, and reported, without dask).

Every contender runs the same number of rounds, interleaved (serial, processes, dask, serial, ...) so
that a noisy neighbour hurts all alike; each run starts from a fresh solver.  The executors are started
and warmed (one untimed sweep: the workers spawned, the modules imported) before timing; their start-up
is reported apart.

Estimates and convergence.  On a shared VM the noise only ever slows a run (another tenant's steal, a
busy neighbour), and by a lot: the same serial sweep took 1.95 to 3.99 s of CPU time in one process.
So each contender is estimated by its fastest run, and the run goes on, round after round (at least
``--repeats``, at most ``--max-rounds``), until every contender's two fastest runs agree within 3 %:
its best time has been reproduced, so it is not a lucky outlier.  The speed-up is serial / processes of
those best times, the dask overhead per point (dask - processes) / points; the medians and the medians
of the per-round ratios are printed beside them.  Targets: processes at least 1.7x faster than serial
on a 2-core machine, and a dask overhead of at most 5 ms per point.  Exits 1 when one is missed, when
the run did not converge, or when a parallel result disagrees with the serial one beyond the IK's
tolerance.
"""
from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

SPEEDUP_TARGET = 1.7
DASK_OVERHEAD_TARGET = 5e-3           # s per point
TOL = math.radians(0.1)
CONVERGED = 0.03                      # a contender's two fastest runs within this of each other


def build_robot():
    from flowgraph_nodes.robot.equilibrium import equilibrate
    from flowgraph_nodes.robot.model import TendonRobot
    from flowgraph_nodes.structure.formfinding import adaptive_force_density
    from flowgraph_nodes.structure.tensegrity import spine

    st = adaptive_force_density(spine(3, 3), prestress=1.0).structure
    return equilibrate(TendonRobot.build(st, pretension=0.005, travel=(-0.05, 0.05)))


def sweep(robot, alpha, beta, executor):
    from flowgraph_nodes.robot.analysis import strain_sweep
    from flowgraph_nodes.robot.equilibrium import RobotSolver

    t0 = time.perf_counter()
    res = strain_sweep(RobotSolver(robot), alpha, beta, members="groups", angle_tolerance=TOL, executor=executor)
    return time.perf_counter() - t0, res


def agree(res, ref) -> str:
    """'' when a chunked result agrees with the serial one to the IK's tolerance, else what differs."""
    scale = max(float(np.abs(ref.strains).max()), 1e-300)
    d = float(np.abs(res.strains - ref.strains).max()) / scale
    if not np.array_equal(res.reachable, ref.reachable):
        return "reachability differs"
    if d > 1e-2:
        return f"strains differ by {d:.2g} of their range"
    return ""


def unconverged(times: dict[str, list[float]]) -> list[str]:
    """The contenders whose two fastest runs differ by more than CONVERGED (or that have fewer than two)."""
    out = []
    for name, v in times.items():
        if len(v) < 2:
            out.append(name)
            continue
        a, b = sorted(v)[:2]
        if b > a * (1 + CONVERGED):
            out.append(name)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="a 100-point sweep, 3 to 12 rounds")
    ap.add_argument("--repeats", type=int, default=None, help="rounds at least (default 5; quick 3)")
    ap.add_argument("--max-rounds", type=int, default=None, help="rounds at most (default 4 x --repeats)")
    args = ap.parse_args(argv)
    from flowgraph.executors import default_workers, get_executor

    na, nb = (10, 10) if args.quick else (20, 10)
    repeats = args.repeats or (3 if args.quick else 5)
    max_rounds = max(repeats, args.max_rounds or 4 * repeats)
    alpha, beta = np.linspace(-20.0, 20.0, na), np.linspace(-20.0, 20.0, nb)
    points = na * nb
    robot = build_robot()
    cores = default_workers()
    print(f"strain sweep: {points} points (spine n=3 m=3, IK to each (alpha, beta)), {repeats} to {max_rounds} "
          f"rounds, {cores} cores")

    contenders: dict[str, object] = {"serial": None}
    startup: dict[str, float] = {}
    t0 = time.perf_counter()
    contenders["processes"] = get_executor(f"processes:{cores}")
    startup["processes"] = time.perf_counter() - t0
    try:
        import dask.distributed  # noqa: F401
        t0 = time.perf_counter()
        contenders["dask"] = get_executor("dask:2")
        startup["dask"] = time.perf_counter() - t0
    except ImportError:
        print("dask: not installed (pip install 'flowgraph[dask]'): skipped")

    failures: list[str] = []
    times: dict[str, list[float]] = {k: [] for k in contenders}
    try:
        # warm-up, untimed: the workers spawned and initialised, this process's kernels loaded
        ref = None
        for name, ex in contenders.items():
            t0 = time.perf_counter()
            _, res = sweep(robot, alpha, beta, ex)
            if name == "serial":
                ref = res
            else:
                startup[name] += time.perf_counter() - t0
                why = agree(res, ref)
                if why:
                    failures.append(f"{name}: {why}")
        rounds = 0
        while rounds < max_rounds:
            for name, ex in contenders.items():
                dt, _ = sweep(robot, alpha, beta, ex)
                times[name].append(dt)
            rounds += 1
            if rounds >= repeats and not unconverged(times):
                break
    finally:
        for ex in contenders.values():
            if ex is not None:
                ex.close()

    med = {k: statistics.median(v) for k, v in times.items()}
    best = {k: min(v) for k, v in times.items()}
    print(f"\n{rounds} rounds\n{'contender':<12} {'best s':>8} {'2nd s':>8} {'median s':>9} {'max s':>8} "
          f"{'ms/point':>9} {'speed-up':>9} {'start-up s':>10}")
    for name, v in times.items():
        up = f"{startup[name]:.2f}" if name in startup else "-"
        print(f"{name:<12} {best[name]:>8.3f} {sorted(v)[1]:>8.3f} {med[name]:>9.3f} {max(v):>8.3f} "
              f"{best[name] / points * 1e3:>9.2f} {best['serial'] / best[name]:>8.2f}x {up:>10}")
    print("(best: the fastest run; speed-up and ms/point from it.  start-up: creating the executor plus its first, "
          "untimed sweep, which spawns and initialises the workers)")
    loose = unconverged(times)
    if loose:
        failures.append("not converged in {} rounds: {}".format(rounds, ", ".join(loose)))
        print(f"NOT converged: {', '.join(loose)} (their two fastest runs differ by more than "
              f"{CONVERGED:.0%}); the machine is too busy to judge the targets")
    else:
        print(f"converged: every contender's two fastest runs within {CONVERGED:.0%} of each other")

    speedup = best["serial"] / best["processes"]
    per_round = statistics.median(s / p for s, p in zip(times["serial"], times["processes"]))
    print(f"for comparison: medians {med['serial'] / med['processes']:.2f}x, median of the per-round ratios "
          f"{per_round:.2f}x")
    ok = speedup >= SPEEDUP_TARGET
    print(f"processes speed-up: {speedup:.2f}x on {cores} workers (target >= {SPEEDUP_TARGET}x): "
          f"{'met' if ok else 'MISSED'}")
    if not ok:
        failures.append(f"processes speed-up {speedup:.2f}x < {SPEEDUP_TARGET}x")
    if "dask" in best:
        over = (best["dask"] - best["processes"]) / points
        ok = over <= DASK_OVERHEAD_TARGET
        print(f"dask overhead per point: {over * 1e3:+.2f} ms (best dask - best processes, over {points} points; "
              f"target <= {DASK_OVERHEAD_TARGET * 1e3:g} ms): {'met' if ok else 'MISSED'}")
        if not ok:
            failures.append(f"dask overhead {over * 1e3:.2f} ms/point > {DASK_OVERHEAD_TARGET * 1e3:g} ms")
    if failures:
        print("\nFAILED: " + "; ".join(failures))
        return 1
    print("\nall targets met")
    return 0


if __name__ == "__main__":
    sys.exit(main())
