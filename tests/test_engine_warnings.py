"""flowgraph.warn: a warning lands on the node that raised it, in the graph that ran it, and nowhere else.

The collector is bound by a context variable (flowgraph/context.py): two graphs solving at once in
two threads, a graph solved inside a node of another, a node's worker thread, setup and close each
keep their warnings apart; a warn() with no running node is logged on the ``flowgraph`` logger.
"""
from __future__ import annotations

import contextvars
import logging
import sys
import textwrap
import threading
from typing import Any

import pytest

import flowgraph
from flowgraph import Input, Node, Output, Registry, capture_warnings, node, warn
from flowgraph.node import node_type_from_class

TIMEOUT = 10.0   # seconds any barrier or event may wait before the test fails instead of hanging


@node("w.say", outputs={"out": Output()})
def say(x: Any = 0.0, text: str = "") -> Any:
    """Warn ``text`` (when not empty) and pass x on."""
    if text:
        warn(text)
    return x


@node("w.quiet", outputs={"out": Output()})
def quiet(x: Any = 0.0, y: Any = 0.0) -> Any:
    """Never warns."""
    return x


class Meet(Node):
    """Warns, waits at a barrier shared with another graph's Meet (both inside compute), warns again."""

    type_name = "w.meet"
    x = Input(0.0)
    out = Output()
    barrier: threading.Barrier | None = None

    def compute(self, x: Any) -> Any:
        self.warn(f"{self.params_tag} before")
        if Meet.barrier is not None:
            Meet.barrier.wait(TIMEOUT)
        self.warn(f"{self.params_tag} after")
        return x

    @property
    def params_tag(self) -> str:
        return f"{self.base_dir}:{self.id}"


class Starter(Node):
    """Starts a worker thread that carries a copy of the compute's context and warns from it later."""

    type_name = "w.starter"
    x = Input(0.0)
    out = Output()
    go = threading.Event()
    done = threading.Event()

    def compute(self, x: Any) -> Any:
        ctx = contextvars.copy_context()

        def later() -> None:
            Starter.go.wait(TIMEOUT)         # while another node is computing
            warn("from the worker")
            Starter.done.set()
        self.thread = threading.Thread(target=ctx.run, args=(later,))
        self.thread.start()
        return x


class Other(Node):
    """Computes while the Starter's worker warns: that warning must not land here."""

    type_name = "w.other"
    x = Input(0.0)
    out = Output()

    def compute(self, x: Any) -> Any:
        Starter.go.set()
        assert Starter.done.wait(TIMEOUT)
        return x


class Noisy(Node):
    """Warns in setup, compute (when told), tick and close."""

    type_name = "w.noisy"
    x = Input(0.0)
    out = Output()

    def setup(self) -> None:
        self.warn("from setup")
        self.say = ""

    def compute(self, x: Any) -> Any:
        if self.say:
            self.warn(self.say)
        return x

    def close(self) -> None:
        self.warn("from close")


class Nested(Node):
    """Solves a graph of its own inside compute, then warns itself."""

    type_name = "w.nested"
    x = Input(0.0)
    out = Output()

    def setup(self) -> None:
        self.inner = load("""
            nodes:
              i1: {type: w.say, params: {text: inner one}}
              i2: {type: w.say, params: {text: inner two}, in: {x: i1.out}}
            """)

    def compute(self, x: Any) -> Any:
        self.inner.scheduler.expire_all()
        self.inner.solve()
        self.warn("outer")
        return x

    def close(self) -> None:
        self.inner.close()


def registry() -> Registry:
    reg = Registry.default()
    reg.add_module(sys.modules[__name__])
    return reg


def load(text: str, base_dir: str | None = None) -> flowgraph.Graph:
    spec = flowgraph.read_graph("<test>", "flowgraph: 1\n" + textwrap.dedent(text).strip("\n") + "\n")
    if base_dir is not None:
        spec.path = f"{base_dir}/g.yaml"      # Meet tags its warnings with its graph's folder
    return flowgraph.Graph(spec, registry())


def warnings_of(g: flowgraph.Graph) -> dict[str, list[str]]:
    return {rn.id: list(g.status(rn.id).warnings) for rn in g.nodes}


# --------------------------------------------------------------------------
# one graph: every warning on its own node
# --------------------------------------------------------------------------

def test_a_warning_lands_on_its_node_only():
    g = load("""
        nodes:
          a: {type: w.say, params: {text: from a}}
          b: {type: w.quiet, in: {x: a.out}}
          c: {type: w.say, params: {text: from c}, in: {x: b.out}}
          d: {type: w.quiet, in: {x: a.out, y: c.out}}
        """)
    g.solve()
    assert warnings_of(g) == {"a": ["from a"], "b": [], "c": ["from c"], "d": []}
    g.close()


def test_a_failed_nodes_warnings_go_with_it_and_nowhere_else():
    @node("w.warn_then_fail", outputs={"out": Output()})
    def warn_then_fail(x: Any = 0.0) -> Any:
        warn("about to fail")
        raise ValueError("failed")

    reg = registry()
    reg.add(warn_then_fail, "test")
    g = flowgraph.load(textwrap.dedent("""
        flowgraph: 1
        nodes:
          f: {type: w.warn_then_fail}
          q: {type: w.quiet}
        """), reg)
    g.solve()
    assert g.status("f").state == "error" and g.status("f").warnings == []
    assert g.status("q").warnings == []
    g.close()


def test_setup_and_close_warnings_land_on_their_node():
    g = load("""
        nodes:
          a: {type: w.quiet}
          n: {type: w.noisy, in: {x: a.out}}
        """)
    assert g.status("n").warnings == ["from setup"]
    g.solve()
    assert warnings_of(g) == {"a": [], "n": ["from setup"]}     # shown through the first compute
    g.set("a.x", 1.0)
    g.solve()
    assert warnings_of(g) == {"a": [], "n": []}                 # a clean run clears them
    g.close()
    assert warnings_of(g) == {"a": [], "n": ["from close"]}


def test_setup_warnings_of_a_node_rebuilt_by_a_reload_land_on_it():
    g = load("""
        nodes:
          a: {type: w.quiet}
          n: {type: w.noisy, in: {x: a.out}}
        """)
    g.solve()
    g.solve()
    g.update(flowgraph.read_graph("<test>", textwrap.dedent("""
        flowgraph: 1
        nodes:
          a: {type: w.quiet}
          n: {type: w.noisy, in: {x: a.out}}
          m: {type: w.noisy}
        """)))
    assert g.status("m").warnings == ["from setup"]
    g.solve()
    assert g.status("m").warnings == ["from setup"] and g.status("a").warnings == []
    g.close()


def test_a_graph_solved_inside_a_node_keeps_its_warnings_apart():
    g = load("""
        nodes:
          a: {type: w.say, params: {text: from a}}
          n: {type: w.nested, in: {x: a.out}}
          z: {type: w.say, params: {text: from z}, in: {x: n.out}}
        """)
    g.solve()
    assert warnings_of(g) == {"a": ["from a"], "n": ["outer"], "z": ["from z"]}
    inner = g._instances["n"].inner
    assert warnings_of(inner) == {"i1": ["inner one"], "i2": ["inner two"]}
    g.close()


# --------------------------------------------------------------------------
# two graphs at once
# --------------------------------------------------------------------------

def test_two_graphs_solving_in_two_threads_never_get_each_others_warnings():
    # Both graphs' Meet nodes are inside compute at the same moment (a barrier), each having
    # warned once, and warn again after: a shared collector would hand one node both graphs' warnings.
    text = """
        nodes:
          a: {type: w.say, params: {text: SAY}}
          m: {type: w.meet, in: {x: a.out}}
          z: {type: w.say, params: {text: SAY last}, in: {x: m.out}}
        """
    graphs = {name: load(text.replace("SAY", name), base_dir=f"/{name}") for name in ("left", "right")}
    Meet.barrier = threading.Barrier(2)
    errors: list[BaseException] = []

    def run(g: flowgraph.Graph, rounds: int) -> None:
        try:
            for _ in range(rounds):
                g.scheduler.expire_all()
                g.solve()
        except BaseException as exc:   # reported by the main thread
            errors.append(exc)
            Meet.barrier.abort()

    try:
        threads = [threading.Thread(target=run, args=(g, 20)) for g in graphs.values()]
        for t in threads:
            t.start()
        for t in threads:
            t.join(TIMEOUT * 3)
    finally:
        Meet.barrier = None
    assert not errors, errors
    for name, g in graphs.items():
        assert warnings_of(g) == {"a": [name], "m": [f"/{name}:m before", f"/{name}:m after"],
                                  "z": [f"{name} last"]}
        g.close()


def test_two_graphs_ticking_in_two_threads_keep_tick_warnings_apart():
    class Ticker(Node):
        type_name = "w.ticker"
        out = Output()

        def tick(self, dt: float) -> bool:
            self.warn(f"tick of {self.base_dir}")
            return True

        def compute(self) -> Any:
            return 0.0

    reg = registry()
    reg.add(node_type_from_class(Ticker), "test")
    graphs = []
    for name in ("one", "two"):
        spec = flowgraph.read_graph("<t>", "flowgraph: 1\nnodes:\n  k: {type: w.ticker}\n")
        spec.path = f"/{name}/g.yaml"
        graphs.append(flowgraph.Graph(spec, reg))
    threads = [threading.Thread(target=g.run, kwargs={"ticks": 200, "dt": 0.01}) for g in graphs]
    for t in threads:
        t.start()
    for t in threads:
        t.join(TIMEOUT * 3)
    assert graphs[0].status("k").warnings == ["tick of /one"]
    assert graphs[1].status("k").warnings == ["tick of /two"]
    for g in graphs:
        g.close()


# --------------------------------------------------------------------------
# no running node
# --------------------------------------------------------------------------

def test_warn_with_no_running_node_is_logged(caplog):
    with caplog.at_level(logging.WARNING, logger="flowgraph"):
        warn("nobody runs")
        assert say(1.0, "called as a plain function") == 1.0
        Noisy("n1").warn("from a node object")
    assert [r.getMessage() for r in caplog.records] == [
        "warning from flowgraph.warn() with no running node: nobody runs",
        "warning from flowgraph.warn() with no running node: called as a plain function",
        "warning from node 'n1' with no running node: from a node object",
    ]
    assert {r.name for r in caplog.records} == {"flowgraph"}


def test_a_worker_thread_with_a_copied_context_never_warns_onto_another_node(caplog):
    # The Starter's worker warns while Other computes: with a collector that answered to any
    # thread, Other would be blamed.  The worker has no running node: the warning is logged.
    Starter.go.clear()
    Starter.done.clear()
    g = load("""
        nodes:
          s: {type: w.starter}
          o: {type: w.other, in: {x: s.out}}
        """)
    with caplog.at_level(logging.WARNING, logger="flowgraph"):
        g.solve()
        g._instances["s"].thread.join(TIMEOUT)
    assert warnings_of(g) == {"s": [], "o": []}
    assert [r.getMessage() for r in caplog.records] == [
        "warning from flowgraph.warn() with no running node: from the worker"]
    g.close()


def test_capture_warnings_collects_in_this_thread_and_nests():
    with capture_warnings() as outer:
        warn("one")
        with capture_warnings() as inner:
            warn("two")
        warn("three")
    assert outer == ["one", "three"] and inner == ["two"]

    caught: list[list[str]] = []

    def worker() -> None:
        with capture_warnings() as mine:
            warn("in the worker")
        caught.append(mine)

    with capture_warnings() as main:
        t = threading.Thread(target=worker)
        t.start()
        t.join(TIMEOUT)
    assert caught == [["in the worker"]] and main == []


@pytest.mark.parametrize("profiled", [False, True])
def test_warnings_land_the_same_when_profiling(profiled):
    g = load("""
        nodes:
          a: {type: w.say, params: {text: from a}}
          b: {type: w.quiet, in: {x: a.out}}
          c: {type: w.say, params: {text: from c}, in: {x: b.out}}
        """)
    if profiled:
        g.start_profiling()
    g.solve()
    assert warnings_of(g) == {"a": ["from a"], "b": [], "c": ["from c"]}
    g.close()


def test_a_tick_warning_lasts_through_that_ticks_compute_and_is_cleared_by_the_next_clean_one():
    class Blinker(Node):
        type_name = "w.blinker"
        out = Output()

        def setup(self) -> None:
            self.plan = ["warn", "", ""]

        def tick(self, dt: float) -> bool:
            if self.plan and self.plan.pop(0) == "warn":
                self.warn("late sample")
            return True

        def compute(self) -> Any:
            return len(self.plan)

    reg = registry()
    reg.add(node_type_from_class(Blinker), "test")
    g = flowgraph.load("flowgraph: 1\nnodes:\n  k: {type: w.blinker}\n  q: {type: w.quiet, in: {x: k.out}}\n", reg)
    g.tick(0.1)
    assert warnings_of(g) == {"k": ["late sample"], "q": []}
    g.tick(0.1)
    assert warnings_of(g) == {"k": [], "q": []}
    g.close()
