"""Live-loop benchmark: do the live graphs hold their rate, idle and under load?

Run:  python bench/live.py            (about 12 minutes: ten runs of 60 s)
      python bench/live.py --quick    (15 s runs)
      python bench/live.py --device mock

Runs, each in a fresh process, against the emulated board (``sim``: the real firmware in simavr;
``--device`` picks another):

* ``graphs/live_track.yaml`` at its 50 Hz, idle and with a CPU hog on every core (started by
  this bench: one busy process per core); target: 50 Hz held, p99 tick under 20 ms;
* the same graph at 200 Hz, idle; target: 200 Hz held;
* ``graphs/live_strain.yaml`` at its 25 Hz, idle and loaded; target: 25 Hz held.

Beside each run, the same graph with the physics IK called inline in the tick
(``kinematics.simulated_ik`` in place of ``kinematics.realtime_ik``): the baseline, run for the same
time in the same conditions.

Each run reports its start-up (load, setup and the first tick: the robot's equilibrium, the IK
table from the disk cache), and then, over the ticks that end at least 2 s after the first one
(the warm-up: the physics worker starting), the achieved rate, the p50 / p99 / max tick time and the
slow ticks (a tick that ends past its deadline; the loop then restarts its schedule).  "Held" means
an achieved rate within 2 % of the target.  The IK tables are built (and cached) by one untimed
run of each graph first.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
GRAPHS = ROOT / "graphs"
WARMUP = 2.0

CHILD = r"""
import json, sys, time
import flowgraph
from flowgraph.loop import run_loop
path, rate, seconds, warmup = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
t0 = time.perf_counter()
g = flowgraph.load(path)
ends = []
stats = run_loop(g, ticks=max(1, int(round(seconds * rate))), rate=rate,
                 on_tick=lambda k: ends.append(time.perf_counter()))
g.close()
first = ends[0]
startup = first - t0
times = list(stats.tick_times)
keep = [i for i, e in enumerate(ends) if e >= first + warmup]
steady = sorted(times[i] for i in keep)
span = ends[keep[-1]] - ends[keep[0]] if len(keep) > 1 else 0.0
def pct(q):
    return steady[min(len(steady) - 1, round(q / 100 * (len(steady) - 1)))] if steady else float("nan")
late = 0
for a, b in zip(keep, keep[1:]):
    if ends[b] - ends[a] > 1.5 / rate:
        late += 1
problems = {nid: st.state for nid, st in g.problems.items() if st.state != "ok"}
print(json.dumps({"startup_s": startup, "rate": (len(keep) - 1) / span if span > 0 else 0.0,
                  "p50_ms": pct(50) * 1e3, "p99_ms": pct(99) * 1e3, "max_ms": steady[-1] * 1e3 if steady else 0,
                  "slow": stats.slow_ticks, "late_gaps": late, "ticks": len(keep), "problems": problems}))
"""


def variant(src: Path, dest: Path, device: str, physics_inline: bool) -> Path:
    """A copy of an example graph in ``dest``: its device set, and the IK swapped for the baseline."""
    text = src.read_text(encoding="utf-8")
    text, n = re.subn(r"device: mock", f"device: {device}", text)
    if physics_inline:
        text, n_ik = re.subn(r"type: kinematics\.realtime_ik", "type: kinematics.simulated_ik", text)
        text = re.sub(r"params: \{max_tilt: \d+\}", "params: {angle_tolerance: 0.05}", text)
        text = text.replace("ik.target_alpha", "ik.alpha").replace("ik.target_beta", "ik.beta")
        assert n_ik == 1, f"{src.name}: expected one kinematics.realtime_ik node"
    out = dest / (src.stem + ("_physics" if physics_inline else "") + ".yaml")
    out.write_text(text, encoding="utf-8")
    return out


def hog(cores: int) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(cores)]


def run(path: Path, rate: float, seconds: float) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, str(path), str(rate), str(seconds), str(WARMUP)],
                         capture_output=True, text=True, cwd=path.parent, timeout=seconds * 20 + 300)
    if out.returncode != 0:
        raise RuntimeError(f"{path.name}: exit {out.returncode}\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="15 s runs instead of 60 s")
    ap.add_argument("--device", default="sim", help="sim (default), mock, a port or a URL")
    args = ap.parse_args(argv)
    seconds = 15.0 if args.quick else 60.0
    cores = os.cpu_count() or 1
    cases = [("live_track", 50.0, False, 20.0), ("live_track", 50.0, True, 20.0),
             ("live_track", 200.0, False, None), ("live_strain", 25.0, False, None), ("live_strain", 25.0, True, None)]
    print(f"device {args.device}; {seconds:.0f} s a run, statistics after a {WARMUP:.0f} s warm-up; "
          f"loaded = {cores} busy processes (one per core)\n")
    header = (f"{'graph':12s} {'rate':>6s} {'load':>6s} {'IK':>9s} {'start-up':>9s} {'achieved':>9s} "
              f"{'p50 ms':>7s} {'p99 ms':>7s} {'max ms':>8s} {'slow':>5s}  verdict")
    misses = 0
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        (folder / "out").mkdir()
        files = {}
        for name in ("live_track", "live_strain"):
            for inline in (False, True):
                files[name, inline] = variant(GRAPHS / f"{name}.yaml", folder, args.device, inline)
            run(files[name, False], 50.0, 1.0)          # untimed: builds and caches the IK table
        print(header)
        for name, rate, loaded, p99_target in cases:
            rows = {}
            for inline in (False, True):
                hogs = hog(cores) if loaded else []
                try:
                    rows[inline] = run(files[name, inline], rate, seconds)
                finally:
                    for h in hogs:
                        h.kill()
                        h.wait()
            for inline in (False, True):
                r = rows[inline]
                held = r["rate"] >= 0.98 * rate
                good = held and (p99_target is None or r["p99_ms"] < p99_target) and not r["problems"]
                verdict = "" if inline else ("PASS" if good else "MISS")
                if not inline:
                    misses += not good
                note = f" problems {r['problems']}" if r["problems"] else ""
                print(f"{name:12s} {rate:5.0f}  {'loaded' if loaded else 'idle':>6s} "
                      f"{'physics' if inline else 'realtime':>9s} {r['startup_s']:7.2f} s {r['rate']:7.1f} Hz "
                      f"{r['p50_ms']:7.2f} {r['p99_ms']:7.2f} {r['max_ms']:8.1f} {r['slow']:5d}  {verdict}{note}",
                      flush=True)
    print(f"\ntargets: 50 Hz with p99 < 20 ms (live_track, idle and loaded), 200 Hz (live_track, idle), "
          f"25 Hz (live_strain); {'all met' if not misses else f'{misses} missed'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
