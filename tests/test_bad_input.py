"""Bad input never crashes: each case that once gave a traceback, a hang or a silent exit is a
located error now (issue 12's list), and the rest of the file is still checked."""
from __future__ import annotations

import textwrap

import pytest

import flowgraph
from flowgraph.cli import main
from flowgraph.errors import GraphValidationError
from flowgraph.expr import compile_expression
from flowgraph.interrupts import stop_signals


def write(path, text, encoding="utf-8"):
    path.write_bytes(textwrap.dedent(text).lstrip("\n").encode(encoding))
    return path


def test_a_file_that_is_not_utf8_is_a_located_error_and_validate_goes_on(tmp_path, capsys):
    bad = write(tmp_path / "bad.yaml", """
        flowgraph: 1
        # caf\xe9
        nodes: {}
    """, encoding="latin-1")
    good = write(tmp_path / "good.yaml", "flowgraph: 1\nnodes: {}\n")
    assert main(["validate", str(bad), str(good)]) == 1
    out, err = capsys.readouterr()
    assert f"{bad}:2:6: not UTF-8 text (byte 0xe9)" in err
    assert f"{good}: ok" in out                               # the next file was still checked
    with pytest.raises(GraphValidationError, match="not UTF-8 text"):
        flowgraph.load(bad)


def test_a_401_digit_integer_in_a_float_port_is_a_located_error(tmp_path, capsys):
    f = write(tmp_path / "g.yaml", f"""
        flowgraph: 1
        nodes:
          s: {{type: core.series, params: {{start: {"9" * 401}}}}}
    """)
    assert main(["validate", str(f)]) == 1
    err = capsys.readouterr().err
    assert "input 'start': expected float, got an integer of 401 digits (int) (too large for a float" in err
    assert err.startswith(f"{f}:3:")


def test_an_integer_beyond_pythons_digit_limit_is_reported_short(tmp_path, capsys):
    f = write(tmp_path / "g.yaml", f"flowgraph: 1\nnodes:\n  s: {{type: core.series, params: {{start: {'9' * 5000}}}}}\n")
    assert main(["validate", str(f)]) == 1
    err = capsys.readouterr().err
    assert "could not read number '99999999999999999999'... (5000 characters)" in err and len(err) < 400


@pytest.mark.parametrize("expr, values", [
    ("(((2**4096)**64)**64)**64", {}),
    ("((((2**4096)**64)**64)**64)**64", {}),
    ("((x**64)**64)**64", {"x": int("9" * 1200)}),
    ("x**64", {"x": 2 ** 100}),
])
def test_integer_powers_are_bounded_before_they_are_computed(expr, values):
    """Constant folding leaves them unfolded and evaluation refuses them at once, instead of
    minutes and gigabytes; small exact powers stay exact."""
    e = compile_expression(expr)                              # folding does not compute it
    with pytest.raises(OverflowError, match="integer power too large"):
        e.evaluate(**values)
    assert compile_expression("(10**100)**2").evaluate() == 10 ** 200
    assert compile_expression("x**3").evaluate(x=-(10 ** 20)) == -(10 ** 60)


def test_a_power_bomb_validates_quickly_and_fails_on_the_node(tmp_path, capsys):
    f = write(tmp_path / "g.yaml", """
        flowgraph: 1
        nodes:
          e: {type: core.expression, params: {expr: "(((2**4096)**64)**64)**64"}}
    """)
    assert main(["validate", str(f)]) == 0
    assert main(["run", str(f)]) == 1
    assert "integer power too large" in capsys.readouterr().err


NODES = '''
import sys
from flowgraph import node

@node("bad.exit")
def exit_now(x: float = 1.0) -> float:
    sys.exit(3)

@node("bad.interrupt")
def interrupt(x: float = 1.0) -> float:
    raise KeyboardInterrupt("from the node")
'''


def test_systemexit_from_a_node_stays_on_the_node(tmp_path, load):
    nodes = write(tmp_path / "n.py", NODES)
    g = load("nodes:\n  a: {type: bad.exit}\n  b: {type: core.value, params: {value: 1}}\n",
             registry=flowgraph.Registry.default([nodes]))
    g.solve()
    assert g.status("a").state == "error" and g.status("a").message == "SystemExit: 3"
    assert g.get("b.value") == 1


def test_keyboardinterrupt_from_a_node_fails_the_node_while_stop_signals_are_ours(tmp_path, load):
    """Under flowgraph run (our signal handler) a node's own KeyboardInterrupt is its error; from
    plain Python, where it cannot be told from Ctrl-C, it stops the solve as Ctrl-C would."""
    nodes = write(tmp_path / "n.py", NODES)
    reg = flowgraph.Registry.default([nodes])
    g = load("nodes:\n  a: {type: bad.interrupt}\n", registry=reg)
    with stop_signals():
        g.solve()
    assert g.status("a").message == "KeyboardInterrupt: from the node"
    g2 = load("nodes:\n  a: {type: bad.interrupt}\n", registry=reg)
    with pytest.raises(KeyboardInterrupt):
        g2.solve()


def test_every_bad_param_of_a_node_is_reported_at_once(tmp_path, capsys):
    f = write(tmp_path / "g.yaml", """
        flowgraph: 1
        nodes:
          s: {type: tensegrity.spine, params: {n: three, layers: 3, radius: abc}}
    """)
    assert main(["validate", str(f)]) == 1
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 3
    assert "param 'n': expected int, got 'three'" in err[0]
    assert "has no param or input 'layers'" in err[1]
    assert "param 'radius': expected float, got 'abc'" in err[2]


def test_an_unknown_type_defined_beside_the_graph_hints_at_nodes(tmp_path, capsys):
    write(tmp_path / "my_nodes.py", """
        from flowgraph import node

        @node("my.scale")
        def scale(x: float = 1.0) -> float:
            return 2 * x
    """)
    f = write(tmp_path / "g.yaml", "flowgraph: 1\nnodes:\n  a: {type: my.scale}\n")
    assert main(["validate", str(f)]) == 1
    assert "unknown node type 'my.scale'; my_nodes.py next to the graph defines it: pass --nodes my_nodes.py" in \
        capsys.readouterr().err
    assert main(["validate", str(f), "--nodes", str(tmp_path / "my_nodes.py")]) == 0


ANNOTATED = '''
from __future__ import annotations
from flowgraph import node


@node("ann.scale")
def scale(x: array = None, k: float = 2.0, names: list[str] = ()) -> array:
    return x * k
'''


def test_port_type_names_work_as_annotations(tmp_path):
    """The README's port types (array, list[...]) as annotations, also under postponed evaluation."""
    reg = flowgraph.Registry.default([write(tmp_path / "ann.py", ANNOTATED)])
    nt = reg.get("ann.scale")
    assert [p.port_type.name for p in nt.inputs.values()] == ["array", "float", "list[str]"]
    assert nt.outputs["result"].port_type.name == "array"


@pytest.mark.parametrize("source, where, what", [
    ("from flowgraph import node\nx = 1\ny = undefined_name + 1\n", 3, "NameError: name 'undefined_name'"),
    ("def f(:\n", 1, "SyntaxError"),
    ("from __future__ import annotations\nfrom flowgraph import node\n\n@node('a.b')\n"
     "def f(x: Nope = 1.0) -> float:\n    return x\n", 4, "neither a port type"),
])
def test_plugin_load_errors_name_the_file_and_line(tmp_path, source, where, what):
    f = tmp_path / "plug.py"
    f.write_text(source)
    with pytest.raises(flowgraph.RegistryError) as info:
        flowgraph.Registry.default([f])
    assert str(info.value).startswith(f"could not load node plugin {f}:{where}: ")
    assert what in str(info.value)


def test_a_node_types_ports_refusing_its_params_is_a_located_error(tmp_path, capsys):
    """ports() of a plugin may raise ValueError for its params: a located error, not a traceback."""
    f = write(tmp_path / "g.yaml", "flowgraph: 1\nnodes:\n  m: {type: goals.merge, params: {count: 0}}\n")
    assert main(["validate", str(f)]) == 1
    assert f"{f}:3:" in capsys.readouterr().err
