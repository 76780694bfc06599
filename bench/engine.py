"""Engine benchmark: scheduler overhead on a chain of core.expression nodes.

Run:  python bench/engine.py            (about 10 s; add --quick for a short run)

Measured in the same run, so the ratios hold on a noisy shared machine:

* baseline: a plain Python loop of 100 float additions;
* a full evaluation of a 100-node ``core.expression`` chain (every node expired);
* a re-evaluation after changing the head value (``g.set`` + ``g.solve``), the
  reactive case the engine is built for.  Target: at most 25 microseconds;
* the same re-evaluation on a chain of a one-line pure node (``x + 1.0``): with next to no
  compute, what is left is the scheduler's own cost per node;
* a 100,000-node chain: load, first solve and a head-change re-solve (no
  recursion anywhere, so it must simply work).

Each figure is the best of several repeats (the least disturbed by other load).
"""
from __future__ import annotations

import argparse
import sys
import time
import timeit

import flowgraph

TARGET_US = 25.0


@flowgraph.node("bench.inc")
def inc(x: float = 0.0) -> float:
    """x + 1: a node whose compute costs next to nothing."""
    return x + 1.0


def chain_spec(n: int, node_type: str = "core.expression") -> dict:
    nodes = {"head": {"type": "core.value", "params": {"value": 0.0}}}
    prev = "head.value"
    for i in range(n):
        entry = {"type": node_type, "in": {"x": prev}}
        if node_type == "core.expression":
            entry["params"] = {"expr": "x + 1"}
        nodes[f"n{i}"] = entry
        prev = f"n{i}.result"
    return {"flowgraph": 1, "name": f"chain{n}", "nodes": nodes, "outputs": {"tail": prev}}


def best(fn, number: int, repeat: int) -> float:
    """Best time per call in seconds."""
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number


def plain_loop() -> float:
    x = 0.0
    for _ in range(100):
        x = x + 1.0
    return x


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats")
    args = ap.parse_args(argv)
    number, repeat = (2000, 5) if args.quick else (10000, 9)

    base = best(plain_loop, number, repeat)

    g = flowgraph.load(chain_spec(100))
    g.solve()
    assert g.get("n99.result") == 100.0
    sched = g.scheduler

    def full() -> None:
        sched.expire_all()
        g.solve()
    t_full = best(full, number, repeat)

    state = {"v": 0.0}

    def head_change() -> None:
        state["v"] += 1.0
        g.set("head.value", state["v"])
        g.solve()
    t_change = best(head_change, number, repeat)
    assert g.get("n99.result") == state["v"] + 100.0, "chain result wrong"

    def unchanged() -> None:
        g.set("head.value", state["v"])   # same value: nothing expires
        g.solve()
    t_same = best(unchanged, number, repeat)

    registry = flowgraph.Registry.default()
    registry.add(inc, "bench/engine.py")
    pure = flowgraph.load(chain_spec(100, "bench.inc"), registry)
    pure.solve()

    def pure_change() -> None:
        state["v"] += 1.0
        pure.set("head.value", state["v"])
        pure.solve()
    t_pure = best(pure_change, number, repeat)
    assert pure.get("n99.result") == state["v"] + 100.0, "pure chain result wrong"

    print(f"{'case':58s} {'per eval':>12s} {'x plain loop':>13s}")
    rows = [
        ("plain Python loop, 100 additions (baseline)", base),
        ("100-node core.expression chain, full evaluation", t_full),
        ("100-node chain, re-evaluation after a head change", t_change),
        ("100-node chain, set to the same value (nothing expires)", t_same),
        ("100-node chain of a pure x + 1 node, after a head change", t_pure),
    ]
    for label, t in rows:
        print(f"{label:58s} {t * 1e6:10.2f} us {t / base:12.1f}x")
    verdict = "meets" if t_change * 1e6 <= TARGET_US else "MISSES"
    print(f"head-change re-evaluation {t_change * 1e6:.2f} us {verdict} the target of <= {TARGET_US:.0f} us "
          f"({t_change / 100 * 1e9:.0f} ns per node)")
    print(f"scheduler cost per node (pure chain): {t_pure / 100 * 1e9:.0f} ns")

    n = 100_000
    t0 = time.perf_counter()
    big = flowgraph.load(chain_spec(n))
    t1 = time.perf_counter()
    big.solve()
    t2 = time.perf_counter()
    big.set("head.value", 1.0)
    big.solve()
    t3 = time.perf_counter()
    ok = big.get(f"n{n - 1}.result") == n + 1.0
    print(f"{n:,}-node chain: load {t1 - t0:.2f} s, first solve {(t2 - t1) * 1e3:.1f} ms, "
          f"head-change re-solve {(t3 - t2) * 1e3:.1f} ms, result {'correct' if ok else 'WRONG'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
