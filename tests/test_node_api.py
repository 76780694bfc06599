"""Declaring node types: the @node decorator, Node classes, ports and port types."""
from __future__ import annotations

from typing import Annotated, Any

import numpy as np
import pytest

import flowgraph
from flowgraph import Input, Node, Output, Param, REQUIRED, Registry, node
from flowgraph.node import node_type_from_class
from flowgraph.types import ANY, ARRAY, BOOL, FLOAT, INT, STR, as_type, list_of


def test_function_node_ports_from_annotations_defaults_and_input_metadata():
    @node("demo.scale")
    def scale(x: float = Input(0.0, unit="m", doc="a length"), factor: float = 2.0,
              label: Annotated[str, Input(doc="a name")] = "s") -> float:
        """Multiply a length by a factor.

        More text that is not part of the summary.
        """
        return x * factor

    assert scale.name == "demo.scale"
    assert scale.summary == "Multiply a length by a factor."
    assert list(scale.inputs) == ["x", "factor", "label"]
    x = scale.inputs["x"]
    assert (x.port_type, x.default, x.unit, x.doc, x.access) == (FLOAT, 0.0, "m", "a length", "item")
    assert scale.inputs["factor"].default == 2.0 and scale.inputs["factor"].port_type == FLOAT
    assert scale.inputs["label"].doc == "a name" and scale.inputs["label"].default == "s"
    assert list(scale.outputs) == ["result"] and scale.outputs["result"].port_type == FLOAT
    assert scale(3.0) == 6.0             # still a plain function
    assert not scale.stateful


def test_required_inputs_have_no_default():
    @node("demo.req")
    def req(a: int, b: int = 1) -> int:
        return a + b

    assert req.inputs["a"].required and req.inputs["a"].default is REQUIRED
    assert not req.inputs["b"].required


def test_function_node_with_several_outputs():
    @node("demo.divmod", outputs={"q": int, "r": Output(int, doc="remainder")})
    def dm(a: int = 7, b: int = 2):
        return divmod(a, b)

    assert list(dm.outputs) == ["q", "r"] and dm.outputs["r"].doc == "remainder"
    reg = Registry.default()
    reg.add(dm)
    g = flowgraph.load("flowgraph: 1\nnodes:\n  d: {type: demo.divmod, params: {a: 17, b: 5}}\n", reg)
    g.solve()
    assert (g.get("d.q"), g.get("d.r")) == (3, 2)


def test_keyword_only_or_star_args_are_refused():
    with pytest.raises(TypeError, match="argument 'b' must be positional-or-keyword"):
        @node("demo.bad")
        def bad(a, *, b=1):
            return a


def test_node_class_ports_params_and_lifecycle():
    events = []

    class Acc(Node):
        """Accumulates; resets on demand."""
        type_name = "demo.acc"
        gain = Param(1.0, type=float, unit="1", doc="multiplier")
        x = Input(0.0, type=float)
        reset = Input(False, type=bool)
        total = Output(float)

        def setup(self):
            events.append(("setup", self.id, self.params["gain"]))
            self.sum = 0.0

        def compute(self, x, reset):
            self.sum = 0.0 if reset else self.sum + self.params["gain"] * x
            return self.sum

        def close(self):
            events.append(("close", self.id))

    nt = node_type_from_class(Acc)
    assert nt.stateful and not nt.time_driven
    assert list(nt.params) == ["gain"] and list(nt.inputs) == ["x", "reset"] and list(nt.outputs) == ["total"]
    reg = Registry.default()
    reg.add(nt)
    g = flowgraph.load("flowgraph: 1\nnodes:\n  a: {type: demo.acc, params: {gain: 3, x: 2}}\n", reg)
    g.solve()
    assert g.get("a.total") == 6.0
    g.set("a.x", 1.0)
    g.solve()
    assert g.get("a.total") == 9.0
    g.close()
    assert events == [("setup", "a", 3.0), ("close", "a")]


def test_compute_must_take_inputs_in_port_order():
    class Wrong(Node):
        type_name = "demo.wrong"
        a = Input(0)
        b = Input(0)
        out = Output()

        def compute(self, b, a):
            return a

    with pytest.raises(TypeError, match=r"Wrong.compute must take the inputs in port order: "
                                        r"compute\(self, a, b\), not compute\(self, b, a\)"):
        node_type_from_class(Wrong)


def test_node_class_needs_a_type_name():
    class Nameless(Node):
        out = Output()

    with pytest.raises(TypeError, match="needs a type_name"):
        node_type_from_class(Nameless)


def test_param_choices_are_checked():
    class Mode(Node):
        type_name = "demo.mode"
        mode = Param("fast", type=str, choices=("fast", "exact"))
        out = Output(str)

        def compute(self):
            return self.params["mode"]

    reg = Registry.default()
    reg.add(node_type_from_class(Mode))
    with pytest.raises(flowgraph.GraphValidationError,
                       match=r"param 'mode': expected one of 'fast', 'exact', got 'slow'"):
        flowgraph.load("flowgraph: 1\nnodes:\n  m: {type: demo.mode, params: {mode: slow}}\n", reg)


@pytest.mark.parametrize("spec, name", [
    (float, "float"), (int, "int"), (bool, "bool"), (str, "str"), (np.ndarray, "array"),
    (list[float], "list[float]"), (list, "list"), (Any, "any"), ("list[int]", "list[int]"),
    (float | None, "float"), (int | float, "float"), (dict, "dict"),
])
def test_port_type_names(spec, name):
    assert as_type(spec).name == name


def test_unknown_type_name_is_refused():
    with pytest.raises(ValueError, match="unknown type name 'flaot'"):
        as_type("flaot")


@pytest.mark.parametrize("target, source, ok", [
    (FLOAT, INT, True), (INT, FLOAT, False), (FLOAT, STR, False), (ANY, STR, True), (STR, ANY, True),
    (FLOAT, list_of(float), True),        # a list feeds an item port: longest-list matching
    (list_of(float), FLOAT, True),        # an item feeds a list port: wrapped
    (list_of(float), list_of(str), False), (ARRAY, FLOAT, True), (BOOL, FLOAT, False),
])
def test_wire_compatibility(target, source, ok):
    assert target.accepts(source) is ok


class Base:
    pass


class Derived(Base):
    pass


def test_class_types_accept_subclasses():
    assert as_type(Base).accepts(as_type(Derived))
    assert not as_type(Derived).accepts(as_type(Base))


@pytest.mark.parametrize("ptype, value, result", [
    (FLOAT, 2, 2.0), (FLOAT, 2.5, 2.5), (INT, 3, 3), (INT, 4.0, 4), (BOOL, True, True), (STR, "s", "s"),
    (list_of(float), [1, 2], [1.0, 2.0]), (list_of(float), 3, [3.0]), (ANY, {"a": 1}, {"a": 1}),
])
def test_coercion_of_constants(ptype, value, result):
    got = ptype.coerce(value)
    assert got == result and type(got) is type(result)


def test_array_coercion():
    arr = ARRAY.coerce([[1, 2], [3, 4]])
    assert isinstance(arr, np.ndarray) and arr.dtype == float and arr.shape == (2, 2)


@pytest.mark.parametrize("ptype, value, message", [
    (FLOAT, "x", "expected float, got 'x' (str)"),
    (FLOAT, True, "expected float, got True (bool)"),
    (INT, 2.5, "expected int, got 2.5 (float)"),
    (BOOL, 1, "expected bool, got 1 (int)"),
    (STR, 1, "expected str, got 1 (int)"),
    (ARRAY, ["a"], "expected array, got ['a'] (list) (an array needs numbers)"),
    (list_of(int), [1, "b"], "expected list[int], got [1, 'b'] (list) (item 1: expected int, got 'b' (str))"),
    (as_type(Base), 3, "expected Base, got 3 (int) (a Base cannot be written as a constant; wire it from a node)"),
])
def test_coercion_errors_name_the_expected_type(ptype, value, message):
    with pytest.raises(ValueError) as info:
        ptype.coerce(value)
    assert str(info.value) == message
