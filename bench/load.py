"""Load benchmark: big generated graph files through flowgraph, against libyaml's own full load.

Run:  python bench/load.py            (about 3 minutes; --quick: the 10,000-node files only)

Files (generated here, in a temporary folder): a chain (each core.expression node takes the
previous one's result) and a fan-out (one value feeding every node) of 10,000 and 100,000 nodes,
written as a generator would, one flow mapping a line.

Contenders, each in a fresh process, the best of the same number of repeats:

* **baseline**: ``yaml.load(text, Loader=yaml.CSafeLoader)``, libyaml's full load of the same
  text (its composer keeps line and column marks on every node; ours keeps none, and composes
  them again only when an error needs a place);
* **flowgraph**: ``import flowgraph``, ``flowgraph.load(path)`` (parse, check against the schema,
  resolve every node and wire, build the scheduler) and the first ``solve()``.

Printed: seconds, the ratio to the baseline (target: at most 1.5x), and each process's peak
memory (target: under 500 MB at 100,000 nodes).
"""
from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = r"""
import json, resource, sys, time
which, path = sys.argv[1], sys.argv[2]
text = open(path, encoding="utf-8").read()
t0 = time.perf_counter()
if which == "libyaml":
    import yaml
    yaml.load(text, Loader=yaml.CSafeLoader)
else:
    import flowgraph
    g = flowgraph.load(path)
    g.solve()
seconds = time.perf_counter() - t0
print(json.dumps({"seconds": seconds, "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def chain(n: int) -> str:
    lines = ["flowgraph: 1", "nodes:", "  n0: {type: core.value, params: {value: 1.0}}"]
    lines += [f"  n{i}: {{type: core.expression, params: {{expr: \"x + 1\"}}, in: {{x: n{i - 1}.{'value' if i == 1 else 'result'}}}}}"
              for i in range(1, n)]
    return "\n".join(lines) + "\n"


def fan_out(n: int) -> str:
    lines = ["flowgraph: 1", "nodes:", "  src: {type: core.value, params: {value: 2.0}}"]
    lines += [f"  n{i}: {{type: core.expression, params: {{expr: \"x * {i}\"}}, in: {{x: src.value}}}}" for i in range(1, n)]
    return "\n".join(lines) + "\n"


def measure(which: str, path: Path, repeats: int) -> tuple[float, float]:
    best, peak = math.inf, 0.0
    for _ in range(repeats):
        out = subprocess.run([sys.executable, "-c", CHILD, which, str(path)], capture_output=True, text=True, check=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        best = min(best, r["seconds"])
        peak = max(peak, r["peak_mb"])
    return best, peak


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="only the 10,000-node files")
    ap.add_argument("--repeats", type=int, default=3, help="runs of every contender (the same for all)")
    args = ap.parse_args(argv)
    sizes = (10_000,) if args.quick else (10_000, 100_000)
    print(f"best of {args.repeats} fresh processes for every contender; targets: <= 1.5x libyaml, "
          f"< 500 MB at 100,000 nodes\n")
    print(f"{'file':28s} {'libyaml load':>13s} {'flowgraph':>10s} {'ratio':>7s} {'peak MB (libyaml / ours)':>26s}")
    misses = 0
    with tempfile.TemporaryDirectory() as tmp:
        for n in sizes:
            for name, make in (("chain", chain), ("fan-out", fan_out)):
                path = Path(tmp) / f"{name}_{n}.yaml"
                path.write_text(make(n))
                t_base, m_base = measure("libyaml", path, args.repeats)
                t_ours, m_ours = measure("flowgraph", path, args.repeats)
                ratio = t_ours / t_base
                ok = ratio <= 1.5 and (n < 100_000 or m_ours < 500)
                misses += not ok
                print(f"{name + ', ' + format(n, ',') + ' nodes':28s} {t_base:11.2f} s {t_ours:8.2f} s {ratio:6.2f}x "
                      f"{m_base:11.0f} / {m_ours:6.0f}   {'PASS' if ok else 'MISS'}", flush=True)
    print(f"\n{'all within target' if not misses else f'{misses} figure(s) miss their target'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
