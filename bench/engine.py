"""Engine benchmark: the scheduler's cost on general graph shapes, against plain Python loops.

Run:  python bench/engine.py            (about 1 minute; --quick for a short run)

Every shape is a graph of ``core.expression`` nodes (formulas, as users write them) and is
measured two ways in the same run, with the same number of repeats:

* **flowgraph**: change the source value (``g.set`` + ``g.solve``): the reactive case the engine
  is built for, where every node downstream of the source expires and runs once;
* **plain loop**: a plain Python loop doing the same arithmetic over the same values, written as
  one would without an engine (the chain as ``x = x + 1``; the lattice and the DAG as loops over
  index lists into a list of values).  The target is against this one;
* **call loop**: a loop calling every node's own compiled formula in topological order, on a list
  of values, with no expiry, comparison or status: what is left of flowgraph's time beyond it is
  the scheduler's own cost, and the call loop's ratio to the plain loop is the floor any
  engine that calls a function per node starts from.

Shapes:

* **one-input chain**: 100 nodes ``x + 1``, each reading the one before;
* **two-input chain**: 100 nodes ``x + c``, ``c`` a constant input;
* **diamond lattice**: 10 layers of 10 nodes, each ``(a + b) * 0.5`` of two neighbours in the
  layer above (fan-out 2 and fan-in 2 everywhere);
* **random DAG**: 1,000 nodes, each reading one to three random earlier nodes
  (``x * 0.5 + 1``, ``(a + b) * 0.5``, ``(a + b + c) / 3``); a fixed seed.

Each contender's figure is the best of the same number of repeats; the spread of the three
best repeats is printed beside it to show that the figure has converged.  Every result is
checked against the plain loop's, so a fast wrong answer cannot pass.  Target: at most 10x the
plain loop on every shape.  Last, a 100,000-node chain: load, first solve and a head-change
re-solve (no recursion anywhere, so it must simply work).
"""
from __future__ import annotations

import argparse
import random
import sys
import time
import timeit
from typing import Callable

import flowgraph

TARGET_RATIO = 10.0


# -- the shapes, as graph specs and as plain loops --------------------------------------------

def one_input_chain(n: int = 100) -> tuple[dict, Callable[[float], float], str]:
    nodes = {"src": {"type": "core.value", "params": {"value": 0.0}}}
    prev = "src.value"
    for i in range(n):
        nodes[f"n{i}"] = {"type": "core.expression", "params": {"expr": "x + 1"}, "in": {"x": prev}}
        prev = f"n{i}.result"

    def plain(x: float) -> float:
        for _ in range(n):
            x = x + 1
        return x
    return {"flowgraph": 1, "nodes": nodes}, plain, f"n{n - 1}.result"


def two_input_chain(n: int = 100) -> tuple[dict, Callable[[float], float], str]:
    nodes = {"src": {"type": "core.value", "params": {"value": 0.0}}}
    prev = "src.value"
    for i in range(n):
        nodes[f"n{i}"] = {"type": "core.expression", "params": {"expr": "x + c", "c": 0.5}, "in": {"x": prev}}
        prev = f"n{i}.result"

    def plain(x: float) -> float:
        c = 0.5
        for _ in range(n):
            x = x + c
        return x
    return {"flowgraph": 1, "nodes": nodes}, plain, f"n{n - 1}.result"


def diamond_lattice(layers: int = 10, width: int = 10) -> tuple[dict, Callable[[float], float], str]:
    nodes = {"src": {"type": "core.value", "params": {"value": 0.0}}}
    above = ["src.value"] * width
    for k in range(layers):
        row = []
        for j in range(width):
            nid = f"l{k}_{j}"
            nodes[nid] = {"type": "core.expression", "params": {"expr": "(a + b) * 0.5"},
                          "in": {"a": above[j], "b": above[(j + 1) % width]}}
            row.append(f"{nid}.result")
        above = row
    pairs = [(j, (j + 1) % width) for j in range(width)]

    def plain(x: float) -> float:
        v = [x] * width
        for _ in range(layers):
            v = [(v[a] + v[b]) * 0.5 for a, b in pairs]
        return v[-1]
    return {"flowgraph": 1, "nodes": nodes}, plain, above[-1]


def random_dag(n: int = 1000, seed: int = 12) -> tuple[dict, Callable[[float], float], str]:
    rng = random.Random(seed)
    nodes = {"src": {"type": "core.value", "params": {"value": 0.0}}}
    names = ["src.value"]
    ops: list[tuple[int, ...]] = []   # (arity, parents...) over positions in `names`
    formulas = {1: ("x * 0.5 + 1", "x"), 2: ("(a + b) * 0.5", "ab"), 3: ("(a + b + c) / 3", "abc")}
    for i in range(n):
        arity = min(rng.randint(1, 3), len(names))
        parents = rng.sample(range(len(names)), arity)
        expr, variables = formulas[arity]
        nodes[f"d{i}"] = {"type": "core.expression", "params": {"expr": expr},
                          "in": {v: names[p] for v, p in zip(variables, parents)}}
        names.append(f"d{i}.result")
        ops.append((arity, *parents))

    def plain(x: float) -> float:
        v = [x]
        append = v.append
        for op in ops:
            arity = op[0]
            if arity == 1:
                append(v[op[1]] * 0.5 + 1)
            elif arity == 2:
                append((v[op[1]] + v[op[2]]) * 0.5)
            else:
                append((v[op[1]] + v[op[2]] + v[op[3]]) / 3)
        return v[-1]
    return {"flowgraph": 1, "nodes": nodes}, plain, names[-1]


SHAPES = {
    "one-input chain, 100 nodes": one_input_chain,
    "two-input chain, 100 nodes": two_input_chain,
    "diamond lattice, 10 x 10 nodes": diamond_lattice,
    "random DAG, 1,000 nodes": random_dag,
}


# -- measuring ---------------------------------------------------------------------------------

def timed(fn: Callable[[], object], number: int, repeat: int) -> tuple[float, float]:
    """Best time per call, and the spread of the three best repeats (converged when small)."""
    runs = sorted(t / number for t in timeit.repeat(fn, number=number, repeat=repeat))
    return runs[0], runs[min(2, len(runs) - 1)] / runs[0] - 1.0


def call_loop(g: flowgraph.Graph) -> Callable[[float], None]:
    """Every node's compute called in topological order over a list of values (the source first)."""
    sched = g.scheduler
    values = list(sched.values)
    src = sched.const_slot[("src", "value")]
    ops = []
    for i, rn in enumerate(sched.nodes):
        ins = tuple(sched.in_slot[i].values())
        if rn.id != "src":
            ops.append((sched.instances[i].compute, ins[0] if len(ins) == 1 else ins,
                        next(iter(sched.out_slot[i].values()))))
    src_out = next(iter(sched.out_slot[sched.position["src"]].values()))

    def run(x: float) -> None:
        v = values
        v[src] = v[src_out] = x
        for f, ins, o in ops:
            if type(ins) is int:
                v[o] = f(v[ins])
            elif len(ins) == 2:
                v[o] = f(v[ins[0]], v[ins[1]])
            else:
                v[o] = f(v[ins[0]], v[ins[1]], v[ins[2]])
    return run


def measure_shape(make: Callable[[], tuple[dict, Callable[[float], float], str]], number: int, repeat: int
                  ) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float], bool]:
    spec, plain, tail = make()
    g = flowgraph.load(spec)
    g.solve()
    calls = call_loop(g)
    state = {"v": 0.0}

    def engine() -> None:
        state["v"] += 1.0
        g.set("src.value", state["v"])
        g.solve()

    def loop() -> None:
        state["p"] = plain(state["v"])

    def call() -> None:
        calls(state["v"])

    # interleave the contenders' repeats, so all see the same machine load
    t_engine: list[float] = []
    t_loop: list[float] = []
    t_call: list[float] = []
    for _ in range(repeat):
        t_engine.append(timeit.timeit(engine, number=number) / number)
        t_loop.append(timeit.timeit(loop, number=number) / number)
        t_call.append(timeit.timeit(call, number=number) / number)
    ok = abs(g.get(tail) - plain(state["v"])) <= 1e-9 * max(1.0, abs(plain(state["v"])))

    def summary(runs: list[float]) -> tuple[float, float]:
        runs = sorted(runs)
        return runs[0], runs[min(2, len(runs) - 1)] / runs[0] - 1.0
    return summary(t_engine), summary(t_loop), summary(t_call), ok


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats")
    args = ap.parse_args(argv)
    repeat = 5 if args.quick else 15
    budget = 0.02 if args.quick else 0.05   # seconds per repeat, per contender

    print(f"best of {repeat} interleaved repeats per contender (spread: 3rd best / best - 1); "
          f"target <= {TARGET_RATIO:.0f}x the plain loop\n")
    print(f"{'shape':32s} {'flowgraph':>12s} {'spread':>7s} {'plain loop':>12s} {'spread':>7s} "
          f"{'ratio':>7s} {'per node':>9s}  {'call loop':>10s} {'ratio':>6s}")
    misses = 0
    for label, make in SHAPES.items():
        spec, _, _ = make()
        n_nodes = len(spec["nodes"]) - 1
        number = max(1, int(budget / (n_nodes * 1e-6)))   # about 1 us a node
        (te, se), (tl, sl), (tc, _), ok = measure_shape(make, number, repeat)
        ratio = te / tl
        good = ok and ratio <= TARGET_RATIO
        misses += not good
        print(f"{label:32s} {te * 1e6:9.1f} us {se:6.1%} {tl * 1e6:9.1f} us {sl:6.1%} {ratio:6.1f}x "
              f"{te / n_nodes * 1e9:6.0f} ns  {tc * 1e6:7.1f} us {tc / tl:5.1f}x  "
              f"{'PASS' if good else 'MISS'}{'' if ok else ' (WRONG RESULT)'}",
              flush=True)

    n = 100_000
    spec, _, tail = one_input_chain(n)
    t0 = time.perf_counter()
    big = flowgraph.load(spec)
    t1 = time.perf_counter()
    big.solve()
    t2 = time.perf_counter()
    big.set("src.value", 1.0)
    big.solve()
    t3 = time.perf_counter()
    ok = big.get(tail) == n + 1.0
    misses += not ok
    print(f"\n{n:,}-node chain: load {t1 - t0:.2f} s, first solve {(t2 - t1) * 1e3:.1f} ms, "
          f"head-change re-solve {(t3 - t2) * 1e3:.1f} ms, result {'correct' if ok else 'WRONG'}")
    print(f"\n{'every shape within target' if not misses else f'{misses} figure(s) miss their target'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
