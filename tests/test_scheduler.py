"""The reactive scheduler: what runs, in which order, how often, and what happens on errors."""
from __future__ import annotations

import textwrap
from typing import Any

import numpy as np
import pytest

import flowgraph
from flowgraph import Input, Node, Output, Registry, node, warn

CALLS: list[str] = []


@node("t.count", outputs={"out": Output()})
def count(x: Any = Input(0.0), tag: str = "") -> Any:
    """Pass x through and record that it ran."""
    CALLS.append(tag)
    return x


@node("t.add", outputs={"out": Output(float)})
def add(a: float = 0.0, b: float = 0.0, tag: str = "") -> float:
    """a + b, recording the call."""
    CALLS.append(tag)
    return a + b


@node("t.fail_if", outputs={"out": Output()})
def fail_if(x: Any = 0.0, bad: Any = -1.0) -> Any:
    """Raise when x == bad."""
    if x == bad:
        raise ValueError(f"x is {x}")
    return x


@node("t.warns", outputs={"out": Output()})
def warns(x: Any = 0.0) -> Any:
    """Warn on negative input."""
    if x < 0:
        warn(f"negative input {x}")
    return x


@node("t.array", outputs={"out": Output(np.ndarray)})
def array(n: int = 3, scale: float = 1.0) -> np.ndarray:
    """A fresh array each call (same values for same inputs)."""
    return np.arange(n) * scale


@node("t.pair", outputs={"sum": Output(float), "diff": Output(float)})
def pair(a: float = 0.0, b: float = 0.0) -> tuple[float, float]:
    """Two outputs: sum and difference."""
    return a + b, a - b


@node("t.listsum", outputs={"out": Output(float)})
def listsum(xs: list[float] = Input([])) -> float:
    """Sum of a whole list (list access)."""
    return float(sum(xs))


class Counter(Node):
    """Counts its own computes (stateful)."""

    type_name = "t.counter"
    x = Input(0.0)
    n = Output(int)

    def setup(self) -> None:
        self.runs = 0

    def compute(self, x: Any) -> int:
        self.runs += 1
        return self.runs


class Clock(Node):
    """A time-driven node: expires itself each tick; returns False from tick when paused."""

    type_name = "t.clock"
    paused = Input(False, type=bool)
    t = Output(float)

    def setup(self) -> None:
        self.time = 0.0
        self.closed = False

    def tick(self, dt: float) -> bool:
        self.time += dt
        return not self.paused_now

    paused_now = False

    def compute(self, paused: bool) -> float:
        return self.time

    def close(self) -> None:
        self.closed = True


def registry() -> Registry:
    reg = Registry.default()
    import sys
    reg.add_module(sys.modules[__name__])
    return reg


def load(text: str) -> flowgraph.Graph:
    return flowgraph.load(textwrap.dedent(text), registry())


@pytest.fixture(autouse=True)
def _clear_calls():
    CALLS.clear()
    yield


def test_only_expired_nodes_run_and_each_once_in_topological_order():
    # A diamond: a feeds b and c, both feed d.  d must run once, after b and c.
    g = load("""
        flowgraph: 1
        nodes:
          d: {type: t.add, params: {tag: d}, in: {a: b.out, b: c.out}}
          b: {type: t.count, params: {tag: b}, in: {x: a.out}}
          c: {type: t.count, params: {tag: c}, in: {x: a.out}}
          a: {type: t.count, params: {tag: a, x: 1.0}}
          lone: {type: t.count, params: {tag: lone, x: 5.0}}
    """)
    assert g.solve() == 5
    assert CALLS.index("a") < CALLS.index("b") < CALLS.index("d")
    assert CALLS.index("c") < CALLS.index("d")
    assert sorted(CALLS) == ["a", "b", "c", "d", "lone"]
    assert g.get("d.out") == 2.0
    CALLS.clear()
    assert g.solve() == 0 and CALLS == []           # nothing expired, nothing runs
    g.set("a.x", 2.0)
    assert g.solve() == 4
    assert sorted(CALLS) == ["a", "b", "c", "d"]     # 'lone' is not downstream
    assert g.get("d.out") == 4.0


def test_equal_outputs_do_not_expire_downstream():
    g = load("""
        flowgraph: 1
        nodes:
          a: {type: t.count, params: {tag: a, x: 1.0}}
          clip: {type: core.expression, params: {expr: "min(x, 10)"}, in: {x: a.out}}
          after: {type: t.count, params: {tag: after}, in: {x: clip.result}}
    """)
    g.solve()
    g.set("a.x", 20.0)
    g.solve()
    assert g.get("clip.result") == 10
    CALLS.clear()
    g.set("a.x", 30.0)              # clip's output stays 10: 'after' must not run
    assert g.solve() == 2
    assert CALLS == ["a"]


def test_numpy_arrays_compare_by_value():
    g = load("""
        flowgraph: 1
        nodes:
          arr: {type: t.array, params: {n: 4, scale: 2.0}}
          after: {type: t.count, params: {tag: after}, in: {x: arr.out}}
    """)
    g.solve()
    CALLS.clear()
    g.set("arr.scale", 2.0)         # same value: nothing expires
    assert g.solve() == 0
    g.scheduler.expire(g.scheduler.position["arr"])
    assert g.solve() == 1           # a new but equal array does not expire 'after'
    assert CALLS == []
    g.set("arr.scale", 3.0)
    g.solve()
    assert CALLS == ["after"]
    np.testing.assert_array_equal(g.get("after.out"), [0.0, 3.0, 6.0, 9.0])


def test_setting_the_same_value_expires_nothing():
    g = load("""
        flowgraph: 1
        nodes:
          a: {type: t.count, params: {tag: a, x: 1.0}}
    """)
    g.solve()
    g.set("a.x", 1.0)
    assert g.solve() == 0


def test_error_stays_on_node_downstream_skipped_rest_runs_and_retries_next_tick():
    g = load("""
        flowgraph: 1
        nodes:
          src: {type: core.value, params: {value: 0.0}}
          inv: {type: core.expression, params: {expr: "1 / x"}, in: {x: src.value}}
          after: {type: t.count, params: {tag: after}, in: {x: inv.result}}
          after2: {type: t.count, params: {tag: after2}, in: {x: after.out}}
          other: {type: t.count, params: {tag: other}, in: {x: src.value}}
    """)
    g.solve()
    st = g.status("inv")
    assert st.state == "error" and st.message == "ZeroDivisionError: float division by zero"
    assert "Traceback" in st.traceback
    assert g.status("after").state == "skipped"
    assert g.status("after").message == "upstream inv.result has no value (failed or skipped)"
    assert g.status("after2").state == "skipped"
    assert g.status("after2").message == "upstream after.out has no value (failed or skipped)"
    assert g.status("other").state == "ok" and CALLS == ["other"]
    with pytest.raises(flowgraph.NodeError, match=r"inv.result: has no value \(error: ZeroDivisionError"):
        g.get("inv.result")
    assert set(g.problems) == {"inv", "after", "after2"}
    report = g.report()
    assert report["nodes"]["inv"] == {"state": "error", "message": "ZeroDivisionError: float division by zero"}

    # the next tick retries the failed node (it still fails: nothing else reruns)
    CALLS.clear()
    assert g.tick(0.1) == 1
    assert g.status("inv").state == "error" and CALLS == []

    # fixing the input recovers the whole chain
    g.set("src.value", 4.0)
    g.tick(0.1)
    assert g.get("after2.out") == 0.25
    assert [g.status(n).state for n in ("inv", "after", "after2", "other")] == ["ok"] * 4
    assert g.problems == {}


def test_error_in_one_branch_of_a_diamond_skips_the_join_only():
    g = load("""
        flowgraph: 1
        nodes:
          a: {type: core.value, params: {value: 3.0}}
          ok: {type: t.count, params: {tag: ok}, in: {x: a.value}}
          bad: {type: t.fail_if, params: {bad: 3.0}, in: {x: a.value}}
          join: {type: t.add, params: {tag: join}, in: {a: ok.out, b: bad.out}}
    """)
    g.solve()
    assert g.status("join").state == "skipped" and "bad.out" in g.status("join").message
    assert g.status("ok").state == "ok"
    g.set("a.value", 1.0)
    g.solve()
    assert g.get("join.out") == 2.0 and g.status("join").state == "ok"


def test_warnings_are_attached_to_the_node_and_cleared_on_a_clean_run():
    g = load("""
        flowgraph: 1
        nodes:
          a: {type: core.value, params: {value: -1.0}}
          w: {type: t.warns, in: {x: a.value}}
    """)
    g.solve()
    assert g.status("w").state == "ok"
    assert g.status("w").warnings == ["negative input -1.0"]
    assert g.report()["nodes"]["w"] == {"state": "ok", "warnings": ["negative input -1.0"]}
    g.set("a.value", 2.0)
    g.solve()
    assert g.status("w").warnings == [] and g.problems == {}


def test_delayed_wire_accumulates_over_ticks():
    g = load("""
        flowgraph: 1
        nodes:
          v: {type: core.value, params: {value: 2.0}}
          acc: {type: core.expression, params: {expr: "s + v"},
                in: {v: v.value, s: {from: acc.result, delay: 1, initial: 10}}}
    """)
    g.run(ticks=1)
    assert g.get("acc.result") == 12.0          # initial + v
    g.run(ticks=4)
    assert g.get("acc.result") == 20.0
    g.solve()                                    # a solve is not a tick: no shift
    assert g.get("acc.result") == 20.0


def test_delay_of_two_ticks_and_initial_value():
    g = load("""
        flowgraph: 1
        nodes:
          clock: {type: core.timer}
          late: {type: core.expression, params: {expr: "x"},
                 in: {x: {from: clock.ticks, delay: 2, initial: -1}}}
    """)
    seen = []
    for _ in range(5):
        g.tick(0.1)
        seen.append((g.get("clock.ticks"), g.get("late.result")))
    assert seen == [(1, -1), (2, -1), (3, 1), (4, 2), (5, 3)]


def test_time_driven_nodes_expire_themselves_each_tick():
    g = load("""
        flowgraph: 1
        nodes:
          c: {type: t.clock}
          n: {type: t.counter, in: {x: c.t}}
    """)
    g.run(ticks=3, dt=0.5)
    assert g.get("c.t") == 1.5 and g.get("n.n") == 3
    inst = g._instances["c"]
    inst.paused_now = True                       # tick returns False: not expired
    g.run(ticks=2, dt=0.5)
    assert g.get("c.t") == 1.5 and g.get("n.n") == 3
    g.close()
    assert inst.closed


def test_stateful_node_is_not_rerun_without_cause():
    g = load("""
        flowgraph: 1
        nodes:
          a: {type: core.value, params: {value: 1.0}}
          n: {type: t.counter, in: {x: a.value}}
    """)
    g.run(ticks=5)
    assert g.get("n.n") == 1
    g.set("a.value", 2.0)
    g.solve()
    assert g.get("n.n") == 2


def test_multiple_outputs_expire_only_their_own_consumers():
    g = load("""
        flowgraph: 1
        nodes:
          a: {type: core.value, params: {value: 1.0}}
          b: {type: core.value, params: {value: 1.0}}
          p: {type: t.pair, in: {a: a.value, b: b.value}}
          s: {type: t.count, params: {tag: s}, in: {x: p.sum}}
          d: {type: t.count, params: {tag: d}, in: {x: p.diff}}
    """)
    g.solve()
    assert (g.get("s.out"), g.get("d.out")) == (2.0, 0.0)
    CALLS.clear()
    g.set("a.value", 2.0)
    g.set("b.value", 0.0)                        # sum stays 2: only 'd' reruns
    g.solve()
    assert CALLS == ["d"] and g.get("d.out") == 2.0


def test_longest_list_matching_on_item_inputs():
    g = load("""
        flowgraph: 1
        nodes:
          xs: {type: core.value, params: {value: [1.0, 2.0, 3.0]}}
          ys: {type: core.value, params: {value: [10.0, 20.0]}}
          k: {type: core.value, params: {value: 100.0}}
          s: {type: t.add, in: {a: xs.value, b: ys.value}}
          t: {type: t.add, in: {a: xs.value, b: k.value}}
          e: {type: core.expression, params: {expr: "a * b"}, in: {a: xs.value, b: ys.value}}
          empty: {type: core.value, params: {value: []}}
          none: {type: t.add, in: {a: empty.value, b: xs.value}}
          p: {type: t.pair, in: {a: xs.value, b: k.value}}
    """)
    g.solve()
    assert g.get("s.out") == [11.0, 22.0, 23.0]     # the shorter list repeats its last item
    assert g.get("t.out") == [101.0, 102.0, 103.0]  # a single value repeats
    assert g.get("e.result") == [10.0, 40.0, 60.0]
    assert g.get("none.out") == []                  # an empty list: no iterations
    assert g.get("p.sum") == [101.0, 102.0, 103.0]
    assert g.get("p.diff") == [-99.0, -98.0, -97.0]


def test_list_access_gets_the_whole_list_and_wraps_single_items():
    g = load("""
        flowgraph: 1
        nodes:
          xs: {type: core.series, params: {start: 1, step: 1, count: 4}}
          total: {type: t.listsum, in: {xs: xs.result}}
          one: {type: core.value, params: {value: 5.0}}
          single: {type: t.listsum, in: {xs: one.value}}
    """)
    g.solve()
    assert g.get("total.out") == 10.0
    assert g.get("single.out") == 5.0


def test_set_rejects_wired_inputs_unknown_ports_and_wrong_types_and_keeps_state():
    g = load("""
        flowgraph: 1
        nodes:
          a: {type: core.value, params: {value: 1.0}}
          s: {type: core.series, params: {count: 3}, in: {start: a.value}}
    """)
    g.solve()
    with pytest.raises(flowgraph.NodeError, match=r"^s.start: input is wired from a.value; it cannot be set$"):
        g.set("s.start", 2.0)
    with pytest.raises(flowgraph.NodeError, match=r"^s.nope: no input or param 'nope' \(has: count, start, step\)$"):
        g.set("s.nope", 2.0)
    with pytest.raises(flowgraph.NodeError, match=r"^s.count: expected int, got 'x' \(str\)$"):
        g.set("s.count", "x")
    with pytest.raises(flowgraph.NodeError, match=r"^zz: no such node in the graph$"):
        g.set("zz.value", 1)
    with pytest.raises(flowgraph.NodeError, match=r"expected 'node.port'"):
        g.set("justanode", 1)
    assert g.get("s.result") == [1.0, 2.0, 3.0]     # nothing lost
    g.set("s.count", 2)
    g.solve()
    assert g.get("s.result") == [1.0, 2.0]


def test_setting_a_param_rebuilds_only_that_node():
    g = load("""
        flowgraph: 1
        nodes:
          a: {type: core.value, params: {value: 3.0}}
          n: {type: t.counter, in: {x: a.value}}
          e: {type: core.expression, params: {expr: "x + 1"}, in: {x: a.value}}
    """)
    g.solve()
    counter = g._instances["n"]
    g.set("e.expr", "x * 10")
    g.solve()
    assert g.get("e.result") == 30.0
    assert g._instances["n"] is counter and g.get("n.n") == 1   # untouched node kept its state
    with pytest.raises(flowgraph.NodeError, match=r"e.expr: .*unexpected end of expression"):
        g.set("e.expr", "x *")
    assert g.get("e.result") == 30.0


@pytest.mark.slow
def test_a_chain_of_100000_nodes_solves_without_recursion():
    n = 100_000
    nodes: dict[str, Any] = {"head": {"type": "core.value", "params": {"value": 0.0}}}
    prev = "head.value"
    for i in range(n):
        nodes[f"n{i}"] = {"type": "t.count", "in": {"x": prev}}
        prev = f"n{i}.out"
    # build from a spec, skipping YAML: this tests the scheduler, not the parser
    from flowgraph.spec import GraphSpec, NodeSpec, Wire
    spec = GraphSpec(nodes={k: NodeSpec(k, v["type"], dict(v.get("params", {})),
                                        {p: Wire(*w.split(".")) for p, w in v.get("in", {}).items()})
                            for k, v in nodes.items()})
    g = flowgraph.Graph(spec, registry())
    assert g.solve() == n + 1
    g.set("head.value", 7.0)
    assert g.solve() == n + 1
    assert g.get(f"n{n - 1}.out") == 7.0


def test_update_keeps_state_of_unchanged_nodes_and_reruns_only_what_changed():
    text = """
        flowgraph: 1
        nodes:
          a: {{type: core.value, params: {{value: {a}}}}}
          b: {{type: core.value, params: {{value: 1.0}}}}
          na: {{type: t.counter, in: {{x: a.value}}}}
          nb: {{type: t.counter, in: {{x: b.value}}}}
          acc: {{type: core.expression, params: {{expr: "s + 1"}},
                in: {{s: {{from: acc.result, delay: 1, initial: 0}}}}}}
    """
    g = load(text.format(a=1.0))
    g.run(ticks=3)
    assert (g.get("na.n"), g.get("nb.n"), g.get("acc.result")) == (1, 1, 3.0)
    nb = g._instances["nb"]
    changes = g.update(flowgraph.read_graph("<t>", textwrap.dedent(text.format(a=2.0))))
    # a pure node whose constant changed is kept (it has no state) and re-run
    assert changes == {"kept": ["a", "acc", "b", "na", "nb"], "added": [], "removed": []}
    g.solve()
    assert g.get("a.value") == 2.0
    assert g._instances["nb"] is nb
    assert g.get("na.n") == 2          # its input changed: ran again, with its state
    assert g.get("nb.n") == 1          # nothing changed for it: not re-run
    g.run(ticks=1)
    assert g.get("acc.result") == 4.0  # the delay's history survived the swap


def test_update_with_an_invalid_spec_changes_nothing():
    g = load("""
        flowgraph: 1
        nodes:
          a: {type: core.value, params: {value: 1.0}}
          n: {type: t.counter, in: {x: a.value}}
    """)
    g.solve()
    bad = flowgraph.read_graph("<t>", "flowgraph: 1\nnodes:\n  a: {type: core.valu}\n")
    with pytest.raises(flowgraph.GraphValidationError, match="unknown node type 'core.valu'"):
        g.update(bad)
    g.set("a.value", 5.0)
    g.solve()
    assert g.get("n.n") == 2


def test_setup_failure_stays_on_the_node_and_is_retried():
    class Flaky(Node):
        type_name = "t.flaky"
        out = Output()
        attempts = 0

        def setup(self) -> None:
            Flaky.attempts += 1
            if Flaky.attempts < 3:
                raise OSError("port busy")

        def compute(self) -> str:
            return "open"

    reg = registry()
    from flowgraph.node import node_type_from_class
    reg.add(node_type_from_class(Flaky))
    g = flowgraph.load("flowgraph: 1\nnodes:\n  f: {type: t.flaky}\n  k: {type: core.value, params: {value: 1}}\n", reg)
    g.tick(0.0)
    assert g.status("f").state == "error" and g.status("f").message == "OSError: port busy"
    assert g.get("k.value") == 1
    g.tick(0.0)
    assert g.status("f").message == "OSError: port busy"
    g.tick(0.0)
    assert g.get("f.out") == "open" and g.status("f").state == "ok"


def test_closed_graph_refuses_to_run_and_close_is_idempotent():
    g = load("flowgraph: 1\nnodes:\n  c: {type: t.clock}\n")
    g.close()
    g.close()
    with pytest.raises(flowgraph.NodeError, match="the graph is closed"):
        g.solve()


def test_context_manager_closes():
    with load("flowgraph: 1\nnodes:\n  c: {type: t.clock}\n") as g:
        inst = g._instances["c"]
    assert inst.closed


def test_compute_returning_the_wrong_shape_is_a_node_error():
    @node("t.badpair", outputs=("a", "b"))
    def badpair(x: float = 0.0):
        return x

    reg = registry()
    reg.add(badpair)
    g = flowgraph.load("flowgraph: 1\nnodes:\n  p: {type: t.badpair}\n", reg)
    g.solve()
    assert g.status("p").state == "error"
    assert g.status("p").message == "NodeError: p: compute must return a dict or a 2-tuple for outputs a, b, got float"


def test_linear_pipeline_keeps_per_node_status_warnings_and_errors():
    # A chain of one-input nodes runs as one loop inside solve(); its nodes must
    # still report warnings and errors individually and stop where values stop changing.
    g = load("""
        flowgraph: 1
        nodes:
          v: {type: core.value, params: {value: -3.0}}
          e1: {type: core.expression, params: {expr: "x + 1"}, in: {x: v.value}}
          w: {type: t.warns, in: {x: e1.result}}
          f: {type: t.fail_if, params: {bad: 5.0}, in: {x: w.out}}
          e2: {type: core.expression, params: {expr: "abs(x) * 0 + 7"}, in: {x: f.out}}
          e3: {type: t.count, params: {tag: e3}, in: {x: e2.result}}
    """)
    g.solve()
    assert g.status("w").warnings == ["negative input -2.0"]
    assert g.get("e3.out") == 7.0 and CALLS == ["e3"]
    g.set("v.value", 4.0)
    g.solve()
    assert g.status("w").warnings == [] and g.status("f").state == "error"
    assert g.status("f").message == "ValueError: x is 5.0"
    assert [g.status(k).state for k in ("e2", "e3")] == ["skipped", "skipped"]
    g.set("v.value", 1.0)
    CALLS.clear()
    assert g.solve() == 6
    assert all(g.status(k).state == "ok" for k in ("e1", "w", "f", "e2", "e3"))
    assert g.get("e3.out") == 7.0
    g.set("v.value", 2.0)
    CALLS.clear()
    assert g.solve() == 5            # e2's output stays 7: e3 does not run
    assert CALLS == []


class Ticker(Node):
    """Time-driven node whose tick raises or warns on demand."""

    type_name = "t.ticker"
    out = Output(int)

    def setup(self) -> None:
        self.plan: list[str] = []
        self.n = 0

    def tick(self, dt: float) -> bool:
        what = self.plan.pop(0) if self.plan else ""
        if what == "raise":
            raise RuntimeError("sensor unplugged")
        if what == "warn":
            self.warn("late sample")
        self.n += 1
        return True

    def compute(self) -> int:
        return self.n


def test_errors_and_warnings_from_tick_stay_on_the_node():
    g = load("""
        flowgraph: 1
        nodes:
          k: {type: t.ticker}
          after: {type: t.count, params: {tag: after}, in: {x: k.out}}
    """)
    inst = g._instances["k"]
    inst.plan = ["", "raise", "", "warn"]
    g.tick(0.1)
    assert g.get("after.out") == 1
    g.tick(0.1)
    assert g.status("k").state == "error" and g.status("k").message == "RuntimeError: sensor unplugged"
    assert g.status("after").state == "skipped"
    g.tick(0.1)
    assert g.status("k").state == "ok" and g.get("after.out") == 2
    g.tick(0.1)
    assert g.status("k").warnings == ["late sample"] and g.get("k.out") == 3


def test_a_delayed_wire_from_a_failed_node_names_the_producer():
    g = load("""
        flowgraph: 1
        nodes:
          src: {type: core.value, params: {value: 0.0}}
          inv: {type: core.expression, params: {expr: "1 / x"}, in: {x: src.value}}
          late: {type: core.expression, params: {expr: "y"}, in: {y: {from: inv.result, delay: 1, initial: 1.0}}}
    """)
    g.tick(0.1)
    assert g.get("late.result") == 1.0            # the initial value
    g.tick(0.1)
    assert g.status("late").state == "skipped"
    assert g.status("late").message == "upstream inv.result has no value (failed or skipped)"


def test_compute_returning_a_dict_without_an_output_is_a_node_error():
    @node("t.halfdict", outputs=("a", "b"))
    def halfdict(x: float = 0.0):
        return {"a": x}

    reg = registry()
    reg.add(halfdict)
    g = flowgraph.load("flowgraph: 1\nnodes:\n  p: {type: t.halfdict}\n", reg)
    g.solve()
    assert g.status("p").message == "NodeError: p: compute returned no value for output 'b' (outputs: a, b)"


def test_profiling_times_every_node_and_keeps_the_semantics():
    g = load("""
        flowgraph: 1
        nodes:
          v: {type: core.value, params: {value: 1.0}}
          e1: {type: core.expression, params: {expr: "x + 1"}, in: {x: v.value}}
          bad: {type: t.fail_if, params: {bad: 3.0}, in: {x: e1.result}}
          after: {type: t.count, params: {tag: after}, in: {x: bad.out}}
          lone: {type: core.value, params: {value: 5}}
    """)
    assert g.profile() == []
    g.start_profiling()
    g.solve()
    g.set("v.value", 2.0)            # e1 = 3: 'bad' fails, 'after' is skipped
    g.solve()
    assert g.status("bad").state == "error" and g.status("after").state == "skipped"
    g.set("v.value", 5.0)
    g.solve()
    rows = {r["node"]: r for r in g.profile()}
    assert {k: r["runs"] for k, r in rows.items()} == {"v": 3, "e1": 3, "bad": 3, "after": 3, "lone": 1}
    assert all(r["total_s"] >= 0 and r["mean_us"] == pytest.approx(r["total_s"] / r["runs"] * 1e6) for r in rows.values())
    assert [r["total_s"] for r in g.profile()] == sorted((r["total_s"] for r in rows.values()), reverse=True)
    assert g.get("after.out") == 6.0 and rows["e1"]["type"] == "core.expression"
    # a param change rebuilds the scheduler: timing goes on, kept nodes keep their figures
    g.set("e1.expr", "x * 2")
    g.solve()
    after = {r["node"]: r["runs"] for r in g.profile()}
    assert after["v"] == 3 and after["after"] == 4 and after["e1"] == 1


def test_feedback_loop_recovers_after_its_node_fails_once():
    """A node feeding itself through a delayed wire fails on one tick: the wire holds its last
    value (here the initial one) and the node recovers when it retries, instead of being
    skipped for ever because its own earlier output was missing."""
    import flowgraph

    g = flowgraph.load({
        "flowgraph": 1,
        "nodes": {
            "x": {"type": "core.value", "params": {"value": 1.0}},
            "acc": {"type": "core.expression", "params": {"expr": "a + 1 / x"},
                    "in": {"x": "x.value", "a": {"from": "acc.result", "delay": 1, "initial": 0.0}}},
        },
        "outputs": {"acc": "acc.result"},
    })
    g.tick()
    assert g.outputs["acc"] == 1.0
    g.set("x.value", 0.0)          # 1 / 0: the node fails this tick
    g.tick()
    assert g.problems["acc"].state == "error"
    g.set("x.value", 1.0)
    g.tick()
    assert "acc" not in g.problems and g.outputs["acc"] == 2.0   # picked up from the last good value
    g.tick()
    assert g.outputs["acc"] == 3.0
