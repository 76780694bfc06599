"""Fused runs of formula nodes (flowgraph.fusion): the same values, statuses and run counts as
running the nodes one by one, whatever the inputs do."""
from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import flowgraph
from flowgraph import fusion


def chain(formulas: list[str], consts: dict[int, dict] | None = None) -> dict:
    nodes = {"src": {"type": "core.value", "params": {"value": 1.0}}}
    prev = "src.value"
    for i, f in enumerate(formulas):
        params = {"expr": f, **(consts or {}).get(i, {})}
        nodes[f"n{i}"] = {"type": "core.expression", "params": params, "in": {"x": prev}}
        prev = f"n{i}.result"
    return {"flowgraph": 1, "nodes": nodes}


def snapshot(g: flowgraph.Graph) -> dict:
    out = {}
    for nid in g.spec.nodes:
        st_ = g.status(nid)
        v = g.scheduler.output(nid, next(iter(g.scheduler.out_slot[g.scheduler.position[nid]])))
        out[nid] = (st_.state, st_.message, repr(v))
    return out


@pytest.fixture
def unfused(monkeypatch):
    def load(spec):
        monkeypatch.setattr(fusion, "ENABLED", False)
        try:
            return flowgraph.load(spec)
        finally:
            monkeypatch.setattr(fusion, "ENABLED", True)
    return load


def test_a_chain_of_formulas_runs_fused_and_gives_the_same_values():
    g = flowgraph.load(chain(["x + c"] * 300, {i: {"c": 0.5} for i in range(300)}))
    g.solve()
    assert g.scheduler._runs, "the chain was not fused"
    assert len(g.scheduler.fused) == len(g.scheduler._runs)   # every run in use after the first solve
    g.set("src.value", 2.0)
    assert g.solve() == 301
    assert g.get("n299.result") == 2.0 + 150.0


def test_an_unchanged_result_stops_the_change_inside_a_run(unfused):
    formulas = ["x + 1", "x * 0", "x + 2", "x - 1"] + ["x + 1"] * 10
    for make in (flowgraph.load, unfused):
        g = make(chain(formulas))
        g.solve()
        g.set("src.value", 5.0)
        assert g.solve() == 3          # src, n0, n1 (result 0.0 again): nothing after it
        assert g.get("n13.result") == 11.0


def test_an_error_inside_a_run_stays_on_its_node_and_the_run_recovers(unfused):
    formulas = ["x + 1", "x + 1", "1 / (x - 4)", "x * 2", "x + 1"]
    results = []
    for make in (flowgraph.load, unfused):
        g = make(chain(formulas))
        g.solve()
        g.set("src.value", 2.0)        # n1 = 4: division by zero at n2
        g.solve()
        bad = snapshot(g)
        assert bad["n2"][0] == "error" and "ZeroDivisionError" in bad["n2"][1]
        assert bad["n3"][0] == bad["n4"][0] == "skipped"
        assert bad["n1"] == ("ok", "", "4.0")
        g.set("src.value", 3.0)
        g.tick()                       # the failed node retries
        good = snapshot(g)
        assert good["n4"] == ("ok", "", repr(2 * 1.0 + 1))
        results.append((bad, good))
    assert results[0] == results[1]
    g = flowgraph.load(chain(formulas))
    g.solve()
    g.set("src.value", 2.0)
    g.solve()
    g.set("src.value", 3.0)
    g.tick()
    g.solve()
    assert g.scheduler.fused, "the run is used again once its nodes are well"


def test_a_list_arriving_inside_a_run_gets_longest_list_matching(unfused):
    spec = chain(["x + 1", "x * 2", "x + c", "x - 1"], {2: {"c": 1.0}})
    for make in (flowgraph.load, unfused):
        g = make(spec)
        g.solve()
        g.set("n2.c", [1.0, 2.0, 3.0])
        g.solve()
        assert g.get("n3.result") == [4.0 + 1.0 - 1.0, 4.0 + 2.0 - 1.0, 4.0 + 3.0 - 1.0]
        g.set("n2.c", 0.5)
        g.solve()
        assert g.get("n3.result") == 3.5


def test_a_missing_value_inside_a_run_skips_and_names_the_producer():
    spec = chain(["x + 1"] * 6)
    spec["nodes"]["bad"] = {"type": "core.expression", "params": {"expr": "1 / y"}, "in": {"y": "src.value"}}
    spec["nodes"]["n3"]["params"]["expr"] = "x + b"
    spec["nodes"]["n3"]["in"]["b"] = "bad.result"
    g = flowgraph.load(spec)
    g.solve()
    g.set("src.value", 0.0)
    g.solve()
    assert g.status("n3").state == "skipped" and "bad.result" in g.status("n3").message
    assert g.get("n2.result") == 3.0


def test_setting_a_constant_inside_a_run_reruns_from_there():
    g = flowgraph.load(chain(["x + c"] * 20, {i: {"c": 1.0} for i in range(20)}))
    g.solve()
    g.solve()
    g.set("n10.c", 5.0)
    assert g.solve() == 10
    assert g.get("n19.result") == 1.0 + 20 + 4.0


def test_a_big_integer_inside_a_run_is_the_same_as_unfused(unfused):
    spec = chain(["x * x"] * 5 + ["x // 7", "x % 1000"])
    a, b = flowgraph.load(spec), unfused(spec)
    for g in (a, b):
        g.solve()
        g.set("src.value", 3)
        g.solve()
    assert a.get("n6.result") == b.get("n6.result") == (3 ** 32) // 7 % 1000


def test_a_malformed_fusable_is_never_compiled():
    g = flowgraph.load(chain(["x + 1"] * 4))
    sched = g.scheduler
    members = [sched._inline_plain[k][:3] for k in range(1, 5)]

    def fake(x):
        return x
    fake.fusable = ("__import__('os')", ())
    assert fusion.fused_run(sched.values, [(fake, members[0][1], members[0][2])] + members[1:]) is None
    fake.fusable = ("v0 + k0", (object(),))
    assert fusion.fused_run(sched.values, [(fake, members[0][1], members[0][2])] + members[1:]) is None


def test_timing_nodes_runs_every_node_through_its_runner():
    g = flowgraph.load(chain(["x + 1"] * 10))
    g.solve()
    g.start_profiling()
    g.set("src.value", 4.0)
    g.solve()
    rows = {r["node"]: r for r in g.profile()}
    assert rows["n9"]["runs"] >= 1
    assert g.get("n9.result") == 14.0


_FORMULAS = ["x + 1", "x * 2", "x - c", "x / c", "x // 2", "x % 3", "x * x", "x < c", "x + c * 2",
             "-x", "(x + c) * (x - c)"]


@settings(deadline=None)
@given(st.lists(st.sampled_from(_FORMULAS), min_size=2, max_size=12),
       st.lists(st.one_of(st.floats(-5, 5, allow_nan=False), st.integers(-3, 3), st.booleans(),
                          st.just(0), st.just(0.0), st.lists(st.integers(-2, 2), min_size=1, max_size=3)),
                min_size=1, max_size=4),
       st.lists(st.tuples(st.integers(0, 11), st.one_of(st.floats(-3, 3, allow_nan=False),
                                                          st.integers(-2, 2))), max_size=4))
def test_fused_and_unfused_agree_on_random_chains(formulas, heads, consts):
    spec = chain(formulas, {i: {"c": 1.5} for i, f in enumerate(formulas) if "c" in f})
    fusion.ENABLED = False
    try:
        b = flowgraph.load(spec)
    finally:
        fusion.ENABLED = True
    a = flowgraph.load(spec)
    for g in (a, b):
        g.solve()
    for k, head in enumerate(heads):
        ran = []
        for g in (a, b):
            g.set("src.value", head)
            if k < len(consts):
                i, v = consts[k]
                if i < len(formulas) and "c" in formulas[i]:
                    g.set(f"n{i}.c", v)
            ran.append(g.tick())
        assert ran[0] == ran[1]
        sa, sb = snapshot(a), snapshot(b)
        assert sa == sb


def test_nan_results_propagate_like_unfused(unfused):
    spec = chain(["x * 0", "x + 1"] * 3)
    a, b = flowgraph.load(spec), unfused(spec)
    for g in (a, b):
        g.solve()
        g.set("src.value", math.inf)
        g.solve()
    assert snapshot(a) == snapshot(b)
